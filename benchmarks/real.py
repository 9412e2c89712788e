"""The real recording end to end: distance to the hand-annotated peer estimate (there is no ground truth).

    python benchmarks/real.py [--seeds 0 1 2] [--real-dir ../shared/data/real/pose2sim-static] [--no-init]
                              [--facing=-x] [--refine]

Tracks ``pose2sim-static`` (a man standing still in a T-pose, 4 calibrated 1080×1920
cameras, 11 frames; its README says how its plates and peer were made) with
``TrackConfig``'s defaults from its ``init_joints.csv`` and its plates, once per seed, and
prints a Markdown row per seed and their mean: the mean distance of the tracked joints to
``peer_manual.csv`` at the first frame and over all frames, the three joints farthest from
the peer, the mean joint spread (markerless.confidence) and the silhouette precision and
recall (``markerless evaluate``). The peer is good to 2-4 cm by its maker's account and the
calibration's views disagree by about 20 px (the README), so distances of a few
centimetres are what agreement looks like here. ``--no-init`` tracks a copy of the folder
(linked) without its ``init_joints.csv``, as a user's recording: the run finds its first
pose from the images (issue 23's target: frame 0 within 60 mm of the peer). ``--refine``
scores each run after ``markerless refine`` (the filter taken backwards, fused with it).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from _common import machine, without_init
from markerless.evaluate import evaluate_run
from markerless.io.joints_csv import read_joints_csv
from markerless.joints import JOINT_NAMES
from markerless.io.run import load_run
from markerless.refine import refine_run
from markerless.track import TrackConfig, track_sequence

_LAYOUT = Path("shared", "data", "real", "pose2sim-static")


def find_real_dir() -> Path | None:
    """The recording beside the checkout (the developer layout), or None."""
    for above in Path(__file__).resolve().parents[1].parents:
        if (above / _LAYOUT / "calibration.toml").is_file():
            return above / _LAYOUT
    return None


def real_table(seq: Path, seeds: list[int], no_init: bool = False, facing: str = "", refine: bool = False,
               out: Path | None = None) -> str:
    """Track ``seq`` once per seed (runs in ``out``, else a temporary folder) and return the Markdown table of
    their distances to the peer (module docstring), a row per seed and their mean."""
    _, peer = read_joints_csv(seq / "peer_manual.csv")
    lines = ["| seed | frame 0 (mm) | all frames (mm) | farthest joints (mm, all frames) | mean spread (mm) | "
             "precision | recall |", "|---|---|---|---|---|---|---|"]
    rows = []
    with tempfile.TemporaryDirectory(prefix="markerless-real-") as tmp:
        root = out or Path(tmp)
        tracked = without_init(seq, root / "without_init" / seq.name) if no_init else seq
        for seed in seeds:
            run = root / f"seed{seed}"
            track_sequence(tracked, run, TrackConfig(seed=seed, facing=facing), overwrite=True)
            if refine:
                run = refine_run(run, root / f"seed{seed}_refined", overwrite=True).out
            result = load_run(run)
            metrics = evaluate_run(run, seq)
            d = np.linalg.norm(result.joints3d - peer[result.frames], axis=-1)  # (F, J)
            per_joint = d.mean(axis=0)
            far = ", ".join(f"{JOINT_NAMES[j]} {per_joint[j]:.0f}" for j in np.argsort(-per_joint)[:3])
            rows.append((d[0].mean(), d.mean(), result.arrays["joint_spread_mm"].mean(), metrics.precision,
                         metrics.recall))
            lines.append(f"| {seed} | {d[0].mean():.1f} | {d.mean():.1f} | {far} | {rows[-1][2]:.0f} | "
                         f"{metrics.precision:.3f} | {metrics.recall:.3f} |")
    r = np.array(rows)
    sd = r.std(axis=0, ddof=1) if len(r) > 1 else np.zeros(r.shape[1])
    lines.append(f"| mean ± std | {r[:, 0].mean():.1f} ± {sd[0]:.1f} | {r[:, 1].mean():.1f} ± {sd[1]:.1f} | | "
                 f"{r[:, 2].mean():.0f} | {r[:, 3].mean():.3f} | {r[:, 4].mean():.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--real-dir", type=Path, default=None, help="the recording (default: ../shared/data/real/...)")
    parser.add_argument("--out", type=Path, default=None, help="where the runs go (default: a temporary folder)")
    parser.add_argument("--no-init", action="store_true", help="track without init_joints.csv (first pose searched)")
    parser.add_argument("--facing", default="", help="TrackConfig.facing for the search (the README: he faces -x)")
    parser.add_argument("--refine", action="store_true", help="score each run after `markerless refine`")
    args = parser.parse_args(argv)
    seq = args.real_dir or find_real_dir()
    if seq is None or not (seq / "calibration.toml").is_file():
        print("no real recording: pass --real-dir (shared/data/README.md)", file=sys.stderr)
        return 2
    facing = f", --facing {args.facing}" if args.facing else ""
    refined = ", refined (markerless refine)" if args.refine else ""
    print(f"{seq.name}, TrackConfig defaults{', no init_joints.csv' if args.no_init else ''}{facing}{refined}, "
          f"{machine()}\n", flush=True)
    print(real_table(seq, args.seeds, args.no_init, args.facing, args.refine, args.out), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
