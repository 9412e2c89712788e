"""The real recording end to end: ../shared/data/real/pose2sim-static (skipped where it is absent).

A man stands still in a T-pose, 4 calibrated 1080×1920 cameras, 11 frames, plates that
are not all clean (its README). Tracked from its ``init_joints.csv`` with its plates, a few
frames with fewer particles, so the suite stays fast; ``benchmarks/real.py`` tracks it all.
"""

from __future__ import annotations

import numpy as np

from markerless.evaluate import evaluate_run
from markerless.io.joints_csv import read_joints_csv, read_csv_table
from markerless.joints import JOINT_NAMES
from markerless.track import TrackConfig, track_sequence


def test_the_real_recording_tracks_near_the_peer_estimate(real_static, tmp_path):
    out = tmp_path / "out"
    result = track_sequence(real_static, out, TrackConfig(coarse=100, fine=150, stop=2))
    assert result.frames.tolist() == [0, 1] and np.isfinite(result.states).all()
    assert not (out / "learnt_plates").exists()  # every camera has its plate
    _, peer = read_joints_csv(real_static / "peer_manual.csv")
    distance = np.linalg.norm(result.joints3d - peer[:2], axis=-1)  # (2, 15) mm
    assert distance[0].mean() < 60.0, distance[0].round()  # issue 23: the first frame within 60 mm
    assert result.empty_views.tolist() == [0, 0]  # the man is found in every view
    frames, spread = read_csv_table(out / "joint_spread.csv", JOINT_NAMES)  # mm, one column per joint
    assert frames.tolist() == [0, 1] and (spread > 0).all()
    np.testing.assert_allclose(spread, result.joint_spread_mm, atol=5e-4)
    metrics = evaluate_run(out, real_static)  # no ground truth: the silhouettes only
    assert metrics.mpjpe_mm is None and 0.5 < metrics.precision <= 1.0 and 0.5 < metrics.recall <= 1.0
