"""The interface every tracking filter implements, and the types it exchanges.

A filter never sees images, cameras or body shapes.  Each frame the tracker
hands it a *score function* closed over that frame's observation
(:mod:`markerless.scoring`, the contract that filters and likelihoods share)::

    score(states (N, D)) -> LikelihoodResult(total (N,), parts (N, K))

and the filter proposes states, scores them in whole batches and returns its
estimate.  The life of a filter::

    flt = HierarchicalParticleFilter(model, delta)      # settings: defaults of the paper
    flt.initialise(x0, np.random.default_rng(seed))     # x0 (D,): the pose at frame 0
    for obs in observations:                            # frames 1, 2, ...
        result = flt.step(lambda X: likelihood(X, obs)) # -> StepResult
        estimates.append(result.estimate)

:class:`markerless.likelihood.FrameScore` ``(likelihood, obs)`` is that score, and it
also answers the silhouette lookups (:class:`markerless.scoring.SilhouetteProbe`)
that the hierarchical filter's limb exploration needs (``HPFSettings.explore_limbs``).

The generator given to :meth:`Filter.initialise` is kept and used by every
step; its state belongs to the caller.  To checkpoint a run, save
``flt.get_state()`` (a dict of arrays: particle sets, weights, the previous
estimates) *and* ``rng.bit_generator.state``; to resume, build the same filter
with the same settings, restore the generator and call
``flt.set_state(saved, rng)``: the continuation is then bit-for-bit the one
the uninterrupted run would have produced.

Every filter counts its likelihood evaluations honestly: ``n_evaluations`` is
the number of state rows passed to ``score`` during the step, so filters can be
compared at equal cost (DESIGN.md §7).

The three filters shipped here (Condensation, the annealed and the
hierarchical particle filter) carry the same state from frame to frame, one
weighted particle set and the last two estimates; :class:`ParticleSetFilter`
holds that bookkeeping.

Shapes use N particles, D degrees of freedom and K body parts.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from markerless.dynamics import predict
from markerless.errors import InputError
from markerless.filters.resampling import resample
from markerless.filters.weights import normalise
from markerless.scoring import LikelihoodResult, ScoreFn

if TYPE_CHECKING:
    from markerless.body.model import BodyModel

__all__ = ["Filter", "ParticleSetFilter", "StepResult"]


@dataclass(frozen=True)
class StepResult:
    """What a filter reports after one frame.

    Attributes
    ----------
    estimate:
        ``(D,)`` the state estimate X̂(t).
    log_likelihood:
        Log-likelihood of ``estimate`` when the filter scored it (the
        hierarchical filter always does; the others when their setting
        ``score_estimate`` is on); otherwise that of the best particle scored
        this frame.  Each filter's docstring says which.
    n_evaluations:
        Number of states scored this frame (rows passed to ``score``).
    diagnostics:
        Named arrays for viewers and analysis (particle clouds, weights,
        intermediate estimates); each filter documents its keys and shapes.
    """

    estimate: NDArray[np.float64]
    log_likelihood: float
    n_evaluations: int
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)


# -------------------------------------------------------------------- filter
class Filter(ABC):
    """Base class of the tracking filters: limits, δ, the RNG and bookkeeping.

    Parameters
    ----------
    model:
        The body model; a filter reads only its limits ``lower``/``upper``
        ``(D,)``, ``part_of_dof`` ``(D,)`` and ``parents`` ``(K,)``.
    delta:
        ``(D,)`` the per-degree-of-freedom step δ (rad / mm) that scales all
        the filter's noise; ``None`` reads the shipped default
        (:func:`markerless.dynamics.load_delta`).

    Subclasses implement :meth:`_initialise`, :meth:`step` and name the
    arrays of their state in ``_state_keys``.
    """

    #: Registry name (``"hpf"``, ``"condensation"``, ``"apf"``).
    name: ClassVar[str] = ""
    #: Keys of :meth:`get_state`, with the shape of each as a tuple of names of
    #: attributes of ``self`` or ``"D"`` (checked by :meth:`set_state`).
    _state_keys: ClassVar[dict[str, tuple[str, ...]]] = {}

    def __init__(self, model: BodyModel, delta: ArrayLike | None = None) -> None:
        from markerless.dynamics import load_delta

        self.model = model
        self.D = int(model.D)
        self.K = int(model.K)
        self.lower = np.asarray(model.lower, dtype=np.float64)  # (D,)
        self.upper = np.asarray(model.upper, dtype=np.float64)  # (D,)
        d = load_delta(model) if delta is None else np.asarray(delta, dtype=np.float64)
        if d.ndim == 0:
            d = np.full(self.D, float(d))
        if d.shape != (self.D,) or not np.all(np.isfinite(d) & (d > 0)):
            raise InputError(f"must be {self.D} finite numbers > 0, got {d!r}", field="delta")
        self.delta = d  # (D,)
        self.rng: np.random.Generator | None = None
        self._state: dict[str, NDArray] = {}

    # ---------------------------------------------------------- life cycle
    def initialise(self, state: ArrayLike, rng: np.random.Generator) -> None:
        """Start tracking from a known state.

        Parameters
        ----------
        state:
            ``(D,)`` the pose at the first frame (e.g. fitted to
            ``init_joints.csv``); clipped into the limits.
        rng:
            The generator every later step draws from (kept, not copied).
        """
        x0 = np.asarray(state, dtype=np.float64)
        if x0.shape != (self.D,) or not np.all(np.isfinite(x0)):
            raise InputError(f"initial state must be {self.D} finite numbers, got shape {x0.shape}", field="state")
        self.rng = _check_rng(rng)
        self._state = self._initialise(np.clip(x0, self.lower, self.upper))

    @abstractmethod
    def _initialise(self, x0: NDArray[np.float64]) -> dict[str, NDArray]:
        """The state dict at the start, from the clipped ``x0 (D,)``."""

    @abstractmethod
    def step(self, score: ScoreFn) -> StepResult:
        """Track one frame: propose, score with ``score``, estimate."""

    @property
    def initialised(self) -> bool:
        return self.rng is not None and bool(self._state)

    @staticmethod
    def scored(step: StepResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The states a step scored, as its diagnostics hold them: ``(S, D)`` and their log-likelihoods ``(S,)``.

        What measures of confidence read (:mod:`markerless.confidence`); each filter
        says which of its clouds these are.
        """
        raise NotImplementedError("this filter does not report the states it scored")

    @staticmethod
    def scored_parts(step: StepResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """States a step scored with their per-part log-likelihoods: ``(S', D)`` and ``(S', K)``.

        What :mod:`markerless.confidence` weighs joint by joint; each filter says which
        of its clouds these are.
        """
        raise NotImplementedError("this filter does not report the per-part log-likelihoods it scored")

    # --------------------------------------------------------- checkpoints
    def get_state(self) -> dict[str, np.ndarray]:
        """Copies of the arrays that define the filter between frames.

        Returns
        -------
        dict of arrays (keys per filter, e.g. ``particles (N, D)``,
        ``log_weights (N,)``, ``x_hat (D,)``, ``x_hat_prev (D,)``), ready for
        ``np.savez``.  The generator's state is not included (it is the
        caller's: save ``rng.bit_generator.state`` beside it).
        """
        self._require_initialised()
        return {k: v.copy() for k, v in self._state.items()}

    def set_state(self, state: Mapping[str, ArrayLike], rng: np.random.Generator | None = None) -> None:
        """Restore a state saved by :meth:`get_state` (bit for bit).

        Parameters
        ----------
        state:
            The dict of arrays (e.g. loaded back from an ``.npz``).
        rng:
            The generator to draw from from now on, restored by the caller to
            the state it had when ``state`` was saved; ``None`` keeps the
            current one (the filter must then have been initialised).

        Raises
        ------
        InputError
            If a key is missing or an array has the wrong shape (field names it).
        """
        if rng is not None:
            self.rng = _check_rng(rng)
        if self.rng is None:
            raise InputError("set_state needs a generator: pass rng (the filter was never initialised)", field="rng")
        new = {}
        for key, dims in self._state_keys.items():
            if key not in state:
                raise InputError(f"missing from the saved {self.name} filter state", field=key)
            value = np.array(state[key], dtype=np.float64)  # a copy
            shape = tuple(self.D if d == "D" else int(getattr(self, d)) for d in dims)
            if value.shape != shape:
                raise InputError(f"expected shape {shape}, got {value.shape}", field=key)
            new[key] = value
        self._state = new

    # --------------------------------------------------------------- helpers
    def _require_initialised(self) -> None:
        if not self.initialised:
            raise RuntimeError(f"{type(self).__name__}: call initialise(state, rng) or set_state first")

    def _evaluate(self, score: ScoreFn, states: NDArray[np.float64]) -> LikelihoodResult:
        """Score ``states (n, D)`` and check the answer: ``total (n,)``, ``parts (n, K)``."""
        res = score(states)
        if not isinstance(res, LikelihoodResult):
            raise TypeError(f"score must return a LikelihoodResult, got {type(res).__name__}")
        n = states.shape[0]
        if res.total.shape != (n,) or res.parts.shape != (n, self.K):
            raise ValueError(
                f"score returned total {res.total.shape} and parts {res.parts.shape} "
                f"for {n} states; expected ({n},) and ({n}, {self.K})"
            )
        return res


class ParticleSetFilter(Filter):
    """A :class:`Filter` whose state between frames is one weighted particle set.

    State (:meth:`get_state`): ``particles (N, D)``, their ``log_weights (N,)``
    and the last two estimates ``x_hat (D,)`` = X̂(t) and ``x_hat_prev (D,)`` =
    X̂(t−1), whose difference is the velocity of the eq. (2) motion model.
    Tracking starts with all N particles at the known pose, uniform weights and
    zero velocity.

    Subclasses set ``self.N`` in ``__init__`` and implement :meth:`step`.
    """

    _state_keys = {
        "particles": ("N", "D"),
        "log_weights": ("N",),
        "x_hat": ("D",),
        "x_hat_prev": ("D",),
    }
    #: N, the number of particles carried between frames.
    N: int

    def _initialise(self, x0: NDArray[np.float64]) -> dict[str, NDArray]:
        return {
            "particles": np.tile(x0, (self.N, 1)),  # (N, D) all at the known pose
            "log_weights": np.zeros(self.N),  # uniform
            "x_hat": x0.copy(),
            "x_hat_prev": x0.copy(),  # zero initial velocity
        }

    def _select_and_predict(self, resampling: str, A: float, B: NDArray[np.float64]) -> NDArray[np.float64]:
        """Resample the N particles by their weights, then move them with eq. (2).

        Parameters
        ----------
        resampling:
            Name of the resampling scheme (:data:`~markerless.filters.resampling.RESAMPLERS`).
        A:
            Velocity gain of the drift ``A (X̂(t) − X̂(t−1))``.
        B:
            ``(D,)`` noise standard deviations.

        Returns
        -------
        ``(N, D)`` predicted particles, clipped to the limits.
        """
        st = self._state
        ancestors = resample(resampling, normalise(st["log_weights"]), self.N, self.rng)  # (N,) by π(t−1)
        return predict(
            st["particles"][ancestors], st["x_hat"], st["x_hat_prev"],
            A=A, B=B, rng=self.rng, lower=self.lower, upper=self.upper,
        )

    def _finish_step(
        self,
        score: ScoreFn,
        particles: NDArray[np.float64],
        log_weights: NDArray[np.float64],
        estimate: NDArray[np.float64],
        log_likelihood: float,
        n_evaluations: int,
        *,
        score_estimate: bool,
        diagnostics: dict[str, np.ndarray],
    ) -> StepResult:
        """Keep the new particle set and estimate, and report the step.

        Parameters
        ----------
        score:
            The frame's likelihood.
        particles, log_weights:
            ``(N, D)`` and ``(N,)``, the set carried to the next frame.
        estimate:
            ``(D,)`` X̂(t); the current X̂ becomes ``x_hat_prev``.
        log_likelihood, n_evaluations:
            The best particle's log-likelihood and the states scored so far;
            with ``score_estimate`` the estimate is scored once more and its own
            log-likelihood reported instead (one more evaluation).
        diagnostics:
            The step's named arrays, passed on as they are.
        """
        if score_estimate:
            log_likelihood = float(self._evaluate(score, estimate[None]).total[0])
            n_evaluations += 1
        self._state = {
            "particles": particles,
            "log_weights": log_weights,
            "x_hat": estimate,
            "x_hat_prev": self._state["x_hat"],
        }
        return StepResult(
            estimate=estimate.copy(),
            log_likelihood=log_likelihood,
            n_evaluations=n_evaluations,
            diagnostics=diagnostics,
        )


def _check_rng(rng: Any) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng must be a numpy.random.Generator (numpy.random.default_rng(seed)), got {type(rng).__name__}"
        )
    return rng


def weighted_mean(states: NDArray[np.float64], W: NDArray[np.float64]) -> NDArray[np.float64]:
    """The weighted mean ``Σ_i W_i s_i`` of ``states (N, D)`` with weights ``W (N,)`` -> ``(D,)``.

    Angles are averaged as plain numbers, which is sound for the clouds a
    tracker holds: their spread is a few δ (degrees), far from the ±π wrap,
    and unbounded angles (the heading) are tracked unwrapped.
    """
    return W @ states
