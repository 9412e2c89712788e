"""markerless.schema: settings declared once, checked and parsed by one checker."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from markerless.errors import InputError
from markerless.schema import (
    CAMERA_NAMES,
    COUNT,
    FRACTION,
    ODD,
    ODD_OR_OFF,
    OPEN_UNIT,
    POSITIVE,
    check_fields,
    check_value,
    choices,
    setting,
    settings_of,
)


@dataclass(frozen=True)
class Toy:
    n: int = setting(3, "How many.", COUNT, cli="--n")
    share: float = setting(0.5, "A fraction.", FRACTION)
    sigma: float = setting(1.0, "Spread.", POSITIVE)
    mode: str = setting("a", "Mode.", choices(("a", "b")))
    views: tuple[str, ...] = setting((), "Cameras.", CAMERA_NAMES)
    on: bool = setting(True, "Switch.", before=False)
    stop: int | None = setting(None, "Last frame.")

    def __post_init__(self) -> None:
        check_fields(self)


def test_values_are_normalised() -> None:
    toy = Toy(share=1, views=["C1", "C2"])
    assert type(toy.share) is float and toy.views == ("C1", "C2")
    assert Toy(views="C1, C2").views == ("C1", "C2")  # one comma-separated string


@pytest.mark.parametrize("kwargs, words", [
    ({"n": 0}, "must be at least 1, got 0"),
    ({"n": 1.5}, "must be an integer, got 1.5"),
    ({"n": True}, "must be an integer, got True"),
    ({"share": 1.5}, "must be a fraction in [0, 1], got 1.5"),
    ({"share": float("nan")}, "must be a finite number, got nan"),
    ({"share": "x"}, "must be a number, got 'x'"),
    ({"sigma": 0.0}, "must be positive, got 0.0"),
    ({"mode": "c"}, "must be one of a, b; got 'c'"),
    ({"views": ["C1", 2]}, "must be a list of camera names"),
    ({"views": [""]}, "must be a list of camera names"),
    ({"on": 1}, "must be true or false, got 1"),
    ({"stop": "5"}, "must be an integer, got '5'"),
])
def test_bad_values_name_the_field(kwargs, words) -> None:
    with pytest.raises(InputError) as err:
        Toy(**kwargs)
    assert err.value.field == next(iter(kwargs)) and words in str(err.value)


def test_rules_of_sizes_and_open_intervals() -> None:
    assert check_value("int", ODD, 5) == 5 and check_value("int", ODD_OR_OFF, 0) == 0
    for rule, value, words in ((ODD, 4, "odd positive"), (ODD, 0, "odd positive"), (ODD_OR_OFF, 2, "0: off"),
                               (OPEN_UNIT, 1.0, "(0, 1)")):
        with pytest.raises(InputError, match=words):
            check_value("float" if rule is OPEN_UNIT else "int", rule, value, "x")


def test_settings_parse_what_they_write() -> None:
    settings = settings_of(Toy)
    assert list(settings) == ["n", "share", "sigma", "mode", "views", "on", "stop"]
    assert settings["n"].cli == "--n" and settings["on"].before is False and settings["n"].help == "How many."
    for name, value in (("n", 7), ("share", 0.25), ("mode", "b"), ("views", ("C1", "C2")), ("views", ()),
                        ("on", False), ("stop", 9)):
        s = settings[name]
        assert s.parse(s.text(value)) == value
    assert settings["stop"].parse("") is None and settings["views"].parse('["C1"]') == ("C1",)
    with pytest.raises(InputError, match="must be an integer, got 'many'") as err:
        settings["n"].parse("many", "--n")
    assert err.value.field == "--n"
    assert settings["n"].describe() == "an integer, at least 1" and settings["mode"].describe() == "one of a, b"


def test_an_annotation_without_a_check_is_a_programming_error() -> None:
    @dataclass(frozen=True)
    class Bad:
        x: list = setting(None)

    with pytest.raises(TypeError, match="annotation"):
        settings_of(Bad)
