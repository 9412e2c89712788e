"""Confidence without ground truth: how far the states the likelihood cannot tell apart move each joint.

On a real recording there is no error to plot. What the filters compute each frame
says something all the same: they score hundreds of states around the estimate
(the hierarchical filter's coarse set and fine particles, Condensation's particles,
the annealed filter's last layer), and where the silhouettes pin a joint down only
the states that put it in one place score well, while where they cannot tell (an arm
in front of the body, a forearm along the line of sight) states that put it elsewhere
score as well as the estimate.

:func:`joint_spread` measures that: each scored state i gets the tempered weight

    w_i ∝ exp(β (ℓ_i − max_i ℓ_i))                                          (1)

of its log-likelihood ℓ_i, and joint j's spread is the weighted root-mean-square
distance of its position in those states from its position in the estimate,

    s_j = sqrt( Σ_i w_i |X_ij − X̂_j|² ),                                   (2)

in mm, per frame. With β = 1 the weights are the likelihood itself (eq. 3 of Dong &
DeSouza, as the filters weigh particles); β < 1 flattens them, as the annealed
particle filter's layers do (Deutscher et al. 2000), which lets more of the states
near the best count. β = :data:`SPREAD_BETA` was chosen on the tuning set
(docs/results.md, "Confidence without ground truth").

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
motion capture", 2009, eq. (3). J. Deutscher, A. Blake, I. Reid, "Articulated body
motion capture by annealed particle filtering", CVPR 2000 (tempered weights).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SPREAD_BETA", "joint_spread"]

SPREAD_BETA = 1.0
"""β of eq. (1), chosen on the tuning set (docs/results.md)."""


def joint_spread(joints: np.ndarray, log_likelihood: np.ndarray, centre: np.ndarray,
                 beta: float = SPREAD_BETA) -> np.ndarray:
    """Per-joint spread of the scored states around the estimate, eqs. (1)-(2).

    Parameters
    ----------
    joints : (S, J, 3) mm
        The joints of the S states scored in a frame.
    log_likelihood : (S,)
        Their log-likelihoods (−inf or NaN: weight 0).
    centre : (J, 3) mm
        The estimate's joints.
    beta:
        The temperature β > 0 of the weights.

    Returns
    -------
    (J,) mm
        s_j; NaN when no state has a finite log-likelihood.
    """
    joints, ll = np.asarray(joints, np.float64), np.asarray(log_likelihood, np.float64)
    if joints.ndim != 3 or joints.shape[0] != ll.shape[0] or joints.shape[1:] != np.shape(centre):
        raise ValueError(f"need joints (S, J, 3), log_likelihood (S,), centre (J, 3); got {joints.shape}, "
                         f"{ll.shape}, {np.shape(centre)}")
    if not beta > 0:
        raise ValueError(f"beta must be positive, got {beta}")
    finite = np.isfinite(ll)
    if not finite.any():
        return np.full(joints.shape[1], np.nan)
    lw = np.where(finite, beta * (np.where(finite, ll, 0.0) - ll[finite].max()), -np.inf)  # eq. (1), log
    w = np.exp(lw)
    w /= w.sum()
    d2 = ((joints - centre) ** 2).sum(axis=-1)  # (S, J)
    return np.sqrt(w @ d2)  # eq. (2)
