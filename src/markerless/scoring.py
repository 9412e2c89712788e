"""The scoring contract: what a filter asks of a frame, and what a likelihood answers.

A filter never sees images, cameras or body shapes. Each frame the tracker
hands it a *score*: a callable closed over that frame's observation, which
takes a whole batch of states and returns their log-likelihoods::

    score(states (N, D)) -> LikelihoodResult(total (N,), parts (N, K))

This module holds that contract and nothing else, so that both sides import it
and neither imports the other: the filters (:mod:`markerless.filters`) call a
:class:`ScoreFn`, the likelihoods (:mod:`markerless.likelihood`) build one
(:class:`markerless.likelihood.FrameScore`), and a test can pass a lambda::

    flt.step(lambda X: LikelihoodResult(total=-(X**2).sum(1), parts=...))

A score may also answer cheaper questions than a likelihood evaluation. The
one a filter may use today is :class:`SilhouetteProbe`: in how many views do
points on some body parts' segments fall on the foreground, for a batch of
states. The hierarchical filter's limb exploration (``HPFSettings.explore_limbs``)
needs it to keep only redrawn limbs that lie on the silhouettes; it checks
``isinstance(score, SilhouetteProbe)``, and every other use of a score needs
only the call.

Shapes use N states, D degrees of freedom, K body parts and P parts per state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["LikelihoodResult", "ScoreFn", "SilhouetteProbe"]


@dataclass(frozen=True)
class LikelihoodResult:
    """Log-likelihoods of a batch of states, in total and per body part.

    Attributes
    ----------
    total:
        ``(N,)`` float64 log-likelihood of each state (any additive constant;
        ``-inf`` for an impossible state).
    parts:
        ``(N, K)`` float64 log-likelihood of each body part of each state, the
        λ of Dong & DeSouza's eq. (7).  For the paper's eq. (3) likelihood
        ``parts.sum(1) == total``; filters other than the hierarchical one only
        read ``total``.
    """

    total: NDArray[np.float64]
    parts: NDArray[np.float64]

    def __post_init__(self) -> None:
        total = np.asarray(self.total, dtype=np.float64)
        parts = np.asarray(self.parts, dtype=np.float64)
        if total.ndim != 1:
            raise ValueError(f"LikelihoodResult.total must have shape (N,), got shape {total.shape}")
        if parts.ndim != 2 or parts.shape[0] != total.shape[0]:
            raise ValueError(
                f"LikelihoodResult.parts must have shape (N, K) with N = {total.shape[0]}, "
                f"got shape {parts.shape}"
            )
        object.__setattr__(self, "total", total)
        object.__setattr__(self, "parts", parts)


class ScoreFn(Protocol):
    """A frame's likelihood: ``states (N, D) -> LikelihoodResult`` (total (N,), parts (N, K))."""

    def __call__(self, states: NDArray[np.float64], /) -> LikelihoodResult: ...


@runtime_checkable
class SilhouetteProbe(Protocol):
    """A score that also looks states up on the frame's silhouettes, without a likelihood evaluation.

    Attributes
    ----------
    n_views:
        V, the views the frame has.
    """

    @property
    def n_views(self) -> int: ...

    def segment_hits(self, states: NDArray[np.float64], parts: NDArray[np.int64], /) -> NDArray[np.int64]:
        """In how many views the start, middle and end of some parts' segments lie on the foreground.

        Parameters
        ----------
        states:
            ``(N, D)`` states.
        parts:
            ``(N, P)`` int, the parts to look up in each state.

        Returns
        -------
        ``(N, P, 3)`` int in [0, V]: for part ``parts[n, p]`` of state n, the views
        in which its proximal end, its middle and its distal end fall on the foreground.
        """
        ...
