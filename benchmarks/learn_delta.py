"""Learn the per-degree-of-freedom step δ of a body model from CMU motion.

Dong & DeSouza (§2.1.1) set the quantisation step δ^i of each degree of freedom
from the statistics of training motion; δ is also the noise of the dynamics
(eq. 2, B = diag(δ)) and of the fine level (eq. 5, D = diag(δ)).  This script:

1. reads the training clips (CMU BVH, via :func:`markerless.mocap.load_motion_joints`,
   resampled to the tracking rate of 60 fps);
2. fits the body model (``--body``, default ``default``) to each clip: the subject's sizes on frame 0
   (:func:`markerless.body.fit.fit_subject`), then the pose of every frame
   (:func:`markerless.body.fit.fit_poses`);
3. learns δ = the standard deviation of the frame-to-frame changes of each degree
   of freedom, pooled over the clips (:func:`markerless.dynamics.learn_delta`,
   angles unwrapped, floored at 0.5° and 1 mm);
4. writes ``src/markerless/data/delta_<body>.toml`` (or ``--out``).

Run from the repository root::

    .venv/bin/python benchmarks/learn_delta.py [--body spine] [--clips 16_27 02_03 111_37] [--out FILE]

The training clips (walk with a turn, run, wave) are kept apart from the clips
used for evaluation (DESIGN.md §7: tune on one set, report on another).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from _common import MOCAP_MISSING, use_mocap_dir
from markerless.body import load_preset
from markerless.dynamics import format_delta, learn_delta_from_motions
from markerless.mocap import load_motion_joints, mocap_dir

TRAIN_CLIPS = ("16_27", "02_03", "111_37")
FPS = 60.0
DATA = Path(__file__).resolve().parents[1] / "src" / "markerless" / "data"


HEADER = """δ (quantisation / noise step) of the {model!r} body model, per degree of freedom:
the standard deviation of the frame-to-frame change of each degree of freedom at
{fps:g} fps, pooled over the CMU clips {clips} (each fitted with
fit_subject on frame 0 and fit_poses over its frames; angles unwrapped), floored
at 0.5 deg for rotations and 1 mm for translations.
Units as in the state: radians for rotations, mm for translations.
Written by: {command}"""


def clip_arguments(description: str, what: str) -> argparse.ArgumentParser:
    """The options of a script that learns ``what`` (``delta``, ``proportions``) of a body model from CMU clips."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--clips", nargs="+", default=list(TRAIN_CLIPS), help="CMU clip names (file stems)")
    parser.add_argument("--body", default="default", help="body-model preset (default: default)")
    parser.add_argument("--out", type=Path, default=None,
                        help=f"TOML file to write (default: src/markerless/data/{what}_<body>.toml)")
    parser.add_argument("--mocap-dir", type=Path, default=None,
                        help="folder of the CMU BVH clips (default: $MARKERLESS_MOCAP_DIR, else ../shared/data/mocap/cmu)")
    return parser


def clip_folder(args: argparse.Namespace) -> Path | None:
    """The folder of the clips that ``--mocap-dir`` or the defaults name; None (said on stderr) if there is none."""
    use_mocap_dir(args.mocap_dir)
    folder = mocap_dir()
    if folder is None:
        print(MOCAP_MISSING, file=sys.stderr)
    return folder


def main(argv: list[str] | None = None) -> int:
    args = clip_arguments(__doc__.split("\n\n")[0], "delta").parse_args(argv)
    folder = clip_folder(args)
    if folder is None:
        return 2
    model = load_preset(args.body)
    out = args.out or DATA / f"delta_{args.body}.toml"
    motions = []
    for clip in args.clips:
        joints, fps = load_motion_joints(folder / f"{clip}.bvh", fps=FPS)
        motions.append(joints)
        print(f"{clip}: {len(joints)} frames at {fps:g} fps")
    t0 = time.perf_counter()
    delta = learn_delta_from_motions(model, motions)
    print(f"fitted and learned in {time.perf_counter() - t0:.1f} s")
    command = "python benchmarks/learn_delta.py " + " ".join(["--body", args.body, "--clips", *args.clips])
    header = HEADER.format(model=model.name, fps=FPS, clips=", ".join(args.clips), command=command)
    out.write_text(format_delta(model, delta, header))
    print(f"wrote {out}")
    for name, rot, value in zip(model.dof_names, model.is_rotation, delta):
        print(f"  {name:18s} {math.degrees(value) if rot else value:8.3f} {'deg' if rot else 'mm'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
