"""Condensation: the plain sampling-importance-resampling particle filter.

Isard & Blake's Condensation (1998) keeps N weighted particles ``(s_j, π_j)``
and, every frame,

1. **selects** N particles from the previous set with probability π_j
   ("binary subdivision" on the cumulative weights = multinomial resampling;
   the scheme is a setting);
2. **predicts** each one with the motion model, here the same first-order
   model as the hierarchical filter (Dong & DeSouza eq. 2,
   :func:`markerless.dynamics.predict`):
   ``s' = s + A (X̂(t) − X̂(t−1)) + B ω`` with ``A = 0.2``,
   ``B = noise_scale · diag(δ)``;
3. **measures**: π_j ∝ p(Z | s'_j), the frame's likelihood;
4. **estimates** the state as the weighted mean ``Σ π_j s'_j`` (the default)
   or the particle of largest weight.

It is the baseline the hierarchical filter is compared with (paper, Table 2
and Fig. 4, with 600-1500 particles).  Its cost is exactly N likelihood
evaluations per frame (N + 1 with ``score_estimate``).

The weighted mean treats angles as plain numbers.  That is sound here: a
tracker's cloud spreads over a few δ (a few degrees) around the estimate,
far from the ±π wrap, and the unbounded heading is tracked unwrapped.

References
----------
- M. Isard and A. Blake, "CONDENSATION -- conditional density propagation
  for visual tracking", IJCV 29(1):5-28, 1998.
- Y. Dong and G. N. DeSouza, "A new hierarchical particle filtering for
  markerless human motion capture", IEEE Workshop on Computational
  Intelligence for Visual Intelligence (CIVI), 2009 (eq. 2; Condensation as
  the baseline).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from markerless.filters.base import ParticleSetFilter, StepResult, weighted_mean
from markerless.filters.resampling import RESAMPLERS
from markerless.filters.weights import as_log_weights, ess, normalise
from markerless.schema import COUNT, NON_NEGATIVE, POSITIVE, check_fields, choices, setting
from markerless.scoring import ScoreFn

if TYPE_CHECKING:
    from markerless.body.model import BodyModel

__all__ = ["Condensation", "CondensationSettings"]

ESTIMATORS = ("mean", "max")


@dataclass(frozen=True)
class CondensationSettings:
    """Settings of :class:`Condensation` (checked on construction, :mod:`markerless.schema`).

    Attributes
    ----------
    n_particles:
        N, particles per frame (paper's comparison: 600, 1000, 1500).
    A:
        Velocity gain of eq. (2) (paper: 0.2).
    noise_scale:
        B = noise_scale · diag(δ) (paper: 1).
    resampling:
        Scheme of :mod:`markerless.filters.resampling` ("multinomial" is
        Isard & Blake's binary subdivision).
    estimator:
        "mean" (weighted mean) or "max" (the particle of largest weight).
    score_estimate:
        Score the estimate once more so that ``log_likelihood`` is its own
        (one extra evaluation per frame).
    """

    n_particles: int = setting(1500, rule=COUNT)
    A: float = setting(0.2, rule=NON_NEGATIVE)
    noise_scale: float = setting(1.0, rule=POSITIVE)
    resampling: str = setting("multinomial", rule=choices(RESAMPLERS))
    estimator: str = setting("mean", rule=choices(ESTIMATORS))
    score_estimate: bool = setting(False)

    def __post_init__(self) -> None:
        check_fields(self)


class Condensation(ParticleSetFilter):
    """Isard & Blake's Condensation with the eq. (2) motion model.

    Parameters
    ----------
    model:
        Body model (limits only).
    delta:
        ``(D,)`` δ, or ``None`` for the shipped default.
    settings:
        :class:`CondensationSettings`.

    State (:meth:`get_state`)
    -------------------------
    ``particles (N, D)``, ``log_weights (N,)`` (the last frame's
    log-likelihoods), ``x_hat (D,)``, ``x_hat_prev (D,)``.

    Step diagnostics
    ----------------
    ``particles (N, D)`` the weighted cloud, ``log_weights (N,)``, ``parts (N, K)``
    their per-part log-likelihoods, ``ess ()`` its effective sample size, ``best_log_likelihood ()``.

    ``StepResult.log_likelihood`` is the estimate's own with
    ``score_estimate``, else the best particle's.
    """

    name = "condensation"

    def __init__(
        self, model: BodyModel, delta: ArrayLike | None = None, settings: CondensationSettings | None = None
    ) -> None:
        super().__init__(model, delta)
        self.settings = CondensationSettings() if settings is None else settings
        self.N = self.settings.n_particles

    @staticmethod
    def scored(step: StepResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The N particles ``(N, D)`` and their log-likelihoods ``(N,)``."""
        return step.diagnostics["particles"], step.diagnostics["log_weights"]

    @staticmethod
    def scored_parts(step: StepResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The N particles ``(N, D)`` and their per-part log-likelihoods ``(N, K)``."""
        return step.diagnostics["particles"], step.diagnostics["parts"]

    def step(self, score: ScoreFn) -> StepResult:
        """Select, predict, measure, estimate (Isard & Blake 1998, §4)."""
        self._require_initialised()
        cfg = self.settings
        # select by π(t−1), then eq. (2): s + A (X̂(t) − X̂(t−1)) + B ω, clipped to the limits
        s = self._select_and_predict(cfg.resampling, cfg.A, cfg.noise_scale * self.delta)
        res = self._evaluate(score, s)
        lw = as_log_weights(res.total)  # (N,) π ∝ p(Z | s), NaN -> -inf
        W = normalise(lw)
        best = int(np.argmax(lw))
        estimate = weighted_mean(s, W) if cfg.estimator == "mean" else s[best].copy()
        return self._finish_step(
            score, s, lw, estimate, float(lw[best]), self.N,
            score_estimate=cfg.score_estimate,
            diagnostics={
                "particles": s.copy(),
                "log_weights": lw.copy(),
                "parts": res.parts,
                "ess": np.asarray(ess(lw)),
                "best_log_likelihood": np.asarray(lw[best]),
            },
        )
