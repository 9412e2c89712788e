"""PARSEC *bodytrack* data: its folder layout, body model and initial pose.

The PARSEC benchmark suite's *bodytrack* (Bienia et al. 2008; the tracker by
S. Ettinger and J.-Y. Bouguet, Intel) reads a sequence folder laid out as::

    sequenceB_261/
      CALIB/Camera1.cal ... Camera4.cal   one camera each: Bouguet's 25 numbers (markerless.io.humaneva)
      CAM1/image0000.bmp ...              the grey images of camera k, frames 0, 1, ... (4 digits)
      FG1/image0000.bmp ...               its foreground maps: any non-zero pixel is the person
      BodyShapeParameters.txt             10 × 4 limb radii, then 18 lengths
      InitialPose.txt                     the 31 pose values at frame 0
      PoseParameters.txt                  31 standard deviations, minima, maxima (not used here)

(``TrackingModel::Initialize`` and ``GetObservation`` in
``pkgs/apps/bodytrack/src/TrackingBenchmark/TrackingModel.cpp``).
:func:`markerless.io.humaneva.import_humaneva` recognises the layout by its
``CALIB/`` folder, names camera k ``C<k>``, and converts the initial pose into
``init_joints.csv`` with :func:`bodytrack_joints`.

The body model
--------------
bodytrack's body is ten truncated cones on a kinematic tree
(``BodyGeometry::ComputeGeometry``). A pose is 31 numbers: the torso's Euler
angles (0-2) and position (3-5), then the angles of the left hip (6-8), left
knee (9), right hip (10-12), right knee (13), left clavicle (14-15), left
shoulder (16-18), left elbow (19), right clavicle (20-21), right shoulder
(22-24), right elbow (25), thorax (26-27) and head (28-30), in radians. Every
rotation is ``E(θ, φ, τ) = Rz(τ) Rx(θ) Ry(φ)`` (``DMatrix``'s ``ZXY`` order).
Writing ``T · U`` for composing rigid transforms and ``pre(T, v)`` for moving
T's origin by v in T's own axes (``PreTranslate``), the joints are the
origins of::

    pelvis    P  = (E(a0, a1, a2), (a3, a4, a5))
    l_hip     LH = pre(P · Ry180, (0, L1, 0))            r_hip  pre(P · Ry180, (0, -L5, 0))
    l_knee    LK = pre(LH · E(a6, a7, a8)⁻¹, (0, 0, L2)) (right: a10-a12, L6)
    l_ankle   pre(LK · E(0, a9, 0)⁻¹, (0, 0, L3))         (right: a13, L7)
    neck      N  = pre(P · Rx180 · E(0, a26, a27)⁻¹, (0, 0, -L0))
    l_shoulder S = pre(N · Rx90 · E(a14, a15, 0)⁻¹, (0, 0, -L9))   (right: N · Rx270, a20-a21, L13)
    l_elbow   EL = pre(S · r · E(a16, a17, a18)⁻¹, (0, 0, -L10))   r = Rx90 · Rz180 · Ry90 (right: a22-a24, L14)
    l_wrist   pre(EL · E(0, a19, 0)⁻¹, (0, 0, -L11))      (right: a25, L15)
    head      pre(N · Rx180 · E(a28, a29, a30)⁻¹, (0, 0, L17))

``neck`` is where the clavicles and the head hang from (the thorax frame's
origin), ``head`` the tip of the head cone; lengths L4, L8, L12 and L16 are
not used by the model. Left and right are bodytrack's. Units are those of the
calibration (mm for its sequences). :func:`bodytrack_joints` is checked
against a transcription of ``ComputeGeometry`` compiled from bodytrack's
source (``tests/test_bodytrack.py`` holds its output for one pose).

References
----------
- C. Bienia, S. Kumar, J. P. Singh and K. Li, "The PARSEC benchmark suite:
  characterization and architectural implications", *PACT* 2008.
- bodytrack's ``BodyGeometry.cpp``, ``BodyPose.cpp``, ``DMatrix.h``,
  ``TrackingModel.cpp`` (PARSEC 2.1/3.0, ``pkgs/apps/bodytrack/src``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from markerless.errors import InputError
from markerless.joints import JOINT_INDEX, JOINT_NAMES

__all__ = [
    "N_ANGLES",
    "N_LENGTHS",
    "N_PARTS",
    "BodyShape",
    "bodytrack_joints",
    "read_body_shape",
    "read_pose",
]

N_ANGLES = 31
"""Numbers of a bodytrack pose (``BodyPose.h``)."""
N_PARTS = 10
"""Body parts, each with 4 shape numbers (``BodyGeometry.h``)."""
N_LENGTHS = 18
"""Lengths of ``BodyShapeParameters.txt`` after the 10 × 4 limb numbers."""

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


@dataclass(frozen=True)
class BodyShape:
    """``BodyShapeParameters.txt``: limbs (10, 4) — per part two radii and two cross-section scales — and lengths (18,)."""

    limbs: np.ndarray
    lengths: np.ndarray


def _read_numbers(path: Path, n: int, what: str) -> np.ndarray:
    """The first n whitespace-separated numbers of a text file (as bodytrack's ``ifstream >>`` reads them)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read the {what}: {exc.strerror or exc}", path=path) from None
    except UnicodeDecodeError:
        raise InputError(f"the {what} is not a text file", path=path) from None
    tokens = text.split()
    if len(tokens) < n:
        raise InputError(f"the {what} needs {n} numbers, found {len(tokens)}", path=path)
    values = np.empty(n)
    for i, tok in enumerate(tokens[:n]):
        if not _NUMBER.fullmatch(tok):
            raise InputError(f"number {i + 1} of the {what}, {tok!r}, is not a finite number", path=path)
        values[i] = float(tok)
    if not np.isfinite(values).all():
        raise InputError(f"the {what} has a number out of range", path=path)
    return values


def read_body_shape(path: str | Path) -> BodyShape:
    """Read ``BodyShapeParameters.txt``: 40 limb numbers (10 parts × 4), then 18 lengths."""
    path = Path(path)
    v = _read_numbers(path, 4 * N_PARTS + N_LENGTHS, "body shape (BodyShapeParameters.txt)")
    lengths = v[4 * N_PARTS:]
    if (lengths < 0).any():
        raise InputError(f"length {int(np.argmax(lengths < 0))} is negative, {lengths.min():g}", path=path)
    return BodyShape(v[:4 * N_PARTS].reshape(N_PARTS, 4), lengths)


def read_pose(path: str | Path) -> np.ndarray:
    """Read a bodytrack pose (``InitialPose.txt``): its first 31 numbers, radians and calibration units."""
    return _read_numbers(Path(path), N_ANGLES, "pose (InitialPose.txt)")


# --------------------------------------------------------------------------- the kinematic tree


def _axis(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) about x, y or z (0, 1, 2) by angle (N,) radians (``AxisRotation``)."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]  # the plane rotated: y-z, z-x, x-y
    R[..., axis, axis] = 1.0
    R[..., i, i] = R[..., j, j] = c
    R[..., i, j], R[..., j, i] = -s, s
    return R


def _euler(theta: np.ndarray, phi: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``E(θ, φ, τ) = Rz(τ) Rx(θ) Ry(φ)`` (N, 3, 3): ``DMatrix(θ, φ, τ, ZXY)``."""
    return _axis(2, tau) @ _axis(0, theta) @ _axis(1, phi)


def _fixed(rows: list[list[float]]) -> np.ndarray:
    return np.array(rows, float)


_RX90 = _fixed([[1, 0, 0], [0, 0, 1], [0, -1, 0]])  # bodytrack's XRot90 ... as its 12-number tables give them
_RX180 = _fixed([[1, 0, 0], [0, -1, 0], [0, 0, -1]])
_RX270 = _fixed([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
_RY90 = _fixed([[0, 0, -1], [0, 1, 0], [1, 0, 0]])
_RY180 = _fixed([[-1, 0, 0], [0, 1, 0], [0, 0, -1]])
_RZ180 = _fixed([[-1, 0, 0], [0, -1, 0], [0, 0, 1]])
_R_ARM = _RX90 @ _RZ180 @ _RY90  # r of the shoulders


def bodytrack_joints(poses: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The 15 evaluation joints of bodytrack poses (the module docstring gives the tree).

    Parameters
    ----------
    poses : (N, 31) or (31,)
        bodytrack poses: radians, positions in the calibration's units.
    lengths : (18,)
        ``BodyShape.lengths``.

    Returns
    -------
    (N, J, 3) or (J, 3)
        The joints in :data:`markerless.joints.JOINT_NAMES` order, in the
        calibration's world frame and units.
    """
    poses = np.asarray(poses, float)
    single = poses.ndim == 1
    a = np.atleast_2d(poses)
    if a.shape[-1] != N_ANGLES:
        raise ValueError(f"a bodytrack pose has {N_ANGLES} numbers, got shape {poses.shape}")
    L = np.asarray(lengths, float)
    zero = np.zeros(len(a))

    def E(i: int | None, j: int | None, k: int | None) -> np.ndarray:  # E(a_i, a_j, a_k)⁻¹ = Eᵀ, 0 for None
        pick = [zero if m is None else a[:, m] for m in (i, j, k)]
        return np.swapaxes(_euler(*pick), -1, -2)

    def pre(R: np.ndarray, t: np.ndarray, v: tuple[float, float, float]) -> np.ndarray:  # PreTranslate
        return t + R @ np.asarray(v, float)

    joints = np.empty((len(a), len(JOINT_NAMES), 3))
    J = JOINT_INDEX
    P, p = _euler(a[:, 0], a[:, 1], a[:, 2]), a[:, 3:6]  # (N, 3, 3), (N, 3): the torso
    joints[:, J["pelvis"]] = p
    for side, sign, length, hip, knee, thigh, shin in (("l", 1.0, L[1], (6, 7, 8), 9, L[2], L[3]),
                                                       ("r", -1.0, L[5], (10, 11, 12), 13, L[6], L[7])):
        R_hip = P @ _RY180
        t_hip = pre(R_hip, p, (0.0, sign * length, 0.0))
        R_thigh = R_hip @ E(*hip)
        t_knee = pre(R_thigh, t_hip, (0.0, 0.0, thigh))
        R_shin = R_thigh @ E(None, knee, None)
        joints[:, J[f"{side}_hip"]] = t_hip
        joints[:, J[f"{side}_knee"]] = t_knee
        joints[:, J[f"{side}_ankle"]] = pre(R_shin, t_knee, (0.0, 0.0, shin))
    R_neck = P @ _RX180 @ E(None, 26, 27)
    t_neck = pre(R_neck, p, (0.0, 0.0, -L[0]))
    joints[:, J["neck"]] = t_neck
    joints[:, J["head"]] = pre(R_neck @ _RX180 @ E(28, 29, 30), t_neck, (0.0, 0.0, L[17]))
    for side, R_side, clav, shoulder, elbow, lengths_arm in (("l", _RX90, (14, 15), (16, 17, 18), 19, L[9:12]),
                                                            ("r", _RX270, (20, 21), (22, 23, 24), 25, L[13:16])):
        R_clav = R_neck @ R_side @ E(*clav, None)
        t_shoulder = pre(R_clav, t_neck, (0.0, 0.0, -lengths_arm[0]))
        R_upper = R_clav @ _R_ARM @ E(*shoulder)
        t_elbow = pre(R_upper, t_shoulder, (0.0, 0.0, -lengths_arm[1]))
        R_lower = R_upper @ E(None, elbow, None)
        joints[:, J[f"{side}_shoulder"]] = t_shoulder
        joints[:, J[f"{side}_elbow"]] = t_elbow
        joints[:, J[f"{side}_wrist"]] = pre(R_lower, t_elbow, (0.0, 0.0, -lengths_arm[2]))
    return joints[0] if single else joints
