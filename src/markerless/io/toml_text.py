"""Writing TOML: the one place that turns Python values into TOML text.

Python reads TOML (:mod:`tomllib`) but does not write it, and the files this
package writes (``calibration.toml``, ``sequence.toml``, ``run.toml``,
``synth.toml``, δ files) are small and hand-readable, so they are written line
by line with these functions::

    f"name = {toml_value('walk "1"')}"     # name = "walk \\"1\\""
    f"size = {toml_value([640, 480])}"      # size = [640, 480]
    f"t = {toml_float(1.5, exp10=-3)}"      # t = 0.0015 (mm written as m, exactly)

Strings are TOML basic strings: a quote and a backslash are escaped, and so is
every control character (U+0000-U+001F, U+007F), which TOML does not allow
raw, as ``\\uXXXX``. Floats are written with the shortest text that reads back
as the same float (``repr``), so a written file reads back bit for bit.

References
----------
- TOML v1.0.0, https://toml.io/en/v1.0.0 (basic strings, floats).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from decimal import Decimal

__all__ = ["toml_float", "toml_list", "toml_string", "toml_value"]


def toml_string(text: str) -> str:
    """A TOML basic string: ``"..."`` with quotes, backslashes and control characters escaped."""
    escaped = "".join("\\" + c if c in '"\\' else f"\\u{ord(c):04X}" if ord(c) < 32 or ord(c) == 127 else c
                      for c in text)
    return f'"{escaped}"'


def toml_float(x: float, exp10: int = 0) -> str:
    """The shortest round-trip text of ``x * 10**exp10``; the decimal point is moved exactly (no rounding)."""
    x = float(x)
    if not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    text = repr(x)
    if exp10:
        text = str(Decimal(text).scaleb(exp10))
    if not any(c in text for c in ".eE"):
        text += ".0"
    return text


def toml_list(values: Iterable[float], exp10: int = 0) -> str:
    """A TOML array of floats (see :func:`toml_float`)."""
    return "[" + ", ".join(toml_float(v, exp10) for v in values) + "]"


def toml_value(value: bool | int | float | str | list | tuple) -> str:
    """A TOML value: a boolean, integer, float, string, or an array of these.

    Raises
    ------
    TypeError
        For anything else (None has no TOML form: leave the key out).
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return toml_float(value)
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {type(value).__name__} {value!r}")
