"""How much of the person the model covers at the true pose, with and without the shape fit (issue 22, item 3).

    python benchmarks/shape_coverage.py SEQ [SEQ ...] [--seeds 0 1 2] [--views C1 C2 C3 C4]

For each sequence folder (with ``groundtruth.csv`` and ``init_joints.csv``), each seed
tracks one frame with ``TrackConfig``'s defaults, which fits the radii over the first
``shape_frames`` frames first (:func:`markerless.track.body_shape`), and keeps its
``shape_radius_factor``. The model, fitted to ``init_joints.csv`` as ``markerless track``
fits it, is then posed at every frame's true joints and rendered, without and with each
seed's factors, against the masks the tracker sees (:func:`reproduce_paper.true_pose_overlap`):
precision (model pixels on the foreground) and recall (foreground the model covers).
Prints a Markdown table: per sequence, the mean over frames (and over seeds, with the fit).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from reproduce_paper import true_pose_overlap

from markerless.track import TrackConfig, track_sequence


def fitted_factors(folder: Path, views: list[str], seed: int, root: Path) -> np.ndarray:
    """(K,) the radius factors a default run with ``seed`` fits."""
    out = root / f"{folder.name}_{seed}"
    track_sequence(folder, out, TrackConfig(seed=seed, stop=1, views=tuple(views)), overwrite=True)
    with np.load(out / "track.npz") as npz:
        return npz["shape_radius_factor"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("seqs", nargs="+", type=Path)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--views", nargs="+", default=["C1", "C2", "C3", "C4"])
    args = parser.parse_args(argv)
    print("| sequence | without the shape fit: precision / recall | with it: precision / recall | "
          "factors, min–max |\n|---|---|---|---|")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for folder in args.seqs:
            p0, r0 = true_pose_overlap(folder, args.views)
            fits = [fitted_factors(folder, args.views, seed, Path(tmp)) for seed in args.seeds]
            pr = [true_pose_overlap(folder, args.views, f) for f in fits]
            p1, r1 = np.mean([p.mean() for p, _ in pr]), np.mean([r.mean() for _, r in pr])
            rows.append((p0.mean(), r0.mean(), p1, r1))
            print(f"| {folder.name} | {p0.mean():.3f} / {r0.mean():.3f} | {p1:.3f} / {r1:.3f} | "
                  f"{np.min(fits):.2f}–{np.max(fits):.2f} |", flush=True)
    mean = np.mean(rows, axis=0)
    print(f"| **mean** | {mean[0]:.3f} / {mean[1]:.3f} | {mean[2]:.3f} / {mean[3]:.3f} | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
