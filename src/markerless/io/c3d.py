"""C3D files: the binary standard of biomechanics labs for 3D points (and analog data) per frame.

Vicon Nexus, Qualisys, Mokka, OpenSim and ezc3d read it; this module writes and
reads the points through the ``c3d`` package (py-c3d, the ``export`` extra)::

    write_c3d("walk.c3d", joints3d, fps=60.0)          # (F, 15, 3) mm, world; z up in the file
    write_c3d("walk.c3d", joints3d, fps=60.0, residuals=spread)   # and each point's residual (F, 15) mm
    data = read_c3d("walk.c3d")                        # C3dData: names, first_frame, rate, points (F, P, 3)

A point's *residual* is the file's word for how much to trust it (a motion-capture
system writes the reconstruction's error there); ``markerless export --c3d`` writes
the tracker's per-joint spread (``track.npz``'s ``joint_spread_mm``,
:mod:`markerless.confidence`). The format stores it as a byte times ``|POINT:SCALE|``,
so the scale is chosen to hold the largest residual to the nearest millimetre or
better (1 mm steps up to 255 mm).

Points are given and returned in the world's millimetres and z-up axes
(:mod:`markerless.io.units`).

References
----------
- Motion Lab Systems, "The C3D File Format: A Technical User Guide", 2008;
  py-c3d, https://github.com/EmbodiedCognition/py-c3d.
"""

from __future__ import annotations

import struct
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from markerless.errors import InputError
from markerless.io.units import UNIT_ALIASES, UNIT_MM, check_fps, check_points, to_file, to_world
from markerless.joints import JOINT_NAMES

__all__ = ["C3dData", "read_c3d", "write_c3d"]


def _c3d():
    try:
        import c3d
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ModuleNotFoundError(
            "C3D files need the 'c3d' package (py-c3d): pip install 'c3d>=0.6'") from exc
    return c3d


@dataclass
class C3dData:
    """The 3D points of a C3D file, in world axes and mm.

    Attributes
    ----------
    names:
        The P point labels.
    first_frame:
        0-based number of the first frame (the header's 1-based first frame minus 1).
    rate:
        Point rate (Hz; stored as a 32-bit float in the file).
    points:
        ``(F, P, 3)`` mm, world axes; NaN where a point is invalid (residual < 0).
    residuals:
        ``(F, P)`` mm: each point's residual (0: a computed point without one); NaN
        where invalid.
    """

    names: tuple[str, ...]
    first_frame: int
    rate: float
    points: np.ndarray
    residuals: np.ndarray | None = None


def write_c3d(
    path: str | Path,
    joints: np.ndarray,
    fps: float,
    names: Sequence[str] = JOINT_NAMES,
    first_frame: int = 0,
    y_up: bool = False,
    residuals: np.ndarray | None = None,
) -> None:
    """Write points as a C3D file: float storage, mm, no analog channels.

    Each point has residual 0 (a computed point) or -1 (invalid, where NaN), or
    the one ``residuals`` gives it.
    ``POINT:X_SCREEN``/``Y_SCREEN`` say which axes point right and up on screen
    (``+X``/``+Z`` for z-up, ``+X``/``+Y`` for y-up), as viewers such as Mokka use.

    Parameters
    ----------
    path:
        The file to write.
    joints:
        ``(F, P, 3)`` points in mm, world axes (NaN: missing).
    fps:
        Point rate (Hz).
    names:
        The P point labels (default: the 15 evaluation joints).
    first_frame:
        0-based number of the first frame (the file stores it 1-based).
    y_up:
        Write y-up axes (:data:`~markerless.io.units.WORLD_TO_Y_UP`); default keeps the world's z-up,
        the usual lab convention.
    residuals:
        ``(F, P)`` mm >= 0, each point's residual (NaN: none, written as 0). Stored in
        steps of ``|POINT:SCALE|`` = max(1, largest / 255) mm; a positive residual is
        written as at least one step, as 0 means "no residual".
    """
    c3d = _c3d()
    joints = check_points(joints, names)
    fps = check_fps(fps)
    scale = 1.0
    if residuals is not None:
        residuals = np.asarray(residuals, np.float64)
        if residuals.shape != joints.shape[:2] or (residuals < 0).any():
            raise InputError(f"residuals must be {joints.shape[:2]} values >= 0, got shape {residuals.shape}",
                             field="residuals")
        residuals = np.nan_to_num(residuals, nan=0.0)
        scale = max(1.0, float(residuals.max(initial=0.0)) / 255.0)
        steps = np.where(residuals > 0, np.maximum(np.rint(residuals / scale), 1.0), 0.0)
    if int(first_frame) != first_frame or first_frame < 0:
        raise InputError(f"first_frame must be a non-negative integer, got {first_frame!r}",
                         field="first_frame")
    xyz = to_file(joints, 1.0, y_up)                                  # (F, P, 3) mm
    missing = np.isnan(xyz).any(axis=2)                                # (F, P)
    data = np.zeros(xyz.shape[:2] + (5,), dtype=np.float32)            # x y z residual cameras
    data[..., :3] = np.where(missing[..., None], 0.0, xyz)
    data[..., 3] = np.where(missing, -1.0, 0.0 if residuals is None else steps * scale)
    writer = c3d.Writer(point_rate=fps, analog_rate=0.0, point_scale=-scale, point_units="mm")
    writer.set_point_labels(list(names))
    writer.set_start_frame(int(first_frame) + 1)
    writer.set_screen_axis("+X", "+Y" if y_up else "+Z")
    no_analog = np.zeros((0, 0), dtype=np.float32)
    writer.add_frames([(frame, no_analog) for frame in data])
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No analog data found", category=UserWarning)
        with open(path, "wb") as handle:
            writer.write(handle)


def read_c3d(path: str | Path, y_up: bool = False) -> C3dData:
    """Read the 3D points of a C3D file into world axes and mm.

    Parameters
    ----------
    path:
        The file (any C3D file py-c3d reads; ``POINT:UNITS`` mm, cm or m).
    y_up:
        Whether the file's axes are y-up (undone here) or the world's z-up.

    Returns
    -------
    C3dData
        ``points (F, P, 3)``.
    """
    c3d = _c3d()
    path = Path(path)
    try:
        handle = open(path, "rb")
    except OSError as exc:
        raise InputError(f"cannot read C3D file: {exc.strerror}", path=path) from None
    with handle, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No analog data found", category=UserWarning)
        try:
            reader = c3d.Reader(handle)
            frames = [points.copy() for _, points, _ in reader.read_frames()]
        except (ValueError, KeyError, OSError, struct.error, AssertionError) as exc:
            # py-c3d signals a wrong magic number or layout with assert/struct errors.
            raise InputError(f"not a readable C3D file: {exc}", path=path) from None
        units_param = reader.get("POINT:UNITS")
        units = units_param.string_value.strip() if units_param is not None else "mm"
        names = tuple(str(n).strip() for n in reader.point_labels)
        rate = float(reader.point_rate)
        first = int(reader.first_frame) - 1
    if units.lower() not in UNIT_ALIASES:
        raise InputError(f"unknown POINT:UNITS {units!r}", path=path, field="POINT:UNITS")
    data = np.array(frames, dtype=np.float64).reshape(len(frames), len(names), 5)
    invalid = data[..., 3] < 0
    xyz = np.where(invalid[..., None], np.nan, data[..., :3])
    mm = UNIT_MM[UNIT_ALIASES[units.lower()]]
    return C3dData(names=names, first_frame=first, rate=rate, points=to_world(xyz, mm, y_up),
                   residuals=np.where(invalid, np.nan, data[..., 3] * mm))
