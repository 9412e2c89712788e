"""The body's radii fitted to the silhouettes (markerless.shape): the coordinate search itself."""

from __future__ import annotations

import numpy as np

from markerless.body import load_preset
from markerless.shape import fit_radii, radius_groups


def test_the_search_reaches_any_factor_within_its_bounds_and_no_further():
    """A sum peaked at known factors, some beyond what one move of each step size reaches
    (e^{0.2 + 0.1 + 0.05} = 1.42), one beyond the upper bound: the search finds each, and the bound."""
    base = load_preset("default")
    groups = radius_groups(base)
    target = np.ones(base.K)
    for name, factor in (("torso", 1.55), ("l_uarm", 0.75), ("l_thigh", 2.0)):
        k = [p.name for p in base.parts].index(name)
        target[groups == groups[k]] = factor

    def total(model):
        scale = model.shape_radii[:, 0] / base.shape_radii[:, 0]
        return -float(((np.log(scale) - np.log(target)) ** 2).sum())

    found = fit_radii(base, total)
    np.testing.assert_allclose(found, np.clip(target, 0.6, 1.6), rtol=0.03)
    assert np.all(found[groups == groups[[p.name for p in base.parts].index("l_thigh")]] <= 1.6 + 1e-12)
