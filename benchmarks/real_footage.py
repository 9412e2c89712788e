"""Issue 23 on the unseen family: no plates, a distractor, and the joint spread, against the exact truth.

    python benchmarks/real_footage.py u_turn_noplates u_turn u_catch_distractor u_catch --seeds 0 1 2
    python benchmarks/real_footage.py --family --seeds 0       # every sequence of benchmarks/unseen.toml
    python benchmarks/real_footage.py u_catch_distractor --set near_model=0   # one setting changed

Each sequence (a folder of ``$MARKERLESS_CACHE/unseen``, rendered by ``make_unseen.py``;
the variants without plates and with a second moving figure with ``--variants``) is tracked with ``TrackConfig``'s
defaults on its four headline views C1-C4, once per seed, into
``$MARKERLESS_CACHE/real_footage/<code hash>/<sequence>_<seed>`` (reused when complete).
While it tracks, a collector compares each frame's foreground, *as the tracker used it*
(learnt plates, only the components near the body), with the exact masks of
``truth/masks/`` (mask IoU per view). The table gives per sequence the 3D error (mean ±
std over the seeds), the mask IoU per headline view, and the Spearman correlation of the
per-joint spread (``joint_spread_mm``) with the joint error over all frames and joints;
then the Spearman of all runs pooled. Runs two tracks at a time, one numba thread each.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: one run per core

import numpy as np  # noqa: E402

from _common import rendered_names, spawned_pool, truth_errors  # noqa: E402
from make_sequences import cache_root, code_hash  # noqa: E402

HEADLINE = ("C1", "C2", "C3", "C4")


def run_one(job: tuple[str, int, str, dict]) -> dict:
    """Track one (sequence, seed); the per-frame joint errors, spread and per-view mask IoU, as JSON data."""
    import cv2
    from scipy.stats import spearmanr

    from markerless.observe import mask_iou
    from markerless.track import TrackConfig, track_sequence

    folder, seed, out, settings = Path(job[0]), job[1], Path(job[2]), job[3]
    done = out / "result.json"
    if done.is_file():
        return json.loads(done.read_text())
    iou: list[list[float]] = []

    def compare(f, obs, step, model, rig):
        truth = [cv2.imread(str(folder / "truth" / "masks" / cam / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE) > 127
                 for cam in rig.names]
        iou.append([mask_iou(obs.view_mask(v), t) for v, t in enumerate(truth)])

    result = track_sequence(folder, out, TrackConfig(**{**settings, "seed": seed, "views": HEADLINE}),
                            collectors=[compare])
    error = truth_errors(folder, result.frames, result.joints3d)  # (F, J)
    record = {"sequence": folder.name, "seed": seed, "error_mm": error.tolist(),
              "spread_mm": result.joint_spread_mm.tolist(), "iou": iou,
              "spearman": float(spearmanr(result.joint_spread_mm.ravel(), error.ravel()).statistic)}
    done.write_text(json.dumps(record))
    return record


def footage_runs(names: list[str], seeds: list[int], settings: dict | None = None, jobs: int = 2) -> list[dict]:
    """:func:`run_one` for every (sequence, seed) with ``settings`` over the defaults, two at a time in fresh
    processes, from the cache where done."""
    settings = settings or {}
    tag = "".join(f"_{k}={v}" for k, v in sorted(settings.items()))
    runs = cache_root() / "real_footage" / code_hash()
    job_list = [(str(cache_root() / "unseen" / n), s, str(runs / f"{n}_{s}{tag}"), settings) for n in names
                for s in seeds]
    with spawned_pool(jobs) as pool:
        return list(pool.map(run_one, job_list))


def markdown(records: list[dict], names: list[str], seeds: list[int]) -> str:
    """Per sequence: the 3D error, the mask IoU per headline view and the spread's Spearman; then all runs pooled."""
    from scipy.stats import spearmanr

    lines = ["| sequence | 3D error mm (seeds " + ", ".join(map(str, seeds)) + ") | mask IoU C1-C4 | "
             "spread vs error, Spearman |", "|---|---|---|---|"]
    for n in names:
        mine = [r for r in records if r["sequence"] == n]
        err = np.array([np.mean(r["error_mm"]) for r in mine])
        iou = np.mean([np.mean(r["iou"], axis=0) for r in mine], axis=0)
        sd = f" ± {err.std(ddof=1):.1f}" if len(err) > 1 else ""
        lines.append(f"| {n} | {err.mean():.1f}{sd} | {' '.join(f'{v:.3f}' for v in iou)} | "
                     f"{np.mean([r['spearman'] for r in mine]):.2f} |")
    s = np.concatenate([np.ravel(r["spread_mm"]) for r in records])
    e = np.concatenate([np.ravel(r["error_mm"]) for r in records])
    lines += ["", f"Spearman of the joint spread with the joint error, all {len(records)} runs pooled "
                  f"({e.size} frame-joint pairs): {spearmanr(s, e).statistic:.3f}."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequences", nargs="*", help="folder names under $MARKERLESS_CACHE/unseen")
    parser.add_argument("--family", action="store_true", help="every [[sequence]] of benchmarks/unseen.toml")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a TrackConfig setting other than its default (e.g. near_model=0)")
    args = parser.parse_args(argv)
    from markerless.config import parse_assignments

    settings = parse_assignments(args.set, sweep=False, option="--set")
    names = rendered_names(args.sequences, args.family, cache_root() / "unseen", marker="recipe.json")
    if not names:
        return 2
    records = footage_runs(names, args.seeds, settings, args.jobs)
    print(f"runs: {cache_root() / 'real_footage' / code_hash()}; settings: {settings or 'TrackConfig defaults'}\n")
    print(markdown(records, names, args.seeds), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
