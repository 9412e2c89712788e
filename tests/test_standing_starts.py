"""benchmarks/standing_starts.py: the tuning set of people standing still with their arms held out."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from standing_starts import ABDUCTIONS_DEG, FRAMES, SEED, standing_joints  # noqa: E402

from markerless.joints import JOINT_INDEX  # noqa: E402


def test_the_arms_rise_with_the_abduction_and_the_person_stands_still_on_the_floor():
    elevation = []
    for abduction in ABDUCTIONS_DEG:
        joints = standing_joints(abduction, np.random.default_rng(SEED + abduction))
        assert joints.shape == (FRAMES, 15, 3) and (joints == joints[0]).all()  # still
        assert np.isclose(joints[0, :, 2].min(), 75.0)  # the ankles on the floor
        arm = joints[0, JOINT_INDEX["l_wrist"]] - joints[0, JOINT_INDEX["l_shoulder"]]
        elevation.append(np.degrees(np.arctan2(arm[2], np.hypot(arm[0], arm[1]))))
    assert np.all(np.diff(elevation) > 0)  # 0° hangs down, 90° is near the horizontal
    assert elevation[0] < -60 and elevation[-1] > -25
