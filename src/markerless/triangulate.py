"""Triangulating 2D keypoints from calibrated views into 3D joints, robustly.

Given the V views' detections of one frame — the 15 joints in pixels
``uv (V, J, 2)`` with confidences ``conf (V, J)`` (NaN and 0 where a joint was not
detected) — and the calibrated rig, :func:`triangulate` finds the joints in world
millimetres::

    >>> result = triangulate(rig, uv, conf)                 # doctest: +SKIP
    >>> result.joints.shape, result.confidence.shape       # (J, 3) mm, (J,)
    ((15, 3), (15,))

A detector is wrong in three ways that a plain least-squares triangulation does
not survive: it misses joints (handled by weights), it puts a joint somewhere
else (an outlier: a hand on the other hand, a knee on a table leg), and it mixes
up the person's left and right — a whole person mirrored in a view, or one pair
of limbs crossed. It may also see several people. The steps, each a function of
its own:

1. **Undistort** (:func:`undistort_points`). Pixels become normalised image
   coordinates ``(x', y')`` with ``cv2.undistortPoints``, iterated to
   convergence, so that each detection is a ray ``x_cam ∝ (x', y', 1)``.
2. **Choose the person** (:func:`select_people`), where a view holds several.
   Every pair of views and every pair of their people is a hypothesis; its
   joints, triangulated from those two detections, are projected into every
   view, and each view's best-matching person votes for it. The hypothesis with
   most support wins, and each view keeps the person that agrees with it (or
   none, if no one there does).
3. **Fix left/right swaps** (:func:`fix_swaps`). For each of the six left/right
   pairs (shoulders, elbows, wrists, hips, knees, ankles), any two detections
   in two views, whatever their labels, make a candidate point, and a
   hypothesis is two candidates; each view assigns its two detections to them
   as labelled or exchanged. An exchange costs a quarter of the pair's
   confidence and needs two other views to confirm the labels, so labels stay
   as detected unless the views clearly disagree, and then the majority of
   views keeps its labels. The skeleton settles what the images cannot tell:
   shoulders and hips turn together, and straight bones are shorter than
   crossed ones.
4. **Triangulate each joint robustly** (:func:`triangulate_points`): RANSAC
   over all pairs of views (they are few: V(V-1)/2 hypotheses per joint,
   enumerated, so no random numbers are needed), each hypothesis improved once
   from the views within 2τ of it (local optimisation, LO-RANSAC); then the
   inliers of the best are triangulated together by confidence-weighted DLT
   (:func:`dlt`) and refined by Gauss–Newton on the reprojection error in
   pixels, distortion included (:func:`refine`); inliers are re-checked
   against the refined point until they settle. :func:`dilution` says how
   well the views that remain pin each joint down.

**Support.** A hypothesis is scored by the truncated quadratic agreement of
every detection with its projection (MSAC; Torr & Zisserman 2000)::

    support = Σ_v c_v · max(0, 1 − (e_v / τ_v)²)        e_v: reprojection distance, px

with ``τ_v = threshold × diagonal of image v`` (default 2 %: 16 px at 640×480, 44
px at 1920×1080). Detections farther than τ are outliers; a point behind a
camera agrees with nothing in it.

**The DLT** (Hartley & Zisserman 2004, §12.2). With ``P_v = [R_v | t_v]`` and a
ray ``(x', y')`` of view v, the world point ``X̃ = (X, 1)`` satisfies two linear
equations; weighting each view's rows by the detector's confidence, as Pose2Sim
does, gives ::

    c_v (x'_v P_v[2] − P_v[0]) X̃ = 0,   c_v (y'_v P_v[2] − P_v[1]) X̃ = 0     (H&Z eq. 12.2)

stacked over views and solved by SVD (the right singular vector of the
smallest singular value), vectorised over joints and hypotheses. World
coordinates are scaled to metres inside it, so that the four columns have
similar sizes.

**Refinement.** Gauss–Newton on ``Σ_v c_v ‖π_v(X) − u_v‖²`` over the inlier
views, with the exact projection ``π_v`` of :mod:`markerless.cameras` and a
forward-difference Jacobian; a few iterations converge from the DLT.

Accuracy. Noise of σ pixels per axis in every view limits the error from below,
whatever the method: with 5 px on ``default_rig(4)`` at 640×480 (f ≈ 417 px,
3.5 m away, so 5 px ≈ 43 mm across each ray) even least squares with the true
correspondences is off by about 40 mm on average, at 1920×1080 by about 14 mm
(``test_noise_floor_depends_on_resolution``). ``benchmarks/triangulation.py``
measures the whole pipeline; docs/algorithms.md has its table.

References
----------
- R. Hartley and A. Zisserman, *Multiple View Geometry in Computer Vision*,
  2nd ed., Cambridge University Press, 2004, §12.2 (linear triangulation) and
  §4.7 (RANSAC).
- M. A. Fischler and R. C. Bolles, "Random sample consensus", *Comm. ACM*
  24(6), 1981.
- O. Chum, J. Matas and J. Kittler, "Locally optimized RANSAC", *DAGM* 2003.
- P. H. S. Torr and A. Zisserman, "MLESAC: a new robust estimator with
  application to estimating image geometry", *CVIU* 78(1), 2000 (MSAC's
  truncated cost).
- D. Pagnon, M. Domalain and L. Reveret, "Pose2Sim: an open-source Python
  package for multiview markerless kinematics", *JOSS* 7(77), 2022
  (confidence-weighted DLT, person association, left/right swaps).
"""

from __future__ import annotations

from collections.abc import Sequence as SequenceOf
from dataclasses import dataclass
from itertools import combinations
from typing import TYPE_CHECKING

import cv2
import numpy as np

from markerless.cameras import Rig
from markerless.errors import InputError
from markerless.joints import JOINT_INDEX, JOINT_NAMES

if TYPE_CHECKING:
    from markerless.io.keypoints import KeypointLayout
    from markerless.io.sequence import Sequence

__all__ = [
    "DEFAULT_THRESHOLD",
    "LR_PAIRS",
    "MIRROR",
    "Triangulation",
    "dilution",
    "dlt",
    "fix_swaps",
    "refine",
    "reprojection_error",
    "select_people",
    "triangulate",
    "triangulate_points",
    "triangulate_sequence_frame",
    "undistort_points",
]

J = len(JOINT_NAMES)

DEFAULT_THRESHOLD = 0.02
"""Inlier distance τ as a fraction of each image's diagonal (16 px at 640×480)."""

LR_PAIRS: np.ndarray = np.array(
    [[JOINT_INDEX[f"l_{n}"], JOINT_INDEX[f"r_{n}"]]
     for n in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")])
"""``(6, 2)`` joint indices of the left/right pairs, left first."""

MIRROR: np.ndarray = np.arange(J)
MIRROR[LR_PAIRS[:, 0]], MIRROR[LR_PAIRS[:, 1]] = LR_PAIRS[:, 1], LR_PAIRS[:, 0]
"""``(J,)`` index of each joint's mirror image (itself for pelvis, neck, head)."""

_MIN_PERSON_JOINTS = 3
"""A view's chosen person must agree on this many joints, else the view is dropped."""

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 50, 1e-9)


@dataclass(frozen=True, eq=False)
class Triangulation:
    """The result of :func:`triangulate` for one frame.

    Attributes
    ----------
    joints : (J, 3) float64
        The J = 15 joints in world mm; NaN where fewer than two views agree.
    confidence : (J,) float64
        The mean detector confidence over the views each joint was
        triangulated from; 0 where missing.
    residual : (J,) float64
        Root-mean-square reprojection error over those views, px; NaN where missing.
    dilution : (J,) float64
        3D error per pixel of 2D noise in the worst direction, mm/px
        (:func:`dilution`); large for a joint seen only by two cameras that face
        each other. NaN where missing.
    inliers : (V, J) bool
        The views each joint was triangulated from.
    keypoints : (V, J, 2) float64
        The detections used, px, after the choice of person and the
        left/right fix; NaN where missing.
    keypoint_confidence : (V, J) float64
        Their confidences; 0 where missing.
    swapped : (V, J) bool
        Where a view's left/right labels were exchanged.
    person : (V,) int64
        The person chosen in each view (index into its detections); -1 where
        none was (no detection, or no one agreeing with the other views).
    """

    joints: np.ndarray
    confidence: np.ndarray
    residual: np.ndarray
    dilution: np.ndarray
    inliers: np.ndarray
    keypoints: np.ndarray
    keypoint_confidence: np.ndarray
    swapped: np.ndarray
    person: np.ndarray

    @property
    def n_views(self) -> np.ndarray:
        """(J,) number of views each joint was triangulated from."""
        return self.inliers.sum(axis=0)


# --------------------------------------------------------------------------- basic kernels


def _clean(uv: np.ndarray, conf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Float copies with NaN positions wherever the confidence is not > 0, and vice versa."""
    uv = np.array(uv, dtype=np.float64)
    conf = np.array(conf, dtype=np.float64)
    if uv.shape[:-1] != conf.shape or uv.shape[-1] != 2:
        raise ValueError(f"expected uv (V, ..., 2) and conf (V, ...), got {uv.shape} and {conf.shape}")
    missing = ~(conf > 0) | ~np.isfinite(uv).all(axis=-1)
    uv[missing] = np.nan
    conf[missing] = 0.0
    return uv, conf


def undistort_points(uv: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Pixels -> normalised image coordinates ``(x', y')`` (the inverse of the lens model).

    Parameters
    ----------
    uv : (V, ..., 2) float
        Pixels of each view; NaN where missing.
    K : (V, 3, 3) float
        Intrinsic matrices.
    dist : (V, 5) float
        Distortion ``(k1, k2, p1, p2, k3)``.

    Returns
    -------
    (V, ..., 2) float64
        ``(x/z, y/z)`` of the camera-frame ray through each pixel; NaN stays NaN.
        ``cv2.undistortPoints`` iterated to convergence (50 steps at most),
        not its default fixed 5 steps, which leave pixels of error near the
        corners of a strongly distorted image.
    """
    uv = np.asarray(uv, dtype=np.float64)
    out = np.full(uv.shape, np.nan)
    for v in range(len(uv)):  # V views: one OpenCV call each
        pts = uv[v].reshape(-1, 2)
        ok = np.isfinite(pts).all(axis=1)
        if ok.any():
            flat = out[v].reshape(-1, 2)
            flat[ok] = cv2.undistortPoints(pts[ok].reshape(-1, 1, 2), K[v], dist[v],
                                           criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)
            out[v] = flat.reshape(uv.shape[1:])
    return out


def dlt(xn: np.ndarray, weights: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Confidence-weighted linear triangulation (DLT), batched.

    Parameters
    ----------
    xn : (V, ..., 2) float
        Normalised image coordinates per view (:func:`undistort_points`);
        ignored (may be NaN) where the weight is 0.
    weights : (V, ...) float
        Row weights, e.g. confidences; 0 leaves a view out.
    R : (V, 3, 3) float
        World-to-camera rotations.
    t : (V, 3) float
        Translations, mm.

    Returns
    -------
    (..., 3) float64
        World points, mm; NaN where fewer than two views have weight, or the
        solution lies at infinity.
    """
    xn = np.asarray(xn, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    V = len(R)
    w = np.where(np.isfinite(xn).all(axis=-1), w, 0.0)
    xn = np.where(w[..., None] > 0, xn, 0.0)
    P = np.concatenate([R, t[:, :, None] / 1000.0], axis=2)  # (V, 3, 4), world in metres
    P = P.reshape((V,) + (1,) * (xn.ndim - 2) + (3, 4))
    row_x = xn[..., 0, None] * P[..., 2, :] - P[..., 0, :]  # (V, ..., 4)   (H&Z eq. 12.2)
    row_y = xn[..., 1, None] * P[..., 2, :] - P[..., 1, :]
    A = np.stack([row_x, row_y], axis=1) * w[:, None, ..., None]  # (V, 2, ..., 4)
    A = np.moveaxis(A.reshape((2 * V,) + A.shape[2:]), 0, -2)  # (..., 2V, 4)
    _, _, vt = np.linalg.svd(A)
    h = vt[..., -1, :]  # (..., 4): null vector of A
    with np.errstate(divide="ignore", invalid="ignore"):
        X = 1000.0 * h[..., :3] / h[..., 3:]
    bad = ((w > 0).sum(axis=0) < 2) | ~(np.abs(h[..., 3]) > 1e-12)
    X[bad] = np.nan
    return X


def reprojection_error(rig: Rig, X: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Distance in pixels between world points' projections and detections.

    Parameters
    ----------
    rig:
        V cameras.
    X : (..., 3) float
        World points, mm.
    uv : (V, ..., 2) float
        Detections, px (broadcast against the projections ``(V, ..., 2)``).

    Returns
    -------
    (V, ...) float64
        ``‖π_v(X) − uv_v‖``; infinite where the point is behind camera v or
        anything is NaN, so that it agrees with nothing there.
    """
    err = np.linalg.norm(rig.project(X) - uv, axis=-1)
    front = rig.depth(X) > 0
    return np.where(front & np.isfinite(err), err, np.inf)


def _tau(rig: Rig, threshold: float) -> np.ndarray:
    """(V,) inlier distance in pixels: ``threshold`` × each image's diagonal."""
    if not threshold > 0:
        raise InputError(f"threshold must be positive, got {threshold!r}", field="threshold")
    return threshold * np.hypot(rig.sizes[:, 0], rig.sizes[:, 1]).astype(np.float64)


def _support(err: np.ndarray, conf: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """MSAC agreement ``c · max(0, 1 − (e/τ)²)``; err, conf (V, ...), tau (V,)."""
    tau = tau.reshape((-1,) + (1,) * (err.ndim - 1))
    return conf * np.clip(1.0 - (err / tau) ** 2, 0.0, None)


def _view_pairs(V: int) -> np.ndarray:
    """(V, H) bool: column h selects the h-th pair of views (H = V(V-1)/2)."""
    pairs = list(combinations(range(V), 2))
    mask = np.zeros((V, len(pairs)), dtype=bool)
    for h, (a, b) in enumerate(pairs):
        mask[a, h] = mask[b, h] = True
    return mask


def _jacobian(rig: Rig, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Projections ``(V, P, 2)`` of points X (P, 3) and their forward-difference Jacobian
    ``(V, P, 2, 3)`` in px/mm, in one batched projection (NaN points give NaN)."""
    step = 1e-3  # mm; pixel derivatives are about f/z ≈ 0.1-1 px/mm
    probe = np.concatenate([np.zeros((1, 3)), step * np.eye(3)])  # (4, 3)
    proj = rig.project(X[:, None, :] + probe)  # (V, P, 4, 2)
    return proj[:, :, 0], (proj[:, :, 1:] - proj[:, :, :1]).swapaxes(-1, -2) / step


def refine(rig: Rig, X: np.ndarray, uv: np.ndarray, weights: np.ndarray,
           iterations: int = 5) -> np.ndarray:
    """Gauss–Newton on the weighted reprojection error in pixels, per point.

    Minimises ``Σ_v w_v ‖π_v(X) − uv_v‖²`` for each point independently,
    vectorised over points; π_v is the exact projection (distortion included).

    Parameters
    ----------
    rig:
        V cameras.
    X : (P, 3) float
        Starting points, mm (e.g. from :func:`dlt`); NaN stays NaN.
    uv : (V, P, 2) float
        Detections, px.
    weights : (V, P) float
        Per view and point; 0 leaves a view out. Points with fewer than two
        weighted views are returned unchanged.
    iterations:
        Gauss–Newton steps.

    Returns
    -------
    (P, 3) float64
    """
    X = np.array(X, dtype=np.float64)
    w = np.where(np.isfinite(uv).all(axis=-1), weights, 0.0)  # (V, P)
    uv = np.where(w[..., None] > 0, uv, 0.0)
    ok = ((w > 0).sum(axis=0) >= 2) & np.isfinite(X).all(axis=-1)
    for _ in range(iterations):
        proj, jac = _jacobian(rig, np.where(ok[:, None], X, 0.0))  # (V, P, 2), (V, P, 2, 3)
        r = np.where(w[..., None] > 0, proj - uv, 0.0)  # residuals
        jac = np.where(w[..., None, None] > 0, jac, 0.0)
        A = np.einsum("vp,vpki,vpkj->pij", w, jac, jac)  # Σ_v w JᵀJ   (P, 3, 3)
        g = np.einsum("vp,vpki,vpk->pi", w, jac, r)  # Σ_v w Jᵀr     (P, 3)
        A[~ok] = np.eye(3)
        g[~ok] = 0.0
        X[ok] -= np.linalg.solve(A, g[..., None])[..., 0][ok]  # X ← X − (JᵀWJ)⁻¹ JᵀWr
    return X


def dilution(rig: Rig, X: np.ndarray, views: np.ndarray) -> np.ndarray:
    """How much 2D noise grows in 3D: the worst-direction error per pixel, mm/px.

    With independent noise of σ px per axis in each view, the least-squares
    point has covariance ``σ² (Σ_v JᵥᵀJᵥ)⁻¹`` (Jᵥ the projection's Jacobian,
    px/mm); this returns the square root of its largest eigenvalue for σ = 1,
    the geometric dilution of precision. Two cameras facing each other see
    depth badly: their points have a large one.

    Parameters
    ----------
    rig:
        V cameras.
    X : (P, 3) float
        Points, mm.
    views : (V, P) bool
        The views each point is seen from.

    Returns
    -------
    (P,) float64
        mm per px; NaN where fewer than two views or X is NaN.
    """
    ok = (views.sum(axis=0) >= 2) & np.isfinite(X).all(axis=-1)
    _, jac = _jacobian(rig, np.where(ok[:, None], X, 0.0))
    A = np.einsum("vp,vpki,vpkj->pij", views.astype(float), jac, jac)  # (P, 3, 3)
    A[~ok] = np.eye(3)
    out = 1.0 / np.sqrt(np.linalg.eigvalsh(A)[:, 0])  # λ_max(A⁻¹) = 1 / λ_min(A)
    out[~ok] = np.nan
    return out


# --------------------------------------------------------------------------- robust steps


def triangulate_points(rig: Rig, uv: np.ndarray, conf: np.ndarray, *,
                       threshold: float = DEFAULT_THRESHOLD, rounds: int = 3
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate each point robustly: RANSAC over view pairs, then DLT and refinement.

    Parameters
    ----------
    rig:
        V cameras.
    uv : (V, P, 2) float
        Detections, px; NaN where missing.
    conf : (V, P) float
        Confidences; 0 where missing.
    threshold:
        Inlier distance as a fraction of each image's diagonal.
    rounds:
        Times the inliers are re-checked against the refined point.

    Returns
    -------
    X : (P, 3) float64
        World points, mm; NaN where fewer than two views agree.
    inliers : (V, P) bool
        The views each point was triangulated from.
    """
    uv, conf = _clean(uv, conf)
    tau = _tau(rig, threshold)
    P = uv.shape[1]
    xn = undistort_points(uv, rig.K, rig.dist)  # (V, P, 2)
    pairs = _view_pairs(len(rig))  # (V, H)
    Xh = dlt(xn[:, None], conf[:, None] * pairs[:, :, None], rig.R, rig.t)  # (H, P, 3)
    near = reprojection_error(rig, Xh, uv[:, None]) < 2 * tau[:, None, None]  # (V, H, P)
    X_lo = dlt(xn[:, None], conf[:, None] * near, rig.R, rig.t)  # local optimisation
    Xh = np.where(np.isfinite(X_lo), X_lo, Xh)
    err = reprojection_error(rig, Xh, uv[:, None])  # (V, H, P)
    best = _support(err, conf[:, None], tau).sum(axis=0).argmax(axis=0)  # (P,)
    inliers = (err[:, best, np.arange(P)] < tau[:, None]) & (conf > 0)  # (V, P)
    for _ in range(rounds):
        X = refine(rig, dlt(xn, conf * inliers, rig.R, rig.t), uv, conf * inliers)
        again = (reprojection_error(rig, X, uv) < tau[:, None]) & (conf > 0)
        if np.array_equal(again, inliers):
            break
        inliers = again
    else:  # not settled: the point of the last inliers
        X = refine(rig, dlt(xn, conf * inliers, rig.R, rig.t), uv, conf * inliers)
    few = inliers.sum(axis=0) < 2
    X[few] = np.nan
    inliers[:, few] = False
    return X, inliers


def fix_swaps(rig: Rig, uv: np.ndarray, conf: np.ndarray, *,
              threshold: float = DEFAULT_THRESHOLD
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exchange left and right labels in the views where they disagree with the others.

    Each left/right pair (shoulders, elbows, ...) is treated without its labels
    first. Any two of its detections in two different views, whichever their
    labels, give a candidate 3D point. A hypothesis is two candidates at least
    10 cm apart that share no detection; each view assigns its two detections
    to them as labelled or exchanged, whichever agrees better
    (:func:`_support`), and the most promising hypotheses are improved once
    from all the detections so assigned (local optimisation, as in
    LO-RANSAC). Which of the two points is the left one is the hypothesis'
    orientation. Exchanging a view's
    labels costs a quarter of its pair's confidence, and is done only where
    the exchanged labels agree well (half the pair's confidence) and two other
    views agree with the orientation as labelled (two detections always fit
    the point made from them, so two views alone prove nothing)::

        score(h, o) = Σ_v max(keep_v, exch_v − ¼ c_v)        c_v = c_left + c_right

    The hypothesis and orientation of highest score win, so the labels stay as
    detected unless the views clearly disagree, and then the majority of
    views keeps its labels: the detector is right more often than not. When as
    many views would be relabelled under one orientation as under the other
    (two of four), the images cannot tell, and the skeleton does: an elbow
    lies nearer its own shoulder than the other one (straight bones are
    shorter than crossed ones; likewise wrist-elbow, knee-hip, ankle-knee).
    The shoulders and the hips are oriented together, always: of the four
    combinations, the best-scoring one whose shoulders' and hips' left-right
    directions agree (a spine does not turn by 90°).

    Parameters
    ----------
    rig:
        V cameras.
    uv : (V, J, 2) float
        The 15 joints' detections, px; NaN where missing.
    conf : (V, J) float
        Confidences; 0 where missing.
    threshold:
        Inlier distance as a fraction of each image's diagonal.

    Returns
    -------
    uv : (V, J, 2) float64
        With the labels of each left/right pair exchanged where needed.
    conf : (V, J) float64
        Likewise.
    swapped : (V, J) bool
        True for both joints of every exchanged pair.
    """
    uv, conf = _clean(uv, conf)
    tau = _tau(rig, threshold)
    V, G = len(rig), len(LR_PAIRS)
    xn = undistort_points(uv, rig.K, rig.dist)[:, LR_PAIRS]  # (V, G, 2 side, 2)
    det, det_conf = uv[:, LR_PAIRS], conf[:, LR_PAIRS]  # (V, G, 2 side, 2), (V, G, 2 side)
    # Candidate points: detections (view a, side i) and (view b, side k), a < b.
    cand = np.array([(a, i, b, k) for a, b in combinations(range(V), 2)
                     for i in (0, 1) for k in (0, 1)]).T  # (4, C)
    C = cand.shape[1]
    side = np.zeros((V, C), dtype=int)
    weight = np.zeros((V, C))
    side[cand[0], np.arange(C)], side[cand[2], np.arange(C)] = cand[1], cand[3]
    weight[cand[0], np.arange(C)] = weight[cand[2], np.arange(C)] = 1.0
    v_, g_ = np.arange(V)[:, None, None], np.arange(G)
    pick = side[:, :, None]  # (V, C, 1): the side each view lends to a candidate
    X = dlt(xn[v_, g_, pick], det_conf[v_, g_, pick] * weight[..., None], rig.R, rig.t)  # (C, G, 3)
    sup = _support(reprojection_error(rig, X[:, :, None], det[:, None]), det_conf[:, None], tau)
    # Hypotheses: two candidates p < q sharing no detection; each view puts its
    # (left, right) on (p, q) -- straight -- or on (q, p) -- crossed.
    p, q = np.triu_indices(C, k=1)
    ends = cand[[0, 1]], cand[[2, 3]]  # (view, side) of each candidate's two detections
    shared = np.zeros(len(p), dtype=bool)
    for e in ends:
        for f in ends:
            shared |= (e[:, p] == f[:, q]).all(axis=0)
    p, q = p[~shared], q[~shared]
    left_on, right_on = sup[..., 0], sup[..., 1]  # (V, C, G)
    straight = left_on[:, p] + right_on[:, q]  # (V, Hy, G)
    crossed = right_on[:, p] + left_on[:, q]
    # Local optimisation of the most supported hypotheses: both points again, from
    # every view's detections as that view assigns them, where within τ.
    total = det_conf.sum(axis=-1)[:, None, :]  # (V, 1, G): the most support a view can give
    _, score = _labelled(straight, crossed, total)
    score[:, _too_close(X[p], X[q])] = -np.inf
    top = np.argsort(-score.max(axis=0), axis=0, kind="stable")[:_TOP]  # (K, G)
    v3 = np.arange(V)[:, None, None]
    side_p = (crossed[v3, top, g_] > straight[v3, top, g_]).astype(int)  # (V, K, G)
    refined = []
    for cands, sides_ in ((p[top], side_p), (q[top], 1 - side_p)):
        err = reprojection_error(rig, X[cands, g_][:, :, None], det[:, None])  # (V, K, G, 2)
        near = np.take_along_axis(err, sides_[..., None], axis=-1)[..., 0] < tau[:, None, None]
        X_lo = dlt(xn[v3, g_, sides_], det_conf[v3, g_, sides_] * near, rig.R, rig.t)
        refined.append(np.where(np.isfinite(X_lo), X_lo, X[cands, g_]))  # (K, G, 3)
    sup_p, sup_q = (_support(reprojection_error(rig, Y[:, :, None], det[:, None]),
                             det_conf[:, None], tau) for Y in refined)  # (V, K, G, 2)
    straight = sup_p[..., 0] + sup_q[..., 1]  # (V, K, G)
    crossed = sup_p[..., 1] + sup_q[..., 0]
    exchange, score = _labelled(straight, crossed, total)
    score[:, _too_close(*refined)] = -np.inf
    best = score.max(axis=0).argmax(axis=0)  # (G,)
    orient = score[:, best, g_].argmax(axis=0)  # (G,)
    exchange = exchange[:, :, best, g_]  # (2 o, V, G)
    # sides[o, g]: pair g's (left, right) 3D points if its orientation is o.
    points = np.stack([refined[0][best, g_], refined[1][best, g_]], axis=1)  # (G, 2, 3)
    sides = np.stack([points, points[:, ::-1]])  # (2 o, G, 2, 3)
    # The torso: the shoulders' left-right direction agrees with the hips' (a spine
    # does not turn by 90°), so the two pairs are oriented together.
    sh, hip = _TORSO
    combos = [(a, b) for a in (0, 1) for b in (0, 1)
              if not (sides[a, sh, 0] - sides[a, sh, 1]) @ (sides[b, hip, 0] - sides[b, hip, 1]) < 0]
    if combos:
        at = score[:, best, g_]  # (2 o, G)
        orient[sh], orient[hip] = max(combos, key=lambda c: at[c[0], sh] + at[c[1], hip])
    n = exchange.sum(axis=1)  # (2 o, G): views relabelled under either orientation
    for g in _LIMB_ORDER:  # parents first
        if n[0, g] == n[1, g] > 0:  # as many views one way as the other: the bones tell
            p_ = _PARENT_PAIR[g]
            parent = sides[orient[p_], p_]  # (2, 3)
            length = np.linalg.norm(sides[:, g] - parent, axis=-1).sum(axis=-1)  # (2 o,)
            if np.isfinite(length).all() and length[0] != length[1]:
                orient[g] = int(np.argmin(length))
    exchange = exchange[orient, :, g_].T  # (V, G)
    out_uv, out_conf = uv.copy(), conf.copy()
    left, right = LR_PAIRS[:, 0], LR_PAIRS[:, 1]
    for g in range(G):  # six pairs
        views = exchange[:, g]
        out_uv[views, left[g]], out_uv[views, right[g]] = uv[views, right[g]], uv[views, left[g]]
        out_conf[views, left[g]] = conf[views, right[g]]
        out_conf[views, right[g]] = conf[views, left[g]]
    swapped = np.zeros((V, J), dtype=bool)
    swapped[:, left] = swapped[:, right] = exchange
    return out_uv, out_conf, swapped


_DECIDE = 0.25
_AGREE = 0.5
"""Exchanging a view's left/right labels costs ``_DECIDE`` and needs the exchanged labels to
agree by ``_AGREE``, per unit of the pair's confidence (:func:`fix_swaps`)."""


def _labelled(straight: np.ndarray, crossed: np.ndarray, total: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Which views exchange their labels, and the score, under either orientation.

    ``straight, crossed (V, Hy, G)``: a view's support with its (left, right) on
    the hypothesis' points (p, q), or on (q, p); ``total (V, 1, G)``: its pair's
    confidence. Orientation o = 0 makes p the left point, o = 1 makes q.

    Returns ``exchange (2 o, V, Hy, G)`` bool and ``score (2 o, Hy, G)``.
    """
    keep = np.stack([straight, crossed])  # (2 o, V, Hy, G): the labels as detected
    exch = keep[::-1]  # ... and exchanged
    exchange = (exch - _DECIDE * total > keep) & (exch > _AGREE * total)
    # Two views must agree with the orientation as detected before any other is
    # relabelled: two detections always fit the point made from them.
    confirmed = (~exchange & (keep > _AGREE * total)).sum(axis=1) >= 2  # (2 o, Hy, G)
    exchange &= confirmed[:, None]
    return exchange, np.where(exchange, exch - _DECIDE * total, keep).sum(axis=1)


_TOP = 16
"""Hypotheses per left/right pair improved by local optimisation in :func:`fix_swaps`."""

_MIN_APART = 100.0
"""mm: a hypothesis of a left/right pair whose two points are closer explains nothing."""


def _too_close(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...) True where points a, b (..., 3) are closer than ``_MIN_APART`` (NaN: False)."""
    return np.linalg.norm(a - b, axis=-1) < _MIN_APART


_TORSO = (0, 3)
"""The shoulders' and the hips' pairs (LR_PAIRS order)."""

_PARENT_PAIR = {1: 0, 2: 1, 4: 3, 5: 4}
"""Left/right pair -> the pair its bones hang from (elbows on shoulders, ...; LR_PAIRS order)."""

_LIMB_ORDER = (1, 4, 2, 5)
"""Elbows, knees, wrists, ankles: each after the pair it hangs from."""


def select_people(rig: Rig, uv: SequenceOf[np.ndarray], conf: SequenceOf[np.ndarray], *,
                  threshold: float = DEFAULT_THRESHOLD
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pick, in every view, the person whose joints agree with the other views.

    Every pair of views (a, b) and every pair of their people (q_a, q_b) is a
    hypothesis: its joints are triangulated from those two detections and
    projected into every view, where each person scores (:func:`_support`,
    left/right-blind: a joint may match its own projection or its mirror's).
    The hypothesis whose views' best people score highest wins; each view keeps
    its best-scoring person, or none when fewer than three of that person's
    joints agree.

    Parameters
    ----------
    rig:
        V cameras.
    uv : V arrays (Q_v, J, 2)
        Each view's Q_v people, px; NaN where missing. Q_v may be 0.
    conf : V arrays (Q_v, J)
        Their confidences.
    threshold:
        Inlier distance as a fraction of each image's diagonal.

    Returns
    -------
    uv : (V, J, 2) float64
        The chosen person's joints per view; NaN where no one was chosen.
    conf : (V, J) float64
        Their confidences; 0 where no one was chosen.
    person : (V,) int64
        Index of the chosen person per view, -1 for none.
    """
    V = len(rig)
    if len(uv) != V or len(conf) != V:
        raise ValueError(f"expected {V} views of detections, got {len(uv)} and {len(conf)}")
    counts = [len(u) for u in uv]
    Q = max(counts, default=0)
    people = np.full((V, max(Q, 1), J, 2), np.nan)
    people_conf = np.zeros((V, max(Q, 1), J))
    for v in range(V):  # V views
        if counts[v]:
            people[v, :counts[v]], people_conf[v, :counts[v]] = _clean(uv[v], conf[v])
    tau = _tau(rig, threshold)
    xn = undistort_points(people, rig.K, rig.dist)  # (V, Q, J, 2)
    hyp = [(a, qa, b, qb) for a, b in combinations(range(V), 2)
           for qa in range(counts[a]) for qb in range(counts[b])]
    if not hyp:  # people in one view only: nothing to agree with
        return np.full((V, J, 2), np.nan), np.zeros((V, J)), np.full(V, -1)
    a, qa, b, qb = (np.array(col) for col in zip(*hyp))
    Hn = len(hyp)
    pick = np.zeros((V, Hn), dtype=int)
    pick[a, np.arange(Hn)], pick[b, np.arange(Hn)] = qa, qb
    use = np.zeros((V, Hn))
    use[a, np.arange(Hn)] = use[b, np.arange(Hn)] = 1.0
    v_ = np.arange(V)[:, None]
    Xh = dlt(xn[v_, pick], people_conf[v_, pick] * use[..., None], rig.R, rig.t)  # (Hn, J, 3)
    err_own = reprojection_error(rig, Xh[:, None], people[:, None])  # (V, Hn, Q, J)
    err_mirror = reprojection_error(rig, Xh[:, MIRROR][:, None], people[:, None])
    err = np.minimum(err_own, err_mirror)
    support = _support(err, people_conf[:, None], tau).sum(axis=-1)  # (V, Hn, Q)
    best = support.max(axis=2).sum(axis=0).argmax()
    person = support[:, best].argmax(axis=1)  # (V,)
    agree = ((err[np.arange(V), best, person] < tau[:, None])
             & (people_conf[np.arange(V), person] > 0)).sum(axis=1)
    person = np.where((agree >= _MIN_PERSON_JOINTS) & (np.array(counts) > 0), person, -1)
    chosen = person >= 0
    out_uv = np.full((V, J, 2), np.nan)
    out_conf = np.zeros((V, J))
    out_uv[chosen] = people[chosen, person[chosen]]
    out_conf[chosen] = people_conf[chosen, person[chosen]]
    return out_uv, out_conf, person.astype(np.int64)


# --------------------------------------------------------------------------- the whole job


def triangulate(rig: Rig, uv: np.ndarray | SequenceOf[np.ndarray],
                conf: np.ndarray | SequenceOf[np.ndarray], *,
                threshold: float = DEFAULT_THRESHOLD) -> Triangulation:
    """The 15 joints of one frame from V views' 2D detections, robustly.

    Steps 1–4 of the module docstring: choose the person, fix left/right
    swaps, triangulate each joint by RANSAC, DLT and refinement.

    Parameters
    ----------
    rig:
        The V cameras, in the order of the detections.
    uv : (V, J, 2) float, or V arrays (Q_v, J, 2)
        The 15 joints in pixels, one person per view, or each view's Q_v
        people (e.g. ``Detections.joints()`` of each camera); NaN where missing.
    conf : (V, J) float, or V arrays (Q_v, J)
        Confidences; 0 where missing.
    threshold:
        Inlier distance as a fraction of each image's diagonal
        (:data:`DEFAULT_THRESHOLD`).

    Returns
    -------
    Triangulation
    """
    if isinstance(uv, np.ndarray) and uv.ndim == 3:
        uv, conf = _clean(uv, conf)
        person = np.where((conf > 0).any(axis=1), 0, -1)
    else:
        uv, conf, person = select_people(rig, uv, conf, threshold=threshold)
    if uv.shape != (len(rig), J, 2):
        raise ValueError(f"expected detections of {len(rig)} views × {J} joints, got {uv.shape}")
    uv, conf, swapped = fix_swaps(rig, uv, conf, threshold=threshold)
    X, inliers = triangulate_points(rig, uv, conf, threshold=threshold)
    err = reprojection_error(rig, X, uv)
    n = inliers.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        residual = np.sqrt(np.where(inliers, err**2, 0.0).sum(axis=0) / n)
        confidence = np.where(n > 0, (conf * inliers).sum(axis=0) / n, 0.0)
    residual[n == 0] = np.nan
    return Triangulation(joints=X, confidence=confidence, residual=residual,
                         dilution=dilution(rig, X, inliers), inliers=inliers,
                         keypoints=uv, keypoint_confidence=conf, swapped=swapped,
                         person=person.astype(np.int64))


def triangulate_sequence_frame(
    sequence: Sequence, frame: int, cameras: SequenceOf[str] | None = None, *,
    layout: str | KeypointLayout | None = None, threshold: float = DEFAULT_THRESHOLD,
) -> Triangulation:
    """Read one frame's keypoint files of a sequence and triangulate the 15 joints.

    Parameters
    ----------
    sequence:
        An opened sequence with ``keypoints/<cam>/`` folders.
    frame:
        The frame.
    cameras:
        The cameras to use (default: every camera with keypoints). A camera
        without a file for this frame counts as one that saw no one.
    layout:
        The keypoints' layout or its name; by default told by their count.
    threshold:
        Inlier distance as a fraction of each image's diagonal.

    Returns
    -------
    Triangulation
        ``joints (J, 3)`` mm and ``confidence (J,)``, views in the order of
        ``cameras``.

    Raises
    ------
    InputError
        Fewer than two cameras with keypoints, a camera without a keypoint
        folder, a frame out of range, a bad keypoint file.
    """
    names = (list(cameras) if cameras is not None
             else [c for c in sequence.camera_names if sequence.has_keypoints(c)])
    if len(names) < 2:
        raise InputError(f"triangulation needs keypoints from two cameras or more, got {names}",
                         path=sequence.root / "keypoints", field="cameras")
    uv, conf = [], []
    for name in names:  # V cameras
        det = sequence.read_keypoints(name, frame, layout)
        u, c = det.joints() if det is not None else (np.zeros((0, J, 2)), np.zeros((0, J)))
        uv.append(u)
        conf.append(c)
    return triangulate(sequence.rig.subset(names), uv, conf, threshold=threshold)
