"""markerless.refine: the passes fused with the forward run, on a real run and on a run that lost an arm."""

from __future__ import annotations

import shutil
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
from markerless.io.joints_csv import read_joints_csv
from markerless.io.run import load_run
from markerless.io.sequence import open_sequence
from markerless.joints import JOINT_INDEX as JI
from markerless.likelihood import make_likelihood
from markerless.mocap import motion_joints
from markerless.observe import iter_observations
from markerless.refine import refine_run
from markerless.smooth import smooth_run
from markerless.synth.gait import gait_motion
from markerless.synth.sequence import SynthSettings, synthesize
from markerless.track import TrackConfig, track_sequence

FRAMES = 16


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("seq") / "walk"
    joints = motion_joints(gait_motion(n_frames=FRAMES, fps=60.0))
    synthesize(joints, 60.0, out, default_rig(3), SynthSettings(masks="exact", seed=5), name="walk",
               rng=np.random.default_rng(5))
    return out


@pytest.fixture(scope="module")
def forward(seq, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("forward")
    track_sequence(seq, out, TrackConfig(coarse=40, fine=40))
    return out


def _whole_scores(seq: Path, run) -> np.ndarray:
    """(F,) each frame's estimate of ``run`` scored against the frame's whole foreground."""
    sequence = open_sequence(seq)
    config, _ = TrackConfig.from_toml(run.root / "run.toml")
    lik = make_likelihood(config.likelihood, run.model, sequence.rig.subset(list(run.views)),
                          config.likelihood_settings)
    obs = iter_observations(sequence, config.observe_params, list(run.views), 0, FRAMES)
    return np.array([lik(x[None], o).total[0] for x, (_, o) in zip(run.states, obs)])


def test_every_frame_scores_at_least_as_high_as_in_the_pass_before(seq, forward, tmp_path):
    one = load_run(refine_run(forward, tmp_path / "one", passes=1).out)
    assert one.arrays["refined_pass"][-1] == 0  # the backward pass starts from the forward run's last frame
    out = tmp_path / "refined"
    result = refine_run(forward, out)  # two passes: backwards, then forwards
    source, refined = load_run(forward), load_run(out)
    np.testing.assert_array_equal(refined.states[0], one.states[0])  # the second pass starts where the first ended
    which = refined.arrays["refined_pass"]
    kept = which == 0
    assert (result.n_frames, result.passes, result.n_from_forward) == (FRAMES, 2, kept.sum())
    assert (which == 1).any() and set(np.unique(which)) <= {0, 1, 2}
    np.testing.assert_array_equal(refined.states[kept], source.states[kept])
    assert kept[0]  # the start frame's pose is init_joints.csv's (TrackConfig.start_as_given): no pass replaces it
    scores = [_whole_scores(seq, run) for run in (source, one, refined)]
    assert (scores[1] >= scores[0] - 1e-9).all() and (scores[2] >= scores[1] - 1e-9).all()
    np.testing.assert_allclose(refined.joints3d, joint_positions(refined.model, refined.states))
    frames, joints = read_joints_csv(out / "joints3d.csv")
    np.testing.assert_array_equal(frames, source.frames)
    np.testing.assert_allclose(joints, refined.joints3d, atol=1e-3)
    spread = refined.arrays["joint_spread_frame_mm"]
    np.testing.assert_array_equal(spread[kept], source.arrays["joint_spread_frame_mm"][kept])
    assert np.isfinite(spread).all() and (refined.arrays["refine_n_evaluations"][~kept] > 0).all()
    doc = tomllib.loads((out / "run.toml").read_text())
    assert doc["config"] == tomllib.loads((forward / "run.toml").read_text())["config"]
    assert doc["refine"] == {"source": str(forward.resolve()), "passes": 2, "from_forward": int(kept.sum())}
    assert (out / "motion.bvh").is_file() and (out / "joint_spread.csv").is_file()
    assert evaluate_run(out, seq).frames == FRAMES  # later stages read it as any run
    again = refine_run(forward, tmp_path / "again")
    np.testing.assert_array_equal(load_run(again.out).states, refined.states)  # the same seed, bit for bit


def test_an_arm_the_forward_run_lost_early_is_carried_back_from_the_frames_after(seq, forward, tmp_path):
    """The forward run's right arm turned 1.2 rad off over its first 8 frames: the backward pass,
    tracking from the last frame, brings the arm there and wins on those frames."""
    lost = tmp_path / "lost"
    shutil.copytree(forward, lost)
    run = load_run(forward)
    states = run.states.copy()
    for name in ("r_shoulder_flex", "r_shoulder_abd"):
        states[:8, run.model.dof_index(name)] += 1.2
    np.savez(lost / "track.npz", **{**run.arrays, "states": states,
                                   "joints3d": joint_positions(run.model, states)})
    _, truth = read_joints_csv(seq / "groundtruth.csv")
    refine_run(lost, tmp_path / "refined", passes=1)
    refined = load_run(tmp_path / "refined")
    arm = [JI["r_elbow"], JI["r_wrist"]]
    before = np.linalg.norm(load_run(lost).joints3d[:8, arm] - truth[:8, arm], axis=-1).mean()
    after = np.linalg.norm(refined.joints3d[:8, arm] - truth[:8, arm], axis=-1).mean()
    assert after < 0.5 * before, (before, after)
    assert (refined.arrays["refined_pass"][:8] > 0).sum() >= 6  # a pass's estimate won there


def test_refusals_name_what_is_wrong(seq, forward, tmp_path):
    with pytest.raises(InputError, match="its own folder"):
        refine_run(forward, forward)
    for bad in (0, 1.5, True):
        with pytest.raises(InputError, match="1 or more") as err:
            refine_run(forward, tmp_path / "bad", passes=bad)
        assert err.value.field == "passes"
    out = tmp_path / "refined"
    refine_run(forward, out)
    with pytest.raises(InputError, match="--overwrite"):
        refine_run(forward, out)
    with pytest.raises(InputError, match="refined already"):
        refine_run(out, tmp_path / "twice")
    smooth_run(forward, tmp_path / "smoothed")
    with pytest.raises(InputError, match="smoothed already"):
        refine_run(tmp_path / "smoothed", tmp_path / "x")
    moved = tmp_path / "moved"
    shutil.copytree(forward, moved)
    (moved / "run.toml").write_text((forward / "run.toml").read_text().replace(str(seq.resolve()),
                                                                               str(tmp_path / "gone")))
    with pytest.raises(InputError, match="--sequence") as err:
        refine_run(moved, tmp_path / "y")
    assert err.value.field == "sequence"
    assert refine_run(moved, tmp_path / "y", sequence=seq).n_frames == FRAMES


def test_cli_writes_the_refined_run(forward, tmp_path):
    out = tmp_path / "cli"
    result = CliRunner().invoke(app, ["refine", str(forward), "--out", str(out), "--passes", "1"])
    assert result.exit_code == 0, result.output
    assert "1 pass, the forward run's estimate kept in" in " ".join(result.output.split())
    assert load_run(out).n_frames == FRAMES
