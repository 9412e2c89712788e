"""markerless.config: TrackConfig, the one definition of a run's settings, and what each stage is given."""

from __future__ import annotations

from dataclasses import fields

import pytest

from markerless.body import load_preset
from markerless.config import (
    TrackConfig,
    apf_settings,
    check_setting,
    condensation_settings,
    filter_settings,
    hpf_settings,
    make_filter,
    parse_assignments,
)
from markerless.errors import InputError
from markerless.filters import AnnealedParticleFilter, APFSettings, Condensation, CondensationSettings, HPFSettings
from markerless.schema import settings_of

CHANGED = TrackConfig(coarse=11, fine=40, particles=7, layers=2, aggregation="tree", A=0.3, noise_scale=1.5,
                      fine_scale=1.2, grid_scale=0.9, feedback=False, fine_rounds=2, fine_shrink=0.5, explore=0.2,
                      explore_first=False, explore_limbs=("l_uarm",), explore_limb_share=0.3,
                      search_limbs=("r_uarm",), limb_search=0.25, search_margin=0.7, descent_rounds=4,
                      coarse_descent_rounds=2, descent_hold=False)


def test_every_setting_is_declared_with_help():
    settings = settings_of(TrackConfig)
    assert list(settings) == [f.name for f in fields(TrackConfig)]
    assert all(s.help for s in settings.values())
    assert {s.cli for s in settings.values() if s.cli} >= {"--filter", "--coarse", "--fine", "--particles",
                                                             "--layers", "--views", "--seed"}  # DESIGN.md §5


def test_hpf_settings_come_from_the_config():
    s = hpf_settings(CHANGED, n_views=4)
    assert s == HPFSettings(n_coarse=11, n_fine=40, A=0.3, noise_scale=1.5, grid_scale=0.9, fine_scale=1.2,
                            aggregation="tree", fine_rounds=2, fine_shrink=0.5, feedback=False, explore=0.2,
                            explore_first=False, explore_limbs=("l_uarm",), explore_limb_share=0.3,
                            search_limbs=("r_uarm",), limb_search=0.25, search_margin=0.7, descent_rounds=4,
                            coarse_descent_rounds=2, descent_hold=False)


def test_the_limb_search_needs_enough_views():
    assert hpf_settings(CHANGED, n_views=3).limb_search == 0.25  # search_min_views = 3
    assert hpf_settings(CHANGED, n_views=2).limb_search == 0.0
    assert hpf_settings(TrackConfig(search_min_views=2), n_views=2).limb_search == 0.4
    assert hpf_settings(TrackConfig(search_limbs=()), n_views=4).limb_search == 0.0  # `--search-limbs ""`: none


def test_the_baselines_settings_come_from_the_config():
    assert condensation_settings(CHANGED, 1) == CondensationSettings(n_particles=7, A=0.3, noise_scale=1.5)
    assert apf_settings(CHANGED, 1) == APFSettings(n_particles=7, n_layers=2, A=0.3, noise_scale=1.5)
    model = load_preset("default")
    apf = make_filter(TrackConfig(filter="apf", particles=7, layers=2), model, None, n_views=2)
    assert isinstance(apf, AnnealedParticleFilter) and apf.settings.n_layers == 2 and apf.N == 7
    cond = make_filter(TrackConfig(filter="condensation"), model, None, n_views=2)
    assert isinstance(cond, Condensation) and filter_settings(TrackConfig(filter="condensation"), 2) == cond.settings


@pytest.mark.parametrize("kwargs, field", [
    ({"filter": "kalman"}, "filter"), ({"noise_scale": 0.0}, "noise_scale"), ({"explore": 1.5}, "explore"),
    ({"edge_ksize": 4}, "edge_ksize"), ({"device": "gpu"}, "device"), ({"views": "C1,,"}, None),
])
def test_bad_settings_name_the_field(kwargs, field):
    if field is None:  # a comma-separated string is a list of names
        assert TrackConfig(**kwargs).views == ("C1",)
        return
    with pytest.raises(InputError) as err:
        TrackConfig(**kwargs)
    assert err.value.field == field


def test_one_checker_for_python_toml_and_text():
    assert check_setting("delta_scale", 1) == 1.0 and check_setting("views", ["C1"]) == ("C1",)
    with pytest.raises(InputError, match="unknown setting 'colour'"):
        check_setting("colour", 1)
    assert parse_assignments(["coarse=50", "views=C1,C2", "search_limbs="], sweep=False, option="--set") == {
        "coarse": 50, "views": ("C1", "C2"), "search_limbs": ()}
    assert parse_assignments(['views=[["C1", "C2"], ["C3"]]'], sweep=True, option="--sweep") == {
        "views": (("C1", "C2"), ("C3",))}
    with pytest.raises(InputError, match="must be at least 1, got 0") as err:
        parse_assignments(["fine=0"], sweep=False, option="--set")
    assert err.value.field == "--set fine"
