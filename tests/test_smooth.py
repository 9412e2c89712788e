"""markerless.smooth: the zero-phase low-pass on known signals, and `markerless smooth` on a real run."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from markerless.body import joint_positions
from markerless.cameras import default_rig
from markerless.cli import app
from markerless.errors import InputError
from markerless.evaluate import evaluate_run
from markerless.io.joints_csv import read_csv_table, read_joints_csv
from markerless.io.run import load_run
from markerless.mocap import motion_joints
from markerless.smooth import lowpass_states, min_frames, smooth_run
from markerless.synth.gait import gait_motion
from markerless.synth.sequence import SynthSettings, synthesize
from markerless.track import TrackConfig, track_sequence

FPS = 60.0
FRAMES = 14


def _signal(F=600):
    t = np.arange(F) / FPS
    slow = np.sin(2 * np.pi * 0.5 * t)  # (F,) well below the cut-off
    fast = 0.2 * np.sin(2 * np.pi * 20.0 * t)  # (F,) far above it
    return slow, fast


def test_keeps_slow_motion_and_removes_fast_jitter_without_lag():
    slow, fast = _signal()
    out = lowpass_states((slow + fast)[:, None], FPS, 4.0, is_rotation=[False])[:, 0]
    inner = slice(60, -60)  # away from the ends
    assert np.abs(out[inner] - slow[inner]).max() < 2e-3  # 0.5 Hz kept, 20 Hz gone, no phase lag
    residual = lowpass_states(fast[:, None], FPS, 4.0, is_rotation=[False])[inner, 0]
    assert np.abs(residual).max() < 1e-3 * 0.2 * 5  # 20 Hz attenuated by more than 99.5 %


def test_constant_and_linear_motion_pass_unchanged():
    F = 50
    X = np.stack([np.full(F, 930.0), 12.0 * np.arange(F) - 300.0], axis=1)  # (F, 2) mm
    np.testing.assert_allclose(lowpass_states(X, FPS, 4.0, is_rotation=[False, False]), X, atol=1e-9)


def test_a_rotation_crossing_pi_is_unwrapped_not_averaged_through_zero():
    F = 120
    yaw = np.linspace(np.pi - 0.5, np.pi + 0.5, F)  # a steady turn through +pi
    wrapped = (yaw + np.pi) % (2 * np.pi) - np.pi  # jumps from +pi to -pi half-way
    out = lowpass_states(wrapped[:, None], FPS, 4.0, is_rotation=[True])[:, 0]
    np.testing.assert_allclose(out, yaw - (yaw[0] - wrapped[0]), atol=1e-6)


def test_result_stays_within_the_limits():
    F = 100
    x = np.where(np.arange(F) % 20 < 10, 0.0, 2.6)  # a square wave at the upper limit: overshoots
    out = lowpass_states(x[:, None], FPS, 4.0, is_rotation=[True], lower=[0.0], upper=[2.6])[:, 0]
    assert out.min() >= 0.0 and out.max() <= 2.6
    free = lowpass_states(x[:, None], FPS, 4.0, is_rotation=[True])[:, 0]
    assert free.max() > 2.6 and free.min() < 0.0  # without limits it would overshoot


@pytest.mark.parametrize("kwargs,field", [
    (dict(cutoff_hz=30.0), "cutoff"),  # at the Nyquist rate
    (dict(cutoff_hz=0.0), "cutoff"),
    (dict(fps=0.0), "fps"),
    (dict(order=0), "order"),
])
def test_bad_settings_name_the_field(kwargs, field):
    args = dict(fps=FPS, cutoff_hz=4.0, order=2) | kwargs
    with pytest.raises(InputError) as err:
        lowpass_states(np.zeros((50, 1)), is_rotation=[False], **args)
    assert err.value.field == field


def test_too_few_frames_and_non_finite_states_are_refused():
    with pytest.raises(InputError, match=f"at least {min_frames(2)} frames"):
        lowpass_states(np.zeros((min_frames(2) - 1, 1)), FPS, 4.0, is_rotation=[False])
    lowpass_states(np.zeros((min_frames(2), 1)), FPS, 4.0, is_rotation=[False])  # the fewest it takes
    with pytest.raises(InputError, match="non-finite"):
        lowpass_states(np.full((50, 1), np.nan), FPS, 4.0, is_rotation=[False])


# ------------------------------------------------------------------ a real run


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("seq") / "walk"
    joints = motion_joints(gait_motion(n_frames=FRAMES, fps=FPS))
    synthesize(joints, FPS, out, default_rig(1), SynthSettings(seed=5), name="walk", rng=np.random.default_rng(5))
    return out


@pytest.fixture(scope="module")
def raw(seq, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("raw")
    track_sequence(seq, out, TrackConfig(coarse=20, fine=20))
    return out


def test_smoothed_run_is_a_run_folder_of_the_same_layout(seq, raw, tmp_path):
    out = tmp_path / "smoothed"
    result = smooth_run(raw, out, cutoff_hz=4.0)
    assert (result.n_frames, result.fps, result.fps_source) == (FRAMES, FPS, "track.npz")
    source, smoothed = load_run(raw), load_run(out)
    model = smoothed.model
    expected = lowpass_states(source.states, FPS, 4.0, is_rotation=model.is_rotation,
                              lower=model.lower, upper=model.upper)
    np.testing.assert_array_equal(smoothed.states, expected)
    np.testing.assert_allclose(smoothed.joints3d, joint_positions(model, expected))
    np.testing.assert_array_equal(smoothed.frames, source.frames)
    np.testing.assert_array_equal(smoothed.log_likelihood, source.log_likelihood)  # the filter's, as reported
    frames, joints = read_joints_csv(out / "joints3d.csv")
    np.testing.assert_array_equal(frames, source.frames)
    np.testing.assert_allclose(joints, smoothed.joints3d, atol=1e-3)
    frames, angles = read_csv_table(out / "angles.csv", model.dof_names)
    np.testing.assert_allclose(angles, np.where(model.is_rotation, np.rad2deg(expected), expected), atol=1e-3)
    assert (out / "motion.bvh").is_file()
    doc = tomllib.loads((out / "run.toml").read_text())
    assert doc["config"] == tomllib.loads((raw / "run.toml").read_text())["config"]
    assert doc["smoothing"] == {"source": str(raw.resolve()), "cutoff_hz": 4.0, "order": 2, "fps": FPS}
    metrics = evaluate_run(out, seq)  # every later stage reads it as it reads any run
    assert metrics.frames == FRAMES
    assert np.isfinite(metrics.estimate_log_likelihood)


def test_the_raw_run_is_never_overwritten(raw, tmp_path):
    with pytest.raises(InputError, match="its own folder"):
        smooth_run(raw, raw)
    out = tmp_path / "smoothed"
    smooth_run(raw, out)
    with pytest.raises(InputError, match="--overwrite"):
        smooth_run(raw, out)
    smooth_run(raw, out, cutoff_hz=6.0, overwrite=True)
    assert load_run(out).arrays["smoothing_cutoff_hz"] == 6.0
    with pytest.raises(InputError, match="smoothed already"):
        smooth_run(out, tmp_path / "twice")
    assert not (tmp_path / "twice" / "joints3d.csv").exists()  # refused before anything was written


def test_rate_comes_from_the_argument_or_the_sequence(raw, seq, tmp_path):
    assert smooth_run(raw, tmp_path / "a", fps=120.0).fps_source == "argument"
    old = tmp_path / "old"  # a run folder from before track.npz stored the rate
    old.mkdir()
    with np.load(raw / "track.npz") as npz:
        np.savez(old / "track.npz", **{k: npz[k] for k in npz.files if k != "fps"})
    (old / "run.toml").write_text((raw / "run.toml").read_text())
    assert smooth_run(old, tmp_path / "b").fps_source == f"sequence {seq.resolve()}"
    text = (raw / "run.toml").read_text().replace(str(seq.resolve()), str(tmp_path / "gone"))
    (old / "run.toml").write_text(text)
    with pytest.raises(InputError, match="frame rate is unknown"):
        smooth_run(old, tmp_path / "c")


def test_cli_writes_the_smoothed_run(raw, tmp_path):
    out = tmp_path / "cli"
    result = CliRunner().invoke(app, ["smooth", str(raw), "--out", str(out), "--cutoff", "5"])
    assert result.exit_code == 0, result.output
    assert "frames low-passed at 5 Hz" in " ".join(result.output.split())
    assert load_run(out).arrays["smoothing_cutoff_hz"] == 5.0
    bad = CliRunner().invoke(app, ["smooth", str(raw), "--out", str(tmp_path / "x"), "--cutoff", "40"])
    assert bad.exit_code != 0 and "cut-off" in bad.output


def test_a_run_with_a_gap_in_its_frames_is_refused(raw, tmp_path):
    gappy = tmp_path / "gappy"
    gappy.mkdir()
    with np.load(raw / "track.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["frames"] = np.concatenate([arrays["frames"][:5], arrays["frames"][5:] + 10])
    np.savez(gappy / "track.npz", **arrays)
    (gappy / "run.toml").write_text((raw / "run.toml").read_text())
    with pytest.raises(InputError, match="not consecutive \\(4 is followed by 15\\)"):
        smooth_run(gappy, tmp_path / "out")
