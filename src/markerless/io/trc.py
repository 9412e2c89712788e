"""TRC marker files: points per frame as tab-separated text, the format OpenSim reads for inverse kinematics.

The tracker's 15 joints (or any named points) become virtual markers::

    write_trc("walk.trc", joints3d, fps=60.0)          # (F, 15, 3) mm, world; y up and mm in the file
    data = read_trc("walk.trc")                        # TrcData: names, frames, times, points (F, P, 3)

Points are given and returned in the world's millimetres and z-up axes; the
file holds them in its ``Units`` and, by default, OpenSim's y-up axes
(:mod:`markerless.io.units`).

References
----------
- OpenSim documentation, "Marker (.trc) Files"; OpenSim's ``TRCFileAdapter``
  (the header layout written here is the one it writes and reads).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from markerless.errors import InputError
from markerless.io.units import (
    UNIT_ALIASES,
    UNIT_MM,
    Units,
    check_fps,
    check_frames,
    check_points,
    to_file,
    to_world,
    units_mm,
)
from markerless.joints import JOINT_NAMES

__all__ = ["TrcData", "format_trc", "read_trc", "write_trc"]


_TRC_KEYS = ("DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units",
             "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames")


@dataclass
class TrcData:
    """A TRC marker file, in world axes and mm.

    Attributes
    ----------
    names:
        The P marker names.
    frames:
        ``(F,)`` int, 0-based frame numbers (the file's ``Frame#`` minus 1).
    times:
        ``(F,)`` seconds (the file's ``Time``).
    points:
        ``(F, P, 3)`` marker positions, mm, world axes; NaN where the file leaves a
        marker blank.
    rate:
        ``DataRate`` (Hz).
    units:
        The file's ``Units``.
    """

    names: tuple[str, ...]
    frames: np.ndarray
    times: np.ndarray
    points: np.ndarray
    rate: float
    units: str


def format_trc(
    joints: np.ndarray,
    fps: float,
    names: Sequence[str] = JOINT_NAMES,
    units: Units = "mm",
    y_up: bool = True,
    frames: np.ndarray | None = None,
    filename: str = "",
    precision: int | None = None,
) -> str:
    """The text of a TRC marker file (OpenSim's layout, tab-separated).

    Layout (what OpenSim's ``TRCFileAdapter`` writes and reads)::

        PathFileType  4  (X/Y/Z)  <filename>
        DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
        60.0      60.0        F          P           mm     60.0          1                   F
        Frame#  Time  pelvis        neck ...
                      X1  Y1  Z1    X2  Y2  Z2 ...
        <blank line>
        1  0.00000000  x  y  z  ...

    ``Frame#`` is 1-based (``frames + 1``), ``Time = frames / fps``. A NaN point is
    written as three empty fields (OpenSim reads them as missing).

    Parameters
    ----------
    joints:
        ``(F, P, 3)`` points in mm, world axes (NaN: missing).
    fps:
        Frame rate (Hz).
    names:
        The P marker names (default: the 15 evaluation joints).
    units:
        ``"mm"`` (default), ``"cm"`` or ``"m"``.
    y_up:
        Y-up axes (:data:`~markerless.io.units.WORLD_TO_Y_UP`, default: OpenSim is y-up) or the world's z-up.
    frames:
        ``(F,)`` 0-based frame numbers; default ``0..F-1``.
    filename:
        Written on the first line, as OpenSim does.
    precision:
        Decimals in file units; default 5 for mm, 6 for cm, 8 for m (10 nm).
    """
    joints = check_points(joints, names)
    fps = check_fps(fps)
    unit = units_mm(units)
    frames = check_frames(frames, joints.shape[0])
    bad = [n for n in names if not n or "\t" in n or "\n" in n or n != n.strip()]
    if bad:
        raise InputError(f"marker names must be non-empty and hold no tabs or outer spaces: {bad}",
                         field="names")
    if precision is None:
        precision = {"mm": 5, "cm": 6, "m": 8}[units]
    n_frames, n_points = joints.shape[:2]
    coords = np.char.mod(f"%.{precision}f", to_file(joints, unit, y_up).reshape(n_frames, -1))
    coords[np.isnan(joints).reshape(n_frames, -1)] = ""
    index = np.char.mod("%d", frames + 1)[:, None]
    times = np.char.mod("%.8f", frames / fps)[:, None]
    table = np.concatenate([index, times, coords], axis=1)            # (F, 2 + 3P) strings
    rate = repr(fps)
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{filename}",
        "\t".join(_TRC_KEYS),
        "\t".join([rate, rate, str(n_frames), str(n_points), units, rate,
                   str(int(frames[0]) + 1), str(n_frames)]),
        "Frame#\tTime\t" + "".join(f"{n}\t\t\t" for n in names),
        "\t\t" + "\t".join(f"{a}{i}" for i in range(1, n_points + 1) for a in "XYZ"),
        "",
    ]
    lines += ["\t".join(row) for row in table.tolist()]
    return "\n".join(lines) + "\n"


def write_trc(
    path: str | Path,
    joints: np.ndarray,
    fps: float,
    names: Sequence[str] = JOINT_NAMES,
    units: Units = "mm",
    y_up: bool = True,
    frames: np.ndarray | None = None,
    precision: int | None = None,
) -> None:
    """Write a TRC marker file; see :func:`format_trc` (``joints (F, P, 3)`` mm, world)."""
    path = Path(path)
    text = format_trc(joints, fps, names, units=units, y_up=y_up, frames=frames,
                      filename=path.name, precision=precision)
    path.write_text(text, encoding="utf-8")


def read_trc(path: str | Path, y_up: bool = True) -> TrcData:
    """Read a TRC marker file into world axes and mm.

    Parameters
    ----------
    path:
        The file (OpenSim's layout; blank lines between header and data are skipped,
        CRLF line endings accepted).
    y_up:
        Whether the file's axes are y-up (:data:`~markerless.io.units.WORLD_TO_Y_UP`, undone here) or
        already the world's z-up axes.

    Returns
    -------
    TrcData
        ``points (F, P, 3)`` in mm, world axes.

    Raises
    ------
    InputError
        For a malformed file, naming the line and field.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read TRC file: {exc}", path=path) from None

    def fail(line: int, message: str, field: str | None = None) -> InputError:
        return InputError(f"line {line}: {message}", path=path, field=field)

    if len(lines) < 5:
        raise fail(len(lines), "a TRC file needs 5 header lines")
    if not lines[0].startswith("PathFileType"):
        raise fail(1, "expected 'PathFileType' on the first line")
    keys = lines[1].split()
    values = lines[2].split()
    if tuple(keys) != _TRC_KEYS:
        raise fail(2, f"expected the keys {' '.join(_TRC_KEYS)}, found {' '.join(keys)!r}")
    if len(values) != len(keys):
        raise fail(3, f"{len(values)} values for {len(keys)} keys")
    meta = dict(zip(keys, values))
    try:
        rate = float(meta["DataRate"])
        n_frames = int(meta["NumFrames"])
        n_points = int(meta["NumMarkers"])
    except ValueError:
        raise fail(3, "DataRate, NumFrames and NumMarkers must be numbers") from None
    units = meta["Units"]
    if units.lower() not in UNIT_ALIASES:
        raise fail(3, f"unknown Units {units!r}; expected mm, cm or m", field="Units")
    unit = UNIT_MM[UNIT_ALIASES[units.lower()]]
    labels = [t for t in lines[3].rstrip("\r").split("\t") if t.strip()]
    if labels[:2] != ["Frame#", "Time"] or len(labels) != n_points + 2:
        raise fail(4, f"expected 'Frame#', 'Time' and {n_points} marker names, found {labels}")
    names = tuple(t.strip() for t in labels[2:])
    xyz = lines[4].split()
    expected = [f"{a}{i}" for i in range(1, n_points + 1) for a in "XYZ"]
    if xyz != expected:
        raise fail(5, f"expected the column labels X1 Y1 Z1 ... Z{n_points}")

    first = 5
    while first < len(lines) and not lines[first].strip():
        first += 1
    rows = []
    width = 2 + 3 * n_points
    for k in range(first, len(lines)):
        text = lines[k].rstrip("\r\n")
        if not text.strip():
            break  # OpenSim: an empty line ends the data
        fields = text.split("\t")
        if len(fields) > width and not any(f.strip() for f in fields[width:]):
            fields = fields[:width]
        if len(fields) != width:
            raise fail(k + 1, f"{len(fields)} fields, expected {width} (Frame#, Time, X Y Z per marker)")
        try:
            rows.append([float(f) if f.strip() else math.nan for f in fields])
        except ValueError:
            raise fail(k + 1, "a value is not a number") from None
    if len(rows) != n_frames:
        raise fail(3, f"NumFrames is {n_frames} but {len(rows)} data rows follow", field="NumFrames")
    table = np.array(rows, dtype=np.float64).reshape(len(rows), width)
    if np.any(np.isnan(table[:, :2])):
        raise fail(first + 1, "every row needs a Frame# and a Time")
    points = table[:, 2:].reshape(len(rows), n_points, 3)
    return TrcData(
        names=names,
        frames=table[:, 0].astype(np.int64) - 1,
        times=table[:, 1],
        points=to_world(points, unit, y_up),
        rate=rate,
        units=units,
    )
