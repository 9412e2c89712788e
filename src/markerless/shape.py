"""The body's shape fitted to the silhouettes: per-part radii at the first tracked poses.

The subject fit (:func:`markerless.body.fit.fit_subject`) finds the segment
lengths from the joints, and scales every radius with the body's size: a
broad-shouldered or a slim person, loose clothes, a belly, get the preset's
cones. The radii are not in the joints; they are in the silhouettes. Given the
states of the first W tracked frames and their observations, :func:`fit_radii`
looks for the per-part factors on the radii that the tracker's own likelihood
prefers over those frames,

    s* = argmax_s Σ_f log p(Z_f | X_f; model with radii × s),

by a coordinate search on log s: each group of parts (a part and its mirror
share one factor) tries ``× e^{±h}`` in turn and keeps a move that raises the
sum, for steps h = 0.2, 0.1, 0.05, within ``[lower, upper]``. The likelihood's
region term pulls a cone in where it lies on background, its mismatch term pushes
it out where foreground is left uncovered, so the sum balances the two.

Lengths stay as the joints made them. Where no joints were given (a first
pose found from the images), the lengths come from the person's height and the
preset's proportions, and the radii are what this fit can still bring to the
person.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from markerless.body import BodyModel

__all__ = ["STEPS", "fit_radii", "radius_groups"]

STEPS = (0.2, 0.1, 0.05)
"""The coordinate search's steps on the log of a radius factor."""


def radius_groups(model: BodyModel) -> NDArray[np.int64]:
    """``(K,)`` int: the group of each part, a part and its ``mirror`` sharing one (the group of its first part)."""
    return np.array([p.mirror if p.mirror >= 0 else k for k, p in enumerate(model.parts)], dtype=np.int64)


def fit_radii(model: BodyModel, total: Callable[[BodyModel], float], *, lower: float = 0.6, upper: float = 1.6,
              steps: tuple[float, ...] = STEPS) -> NDArray[np.float64]:
    """Per-part radius factors ``(K,)`` that raise ``total(model with radii × factors)``.

    ``total(model)``: the summed log-likelihood of the fixed states over the fitting
    frames for a body with ``model``'s sizes (e.g. ``Σ_f likelihood(X_f, Z_f)``);
    called once per trial, at most ``2 · groups · len(steps)`` times plus once.
    Factors stay within ``[lower, upper]``; a part and its mirror share theirs.
    """
    groups = radius_groups(model)
    log_s = np.zeros(model.K)
    best = total(model)
    lo, hi = np.log(lower), np.log(upper)
    for h in steps:
        for g in np.unique(groups):
            for sign in (1.0, -1.0):
                trial = log_s.copy()
                trial[groups == g] = np.clip(trial[groups == g] + sign * h, lo, hi)
                if np.array_equal(trial, log_s):
                    continue
                value = total(model.with_sizes(radius_scale=np.exp(trial)))
                if value > best:
                    log_s, best = trial, value
                    break
    return np.exp(log_s)
