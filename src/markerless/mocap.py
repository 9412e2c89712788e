"""Real motion in: from a BVH file to the 15 evaluation joints, in mm, z up.

The project measures trackers against real human motion: CMU motion-capture clips
converted to BVH (see ``docs/motion-data.md``). This module turns such a file into
the ``(F, 15, 3)`` joint array of DESIGN.md §3::

    >>> joints, fps = load_motion_joints(mocap_dir() / "16_27.bvh")   # doctest: +SKIP
    >>> joints.shape, fps                                           # (F, J, 3), Hz
    ((122, 15, 3), 60.0)

Three steps happen on the way:

1. **Joints.** :func:`~markerless.io.bvh.global_positions` poses the BVH skeleton;
   the 15 joints are read off named BVH joints. Two CMU export styles exist and are
   told apart by their names (:data:`JOINT_MAPS`): the cgspeed conversions
   (``LeftArm``/``LeftForeArm``/``LeftHand``, ``LeftUpLeg``/``LeftLeg``/``LeftFoot``,
   ``LeftShoulder`` = clavicle) and an older export (``LeftShoulder`` = upper arm,
   ``LeftElbow``, ``LeftWrist``, ``LeftHip``, ``LeftKnee``, ``LeftAnkle``,
   ``lowerneck``). ``head`` is the End Site of ``Head`` (top of the head).
2. **Units.** ``units="auto"`` measures the skeleton's hip height in its rest pose
   (all channels zero) and picks the unit that makes it closest to 900 mm among CMU
   units (1/0.45 inch = 56.444 mm; hip height about 15-17), metres (about 0.9),
   centimetres (about 90) and millimetres (about 900).
3. **Axes.** BVH files are y-up; the world is z-up. The proper rotation
   ``(x, y, z) -> (x, -z, y)`` (+90° about x) maps one to the other, so a BVH
   character facing +z faces -y in the world, with its left (+x) unchanged.

:func:`load_motion_joints` also drops the reference pose that some converters write
as frame 0 (integer angles, mostly zero) and resamples 120 Hz clips to the
tracker's frame rate.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import numpy as np

from markerless.errors import InputError
from markerless.io.bvh import ROTATION_CHANNELS, Motion, global_positions, read_bvh
from markerless.joints import JOINT_NAMES

__all__ = [
    "JOINT_MAPS",
    "UNIT_MM",
    "BVH_TO_WORLD",
    "motion_joints",
    "detect_style",
    "detect_units",
    "rest_hip_height",
    "has_reference_frame",
    "resample",
    "load_motion_joints",
    "mocap_dir",
]

UNIT_MM: dict[str, float] = {
    "mm": 1.0,
    "cm": 10.0,
    "m": 1000.0,
    "inch": 25.4,
    "cmu": 25.4 / 0.45,  # 56.444 mm: the CMU ASF/AMC length unit
}
"""Millimetres per file unit, by unit name."""

_AUTO_UNITS = ("cmu", "m", "cm", "mm")
_TYPICAL_HIP_MM = 900.0

BVH_TO_WORLD: np.ndarray = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""``(3, 3)`` proper rotation taking y-up BVH axes to the z-up world: (x, y, z) -> (x, -z, y)."""

_HEAD_END = "<End Site of Head>"

JOINT_MAPS: dict[str, dict[str, str]] = {
    "cgspeed": {
        "pelvis": "Hips", "neck": "Neck", "head": _HEAD_END,
        "l_shoulder": "LeftArm", "l_elbow": "LeftForeArm", "l_wrist": "LeftHand",
        "r_shoulder": "RightArm", "r_elbow": "RightForeArm", "r_wrist": "RightHand",
        "l_hip": "LeftUpLeg", "l_knee": "LeftLeg", "l_ankle": "LeftFoot",
        "r_hip": "RightUpLeg", "r_knee": "RightLeg", "r_ankle": "RightFoot",
    },
    "older": {
        "pelvis": "Hips", "neck": "lowerneck", "head": _HEAD_END,
        "l_shoulder": "LeftShoulder", "l_elbow": "LeftElbow", "l_wrist": "LeftWrist",
        "r_shoulder": "RightShoulder", "r_elbow": "RightElbow", "r_wrist": "RightWrist",
        "l_hip": "LeftHip", "l_knee": "LeftKnee", "l_ankle": "LeftAnkle",
        "r_hip": "RightHip", "r_knee": "RightKnee", "r_ankle": "RightAnkle",
    },
}
"""Evaluation joint -> BVH joint, per export style (DESIGN.md §3)."""


def _required(style: str) -> list[str]:
    return ["Head" if b == _HEAD_END else b for b in JOINT_MAPS[style].values()]


def detect_style(motion: Motion, path: str | Path | None = None) -> str:
    """The export style of ``motion``'s joint names: ``"cgspeed"`` or ``"older"``.

    Raises
    ------
    InputError
        If neither style's joints are all present; names the missing joints of the
        closer style.
    """
    names = set(motion.skeleton.names)
    missing = {s: [b for b in _required(s) if b not in names] for s in JOINT_MAPS}
    for style in ("cgspeed", "older"):
        if not missing[style]:
            return style
    style = min(missing, key=lambda s: len(missing[s]))
    raise InputError(
        f"BVH skeleton lacks joint(s) {', '.join(missing[style])} needed for the 15 "
        f"evaluation joints ({style} naming, see docs/motion-data.md)",
        path=path, field=missing[style][0])


def rest_hip_height(motion: Motion) -> float:
    """Hip height of the skeleton's rest pose, in file units.

    The rest pose has every channel at zero (the BVH ``OFFSET`` pose). The hip
    height is the root's height above the lowest joint or End Site along the
    file's y (up) axis; if that is not positive (a skeleton not standing y-up),
    the largest distance of any point from the root is used instead.
    """
    sk = motion.skeleton
    rest = Motion(sk, motion.frame_time, np.zeros((1, sk.n_channels)))
    pos, end = global_positions(rest)
    pts = np.concatenate([pos[0], end[0]])
    pts = pts[~np.isnan(pts[:, 0])] - pos[0, 0]
    height = -pts[:, 1].min()
    if height <= 1e-9 * max(np.abs(pts).max(), 1e-300):
        height = float(np.linalg.norm(pts, axis=1).max())
    return float(height)


def detect_units(motion: Motion, path: str | Path | None = None) -> str:
    """Guess the length unit of ``motion`` from its rest-pose hip height.

    Picks, among ``"cmu"``, ``"m"``, ``"cm"`` and ``"mm"``, the unit that puts the
    hip height closest to 900 mm (in log ratio).

    Raises
    ------
    InputError
        If even the best guess is off by more than a factor of 2 (pass ``units``).
    """
    h = rest_hip_height(motion)
    if not h > 0:
        raise InputError("cannot tell the units of a skeleton of zero size; pass units=",
                         path=path)
    ratios = {u: abs(np.log(h * UNIT_MM[u] / _TYPICAL_HIP_MM)) for u in _AUTO_UNITS}
    best = min(ratios, key=ratios.get)
    if ratios[best] > np.log(2.0):
        raise InputError(
            f"cannot tell the units: the rest-pose hip height is {h:.4g} file units, "
            f"implausible in any of {', '.join(_AUTO_UNITS)}; pass units= explicitly",
            path=path)
    return best


def motion_joints(
    motion: Motion,
    units: Literal["auto", "cmu", "m", "cm", "mm", "inch"] = "auto",
    path: str | Path | None = None,
) -> np.ndarray:
    """The 15 evaluation joints of every frame, in mm, z-up world axes.

    Parameters
    ----------
    motion:
        A BVH motion in either CMU naming style (``values (F, C)``).
    units:
        The file's length unit, or ``"auto"`` (see :func:`detect_units`).
    path:
        The file ``motion`` came from, named in error messages.

    Returns
    -------
    np.ndarray
        ``(F, 15, 3)`` joints in :data:`markerless.joints.JOINT_NAMES` order.

    Raises
    ------
    InputError
        If a required BVH joint (or the End Site of ``Head``) is missing, or the
        units cannot be told.
    """
    style = detect_style(motion, path)
    sk = motion.skeleton
    if units == "auto":
        units = detect_units(motion, path)
    if units not in UNIT_MM:
        raise InputError(f"unknown units {units!r}; use one of auto, {', '.join(UNIT_MM)}",
                         path=path, field="units")
    head = sk.index("Head")
    if np.any(np.isnan(sk.end_sites[head])):
        raise InputError("BVH joint Head has no End Site (the top of the head)",
                         path=path, field="Head")
    pos, end = global_positions(motion)                                  # (F, B, 3) each
    mapping = JOINT_MAPS[style]
    picked = np.stack(
        [end[:, head] if mapping[j] == _HEAD_END else pos[:, sk.index(mapping[j])]
         for j in JOINT_NAMES], axis=1)                                  # (F, 15, 3)
    return (picked * UNIT_MM[units]) @ BVH_TO_WORLD.T


def has_reference_frame(motion: Motion) -> bool:
    """Whether frame 0 is a converter's reference pose rather than captured motion.

    The una-dinosauria CMU conversions start with a frame whose rotation channels
    are all whole numbers of degrees, mostly zero; captured frames (printed with
    4 decimals) essentially never are. Frame 0 counts as a reference pose when all
    its rotation values are integers, at least half of them are zero, and frame 1
    is not like that too (a clip that is static at integer angles keeps its frames).
    """
    if motion.n_frames < 2:
        return False
    sk = motion.skeleton
    cols = [int(s) + k for s, chans in zip(sk.channel_starts, sk.channels)
            for k, c in enumerate(chans) if c in ROTATION_CHANNELS]
    if not cols:
        return False
    first, second = motion.values[0, cols], motion.values[1, cols]
    integral = bool(np.all(first == np.round(first)))
    mostly_zero = float(np.mean(first == 0.0)) >= 0.5
    second_integral = bool(np.all(second == np.round(second)))
    return integral and mostly_zero and not second_integral


def resample(joints: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Resample a joint trajectory in time by linear interpolation.

    Output frame k is at time ``k / fps_out`` (frame 0 kept), for every time that
    lies within the input's span ``(F - 1) / fps_in``.

    Parameters
    ----------
    joints:
        ``(F, J, 3)`` (any ``(F, ...)`` array works).
    fps_in, fps_out:
        Input and output frame rates (Hz, positive).

    Returns
    -------
    np.ndarray
        ``(F', J, 3)`` with ``F' = floor((F - 1) * fps_out / fps_in) + 1``.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if not (fps_in > 0 and fps_out > 0):
        raise ValueError(f"frame rates must be positive, got {fps_in} and {fps_out}")
    n_in = joints.shape[0]
    if n_in <= 1 or fps_in == fps_out:
        return joints.copy()
    ratio = fps_in / fps_out
    n_out = int(np.floor((n_in - 1) / ratio + 1e-9)) + 1
    u = np.arange(n_out) * ratio                     # (F',) position in input frames
    i0 = np.minimum(np.floor(u + 1e-9).astype(np.int64), n_in - 2)
    w = np.clip(u - i0, 0.0, 1.0).reshape((-1,) + (1,) * (joints.ndim - 1))
    return (1.0 - w) * joints[i0] + w * joints[i0 + 1]


def load_motion_joints(
    path: str | Path,
    fps: float | None = 60.0,
    skip_reference_frame: bool | Literal["auto"] = "auto",
    units: Literal["auto", "cmu", "m", "cm", "mm", "inch"] = "auto",
) -> tuple[np.ndarray, float]:
    """Read a BVH file and return its 15 joints at ``fps``.

    Parameters
    ----------
    path:
        The BVH file.
    fps:
        Output frame rate (Hz); ``None`` keeps the file's rate.
    skip_reference_frame:
        Drop frame 0: ``"auto"`` when :func:`has_reference_frame` says so, or
        ``True``/``False``.
    units:
        As in :func:`motion_joints`.

    Returns
    -------
    joints:
        ``(F, 15, 3)`` in mm, z-up world, :data:`~markerless.joints.JOINT_NAMES` order.
    fps:
        Their frame rate (Hz).
    """
    motion = read_bvh(path)
    joints = motion_joints(motion, units=units, path=path)
    skip = has_reference_frame(motion) if skip_reference_frame == "auto" else skip_reference_frame
    if skip:
        joints = joints[1:]
    if joints.shape[0] == 0:
        raise InputError("the BVH file has no frames of motion", path=path)
    if fps is None:
        return joints, motion.fps
    return resample(joints, motion.fps, fps), float(fps)


def mocap_dir() -> Path | None:
    """The folder of CMU BVH clips that ``$MARKERLESS_MOCAP_DIR`` names, or ``None`` when it is not set.

    The package never guesses where clips are kept: the user names the folder
    (the variable, or the clips' paths on the command line), and so do the
    tests and benchmarks, which know the developer layout (docs/motion-data.md).

    Raises
    ------
    InputError
        If ``MARKERLESS_MOCAP_DIR`` is set but is not a folder.
    """
    env = os.environ.get("MARKERLESS_MOCAP_DIR")
    if not env:
        return None
    folder = Path(env).expanduser()
    if not folder.is_dir():
        raise InputError("is not a folder", path=folder, field="MARKERLESS_MOCAP_DIR")
    return folder
