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

The reported spread is the larger, joint by joint (:func:`frame_spread`):

    s_j = max(s_j^body, s_j^part).                                             (3)

On the tuning set its Spearman correlation with the true joint error is 0.45, against
0.38 for s^body alone and 0.43 for s^part alone; β, the sets and the maximum were chosen
there (docs/tuning.md, "The joint spread").

What it measures, and what not: the spread is the width of the likelihood around the
estimate *among the states the filter happened to score*, in joint space. It grows
where the silhouettes are ambiguous and where the filter's proposals are wide. It
does not see a consistent mistake (a limb locked onto the wrong silhouette that all
states agree on, a left/right swap the particles never reached), a body model whose
sizes are wrong, or an error the likelihood rewards: it ranks joints and frames by
how much to trust them, it is not an error bar in mm.

References
----------
Y. Dong, G. N. DeSouza, "A new hierarchical particle filtering for markerless human
motion capture", 2009, eqs. (3) and (7). J. Deutscher, A. Blake, I. Reid, "Articulated
body motion capture by annealed particle filtering", CVPR 2000 (tempered weights).
"""

from __future__ import annotations

import numpy as np

from markerless.body import BodyModel, joint_positions

__all__ = ["PART_BETA", "SPREAD_BETA", "frame_spread", "joint_spread"]

SPREAD_BETA = 1.0
"""β of eq. (1) with the whole body's log-likelihood."""

PART_BETA = 8.0
"""β of eq. (1) with each joint's part's log-likelihood, chosen on the tuning set (docs/tuning.md)."""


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


def frame_spread(model: BodyModel, estimate: np.ndarray, states: np.ndarray, log_likelihood: np.ndarray,
                 part_states: np.ndarray, parts: np.ndarray) -> np.ndarray:
    """A frame's joint spread, eq. (3): the larger of the whole body's and the parts' spread.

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

    Returns
    -------
    (J,) mm; NaN only where neither set has a finite log-likelihood.
    """
    centre = joint_positions(model, np.asarray(estimate, np.float64)[None])[0]
    body = joint_spread(joint_positions(model, states), log_likelihood, centre, SPREAD_BETA)
    part = joint_spread(joint_positions(model, part_states), np.asarray(parts)[:, list(model.joint_parts)], centre,
                        PART_BETA)
    return np.fmax(body, part)
