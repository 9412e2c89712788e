"""The annealed particle filter (APF) of Deutscher, Blake & Reid.

Plain Condensation needs a number of particles that grows exponentially with
the dimension of the state.  The APF instead searches each frame in L
*layers* of N particles, like simulated annealing: in layer m the particles
are weighted by a flattened likelihood ``w ∝ p(Z | x)^β_m`` (small β: broad,
many survivors; larger β: sharper), then resampled and diffused with noise
that shrinks from layer to layer, so the cloud narrows onto the likelihood's
peak.  One frame, layers numbered forward from 0 (the papers count down from
M to 1)::

    x ← predict(resample(x, W_prev))           eq. (2) drift, noise σ_0 = scale·δ
    for m = 0 .. L−1:
        ℓ  = log p(Z | x)                      N evaluations
        β_m: survival rate D(β_m ℓ) = α        (annealing.beta_for_survival)
        W  = normalise(β_m ℓ)
        if m < L−1:
            x ← clip(resample(x, W) + σ_{m+1} ω),   σ_{m+1} = σ_m · sqrt(α)
    X̂ = Σ W_i x_i                              weighted mean of the last layer

β_m is chosen adaptively so that a fraction α (0.5) of the particles survives
each resampling (Deutscher & Reid 2005), and the covariance of the
diffusion shrinks as ``P_m = α P_{m−1}``, i.e. each layer's noise standard
deviation is the previous one's times sqrt(α)
(:func:`markerless.filters.annealing.annealing_noise_scales`).  The first
layer's noise is the eq. (2) motion model's, ``B = noise_scale · diag(δ)``,
with the velocity drift ``A (X̂(t) − X̂(t−1))``, so all three filters share
one motion model.  Between frames the last layer's weighted particles are
carried over (resampled by their tempered weights at the start of the next
frame).

β is capped at ``beta_max`` (1 by default: never sharper than the likelihood
itself); where the cap binds, more than α of the particles survive.  Angles
are averaged as plain numbers (see :mod:`markerless.filters.condensation`).

Cost: exactly ``N · L`` likelihood evaluations per frame (+1 with
``score_estimate``), 1000 with the defaults.

References
----------
- J. Deutscher, A. Blake and I. Reid, "Articulated body motion capture by
  annealed particle filtering", CVPR 2000, pp. 126-133.
- J. Deutscher and I. Reid, "Articulated body motion capture by stochastic
  search", IJCV 61(2):185-205, 2005 (survival rate α, ``P_m = α P_{m−1}``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from markerless.dynamics import predict
from markerless.filters.annealing import annealing_noise_scales, beta_for_survival, survival_rate
from markerless.filters.base import ParticleSetFilter, StepResult, weighted_mean
from markerless.filters.resampling import RESAMPLERS, resample
from markerless.filters.weights import as_log_weights, normalise
from markerless.schema import COUNT, NON_NEGATIVE, OPEN_UNIT, POSITIVE, check_fields, choices, setting
from markerless.scoring import ScoreFn

if TYPE_CHECKING:
    from markerless.body.model import BodyModel

__all__ = ["AnnealedParticleFilter", "APFSettings"]


@dataclass(frozen=True)
class APFSettings:
    """Settings of :class:`AnnealedParticleFilter` (checked on construction, :mod:`markerless.schema`).

    Attributes
    ----------
    n_particles:
        N, particles per layer.
    n_layers:
        L, annealing layers per frame.
    survival_rate:
        α in (0, 1), the fraction of particles kept by each layer's
        resampling; also the per-layer shrink of the noise covariance.
    A:
        Velocity gain of the eq. (2) drift between frames (0.2).
    noise_scale:
        First layer's noise std = noise_scale · δ.
    beta_max:
        Largest β of a layer (> 0).
    resampling:
        Resampling scheme name (default multinomial).
    score_estimate:
        Score the estimate once more so that ``log_likelihood`` is its own.
    """

    n_particles: int = setting(200, rule=COUNT)
    n_layers: int = setting(5, rule=COUNT)
    survival_rate: float = setting(0.5, rule=OPEN_UNIT)
    A: float = setting(0.2, rule=NON_NEGATIVE)
    noise_scale: float = setting(1.0, rule=POSITIVE)
    beta_max: float = setting(1.0, rule=POSITIVE)
    resampling: str = setting("multinomial", rule=choices(RESAMPLERS))
    score_estimate: bool = setting(False)

    def __post_init__(self) -> None:
        check_fields(self)


class AnnealedParticleFilter(ParticleSetFilter):
    """Deutscher & Reid's annealed particle filter with adaptive β.

    Parameters
    ----------
    model:
        Body model (limits only).
    delta:
        ``(D,)`` δ, or ``None`` for the shipped default.
    settings:
        :class:`APFSettings`.

    State (:meth:`get_state`)
    -------------------------
    ``particles (N, D)`` and ``log_weights (N,)`` of the last layer (tempered:
    β_{L−1} · log-likelihood), ``x_hat (D,)``, ``x_hat_prev (D,)``.

    Step diagnostics
    ----------------
    ``betas (L,)``, ``survival_rates (L,)`` (measured D(β_m) per layer),
    ``noise_std (L, D)`` (σ_m), ``layer_best_log_likelihood (L,)``,
    ``particles (N, D)``, ``log_weights (N,)``, ``log_likelihood (N,)`` (untempered)
    and ``parts (N, K)`` (per part) of the last layer.

    ``StepResult.log_likelihood`` is the estimate's own with
    ``score_estimate``, else that of the best particle of the last layer.
    """

    name = "apf"

    def __init__(self, model: BodyModel, delta: ArrayLike | None = None, settings: APFSettings | None = None) -> None:
        super().__init__(model, delta)
        self.settings = APFSettings() if settings is None else settings
        self.N = self.settings.n_particles
        cfg = self.settings
        scales = np.sqrt(annealing_noise_scales(cfg.n_layers, cfg.survival_rate))  # (L,) sqrt(α)^m
        self.noise_std = scales[:, None] * (cfg.noise_scale * self.delta)  # (L, D) σ_m

    def step(self, score: ScoreFn) -> StepResult:
        """One frame: drift, then L layers of weigh / resample / diffuse."""
        self._require_initialised()
        cfg, st, rng = self.settings, self._state, self.rng
        L = cfg.n_layers
        x = self._select_and_predict(cfg.resampling, cfg.A, self.noise_std[0])  # eq. (2), σ_0 = noise_scale · δ
        betas, survival, best_ll = np.empty(L), np.empty(L), np.empty(L)
        for m in range(L):
            res = self._evaluate(score, x)
            ll = as_log_weights(res.total)  # (N,) log p(Z | x)
            beta = beta_for_survival(ll, cfg.survival_rate, beta_max=cfg.beta_max)  # D(β ℓ) = α
            betas[m], survival[m], best_ll[m] = beta, survival_rate(ll, beta), ll.max()
            finite = np.isfinite(ll)  # impossible particles keep weight 0 even at β = 0
            lw = np.where(finite, beta * np.where(finite, ll, 0.0), -np.inf)  # log w = β ℓ: w ∝ p^β
            W = normalise(lw)
            if m < L - 1:
                ancestors = resample(cfg.resampling, W, self.N, rng)
                x = predict(  # diffusion only: x + σ_{m+1} ω, clipped (no drift inside a frame)
                    x[ancestors], st["x_hat"], st["x_hat"],
                    A=0.0, B=self.noise_std[m + 1], rng=rng, lower=self.lower, upper=self.upper,
                )
        estimate = weighted_mean(x, W)
        return self._finish_step(
            score, x, lw, estimate, float(best_ll[-1]), self.N * L,
            score_estimate=cfg.score_estimate,
            diagnostics={
                "betas": betas,
                "survival_rates": survival,
                "noise_std": self.noise_std.copy(),
                "layer_best_log_likelihood": best_ll,
                "particles": x.copy(),
                "log_weights": lw.copy(),
                "log_likelihood": ll.copy(),
                "parts": res.parts,
            },
        )

    @staticmethod
    def scored(step: StepResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The last layer's N particles ``(N, D)`` and their (untempered) log-likelihoods ``(N,)``."""
        return step.diagnostics["particles"], step.diagnostics["log_likelihood"]

    @staticmethod
    def scored_parts(step: StepResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The last layer's N particles ``(N, D)`` and their per-part log-likelihoods ``(N, K)``."""
        return step.diagnostics["particles"], step.diagnostics["parts"]
