"""The 3D error before and after `markerless smooth`: the tuning set chooses the cut-off, the test set reports it.

    python benchmarks/smoothing.py [--cutoffs 2 3 4 6 8] [--seeds 0 1 2] [--views C1]

Every sequence of ``benchmarks/recipes.toml`` (both sets; rendered by make_sequences.py
if missing) is tracked with ``markerless track``'s defaults and each seed, 4 views unless
``--views``; the runs are tune.py's (the same cache and keys, so ``tune.py '{}'`` and this
script share them). Each run's states are then low-passed at every cut-off
(:func:`markerless.smooth.lowpass_states`, as ``markerless smooth`` does) and scored by
the mean 3D error over the 15 joints. A line per set and cut-off gives the mean ± sample
std over seeds of the per-seed error (all frames of the set's sequences pooled, as
docs/results.md pools them) and the per-sequence means; cut-off 0 is the raw run.
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: one run per core, in each worker

import numpy as np  # noqa: E402

from make_sequences import RECIPES, code_hash, ensure_sequences, load_recipes  # noqa: E402
from tune import run_one, runs_root  # noqa: E402


def smoothed_errors(run: Path, truth_csv: Path, cutoffs: list[float]) -> tuple[np.ndarray, int]:
    """``(C + 1,)`` mean 3D error (mm) of the raw run and of its states low-passed at each cut-off; its frames."""
    from markerless.body import joint_positions
    from markerless.io.joints_csv import read_joints_csv
    from markerless.io.run import load_run
    from markerless.smooth import lowpass_states

    tracked = load_run(run)
    model, fps = tracked.model, float(tracked.arrays["fps"])
    _, truth = read_joints_csv(truth_csv)
    truth = truth[: tracked.n_frames]
    out = [np.linalg.norm(tracked.joints3d - truth, axis=2).mean()]
    for cutoff in cutoffs:
        states = lowpass_states(tracked.states, fps, cutoff, is_rotation=model.is_rotation,
                                lower=model.lower, upper=model.upper)
        out.append(np.linalg.norm(joint_positions(model, states) - truth, axis=2).mean())
    return np.array(out), tracked.n_frames


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cutoffs", type=float, nargs="+", default=[2.0, 3.0, 4.0, 6.0, 8.0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--views", nargs="+", default=[], help="cameras (default: all 4)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    sequences = ensure_sequences(load_recipes(RECIPES), names=None, log=lambda m: print("  " + m, file=sys.stderr))
    settings = {"views": args.views}
    root = runs_root(settings, code_hash())
    jobs = [(n, settings, str(folder), s, str(root / f"{n}_{s}")) for s in args.seeds
            for n, (_, folder) in sequences.items()]
    with ProcessPoolExecutor(args.workers) as pool:
        list(pool.map(run_one, jobs))  # track what the cache lacks
    scored = {(n, s): smoothed_errors(Path(out), Path(folder) / "groundtruth.csv", args.cutoffs)
              for n, _, folder, s, out in jobs}
    errors = {key: e for key, (e, _) in scored.items()}  # (C + 1,) per run
    frames = {n: f for (n, _), (_, f) in scored.items()}
    print(f"track defaults, views {args.views or 'all 4'}, seeds {args.seeds}; runs in {root}")
    for set_name in ("tuning", "test"):
        names = [n for n, (recipe, _) in sequences.items() if recipe.set == set_name]
        weights = np.array([frames[n] for n in names], float)  # pool the frames, as docs/results.md does
        for c, cutoff in enumerate([0.0, *args.cutoffs]):
            per_seed = np.array([np.average([errors[n, s][c] for n in names], weights=weights) for s in args.seeds])
            std = per_seed.std(ddof=1) if len(per_seed) > 1 else float("nan")
            label = "raw" if cutoff == 0 else f"{cutoff:g} Hz"
            per_sequence = "  ".join(f"{n} {np.mean([errors[n, s][c] for s in args.seeds]):.1f}" for n in names)
            print(f"{set_name:7s} {label:>7s}  {per_seed.mean():6.1f} ± {std:4.1f} mm  ({per_sequence})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
