"""Confidence without ground truth: how far the states the likelihood cannot tell apart move each joint.

On a real recording there is no error to plot. What the filters compute each frame
says something all the same: they score hundreds of states around the estimate
(the hierarchical filter's coarse set, fine particles and limb-search draws,
Condensation's particles, the annealed filter's last layer), and where the
silhouettes pin a joint down only the states that put it in one place score well,
while where they cannot tell (an arm in front of the body, a forearm along the line
of sight) states that put it elsewhere score as well as the estimate.

:func:`joint_spread` measures that. Each scored state i gets, for each joint j, the
tempered weight

    w_ij ∝ exp(β (ℓ_ij − max_i ℓ_ij))                                          (1)

of a log-likelihood ℓ_ij, and joint j's spread is the weighted root-mean-square
distance of its position in those states from its position in the estimate,

    s_j = sqrt( Σ_i w_ij |X_ij − X̂_j|² ),                                     (2)

in mm, per frame. Two choices of ℓ are combined:

- the whole body's, ℓ_ij = ℓ_i (eq. 3 of Dong & DeSouza), β = 1, over every state the
  filter scored (:meth:`Filter.scored`): with the hierarchical filter's exploration and
  limb search these reach far from the estimate, so s_j^body sees a limb that could be
  somewhere else altogether;
- the part's, ℓ_ij = λ_ik with k the part that carries joint j (the per-part body
  weight of eq. 7), β = :data:`PART_BETA`, over the states whose per-part values the
  filter kept (:meth:`Filter.scored_parts`, the hierarchical filter's coarse set): a
  part's own fit says whether *that* joint is pinned down, where the whole body's lets a
  well-placed leg vouch for a lost arm.

The larger of the two, joint by joint, is the states' spread,

    s_j^states = max(s_j^body, s_j^part).                                      (3)

Both miss a mistake all the scored states agree on. Where it puts the joint off the
person, the masks show it: :func:`off_silhouette` is the distance d_vj from joint j's
projection in view v to the nearest foreground pixel, in mm at the joint's depth (0 on
the silhouette). The reported spread (:func:`frame_spread`) adds its mean over the V views
that see the person,

    s_j = s_j^states + c · (1/V) Σ_v d_vj,   c = :data:`SILHOUETTE_WEIGHT`.      (4)

A frame's spread comes from a few hundred scored states and is noisy, while a joint's
true error changes slowly. So the spread a run reports (:func:`smooth_spread`) blends each
frame's eq. (4) with that joint's mean over the frames around it,

    s'_fj = (1 − λ) s_fj + λ · mean_{|f' − f| ≤ K} s_f'j,   λ = :data:`TEMPORAL_WEIGHT`, K = :data:`TEMPORAL_FRAMES`,   (5)

the window cut short at the run's ends. It needs the frames after f, so a run writes it
at its end.

On the tuning set the Spearman correlation of s' with the true joint error is 0.492,
against 0.475 for eq. (4), 0.453 for eq. (3), 0.38 for s^body alone and 0.43 for s^part
alone; β, the sets, the maximum, c, the mean over views, λ and K were chosen there
(docs/tuning.md, "The joint spread").

What it measures, and what not: the spread is the width of the likelihood around the
estimate *among the states the filter happened to score*, in joint space. It grows
where the silhouettes are ambiguous and where the filter's proposals are wide. It
does not see a consistent mistake that stays on the silhouettes (a limb locked onto the
wrong part of them that all states agree on, a left/right swap the particles never
reached), a body model whose
sizes are wrong, or an error the likelihood rewards: it ranks joints and frames by
how much to trust them, it is not an error bar in mm.

References
----------
Y. Dong, G. N. DeSouza, "A new hierarchical particle filtering for markerless human
motion capture", 2009, eqs. (3) and (7). J. Deutscher, A. Blake, I. Reid, "Articulated
body motion capture by annealed particle filtering", CVPR 2000 (tempered weights).
"""

from __future__ import annotations

import cv2
import numpy as np

from markerless.body import BodyModel, joint_positions
from markerless.cameras import Rig

__all__ = ["PART_BETA", "SILHOUETTE_WEIGHT", "SPREAD_BETA", "TEMPORAL_FRAMES", "TEMPORAL_WEIGHT", "frame_spread",
           "joint_spread", "mean_off_silhouette", "off_silhouette", "smooth_spread"]

SPREAD_BETA = 1.0
"""β of eq. (1) with the whole body's log-likelihood."""

PART_BETA = 8.0
"""β of eq. (1) with each joint's part's log-likelihood, chosen on the tuning set (docs/tuning.md)."""

SILHOUETTE_WEIGHT = 2.0
"""c of eq. (4): mm of spread per mm off the silhouettes, chosen on the tuning set (docs/tuning.md)."""

TEMPORAL_WEIGHT = 0.5
"""λ of eq. (5): the share of the mean over the frames around, chosen on the tuning set (docs/tuning.md)."""

TEMPORAL_FRAMES = 10
"""K of eq. (5): the frames on either side that the mean takes, chosen on the tuning set (docs/tuning.md)."""


def joint_spread(joints: np.ndarray, log_likelihood: np.ndarray, centre: np.ndarray,
                 beta: float = SPREAD_BETA) -> np.ndarray:
    """Per-joint spread of the scored states around the estimate, eqs. (1)-(2).

    Parameters
    ----------
    joints : (S, J, 3) mm
        The joints of the S states scored in a frame.
    log_likelihood : (S, J) or (S,)
        Each joint's log-likelihood in each state: λ_ik of the part carrying it
        (``parts[:, model.joint_parts]``); or one per state, the whole body's, shared
        by every joint. −inf or NaN: weight 0.
    centre : (J, 3) mm
        The estimate's joints.
    beta:
        The temperature β > 0 of the weights.

    Returns
    -------
    (J,) mm
        s_j; NaN for a joint that no state gives a finite log-likelihood.
    """
    joints, ll = np.asarray(joints, np.float64), np.asarray(log_likelihood, np.float64)
    if ll.ndim == 1 and joints.ndim == 3 and len(ll) == len(joints):
        ll = np.broadcast_to(ll[:, None], joints.shape[:2])  # the whole body's, every joint alike
    if joints.ndim != 3 or ll.shape != joints.shape[:2] or joints.shape[1:] != np.shape(centre):
        raise ValueError(f"need joints (S, J, 3), log_likelihood (S, J) or (S,), centre (J, 3); got {joints.shape}, "
                         f"{np.shape(log_likelihood)}, {np.shape(centre)}")
    if not beta > 0:
        raise ValueError(f"beta must be positive, got {beta}")
    finite = np.isfinite(ll)  # (S, J)
    best = np.where(finite, ll, -np.inf).max(axis=0)  # (J,)
    lw = np.where(finite, beta * (np.where(finite, ll, 0.0) - np.where(np.isfinite(best), best, 0.0)), -np.inf)
    w = np.exp(lw)  # eq. (1), unnormalised: the best state of each joint has weight 1
    total = w.sum(axis=0)  # (J,), 0 where no state is finite
    d2 = ((joints - centre) ** 2).sum(axis=-1)  # (S, J)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt((w * d2).sum(axis=0) / total)  # eq. (2); 0/0 = NaN where no weight


def off_silhouette(rig: Rig, masks: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """How far each joint projects from the person's silhouette in each view, in mm at its depth.

    Parameters
    ----------
    rig:
        The V cameras.
    masks : (V, H, W) bool
        The foreground of each view (:class:`~markerless.observe.Observation`'s ``masks``).
    joints : (J, 3) world mm

    Returns
    -------
    (V, J) mm
        d_vj of eq. (4): the distance in pixels from the joint's projection to the nearest
        foreground pixel (0 on the foreground; OpenCV's 5×5 chamfer distance, within 2 % of
        the Euclidean), times its depth over the focal length. A projection outside the
        image is moved to its nearest pixel first and the move added (an upper bound). NaN
        where view v has no foreground or the joint lies behind the camera.
    """
    masks, joints = np.asarray(masks, bool), np.asarray(joints, np.float64)
    uv, depth = rig.project(joints), rig.depth(joints)  # (V, J, 2), (V, J)
    out = np.full(depth.shape, np.nan)
    for v, cam in enumerate(rig):  # one distance transform per view
        rows, cols = np.flatnonzero(masks[v].any(axis=1)), np.flatnonzero(masks[v].any(axis=0))
        ok = depth[v] > 0
        if not rows.size or not ok.any():
            continue
        W, H = rig.sizes[v]  # the view's own image: the corner [:H, :W] of a rig of mixed sizes
        pix = np.clip(uv[v, ok], 0, [W - 1, H - 1])  # (J', 2) the image's nearest pixel centres
        moved = np.linalg.norm(uv[v, ok] - pix, axis=1)
        ij = np.rint(pix).astype(np.intp)
        # the window holding the foreground and the joints: its distance transform is the whole image's there
        r0, r1 = min(rows[0], ij[:, 1].min()), max(rows[-1], ij[:, 1].max()) + 1
        c0, c1 = min(cols[0], ij[:, 0].min()), max(cols[-1], ij[:, 0].max()) + 1
        background = (~masks[v, r0:r1, c0:c1]).astype(np.uint8)
        dist = cv2.distanceTransform(background, cv2.DIST_L2, 5)  # 5×5 chamfer: within 2 % of Euclidean
        px = dist[ij[:, 1] - r0, ij[:, 0] - c0] + moved
        out[v, ok] = px * depth[v, ok] / np.mean(cam.focal)
    return out


def frame_spread(model: BodyModel, estimate: np.ndarray, states: np.ndarray, log_likelihood: np.ndarray,
                 part_states: np.ndarray, parts: np.ndarray, off: np.ndarray | None = None) -> np.ndarray:
    """A frame's joint spread, eq. (4): the larger of the whole body's and the parts' spread, plus the
    joints' distance off the silhouettes.

    Parameters
    ----------
    model:
        The body model (its ``joint_parts``: the part carrying each joint).
    estimate : (D,)
        The frame's estimate X̂.
    states, log_likelihood : (S, D) and (S,)
        Every state the filter scored, and its whole-body log-likelihood (``Filter.scored``).
    part_states, parts : (S', D) and (S', K)
        The states whose per-part values it kept, and those values (``Filter.scored_parts``).
    off : (V, J) mm, optional
        The estimate's joints' distance off the silhouettes (:func:`off_silhouette`); NaN
        entries (views that do not see the person) are left out of the mean. None: eq. (3)
        alone.

    Returns
    -------
    (J,) mm; NaN only where neither set has a finite log-likelihood.
    """
    centre = joint_positions(model, np.asarray(estimate, np.float64)[None])[0]
    body = joint_spread(joint_positions(model, states), log_likelihood, centre, SPREAD_BETA)
    part = joint_spread(joint_positions(model, part_states), np.asarray(parts)[:, list(model.joint_parts)], centre,
                        PART_BETA)
    spread = np.fmax(body, part)  # eq. (3)
    return spread if off is None else spread + SILHOUETTE_WEIGHT * mean_off_silhouette(off)  # eq. (4)


def mean_off_silhouette(off: np.ndarray) -> np.ndarray:
    """(1/V) Σ_v d_vj of eq. (4): ``off (V, J)`` mm (:func:`off_silhouette`) averaged over the views
    with a finite value -> ``(J,)`` mm, 0 for a joint that no view sees."""
    off = np.asarray(off, np.float64)
    seen = np.isfinite(off)
    return np.where(seen, off, 0.0).sum(axis=0) / np.maximum(seen.sum(axis=0), 1)


def smooth_spread(spread: np.ndarray, weight: float = TEMPORAL_WEIGHT, frames: int = TEMPORAL_FRAMES) -> np.ndarray:
    """Eq. (5): a run's per-frame spreads ``(F, J)`` mm (eq. 4, in frame order) -> ``(F, J)`` mm.

    Each value is blended, with ``weight``, with the mean of the same joint's finite values
    over the ``frames`` frames on either side and its own (fewer at the run's ends). A NaN
    (a frame with no finite likelihood) stays NaN and is left out of its neighbours' means.
    """
    s = np.asarray(spread, np.float64)
    finite = np.isfinite(s)
    zero = np.zeros((1, s.shape[1]))
    total = np.concatenate([zero, np.cumsum(np.where(finite, s, 0.0), axis=0)])  # window sums by differences
    count = np.concatenate([zero, np.cumsum(finite, axis=0)])
    f = np.arange(len(s))
    lo, hi = np.maximum(f - frames, 0), np.minimum(f + frames + 1, len(s))
    with np.errstate(invalid="ignore"):
        mean = (total[hi] - total[lo]) / (count[hi] - count[lo])  # 0 / 0 only where s is NaN too
    return (1 - weight) * s + weight * mean
