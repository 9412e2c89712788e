"""The keypoint term of the likelihood and the keypoints a run reads (issue 23, item 3)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from markerless.body import joint_positions, load_preset
from markerless.cameras import default_rig
from markerless.errors import InputError
from markerless.io.joints_csv import read_joints_csv
from markerless.io.sequence import open_sequence
from markerless.joints import JOINT_INDEX
from markerless.likelihood import LikelihoodSettings, SilhouetteLikelihood, keypoint_charges, keypoint_terms
from markerless.mocap import motion_joints
from markerless.observe import KeypointFrame, choose_person, observe_frame, projected_keypoints
from markerless.outline import render_silhouettes
from markerless.synth.gait import gait_motion
from markerless.synth.keypoints import write_keypoints
from markerless.synth.sequence import SynthSettings, synthesize
from markerless.track import TrackConfig, track_sequence

SETTINGS = LikelihoodSettings()


@pytest.fixture(scope="module")
def model():
    return load_preset("default")


@pytest.fixture(scope="module")
def rig():
    return default_rig(3)


@pytest.fixture(scope="module")
def state(model):
    x = model.rest_state()
    for name, v in (("root_tz", 950.0), ("l_shoulder_abd", 0.8), ("r_elbow_flex", 1.0), ("l_knee_flex", 0.4)):
        x[model.dof_index(name)] = v
    return x


def exact(model, rig, state) -> KeypointFrame:
    """Every joint detected exactly where it projects, with confidence 1."""
    uv = rig.project(joint_positions(model, state[None])[0])  # (V, J, 2)
    return KeypointFrame(uv=uv, conf=np.ones(uv.shape[:2]))


def test_the_term_is_zero_at_the_detections_and_falls_with_the_distance(model, rig, state):
    kp = exact(model, rig, state)
    x = np.repeat(state[None], 3, axis=0)
    x[1, model.dof_index("r_elbow_flex")] += 0.2
    x[2, model.dof_index("r_elbow_flex")] += 0.6
    terms = keypoint_terms(model, rig, x, kp, SETTINGS)  # (3, K)
    total = terms.sum(axis=1)
    np.testing.assert_allclose(terms[0], 0.0, atol=1e-12)
    assert total[0] > total[1] > total[2]
    moved = np.flatnonzero(terms[2] < 0)  # the forearm alone moved the wrist
    assert [model.part_names[k] for k in moved] == ["r_larm"]


def test_each_joint_is_charged_to_the_part_that_moves_it(model):
    charge = {name: model.part_names[k] for name, k in zip(JOINT_INDEX, keypoint_charges(model))}
    assert charge["l_wrist"] == "l_larm" and charge["l_elbow"] == "l_uarm" and charge["r_knee"] == "r_thigh"
    assert charge["r_ankle"] == "r_shin" and charge["head"] == "head"
    assert charge["l_shoulder"] == model.part_names[model.parents[model.part_names.index("l_uarm")]]


def test_missing_detections_and_swaps_cost_nothing_and_little(model, rig, state):
    kp = exact(model, rig, state)
    x = state[None].copy()
    x[0, model.dof_index("r_elbow_flex")] += 0.5
    wrist = JOINT_INDEX["r_wrist"]
    missing = KeypointFrame(uv=kp.uv.copy(), conf=kp.conf.copy())
    missing.conf[:, wrist] = 0.0
    missing.uv[:, wrist] = np.nan
    # the wrist moved: unseen it costs nothing, seen it costs
    assert keypoint_terms(model, rig, x, missing, SETTINGS).sum() == pytest.approx(0.0, abs=1e-12)
    assert keypoint_terms(model, rig, x, kp, SETTINGS).sum() < 0
    # a swapped wrist pair in one view costs the log of its distance, not its square (Cauchy)
    swapped = KeypointFrame(uv=kp.uv.copy(), conf=kp.conf)
    pair = [JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"]]
    v = int(np.argmax(np.linalg.norm(kp.uv[:, pair[0]] - kp.uv[:, pair[1]], axis=-1)))  # the widest view
    swapped.uv[v, pair] = kp.uv[v, pair[::-1]]
    cost = -keypoint_terms(model, rig, state[None], swapped, SETTINGS).sum()
    d2 = ((kp.uv[v, pair[0]] - kp.uv[v, pair[1]]) ** 2).sum() / SETTINGS.sigma_k**2
    scale = 0.5 * SETTINGS.keypoint_weight / len(JOINT_INDEX)
    assert cost == pytest.approx(scale * 2 * np.log1p(d2))
    assert d2 > 25 and cost < 0.1 * scale * 2 * d2


def test_the_likelihood_adds_the_term_where_the_observation_has_keypoints(model, rig, state):
    obs = observe_frame(render_silhouettes(model, state, rig))
    lik = SilhouetteLikelihood(model, rig)
    x = np.repeat(state[None], 4, axis=0)
    x[1:, model.dof_index("l_shoulder_abd")] += [0.1, 0.3, 0.6]
    without = lik(x, obs)
    with_kp = lik(x, replace(obs, keypoints=exact(model, rig, state)))
    np.testing.assert_allclose(with_kp.parts - without.parts,
                               keypoint_terms(model, rig, x, exact(model, rig, state), SETTINGS))
    np.testing.assert_allclose(with_kp.total, with_kp.parts.sum(axis=1))


def test_a_view_keeps_the_person_nearest_the_estimate_and_no_stranger():
    rng = np.random.default_rng(0)
    me = rng.uniform(100, 300, (15, 2))
    other = me + [400.0, 0.0]
    uv, conf = np.stack([other, me + 3.0]), np.ones((2, 15))
    got, c = choose_person(uv, conf, reference=me)
    np.testing.assert_array_equal(got, me + 3.0)
    got, c = choose_person(uv[:1], conf[:1], reference=me)  # only the stranger: nothing
    assert np.isnan(got).all() and not c.any()
    got, c = choose_person(uv, np.array([np.ones(15), np.full(15, 0.5)]), reference=None)
    np.testing.assert_array_equal(got, other)  # no estimate yet: the most confident


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("kp") / "walk"
    joints = motion_joints(gait_motion(n_frames=10, fps=60.0))
    synthesize(joints, 60.0, out, default_rig(3), SynthSettings(masks="exact", seed=5), name="walk",
               rng=np.random.default_rng(5))
    return out


def test_track_reads_the_keypoints_when_asked_and_names_their_absence(walk, tmp_path):
    config = TrackConfig(coarse=40, fine=40, keypoints=True, stop=6)
    with pytest.raises(InputError, match="keypoints"):
        track_sequence(walk, tmp_path / "none", config)
    seq = open_sequence(walk)
    frames, truth = read_joints_csv(walk / "groundtruth.csv")
    write_keypoints(walk, seq.rig, seq.camera_names, frames, truth, np.random.default_rng(1), noise=2.0,
                    dropout=0.0, swap=0.0)
    on = track_sequence(walk, tmp_path / "on", config)
    off = track_sequence(walk, tmp_path / "off", replace(config, keypoints=False))
    assert not np.array_equal(on.states, off.states)  # the term is read
    error = np.linalg.norm(on.joints3d - truth[: len(on.joints3d)], axis=-1).mean()
    assert error < 50.0, error


def test_known_joints_project_as_keypoints_of_every_view(model, rig, state):
    joints = joint_positions(model, state[None])[0]
    joints[JOINT_INDEX["l_wrist"]] = np.nan
    kp = projected_keypoints(rig, joints)
    assert kp.uv.shape == (3, 15, 2) and kp.conf.shape == (3, 15)
    np.testing.assert_allclose(kp.uv, rig.project(joints), equal_nan=True)
    assert (kp.conf[:, JOINT_INDEX["l_wrist"]] == 0).all()
    assert (np.delete(kp.conf, JOINT_INDEX["l_wrist"], axis=1) == 1).all()


def test_the_start_frame_is_scored_against_the_users_joints_and_no_other(walk, tmp_path):
    """``anchor_start``: init_joints.csv's joints, projected, are the keypoints of the start frame only."""
    frames, truth = read_joints_csv(walk / "init_joints.csv")
    seen = {}

    def keep(f, obs, step, model, rig):
        seen[f] = obs.keypoints

    config = TrackConfig(coarse=40, fine=40, stop=4, anchor_start=True)
    track_sequence(walk, tmp_path / "on", config, collectors=[keep])
    np.testing.assert_allclose(seen[0].uv, open_sequence(walk).rig.project(truth[0]), atol=1e-9)
    assert all(seen[f] is None for f in (1, 2, 3))
    track_sequence(walk, tmp_path / "off", replace(config, anchor_start=False), collectors=[keep])
    assert seen[0] is None
