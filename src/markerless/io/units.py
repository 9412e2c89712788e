"""Units and axes of the files that hold points: millimetres, centimetres or metres, z up or y up.

The world is millimetres, right-handed, z up (docs/conventions.md). Animation
and biomechanics tools often want y up: with ``y_up=True`` every coordinate is
expressed in the axes :data:`WORLD_TO_Y_UP`, ``(x, y, z) -> (x, z, -y)``: x stays
x, up becomes +y, and the world's -y becomes +z. This is the inverse of
:data:`markerless.mocap.BVH_TO_WORLD`, the map the project uses to read y-up
BVH files. The writers of BVH (:mod:`markerless.export`), TRC
(:mod:`markerless.io.trc`) and C3D (:mod:`markerless.io.c3d`) files share these
conversions and checks::

    to_file(points, units_mm("cm"), y_up=True)      # (..., 3) world mm -> file cm, y up
    to_world(file_points, UNIT_MM["m"], y_up=True)   # and back
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from markerless.errors import InputError

__all__ = [
    "UNIT_ALIASES",
    "UNIT_MM",
    "Units",
    "WORLD_TO_Y_UP",
    "axes_matrix",
    "check_fps",
    "check_frames",
    "check_points",
    "to_file",
    "to_world",
    "units_mm",
]

Units = Literal["mm", "cm", "m"]

UNIT_MM: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
"""Millimetres per file unit, for the units the exporters write."""

UNIT_ALIASES: dict[str, str] = {"mm": "mm", "millimeters": "mm", "millimetres": "mm",
                 "cm": "cm", "centimeters": "cm", "centimetres": "cm",
                 "m": "m", "meters": "m", "metres": "m"}

WORLD_TO_Y_UP: np.ndarray = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""``(3, 3)`` proper rotation from the z-up world to y-up axes: (x, y, z) -> (x, z, -y)."""
"""The spellings of each unit that the readers accept (TRC's ``Units``, C3D's ``POINT:UNITS``)."""


def units_mm(units: str, field: str = "units") -> float:
    """Millimetres per ``units`` (one of :data:`UNIT_MM`); InputError naming ``field`` otherwise."""
    if units not in UNIT_MM:
        raise InputError(f"unknown units {units!r}; use one of {', '.join(UNIT_MM)}", field=field)
    return UNIT_MM[units]


def check_fps(fps: float) -> float:
    """``fps`` as a positive finite float (Hz); InputError otherwise."""
    fps = float(fps)
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"the frame rate must be a positive number of Hz, got {fps!r}", field="fps")
    return fps


def axes_matrix(y_up: bool) -> np.ndarray:
    """The ``(3, 3)`` rotation W from world axes to file axes: :data:`WORLD_TO_Y_UP` or I."""
    return WORLD_TO_Y_UP.copy() if y_up else np.eye(3)


def to_file(points: np.ndarray, units_mm: float, y_up: bool) -> np.ndarray:
    """World mm ``(..., 3)`` -> file units and axes ``(..., 3)``: ``W @ X / unit``."""
    return (np.asarray(points, dtype=np.float64) @ axes_matrix(y_up).T) / units_mm


def to_world(points: np.ndarray, units_mm: float, y_up: bool) -> np.ndarray:
    """File units and axes ``(..., 3)`` -> world mm ``(..., 3)``: ``Wᵀ @ X · unit``."""
    return (np.asarray(points, dtype=np.float64) * units_mm) @ axes_matrix(y_up)


def check_points(joints: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """``joints (F, P, 3)`` as float64: F >= 1 frames of P named points, NaN for a missing one, none infinite."""
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[2] != 3 or joints.shape[0] == 0:
        raise InputError(f"joints must have shape (F, P, 3) with F >= 1, got {joints.shape}",
                         field="joints")
    if joints.shape[1] != len(names):
        raise InputError(f"{joints.shape[1]} points but {len(names)} names", field="names")
    if np.any(np.isinf(joints)):
        raise InputError("joints must be finite (NaN marks a missing point)", field="joints")
    return joints


def check_frames(frames: np.ndarray | None, n_frames: int) -> np.ndarray:
    """``(F,)`` int64 frame numbers: ``frames`` checked (non-negative integers), or 0..F-1 for None."""
    if frames is None:
        return np.arange(n_frames, dtype=np.int64)
    frames = np.asarray(frames)
    if frames.shape != (n_frames,) or not np.all(frames == np.round(frames)) or np.any(frames < 0):
        raise InputError(f"frames must be {n_frames} non-negative integers", field="frames")
    return frames.astype(np.int64)
