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
callable.  :data:`FILTERS` maps the CLI names to (filter class, settings class)::

    cls, settings_cls = FILTERS["hpf"]
    flt = cls(model, delta, settings_cls(n_coarse=300, n_fine=500))

and :func:`make_filter` builds one from a run configuration's options.

The kernels they share are plain functions: :mod:`.weights` (log-weights),
:mod:`.resampling` (schemes by name), :mod:`.annealing` (β by survival rate).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from numpy.typing import ArrayLike

from markerless.errors import InputError
from markerless.filters.apf import AnnealedParticleFilter, APFSettings
from markerless.filters.base import Filter, StepResult
from markerless.filters.condensation import Condensation, CondensationSettings
from markerless.filters.hpf import HierarchicalParticleFilter, HPFSettings
from markerless.scoring import LikelihoodResult, ScoreFn

if TYPE_CHECKING:
    from markerless.body.model import BodyModel

FILTERS: dict[str, tuple[type[Filter], type]] = {
    "hpf": (HierarchicalParticleFilter, HPFSettings),
    "condensation": (Condensation, CondensationSettings),
    "apf": (AnnealedParticleFilter, APFSettings),
}
"""Filter and settings classes by the names of ``markerless track --filter``."""


def make_filter(config: Any, model: BodyModel, delta: ArrayLike | None = None) -> Filter:
    """Build the filter a run configuration names, from the CLI's settings.

    Parameters
    ----------
    config:
        Any object with an attribute ``filter`` (a key of :data:`FILTERS`) and
        optionally the ``markerless track`` options ``coarse``, ``fine``
        (hierarchical N, M), ``aggregation`` ("paper" | "tree"), ``particles``
        (Condensation's N, the APF's N per layer) and ``layers`` (APF L); a
        missing option keeps the paper's default.
    model:
        The body model.
    delta:
        ``(D,)`` δ, or ``None`` for the shipped default.

    Raises
    ------
    InputError
        For an unknown filter name or an invalid setting (field names it).
    """
    name = getattr(config, "filter", None)
    if name not in FILTERS:
        raise InputError(f"unknown filter {name!r}; choose one of {sorted(FILTERS)}", field="filter")
    options = {
        "hpf": {"coarse": "n_coarse", "fine": "n_fine", "aggregation": "aggregation", "A": "A",
                "noise_scale": "noise_scale", "fine_scale": "fine_scale", "grid_scale": "grid_scale",
                "feedback": "feedback", "fine_rounds": "fine_rounds", "fine_shrink": "fine_shrink",
                "explore": "explore", "explore_first": "explore_first", "explore_limbs": "explore_limbs",
                "explore_limb_share": "explore_limb_share", "search_limbs": "search_limbs",
                "limb_search": "limb_search", "search_margin": "search_margin"},
        "condensation": {"particles": "n_particles", "A": "A", "noise_scale": "noise_scale"},
        "apf": {"particles": "n_particles", "layers": "n_layers", "A": "A", "noise_scale": "noise_scale"},
    }[name]
    cls, settings_cls = FILTERS[name]
    kwargs = {field: getattr(config, opt) for opt, field in options.items() if hasattr(config, opt)}
    return cls(model, delta, settings_cls(**kwargs))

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
    "make_filter",
]
