"""The first pose from the images: the visual hull, the search, the run's start and ``markerless init``."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from markerless.body import joint_positions, load_preset
from markerless.body.fit import fit_pose
from markerless.body.kinematics import standing_height
from markerless.cameras import default_rig
from markerless.cli import app
from markerless.config import TrackConfig
from markerless.dynamics import load_delta
from markerless.errors import InputError
from markerless.first_pose import FirstPose, check_init_joints, facing_direction, find_first_poses, first_poses
from markerless.initialise import (
    InitSettings,
    calibration_poses,
    coronal_twin,
    load_proportions,
    locate_person,
    prior_states,
    search_groups,
    search_pose,
    sized_bodies,
    sized_model,
)
from markerless.io.joints_csv import read_csv_table, read_joints_csv, write_joints_csv
from markerless.io.sequence import open_sequence
from markerless.joints import JOINT_INDEX
from markerless.mocap import motion_joints
from markerless.outline import render_silhouettes
from markerless.scoring import LikelihoodResult
from markerless.synth.gait import gait_motion
from markerless.synth.sequence import SynthSettings, synthesize
from markerless.track import likeliest_start, settled_start, track_sequence

SMALL = dict(coarse=40, fine=40, checkpoint_every=3)
QUICK = InitSettings(headings=8, seeds=4, layers=3, particles=60, limb_draws=40, limb_rounds=1)


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    """Four views of a short walk with plates and exact masks."""
    out = tmp_path_factory.mktemp("seq") / "walk"
    joints = motion_joints(gait_motion(n_frames=20, fps=60.0))
    synthesize(joints, 60.0, out, default_rig(4), SynthSettings(masks="exact", seed=5), name="walk",
               rng=np.random.default_rng(5))
    return out


def _posed(model, heading: float, xy=(300.0, -200.0)) -> np.ndarray:
    """A T-pose of ``model`` standing at ``xy`` facing ``heading`` (D,)."""
    x = calibration_poses(model)[2].copy()
    x[model.dof_index("root_tx")], x[model.dof_index("root_ty")] = xy
    x[model.dof_index("root_yaw")] = heading
    x[model.dof_index("root_tz")] = 0.0
    low = joint_positions(model, x[None])[0][[JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]], 2].min()
    x[model.dof_index("root_tz")] = 70.0 - low
    return x


def test_the_hull_finds_a_person_where_he_stands():
    model = load_preset("default")
    rig = default_rig(4)
    x = _posed(model, 0.7)
    masks = render_silhouettes(model, x, rig)
    blob = locate_person(rig, masks)
    joints = joint_positions(model, x[None])[0]
    assert np.hypot(*(blob.centre[:2] - joints[JOINT_INDEX["pelvis"], :2])) < 60.0
    assert abs(blob.top - joints[JOINT_INDEX["head"], 2]) < 80.0  # the cone's top, not the joint, tops the hull


def test_the_hull_needs_two_views_and_a_person():
    rig = default_rig(4)
    with pytest.raises(InputError, match="at least 2 views"):
        locate_person(rig.subset(["C1"]), np.ones((1, 480, 640), bool))
    with pytest.raises(InputError, match="no person found"):
        locate_person(rig, np.zeros((4, 480, 640), bool), frame=7)


def test_sized_model_stands_as_tall_as_asked():
    model = sized_model(load_preset("default"), 1500.0)
    assert standing_height(model) == pytest.approx(0.961 * 1500.0)


def test_the_search_sizes_two_bodies_where_mocap_proportions_ship():
    """The default preset ships the proportions of the joints on CMU skeletons, learnt from the tuning
    clips: as tall as the preset sized alike, with a shorter torso (pelvis to neck) and longer shins, and
    the same radii. A preset without them (spine) is sized once."""
    preset = load_preset("default")
    lengths, offsets = load_proportions(preset)
    assert lengths.shape == (preset.K,) and offsets.shape == (preset.K, 3)
    bodies = sized_bodies(preset, 1500.0)
    assert list(bodies) == ["preset", "mocap"]
    own, mocap = bodies["preset"], bodies["mocap"]
    assert standing_height(mocap) == pytest.approx(standing_height(own))
    part = {p.name: k for k, p in enumerate(preset.parts)}
    assert mocap.parts[part["torso"]].length < 0.6 * own.parts[part["torso"]].length
    assert mocap.parts[part["l_shin"]].length > 1.15 * own.parts[part["l_shin"]].length
    np.testing.assert_array_equal([p.radius for p in mocap.parts], [p.radius for p in own.parts])
    assert list(sized_bodies(load_preset("spine"), 1500.0)) == ["preset"]


def test_the_limb_groups_add_each_forearm_with_its_upper_arms_twist():
    model = load_preset("default")
    groups = search_groups(model, ("l_uarm",))
    names = [[model.dof_names[i] for i in np.flatnonzero(g)] for g in groups]
    assert names == [["l_shoulder_flex", "l_shoulder_abd", "l_shoulder_rot", "l_elbow_flex"],
                     ["l_shoulder_rot", "l_elbow_flex"]]


def test_the_prior_stands_at_the_origin_facing_ahead():
    model = load_preset("default")
    prior = prior_states(model, n_gait=10, per_clip=10)
    assert prior.shape == (3 + 10, model.D)
    for name in ("root_tx", "root_ty", "root_tz", "root_yaw"):
        assert np.all(prior[:, model.dof_index(name)] == 0.0)
    assert np.rad2deg(prior[2, model.dof_index("l_shoulder_abd")]) == pytest.approx(90.0)


def test_the_search_finds_heading_and_raised_arms_on_any_score():
    """The search machinery alone, on a score that only knows where the target's joints are."""
    model = load_preset("default")
    target = joint_positions(model, _posed(model, 2.2)[None])[0]

    def score(states):
        err = ((joint_positions(model, states) - target) ** 2).sum(axis=-1)  # (N, J)
        parts = np.zeros((len(states), model.K))
        parts[:, 0] = -err.sum(axis=1) / (2 * 40.0**2)
        return LikelihoodResult(total=parts.sum(axis=1), parts=parts)

    prior = prior_states(model, n_gait=8, per_clip=8)[[0, 1, 5]]  # no T-pose among them
    found = search_pose(score, model, prior, np.r_[300.0, -200.0, 900.0], np.random.default_rng(0),
                        InitSettings(headings=8, seeds=3, layers=4, particles=80, limb_draws=80, limb_rounds=2))
    err = np.linalg.norm(joint_positions(model, found.state[None])[0] - target, axis=1)
    assert err.mean() < 40.0
    assert found.sector_scores[0] == found.log_likelihood == max(found.sector_scores)


def test_the_twin_faces_the_other_way_with_the_same_joints_relabelled():
    """A T-pose's twin stands where it stood, turned by 180°: its left wrist is where the right one was."""
    model = load_preset("default")
    x = _posed(model, 0.7)
    x[model.dof_index("r_elbow_flex")] = 0.6
    twin = coronal_twin(model, x)
    yaw = model.dof_index("root_yaw")
    assert np.cos(twin[yaw] - x[yaw]) == pytest.approx(-1.0, abs=0.02)
    joints, twin_joints = joint_positions(model, np.stack([x, twin]))
    facing = np.r_[np.cos(x[yaw]), np.sin(x[yaw]), 0.0]
    lw, rw = JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"]
    lateral = lambda p: p - (p @ facing) * facing  # noqa: E731  the coronal plane's coordinates
    np.testing.assert_allclose(lateral(twin_joints[lw] - joints[0]), lateral(joints[rw] - joints[0]), atol=15.0)
    np.testing.assert_allclose(twin_joints[0], joints[0], atol=15.0)


def test_travel_picks_the_heading_that_walks_forwards():
    model = load_preset("default")
    # A score that cannot tell front from back: it sees only the joints' heights and the pelvis.
    target = joint_positions(model, _posed(model, 0.0)[None])[0]

    def score(states):
        j = joint_positions(model, states)
        err = (j[..., 2] - target[:, 2]) ** 2 + ((j[:, 0, :2] - target[0, :2]) ** 2).sum(-1)[:, None]
        parts = np.zeros((len(states), model.K))
        parts[:, 0] = -err.sum(axis=1) / (2 * 40.0**2)
        return LikelihoodResult(total=parts.sum(axis=1), parts=parts)

    prior = calibration_poses(model)
    for travel in (np.r_[1.0, 0.0], np.r_[-1.0, 0.0]):
        found = search_pose(score, model, prior, np.r_[300.0, -200.0, 900.0], np.random.default_rng(1), QUICK, travel)
        yaw = found.state[model.dof_index("root_yaw")]
        assert np.cos(yaw) * travel[0] > 0


def test_a_facing_hint_is_a_camera_an_axis_or_degrees():
    rig = default_rig(4)
    person = np.array([0.0, 0.0, 900.0])
    np.testing.assert_allclose(facing_direction("-x", rig, person), [-1.0, 0.0])
    np.testing.assert_allclose(facing_direction("90", rig, person), [0.0, 1.0], atol=1e-12)
    towards = rig.centers[0, :2] / np.linalg.norm(rig.centers[0, :2])
    np.testing.assert_allclose(facing_direction("C1", rig, person), towards)
    assert facing_direction("", rig, person) is None
    assert facing_direction("C1", rig, None) is None  # checked only, with no person to face from
    with pytest.raises(InputError, match="stands above the person") as err:
        facing_direction("C1", rig, rig.centers[0] - [0.0, 0.0, 2000.0])
    assert err.value.field == "facing"
    for bad in ("C9", "north", "nan"):
        with pytest.raises(InputError, match="C1, C2, C3, C4|finite") as err:
            facing_direction(bad, rig, person)
        assert err.value.field == "facing"


def test_init_joints_in_metres_or_out_of_view_are_named_errors(tmp_path):
    rig = default_rig(4)
    joints = joint_positions(load_preset("default"), _posed(load_preset("default"), 0.0)[None])[0]
    check_init_joints(joints, rig, tmp_path / "init_joints.csv", 0)  # fine
    with pytest.raises(InputError, match="metres"):
        check_init_joints(joints / 1000.0, rig, tmp_path / "init_joints.csv", 0)
    with pytest.raises(InputError, match="no camera sees the pelvis"):
        check_init_joints(joints + [0.0, 0.0, -20000.0], rig, tmp_path / "init_joints.csv", 0)


def test_the_run_starts_at_its_start_frame(seq, tmp_path):
    """--start N takes the file's row for frame N, and searches where the file has none."""
    sequence = open_sequence(seq)
    _, truth = read_joints_csv(seq / "groundtruth.csv")
    folder = tmp_path / "seq"
    import shutil

    shutil.copytree(seq, folder)
    write_joints_csv(folder / "init_joints.csv", truth[[0, 10]], [0, 10])
    sequence = open_sequence(folder)
    [pose] = first_poses(sequence, TrackConfig(start=10), sequence.camera_names)
    assert pose.source == "file" and pose.frame == 10
    np.testing.assert_array_equal(pose.joints, truth[10])
    write_joints_csv(folder / "init_joints.csv", truth[[0]], [0])
    poses = first_poses(open_sequence(folder), TrackConfig(start=10), sequence.camera_names)
    assert [p.proportions for p in poses] in (["preset", "mocap"], ["mocap", "preset"])  # one per body, the best first
    assert all(p.source == "search" and p.frame == 10 and 0 < p.confidence <= 1 for p in poses)


def test_track_without_init_joints_finds_the_first_pose(seq, tmp_path):
    folder = tmp_path / "seq"
    import shutil

    shutil.copytree(seq, folder)
    (folder / "init_joints.csv").unlink()
    said = []
    out = tmp_path / "out"
    result = track_sequence(folder, out, TrackConfig(**SMALL, stop=6), say=said.append)
    assert len(said) == 1 and "found the first pose from the images" in said[0]
    with np.load(out / "track.npz") as npz:
        assert str(npz["init_source"]) == "search" and int(npz["init_frame"]) == 0
        assert 0 < float(npz["init_confidence"]) <= 1
    assert "proportions" in said[0]
    frames, joints = read_joints_csv(out / "first_pose.csv")
    assert frames.tolist() == [0] and np.isfinite(joints).all()
    _, conf = read_csv_table(out / "first_pose.csv", ["confidence"])
    assert conf[0, 0] == pytest.approx(float(np.load(out / "track.npz")["init_confidence"]))
    _, truth = read_joints_csv(folder / "groundtruth.csv")
    assert np.linalg.norm(result.joints3d - truth[:6], axis=2).mean() < 150.0  # a walker found, not a lost one
    # the same seed finds the same first pose, and tracks the same
    again = track_sequence(folder, tmp_path / "again", TrackConfig(**SMALL, stop=6))
    np.testing.assert_array_equal(again.joints3d, result.joints3d)


def test_the_start_is_the_body_the_shape_fits_frames_find_likelier(seq):
    """Of two first poses, the one with the person's own proportions wins over the shape fit's frames,
    whichever comes first; with nothing fitted the first stays."""
    sequence = open_sequence(seq)
    _, truth = read_joints_csv(seq / "groundtruth.csv")
    model = load_preset("default")
    true_pose = FirstPose(frame=0, joints=truth[0], source="search", proportions="true")
    pelvis = truth[0, JOINT_INDEX["pelvis"]]
    squat = FirstPose(frame=0, joints=pelvis + 0.75 * (truth[0] - pelvis), source="search", proportions="small")
    delta = load_delta(model)
    config = TrackConfig(**SMALL, shape_frames=3)
    for poses in ([squat, true_pose], [true_pose, squat]):
        start = likeliest_start(sequence, sequence.camera_names, config, poses, delta)
        assert start.pose is true_pose and np.isfinite(start.fit_log_likelihood)
        assert start.state.shape == (start.model.D,) and start.radius_factor.shape == (start.model.K,)
    nothing = likeliest_start(sequence, sequence.camera_names, replace(config, shape_frames=0), [squat, true_pose],
                              delta)
    assert nothing.pose is squat and np.isnan(nothing.fit_log_likelihood)


def test_a_found_first_pose_settles_over_the_first_frames(seq):
    """A searched pose with the right arm raised off the body, tracked forward and back over the shape
    fit's frames, has the wrist back near the truth at its own frame; a pose from a file is kept as it is."""
    sequence = open_sequence(seq)
    _, truth = read_joints_csv(seq / "groundtruth.csv")
    model = load_preset("default")
    # the filter at its defaults (a small one wanders), the mismatch term at the 200 pixels this scene was made
    # for: at the default 800 the settled pose scores higher at frame 0 with the wrist farther (457 mm), a case
    # docs/tuning.md ("More pixels for the mismatch term") records
    config = TrackConfig(shape_frames=6, n_coverage=200)
    delta = load_delta(model)
    true_start = likeliest_start(sequence, sequence.camera_names, config,
                                 [FirstPose(frame=0, joints=truth[0], source="search")], delta)
    x = true_start.state.copy()
    x[true_start.model.dof_index("r_shoulder_abd")] += 0.6  # the right arm raised off the body
    joints = joint_positions(true_start.model, x[None])[0]
    found = replace(true_start, state=x, pose=replace(true_start.pose, joints=joints))
    settled = settled_start(sequence, sequence.camera_names, config, found, delta)
    wrist = JOINT_INDEX["r_wrist"]
    error = {name: np.linalg.norm(start.pose.joints[wrist] - truth[0, wrist]) for name, start in
             (("found", found), ("settled", settled))}
    assert error["found"] > 300 and error["settled"] < 0.4 * error["found"], error
    np.testing.assert_allclose(settled.pose.joints, joint_positions(settled.model, settled.state[None])[0])
    given = replace(found, pose=replace(found.pose, source="file"))
    assert settled_start(sequence, sequence.camera_names, config, given, delta) is given


def test_markerless_init_writes_the_pose_and_an_overlay(seq, tmp_path):
    runner = CliRunner()
    target = tmp_path / "init.csv"
    res = runner.invoke(app, ["init", str(seq), "--frame", "3", "--out", str(target)])
    assert res.exit_code == 0, res.output
    frames, joints = read_joints_csv(target)
    assert frames.tolist() == [3] and joints.shape == (1, 15, 3)
    assert (tmp_path / "init_overlay.png").stat().st_size > 1000
    assert "silhouette agreement" in res.output
    again = runner.invoke(app, ["init", str(seq), "--out", str(target)])
    assert again.exit_code != 0 and "--force" in again.output
    past = runner.invoke(app, ["init", str(seq), "--frame", "99", "--out", str(tmp_path / "x.csv")])
    assert past.exit_code != 0 and "20 frames" in past.output
    bad = runner.invoke(app, ["init", str(seq), "--facing", "north", "--out", str(tmp_path / "x.csv")])
    assert bad.exit_code != 0 and "facing" in bad.output


def test_the_facing_hint_turns_the_search_against_the_walk(seq, tmp_path):
    """Told that the walker faces back along his walk, the search obeys the hint over the travel."""
    _, truth = read_joints_csv(seq / "groundtruth.csv")
    walk = truth[10, JOINT_INDEX["pelvis"], :2] - truth[0, JOINT_INDEX["pelvis"], :2]
    back = -walk / np.linalg.norm(walk)
    hint = f"{np.degrees(np.arctan2(back[1], back[0])):.1f}"
    res = CliRunner().invoke(app, ["init", str(seq), "--facing", hint, "--out", str(tmp_path / "init.csv")])
    assert res.exit_code == 0, res.output
    assert "facing the other way" not in res.output  # told, it is never ambiguous
    joints = read_joints_csv(tmp_path / "init.csv")[1][0]
    left = joints[JOINT_INDEX["l_hip"], :2] - joints[JOINT_INDEX["r_hip"], :2]
    assert np.dot([left[1], -left[0]], back) > 0  # facing = left turned by -90°


@pytest.fixture(scope="module")
def jump(tmp_path_factory) -> Path:
    """A walk whose person jumps 0.7 m sideways at frame 20 (a cut in the video)."""
    out = tmp_path_factory.mktemp("jump") / "walk"
    joints = motion_joints(gait_motion(n_frames=50, fps=60.0))
    joints[20:] += np.array([0.0, 700.0, 0.0])
    synthesize(joints, 60.0, out, default_rig(4), SynthSettings(masks="exact", seed=9), name="jump",
               rng=np.random.default_rng(9))
    return out


def test_a_track_knocked_off_its_person_finds_him_again(jump, tmp_path):
    _, truth = read_joints_csv(jump / "groundtruth.csv")
    settings = dict(coarse=100, fine=150, shape_frames=0)  # the radii as the subject fit scales them
    lost = track_sequence(jump, tmp_path / "off", TrackConfig(**settings, recover=False))
    found = track_sequence(jump, tmp_path / "on", TrackConfig(**settings))
    after = slice(25, 50)  # from 5 frames after the jump
    err = lambda r: np.linalg.norm(r.joints3d[after] - truth[after], axis=2).mean()  # noqa: E731
    assert err(found) < 60.0 and err(lost) > 2 * err(found), (err(lost), err(found))  # 34 and 86 mm
    assert not found.lost[:20].any() and found.recovered[20:30].any() and not lost.recovered.any()
    with np.load(tmp_path / "on" / "track.npz") as npz:
        np.testing.assert_array_equal(npz["recovered"], found.recovered)


def test_a_search_for_a_lost_person_counts_its_evaluations_when_it_finds_nothing_better(jump):
    from markerless.filters.base import StepResult
    from markerless.likelihood import FrameScore, make_likelihood
    from markerless.observe import iter_observations
    from markerless.track import _Recovery

    seq, config = open_sequence(jump), TrackConfig()
    _, truth = read_joints_csv(jump / "groundtruth.csv")
    model = load_preset(config.body)
    state = fit_pose(model, truth[0])
    recovery = _Recovery(config, model, seq.rig, state)
    recovery.detector.update = lambda *_: True  # lost
    _, obs = next(iter(iter_observations(seq, config.observe_params, list(seq.camera_names), 0, 1)))
    score = FrameScore(make_likelihood(config.likelihood, model, seq.rig, config.likelihood_settings), obs)
    step = StepResult(estimate=state, log_likelihood=1e9, n_evaluations=836)  # nothing can score higher
    kept, (_, lost, recovered) = recovery.after_step(0, step, obs, score, None, None)
    assert lost and not recovered and np.array_equal(kept.estimate, state)
    assert kept.n_evaluations > 836 + 1000  # the search's own evaluations, though it kept nothing
    wait = config.recover_wait
    for f in range(1, wait):  # still lost, but no search until `wait` frames after the one that found nothing
        quiet, (_, lost, _) = recovery.after_step(f, step, obs, score, None, None)
        assert lost and quiet.n_evaluations == 836
    again, _ = recovery.after_step(wait, step, obs, score, None, None)
    assert again.n_evaluations > 836 + 1000


def test_a_resumed_lost_track_waits_as_the_uninterrupted_one_did(jump):
    """The wait after a search that found nothing is rebuilt from the frames recorded before a resume."""
    from markerless.track import _Recovery

    model = load_preset("default")
    recovery = _Recovery(TrackConfig(recover_wait=5), model, open_sequence(jump).rig, np.zeros(model.D))
    lists = {"frames": list(range(14)), "log_likelihood": [-10.0] * 14, "off_silhouettes": [0.0] * 14,
             "empty_views": [0] * 14, "lost": [False] * 10 + [True] * 4, "recovered": [False] * 14,
             "states": [np.zeros(model.D)] * 14}
    recovery.restore(SimpleNamespace(lists=lists), recovery.rng.bit_generator.state)
    assert recovery.next_search == 15  # searched at frame 10 and found nothing; 11-13 waited


def test_a_resumed_run_with_a_recovery_is_the_uninterrupted_one(jump, tmp_path):
    config = TrackConfig(coarse=60, fine=80, checkpoint_every=10)  # with the shape fit: it is redone on resume
    whole = track_sequence(jump, tmp_path / "whole", config)
    assert whole.recovered.any()
    import markerless.track as track_module

    calls = {"n": 0}
    real = track_module._write_checkpoint

    def stop_after_third(*args, **kwargs):
        real(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] == 3:  # after frame 30: past the jump and its recovery
            raise KeyboardInterrupt

    track_module._write_checkpoint = stop_after_third
    try:
        with pytest.raises(KeyboardInterrupt):
            track_sequence(jump, tmp_path / "cut", config)
    finally:
        track_module._write_checkpoint = real
    resumed = track_sequence(jump, tmp_path / "cut", config, resume=True)
    np.testing.assert_array_equal(resumed.states, whole.states)
    np.testing.assert_array_equal(resumed.recovered, whole.recovered)


def test_a_person_who_stands_still_is_always_in_doubt_of_his_heading(tmp_path):
    """Silhouettes of a still person do not tell front from back: without a hint the pose is ambiguous."""
    joints = np.repeat(motion_joints(gait_motion(n_frames=20, fps=60.0))[:1], 16, axis=0)
    out = tmp_path / "still"
    synthesize(joints, 60.0, out, default_rig(4), SynthSettings(masks="exact", seed=6), name="still",
               rng=np.random.default_rng(6))
    sequence = open_sequence(out)
    names = sequence.camera_names
    pose = find_first_poses(sequence, 0, names, TrackConfig(), np.random.default_rng(0), settings=QUICK)[0][0]
    assert pose.ambiguous
    told = TrackConfig(facing="C1")
    assert not find_first_poses(sequence, 0, names, told, np.random.default_rng(0), settings=QUICK)[0][0].ambiguous


def test_the_limb_draws_scored_are_those_the_visual_hull_holds():
    """Of hull_pool times the draws, the limb search scores those whose bones lie most in the hull."""
    from markerless.initialise import _in_hull, _search_groups

    model = load_preset("default")
    x = _posed(model, 0.0)
    shoulder = joint_positions(model, x[None])[0, JOINT_INDEX["l_shoulder"], 2]
    above = lambda p: p[:, 2] > shoulder + 100.0  # noqa: E731  a "hull" that holds only what is raised
    group = search_groups(model, ("l_uarm",))[:1]
    scored = {}
    for pool in (1, 8):
        seen = []

        def score(states, seen=seen):
            seen.append(states.copy())
            return LikelihoodResult(total=np.zeros(len(states)), parts=np.zeros((len(states), len(model.part_names))))

        _search_groups(score, model, x, 0.0, group, 40, np.random.default_rng(0), above, pool)
        assert len(seen) == 1 and len(seen[0]) == 40  # the same evaluations either way
        scored[pool] = _in_hull(model, seen[0], above)
    assert scored[8].min() >= np.median(scored[1]) and scored[8].mean() > scored[1].mean() + 3, scored
