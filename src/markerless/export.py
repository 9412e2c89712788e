"""Export tracked motion to the tools people already use: BVH, TRC and C3D.

A tracking run (``markerless track SEQ --out OUT``) leaves the motion in
``OUT/track.npz``: the body-model states ``(F, D)`` and the 15 evaluation joints
``(F, 15, 3)``. This module writes them in three standard formats::

    >>> export_run("OUT", bvh="walk.bvh", trc="walk.trc", c3d="walk.c3d")  # doctest: +SKIP
    ExportResult(written={'bvh': ..., 'trc': ..., 'c3d': ...}, fps=60.0, ...)

- **BVH** (:func:`write_model_bvh`): the fitted body model as a skeleton and its
  joint angles per frame, for animation tools (Blender, MotionBuilder, Maya).
  One BVH joint per body part; ``OFFSET`` = the part's proximal joint in its
  parent's frame (the fitted subject's sizes), ``End Site`` = the segment tip of
  each leaf part. The root has ``Xposition Yposition Zposition`` (its whole
  position, with ``OFFSET 0 0 0``: readers differ on whether position channels
  add to the offset or replace it, and this reads the same either way) and every
  joint three rotation channels in one Euler order (``ZXY`` by default). Each part's
  *local* rotation ``L_k = R_parent(k)ᵀ · R_k`` (from
  :func:`markerless.body.part_poses`) is decomposed into that order with
  :class:`scipy.spatial.transform.Rotation`, which is exact for any axes and
  degrees of freedom of the model (a BVH joint's rotation is
  ``R = R_c1 · R_c2 · R_c3`` over its channels in file order, i.e. intrinsic
  Euler angles, as :mod:`markerless.io.bvh` reads them). The angles are unwrapped
  over time so that a subject turning round never jumps by 360°.
- **TRC** (:func:`write_trc`): the 15 joints as virtual markers, the tab-separated
  text that OpenSim reads for inverse kinematics; :func:`read_trc` reads it back.
- **C3D** (:func:`write_c3d`): the 15 joints as 3D points in the binary standard
  of biomechanics labs (Vicon Nexus, Qualisys, Mokka, OpenSim, ezc3d), through
  the ``c3d`` package (py-c3d); :func:`read_c3d` reads it back.

Axes and units
--------------
The world is millimetres, right-handed, z up (DESIGN.md §2). Animation and
biomechanics tools often want y up: with ``y_up=True`` every coordinate is
expressed in the axes :data:`WORLD_TO_Y_UP`, ``(x, y, z) -> (x, z, -y)``: x stays
x, up becomes +y, and the world's -y becomes +z. This is the inverse of
:data:`markerless.mocap.BVH_TO_WORLD`, the map the project uses to read y-up BVH
files, and it is what Blender's BVH importer undoes with its default axis
settings (Forward ``-Z``, Up ``Y``), so an exported y-up file lands in Blender
exactly in the tracker's world axes. For OpenSim (y up, x forward, z to the
right) it keeps a subject walking along +x walking forward with its right side
at +z. In a y-up BVH the change of axes applies to the whole skeleton
(``OFFSET`` s, ``End Site`` s, every local rotation ``W · L · Wᵀ``), not only to
the root, so the rest pose (all channels zero) stands upright along +y as
importers and retargeting tools expect.

``docs/export.md`` says how to import each file in Blender, OpenSim and C3D readers.

References
----------
- M. Meredith and S. Maddock, "Motion capture file formats explained", University
  of Sheffield, 2001 (BVH).
- OpenSim documentation, "Marker (.trc) Files"; OpenSim's ``TRCFileAdapter``
  (the header layout written here is the one it writes and reads).
- Motion Lab Systems, "The C3D File Format: A Technical User Guide", 2008;
  py-c3d, https://github.com/EmbodiedCognition/py-c3d.
- Blender manual, "Import-Export: BioVision Motion Capture (BVH)".
"""

from __future__ import annotations

import math
import struct
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from markerless.body import BodyModel, part_poses
from markerless.errors import InputError
from markerless.io.bvh import BvhSkeleton, Motion, global_positions, write_bvh
from markerless.io.run import TrackedRun, load_run
from markerless.joints import JOINT_NAMES

__all__ = [
    "UNIT_MM",
    "WORLD_TO_Y_UP",
    "EULER_ORDERS",
    "DEFAULT_BVH_NAMES",
    "DEFAULT_FPS",
    "axes_matrix",
    "bvh_names",
    "joint_sites",
    "local_motion",
    "model_motion",
    "write_model_bvh",
    "bvh_joints",
    "format_trc",
    "write_trc",
    "read_trc",
    "TrcData",
    "write_c3d",
    "read_c3d",
    "C3dData",
    "run_fps",
    "export_run",
    "ExportResult",
]

Units = Literal["mm", "cm", "m"]

UNIT_MM: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
"""Millimetres per file unit, for the units the exporters write."""

_UNIT_ALIASES = {"mm": "mm", "millimeters": "mm", "millimetres": "mm",
                 "cm": "cm", "centimeters": "cm", "centimetres": "cm",
                 "m": "m", "meters": "m", "metres": "m"}

WORLD_TO_Y_UP: np.ndarray = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""``(3, 3)`` proper rotation from the z-up world to y-up axes: (x, y, z) -> (x, z, -y)."""

EULER_ORDERS: tuple[str, ...] = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
"""Euler orders a BVH joint's three rotation channels may take (file order)."""

DEFAULT_BVH_NAMES: dict[str, str] = {
    "torso": "Hips",
    "head": "Head",
    "l_uarm": "LeftArm",
    "l_larm": "LeftForeArm",
    "r_uarm": "RightArm",
    "r_larm": "RightForeArm",
    "l_thigh": "LeftUpLeg",
    "l_shin": "LeftLeg",
    "r_thigh": "RightUpLeg",
    "r_shin": "RightLeg",
    "l_foot": "LeftFoot",
    "r_foot": "RightFoot",
}
"""BVH joint name of each part of the default body model (the CMU/Mixamo names that
retargeting tools recognise); parts of other models keep their own names."""

DEFAULT_FPS = 60.0
"""Frame rate used when neither the caller nor the run's sequence gives one (Hz)."""


# --------------------------------------------------------------------------- helpers


def _units_mm(units: str, field: str = "units") -> float:
    if units not in UNIT_MM:
        raise InputError(f"unknown units {units!r}; use one of {', '.join(UNIT_MM)}", field=field)
    return UNIT_MM[units]


def _check_fps(fps: float) -> float:
    fps = float(fps)
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"the frame rate must be a positive number of Hz, got {fps!r}", field="fps")
    return fps


def axes_matrix(y_up: bool) -> np.ndarray:
    """The ``(3, 3)`` rotation W from world axes to file axes: :data:`WORLD_TO_Y_UP` or I."""
    return WORLD_TO_Y_UP.copy() if y_up else np.eye(3)


def _to_file(points: np.ndarray, units_mm: float, y_up: bool) -> np.ndarray:
    """World mm ``(..., 3)`` -> file units and axes ``(..., 3)``: ``W @ X / unit``."""
    return (np.asarray(points, dtype=np.float64) @ axes_matrix(y_up).T) / units_mm


def _to_world(points: np.ndarray, units_mm: float, y_up: bool) -> np.ndarray:
    """File units and axes ``(..., 3)`` -> world mm ``(..., 3)``: ``Wᵀ @ X · unit``."""
    return (np.asarray(points, dtype=np.float64) * units_mm) @ axes_matrix(y_up)


def _check_joints(joints: np.ndarray, names: Sequence[str]) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[2] != 3 or joints.shape[0] == 0:
        raise InputError(f"joints must have shape (F, P, 3) with F >= 1, got {joints.shape}",
                         field="joints")
    if joints.shape[1] != len(names):
        raise InputError(f"{joints.shape[1]} points but {len(names)} names", field="names")
    if np.any(np.isinf(joints)):
        raise InputError("joints must be finite (NaN marks a missing point)", field="joints")
    return joints


def _check_frames(frames: np.ndarray | None, n_frames: int) -> np.ndarray:
    if frames is None:
        return np.arange(n_frames, dtype=np.int64)
    frames = np.asarray(frames)
    if frames.shape != (n_frames,) or not np.all(frames == np.round(frames)) or np.any(frames < 0):
        raise InputError(f"frames must be {n_frames} non-negative integers", field="frames")
    return frames.astype(np.int64)


# --------------------------------------------------------------------------- BVH


def bvh_names(model: BodyModel, names: Mapping[str, str] | None = None) -> list[str]:
    """The BVH joint name of each of the K parts.

    Parameters
    ----------
    model:
        The body model.
    names:
        Part name -> BVH joint name; parts not in it keep their own name.
        ``None`` uses :data:`DEFAULT_BVH_NAMES`; ``{}`` keeps every part name.

    Raises
    ------
    ValueError
        If two parts get the same name, or a name is empty or holds whitespace
        (BVH readers split joint lines on whitespace).
    """
    table = DEFAULT_BVH_NAMES if names is None else names
    out = [table.get(p, p) for p in model.part_names]
    bad = [n for n in out if not n or any(c.isspace() for c in n)]
    if bad:
        raise ValueError(f"BVH joint names must be non-empty single words, got {bad}")
    if len(set(out)) != len(out):
        raise ValueError(f"BVH joint names must be unique, got {out}")
    return out


def _children(model: BodyModel) -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in range(model.K)]
    for k, p in enumerate(model.parents):
        if p >= 0:
            kids[p].append(k)
    return kids


def _depth_first(model: BodyModel) -> np.ndarray:
    """``(K,)`` the parts in depth-first order (children in model order), the order in
    which a BVH file lists its joints; the identity for the shipped presets."""
    kids = _children(model)
    order, stack = [], [0]
    while stack:
        k = stack.pop()
        order.append(k)
        stack.extend(reversed(kids[k]))
    return np.array(order, dtype=np.int64)


def _has_position(model: BodyModel) -> np.ndarray:
    """``(K,)`` bool: parts that need position channels (the root, any translation DOF)."""
    has = np.zeros(model.K, dtype=bool)
    has[0] = True
    has[model.part_of_dof[~model.is_rotation]] = True
    return has


def joint_sites(model: BodyModel) -> tuple[np.ndarray, np.ndarray]:
    """Where each evaluation joint sits on the exported BVH skeleton.

    A joint at a part's origin is that part's BVH joint. A joint at a part's tip
    is the origin of a child part attached exactly there (e.g. ``neck``, the
    torso's tip, is the head's origin), or else the part's ``End Site``
    (``head``, wrists, ankles on the leaf parts).

    Parameters
    ----------
    model:
        The body model.

    Returns
    -------
    parts:
        ``(J,)`` int, the part (= BVH joint) carrying each evaluation joint.
    at_end:
        ``(J,)`` bool, True where the joint is that BVH joint's ``End Site``.
    """
    kids = _children(model)
    has_pos = _has_position(model)
    parts, at_end = [], []
    for k, tip in zip(model.joint_parts, model.joint_at_tip):
        if not tip:
            parts.append(k)
            at_end.append(False)
            continue
        at_tip = [c for c in kids[k]
                  if not has_pos[c] and np.allclose(model.offsets[c], model.segments[k])]
        parts.append(at_tip[0] if at_tip else k)
        at_end.append(not at_tip)
    return np.array(parts, dtype=np.int64), np.array(at_end, dtype=bool)


def _end_site_parts(model: BodyModel) -> np.ndarray:
    """``(K,)`` bool: leaf parts, and parts whose tip carries a joint no child sits on."""
    kids = _children(model)
    ends = np.array([not c for c in kids], dtype=bool)
    parts, at_end = joint_sites(model)
    ends[parts[at_end]] = True
    return ends


def local_motion(model: BodyModel, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each part's rotation and translation relative to its parent, as BVH stores them.

    With the global poses ``(R_k, t_k)`` of :func:`markerless.body.part_poses`,

        L_k = R_pᵀ · R_k                          (local rotation)
        p_k = R_pᵀ · (t_k − t_p) − offset_k       (position channels)

    where p is the parent (the world, ``R = I, t = 0``, for the root), so that
    ``t_k = t_p + R_p (offset_k + p_k)`` and ``R_k = R_p L_k``, the BVH chain.
    ``p_k`` is zero for parts without translation degrees of freedom.

    Parameters
    ----------
    model:
        The body model.
    states:
        ``(F, D)`` states (radians / mm).

    Returns
    -------
    L:
        ``(F, K, 3, 3)`` local rotations.
    p:
        ``(F, K, 3)`` local translations beyond the offsets, mm.
    """
    R, t = part_poses(model, states)                                   # (F, K, 3, 3), (F, K, 3)
    n = R.shape[0]
    R_ext = np.concatenate([np.broadcast_to(np.eye(3), (n, 1, 3, 3)), R], axis=1)
    t_ext = np.concatenate([np.zeros((n, 1, 3)), t], axis=1)
    Rp = R_ext[:, model.parents + 1]                                   # (F, K, 3, 3)
    tp = t_ext[:, model.parents + 1]                                   # (F, K, 3)
    L = np.einsum("fkji,fkjl->fkil", Rp, R)                            # R_pᵀ R_k
    p = np.einsum("fkji,fkj->fki", Rp, t - tp) - model.offsets         # R_pᵀ (t_k − t_p) − offset
    return L, p


def _euler_degrees(L: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles ``(F, K, 3)`` in degrees of rotations ``L (F, K, 3, 3)``,
    unwrapped over the F frames."""
    f, k = L.shape[:2]
    with warnings.catch_warnings():
        # At gimbal lock scipy sets the third angle to zero; the matrix is still exact.
        warnings.filterwarnings("ignore", message="Gimbal lock detected", category=UserWarning)
        angles = Rotation.from_matrix(L.reshape(-1, 3, 3)).as_euler(order, degrees=True)
    return np.unwrap(angles.reshape(f, k, 3), period=360.0, axis=0)


def model_motion(
    model: BodyModel,
    states: np.ndarray,
    fps: float,
    units: Units = "cm",
    y_up: bool = False,
    order: str = "ZXY",
    names: Mapping[str, str] | None = None,
) -> Motion:
    """The BVH motion of a body model's states (see the module docstring).

    Parameters
    ----------
    model:
        The (fitted) body model: its offsets and lengths become the skeleton.
    states:
        ``(F, D)`` states (radians / mm), F >= 1.
    fps:
        Frame rate (Hz); ``Frame Time`` is ``1 / fps``.
    units:
        Length unit of the file: ``"mm"``, ``"cm"`` (default, the usual BVH unit)
        or ``"m"``.
    y_up:
        Write y-up axes (:data:`WORLD_TO_Y_UP`) instead of the world's z-up axes.
    order:
        Euler order of every joint's three rotation channels, in file order (one of
        :data:`EULER_ORDERS`); ``"ZXY"`` writes ``Zrotation Xrotation Yrotation``,
        meaning ``R = Rz · Rx · Ry``.
    names:
        Part -> BVH joint names, see :func:`bvh_names`.

    Returns
    -------
    Motion
        One BVH joint per part, listed depth first (the model's order for the
        shipped presets); ``values (F, C)``: per joint, position channels where
        needed (the root), then the three rotations in degrees.
    """
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != model.D or states.shape[0] == 0:
        raise InputError(f"states must have shape (F, {model.D}) with F >= 1, got {states.shape}",
                         field="states")
    if not np.all(np.isfinite(states)):
        raise InputError("states must be finite", field="states")
    if order not in EULER_ORDERS:
        raise InputError(f"unknown Euler order {order!r}; use one of {', '.join(EULER_ORDERS)}",
                         field="order")
    fps = _check_fps(fps)
    unit = _units_mm(units)
    W = axes_matrix(y_up)

    has_pos = _has_position(model)
    L, p = local_motion(model, states)                                 # (F, K, 3, 3), (F, K, 3)
    L = W @ L @ W.T                                                    # same rotations, file axes
    angles = _euler_degrees(L, order)                                  # (F, K, 3)
    # Readers disagree on whether position channels add to the OFFSET or replace it
    # (bvhio, Blender: replace). A joint with position channels gets OFFSET 0 and
    # the whole local translation in its channels, which reads the same either way.
    offsets = np.where(has_pos[:, None], 0.0, model.offsets)           # (K, 3)
    p = _to_file(p + model.offsets - offsets, unit, y_up)              # (F, K, 3)
    ends = _end_site_parts(model)
    rotations = tuple(f"{axis}rotation" for axis in order)
    dfs = _depth_first(model)                                          # BVH joint b = part dfs[b]
    rank = np.argsort(dfs)                                             # part k = BVH joint rank[k]
    channels, blocks = [], []
    for k in dfs:
        chans = rotations
        if has_pos[k]:
            chans = ("Xposition", "Yposition", "Zposition") + rotations
            blocks.append(p[:, k])
        channels.append(chans)
        blocks.append(angles[:, k])
    parents = model.parents[dfs]
    joint_names = bvh_names(model, names)
    skeleton = BvhSkeleton(
        names=[joint_names[k] for k in dfs],
        parents=np.where(parents < 0, -1, rank[np.maximum(parents, 0)]),
        offsets=_to_file(offsets[dfs], unit, y_up),
        channels=channels,
        end_sites=np.where(ends[dfs, None], _to_file(model.segments[dfs], unit, y_up), np.nan),
    )
    return Motion(skeleton=skeleton, frame_time=1.0 / fps, values=np.concatenate(blocks, axis=1))


def write_model_bvh(
    path: str | Path,
    model: BodyModel,
    states: np.ndarray,
    fps: float,
    units: Units = "cm",
    y_up: bool = False,
    order: str = "ZXY",
    names: Mapping[str, str] | None = None,
    precision: int = 6,
) -> Motion:
    """Write a body model's states as a BVH file; see :func:`model_motion`.

    Parameters
    ----------
    path:
        The file to write.
    model, states, fps, units, y_up, order, names:
        As in :func:`model_motion`; ``states`` is ``(F, D)``.
    precision:
        Decimals printed for lengths (file units) and angles (degrees).

    Returns
    -------
    Motion
        What was written.
    """
    motion = model_motion(model, states, fps, units=units, y_up=y_up, order=order, names=names)
    write_bvh(path, motion, precision=precision)
    return motion


def bvh_joints(
    motion: Motion,
    model: BodyModel,
    units: Units = "cm",
    y_up: bool = False,
) -> np.ndarray:
    """The 15 evaluation joints of a BVH motion written by :func:`model_motion`.

    Parameters
    ----------
    motion:
        ``values (F, C)``, e.g. :func:`markerless.io.bvh.read_bvh` of an exported file;
        its joints are matched to the model's parts by their place in the hierarchy.
    model:
        The body model it was exported from (for :func:`joint_sites`).
    units, y_up:
        As it was exported.

    Returns
    -------
    np.ndarray
        ``(F, J, 3)`` joints in mm, world axes.
    """
    if len(motion.skeleton.names) != model.K:
        raise InputError(f"the BVH skeleton has {len(motion.skeleton.names)} joints, the model "
                         f"{model.K} parts", field="skeleton")
    pos, end = global_positions(motion)                                # (F, K, 3) each
    rank = np.argsort(_depth_first(model))                             # part -> BVH joint
    parts, at_end = joint_sites(model)
    parts = rank[parts]
    picked = np.where(at_end[None, :, None], end[:, parts], pos[:, parts])
    return _to_world(picked, _units_mm(units), y_up)


# --------------------------------------------------------------------------- TRC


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
        Y-up axes (:data:`WORLD_TO_Y_UP`, default: OpenSim is y-up) or the world's z-up.
    frames:
        ``(F,)`` 0-based frame numbers; default ``0..F-1``.
    filename:
        Written on the first line, as OpenSim does.
    precision:
        Decimals in file units; default 5 for mm, 6 for cm, 8 for m (10 nm).
    """
    joints = _check_joints(joints, names)
    fps = _check_fps(fps)
    unit = _units_mm(units)
    frames = _check_frames(frames, joints.shape[0])
    bad = [n for n in names if not n or "\t" in n or "\n" in n or n != n.strip()]
    if bad:
        raise InputError(f"marker names must be non-empty and hold no tabs or outer spaces: {bad}",
                         field="names")
    if precision is None:
        precision = {"mm": 5, "cm": 6, "m": 8}[units]
    n_frames, n_points = joints.shape[:2]
    coords = np.char.mod(f"%.{precision}f", _to_file(joints, unit, y_up).reshape(n_frames, -1))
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
        Whether the file's axes are y-up (:data:`WORLD_TO_Y_UP`, undone here) or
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
    if units.lower() not in _UNIT_ALIASES:
        raise fail(3, f"unknown Units {units!r}; expected mm, cm or m", field="Units")
    unit = UNIT_MM[_UNIT_ALIASES[units.lower()]]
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
        points=_to_world(points, unit, y_up),
        rate=rate,
        units=units,
    )


# --------------------------------------------------------------------------- C3D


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
    """

    names: tuple[str, ...]
    first_frame: int
    rate: float
    points: np.ndarray


def write_c3d(
    path: str | Path,
    joints: np.ndarray,
    fps: float,
    names: Sequence[str] = JOINT_NAMES,
    first_frame: int = 0,
    y_up: bool = False,
) -> None:
    """Write points as a C3D file: float storage, mm, no analog channels.

    Each point has residual 0 (a computed point) or -1 (invalid, where NaN).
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
        Write y-up axes (:data:`WORLD_TO_Y_UP`); default keeps the world's z-up,
        the usual lab convention.
    """
    c3d = _c3d()
    joints = _check_joints(joints, names)
    fps = _check_fps(fps)
    if int(first_frame) != first_frame or first_frame < 0:
        raise InputError(f"first_frame must be a non-negative integer, got {first_frame!r}",
                         field="first_frame")
    xyz = _to_file(joints, 1.0, y_up)                                  # (F, P, 3) mm
    missing = np.isnan(xyz).any(axis=2)                                # (F, P)
    data = np.zeros(xyz.shape[:2] + (5,), dtype=np.float32)            # x y z residual cameras
    data[..., :3] = np.where(missing[..., None], 0.0, xyz)
    data[..., 3] = np.where(missing, -1.0, 0.0)
    writer = c3d.Writer(point_rate=fps, analog_rate=0.0, point_scale=-1.0, point_units="mm")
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
    if units.lower() not in _UNIT_ALIASES:
        raise InputError(f"unknown POINT:UNITS {units!r}", path=path, field="POINT:UNITS")
    data = np.array(frames, dtype=np.float64).reshape(len(frames), len(names), 5)
    xyz = np.where((data[..., 3] < 0)[..., None], np.nan, data[..., :3])
    return C3dData(names=names, first_frame=first, rate=rate,
                   points=_to_world(xyz, UNIT_MM[_UNIT_ALIASES[units.lower()]], y_up))


# --------------------------------------------------------------------------- runs


def run_fps(run: TrackedRun, out_dir: str | Path, fps: float | None = None,
            default: float | None = DEFAULT_FPS) -> tuple[float, str]:
    """The frame rate of a run and where it came from.

    ``fps`` wins when given; otherwise the rate stored in ``track.npz`` (runs
    written since it was stored); otherwise the ``fps`` of the sequence named in
    ``run.toml`` (opened with :func:`markerless.io.sequence.open_sequence`, the
    path taken as written or relative to the run folder); otherwise
    ``default`` (:data:`DEFAULT_FPS`), with a warning, or with ``default=None``
    an :class:`InputError` (for a result that the rate changes, as smoothing).

    Returns
    -------
    fps:
        Hz.
    source:
        ``"argument"``, ``"track.npz"``, ``"sequence <path>"`` or ``"default"``.
    """
    from markerless.io.sequence import open_sequence

    if fps is not None:
        return _check_fps(fps), "argument"
    if "fps" in run.arrays:
        return _check_fps(float(run.arrays["fps"])), "track.npz"
    why = "run.toml names no sequence"
    if run.sequence_path is not None:
        candidates = [run.sequence_path]
        if not run.sequence_path.is_absolute():
            candidates.append(Path(out_dir) / run.sequence_path)
        folder = next((c for c in candidates if c.is_dir()), None)
        if folder is None:
            why = f"the sequence {run.sequence_path} is not found"
        else:
            try:
                return float(open_sequence(folder).fps), f"sequence {folder}"
            except InputError as exc:
                why = f"the sequence cannot be opened ({exc})"
    if default is None:
        raise InputError(f"the frame rate is unknown: {why}; pass it (--fps)", path=Path(out_dir) / "run.toml")
    warnings.warn(f"{Path(out_dir)}: {why}; assuming {default:g} fps (pass fps= to set it)", stacklevel=2)
    return default, "default"


@dataclass
class ExportResult:
    """What :func:`export_run` wrote.

    Attributes
    ----------
    written:
        Format (``"bvh"``, ``"trc"``, ``"c3d"``) -> the file written.
    fps:
        The frame rate used (Hz).
    fps_source:
        Where it came from (see :func:`run_fps`).
    n_frames:
        F, the frames exported.
    """

    written: dict[str, Path]
    fps: float
    fps_source: str
    n_frames: int


def export_run(
    out_dir: str | Path,
    bvh: str | Path | None = None,
    trc: str | Path | None = None,
    c3d: str | Path | None = None,
    units: Units = "cm",
    y_up: bool = False,
    fps: float | None = None,
    trc_units: Units = "mm",
    trc_y_up: bool = True,
    order: str = "ZXY",
) -> ExportResult:
    """Export a tracking run folder to BVH, TRC and/or C3D files.

    Parameters
    ----------
    out_dir:
        The run folder (``track.npz``, ``run.toml``).
    bvh, trc, c3d:
        Files to write; ``None`` skips a format. Parent folders are created.
    units, y_up:
        BVH length unit (``"cm"`` default, ``"m"``, ``"mm"``) and axes (z-up default;
        ``y_up=True`` for Blender's default import settings).
    fps:
        Frame rate (Hz); default: the run's sequence (see :func:`run_fps`).
    trc_units, trc_y_up:
        TRC unit (``"mm"`` default) and axes (y-up default, as OpenSim expects).
    order:
        Euler order of the BVH rotation channels.

    Returns
    -------
    ExportResult
        The files written and the frame rate used. C3D files are always mm, z-up.

    Raises
    ------
    InputError
        For a missing or inconsistent run folder or bad options.
    """
    if bvh is None and trc is None and c3d is None:
        raise InputError("nothing to export: give at least one of bvh, trc, c3d")
    for value, field in ((units, "units"), (trc_units, "trc_units")):
        _units_mm(value, field)
    run = load_run(out_dir)
    rate, source = run_fps(run, out_dir, fps)
    written: dict[str, Path] = {}
    for kind, target in (("bvh", bvh), ("trc", trc), ("c3d", c3d)):
        if target is None:
            continue
        target = Path(target)
        target.parent.mkdir(parents=True, exist_ok=True)
        if kind == "bvh":
            write_model_bvh(target, run.model, run.states, rate, units=units, y_up=y_up,
                            order=order)
        elif kind == "trc":
            write_trc(target, run.joints3d, rate, units=trc_units, y_up=trc_y_up,
                      frames=run.frames)
        else:
            write_c3d(target, run.joints3d, rate, first_frame=int(run.frames[0]))
        written[kind] = target
    return ExportResult(written=written, fps=rate, fps_source=source, n_frames=len(run.frames))
