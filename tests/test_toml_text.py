"""markerless.io.toml_text: what it writes, tomllib reads back as the same value."""

from __future__ import annotations

import math
import tomllib

import pytest
from hypothesis import given, strategies as st

from markerless.io.toml_text import toml_float, toml_list, toml_string, toml_value


@given(st.text())
def test_any_string_reads_back(text: str) -> None:
    assert tomllib.loads(f"v = {toml_string(text)}")["v"] == text


def test_control_characters_are_escaped() -> None:
    written = toml_string('a"b\\c\td\ne\x00\x7f')
    assert written == '"a\\"b\\\\c\\u0009d\\u000Ae\\u0000\\u007F"'
    assert not any(ord(c) < 32 or ord(c) == 127 for c in written)


@given(st.floats(allow_nan=False))
def test_any_float_reads_back_bit_for_bit(x: float) -> None:
    back = tomllib.loads(f"v = {toml_float(x)}")["v"]
    assert back == x and math.copysign(1, back) == math.copysign(1, x)


def test_values_and_lists() -> None:
    doc = tomllib.loads("\n".join(f"{k} = {toml_value(v)}" for k, v in (
        ("b", True), ("i", 3), ("f", 0.1), ("s", "x"), ("names", ("C1", "C2")), ("mixed", [1, 2.5, "y"]))))
    assert doc == {"b": True, "i": 3, "f": 0.1, "s": "x", "names": ["C1", "C2"], "mixed": [1, 2.5, "y"]}
    assert type(doc["f"]) is float and toml_value(math.nan) == "nan" and toml_value(-math.inf) == "-inf"
    with pytest.raises(TypeError, match="None"):
        toml_value(None)


def test_the_decimal_point_moves_exactly() -> None:
    assert toml_float(1234.5, -3) == "1.2345" and toml_list([0.1, 2.0], exp10=3) == "[1E+2, 2.0E+3]"
    assert tomllib.loads(f"v = {toml_list([0.1, 2.0], exp10=3)}")["v"] == [100.0, 2000.0]
