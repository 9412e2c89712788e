"""Learn a body model's proportions from CMU motion: the second body the first-pose search sizes.

Without ``init_joints.csv`` the first pose is searched with the preset scaled to the
person's height, and again with the preset sized with the proportions this script
learns; the likelier pose wins (:func:`markerless.initialise.sized_bodies`). The presets'
proportions are those of their cones, not those of the 15 joints as
:func:`markerless.mocap.motion_joints` places them on a CMU skeleton (its pelvis, ``Hips``,
100 mm above the hips' centres, its neck where the clavicles branch): fitted to CMU joints,
the default preset's torso shrinks to 0.55 of the scaled preset's and its legs grow by
15-25 %. This script:

1. reads the training clips (the tuning set's 16_27, 02_03, 111_37: never the clips
   reported on, DESIGN.md §7);
2. fits the body model (``--body``) to frames 0, 10, 20, ... of each clip
   (:func:`markerless.body.fit.fit_subject`), each fit scaled to a standing height of
   1 (its rest pose, ankle to head top, :func:`markerless.body.kinematics.standing_height`);
3. writes the mean lengths and offsets, as fractions of the standing height, to
   ``src/markerless/data/proportions_<body>.toml`` (or ``--out``), which ``sized_bodies``
   reads (:func:`markerless.initialise.load_proportions`).

Run from the repository root::

    .venv/bin/python benchmarks/learn_proportions.py [--body default] [--clips 16_27 02_03 111_37]
"""

from __future__ import annotations

import numpy as np

from learn_delta import DATA, FPS, clip_arguments, clip_folder
from markerless.body import load_preset
from markerless.body.fit import fit_subject
from markerless.body.kinematics import standing_height
from markerless.mocap import load_motion_joints

EVERY = 10
"""Frames between two fitted frames of a clip."""


def main(argv: list[str] | None = None) -> int:
    args = clip_arguments(__doc__.split("\n\n")[0], "proportions").parse_args(argv)
    folder = clip_folder(args)
    if folder is None:
        return 2
    model = load_preset(args.body)
    lengths, offsets = [], []
    for clip in args.clips:
        joints, _ = load_motion_joints(folder / f"{clip}.bvh", fps=FPS)
        for f in range(0, len(joints), EVERY):
            fitted = fit_subject(model, joints[f]).model
            h = standing_height(fitted)
            lengths.append(np.array([p.length for p in fitted.parts]) / h)
            offsets.append(fitted.offsets / h)
        print(f"{clip}: {len(range(0, len(joints), EVERY))} frames fitted")
    length, offset = np.mean(lengths, axis=0), np.mean(offsets, axis=0)
    command = "python benchmarks/learn_proportions.py " + " ".join(["--body", args.body, "--clips", *args.clips])
    lines = [f"# Proportions of the {model.name!r} body model as fractions of its standing height, the mean of",
             f"# fit_subject on every {EVERY}th frame of the CMU clips {', '.join(args.clips)}.",
             "# length: each part's segment; offset: its proximal joint in the parent's frame (x, y, z).",
             f"# Written by: {command}", ""]
    for p, l_, o in zip(model.parts, length, offset):
        lines += [f"[{p.name}]", f"length = {l_:.6f}", f"offset = [{o[0]:.6f}, {o[1]:.6f}, {o[2]:.6f}]", ""]
    out = args.out or DATA / f"proportions_{args.body}.toml"
    out.write_text("\n".join(lines))
    print(f"wrote {out}")
    for p, l_, s in zip(model.parts, length, np.std(lengths, axis=0)):
        print(f"  {p.name:10s} {l_:.3f} ± {s:.3f} of the height")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
