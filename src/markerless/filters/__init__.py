"""Tracking filters behind one small interface, and their shared kernels.

Three filters, one file each, all subclasses of :class:`Filter`
(``initialise(state, rng)``, ``step(score) -> StepResult``,
``get_state()`` / ``set_state(state, rng)``):

- :class:`HierarchicalParticleFilter` (``"hpf"``) — Dong & DeSouza's
  coarse-to-fine filter, the flagship;
- :class:`Condensation` (``"condensation"``) — Isard & Blake's SIR filter;
- :class:`AnnealedParticleFilter` (``"apf"``) — Deutscher & Reid's annealed
  particle filter.

Each takes the body model, the per-degree-of-freedom step δ and a frozen
settings dataclass whose defaults are the papers' values.  They never see
images: every frame they get a ``score(states (N, D)) -> LikelihoodResult``
callable (:mod:`markerless.scoring`).  :data:`FILTERS` maps the CLI names to
(filter class, settings class)::

    cls, settings_cls = FILTERS["hpf"]
    flt = cls(model, delta, settings_cls(n_coarse=300, n_fine=500))

and :func:`markerless.config.make_filter` builds one from a run's configuration.

The kernels they share are plain functions: :mod:`.weights` (log-weights),
:mod:`.resampling` (schemes by name), :mod:`.annealing` (β by survival rate).
"""

from __future__ import annotations

from markerless.filters.apf import AnnealedParticleFilter, APFSettings
from markerless.filters.base import Filter, StepResult
from markerless.filters.condensation import Condensation, CondensationSettings
from markerless.filters.hpf import HierarchicalParticleFilter, HPFSettings
from markerless.scoring import LikelihoodResult, ScoreFn

FILTERS: dict[str, tuple[type[Filter], type]] = {
    "hpf": (HierarchicalParticleFilter, HPFSettings),
    "condensation": (Condensation, CondensationSettings),
    "apf": (AnnealedParticleFilter, APFSettings),
}
"""Filter and settings classes by the names of ``markerless track --filter``."""


__all__ = [
    "APFSettings",
    "AnnealedParticleFilter",
    "Condensation",
    "CondensationSettings",
    "FILTERS",
    "Filter",
    "HPFSettings",
    "HierarchicalParticleFilter",
    "LikelihoodResult",
    "ScoreFn",
    "StepResult",
]
