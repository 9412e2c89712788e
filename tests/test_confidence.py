"""The per-joint spread (markerless.confidence): its formula, and that it grows where the silhouettes cannot tell."""

from __future__ import annotations

import numpy as np
import pytest

from markerless.body import load_preset
from markerless.cameras import default_rig
from markerless.confidence import SILHOUETTE_WEIGHT, frame_spread, joint_spread, off_silhouette, smooth_spread
from markerless.config import TrackConfig, hpf_settings
from markerless.filters import FILTERS, HierarchicalParticleFilter
from markerless.joints import JOINT_INDEX
from markerless.likelihood import FrameScore, LikelihoodSettings, SilhouetteLikelihood
from markerless.observe import observe_frame
from markerless.outline import render_silhouettes


def test_joint_spread_is_the_tempered_rms_distance_from_the_estimate():
    centre = np.zeros((2, 3))
    joints = np.array([[[0.0, 0, 0], [0, 0, 0]], [[3.0, 4, 0], [0, 0, 6]], [[0.0, 0, 0], [0, 0, 0]]])  # (S=3, J=2, 3)
    ll = np.array([-1.0, -1.0 - np.log(2.0), -np.inf])  # weights 2 : 1 : 0 at β = 1
    np.testing.assert_allclose(joint_spread(joints, ll, centre, beta=1.0), [np.sqrt(25 / 3), np.sqrt(36 / 3)])
    # β = 2 squares the likelihood ratio: weights 4 : 1
    np.testing.assert_allclose(joint_spread(joints, ll, centre, beta=2.0), [np.sqrt(25 / 5), np.sqrt(36 / 5)])
    assert np.isnan(joint_spread(joints, np.full(3, -np.inf), centre)).all()
    # per joint (S, J): each joint weighs the states by its own column; a column without a finite value is NaN
    per_joint = np.stack([ll, [-np.inf, 0.0, -np.inf]], axis=1)
    np.testing.assert_allclose(joint_spread(joints, per_joint, centre, beta=1.0), [np.sqrt(25 / 3), 6.0])
    assert np.isnan(joint_spread(joints, np.stack([ll, np.full(3, np.nan)], axis=1), centre))[1]
    with pytest.raises(ValueError):
        joint_spread(joints, ll[:2], centre)
    with pytest.raises(ValueError):
        joint_spread(joints, ll, centre, beta=0.0)


@pytest.mark.parametrize("name", sorted(FILTERS))
def test_every_filter_reports_the_states_it_scored(name):
    model, rig = load_preset("default"), default_rig(2)
    x = model.rest_state()
    x[model.dof_index("root_tz")] = 950.0
    config = TrackConfig(filter=name, coarse=30, fine=40, particles=30, layers=2)
    from markerless.config import make_filter

    flt = make_filter(config, model, None, n_views=2)
    flt.initialise(x, np.random.default_rng(0))
    score = FrameScore(SilhouetteLikelihood(model, rig), observe_frame(render_silhouettes(model, x, rig)))
    step = flt.step(score)
    states, ll = flt.scored(step)
    assert states.shape[1] == model.D and ll.shape == (len(states),) and np.isfinite(ll).all()
    np.testing.assert_allclose(score(states[-5:]).total, ll[-5:])  # what was scored, as it was scored
    states, parts = flt.scored_parts(step)
    assert states.shape[1] == model.D and parts.shape == (len(states), model.K) and np.isfinite(parts).all()
    np.testing.assert_allclose(score(states[-5:]).parts, parts[-5:])


def test_the_spread_grows_where_the_silhouettes_cannot_tell():
    """A forearm folded across the belly lies inside the torso's outline in the front and back views:
    after a few frames of the same images, the right elbow's and wrist's spread grow against the arm
    held out to the side; the left arm's stays.

    With the filter of before the compass search (300 + 500, no search, noise_scale 2: with 1.5 the
    wrist's ratio falls to 1.08) and the likelihood of before the head's upright prior (with it the
    elbow's ratio is 1.08). At the defaults (200 + 450 and the compass search) the contrast is
    lost in this scene: the ratios fall to 0.9-1.1 over 16
    seeds (docs/tuning.md, "A compass search after the fine level"), while on the unseen family the
    spread's Spearman against the error is 0.46 (docs/results-history.md, "The head held upright")."""
    model, rig = load_preset("default"), default_rig(4)
    lik = SilhouetteLikelihood(model, rig, LikelihoodSettings(sigma_upright=0.0))
    settings = hpf_settings(TrackConfig(coarse=300, fine=500, descent_rounds=0, coarse_descent_rounds=0,
                                        noise_scale=2.0), n_views=4)
    poses = {"side": {"r_shoulder_abd": 0.8},
             "belly": {"r_shoulder_flex": 0.4, "r_shoulder_rot": -1.5, "r_elbow_flex": 1.6}}
    spread = {}
    for name, dofs in poses.items():
        x = model.rest_state()
        x[model.dof_index("root_tz")] = 950.0
        for dof, value in dofs.items():
            x[model.dof_index(dof)] = value
        score = FrameScore(lik, observe_frame(render_silhouettes(model, x, rig)))
        runs = []
        for seed in range(4):
            flt = HierarchicalParticleFilter(model, None, settings)
            flt.initialise(x, np.random.default_rng(seed))
            for _ in range(8):  # the coarse set spreads from the point it starts at
                step = flt.step(score)
            runs.append(frame_spread(model, step.estimate, *flt.scored(step), *flt.scored_parts(step)))
        spread[name] = np.mean(runs, axis=0)
    r, w, l = JOINT_INDEX["r_elbow"], JOINT_INDEX["r_wrist"], JOINT_INDEX["l_elbow"]
    assert spread["belly"][r] > 1.2 * spread["side"][r], spread
    assert spread["belly"][w] > 1.2 * spread["side"][w], spread
    assert 0.75 < spread["belly"][l] / spread["side"][l] < 1.33, spread


def test_off_silhouette_is_the_distance_to_the_foreground_at_the_joints_depth():
    rig = default_rig(2)
    cam = rig[0]
    W, H = cam.size
    masks = np.zeros((2, H, W), bool)
    masks[0, 100:200, 300:340] = True  # view 1 sees no one
    f = np.mean(cam.focal)

    def at(u, v, depth):  # the world point seen at pixel (u, v) of view 0, `depth` mm in front of it
        ray = np.linalg.solve(cam.K, [u, v, 1.0]) * depth
        return cam.R.T @ (ray - cam.tvec)

    joints = np.array([at(320, 150, 3000.0), at(350, 150, 4000.0), at(320, 90, 2000.0), at(W + 9, 150, 3000.0)])
    off = off_silhouette(rig, masks, joints)
    assert off.shape == (2, 4) and np.isnan(off[1]).all()
    np.testing.assert_allclose(off[0], [0.0, 11 * 4000 / f, 10 * 2000 / f, (W - 1 - 339 + 10) * 3000 / f], rtol=1e-6)
    behind = off_silhouette(rig, masks, 2 * cam.center - joints[:1])  # mirrored through the camera's centre
    assert np.isnan(behind).all()


def test_the_spread_adds_the_mean_distance_off_the_silhouettes_over_the_views_that_see_the_person():
    model = load_preset("default")
    x = model.rest_state()
    states = np.repeat(x[None], 3, axis=0)  # every state at the estimate: eq. (3) is 0
    ll, parts = np.zeros(3), np.zeros((3, model.K))
    J = len(JOINT_INDEX)
    off = np.full((2, J), np.nan)
    off[0] = np.arange(J)
    off[1, :3] = [10.0, 20.0, 30.0]
    spread = frame_spread(model, x, states, ll, states, parts, off)
    expected = SILHOUETTE_WEIGHT * np.r_[[5.0, 10.5, 16.0], np.arange(3, J)]
    np.testing.assert_allclose(spread, expected)
    np.testing.assert_allclose(frame_spread(model, x, states, ll, states, parts), 0.0)


def test_the_reported_spread_blends_each_frame_with_the_mean_of_the_frames_around_it():
    spread = np.array([[2.0, 0.0], [4.0, np.nan], [6.0, 3.0], [20.0, 5.0]])  # (F = 4, J = 2) mm
    smooth = smooth_spread(spread, weight=0.5, frames=1)  # eq. (5) with K = 1
    means = np.array([[3.0, 0.0], [4.0, np.nan], [10.0, 4.0], [13.0, 4.0]])  # the window cut at the ends, NaN left out
    np.testing.assert_allclose(smooth, 0.5 * spread + 0.5 * means)
    assert np.isnan(smooth[1, 1])  # a frame without a spread has none after
    np.testing.assert_array_equal(smooth_spread(spread, weight=0.0), spread)
    assert smooth_spread(np.zeros((0, 15))).shape == (0, 15)
