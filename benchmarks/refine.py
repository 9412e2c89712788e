"""`markerless refine` against its forward run, and against the forward filter with twice the particles.

    # the tuning set (benchmarks/recipes.toml's tuning clips), seeds 0-2
    python benchmarks/refine.py --tuning --seeds 0 1 2 --passes 1 2 3 --double
    # the unseen family (benchmarks/unseen.toml), and the test set
    python benchmarks/refine.py --family --seeds 0 1 2 --double
    python benchmarks/refine.py --test --seeds 0 1 2

Each sequence (views C1-C4; the unseen family's headline views) is tracked with
``TrackConfig``'s defaults, once per seed, and the run refined with each number of
``--passes`` (``markerless.refine``: the filter taken backwards from the last frame, then
forwards, in turn, each frame the likelier of its estimate and the one before).
``--double`` also tracks with twice the hierarchical filter's particles (600 + 1000), which
costs the evaluations of the forward run and one pass together. A Markdown table gives per
sequence the mean 3D error (mm, mean over the seeds) of each, the share of frames where the
forward run's estimate was kept by the most passes, and the likelihood evaluations per
frame. Two runs at a time, one numba thread each.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: one run per core

import numpy as np  # noqa: E402

from _common import chosen_sequences, machine, truth_errors  # noqa: E402

DOUBLE = {"coarse": 600, "fine": 1000}
"""Twice the hierarchical filter's default particles (300 + 500)."""


def run_one(job: tuple[str, str, int, str, bool, tuple[int, ...]]) -> dict:
    """The forward run, its refinements and (``double``) the run with twice the particles, scored."""
    from dataclasses import replace

    from markerless.io.joints_csv import read_joints_csv
    from markerless.io.run import load_run
    from markerless.refine import refine_run
    from markerless.track import TrackConfig, track_sequence

    folder, views, seed, tmp, double, passes = Path(job[0]), tuple(job[1].split(",")), job[2], Path(job[3]), job[4], \
        job[5]
    config = TrackConfig(views=views, seed=seed)

    def error(out: Path) -> float:
        return float(truth_errors(folder, *read_joints_csv(out / "joints3d.csv")).mean())

    forward = tmp / f"{folder.name}_{seed}_forward"
    track_sequence(folder, forward, config)
    record = {"forward": error(forward), "evaluations": float(np.mean(load_run(forward).arrays["n_evaluations"])),
              "double": float("nan"), "double_evaluations": float("nan")}
    for n in passes:
        refined = refine_run(forward, tmp / f"{folder.name}_{seed}_refined{n}", passes=n).out
        run = load_run(refined)
        record[f"refined{n}"] = error(refined)
        record[f"evaluations{n}"] = record["evaluations"] + float(np.mean(run.arrays["refine_n_evaluations"]))
        record["kept"] = float(np.mean(run.arrays["refined_pass"] == 0))
    if double:
        out = tmp / f"{folder.name}_{seed}_double"
        track_sequence(folder, out, replace(config, **DOUBLE))
        record["double"] = error(out)
        record["double_evaluations"] = float(np.mean(load_run(out).arrays["n_evaluations"]))
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--tuning", action="store_true", help="the tuning set (else the unseen family)")
    parser.add_argument("--test", action="store_true", help="the test set (else the unseen family)")
    parser.add_argument("--family", action="store_true", help="every sequence of the unseen family")
    parser.add_argument("--double", action="store_true", help="also track with twice the particles")
    parser.add_argument("--passes", type=int, nargs="+", default=[2], help="refine with each number of passes")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("only", nargs="*", default=[], help="unseen sequences by name")
    args = parser.parse_args(argv)
    seqs = chosen_sequences(args.tuning, args.test, args.family, args.only)
    print(f"{'tuning set' if args.tuning else 'test set' if args.test else 'unseen family'}, seeds {args.seeds}, "
          f"{machine()}\n")
    with tempfile.TemporaryDirectory(prefix="markerless-refine-") as tmp:
        jobs = [(str(folder), ",".join(views), seed, tmp, args.double, tuple(args.passes)) for _, folder, views in seqs
                for seed in args.seeds]
        with ProcessPoolExecutor(args.workers) as pool:
            records = list(pool.map(run_one, jobs))
    columns = ["forward"] + [f"refined{n}" for n in args.passes] + ["double"] * args.double
    heads = ["forward"] + [f"refined, {n} pass{'es' * (n != 1)}" for n in args.passes] + \
        ["twice the particles"] * args.double
    print(f"| sequence | {' | '.join(h + ', mm' for h in heads)} | forward estimate kept |\n"
          f"|---|{'---|' * len(heads)}---|")
    table = []
    for i, (name, _, _) in enumerate(seqs):
        rows = records[i * len(args.seeds):(i + 1) * len(args.seeds)]
        table.append({k: float(np.mean([r[k] for r in rows])) for k in rows[0]})
        print(f"| {name} | {' | '.join(f'{table[-1][c]:.1f}' for c in columns)} | {table[-1]['kept']:.2f} |")
    mean = {k: float(np.mean([t[k] for t in table])) for k in table[0]}
    print(f"| **mean** | {' | '.join(f'**{mean[c]:.1f}**' for c in columns)} | {mean['kept']:.2f} |")
    evaluations = ["evaluations"] + [f"evaluations{n}" for n in args.passes] + ["double_evaluations"] * args.double
    print(f"| evaluations per frame | {' | '.join(f'{mean[e]:.0f}' for e in evaluations)} | |")
    for n in args.passes:
        better = sum(r[f"refined{n}"] < r["forward"] for r in records)
        print(f"\n{n} pass{'es' * (n != 1)}: nearer than the forward run in {better} of {len(records)} runs.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
