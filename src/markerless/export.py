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
- **TRC** (:func:`markerless.io.trc.write_trc`): the 15 joints as virtual markers,
  the tab-separated text that OpenSim reads for inverse kinematics.
- **C3D** (:func:`markerless.io.c3d.write_c3d`): the 15 joints as 3D points in the
  binary standard of biomechanics labs (Vicon Nexus, Qualisys, Mokka, OpenSim,
  ezc3d), through the ``c3d`` package (py-c3d).

This module is the export stage: the body model's motion as a BVH skeleton and
rotations, and :func:`export_run`, which reads a run folder and writes any of the
three; the TRC and C3D formats themselves are in :mod:`markerless.io`.

Axes and units
--------------
The world is millimetres, right-handed, z up (docs/conventions.md). Animation and
biomechanics tools often want y up: with ``y_up=True`` every coordinate is
expressed in the axes :data:`markerless.io.units.WORLD_TO_Y_UP`, ``(x, y, z) -> (x, z, -y)``: x stays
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
- Blender manual, "Import-Export: BioVision Motion Capture (BVH)".
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from markerless.body import BodyModel, part_poses
from markerless.errors import InputError
from markerless.io.bvh import BvhSkeleton, Motion, global_positions, write_bvh
from markerless.io.c3d import write_c3d
from markerless.io.run import TrackedRun, load_run
from markerless.io.trc import write_trc
from markerless.io.units import Units, axes_matrix, check_fps, to_file, to_world, units_mm

__all__ = [
    "EULER_ORDERS",
    "DEFAULT_BVH_NAMES",
    "DEFAULT_FPS",
    "bvh_names",
    "joint_sites",
    "local_motion",
    "model_motion",
    "write_model_bvh",
    "bvh_joints",
    "run_fps",
    "export_run",
    "ExportResult",
]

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
        Write y-up axes (:data:`markerless.io.units.WORLD_TO_Y_UP`) instead of the world's z-up axes.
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
    fps = check_fps(fps)
    unit = units_mm(units)
    W = axes_matrix(y_up)

    has_pos = _has_position(model)
    L, p = local_motion(model, states)                                 # (F, K, 3, 3), (F, K, 3)
    L = W @ L @ W.T                                                    # same rotations, file axes
    angles = _euler_degrees(L, order)                                  # (F, K, 3)
    # Readers disagree on whether position channels add to the OFFSET or replace it
    # (bvhio, Blender: replace). A joint with position channels gets OFFSET 0 and
    # the whole local translation in its channels, which reads the same either way.
    offsets = np.where(has_pos[:, None], 0.0, model.offsets)           # (K, 3)
    p = to_file(p + model.offsets - offsets, unit, y_up)              # (F, K, 3)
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
        offsets=to_file(offsets[dfs], unit, y_up),
        channels=channels,
        end_sites=np.where(ends[dfs, None], to_file(model.segments[dfs], unit, y_up), np.nan),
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
    return to_world(picked, units_mm(units), y_up)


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
        return check_fps(fps), "argument"
    if "fps" in run.arrays:
        return check_fps(float(run.arrays["fps"])), "track.npz"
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
        For a missing, empty or inconsistent run folder or bad options.
    """
    if bvh is None and trc is None and c3d is None:
        raise InputError("nothing to export: give at least one of bvh, trc, c3d")
    for value, field in ((units, "units"), (trc_units, "trc_units")):
        units_mm(value, field)
    run = load_run(out_dir)
    if run.n_frames == 0:
        raise InputError("the run holds no frame, so there is nothing to export (the tracker stopped before its "
                         "first frame: see the warnings of `markerless track`)", path=run.root / "track.npz",
                         field="frames")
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
            write_c3d(target, run.joints3d, rate, first_frame=int(run.frames[0]), residuals=run.joint_spread)
        written[kind] = target
    return ExportResult(written=written, fps=rate, fps_source=source, n_frames=len(run.frames))
