"""A tuning set of standing starts: people who stand still with their arms held out, as recordings begin.

    python benchmarks/standing_starts.py                  # render them (once), print their folders
    python benchmarks/first_pose.py s_abd00 s_abd30 s_abd60 s_abd75 s_abd90 \\
        --root "$MARKERLESS_CACHE/standing" --frames 0 --seeds 0 1 2

Neither tuning set starts in an A- or T-pose (the CMU clips begin in motion, their wrists
60-85° below the shoulders), so neither can judge the first-pose search where a recording
begins with one, as the real recording in ``../shared/data/real/`` does (docs/tuning.md, "The
real T-pose found backwards"). Each sequence here is 20 frames of one person standing still,
the arms raised sideways by its abduction (0, 30, 60, 75 or 90°) with the elbows a little bent,
at a heading and place of its own, drawn by this project's renderer (its spine body, not the
tracker's rigid torso) with plates and no masks, so that the tracker subtracts the background as
from a user's recording, on ``default_rig(4)``. A tuning set: settings may be chosen here.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from make_sequences import cache_root
from markerless.body import joint_positions, load_preset
from markerless.cameras import default_rig
from markerless.synth.sequence import SynthSettings, synthesize

ABDUCTIONS_DEG = (0, 30, 60, 75, 90)
FRAMES = 20
SEED = 71000
"""Each sequence's own seed is this plus its abduction: heading, place, the person's shape and clothes."""


def standing_joints(abduction_deg: float, rng: np.random.Generator) -> np.ndarray:
    """(FRAMES, 15, 3) mm: the default model standing still, arms raised by ``abduction_deg``, elbows bent
    5-20°, at a heading drawn over 360° and a place within 400 mm of the rig's centre."""
    model = load_preset("default")
    x = model.rest_state()
    for side in ("l", "r"):
        x[model.dof_index(f"{side}_shoulder_abd")] = np.deg2rad(abduction_deg + rng.uniform(-5.0, 5.0))
        x[model.dof_index(f"{side}_elbow_flex")] = np.deg2rad(rng.uniform(5.0, 20.0))
    x[model.dof_index("root_yaw")] = rng.uniform(-np.pi, np.pi)
    x[model.dof_index("root_tx")], x[model.dof_index("root_ty")] = rng.uniform(-400.0, 400.0, size=2)
    x = model.clip(x)
    joints = joint_positions(model, x[None])[0]
    joints[:, 2] -= joints[:, 2].min() - 75.0  # the ankles 75 mm above the floor
    return np.repeat(joints[None], FRAMES, axis=0)


def ensure_standing(root: Path) -> list[Path]:
    """Render every sequence not yet in ``root``; their folders."""
    folders = []
    for abduction in ABDUCTIONS_DEG:
        folder = root / f"s_abd{abduction:02d}"
        if not (folder / "groundtruth.csv").is_file():
            rng = np.random.default_rng(SEED + abduction)
            synthesize(standing_joints(abduction, rng), 60.0, folder, default_rig(4),
                       SynthSettings(masks="none", plates=True, seed=SEED + abduction), name=folder.name, rng=rng,
                       overwrite=True)
        folders.append(folder)
    return folders


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=None, help="where they go (default: $MARKERLESS_CACHE/standing)")
    args = parser.parse_args(argv)
    for folder in ensure_standing(args.root or cache_root() / "standing"):
        print(folder)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
