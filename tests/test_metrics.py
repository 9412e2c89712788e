"""Evaluation metrics on hand-made cases with exact answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from markerless.cameras import Camera, Rig
from markerless.joints import JOINT_NAMES
from markerless.metrics import (
    Spread,
    depth_split,
    joint_errors,
    joint_errors_2d,
    mean_per_view,
    mpjpe,
    pooled,
    silhouette_overlap,
    spread,
    summarise,
)

J = len(JOINT_NAMES)


def pinhole(name: str, f: float = 500.0, c: tuple[float, float] = (320.0, 240.0), t=(0.0, 0.0, 0.0)) -> Camera:
    """A camera at the origin looking along +z (R = I): pixel = (f x / z + cx, f y / z + cy)."""
    K = np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])
    return Camera.from_rotation(name, (640, 480), K, np.zeros(5), np.eye(3), np.asarray(t, float))


def test_known_offsets_give_known_errors():
    truth = np.random.default_rng(0).normal(0.0, 300.0, (2, J, 3))
    estimate = truth.copy()
    estimate[0] += [3.0, 4.0, 0.0]  # every joint 5 mm off in frame 0
    estimate[1, :5] += [0.0, 0.0, 12.0]  # 5 joints 12 mm off in frame 1, the others exact
    errors = joint_errors(estimate, truth)
    np.testing.assert_allclose(errors[0], 5.0)
    np.testing.assert_allclose(errors[1], [12.0] * 5 + [0.0] * (J - 5), atol=1e-9)
    np.testing.assert_allclose(mpjpe(estimate, truth), [5.0, 12.0 * 5 / J])


def test_identical_silhouettes_are_perfect_and_disjoint_are_zero():
    a = np.zeros((2, 8, 10), bool)
    a[0, 2:5, 3:7] = True
    a[1, 0:2, 0:2] = True
    p, r = silhouette_overlap(a, a)
    np.testing.assert_array_equal(p, [1.0, 1.0])
    np.testing.assert_array_equal(r, [1.0, 1.0])
    b = np.zeros_like(a)
    b[0, 6:8, 0:2] = True
    b[1, 5:8, 5:10] = True
    p, r = silhouette_overlap(a, b)
    np.testing.assert_array_equal(p, [0.0, 0.0])
    np.testing.assert_array_equal(r, [0.0, 0.0])


def test_partial_overlap_by_hand():
    model = np.zeros((4, 4), bool)
    model[0, :4] = True  # 4 pixels
    observed = np.zeros((4, 4), bool)
    observed[0, 2:4] = True
    observed[1, :4] = True  # 6 pixels, 2 shared
    p, r = silhouette_overlap(model, observed)
    assert p == pytest.approx(2 / 4) and r == pytest.approx(2 / 6)
    empty = np.zeros_like(model)
    p, r = silhouette_overlap(empty, observed)  # nothing rendered: no false positives
    assert p == 1.0 and r == 0.0


def test_2d_error_against_a_hand_projection():
    rig = Rig((pinhole("A"), pinhole("B", f=250.0, c=(100.0, 50.0), t=(0.0, 0.0, 1000.0))))
    truth = np.zeros((1, J, 3))
    truth[0, :, 2] = 2000.0
    truth[0, :, 0] = np.arange(J) * 10.0
    estimate = truth.copy()
    estimate[0, :, 0] += 40.0  # 40 mm along x at depth z
    errors = joint_errors_2d(estimate, truth, rig)
    assert errors.shape == (2, 1, J)
    np.testing.assert_allclose(errors[0], 500.0 * 40.0 / 2000.0)  # f dx / z = 10 px
    np.testing.assert_allclose(errors[1], 250.0 * 40.0 / 3000.0)  # camera B sees depth z + 1000


def test_pooled_is_the_mean_over_all_frames():
    assert pooled([10.0, 40.0], [30, 10]) == pytest.approx((10 * 30 + 40 * 10) / 40)
    assert pooled([7.0], [5]) == 7.0
    assert math.isnan(pooled([], []))
    with pytest.raises(ValueError):
        pooled([1.0, 2.0], [1])


def test_spread_is_mean_and_sample_std():
    s = spread([1.0, 2.0, 3.0])
    assert (s.mean, s.std, s.n) == (2.0, 1.0, 3)
    assert s.format(1) == "2.0 ± 1.0"
    assert spread([4.0]) == Spread(4.0, 0.0, 1)
    assert spread([1.0, float("nan"), 3.0, None]).n == 2
    assert spread([]).format() == "n/a"
    assert spread([0.5, 0.7]).format(1, 100.0) == "60.0 ± 14.1"


def test_summarise_per_view_and_coarse_fields():
    rig = Rig((pinhole("A"), pinhole("B", t=(0.0, 0.0, 500.0))))
    F = 3
    truth = np.zeros((F, J, 3))
    truth[..., 2] = 2000.0
    estimate = truth + [0.0, 6.0, 8.0]  # 10 mm everywhere
    precision = np.array([[1.0, 0.5, 0.0], [0.2, 0.2, 0.2]])  # (V, F)
    recall = np.array([[0.3, 0.3, 0.3], [1.0, 1.0, 0.1]])
    ll = np.array([-1.0, -2.0, -3.0])
    m = summarise(estimate, truth, rig, precision, recall, ll, np.array([10, 20, 30]), np.array([0.1, 0.2, 0.3]),
                  coarse_precision=precision * 0.5, coarse_recall=recall * 0.5, estimate_log_likelihood=ll - 1.0)
    assert m.frames == F and m.mpjpe_mm == pytest.approx(10.0)
    assert m.per_joint_mm == pytest.approx(dict.fromkeys(JOINT_NAMES, 10.0))
    assert m.precision_per_view == pytest.approx({"A": 0.5, "B": 0.2})
    assert m.recall_per_view == pytest.approx({"A": 0.3, "B": 0.7})
    assert m.precision == pytest.approx(precision.mean()) and m.recall == pytest.approx(recall.mean())
    assert m.coarse_precision == pytest.approx(precision.mean() / 2)
    assert m.coarse_recall == pytest.approx(recall.mean() / 2)
    assert m.estimate_log_likelihood == pytest.approx(-3.0)
    assert m.per_frame_log_likelihood == pytest.approx([-2.0, -3.0, -4.0])
    assert m.evaluations_per_frame == 20.0 and m.seconds_per_frame == pytest.approx(0.2)
    plain = summarise(estimate, None, rig, precision, recall, ll, np.ones(F), np.ones(F))
    assert plain.mpjpe_mm is None and plain.coarse_precision is None and plain.per_frame_log_likelihood is None
    assert set(plain.to_dict()) >= {"mpjpe_mm", "per_joint_mm", "precision", "recall", "frames"}


def test_mean_per_view():
    assert mean_per_view(np.array([[1.0, 3.0], [0.0, 1.0]]), ["C1", "C2"]) == {"C1": 2.0, "C2": 0.5}


def test_depth_split_separates_the_line_of_sight_from_the_image_plane():
    F = 2
    truth = np.zeros((F, J, 3))
    truth[..., 2] = 3000.0  # every joint 3 m in front of a camera at the origin, on its axis
    estimate = truth.copy()
    estimate[0, :, 2] += 40.0  # frame 0: 40 mm farther away
    estimate[1, :, 0] += 30.0  # frame 1: 30 mm sideways
    depth, lateral = depth_split(estimate, truth, np.zeros(3))
    np.testing.assert_allclose(depth, [[40.0] * J, [0.0] * J], atol=1e-12)
    np.testing.assert_allclose(lateral, [[0.0] * J, [30.0] * J], atol=1e-12)
    rng = np.random.default_rng(0)
    estimate = truth + rng.normal(0, 50, truth.shape)
    depth, lateral = depth_split(estimate, truth, np.array([100.0, -200.0, 0.0]))
    np.testing.assert_allclose(depth**2 + lateral**2, joint_errors(estimate, truth) ** 2)
