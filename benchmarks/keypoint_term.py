"""The keypoint term of the likelihood, with and without, at equal evaluations (issue 23, item 3).

    # choose σ_k and w on the TUNING set (benchmarks/recipes.toml's tuning clips)
    python benchmarks/keypoint_term.py --tuning --frames 100 --settings '{}' \\
        '{"keypoints": true}' '{"keypoints": true, "keypoint_weight": 3}'
    # report on the test set, and on the unseen family (benchmarks/unseen.toml), seeds 0-2
    python benchmarks/keypoint_term.py --test --settings '{}' '{"keypoints": true}'
    python benchmarks/keypoint_term.py --family --seeds 0 1 2 --settings '{}' '{"keypoints": true}'

Each sequence is linked into a scratch folder with ``keypoints/<cam>/`` OpenPose files
made from its ground truth by :func:`markerless.synth.keypoints.write_keypoints`: 5 px
of noise, 10 % dropouts, 5 % left/right swaps per pair and view (issue 23's figures),
in the BODY_25 layout (no head top, as OpenPose). The detections are drawn from a
generator seeded by the sequence's name alone, so every setting and seed reads the same
files. The sequence's own ``init_joints.csv`` starts every run, so that the runs differ
only in the likelihood; with ``--no-init`` the folder has none, and each run starts from
the keypoints of its first frame, triangulated (what a user with a detector and no motion
capture has), and a last column gives those triangulated joints' error. Every setting (a
JSON object of ``TrackConfig`` fields over the defaults, on the four headline views) is
tracked with each seed; a Markdown table gives
per sequence the mean 3D error and the wrists' mean error of each setting (mean over the
seeds), then the means over sequences, the evaluations per frame and the first frame's
mean joint error.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from _common import chosen_sequences, linked_copy, machine, truth_errors
from markerless.io.joints_csv import read_joints_csv
from markerless.io.sequence import open_sequence
from markerless.joints import JOINT_INDEX
from markerless.synth.keypoints import write_keypoints
from markerless.track import TrackConfig, track_sequence

WRISTS = [JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"]]
CORRUPTION = dict(noise=5.0, dropout=0.10, swap=0.05)
"""Issue 23's synthetic detector: 5 px of noise, 10 % dropouts, 5 % left/right swaps."""


def with_keypoints(folder: Path, into: Path, frames: int | None, init: bool = True) -> Path:
    """``folder`` linked into ``into`` with synthetic keypoint files of its ground truth added
    (and without its ``init_joints.csv`` unless ``init``)."""
    linked_copy(folder, into, leave=("keypoints",) if init else ("keypoints", "init_joints.csv"))
    seq = open_sequence(into)
    gt_frames, truth = read_joints_csv(folder / "groundtruth.csv")
    n = len(gt_frames) if frames is None else min(frames, len(gt_frames))
    seed = int.from_bytes(hashlib.sha256(folder.name.encode()).digest()[:8], "little")
    write_keypoints(into, seq.rig, seq.camera_names, gt_frames[:n], truth[:n], np.random.default_rng(seed),
                    **CORRUPTION)
    return into


def score(out: Path, folder: Path) -> tuple[float, float, float, float]:
    """(mean 3D error, wrists' mean error, evaluations per frame, first frame's error) of a finished run."""
    err = truth_errors(folder, *read_joints_csv(out / "joints3d.csv"))  # (F, J)
    evaluations = np.load(out / "track.npz")["n_evaluations"]
    return float(err.mean()), float(err[:, WRISTS].mean()), float(np.mean(evaluations)), float(err[0].mean())


def triangulated_error(linked: Path, folder: Path, views: tuple[str, ...]) -> float:
    """Mean error (mm) of the joints triangulated from the first frame's keypoints, against the truth,
    over the joints found (BODY_25 has no head top)."""
    from markerless.triangulate import triangulate_sequence_frame

    tri = triangulate_sequence_frame(open_sequence(linked), 0, list(views))
    return float(np.nanmean(truth_errors(folder, [0], tri.joints[None])))


def keypoint_table(seqs: list[tuple[str, Path, tuple[str, ...]]], settings: list[dict], seeds: list[int],
                   frames: int | None = None, no_init: bool = False, log=lambda line: None) -> tuple[str, np.ndarray]:
    """Track every (name, folder, views) of ``seqs`` with each of ``settings`` and seed, given synthetic keypoints
    (module docstring): the Markdown table, and (S, K, 4) the mean over seeds of :func:`score` per sequence and
    setting. ``log`` receives each sequence's row as it is done."""
    head = " | ".join(f"{json.dumps(s)} mean / wrists mm" for s in settings)
    tri_head = " triangulated frame 0, mm |" if no_init else ""
    lines = [f"| sequence | {head} |{tri_head}", f"|---|{'---|' * (len(settings) + bool(tri_head))}"]
    table = np.zeros((len(seqs), len(settings), 4))
    with tempfile.TemporaryDirectory(prefix="markerless-kp-") as tmp:
        for i, (name, folder, views) in enumerate(seqs):
            linked = with_keypoints(folder, Path(tmp) / name, frames, init=not no_init)
            for k, extra in enumerate(settings):
                runs = []
                for seed in seeds:
                    out = Path(tmp) / "runs" / f"{name}_{k}_{seed}"
                    config = replace(TrackConfig(views=views, seed=seed, stop=frames), **extra)
                    track_sequence(linked, out, config)
                    runs.append(score(out, folder))
                table[i, k] = np.mean(runs, axis=0)
            cells = " | ".join(f"{m:.1f} / {w:.1f}" for m, w, *_ in table[i])
            tri = f" {triangulated_error(linked, folder, views):.1f} |" if no_init else ""
            lines.append(f"| {name} | {cells} |{tri}")
            log(lines[-1])
    mean = table.mean(axis=0)
    lines += [f"| **mean** | {' | '.join(f'**{m:.1f} / {w:.1f}**' for m, w, *_ in mean)} |",
              f"| evaluations per frame | {' | '.join(f'{e:.0f}' for _, _, e, _ in mean)} |",
              f"| first frame, mean (max) over sequences | "
              f"{' | '.join(f'{a:.1f} ({b:.1f})' for a, b in zip(mean[:, 3], table[:, :, 3].max(axis=0)))} |"]
    return "\n".join(lines) + "\n", table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--settings", nargs="+", default=["{}", '{"keypoints": true}'],
                        help="JSON objects of TrackConfig fields over the defaults")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--frames", type=int, default=None, help="track only the first frames")
    parser.add_argument("--tuning", action="store_true", help="the tuning set (else the unseen family)")
    parser.add_argument("--test", action="store_true", help="the test set (else the unseen family)")
    parser.add_argument("--family", action="store_true", help="every sequence of the unseen family")
    parser.add_argument("--no-init", action="store_true",
                        help="without init_joints.csv: the run starts from the triangulated keypoints")
    parser.add_argument("only", nargs="*", default=[], help="unseen sequences by name")
    args = parser.parse_args(argv)
    settings = [json.loads(s) for s in args.settings]
    seqs = chosen_sequences(args.tuning, args.test, args.family, args.only)
    print(f"{'tuning set' if args.tuning else 'test set' if args.test else 'unseen family'}, seeds {args.seeds}, "
          f"{'all' if args.frames is None else args.frames} frames, keypoints {CORRUPTION}, {machine()}\n",
          flush=True)
    text, _ = keypoint_table(seqs, settings, args.seeds, args.frames, args.no_init,
                             log=lambda line: print(line, file=sys.stderr, flush=True))  # progress
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
