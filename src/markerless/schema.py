"""Settings declared once, and the one checker that reads them from Python, TOML and the command line.

A settings dataclass declares each field with :func:`setting`: its default,
its help text and the values it allows (a :class:`Rule`); the type is the
field's own annotation::

    @dataclass(frozen=True)
    class Settings:
        n_coarse: int = setting(300, "N, coarse particles.", COUNT)
        explore: float = setting(0.0, "Fraction of fine particles that explore.", FRACTION)
        views: tuple[str, ...] = setting((), "Cameras to use (empty: all).", CAMERA_NAMES)

        def __post_init__(self) -> None:
            check_fields(self)  # every field: type, then range; raises InputError naming the field

:func:`settings_of` gives the fields as :class:`Setting` objects, and each
of them checks a value (:meth:`Setting.check`, for Python and TOML values),
parses one from text (:meth:`Setting.parse`, for ``--set key=value`` and the
command-line options generated from the settings) and writes one as text
(:meth:`Setting.text`, the inverse of ``parse``). So the tracker's
configuration, the filters', the observation's and the likelihood's settings
all say in one place what a setting is, and reject a bad value with the same
words wherever it comes from.

The kinds (from the annotation)
-------------------------------
``int``: an integer, not a bool. ``float``: a finite number (an integer is
stored as a float). ``bool``: true or false. ``str``: a string.
``tuple[str, ...]``: names, from a list or tuple of non-empty strings (or one
comma-separated string), stored as a tuple. ``int | None``: an integer, or
absent (None).

The rules
---------
A :class:`Rule` adds bounds (``min``/``max`` inclusive, ``above``/``below``
exclusive), oddness (``odd``, with ``off`` allowing 0 as "off") or a set of
``choices``. The named rules below are the ones the package uses; each is
written once, here, and every setting that obeys it names it.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, Field, dataclass, field, fields
from functools import cache
from numbers import Integral, Real
from typing import Any

import numpy as np

from markerless.errors import InputError, show_value

__all__ = [
    "CAMERA_NAMES",
    "COUNT",
    "FRACTION",
    "NON_NEGATIVE",
    "ODD",
    "ODD_OR_OFF",
    "OPEN_UNIT",
    "PART_NAMES",
    "POSITIVE",
    "Rule",
    "Setting",
    "check_fields",
    "check_value",
    "choices",
    "parse_value",
    "setting",
    "settings_of",
]

KINDS = ("int", "float", "bool", "str", "tuple[str, ...]", "int | None")
"""The annotations a setting may have."""

_METADATA = "markerless.setting"


@dataclass(frozen=True)
class Rule:
    """The values a setting allows beyond its kind.

    Attributes
    ----------
    min, max:
        Inclusive bounds of a number.
    above, below:
        Exclusive bounds of a number.
    odd:
        An odd positive integer; with ``off``, 0 (and 1) also mean "off".
    off:
        See ``odd``.
    choices:
        The strings allowed.
    names:
        What a tuple of names holds, for messages ("camera", "part").
    """

    min: float | None = None
    max: float | None = None
    above: float | None = None
    below: float | None = None
    odd: bool = False
    off: bool = False
    choices: tuple[str, ...] = ()
    names: str = ""

    def check(self, value: Any, name: str | None = None) -> None:
        """Raise :class:`InputError` (``field=name``) if a value of the right kind breaks the rule."""
        if isinstance(value, tuple) or value is None:
            return
        if self.choices and value not in self.choices:
            raise InputError(f"must be one of {', '.join(self.choices)}; got {show_value(value)}", field=name)
        if self.odd and not (self.off and value in (0, 1)) and (value < 1 or value % 2 == 0):
            off = " (or 0: off)" if self.off else ""
            raise InputError(f"must be an odd positive integer{off}, got {value}", field=name)
        if (self.min, self.max) == (0, 1) and not 0 <= value <= 1:
            raise InputError(f"must be a fraction in [0, 1], got {value}", field=name)
        if (self.above, self.below) == (0, 1) and not 0 < value < 1:
            raise InputError(f"must lie in (0, 1), got {value}", field=name)
        if self.min is not None and value < self.min:
            raise InputError(f"must be at least {self.min}, got {value}", field=name)
        if self.max is not None and value > self.max:
            raise InputError(f"must be at most {self.max}, got {value}", field=name)
        if self.above is not None and not value > self.above:
            bound = "positive" if self.above == 0 else f"above {self.above}"
            raise InputError(f"must be {bound}, got {value}", field=name)
        if self.below is not None and not value < self.below:
            raise InputError(f"must be below {self.below}, got {value}", field=name)

    def describe(self) -> str:
        """The rule in a few words, for help texts ("" when it adds nothing to the kind)."""
        if self.choices:
            return "one of " + ", ".join(self.choices)
        if self.odd:
            return "odd" + (", or 0: off" if self.off else "")
        if (self.min, self.max) == (0, 1):
            return "in [0, 1]"
        if (self.above, self.below) == (0, 1):
            return "in (0, 1)"
        words = []
        if self.min is not None:
            words.append(f"at least {self.min}")
        if self.above is not None:
            words.append("positive" if self.above == 0 else f"above {self.above}")
        if self.max is not None:
            words.append(f"at most {self.max}")
        if self.below is not None:
            words.append(f"below {self.below}")
        return ", ".join(words)


ANY = Rule()
COUNT = Rule(min=1)
"""An integer of things: at least 1."""
NON_NEGATIVE = Rule(min=0)
POSITIVE = Rule(above=0)
FRACTION = Rule(min=0, max=1)
OPEN_UNIT = Rule(above=0, below=1)
ODD = Rule(odd=True)
"""A kernel size: an odd positive integer."""
ODD_OR_OFF = Rule(odd=True, off=True)
"""A kernel size, or 0 (or 1) for no kernel."""
CAMERA_NAMES = Rule(names="camera")
PART_NAMES = Rule(names="part")


def choices(values) -> Rule:
    """The rule "one of ``values``" (strings; a mapping gives its keys, in order)."""
    return Rule(choices=tuple(values))


def _check_kind(kind: str, value: Any, name: str | None, names: str) -> Any:
    """``value`` checked against the kind ``kind`` and normalised (see the module docstring)."""
    if kind == "int | None":
        return None if value is None else _check_kind("int", value, name, names)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, Integral):
            raise InputError(f"must be an integer, got {show_value(value)}", field=name)
        return int(value)
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, Real):
            raise InputError(f"must be a number, got {show_value(value)}", field=name)
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise InputError(f"must be a finite number, got {show_value(value)}", field=name)
        return number
    if kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise InputError(f"must be true or false, got {show_value(value)}", field=name)
        return bool(value)
    if kind == "str":
        if not isinstance(value, str):
            raise InputError(f"must be a string, got {show_value(value)}", field=name)
        return value
    if kind == "tuple[str, ...]":
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
            raise InputError(f"must be a list of {names or 'names'} names, got {show_value(value)}", field=name)
        return tuple(value)
    raise TypeError(f"setting {name!r}: no check for the annotation {kind!r}; a setting is one of {KINDS}")


def parse_value(kind: str, rule: Rule, text: str, name: str | None = None) -> Any:
    """A value of kind ``kind`` read from command-line text and checked (see :meth:`Setting.parse`)."""
    text = text.strip()
    if kind == "str" or (kind == "tuple[str, ...]" and not text.startswith("[")):
        value: Any = text
    elif kind == "int | None" and not text:
        value = None
    else:
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except ValueError:
            value = text
    return check_value(kind, rule, value, name)


def check_value(kind: str, rule: Rule, value: Any, name: str | None = None) -> Any:
    """``value`` of kind ``kind`` (one of :data:`KINDS`) checked against ``rule``, normalised.

    Raises
    ------
    InputError
        A value of another kind, or one the rule does not allow (``field=name``).
    """
    value = _check_kind(kind, value, name, rule.names)
    rule.check(value, name)
    return value


@dataclass(frozen=True)
class Setting:
    """One declared setting: a field of a settings dataclass made with :func:`setting`.

    Attributes
    ----------
    name, kind, default:
        The field's name, annotation (one of :data:`KINDS`) and default.
    rule:
        What it allows beyond its kind.
    help:
        One line for users (command-line help, docs).
    cli:
        Its command-line option (``"--coarse"``; a bool ``"--feedback/--no-feedback"``),
        or "" for none (``--set name=value`` still reaches it).
    before:
        The value that reproduces how the program ran before the setting existed
        (a run.toml written then lacks it), or ``MISSING`` where its default does.
    """

    name: str
    kind: str
    default: Any
    rule: Rule
    help: str
    cli: str
    before: Any

    def check(self, value: Any, name: str | None = None) -> Any:
        """A Python or TOML value checked and normalised; :class:`InputError` names ``name`` (default: the setting)."""
        return check_value(self.kind, self.rule, value, self.name if name is None else name)

    def parse(self, text: str, name: str | None = None) -> Any:
        """A value from command-line text, checked (the inverse of :meth:`text`).

        Numbers and booleans are read as TOML reads them (``50``, ``0.5``,
        ``true``); names as a comma-separated list (``C1,C2``; empty: none) or
        a TOML list; a string as it stands; for an ``int | None`` setting, an
        empty text is None.
        """
        return parse_value(self.kind, self.rule, text, self.name if name is None else name)

    def text(self, value: Any) -> str | None:
        """The command-line text of a value (None for None): what :meth:`parse` reads back."""
        if value is None:
            return None
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, tuple):
            return ",".join(value)
        return repr(value) if isinstance(value, float) else str(value)

    def describe(self) -> str:
        """Kind and rule in a few words, e.g. "an integer, at least 1"."""
        kind = {"int": "an integer", "int | None": "an integer", "float": "a number", "bool": "true or false",
                "str": "a string", "tuple[str, ...]": f"{self.rule.names or 'name'} names, comma-separated"}[self.kind]
        rule = self.rule.describe()
        return rule if self.rule.choices else f"{kind}, {rule}" if rule else kind


def setting(default: Any, help: str = "", rule: Rule = ANY, *, cli: str = "", before: Any = MISSING) -> Any:
    """A dataclass field declared as a setting (see :class:`Setting` for the arguments)."""
    return field(default=default, metadata={_METADATA: (rule, help, cli, before)})


@cache
def settings_of(cls: type) -> dict[str, Setting]:
    """The settings a dataclass declares with :func:`setting`, by name, in field order.

    Raises
    ------
    TypeError
        A setting whose annotation is not one of :data:`KINDS` (a programming error).
    """
    out = {}
    for f in fields(cls):
        if _METADATA in f.metadata:
            rule, help, cli, before = f.metadata[_METADATA]
            kind = _annotation(f)
            if kind not in KINDS:
                raise TypeError(f"{cls.__name__}.{f.name}: no check for the annotation {kind!r}; "
                                f"a setting is one of {KINDS}")
            out[f.name] = Setting(f.name, kind, f.default, rule, help, cli, before)
    return out


def _annotation(f: Field) -> str:
    return f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))


def check_fields(obj: Any) -> None:
    """Check and normalise, in place, every field of a (frozen) dataclass instance declared with :func:`setting`.

    Raises
    ------
    InputError
        The first field with a bad value, named.
    """
    for name, s in settings_of(type(obj)).items():
        object.__setattr__(obj, name, s.check(getattr(obj, name)))
