"""Pinhole cameras with lens distortion, and camera rigs.

A tracker scores a body pose by projecting points of the body model into
every view, so this module answers one question fast: *where does world point
X land in the image of camera v?*  It follows OpenCV's camera model
(DESIGN.md §2) exactly, so calibrations made with OpenCV, aniposelib or
EasyMocap can be used as they are.

The camera model
----------------
World points are in millimetres, right-handed, z up.  A camera with rotation
``R`` (world -> camera, stored as its Rodrigues vector ``rvec``) and
translation ``t`` maps a world point to camera coordinates, whose z axis is
the optical axis, x points right and y down in the image::

    x_cam = R @ X + t                              # (x, y, z), z = depth
    x' = x / z,   y' = y / z                       # normalised image plane
    r² = x'² + y'²
    radial = 1 + k1 r² + k2 r⁴ + k3 r⁶             # Brown-Conrady distortion
    x'' = x' radial + 2 p1 x'y' + p2 (r² + 2 x'²)
    y'' = y' radial + p1 (r² + 2 y'²) + 2 p2 x'y'
    (u, v) = (fx x'' + s y'' + cx,  fy y'' + cy)   # K @ (x'', y'', 1)

with ``dist = (k1, k2, p1, p2, k3)`` and ``K = [[fx, s, cx], [0, fy, cy],
[0, 0, 1]]``.  Pixel (0, 0) is the *centre* of the top-left pixel, so the
image centre of a W×H image is ((W-1)/2, (H-1)/2).  This is what
``cv2.projectPoints`` computes (which ignores the skew ``s``; calibrations
from OpenCV, aniposelib and EasyMocap all have ``s = 0``).

A first example::

    >>> rig = default_rig(4)                          # 4 cameras C1..C4
    >>> X = np.array([[0.0, 0.0, 900.0], [200.0, 0.0, 1500.0]])   # (P, 3) mm
    >>> uv = rig.project(X)                           # (V, P, 2) pixels
    >>> in_front = rig.depth(X) > 0                   # (V, P)
    >>> rig["C2"].project(X).shape                    # one camera: (P, 2)
    (2, 2)

The work is done by the pure, vectorised :func:`project_points`, which takes
any batch of points ``(..., 3)`` (e.g. ``(N, P, 3)``: P body points for each
of N particles) and stacked camera arrays, and returns ``(V, ..., 2)`` without
a Python loop over views, particles or points.  :class:`Camera` and
:class:`Rig` are thin immutable wrappers around those arrays.

Points behind a camera
----------------------
Projection is defined for every point with ``z != 0``; a point behind the
camera (``z < 0``) is projected anyway, mirrored through the principal point,
exactly as ``cv2.projectPoints`` does.  Points with ``z == 0`` give non-finite
pixels.  Also, the polynomial distortion model is only meaningful inside the
calibrated field of view: far outside it (large r) the polynomial can fold
points back into the image.  Callers that must not be fooled mask with
``depth(X) > 0`` and, where distortion is strong, with their own
field-of-view test.

Calibration files
-----------------
Reading and writing them (``calibration.toml``, EasyMocap's YAML) is
:mod:`markerless.io.calibration`; the checks of a camera's values that both
use are here (:func:`check_numbers`, :func:`check_image_size`, ...).

Is the calibration plausible?
-----------------------------
A calibration can be well-formed and still wrong: translations in metres read
as millimetres (a 3.7 m rig becomes 3.7 mm), a camera matrix from another
image resolution, focal lengths in mm instead of pixels. :func:`rig_findings`
compares the rig with what a camera that sees a whole person must be, and names
the likely cause; the calibration readers raise its errors and warn of the rest::

    >>> [f.message for f in rig_findings(default_rig(4))]
    []

Synthetic rigs
--------------
:func:`look_at` builds the pose of a camera that looks from ``eye`` at
``target``; :func:`default_rig` puts n such cameras evenly on a circle around
a 4 m capture volume, like the 7 cameras of HumanEva-I that stand about
3-4 m from the centre of their volume.

References
----------
- R. Hartley and A. Zisserman, *Multiple View Geometry in Computer Vision*,
  2nd ed., Cambridge University Press, 2004, ch. 6 (the pinhole camera).
- D. C. Brown, "Decentering distortion of lenses", *Photogrammetric
  Engineering* 32(3), 1966 (the radial + tangential model).
- OpenCV, "Camera calibration and 3D reconstruction" (calib3d),
  ``cv::projectPoints``; https://docs.opencv.org/
- P. Karashchuk et al., "Anipose: a toolkit for robust markerless 3D pose
  estimation", *Cell Reports* 36(13), 2021 (aniposelib's calibration.toml).
- EasyMocap, Zhejiang University 3DV group,
  https://github.com/zju3dv/EasyMocap (``easymocap/mytools/camera_utils.py``).
- L. Sigal, A. O. Balan and M. J. Black, "HumanEva: synchronized video and
  motion capture dataset and baseline algorithm for evaluation of
  articulated human motion", *IJCV* 87, 2010.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal, Overflow as DecimalOverflow, localcontext
from functools import cached_property
from numbers import Integral, Real
from typing import Any

import cv2
import numpy as np

from markerless.errors import InputError

__all__ = [
    "Camera",
    "Rig",
    "world_to_camera",
    "camera_depth",
    "camera_to_pixels",
    "project_points",
    "look_at",
    "default_rig",
    "UNITS",
    "check_camera_name",
    "check_image_size",
    "check_intrinsics",
    "check_numbers",
    "check_units",
    "rotation_matrix",
    "rotation_vector",
    "show_numbers",
    "Finding",
    "rig_findings",
]

UNITS: dict[str, int] = {"mm": 0, "m": 3}
"""Allowed calibration units and the power of ten that turns them into mm."""

MAX_IMAGE_SIDE = 1 << 20
"""Largest image width or height accepted, pixels (OpenCV's ``CV_IO_MAX_IMAGE_WIDTH``)."""


# --------------------------------------------------------------------------
# Pure, vectorised kernels
# --------------------------------------------------------------------------


def _check_views(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or t.shape != (R.shape[0], 3):
        raise ValueError(f"expected R (V, 3, 3) and t (V, 3), got {R.shape} and {t.shape}")
    return R, t


def _points(X: np.ndarray) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim == 0 or X.shape[-1] != 3:
        raise ValueError(f"expected points of shape (..., 3), got {X.shape}")
    return X


def world_to_camera(X: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Transform world points into the coordinates of every camera.

    Parameters
    ----------
    X : (..., 3) float
        World points in mm; any batch shape, e.g. ``(N, P, 3)``.
    R : (V, 3, 3) float
        World-to-camera rotations.
    t : (V, 3) float
        Translations in mm.

    Returns
    -------
    (V, ..., 3) float64
        ``R[v] @ X + t[v]`` for every view v; the last coordinate is depth.
    """
    X = _points(X)
    R, t = _check_views(R, t)
    V = R.shape[0]
    # (P, 3) @ (V, 3, 3)^T -> (V, P, 3): one BLAS product per view, no point loop.
    Xc = np.matmul(X.reshape(-1, 3), R.transpose(0, 2, 1))
    Xc += t[:, None, :]
    return Xc.reshape((V,) + X.shape[:-1] + (3,))


def camera_depth(X: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Depth (camera z) of world points in every camera.

    Parameters
    ----------
    X : (..., 3) float
        World points in mm.
    R : (V, 3, 3) float
        World-to-camera rotations.
    t : (V, 3) float
        Translations in mm.

    Returns
    -------
    (V, ...) float64
        ``R[v, 2] @ X + t[v, 2]``; positive in front of the camera.
    """
    X = _points(X)
    R, t = _check_views(R, t)
    z = R[:, 2, :] @ X.reshape(-1, 3).T  # (V, 3) @ (3, P) -> (V, P)
    z += t[:, 2:3]
    return z.reshape((R.shape[0],) + X.shape[:-1])


def camera_to_pixels(Xc: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Project points given in each camera's own coordinates to pixels.

    The second half of :func:`project_points`, for callers that already work
    in camera coordinates (e.g. outline samples built per view).

    Parameters
    ----------
    Xc : (V, ..., 3) float
        Points in the coordinates of camera v (mm), for each of the V views.
    K : (V, 3, 3) float
        Intrinsic matrices ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``; the
        last row and ``K[:, 1, 0]`` are assumed to be (0, 0, 1) and 0.
    dist : (V, 5) float
        Distortion coefficients ``(k1, k2, p1, p2, k3)``.

    Returns
    -------
    (V, ..., 2) float64
        Pixel coordinates (u, v), origin at the centre of the top-left pixel.
        Points behind a camera (z < 0) are projected anyway, mirrored through
        the principal point, as OpenCV does; points at z = 0 give non-finite
        values.
    """
    Xc = np.asarray(Xc, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    dist = np.asarray(dist, dtype=np.float64)
    V = K.shape[0] if K.ndim == 3 else -1
    if (K.shape != (V, 3, 3) or dist.shape != (V, 5) or Xc.ndim < 2 or Xc.shape[0] != V
            or Xc.shape[-1] != 3):
        raise ValueError(f"expected Xc (V, ..., 3), K (V, 3, 3) and dist (V, 5), "
                         f"got {Xc.shape}, {K.shape} and {dist.shape}")
    batch = Xc.shape[1:-1]
    Xc = Xc.reshape(V, -1, 3)  # (V, P, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = 1.0 / Xc[..., 2]
        x = Xc[..., 0] * inv_z  # x' = x / z        (V, P)
        y = Xc[..., 1] * inv_z  # y' = y / z
        if dist.any():
            k1, k2, p1, p2, k3 = (dist[:, i, None] for i in range(5))  # each (V, 1)
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))  # 1 + k1 r² + k2 r⁴ + k3 r⁶
            two_xy = 2.0 * x * y
            xd = x * radial + p1 * two_xy + p2 * (r2 + 2.0 * x * x)  # x''
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + p2 * two_xy  # y''
        else:
            xd, yd = x, y
        uv = np.empty(Xc.shape[:-1] + (2,))
        uv[..., 0] = K[:, 0, 0, None] * xd + K[:, 0, 1, None] * yd + K[:, 0, 2, None]  # u
        uv[..., 1] = K[:, 1, 1, None] * yd + K[:, 1, 2, None]  # v
    return uv.reshape((V,) + batch + (2,))


def project_points(
    X: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
) -> np.ndarray:
    """Project world points into every view with OpenCV's distortion model.

    Equal to ``cv2.projectPoints`` (for zero skew) for every view at once,
    vectorised over views and points: :func:`world_to_camera` followed by
    :func:`camera_to_pixels`.

    Parameters
    ----------
    X : (..., 3) float
        World points in mm; any batch shape, e.g. ``(N, P, 3)``.
    R : (V, 3, 3) float
        World-to-camera rotations.
    t : (V, 3) float
        Translations in mm.
    K : (V, 3, 3) float
        Intrinsic matrices ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``; the
        last row and ``K[:, 1, 0]`` are assumed to be (0, 0, 1) and 0.
    dist : (V, 5) float
        Distortion coefficients ``(k1, k2, p1, p2, k3)``.

    Returns
    -------
    (V, ..., 2) float64
        Pixel coordinates (u, v), origin at the centre of the top-left pixel.
        Points behind a camera are projected anyway (mirrored through the
        principal point, as OpenCV does); points at depth 0 give non-finite
        values.  Mask with :func:`camera_depth` where that matters.
    """
    return camera_to_pixels(world_to_camera(X, R, t), K, dist)


def rotation_matrix(rvec: np.ndarray) -> np.ndarray:
    """(3,) Rodrigues vector -> (3, 3) rotation matrix (OpenCV's own routine)."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return R


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (3,) Rodrigues vector."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    return rvec.reshape(3)


# --------------------------------------------------------------------------
# Validation helpers (shared by the dataclasses and the file readers)
# --------------------------------------------------------------------------


def show_numbers(value: Any, limit: int = 120) -> str:
    """Short, TOML-like text of a value for error messages (no ``Decimal('...')``)."""
    def text(v: Any) -> str:
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(text(x) for x in v) + "]"
        if isinstance(v, (bool, np.bool_)):
            return "true" if v else "false"
        if isinstance(v, (Decimal, Integral)):
            try:
                return str(v)
            except ValueError:  # an integer of more than 4300 digits
                return "<too long to print>"
        if isinstance(v, Real):
            return repr(float(v))
        return repr(v)
    out = text(value)
    return out if len(out) <= limit else out[: limit - 3] + "..."


def _is_number(x: Any) -> bool:
    return isinstance(x, (Real, Decimal)) and not isinstance(x, (bool, np.bool_))


def _to_float(x: Any, exp10: int) -> float:
    """A number times 10**exp10, exact for decimals read from text.

    Beyond the float range the result is ``±inf`` (refused by the caller's
    finiteness check), never an OverflowError or ``decimal.Overflow``.
    """
    if isinstance(x, Decimal):
        with localcontext() as ctx:
            ctx.traps[DecimalOverflow] = False  # 1e999999 m in mm: Infinity, not decimal.Overflow
            return float(x.scaleb(exp10))
    if isinstance(x, Integral):
        try:
            return float(int(x) * 10**exp10)
        except OverflowError:
            return math.inf if x > 0 else -math.inf
    return float(x) * 10.0**exp10


def check_numbers(value: Any, shape: tuple[int, ...], *, exp10: int = 0, **where: Any) -> np.ndarray:
    """Validate a nested list (or array) of finite numbers of the given shape.

    ``where`` holds the ``path``, ``camera`` and ``field`` for the error.
    Returns a read-only float64 array, scaled by ``10**exp10``.
    """
    wanted = "×".join(map(str, shape))
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        # A vector may come as a row or column matrix (OpenCV's 3×1, 1×5).
        vector_like = len(shape) == 1 and value.size == shape[0] and np.squeeze(value).ndim <= 1
        if value.shape != shape and not vector_like:
            raise InputError(f"expected {wanted} numbers, got an array of shape {value.shape}",
                             **where)
        arr = value.astype(np.float64).reshape(shape)
        if exp10:
            arr = arr * 10.0**exp10
    else:
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(
                value, (Sequence, np.ndarray)):
            raise InputError(f"expected {wanted} numbers, got {show_numbers(value)}", **where)
        try:
            obj = np.array(value, dtype=object)
        except ValueError:  # nesting too irregular even for an object array
            obj = np.empty(0, dtype=object)
        if obj.shape != shape:
            raise InputError(f"expected {wanted} numbers, got {show_numbers(value)}", **where)
        bad = [x for x in obj.flat if not _is_number(x)]
        if bad:
            raise InputError(f"expected numbers, got {show_numbers(bad[0])} in {show_numbers(value)}", **where)
        huge = [x for x in obj.flat if isinstance(x, Integral) and abs(int(x)) > sys.float_info.max]
        if huge:
            raise InputError(f"number too large for a float (|x| > 1.8e308): {show_numbers(huge[0])}", **where)
        arr = np.array([_to_float(x, exp10) for x in obj.flat], dtype=np.float64).reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"numbers must be finite, got {show_numbers(arr)}", **where)
    arr.setflags(write=False)
    return arr


def check_image_size(value: Any, **where: Any) -> tuple[int, int]:
    """Validate (width, height): two positive integers."""
    if (isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, np.ndarray))
            or len(value) != 2):
        raise InputError(f"expected [width, height], got {show_numbers(value)}", **where)
    out = []
    for x in value:
        if not _is_number(x) or not (isinstance(x, Integral) or (math.isfinite(float(x)) and float(x) == int(x))):
            raise InputError(f"width and height must be integers, got {show_numbers(value)}", **where)
        if not 0 < int(x) <= MAX_IMAGE_SIDE:
            raise InputError(f"width and height must be positive and at most {MAX_IMAGE_SIDE} pixels, "
                             f"got {show_numbers(value)}", **where)
        out.append(int(x))
    return out[0], out[1]


def check_camera_name(value: Any, **where: Any) -> str:
    """Validate a camera name: it is also a folder name (DESIGN.md §4)."""
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"camera name must be a non-empty string, got {show_numbers(value)}", **where)
    if value in (".", "..") or any(c in value for c in "/\\") or any(
            ord(c) < 32 or ord(c) == 127 for c in value):
        raise InputError(f"camera name {value!r} must be usable as a folder name "
                         "(no '/', '\\' or control characters)", **where)
    return value


def check_intrinsics(K: np.ndarray, **where: Any) -> np.ndarray:
    """Check the structure of an already-numeric (3, 3) K."""
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"focal lengths fx = K[0][0] and fy = K[1][1] must be positive, "
                         f"got {show_numbers(K[0, 0])} and {show_numbers(K[1, 1])}", **where)
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise InputError("camera matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], "
                         f"got {show_numbers(K)}", **where)
    return K


def check_units(units: Any, **where: Any) -> str:
    if not isinstance(units, str) or units not in UNITS:
        raise InputError(f"units must be one of {sorted(UNITS)}, got {show_numbers(units)}", **where)
    return units


# --------------------------------------------------------------------------
# Camera and Rig
# --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera (OpenCV model, world units mm).

    Parameters
    ----------
    name : str
        Camera name; also its folder name in sequence folders.
    size : (int, int)
        Image (width, height) in pixels.
    K : (3, 3) float
        Intrinsic matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
    dist : (5,) float
        Distortion ``(k1, k2, p1, p2, k3)``.
    rvec : (3,) float
        Rodrigues vector of R (world -> camera).
    tvec : (3,) float
        Translation t in mm: ``x_cam = R @ X + t``.

    Arrays are stored as read-only float64 copies; a bad value raises
    :class:`~markerless.errors.InputError` naming the camera and field.
    """

    name: str
    size: tuple[int, int]
    K: np.ndarray = field(repr=False)
    dist: np.ndarray = field(repr=False)
    rvec: np.ndarray = field(repr=False)
    tvec: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        name = check_camera_name(self.name, field="name")
        w = {"camera": name}
        object.__setattr__(self, "size", check_image_size(self.size, field="size", **w))
        K = check_intrinsics(check_numbers(self.K, (3, 3), field="K", **w), field="K", **w)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", check_numbers(self.dist, (5,), field="dist", **w))
        object.__setattr__(self, "rvec", check_numbers(self.rvec, (3,), field="rvec", **w))
        object.__setattr__(self, "tvec", check_numbers(self.tvec, (3,), field="tvec", **w))

    @classmethod
    def from_rotation(cls, name: str, size: tuple[int, int], K: np.ndarray, dist: np.ndarray,
                      R: np.ndarray, tvec: np.ndarray) -> Camera:
        """Build a camera from a (3, 3) rotation matrix R instead of its Rodrigues vector."""
        R = check_numbers(R, (3, 3), camera=name, field="R")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
            raise InputError("R must be a rotation matrix (orthonormal, det +1)",
                             camera=name, field="R")
        return cls(name, size, K, dist, rotation_vector(R), tvec)

    @cached_property
    def R(self) -> np.ndarray:
        """(3, 3) world-to-camera rotation, from ``rvec``."""
        R = rotation_matrix(self.rvec)
        R.setflags(write=False)
        return R

    @property
    def center(self) -> np.ndarray:
        """(3,) camera position in world mm: ``-R.T @ t``."""
        return -self.R.T @ self.tvec

    @property
    def focal(self) -> tuple[float, float]:
        """Focal lengths (fx, fy) in pixels."""
        return float(self.K[0, 0]), float(self.K[1, 1])

    def to_camera(self, X: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` mm -> camera coordinates ``(..., 3)`` mm."""
        return world_to_camera(X, self.R[None], self.tvec[None])[0]

    def depth(self, X: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` -> camera z ``(...)``; positive in front."""
        return camera_depth(X, self.R[None], self.tvec[None])[0]

    def project(self, X: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` mm -> pixels ``(..., 2)``; see :func:`project_points`."""
        return project_points(X, self.R[None], self.tvec[None], self.K[None], self.dist[None])[0]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Rig:
    """An ordered, immutable set of cameras with their arrays stacked.

    Parameters
    ----------
    cameras : iterable of Camera
        At least one camera; names must be unique.  The order is the view
        order V of every ``(V, ...)`` array.

    Attributes
    ----------
    R : (V, 3, 3) float64
    t : (V, 3) float64, mm
    K : (V, 3, 3) float64
    dist : (V, 5) float64
    sizes : (V, 2) int64, (width, height)
    centers : (V, 3) float64, camera positions in world mm
    """

    cameras: tuple[Camera, ...]
    R: np.ndarray = field(init=False, repr=False)
    t: np.ndarray = field(init=False, repr=False)
    K: np.ndarray = field(init=False, repr=False)
    dist: np.ndarray = field(init=False, repr=False)
    sizes: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        cameras = tuple(self.cameras)
        if not cameras:
            raise InputError("a rig needs at least one camera")
        for cam in cameras:
            if not isinstance(cam, Camera):
                raise TypeError(f"expected Camera objects, got {type(cam).__name__}")
        seen: set[str] = set()
        for cam in cameras:
            if cam.name in seen:
                raise InputError("duplicate camera name", camera=cam.name, field="name")
            seen.add(cam.name)
        set_ = object.__setattr__
        set_(self, "cameras", cameras)
        set_(self, "R", _readonly(np.stack([c.R for c in cameras])))
        set_(self, "t", _readonly(np.stack([c.tvec for c in cameras])))
        set_(self, "K", _readonly(np.stack([c.K for c in cameras])))
        set_(self, "dist", _readonly(np.stack([c.dist for c in cameras])))
        set_(self, "sizes", _readonly(np.array([c.size for c in cameras], dtype=np.int64)))

    @property
    def names(self) -> tuple[str, ...]:
        """Camera names in view order."""
        return tuple(c.name for c in self.cameras)

    @property
    def centers(self) -> np.ndarray:
        """(V, 3) camera positions in world mm."""
        return -np.einsum("vji,vj->vi", self.R, self.t)

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        """The camera at view index ``key`` or with name ``key``."""
        if isinstance(key, str):
            for cam in self.cameras:
                if cam.name == key:
                    return cam
            raise InputError(f"no such camera; the rig has {list(self.names)}", camera=key)
        return self.cameras[key]

    def subset(self, names: Iterable[str]) -> Rig:
        """A rig of the named cameras, in the order given (e.g. ``--views C1,C3``)."""
        names = list(names)
        if len(set(names)) != len(names):
            raise InputError(f"camera names repeat in {names}", field="views")
        return Rig(tuple(self[n] for n in names))

    def to_camera(self, X: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` -> camera coordinates ``(V, ..., 3)``."""
        return world_to_camera(X, self.R, self.t)

    def depth(self, X: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` -> depth in every view ``(V, ...)``."""
        return camera_depth(X, self.R, self.t)

    def project(self, X: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` mm -> pixels ``(V, ..., 2)`` in every view."""
        return project_points(X, self.R, self.t, self.K, self.dist)


# --------------------------------------------------------------------------
# Plausibility
# --------------------------------------------------------------------------

RIG_SPAN_MM: tuple[float, float, float, float] = (30.0, 300.0, 200_000.0, 2_000_000.0)
"""Limits of a rig's span (mm): an error below the first and above the last, a warning
below the second and above the third. The span is the largest distance between two
cameras (for one camera: its distance from the world origin). A rig that sees a whole
person spans metres (the shared Pose2Sim recording: 2.9-6.7 m between cameras;
:func:`default_rig`'s 4 cameras: 4.9-7.0 m; a HumanEva-I camera stands 5.7 m from the
origin); a rig in metres read as millimetres spans a few mm, one in mm read as metres
kilometres."""

FOV_DEG: tuple[float, float, float, float] = (0.05, 3.0, 150.0, 170.0)
"""Limits of a camera's horizontal field of view, ``2 atan(W / 2 fx)`` in degrees: an
error below the first and above the last, a warning below the second and above the
third. Rectilinear lenses span about 5-120°; 170° or more is a fisheye (another
distortion model) or a focal length that is not in pixels (mm, or a normalised K)."""

CENTRE_OFFSET = 0.25
"""A principal point further than this fraction of the image's width (height) from
its centre is unusual (a warning); one outside the image is an error."""

ASPECT_TOLERANCE = 0.1
"""|fy / fx - 1| above this is unusual (a warning): pixels are square to a percent or so."""


@dataclass(frozen=True)
class Finding:
    """Something implausible about a rig (:func:`rig_findings`).

    Attributes
    ----------
    fatal:
        True where the calibration cannot be right (an error), False where it is
        only unusual (a warning).
    message:
        What is wrong and the likely cause, in plain words.
    camera:
        The camera, or None for the whole rig.
    entry:
        Which value: ``"translation"``, ``"matrix"`` or ``"size"``.
    cause:
        ``"metres"`` (translations that look like metres read as mm),
        ``"millimetres"`` (the reverse), or None; a reader adds how to say the
        units in its own format.
    """

    fatal: bool
    message: str
    camera: str | None = None
    entry: str = "translation"
    cause: str | None = None


def _rig_span(rig: Rig) -> tuple[float, str]:
    """The rig's span in mm and what it measures (see :data:`RIG_SPAN_MM`)."""
    centres = rig.centers  # (V, 3) mm
    if len(rig) == 1:
        return float(np.linalg.norm(centres[0])), f"camera {rig.names[0]!r} is {{}} from the world origin"
    gaps = np.linalg.norm(centres[:, None] - centres[None], axis=-1)  # (V, V)
    i, j = np.unravel_index(np.argmax(gaps), gaps.shape)
    return float(gaps[i, j]), f"the cameras lie within {{}} of each other ({rig.names[i]} to {rig.names[j]})"


def _length(mm: float) -> str:
    return f"{mm:.3g} mm" if mm < 1000 else f"{mm / 1000:.3g} m" if mm < 1e6 else f"{mm / 1e6:.3g} km"


def rig_findings(rig: Rig) -> list[Finding]:
    """What is implausible about a rig: its span, and each camera's principal point and focal lengths.

    Parameters
    ----------
    rig : Rig
        V cameras, translations in mm.

    Returns
    -------
    list of Finding
        Errors (``fatal``) and warnings, the rig's first, then camera by camera;
        empty for a rig like HumanEva's, the shared Pose2Sim recording's or
        :func:`default_rig`. Thresholds: :data:`RIG_SPAN_MM`, :data:`FOV_DEG`,
        :data:`CENTRE_OFFSET`, :data:`ASPECT_TOLERANCE`.
    """
    with np.errstate(all="ignore"):  # huge or tiny numbers give inf / 0 here, which the limits then judge
        return _findings(rig)


def _findings(rig: Rig) -> list[Finding]:
    found: list[Finding] = []
    span, what = _rig_span(rig)
    lo_err, lo_warn, hi_warn, hi_err = RIG_SPAN_MM
    if np.isnan(span):
        span = np.inf  # an overflow in -R.T @ t: astronomically far
    if len(rig) > 1 or span > 0:  # one camera at the origin: the world is its frame, nothing to tell
        if span < lo_warn:
            found.append(Finding(span < lo_err, what.format(_length(span)) + "; a rig that sees a whole person "
                                 "spans metres", cause="metres"))
        elif span > hi_warn:
            found.append(Finding(span > hi_err, what.format(_length(span)) + "; a rig that sees a person "
                                 "spans metres", cause="millimetres"))
    for cam in rig:
        (w, h), K = cam.size, cam.K
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        size = f"{w}x{h}"
        fov = float(np.degrees(2 * np.arctan2(w / 2, fx)))
        a, b, c, d = FOV_DEG
        if fov > d and cx <= 1 and cy <= 1:
            found.append(Finding(True, f"K = [[{fx:.4g}, 0, {cx:.4g}], [0, {fy:.4g}, {cy:.4g}], [0, 0, 1]] looks "
                                 "normalised (divided by the image size); calibration.toml wants pixels",
                                 cam.name, "matrix"))
            continue
        if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
            found.append(Finding(True, f"the principal point ({cx:.1f}, {cy:.1f}) lies outside the {size} image; was "
                                 f"the camera calibrated at another resolution (about {2 * cx + 1:.0f}x"
                                 f"{2 * cy + 1:.0f})? scale K to the images' size", cam.name, "matrix"))
            continue
        if abs(cx - (w - 1) / 2) > CENTRE_OFFSET * w or abs(cy - (h - 1) / 2) > CENTRE_OFFSET * h:
            found.append(Finding(False, f"the principal point ({cx:.1f}, {cy:.1f}) is far from the centre of the "
                                 f"{size} image (calibrated at another resolution, or the image cropped?)",
                                 cam.name, "matrix"))
        if fov > c:
            found.append(Finding(fov > d, f"fx = {fx:.4g} px gives the {w} px wide image a {fov:.0f}° field of view; "
                                 "a focal length in mm, or a fisheye? calibration.toml wants pixels",
                                 cam.name, "matrix"))
        elif fov < b:
            found.append(Finding(fov < a, f"fx = {fx:.4g} px gives the {w} px wide image a {fov:.2g}° field of view "
                                 "(a focal length in another unit, or K of a larger image?)", cam.name, "matrix"))
        if abs(fy / fx - 1) > ASPECT_TOLERANCE:
            found.append(Finding(False, f"fx = {fx:.4g} and fy = {fy:.4g} px differ by {abs(fy / fx - 1):.0%}; "
                                 "pixels are square to about a percent (swapped or mistyped?)", cam.name, "matrix"))
    return found


# --------------------------------------------------------------------------
# Synthetic rigs
# --------------------------------------------------------------------------


def look_at(eye: np.ndarray, target: np.ndarray,
            up: np.ndarray = (0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Pose of a camera at ``eye`` whose optical axis passes through ``target``.

    The camera's z axis points from eye to target, its x axis (image right)
    is ``z × up`` and its y axis (image down) is ``z × x``, so ``up`` points
    up in the image.

    Parameters
    ----------
    eye, target : (3,) float
        Camera centre and looked-at point in world mm.
    up : (3,) float
        World direction that should appear up in the image (z up by default).

    Returns
    -------
    R : (3, 3) float64
        World-to-camera rotation (rows: camera x, y, z axes in world).
    t : (3,) float64
        Translation ``-R @ eye`` in mm.
    """
    eye, target, up = (np.asarray(a, dtype=np.float64).reshape(3) for a in (eye, target, up))
    forward = target - eye
    norm = np.linalg.norm(forward)
    if norm == 0:
        raise InputError("eye and target coincide", field="target")
    z = forward / norm
    x = np.cross(z, up)
    xn = np.linalg.norm(x)
    if xn < 1e-9 * max(np.linalg.norm(up), 1e-300):
        raise InputError("the viewing direction is parallel to up", field="up")
    x /= xn
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye


def default_rig(
    n_cameras: int = 4,
    size: tuple[int, int] = (640, 480),
    radius: float = 3500.0,
    height: float = 1600.0,
    target: tuple[float, float, float] = (0.0, 0.0, 900.0),
    fov_deg: float = 75.0,
) -> Rig:
    """Cameras "C1".."Cn" evenly spaced on a circle, all looking at ``target``.

    With the defaults, a person up to 1.8 m tall standing anywhere within
    1.5 m (horizontally) of the target is in full view of every camera: the
    cylinder of radius 1500 mm and height 1800 mm on the floor projects at
    least 24 px inside each 640×480 image.  (A 60° field of view is too
    narrow for this at 3.5 m: the feet of a person at the near edge leave
    the image.)  The geometry is HumanEva-I-like: its cameras stand 3-4 m
    from the centre of the capture volume at about head height.

    Parameters
    ----------
    n_cameras : int
        Number of cameras V; camera i (0-based) stands at azimuth
        ``-90° + 360° i / V`` around the target, so C1 is on the -y side
        looking along +y.
    size : (int, int)
        Image (width, height) of every camera.
    radius : float
        Horizontal distance of every camera from the target, mm.
    height : float
        Height of every camera above the floor, mm.
    target : (3,) float
        Point every optical axis passes through, mm.
    fov_deg : float
        Horizontal field of view in degrees, across the full image width:
        ``fx = fy = (W / 2) / tan(fov / 2)``; the principal point is the
        image centre ((W-1)/2, (H-1)/2).  No distortion.

    Returns
    -------
    Rig
        V cameras.
    """
    if int(n_cameras) != n_cameras or n_cameras < 1:
        raise InputError(f"need at least one camera, got {n_cameras!r}", field="n_cameras")
    if not 0.0 < fov_deg < 180.0:
        raise InputError(f"field of view must be in (0, 180) degrees, got {fov_deg!r}",
                         field="fov_deg")
    if not radius > 0:
        raise InputError(f"radius must be positive, got {radius!r}", field="radius")
    width, height_px = check_image_size(size, field="size")
    target = np.asarray(target, dtype=np.float64).reshape(3)
    f = 0.5 * width / math.tan(math.radians(fov_deg) / 2.0)
    K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height_px - 1) / 2.0], [0.0, 0.0, 1.0]])
    cameras = []
    for i in range(int(n_cameras)):  # V cameras, built once: not a hot path
        phi = -0.5 * math.pi + 2.0 * math.pi * i / n_cameras
        eye = np.array([target[0] + radius * math.cos(phi), target[1] + radius * math.sin(phi),
                        height])
        R, t = look_at(eye, target)
        cameras.append(Camera.from_rotation(f"C{i + 1}", (width, height_px), K, np.zeros(5), R, t))
    return Rig(tuple(cameras))
