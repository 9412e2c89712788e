"""Tracking settings scored on the tuning set: the command behind docs/tuning.md's tables.

    python benchmarks/tune.py '{}' '{"fine_rounds": 2}' [--seeds 0 1 2] [--views C1] [--renderer other]

Each argument is a JSON object of ``TrackConfig`` fields (``{}``: the defaults). Every
setting is tracked on the *tuning* sequences of ``benchmarks/recipes.toml`` (the clips
δ was learned on; rendered by make_sequences.py if missing), 4 views unless ``--views``,
with each seed, and scored by its mean 3D error. A line per setting gives the mean ±
sample std over seeds of the per-seed error (the mean over all frames of all the
sequences, as docs/results.md pools them) and the per-sequence means; each setting after the
first, its per-seed difference from the first, paired by seed (mean ± standard error). The test set is
never read, so that choices made here can be judged on it by reproduce_paper.py.

``--renderer other`` tracks the tuning family of ``benchmarks/unseen_tuning.toml`` instead:
the tuning clips drawn by the unseen family's renderer (other bodies, clothes, rooms and rigs;
rendered by make_unseen.py into ``$MARKERLESS_CACHE/unseen_tuning`` if missing), on their 4
headline views. The project's own renders are drawn with the tracker's own cones, so a setting
that changes the body's geometry or the first-pose search can only be judged there
(docs/tuning.md, "A tuning family from the other renderer"). The unseen family of
``benchmarks/unseen.toml`` is never read either.

Runs go to ``$MARKERLESS_CACHE/tune/<hash>/<sequence>_<seed>`` and are reused when complete;
the hash covers the settings, the tracking code (``make_sequences.code_hash``) and the renders'
recipe hashes, so a code change or a re-render re-tracks. Two worker processes with one numba thread each, one run per core.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: one run per core, in each worker

import numpy as np  # noqa: E402

from _common import spawned_pool  # noqa: E402
from make_sequences import RECIPE_FILE, RECIPES, cache_root, code_hash, ensure_sequences, load_recipes  # noqa: E402

TUNING_FAMILY = Path(__file__).resolve().with_name("unseen_tuning.toml")
"""The tuning family drawn by the unseen family's renderer (``--renderer other``)."""


def run_one(job: tuple[str, dict, str, int, str]) -> tuple[str, int, np.ndarray]:
    """Track one (sequence, seed) with the settings; (sequence, seed, per-frame 3D error (F,) mm)."""
    name, settings, folder, seed, out = job
    from markerless.io.joints_csv import read_joints_csv
    from markerless.track import TrackConfig, track_sequence

    done = Path(out) / "complete"
    if not done.is_file():
        track_sequence(folder, out, TrackConfig(**{**settings, "seed": seed}))
        done.touch()
    _, estimate = read_joints_csv(Path(out) / "joints3d.csv")
    _, truth = read_joints_csv(Path(folder) / "groundtruth.csv")
    return name, seed, np.linalg.norm(estimate - truth[: len(estimate)], axis=2).mean(axis=1)


def runs_root(settings: dict, code: str) -> Path:
    """The cache folder of the runs with these settings (TrackConfig fields and ``views``) and tracking code."""
    key = hashlib.sha256(json.dumps({**settings, "code": code}, sort_keys=True).encode()).hexdigest()[:16]
    return cache_root() / "tune" / key


def tuning_sequences(renderer: str) -> dict[str, Path]:
    """{name: folder} of the tuning sequences drawn by the project's own renderer or by the other one,
    rendered first where missing or stale."""
    log = lambda m: print("  " + m, file=sys.stderr)  # noqa: E731
    if renderer == "other":
        from make_unseen import ensure_family, load_family

        return {n: folder for n, (_, folder) in
                ensure_family(load_family(TUNING_FAMILY), root=cache_root() / "unseen_tuning", log=log).items()}
    recipes = load_recipes(RECIPES)
    names = [s.name for s in recipes.sequences if s.set == "tuning"]
    return {n: folder for n, (_, folder) in ensure_sequences(recipes, names=names, log=log).items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("settings", nargs="+", help="JSON objects of TrackConfig fields")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--views", nargs="+", default=[], help="cameras (default: all 4)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--renderer", choices=("own", "other"), default="own",
                        help="the tuning set of recipes.toml (own) or the tuning family of unseen_tuning.toml (other)")
    args = parser.parse_args(argv)
    tuning = tuning_sequences(args.renderer)
    views = args.views or (["C1", "C2", "C3", "C4"] if args.renderer == "other" else [])  # the family's headline
    renders = {n: json.loads((Path(f) / RECIPE_FILE).read_text())["hash"] for n, f in tuning.items()}
    code = code_hash() + json.dumps(renders, sort_keys=True)  # a re-rendered sequence is tracked again
    first = None  # the first setting's per-seed errors, which the others are paired with
    with spawned_pool(args.workers) as pool:  # rendering above may have started numba's threads
        for text in args.settings:
            settings = {**json.loads(text), "views": views}
            root = runs_root(settings, code)
            jobs = [(n, settings, str(f), s, str(root / f"{n}_{s}")) for s in args.seeds for n, f in tuning.items()]
            errors = {(n, s): e for n, s, e in pool.map(run_one, jobs)}
            per_seed = np.array([np.concatenate([errors[n, s] for n in tuning]).mean() for s in args.seeds])
            per_sequence = "  ".join(f"{n} {np.mean([errors[n, s].mean() for s in args.seeds]):.1f}" for n in tuning)
            std = per_seed.std(ddof=1) if len(per_seed) > 1 else float("nan")
            print(f"{text:56s} {per_seed.mean():6.1f} ± {std:4.1f} mm  (seeds {np.round(per_seed, 1).tolist()};  "
                  f"{per_sequence})", flush=True)
            if first is None:
                first = per_seed
            elif len(per_seed) > 1:
                print(f"{'':56s} {paired_difference(per_seed, first)} against {args.settings[0]}", flush=True)
    return 0


def paired_difference(per_seed: np.ndarray, reference: np.ndarray) -> str:
    """A setting's per-seed errors against the first setting's ``(S,)`` each, seed by seed: the mean
    difference ± its standard error, the seeds nearer, and whether the difference is beyond twice
    its standard error (docs/tuning.md's rule for adopting a setting)."""
    d = per_seed - reference
    se = d.std(ddof=1) / np.sqrt(len(d))
    beyond = "beyond" if abs(d.mean()) > 2 * se else "within"
    return (f"{d.mean():+6.1f} ± {se:.1f} mm (paired, mean ± standard error; {int((d < 0).sum())} of {len(d)} "
            f"seeds nearer; {beyond} twice the standard error)")


if __name__ == "__main__":
    raise SystemExit(main())
