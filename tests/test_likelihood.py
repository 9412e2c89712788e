"""Likelihoods: vectorised kernels against a slow reference, maxima at the true state, edge cases."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from markerless.body import joint_positions, load_preset, part_poses
from markerless.cameras import Rig, default_rig
from markerless.likelihood import (
    EdgeRegionLikelihood,
    LikelihoodSettings,
    SilhouetteLikelihood,
    bilinear,
    compile_kernels,
    foreground_hits,
    foreground_samples,
    upright_terms,
)
from markerless.observe import observe_frame
from markerless.outline import OUTLINE_LAYOUT, project_parts, render_silhouettes

SETTINGS = LikelihoodSettings(n_edge=4, n_region=6, sigma_upright=0.0)  # the image terms alone, as the reference


@pytest.fixture(scope="module")
def model():
    return load_preset("default")


@pytest.fixture(scope="module")
def rig():
    return default_rig(2)


@pytest.fixture(scope="module")
def true_state(model):
    x = model.rest_state()
    for name, v in [("root_tz", 950.0), ("root_yaw", 0.7), ("l_hip_flex", 0.35), ("r_hip_flex", -0.25),
                    ("r_knee_flex", 0.6), ("l_shoulder_flex", -0.3), ("r_shoulder_flex", 0.3),
                    ("l_elbow_flex", 0.4), ("l_shoulder_abd", 0.2), ("r_shoulder_abd", 0.2)]:
        x[model.dof_index(name)] = v
    return x


@pytest.fixture(scope="module")
def obs(model, rig, true_state):
    return observe_frame(render_silhouettes(model, true_state, rig))


# --- a slow, obviously correct reference: one particle, one view, one point at a time ---

def _bilinear_one(img, u, v):
    H, W = img.shape
    if not (np.isfinite(u) and np.isfinite(v)):
        return 0.0

    def px(x, y):
        return float(img[y, x]) if 0 <= x < W and 0 <= y < H else 0.0

    x0, y0 = int(np.floor(u)), int(np.floor(v))
    fu, fv = u - x0, v - y0
    return ((px(x0, y0) * (1 - fu) + px(x0 + 1, y0) * fu) * (1 - fv)
            + (px(x0, y0 + 1) * (1 - fu) + px(x0 + 1, y0 + 1) * fu) * fv)


def _reference_parts(model, rig, state, obs, settings):
    layout = settings.layout
    R, t = part_poses(model, state[None])
    start = t + np.einsum("nkij,kj->nki", R, model.shape_starts)  # each part's cone: base before its
    end = start + np.einsum("nkij,kj->nki", R, model.shape_segments)  # proximal joint to extent past it
    K = model.K
    Mg, Nr = K * 2 * len(layout.edge_s), K * len(layout.region_s)
    out = np.zeros(K)
    for v, cam in enumerate(rig):
        for k in range(K):
            a, b = start[0, k], end[0, k]
            ca, cb = cam.R @ a + cam.tvec, cam.R @ b + cam.tvec
            e = np.cross(cb - ca, 0.5 * (ca + cb))
            e /= np.linalg.norm(e)
            Rc = cam.R @ R[0, k]
            scale = np.hypot(e @ Rc[:, 1], model.depth_ratios[k] * (e @ Rc[:, 0]))

            def point3(s, q):
                radius = ((1 - s) * model.shape_radii[k, 0] + s * model.shape_radii[k, 1]) * scale
                return a + s * (b - a) + q * radius * (cam.R.T @ e)

            def sample(img, X):
                uv, _ = cv2.projectPoints(X[None], cam.rvec, cam.tvec, cam.K, cam.dist)
                return _bilinear_one(img, *uv.ravel())

            edge = sum((1 - sample(obs.edges[v], point3(s, q))) ** 2 for q in (1, -1) for s in layout.edge_s)
            region = sum((1 - sample(obs.regions[v], point3(s, q))) ** 2 for s, q in zip(layout.region_s, layout.region_q))
            out[k] += -0.5 * (edge / (settings.sigma_g**2 * Mg) + region / (settings.sigma_r**2 * Nr))
    return out


def _with_longer_cones(model):
    """The model with the forearms' cones drawn on past the wrists (``extent``) and the torso's
    begun below the pelvis joint (``base``)."""
    longer = {"l_larm": {"extent": 1.6}, "r_larm": {"extent": 1.6}, "torso": {"base": 0.4}}
    return replace(model, parts=tuple(replace(p, **longer.get(p.name, {})) for p in model.parts), _cache={})


@pytest.mark.parametrize("longer", [False, True])
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_vectorised_equals_reference(model, rig, obs, true_state, backend, longer):
    rng = np.random.default_rng(3)
    states = model.clip(true_state + rng.normal(0, 1, (4, model.D)) * np.where(model.is_rotation, 0.15, 40.0))
    model = _with_longer_cones(model) if longer else model
    lik = EdgeRegionLikelihood(model, rig, SETTINGS, backend=backend)
    res = lik(states, obs)
    for n in range(len(states)):
        np.testing.assert_allclose(res.parts[n], _reference_parts(model, rig, states[n], obs, SETTINGS), atol=1e-9)
    np.testing.assert_allclose(res.parts.sum(1), res.total, atol=1e-12)


def test_bilinear_matches_reference():
    rng = np.random.default_rng(0)
    maps = rng.random((2, 7, 9))
    pts = rng.uniform(-3, 12, (2, 50, 2))
    pts[0, 0] = np.nan
    got = bilinear(maps, pts)
    want = np.array([[_bilinear_one(maps[v], *pts[v, i]) for i in range(50)] for v in range(2)])
    np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("cls", [EdgeRegionLikelihood, SilhouetteLikelihood])
def test_maximum_at_true_state_along_each_dof(model, rig, obs, true_state, cls):
    """Sweeping one degree of freedom at a time, the best value lies near the truth."""
    lik = cls(model, rig, LikelihoodSettings())
    steps = np.where(model.is_rotation, np.deg2rad(3.0), 15.0)
    for d in range(model.D):
        offsets = np.arange(-8, 9) * steps[d]
        states = np.repeat(true_state[None], len(offsets), 0)
        states[:, d] += offsets
        states = model.clip(states)
        ll = lik(states, obs).total
        if np.ptp(ll) < 1e-9:
            continue  # a twist of a round part (e.g. neck_turn): invisible in silhouettes
        best = states[np.argmax(ll), d]
        # within two sweep steps (about one quantisation step) of the truth
        assert abs(best - true_state[d]) <= 2 * steps[d] + 1e-9, (model.dof_names[d], best, true_state[d])


def test_edge_cases_are_finite(model, rig, true_state):
    H, W = 480, 640
    lik = SilhouetteLikelihood(model, rig, SETTINGS)
    far = true_state.copy()
    far[0] = 1e6  # the whole body far outside every image
    for masks in (np.zeros((2, H, W), bool), np.ones((2, H, W), bool)):
        res = lik(np.stack([true_state, far]), observe_frame(masks))
        assert np.all(np.isfinite(res.total)) and np.all(np.isfinite(res.parts))


def test_silhouette_penalises_uncovered_foreground(model, rig, obs, true_state):
    """An arm folded into the torso explains less of the silhouette than the true arm."""
    wrong = true_state.copy()
    wrong[model.dof_index("l_shoulder_abd")] = 0.0
    wrong[model.dof_index("l_shoulder_flex")] = 0.0
    wrong[model.dof_index("l_elbow_flex")] = 0.0
    res = SilhouetteLikelihood(model, rig, LikelihoodSettings())(np.stack([true_state, wrong]), obs)
    assert res.total[0] > res.total[1]
    assert res.parts[0, model.part_names.index("l_uarm")] > res.parts[1, model.part_names.index("l_uarm")]


@pytest.mark.parametrize("spread", [0.3, 0.02])  # rad; ×300 mm. Near the truth, many pixels lie on an outline
@pytest.mark.parametrize("longer", [False, True])
@pytest.mark.parametrize("cls", [EdgeRegionLikelihood, SilhouetteLikelihood])
def test_numba_kernel_equals_numpy_path(model, rig, obs, true_state, cls, longer, spread):
    rng = np.random.default_rng(4)
    states = model.clip(true_state + rng.normal(0, 1, (64, model.D)) * np.where(model.is_rotation, spread, 300 * spread))
    states[0, 0] = 1e6  # far outside every view
    model = _with_longer_cones(model) if longer else model
    fast = cls(model, rig, LikelihoodSettings(), backend="numba")(states, obs)
    slow = cls(model, rig, LikelihoodSettings(), backend="numpy")(states, obs)
    np.testing.assert_allclose(fast.parts, slow.parts, atol=1e-9)


def test_outlines_with_numba_kinematics_equal_the_numpy_reference(model, rig, true_state):
    rng = np.random.default_rng(5)
    states = model.clip(true_state + rng.normal(0, 1, (16, model.D)) * np.where(model.is_rotation, 0.3, 90.0))
    fast = project_parts(model, states, rig, OUTLINE_LAYOUT, backend="numba")  # what render_silhouettes draws
    slow = project_parts(model, states, rig, OUTLINE_LAYOUT)
    for name in ("axis_start", "axis_end", "depth", "edge", "region"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), atol=1e-9, err_msg=name)


@pytest.mark.parametrize("backend", ["numpy", "numba"])  # the numba kernel adds the prior itself
def test_upright_prior_charges_the_heads_tilt_from_the_vertical_to_the_head(model, rig, obs, true_state, backend):
    head = model.part_names.index("head")
    x = np.repeat(true_state[None], 4, axis=0)
    x[0, model.dof_index("neck_turn")] = 0.5  # turning the head about its own axis keeps it upright
    x[1, model.dof_index("neck_flex")] = 0.3
    x[2, model.dof_index("root_pitch")] = 0.2  # the whole body leans: the head with it
    x[3, model.dof_index("root_pitch")] = 0.2
    x[3, model.dof_index("neck_flex")] = -0.2  # ... and the neck brings it back up
    terms = upright_terms(model, x, 0.4)
    assert np.allclose(np.delete(terms, head, axis=1), 0.0)
    assert np.allclose(terms[:, head], [0.0, -0.5 * (0.3 / 0.4) ** 2, -0.5 * (0.2 / 0.4) ** 2, 0.0], atol=1e-12)
    off = SilhouetteLikelihood(model, rig, SETTINGS, backend=backend)(x, obs)
    on = SilhouetteLikelihood(model, rig, replace(SETTINGS, sigma_upright=0.4), backend=backend)(x, obs)
    assert np.allclose(on.parts - off.parts, terms) and np.allclose(on.total - off.total, terms.sum(axis=1))


def test_foreground_samples_are_evenly_spaced_in_raster_order():
    masks = np.zeros((2, 4, 5), dtype=bool)
    masks[0, 1, 1:4] = True  # 3 pixels in row 1
    masks[0, 3, 0] = True  # and one in row 3
    out = foreground_samples(masks, 3)  # (V, n, 2) as (u, v)
    np.testing.assert_array_equal(out[0], [[1, 1], [3, 1], [0, 3]])  # ranks 0, 2 (1.5 rounds to 2), 3
    assert np.isnan(out[1]).all()  # an empty view: all rows NaN
    few = foreground_samples(masks[:1], 10)  # fewer pixels than asked: each once, then NaN rows
    np.testing.assert_array_equal(few[0, :4], [[1, 1], [2, 1], [3, 1], [0, 3]])
    assert np.isnan(few[0, 4:]).all()


def test_frames_scored_in_turn_reuse_buffers_without_mixing_them(model, rig, obs, true_state):
    other_state = true_state.copy()
    other_state[model.dof_index("root_tx")] += 150.0
    other = observe_frame(render_silhouettes(model, other_state, rig))
    states = np.stack([true_state, other_state])
    lik = SilhouetteLikelihood(model, rig)
    first = lik(states, obs).parts
    second = lik(states, other).parts  # refills the padded maps of the first frame
    again = lik(states, obs).parts
    np.testing.assert_array_equal(again, first)
    np.testing.assert_array_equal(second, SilhouetteLikelihood(model, rig)(states, other).parts)
    assert first[0].sum() > first[1].sum() and second[1].sum() > second[0].sum()


def test_foreground_hits_counts_the_views_that_see_a_point_on_the_silhouette(model, rig, obs, true_state):
    from markerless.body import joint_positions

    pelvis = joint_positions(model, true_state[None])[0, 0]  # (3,) inside the body in every view
    behind = rig.centers[0] + (rig.centers[0] - pelvis)  # behind camera 0, away from the person
    points = np.array([[pelvis, pelvis + [0.0, 0.0, 5000.0], behind]])  # (1, 3, 3)
    hits = foreground_hits(rig, obs.masks, points)
    assert hits.shape == (1, 3)
    assert hits[0, 0] == len(rig) and hits[0, 1] == 0
    assert hits[0, 2] <= len(rig) - 1  # not on camera 0's foreground, whatever the others see


def test_frame_score_is_a_silhouette_probe_of_segment_points(model, rig, obs, true_state):
    """segment_hits: the start, middle and end of the named parts' segments, looked up as foreground_hits does."""
    from markerless.body.kinematics import segment_endpoints
    from markerless.likelihood import FrameScore
    from markerless.scoring import SilhouetteProbe

    score = FrameScore(SilhouetteLikelihood(model, rig), obs)
    assert isinstance(score, SilhouetteProbe) and score.n_views == len(rig)
    far = true_state.copy()
    far[model.dof_index("root_tx")] += 5000.0  # the whole body out of every silhouette
    states = np.stack([true_state, far])  # (2, D)
    parts = np.array([[0, 2], [0, 2]])  # (2, P = 2): the torso and the left upper arm
    hits = score.segment_hits(states, parts)
    assert hits.shape == (2, 2, 3) and hits.dtype.kind == "i"
    start, end = segment_endpoints(model, *part_poses(model, states))  # (2, K, 3), the numpy reference
    points = np.stack([start, 0.5 * (start + end), end], axis=2)[np.arange(2)[:, None], parts]  # (2, 2, 3, 3)
    np.testing.assert_array_equal(hits, foreground_hits(rig, obs.masks, points))
    assert hits[0, 0, 1] == len(rig) and not hits[1].any()  # the torso's middle is seen; nothing of the far body


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("cls", [EdgeRegionLikelihood, SilhouetteLikelihood])
def test_views_of_different_sizes_score_as_each_view_alone(model, true_state, cls, backend):
    """A rig of mixed image sizes: each view's terms are those of the view alone at its own size.

    C2 is cropped to 330×300, through the person, so that its silhouette reaches its image's
    border (where the image ends, not an outline): its maps and coverage pixels must be its own.
    """
    base = default_rig(3)
    rig = Rig((base[0], replace(base[1], size=(330, 300)), base[2]))
    masks = render_silhouettes(model, true_state, rig)  # (3, 480, 640), C2 drawn in [:300, :330]
    assert masks.shape == (3, 480, 640) and not masks[1, 300:].any() and not masks[1, :, 330:].any()
    assert masks[1, :, 329].any()  # the person runs off C2's image
    own = [masks[v, :h, :w] for v, (w, h) in enumerate(rig.sizes.tolist())]
    obs = observe_frame(own)
    assert obs.sizes.tolist() == [[640, 480], [330, 300], [640, 480]] and obs.image_size == (640, 480)
    rng = np.random.default_rng(5)
    states = model.clip(true_state + rng.normal(0, 1, (6, model.D)) * np.where(model.is_rotation, 0.1, 30.0))
    together = cls(model, rig, SETTINGS, backend=backend)(states, obs).parts
    alone = [cls(model, rig.subset([cam.name]), SETTINGS, backend=backend)(states, observe_frame(own[v][None])).parts
             for v, cam in enumerate(rig)]
    np.testing.assert_allclose(together, alone[0] + alone[1] + alone[2], rtol=0, atol=1e-12)
    hits = foreground_hits(rig, obs.masks, part_poses(model, states)[1])  # (N, K) part origins
    want = sum(foreground_hits(rig.subset([cam.name]), own[v][None], part_poses(model, states)[1])
               for v, cam in enumerate(rig))
    np.testing.assert_array_equal(hits, want)


def test_compile_kernels_compiles_what_a_run_calls(model, rig, obs, true_state):
    from markerless import kernels
    from markerless.body import kernels as body_kernels

    compile_kernels()
    dispatchers = (kernels.likelihood_parts, body_kernels.joint_positions, body_kernels.part_poses)
    before = [len(d.signatures) for d in dispatchers]
    assert all(n >= 1 for n in before)
    x = np.repeat(true_state[None], 5, axis=0)
    for cls in (EdgeRegionLikelihood, SilhouetteLikelihood):  # another rig, image size and batch
        cls(model, rig)(x, obs)
    joint_positions(model, x)
    assert [len(d.signatures) for d in dispatchers] == before  # nothing new compiled
