"""evaluate_run on tiny real runs: metrics.json fields, coarse overlap, the estimate's likelihood."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from markerless.cameras import default_rig
from markerless.errors import InputError
from markerless.evaluate import evaluate_run, load_track
from markerless.io.joints_csv import read_joints_csv
from markerless.joints import JOINT_NAMES
from markerless.metrics import mpjpe
from markerless.mocap import motion_joints
from markerless.synth.gait import gait_motion
from markerless.synth.sequence import SynthSettings, synthesize
from markerless.track import TrackConfig, track_sequence

FRAMES = 3
SMALL = dict(coarse=20, fine=20)


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("seq") / "walk"
    joints = motion_joints(gait_motion(n_frames=FRAMES, fps=60.0))
    synthesize(joints, 60.0, out, default_rig(1), SynthSettings(seed=5), name="walk", rng=np.random.default_rng(5))
    return out


@pytest.fixture(scope="module")
def hpf_run(seq, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("hpf")
    track_sequence(seq, out, TrackConfig(filter="hpf", **SMALL))
    return out


def test_metrics_json_has_every_field(seq, hpf_run):
    metrics = evaluate_run(hpf_run, seq)
    doc = json.loads((hpf_run / "metrics.json").read_text())
    assert doc == json.loads(json.dumps(metrics.to_dict()))
    assert doc["frames"] == FRAMES
    assert set(doc["per_joint_mm"]) == set(JOINT_NAMES)
    assert len(doc["per_frame_mm"]) == FRAMES and len(doc["per_frame_log_likelihood"]) == FRAMES
    assert set(doc["mpjpe_2d_px"]) == {"C1"}
    assert set(doc["precision_per_view"]) == {"C1"} and set(doc["recall_per_view"]) == {"C1"}
    for key in ("precision", "recall", "coarse_precision", "coarse_recall"):
        assert 0.0 < doc[key] <= 1.0, key
    assert doc["evaluations_per_frame"] > 0


def test_3d_error_matches_the_ground_truth_file(seq, hpf_run):
    metrics = evaluate_run(hpf_run, seq)
    _, truth = read_joints_csv(seq / "groundtruth.csv")
    per_frame = mpjpe(load_track(hpf_run)["joints3d"], truth)
    np.testing.assert_allclose(metrics.per_frame_mm, per_frame)
    assert metrics.mpjpe_mm == pytest.approx(per_frame.mean())


def test_estimate_likelihood_is_what_the_hierarchical_filter_scored(seq, hpf_run):
    # The hierarchical filter scores its own estimate with the run's likelihood:
    # the evaluation's rescoring must give the same numbers.
    metrics = evaluate_run(hpf_run, seq)
    np.testing.assert_allclose(metrics.per_frame_log_likelihood, load_track(hpf_run)["log_likelihood"], rtol=1e-12)


def test_coarse_overlap_equals_final_when_the_coarse_estimate_is_the_final(seq, hpf_run, tmp_path):
    out = tmp_path / "copy"
    out.mkdir()
    (out / "run.toml").write_text((hpf_run / "run.toml").read_text())
    track = load_track(hpf_run)
    track["diag_coarse_estimate"] = track["states"].copy()
    np.savez(out / "track.npz", **track)
    metrics = evaluate_run(out, seq)
    assert metrics.coarse_precision == metrics.precision
    assert metrics.coarse_recall == metrics.recall
    track["diag_coarse_estimate"] = track["states"][:1]
    np.savez(out / "track.npz", **track)
    with pytest.raises(InputError, match="diag_coarse_estimate"):
        evaluate_run(out, seq)


def test_condensation_has_no_coarse_fields_but_an_estimate_likelihood(seq, tmp_path):
    track_sequence(seq, tmp_path, TrackConfig(filter="condensation", particles=30))
    metrics = evaluate_run(tmp_path, seq)
    assert metrics.coarse_precision is None and metrics.coarse_recall is None
    assert np.isfinite(metrics.per_frame_log_likelihood).all()
    assert metrics.evaluations_per_frame == pytest.approx(30 + 1 / metrics.frames)  # and the start pose given, once
