"""The articulated body model: a kinematic tree of truncated cones.

A body model is read from a TOML preset (``markerless/presets/*.toml``, see
``default.toml`` for the annotated format). It has K parts; each part has a
parent (``parents[k] < k``, the root has -1), a proximal joint at ``offset`` in
the parent's frame, a segment of ``length`` mm along ``axis`` in its own frame,
a truncated-cone shape (``radius`` at each end, optional elliptical cross
section) and the degrees of freedom it owns. A *state* is the vector of all D
degrees of freedom, parts in order and each part's in the order listed: radians
for rotations, millimetres for translations.

The parts double as the "decoupled body parts" of the hierarchical filter's
bottom-up aggregation (Dong & DeSouza, eqs. 6-8): ``part_of_dof[d]`` is the part
that owns degree of freedom d.

Subject-specific sizes (lengths, offsets, radii) live in the model itself:
:func:`markerless.body.fit.fit_subject` returns a new model with fitted sizes
(:meth:`BodyModel.with_sizes`).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np

from markerless.errors import InputError, show_value
from markerless.joints import JOINT_NAMES

_KINDS = ("rotation", "translation")


@dataclass(frozen=True)
class Dof:
    """One degree of freedom: a rotation (rad) about, or translation (mm) along, ``axis``."""

    name: str
    kind: str
    axis: tuple[float, float, float]
    lower: float
    upper: float


@dataclass(frozen=True)
class Part:
    """One rigid body part, a truncated cone along ``axis`` from its proximal joint."""

    name: str
    parent: int
    offset: tuple[float, float, float] | None  # None: at the parent's tip
    axis: tuple[float, float, float]
    length: float
    radius: tuple[float, float]
    depth_ratio: float
    dofs: tuple[Dof, ...]
    mirror: int = -1
    extent: float = 1.0  # where the cone ends, in segment lengths from the proximal joint (> 1: past the distal one)
    base: float = 0.0  # where it begins, in segment lengths before the proximal joint (> 0: below it)


@dataclass(frozen=True)
class BodyModel:
    """A kinematic tree of truncated cones and the 15 evaluation joints on it.

    Use :func:`load_preset` to build one. Arrays derived from the parts are
    exposed as properties (``lower``, ``upper``, ``parents``, ...) so that the
    numeric kernels in :mod:`markerless.body.kinematics` take plain arrays.
    """

    name: str
    parts: tuple[Part, ...]
    joint_parts: tuple[int, ...]  # (J,) part carrying each evaluation joint
    joint_at_tip: tuple[bool, ...]  # (J,) True: the part's distal end, False: its origin
    description: str = ""
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    # --- sizes ---------------------------------------------------------------
    @property
    def K(self) -> int:
        return len(self.parts)

    @property
    def D(self) -> int:
        return sum(len(p.dofs) for p in self.parts)

    @property
    def J(self) -> int:
        return len(self.joint_parts)

    # --- names ---------------------------------------------------------------
    @property
    def part_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)

    @property
    def dofs(self) -> tuple[Dof, ...]:
        return tuple(d for p in self.parts for d in p.dofs)

    @property
    def dof_names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.dofs)

    def dof_index(self, name: str) -> int:
        """Index of the degree of freedom called ``name`` (KeyError if none)."""
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise KeyError(f"body model {self.name!r} has no degree of freedom {name!r}") from None

    # --- arrays for the kernels ----------------------------------------------
    def _array(self, key: str, build) -> np.ndarray:
        if key not in self._cache:
            value = np.asarray(build())
            value.setflags(write=False)
            self._cache[key] = value
        return self._cache[key]

    @property
    def parents(self) -> np.ndarray:
        """(K,) int: parent part of each part, -1 for the root; ``parents[k] < k``."""
        return self._array("parents", lambda: [p.parent for p in self.parts])

    @property
    def lower(self) -> np.ndarray:
        """(D,) lower joint limits (rad / mm; may be -inf)."""
        return self._array("lower", lambda: [d.lower for d in self.dofs])

    @property
    def upper(self) -> np.ndarray:
        """(D,) upper joint limits (rad / mm; may be +inf)."""
        return self._array("upper", lambda: [d.upper for d in self.dofs])

    @property
    def is_rotation(self) -> np.ndarray:
        """(D,) bool: True for rotations (radians), False for translations (mm)."""
        return self._array("is_rotation", lambda: [d.kind == "rotation" for d in self.dofs])

    @property
    def dof_axes(self) -> np.ndarray:
        """(D, 3) unit axis of each degree of freedom in its part's frame."""
        return self._array("dof_axes", lambda: [d.axis for d in self.dofs])

    @property
    def part_of_dof(self) -> np.ndarray:
        """(D,) int: the part that owns each degree of freedom."""
        return self._array("part_of_dof", lambda: [k for k, p in enumerate(self.parts) for _ in p.dofs])

    @property
    def offsets(self) -> np.ndarray:
        """(K, 3) proximal joint of each part in its parent's frame, mm."""

        def build():
            out = np.zeros((self.K, 3))
            for k, p in enumerate(self.parts):
                if p.offset is None:
                    parent = self.parts[p.parent]
                    out[k] = np.asarray(parent.axis) * parent.length
                else:
                    out[k] = p.offset
            return out

        return self._array("offsets", build)

    @property
    def segments(self) -> np.ndarray:
        """(K, 3) segment vector (axis × length) of each part in its own frame, mm."""
        return self._array("segments", lambda: [np.asarray(p.axis) * p.length for p in self.parts])

    @property
    def radii(self) -> np.ndarray:
        """(K, 2) cone radius at the proximal and distal end, mm."""
        return self._array("radii", lambda: [p.radius for p in self.parts])

    @property
    def shape_starts(self) -> np.ndarray:
        """(K, 3) where each part's cone begins, in its own frame, mm: ``base`` segment
        lengths before the proximal joint (the origin, where ``base`` = 0): a foot's
        cone reaches behind the ankle to the heel."""
        return self._array("shape_starts", lambda: [-np.asarray(p.axis) * p.length * p.base for p in self.parts])

    @property
    def shape_segments(self) -> np.ndarray:
        """(K, 3) each part's cone, from its start to its end, in its own frame, mm.

        The cone runs from ``−base`` to ``extent`` segment lengths along the segment:
        a forearm whose cone goes on past the wrist carries the hand, which has no
        joint of its own.
        """
        return self._array("shape_segments",
                           lambda: [np.asarray(p.axis) * p.length * (p.base + p.extent) for p in self.parts])

    @property
    def shape_radii(self) -> np.ndarray:
        """(K, 2) radius at the two ends of each part's cone, mm: ``radius`` tapered on to
        both ends, r(e) = (1 − e) r0 + e r1 at e = −base and e = extent (exactly
        ``radius`` where base = 0 and extent = 1)."""
        return self._array("shape_radii", lambda: [(_taper(p.radius, -p.base), _taper(p.radius, p.extent))
                                                   for p in self.parts])

    @property
    def depth_ratios(self) -> np.ndarray:
        """(K,) ratio of the cross-section's second radius to the first (1 = round)."""
        return self._array("depth_ratios", lambda: [p.depth_ratio for p in self.parts])

    # --- states --------------------------------------------------------------
    def rest_state(self) -> np.ndarray:
        """(D,) the rest pose: every degree of freedom zero, clipped into its limits."""
        return self.clip(np.zeros(self.D))

    def clip(self, states: np.ndarray) -> np.ndarray:
        """Enforce the joint limits by clipping. states (..., D) -> (..., D)."""
        return np.clip(states, self.lower, self.upper)

    @property
    def shape_only(self) -> np.ndarray:
        """(K,) bool: parts with no degree of freedom, no evaluation joint and no child
        (the default model's feet, which ride on the shins)."""
        return self._array("shape_only", lambda: [not p.dofs and k not in self.joint_parts and k not in self.parents
                                                  for k, p in enumerate(self.parts)])

    def articulated(self) -> BodyModel:
        """The model without its :attr:`shape_only` parts.

        The synthetic renderer draws its person from this model and gives it feet,
        hands, a skull and hips of its own, which differ from the tracker's cones
        (DESIGN.md §7: no inverse crime). The states are the same (same D).
        """
        keep = np.flatnonzero(~self.shape_only).tolist()
        if len(keep) == self.K:
            return self
        index = {k: i for i, k in enumerate(keep)} | {-1: -1}
        parts = tuple(replace(p, parent=index[p.parent], mirror=index.get(p.mirror, -1))
                      for p in (self.parts[k] for k in keep))
        return replace(self, parts=parts, joint_parts=tuple(index[k] for k in self.joint_parts), _cache={})

    def with_sizes(
        self,
        lengths: np.ndarray | None = None,
        offsets: np.ndarray | None = None,
        radius_scale: float | np.ndarray = 1.0,
    ) -> BodyModel:
        """A copy with other sizes.

        Parameters
        ----------
        lengths: (K,) segment lengths in mm, or None to keep them.
        offsets: (K, 3) proximal-joint offsets in the parent's frame, mm, or None
            to keep them. Rows of parts attached at their parent's tip are ignored
            (they follow the parent's length).
        radius_scale: scalar or (K,) factor applied to both radii of each part.
        """
        scale = np.broadcast_to(np.asarray(radius_scale, float), (self.K,))
        parts = []
        for k, p in enumerate(self.parts):
            length = p.length if lengths is None else float(lengths[k])
            offset = p.offset
            if offsets is not None and p.offset is not None:
                offset = tuple(float(v) for v in offsets[k])
            radius = (p.radius[0] * scale[k], p.radius[1] * scale[k])
            parts.append(replace(p, length=length, offset=offset, radius=radius))
        return replace(self, parts=tuple(parts), _cache={})


def _taper(radius: tuple[float, float], e: float) -> float:
    """The radius ``e`` segment lengths from the proximal joint, r(e) = (1 − e) r0 + e r1."""
    return (1 - e) * radius[0] + e * radius[1]


def _table(value, where: str, path) -> dict:
    """``value`` if it is a TOML table, else an InputError naming ``where``."""
    if not isinstance(value, dict):
        raise InputError(f"expected a table, got {show_value(value)}", path=path, field=where)
    return value


def _text(value, where: str, path, *, empty: bool = True) -> str:
    """``value`` if it is a string (non-empty unless ``empty``), else an InputError."""
    if not isinstance(value, str) or (not empty and not value):
        kind = "a string" if empty else "a non-empty string"
        raise InputError(f"expected {kind}, got {show_value(value)}", path=path, field=where)
    return value


def _float(value) -> float | None:
    """A TOML number as a float; None for anything else (bools, strings, tables, ...).

    Raises OverflowError for an integer beyond the float range (about 1.8e308).
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def _number(value, where: str, path) -> float:
    """One number as a float (may be ±inf, never NaN), else an InputError."""
    try:
        number = _float(value)
    except OverflowError:
        raise InputError(f"number too large for a float: {show_value(value)}", path=path, field=where) from None
    if number is None:
        raise InputError(f"expected a number, got {show_value(value)}", path=path, field=where)
    if math.isnan(number):
        raise InputError("numbers must not be NaN", path=path, field=where)
    return number


def _floats(value, n: int, where: str, path, *, finite: bool = True) -> tuple[float, ...]:
    """A list of ``n`` numbers (finite unless ``finite`` is False; never NaN) as floats."""
    if not isinstance(value, list) or len(value) != n:
        raise InputError(f"expected a list of {n} numbers, got {show_value(value)}", path=path, field=where)
    numbers = tuple(_number(v, where, path) for v in value)
    if finite and not all(map(math.isfinite, numbers)):
        raise InputError(f"numbers must be finite, got {show_value(value)}", path=path, field=where)
    return numbers


def _positive(value, where: str, path, what: str) -> float:
    """A finite number > 0, else an InputError saying ``what`` it must be."""
    try:
        number = _float(value)
    except OverflowError:
        number = math.inf
    if number is None or not (math.isfinite(number) and number > 0):
        raise InputError(f"must be {what}, got {show_value(value)}", path=path, field=where)
    return number


def _vec3(value, where: str, path) -> tuple[float, float, float]:
    """Three finite numbers (a point or a direction), else an InputError."""
    return _floats(value, 3, where, path)  # type: ignore[return-value]


def _unit(value, where: str, path) -> tuple[float, float, float]:
    """A direction: three finite numbers, not all zero, scaled to unit length.

    Dividing by the largest component first keeps the norm free of overflow
    (``[1e200, 1e200, 0]``) and underflow (``[1e-200, 0, 0]``).
    """
    v = np.asarray(_vec3(value, where, path))
    scale = np.abs(v).max()
    if scale == 0:
        raise InputError("axis must not be zero", path=path, field=where)
    v = v / scale
    return tuple(float(x) for x in v / np.linalg.norm(v))  # type: ignore[return-value]


def _parse_dof(raw, where: str, path) -> Dof:
    raw = _table(raw, where, path)
    for key in ("name", "kind", "axis", "limits"):
        if key not in raw:
            raise InputError("missing", path=path, field=f"{where}.{key}")
    name = _text(raw["name"], f"{where}.name", path, empty=False)
    if not isinstance(raw["kind"], str) or raw["kind"] not in _KINDS:
        raise InputError(f"kind must be one of {_KINDS}, got {show_value(raw['kind'])}", path=path, field=f"{where}.kind")
    axis = _unit(raw["axis"], f"{where}.axis", path)
    lower, upper = _floats(raw["limits"], 2, f"{where}.limits", path, finite=False)
    if lower > upper:
        raise InputError("limits must be [lower, upper] with lower <= upper", path=path, field=f"{where}.limits")
    return Dof(name=name, kind=raw["kind"], axis=axis, lower=lower, upper=upper)


def _parse_part(raw, k: int, index: dict[str, int], path) -> Part:
    """Part ``k`` of a preset; ``index`` maps the names of parts 0..k-1 to their indices."""
    where = f"parts[{k}]"
    raw = _table(raw, where, path)
    name = _text(raw.get("name"), f"{where}.name", path, empty=False)
    if name in index:
        raise InputError(f"duplicate part name {name!r}", path=path, field=f"{where}.name")
    parent_name = _text(raw.get("parent", ""), f"{where}.parent", path)
    if parent_name == "":
        if k != 0:
            raise InputError("only the first part may be the root", path=path, field=f"{where}.parent")
        parent = -1
    elif parent_name not in index:
        raise InputError(f"parent {parent_name!r} must be listed before {name!r}", path=path, field=f"{where}.parent")
    else:
        parent = index[parent_name]
    raw_offset = raw.get("offset", [0.0, 0.0, 0.0])
    offset = None if raw_offset == "tip" else _vec3(raw_offset, f"{where}.offset", path)
    if offset is None and parent < 0:
        raise InputError('the root cannot be attached at a "tip"', path=path, field=f"{where}.offset")
    radius = _floats(raw.get("radius"), 2, f"{where}.radius", path)
    if min(radius) <= 0:
        raise InputError("must be [proximal, distal] positive radii in mm", path=path, field=f"{where}.radius")
    extent = _positive(raw.get("extent", 1.0), f"{where}.extent", path, "a finite positive number")
    if extent < 1.0 or _taper(radius, extent) <= 0:
        raise InputError("must be >= 1, and the cone's radius, tapered on to it, must stay positive",
                         path=path, field=f"{where}.extent")
    base = _number(raw.get("base", 0.0), f"{where}.base", path)
    if not (math.isfinite(base) and base >= 0) or _taper(radius, -base) <= 0:
        raise InputError("must be a finite number >= 0, and the cone's radius, tapered on to it, must stay "
                         "positive", path=path, field=f"{where}.base")
    mirror = _text(raw.get("mirror", ""), f"{where}.mirror", path)
    if mirror and mirror not in index:
        raise InputError(f"mirror part {mirror!r} must be listed before {name!r}", path=path, field=f"{where}.mirror")
    raw_dofs = raw.get("dofs", [])
    if not isinstance(raw_dofs, list):
        raise InputError(f"expected a list of tables, got {show_value(raw_dofs)}", path=path, field=f"{where}.dofs")
    return Part(
        name=name,
        parent=parent,
        offset=offset,
        axis=_unit(raw.get("axis"), f"{where}.axis", path),
        length=_positive(raw.get("length"), f"{where}.length", path, "a finite positive number of mm"),
        radius=radius,  # type: ignore[arg-type]
        depth_ratio=_positive(raw.get("depth_ratio", 1.0), f"{where}.depth_ratio", path, "a finite positive number"),
        dofs=tuple(_parse_dof(d, f"{where}.dofs[{i}]", path) for i, d in enumerate(raw_dofs)),
        mirror=index[mirror] if mirror else -1,
        extent=extent,
        base=base,
    )


def _parse_joints(raw, index: dict[str, int], path) -> tuple[tuple[int, ...], tuple[bool, ...]]:
    """(J,) carrying part and (J,) at-tip flag of each evaluation joint from the ``[joints]`` table."""
    raw = _table(raw, "joints", path)
    joint_parts, joint_at_tip = [], []
    for name in JOINT_NAMES:
        spec = raw.get(name)
        if not (isinstance(spec, list) and len(spec) == 2 and isinstance(spec[0], str) and spec[0] in index
                and spec[1] in ("origin", "tip")):
            raise InputError('expected ["<part>", "origin" | "tip"]', path=path, field=f"joints.{name}")
        joint_parts.append(index[spec[0]])
        joint_at_tip.append(spec[1] == "tip")
    return tuple(joint_parts), tuple(joint_at_tip)


def parse_preset(data: dict, path: str | Path = "<preset>") -> BodyModel:
    """Build a :class:`BodyModel` from the parsed TOML of a preset (see ``default.toml``).

    Every value is checked for its kind (table, list, string, number) and
    range before it is used; any problem raises :class:`InputError` naming the
    file and the field (``parts[3].dofs[0].axis``).
    """
    if not isinstance(data, dict):
        raise InputError(f"a preset must be a TOML table, got {show_value(data)}", path=path)
    raw_parts = data.get("parts")
    if not isinstance(raw_parts, list) or not raw_parts:
        raise InputError("a preset needs at least one [[parts]] table", path=path, field="parts")
    index: dict[str, int] = {}
    parts: list[Part] = []
    for k, raw in enumerate(raw_parts):
        parts.append(_parse_part(raw, k, index, path))
        index[parts[-1].name] = k
    names = [d.name for p in parts for d in p.dofs]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise InputError(f"duplicate degree-of-freedom names {sorted(dup)}", path=path, field="parts.dofs")
    joint_parts, joint_at_tip = _parse_joints(data.get("joints", {}), index, path)
    model = _table(data.get("model", {}), "model", path)
    return BodyModel(
        name=_text(model.get("name", Path(str(path)).stem), "model.name", path),
        description=_text(model.get("description", ""), "model.description", path),
        parts=tuple(parts),
        joint_parts=joint_parts,
        joint_at_tip=joint_at_tip,
    )


def load_preset(name_or_path: str | Path = "default") -> BodyModel:
    """Load a body model: a preset shipped with the package by name, or a TOML file by path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        ref = resources.files("markerless.presets").joinpath(f"{name_or_path}.toml")
        if not ref.is_file():
            shipped = sorted(p.name[:-5] for p in resources.files("markerless.presets").iterdir() if p.name.endswith(".toml"))
            raise InputError(f"no body-model preset {str(name_or_path)!r}; shipped presets: {shipped}")
        text, path = ref.read_text(), Path(str(ref))
    else:
        try:
            text = path.read_bytes().decode("utf-8")
        except OSError as exc:
            raise InputError(f"cannot read body-model preset: {exc.strerror}", path=path) from None
        except UnicodeDecodeError as exc:
            raise InputError(f"not UTF-8 text: {exc}", path=path) from None
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        raise InputError(f"not valid TOML: {exc}", path=path) from None
    return parse_preset(data, path)
