"""Does the filter stop short of the likelihood's peak? The estimate against the body at the true joints.

    python benchmarks/search_gap.py RUN:SEQ [RUN:SEQ ...]

For each finished run (a ``markerless track`` folder) and its sequence (with ``groundtruth.csv``),
every frame's estimate is scored against the body of the run posed at the frame's true joints
(``body.fit.fit_pose`` with the run's subject, warm-started at the estimate), both with the run's
own likelihood against the frame's whole foreground. Prints per run the model's fit residual at
the truth, the estimate's mean 3D error, the median log-likelihood the truth scores above the
estimate, and in how many frames it scores higher. Where the truth scores higher in most frames,
the search, not the likelihood, is short (docs/tuning.md, "A compass search after the fine level").
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from _common import machine
from markerless.body import joint_positions
from markerless.body.fit import fit_pose
from markerless.config import TrackConfig
from markerless.io.joints_csv import read_joints_csv
from markerless.io.run import TrackedRun, load_run
from markerless.io.sequence import open_sequence
from markerless.likelihood import EdgeRegionLikelihood, make_likelihood
from markerless.observe import iter_observations
from markerless.scene import read_plates


def run_against_truth(out: Path, seq_path: Path) -> tuple[TrackedRun, EdgeRegionLikelihood, np.ndarray, Iterator]:
    """A finished run, its own likelihood, the true joints of its frames ``(F, J, 3)`` and its frames'
    observations, as the run saw them (its observation settings and learnt plates): ``(f, Observation)``."""
    run = load_run(out)
    config, _ = TrackConfig.from_toml(out / "run.toml")
    seq = open_sequence(seq_path)
    views = list(run.views)
    likelihood = make_likelihood(config.likelihood, run.model, seq.rig.subset(views), config.likelihood_settings,
                                 config.device)
    gt_frames, truth = read_joints_csv(seq_path / "groundtruth.csv")
    frames = iter_observations(seq, config.observe_params, views, int(run.frames[0]), int(run.frames[-1]) + 1,
                               read_plates(out))
    return run, likelihood, truth[np.searchsorted(gt_frames, run.frames)], frames


def search_gap(out: Path, seq_path: Path) -> tuple[float, np.ndarray, np.ndarray]:
    """(fit residual mm, per-frame 3D error (F,) mm, per-frame log-likelihood of the truth minus the estimate's (F,))."""
    run, likelihood, truth, frames = run_against_truth(out, seq_path)
    model = run.model
    at_truth = np.stack([fit_pose(model, truth[i], run.states[i]) for i in range(run.n_frames)])  # (F, D)
    residual = float(np.linalg.norm(joint_positions(model, at_truth) - truth, axis=2).mean())
    error = np.linalg.norm(joint_positions(model, run.states) - truth, axis=2).mean(axis=1)
    gap = np.empty(run.n_frames)
    for i, (_, obs) in enumerate(frames):
        estimate, true = likelihood(np.stack([run.states[i], at_truth[i]]), obs).total
        gap[i] = true - estimate
    return residual, error, gap


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="RUN:SEQ", help="a run folder and its sequence folder")
    args = parser.parse_args(argv)
    print(machine())
    print()
    print("| run | fit residual at the truth, mm | 3D error, mm | truth minus estimate, log-likelihood, median "
          "| frames where the truth scores higher |")
    print("|---|---|---|---|---|")
    for pair in args.runs:
        out, _, seq = pair.partition(":")
        residual, error, gap = search_gap(Path(out), Path(seq))
        print(f"| {Path(out).name} | {residual:.1f} | {error.mean():.1f} | {np.median(gap):.2f} | {np.mean(gap > 0):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
