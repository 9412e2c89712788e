"""`markerless refine` against its forward run, and against the forward filter with twice the particles.

    # the tuning set (benchmarks/recipes.toml's tuning clips), seeds 0-2
    python benchmarks/refine.py --tuning --seeds 0 1 2 --double
    # the unseen family (benchmarks/unseen.toml), and the test set
    python benchmarks/refine.py --family --seeds 0 1 2 --double
    python benchmarks/refine.py --test --seeds 0 1 2

Each sequence (views C1-C4; the unseen family's headline views) is tracked with
``TrackConfig``'s defaults, once per seed, and the run refined (``markerless.refine``:
the filter taken backwards from the last frame, each frame the likelier of its estimate
and the forward run's). ``--double`` also tracks with twice the hierarchical filter's
particles (600 + 1000), which costs the evaluations of the forward run and its backward
pass together. A Markdown table gives per sequence the mean 3D error (mm, mean over the
seeds) of each, the share of frames where the forward estimate was kept, and the
likelihood evaluations per frame. Two runs at a time, one numba thread each.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: one run per core

import numpy as np  # noqa: E402

from _common import chosen_sequences, machine, truth_errors  # noqa: E402

DOUBLE = {"coarse": 600, "fine": 1000}
"""Twice the hierarchical filter's default particles (300 + 500)."""


def run_one(job: tuple[str, str, int, str, bool]) -> dict:
    """The forward run, its refinement and (``double``) the run with twice the particles, scored."""
    from dataclasses import replace

    from markerless.io.joints_csv import read_joints_csv
    from markerless.io.run import load_run
    from markerless.refine import refine_run
    from markerless.track import TrackConfig, track_sequence

    folder, views, seed, tmp, double = Path(job[0]), tuple(job[1].split(",")), job[2], Path(job[3]), job[4]
    config = TrackConfig(views=views, seed=seed)

    def error(out: Path) -> float:
        return float(truth_errors(folder, *read_joints_csv(out / "joints3d.csv")).mean())

    forward, refined = tmp / f"{folder.name}_{seed}_forward", tmp / f"{folder.name}_{seed}_refined"
    track_sequence(folder, forward, config)
    refine_run(forward, refined)
    run = load_run(refined)
    record = {"forward": error(forward), "refined": error(refined),
              "kept": float(run.arrays["refined_from_forward"].mean()),
              "evaluations": float(np.mean(run.arrays["n_evaluations"])),
              "refine_evaluations": float(np.mean(run.arrays["refine_n_evaluations"])),
              "double": float("nan"), "double_evaluations": float("nan")}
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
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("only", nargs="*", default=[], help="unseen sequences by name")
    args = parser.parse_args(argv)
    seqs = chosen_sequences(args.tuning, args.test, args.family, args.only)
    if not seqs:
        print("no sequences: name some, or pass --family, --tuning or --test", file=sys.stderr)
        return 2
    print(f"{'tuning set' if args.tuning else 'test set' if args.test else 'unseen family'}, seeds {args.seeds}, "
          f"{machine()}\n")
    with tempfile.TemporaryDirectory(prefix="markerless-refine-") as tmp:
        jobs = [(str(folder), ",".join(views), seed, tmp, args.double) for _, folder, views in seqs
                for seed in args.seeds]
        with ProcessPoolExecutor(args.workers) as pool:
            records = list(pool.map(run_one, jobs))
    double = " twice the particles, mm |" if args.double else ""
    print(f"| sequence | forward, mm | refined, mm |{double} forward estimate kept |\n"
          f"|---|---|---|{'---|' * bool(double)}---|")
    table = []
    for i, (name, _, _) in enumerate(seqs):
        rows = records[i * len(args.seeds):(i + 1) * len(args.seeds)]
        mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
        table.append(mean)
        cell = f" {mean['double']:.1f} |" if args.double else ""
        print(f"| {name} | {mean['forward']:.1f} | {mean['refined']:.1f} |{cell} {mean['kept']:.2f} |")
    mean = {k: float(np.mean([t[k] for t in table])) for k in table[0]}
    cell = f" **{mean['double']:.1f}** |" if args.double else ""
    print(f"| **mean** | **{mean['forward']:.1f}** | **{mean['refined']:.1f}** |{cell} {mean['kept']:.2f} |")
    cell = f" {mean['double_evaluations']:.0f} |" if args.double else ""
    print(f"| evaluations per frame | {mean['evaluations']:.0f} | "
          f"{mean['evaluations'] + mean['refine_evaluations']:.0f} |{cell} |")
    better = sum(r["refined"] < r["forward"] for r in records)
    print(f"\nThe refined run is nearer than its forward run in {better} of {len(records)} runs.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
