"""HumanEva and PARSEC-bodytrack data: ``.cal`` camera files and a folder importer.

The ``.cal`` format
-------------------
HumanEva (Sigal, Balan & Black 2010) and the PARSEC *bodytrack* benchmark
(whose camera model is J.-Y. Bouguet's) store one camera per text file: the
parameters of Bouguet's *Camera Calibration Toolbox for Matlab*, as
whitespace-separated numbers (line breaks do not matter)::

    fc(1) fc(2)                 focal lengths in pixels
    cc(1) cc(2)                 principal point in pixels
    alpha_c                     skew: the angle between the pixel axes (0: square)
    kc(1) ... kc(5)             distortion (k1, k2, p1, p2, k3)
    R(1,1) R(1,2) ... R(3,3)    rotation world -> camera, row by row
    T(1) T(2) T(3)              translation world -> camera, in mm
    [omc(1) omc(2) omc(3)]      optional: the Rodrigues vector of R

22 numbers, or 25 when the Rodrigues vector is appended (bodytrack's
``Camera::LoadParams`` reads all 25). This maps onto OpenCV's model
(DESIGN.md §2) without conversion: ``x_cam = R X + T``, ``kc`` is in OpenCV's
order, the skew enters K as ``K[0, 1] = alpha_c * fc(1)`` (Bouguet's
``KK``), and Bouguet's toolbox, like OpenCV, puts pixel (0, 0) at the centre
of the top-left pixel. The image size is not in the file; it is taken from
the camera's frames.

Files print a limited number of digits, so R is only orthonormal to the
printed precision: :func:`parse_cal` accepts an R within ``tolerance`` of a
rotation and replaces it by the nearest rotation (the SVD projection), and an
appended Rodrigues vector must agree with R to ``tolerance`` radians::

    cam = read_cal("Calibration_Data/C1.cal", size=(640, 480))   # a Camera
    text = format_cal(cam, rodrigues=True)                       # and back

Importing a HumanEva-style folder
---------------------------------
:func:`import_humaneva` turns a folder laid out like HumanEva-I's subject
folders into a sequence folder (DESIGN.md §4)::

    SRC/
      Calibration_Data/C1.cal ...      one .cal per camera (or directly in SRC/)
      Image_Data/Walking_1_(C1).avi    one video per camera and trial ...
      Image_Data/Walking_1_(C1)/       ... or one image folder (any names, in
                                           natural order: img2 before img10)
      Background/Background_1_(C1).avi optional empty-scene video or images
      Masks/Walking_1_(C1)/            optional foreground masks, one per frame

A camera's name is its ``.cal`` file's stem; its frames are the entry whose
name is the camera's (``C1.avi``, ``C1/``) or ends in ``(C1)`` or ``_C1``;
with several trials in one folder, ``trial="Walking_1"`` picks one. Videos are
copied, symlinked or decoded into images (``mode``); images are copied with
the sequence folder's numbering; masks are written as 0/255 PNG (any pixel
above 127 is the person, or above 0 for a 0/1 mask); a background plate is
the per-pixel median of the first frames of the background video. The result
is opened with :func:`markerless.io.sequence.open_sequence`, so whatever the
tracker would refuse is refused here, at import time.

PARSEC bodytrack's own layout (``CALIB/Camera<k>.cal``, ``CAM<k>/``,
``FG<k>/``, ``InitialPose.txt``; :mod:`markerless.io.bodytrack`) is
recognised by its ``CALIB/`` folder. Camera k is then named ``C<k>``, its
frames are ``CAM<k>/image0000.bmp, image0001.bmp, ...`` (checked to be
numbered without gaps), its masks ``FG<k>/`` with any non-zero pixel the
person (as bodytrack reads them), and ``InitialPose.txt`` with
``BodyShapeParameters.txt`` becomes ``init_joints.csv`` at frame 0.

Ground truth from HumanEva's motion capture
--------------------------------------------
HumanEva's ``Mocap_Data/`` holds Vicon marker trajectories (``.c3d``, and
``.mat`` files of the markers); the 15 joints are computed from them by HumanEva's Matlab
toolbox (the subject's ``.mp`` limb parameters, ``sync_stream`` and
``cur_frame(..., 'body_pose')``), which this module does not re-implement. It
reads what that toolbox gives, in the form the common Python loaders read:
the ``poses_3d`` array (F, 15, 3) mm — or (F, 20, 3) — that VideoPose3D's
``data/tools/ConvertHumanEva.m`` saves per subject and action (``Walking_1.mat``),
NaN rows where the mocap is damaged (:func:`read_humaneva_poses`). Its first
row is a frame of HumanEva's synchronised numbering, so ``groundtruth_start``
(the sequence frame of that row) must be given; the damaged rows are left out
of ``groundtruth.csv``.

References
----------
- L. Sigal, A. O. Balan and M. J. Black, "HumanEva: synchronized video and
  motion capture dataset and baseline algorithm for evaluation of articulated
  human motion", *IJCV* 87(1-2), 2010.
- C. Bienia, S. Kumar, J. P. Singh and K. Li, "The PARSEC benchmark suite:
  characterization and architectural implications", *PACT* 2008
  (bodytrack; ``CameraModel.cpp`` by J.-Y. Bouguet and S. Ettinger).
- J.-Y. Bouguet, *Camera Calibration Toolbox for Matlab*, Caltech, 2004
  (``fc, cc, alpha_c, kc``; the pixel convention).
- D. Pavllo et al., VideoPose3D, ``data/tools/ConvertHumanEva.m`` and
  ``data/prepare_data_humaneva.py`` (the ``poses_3d`` files and their joints).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from markerless.cameras import Camera, Rig
from markerless.errors import InputError
from markerless.io.calibration import save_calibration
from markerless.io.toml_text import toml_float, toml_string
from markerless.joints import JOINT_NAMES

if TYPE_CHECKING:
    from markerless.io.sequence import Sequence as SequenceFolder

__all__ = [
    "CAL_FIELDS",
    "HUMANEVA_15",
    "CameraSource",
    "find_camera_sources",
    "format_cal",
    "import_humaneva",
    "nearest_rotation",
    "parse_cal",
    "read_cal",
    "read_humaneva_poses",
]

CAL_FIELDS: tuple[str, ...] = (
    "fc[0]", "fc[1]", "cc[0]", "cc[1]", "alpha_c",
    *(f"kc[{i}]" for i in range(5)),
    *(f"R[{r}][{c}]" for r in range(3) for c in range(3)),
    *(f"T[{i}]" for i in range(3)),
    *(f"omc[{i}]" for i in range(3)),
)
"""The numbers of a ``.cal`` file, in order (the last three are optional)."""

_N_REQUIRED = 22
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NOT_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
VIDEO_SUFFIXES: tuple[str, ...] = (".avi", ".mp4", ".mov")
IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
MODES: tuple[str, ...] = ("copy", "link", "extract")


# --------------------------------------------------------------------------- .cal files


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation matrix closest to ``M`` (3, 3) in the Frobenius norm (SVD projection)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _tokens(text: str) -> list[tuple[str, int]]:
    """Whitespace-separated tokens with their 1-based line numbers."""
    return [(tok, n) for n, line in enumerate(text.splitlines(), start=1) for tok in line.split()]


def _numbers(tokens: list[tuple[str, int]], name: str, path: Path | None) -> np.ndarray:
    """The (22,) or (25,) numbers of a ``.cal`` file; InputError naming line and field."""
    n, n_all = len(tokens), len(CAL_FIELDS)
    if n not in (_N_REQUIRED, n_all):
        if n > n_all:
            line, field, detail = tokens[n_all][1], None, f"unexpected {tokens[n_all][0]!r} after omc"
        else:
            line, field = (tokens[-1][1] if tokens else 1), CAL_FIELDS[n]
            detail = f"{field} is missing" if n < _N_REQUIRED else "the Rodrigues vector omc needs 3 numbers"
        raise InputError(f"line {line}: expected {_N_REQUIRED} numbers (fc, cc, alpha_c, kc, R, T), or {n_all} "
                         f"with the Rodrigues vector omc, found {n}: {detail}", path=path, camera=name, field=field)
    values = np.empty(n)
    for i, (tok, line) in enumerate(tokens):
        if _NOT_FINITE.fullmatch(tok):
            raise InputError(f"line {line}: {tok!r} is not finite", path=path, camera=name, field=CAL_FIELDS[i])
        if not _NUMBER.fullmatch(tok):
            raise InputError(f"line {line}: {tok!r} is not a number", path=path, camera=name, field=CAL_FIELDS[i])
        values[i] = float(tok)
        if not math.isfinite(values[i]):
            raise InputError(f"line {line}: {tok!r} is out of range", path=path, camera=name, field=CAL_FIELDS[i])
    return values


def parse_cal(
    text: str,
    name: str,
    size: tuple[int, int],
    path: str | Path | None = None,
    tolerance: float = 1e-3,
) -> Camera:
    """Parse the text of a ``.cal`` file into a camera.

    Parameters
    ----------
    text:
        The file's text (22 or 25 whitespace-separated numbers).
    name:
        The camera's name (e.g. the file's stem).
    size:
        The image (width, height) in pixels (not in the file).
    path:
        The file, for error messages.
    tolerance:
        How far R may be from a rotation (largest entry of ``R Rᵀ - I``), and
        how far, in radians, the optional Rodrigues vector may be from R.

    Returns
    -------
    Camera
        ``K = [[fc0, alpha_c·fc0, cc0], [0, fc1, cc1], [0, 0, 1]]``,
        ``dist = kc``, R (projected onto the rotations), ``tvec = T`` in mm.

    Raises
    ------
    InputError
        Wrong number of values, a token that is not a finite number, a
        non-positive focal length, an R that is no rotation, a Rodrigues vector
        that disagrees with R. The message names the file, line and field.
    """
    path = None if path is None else Path(path)
    tokens = _tokens(text)
    v = _numbers(tokens, name, path)

    def fail(message: str, index: int) -> InputError:
        return InputError(f"line {tokens[index][1]}: {message}", path=path, camera=name, field=CAL_FIELDS[index])

    fc, cc, alpha, kc, R, T = v[0:2], v[2:4], v[4], v[5:10], v[10:19].reshape(3, 3), v[19:22]
    for i in (0, 1):
        if not fc[i] > 0:
            raise fail(f"focal length must be positive, got {fc[i]!r}", i)
    error = float(np.abs(R @ R.T - np.eye(3)).max()) if np.abs(R).max() <= 1.0 + tolerance else math.inf
    if error > tolerance:
        why = (f"R Rᵀ differs from I by up to {error:.3g} (tolerance {tolerance:g})" if math.isfinite(error)
               else "an entry is outside [-1, 1]")
        raise fail(f"R is not a rotation matrix: {why}; R must be 9 numbers, row by row", 10)
    if np.linalg.det(R) < 0:
        raise fail("R is a reflection (det R = -1), not a rotation", 10)
    R = nearest_rotation(R)
    if len(v) == len(CAL_FIELDS):
        omc = v[22:25]
        R_omc, _ = cv2.Rodrigues(omc.reshape(3, 1))
        angle = float(np.arccos(np.clip((np.trace(R_omc.T @ R) - 1.0) / 2.0, -1.0, 1.0)))
        if angle > tolerance:
            raise fail(f"the Rodrigues vector omc disagrees with R by {math.degrees(angle):.3g} degrees "
                       f"(tolerance {math.degrees(tolerance):.3g})", 22)
    skew = float(alpha) * float(fc[0])  # Python floats: an overflow is inf, which Camera refuses
    K = np.array([[fc[0], skew, cc[0]], [0.0, fc[1], cc[1]], [0.0, 0.0, 1.0]])
    rvec, _ = cv2.Rodrigues(R)
    try:
        return Camera(name, size, K, kc, rvec.reshape(3), T)
    except InputError as exc:  # a bad name or size: add the file
        raise InputError(str(exc), path=path) from None


def read_cal(path: str | Path, size: tuple[int, int], name: str | None = None,
             tolerance: float = 1e-3) -> Camera:
    """Read a ``.cal`` file; the camera's name defaults to the file's stem. See :func:`parse_cal`."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"cannot read the calibration: {exc.strerror or exc}", path=path) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not a text file ({exc})", path=path) from None
    return parse_cal(text, path.stem if name is None else name, size, path, tolerance)


def format_cal(camera: Camera, rodrigues: bool = False) -> str:
    """The ``.cal`` text of a camera (full precision; ``rodrigues`` appends omc).

    The inverse of :func:`parse_cal` for cameras with ``K[1, 0] = 0`` (always
    true of :class:`~markerless.cameras.Camera`).
    """
    K = camera.K
    fc, cc, alpha = (K[0, 0], K[1, 1]), (K[0, 2], K[1, 2]), K[0, 1] / K[0, 0]
    rows = [fc, cc, (alpha,), tuple(camera.dist), *camera.R, tuple(camera.tvec)]
    if rodrigues:
        rows.append(tuple(camera.rvec))
    return "".join(" ".join(repr(float(x)) for x in row) + "\n" for row in rows)


# --------------------------------------------------------------------------- finding a camera's files


@dataclass(frozen=True)
class CameraSource:
    """Where one camera's data is in a HumanEva-style folder.

    Attributes
    ----------
    name:
        Camera name (the ``.cal`` stem).
    calibration:
        Its ``.cal`` file.
    frames:
        A video file, or a folder of images.
    masks:
        A folder of masks, or None.
    background:
        A video or an image folder of the empty scene, or None.
    masks_nonzero:
        Any non-zero mask pixel is the person (PARSEC bodytrack's ``FG<k>``
        maps); otherwise above 127, or above 0 for a 0/1 mask.
    """

    name: str
    calibration: Path
    frames: Path
    masks: Path | None = None
    background: Path | None = None
    masks_nonzero: bool = False


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def _images(folder: Path) -> list[Path]:
    return sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                  key=_natural_key)


def _trial_of(stem: str, camera: str) -> str | None:
    """The trial part of an entry's name for ``camera`` ('' for ``C1``), or None if it is not the camera's."""
    for suffix in (f"({camera})", f"_{camera}"):
        if stem.endswith(suffix):
            return stem[: -len(suffix)].rstrip("_- ")
    return "" if stem == camera else None


def _find_entry(folder: Path, camera: str, trial: str | None, what: str, *, allow_video: bool = True) -> Path | None:
    """The video file or image folder of ``camera`` in ``folder``, or None when there is none."""
    candidates = []
    for entry in sorted(folder.iterdir()):
        is_video = entry.is_file() and entry.suffix.lower() in VIDEO_SUFFIXES and allow_video
        if not (is_video or entry.is_dir()):
            continue
        found = _trial_of(entry.stem if is_video else entry.name, camera)
        if found is not None and (trial is None or found == trial or found == ""):
            candidates.append((found, entry))
    if trial is not None and any(t == trial for t, _ in candidates):
        candidates = [(t, e) for t, e in candidates if t == trial]
    if len(candidates) > 1:
        names = [e.name for _, e in candidates]
        raise InputError(f"several {what} for this camera: {names}; choose one with trial= (--trial), "
                         f"e.g. {candidates[0][0]!r}", path=folder, camera=camera)
    return candidates[0][1] if candidates else None


def _first_dir(src: Path, names: Iterable[str]) -> Path | None:
    return next((src / n for n in names if (src / n).is_dir()), None)


def _chosen(cals: dict[str, Path], cameras: Sequence[str] | None, cal_dir: Path) -> list[str]:
    """The cameras to import: ``cameras`` (each must have a .cal file), else all, in natural order."""
    names = list(cameras) if cameras else sorted(cals, key=lambda s: _natural_key(Path(s)))
    missing = [c for c in names if c not in cals]
    if missing:
        raise InputError(f"no .cal file for cameras {missing}; found {sorted(cals)}", path=cal_dir, field="cameras")
    return names


_BODYTRACK_CAL = re.compile(r"Camera(\d+)\.cal")
_BODYTRACK_FRAME = re.compile(r"image(\d{4,})\.bmp", re.IGNORECASE)


def _numbered_frames(folder: Path, camera: str) -> None:
    """bodytrack's frames are ``image0000.bmp, image0001.bmp, ...``: refuse a gap or another name."""
    files = _images(folder)
    if not files:
        raise InputError("holds no images (expected image0000.bmp, image0001.bmp, ...)", path=folder, camera=camera)
    for f, path in enumerate(files):
        m = _BODYTRACK_FRAME.fullmatch(path.name)
        if m is None:
            raise InputError(f"{path.name} is not named like bodytrack's frames (image0000.bmp, ...)",
                             path=folder, camera=camera)
        if int(m.group(1)) != f:
            raise InputError(f"frame files must be image0000.bmp, image0001.bmp, ... without gaps; frame {f} "
                             f"(image{f:04d}.bmp) is missing", path=folder, camera=camera, frame=f)


def _bodytrack_sources(src: Path, cameras: Sequence[str] | None) -> list[CameraSource]:
    """The cameras of a PARSEC bodytrack folder: ``CALIB/Camera<k>.cal``, ``CAM<k>/``, ``FG<k>/`` -> ``C<k>``."""
    cal_dir = src / "CALIB"
    cals = {}
    for path in sorted(cal_dir.iterdir()):
        m = _BODYTRACK_CAL.fullmatch(path.name)
        if m and path.is_file():
            cals[f"C{int(m.group(1))}"] = path
    if not cals:
        raise InputError("no Camera<k>.cal files (PARSEC bodytrack's layout: CALIB/Camera1.cal, ...)", path=cal_dir)
    names = _chosen(cals, cameras, cal_dir)
    has_masks = {c: (src / f"FG{c[1:]}").is_dir() for c in cals}
    sources = []
    for cam in names:
        k = cam[1:]
        frames = src / f"CAM{k}"
        if not frames.is_dir():
            raise InputError(f"no CAM{k}/ image folder for {cals[cam].name}", path=src, camera=cam)
        _numbered_frames(frames, cam)
        masks = src / f"FG{k}" if has_masks[cam] else None
        if masks is None and any(has_masks.values()):
            raise InputError(f"no FG{k}/ foreground folder; give every camera masks, or none", path=src, camera=cam)
        if masks is not None:
            _numbered_frames(masks, cam)
        sources.append(CameraSource(cam, cals[cam], frames, masks, None, masks_nonzero=True))
    return sources


def find_camera_sources(
    src: str | Path,
    *,
    trial: str | None = None,
    cameras: Sequence[str] | None = None,
) -> list[CameraSource]:
    """Find each camera's calibration, frames, masks and background in a HumanEva-style folder.

    Parameters
    ----------
    src:
        The folder (layout in the module docstring).
    trial:
        The trial to take when a folder holds several (``"Walking_1"``).
    cameras:
        The cameras to take (default: every ``.cal`` file).

    Returns
    -------
    list of CameraSource
        In the order of ``cameras``, else sorted by name.

    Raises
    ------
    InputError
        No ``.cal`` files, a camera without frames, an ambiguous match, a
        mask folder that lacks a camera.
    """
    src = Path(src)
    if not src.is_dir():
        raise InputError("folder not found", path=src)
    if (src / "CALIB").is_dir():
        return _bodytrack_sources(src, cameras)
    cal_dir = _first_dir(src, ("Calibration_Data", "calibration_data", "Calibration", "calibration")) or src
    cals = {p.stem: p for p in sorted(cal_dir.glob("*.cal")) if p.is_file()}
    if not cals:
        raise InputError("no .cal camera files (looked in Calibration_Data/, CALIB/ and the folder itself)",
                         path=cal_dir)
    names = _chosen(cals, cameras, cal_dir)
    frames_dir = _first_dir(src, ("Image_Data", "image_data", "Images", "images", "Video", "video")) or src
    mask_dir = _first_dir(src, ("Masks", "masks", "Foreground", "foreground"))
    back_dir = _first_dir(src, ("Background", "background", "Backgrounds"))
    sources = []
    for cam in names:
        frames = _find_entry(frames_dir, cam, trial, "videos or image folders")
        if frames is None:
            listing = sorted(p.name for p in frames_dir.iterdir() if not p.name.endswith(".cal"))[:12]
            raise InputError(f"no video or image folder for this camera (expected {cam}.avi, "
                             f"<trial>_({cam}).avi or such a folder); found {listing}", path=frames_dir, camera=cam)
        masks = None
        if mask_dir is not None:
            masks = _find_entry(mask_dir, cam, trial, "mask folders", allow_video=False)
            if masks is None:
                raise InputError(f"no mask folder for this camera (expected {cam}/ or <trial>_({cam})/); "
                                 "give every camera masks, or none", path=mask_dir, camera=cam)
        background = None if back_dir is None else _find_entry(back_dir, cam, None, "background videos")
        sources.append(CameraSource(cam, cals[cam], frames, masks, background))
    return sources


# --------------------------------------------------------------------------- reading frames


def _video_frames(path: Path, camera: str) -> tuple[int, tuple[int, int]]:
    """``(frames, (width, height))`` of a video."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise InputError("cannot open the video (unknown codec, or a damaged file)", path=path, camera=camera)
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        ok, image = cap.read()
    finally:
        cap.release()
    if not ok or image is None or n <= 0:
        raise InputError("cannot read a frame from the video", path=path, camera=camera, frame=0)
    return n, (image.shape[1], image.shape[0])


def _decode(path: Path, n: int, camera: str) -> Iterable[np.ndarray]:
    """The first n frames of a video, (H, W, 3) uint8 BGR each."""
    cap = cv2.VideoCapture(str(path))
    try:
        for f in range(n):
            ok, image = cap.read()
            if not ok or image is None:
                raise InputError(f"the video ends after {f} frames, {n} were expected (truncated file?)",
                                 path=path, camera=camera, frame=f)
            yield image
    finally:
        cap.release()


def _read(path: Path, flags: int, camera: str, frame: int | None) -> np.ndarray:
    image = cv2.imread(str(path), flags)
    if image is None:
        raise InputError("cannot read this image", path=path, camera=camera, frame=frame)
    return image


def _check_size(image: np.ndarray, size: tuple[int, int], path: Path, camera: str, frame: int | None) -> None:
    h, w = image.shape[:2]
    if (w, h) != size:
        raise InputError(f"image is {w}x{h} pixels, but the camera's frames are {size[0]}x{size[1]}",
                         path=path, camera=camera, frame=frame)


def _write(path: Path, image: np.ndarray) -> None:
    params = [cv2.IMWRITE_JPEG_QUALITY, 95] if path.suffix == ".jpg" else []
    if not cv2.imwrite(str(path), image, params):
        raise OSError(f"{path}: could not write the image")


def _mask(image: np.ndarray, nonzero: bool = False) -> np.ndarray:
    """A grey mask (H, W) as 0/255 uint8: > 127 is the person, or > 0 when the mask is 0/1 or ``nonzero``."""
    threshold = 0 if nonzero or image.max() <= 1 else 127
    return np.where(image > threshold, 255, 0).astype(np.uint8)


def _place(src: Path, dst: Path, link: bool) -> None:
    if link:
        os.symlink(src.resolve(), dst)
    else:
        shutil.copyfile(src, dst)


def _plate(source: Path, camera: str, size: tuple[int, int], n: int = 9) -> np.ndarray:
    """The per-pixel median of the first ≤ n frames of a background video or image folder: (H, W, 3) uint8."""
    if source.is_dir():
        files = _images(source)[:n]
        if not files:
            raise InputError("background folder holds no images", path=source, camera=camera)
        frames = [_read(p, cv2.IMREAD_COLOR, camera, None) for p in files]
    else:
        count, _ = _video_frames(source, camera)
        frames = list(_decode(source, min(n, count), camera))
    for image in frames:
        _check_size(image, size, source, camera, None)
    return np.median(np.stack(frames), axis=0).round().astype(np.uint8)


# --------------------------------------------------------------------------- HumanEva's mocap poses

HUMANEVA_15: tuple[str, ...] = (
    "pelvis", "neck", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle", "head",
)
"""The rows of ``poses_3d`` (F, 15, 3) (ConvertHumanEva.m's ``ExtractPose15``) in this project's names.

Its joints are HumanEva's virtual markers as the toolbox's error measure
(``@body_pose/error.m``) takes them: pelvis = torsoDistal, "thorax" = the mean
of torsoProximal and headProximal (this project's ``neck``, DESIGN.md §3),
elbows and knees the means of the two limbs' ends, head = headDistal.
"""

_HUMANEVA_20_TO_15 = ((0,), (1, 2), (3,), (4, 5), (6,), (7,), (8, 9), (10,), (11,), (12, 13), (14,), (15,),
                      (16, 17), (18,), (19,))
"""ExtractPose20's rows averaged into ExtractPose15's: torsoProximal and headProximal, each limb's two ends."""


def read_humaneva_poses(path: str | Path) -> np.ndarray:
    """HumanEva ground truth as ``ConvertHumanEva.m`` saves it: ``poses_3d`` of a ``.mat`` file.

    Parameters
    ----------
    path:
        A MATLAB file (v5/v7, as Matlab's ``save`` writes by default) with a
        ``poses_3d`` array (F, 15, 3) or (F, 20, 3), mm, HumanEva's world frame.

    Returns
    -------
    (F, J, 3)
        The joints in :data:`markerless.joints.JOINT_NAMES` order, mm; NaN
        rows where the mocap is damaged.

    Raises
    ------
    InputError
        Not a MATLAB file, a v7.3 (HDF5) file, no ``poses_3d``, or a wrong shape.
    """
    from scipy.io import loadmat
    from scipy.io.matlab import MatReadError

    path = Path(path)
    try:
        content = loadmat(path, variable_names=["poses_3d"])
    except NotImplementedError:
        raise InputError("a MATLAB v7.3 (HDF5) file; save it with save(..., '-v7')", path=path) from None
    except (MatReadError, OSError, ValueError, TypeError) as exc:
        raise InputError(f"not a MATLAB .mat file ({exc})", path=path) from None
    if "poses_3d" not in content:
        raise InputError("no poses_3d array (the ground truth of ConvertHumanEva.m)", path=path, field="poses_3d")
    poses = np.asarray(content["poses_3d"], dtype=float)
    if poses.ndim != 3 or poses.shape[1:] not in ((15, 3), (20, 3)):
        raise InputError(f"poses_3d must be (F, 15, 3) or (F, 20, 3), got {poses.shape}", path=path,
                         field="poses_3d")
    if poses.shape[1] == 20:
        poses = np.stack([poses[:, list(rows)].mean(axis=1) for rows in _HUMANEVA_20_TO_15], axis=1)
    order = [HUMANEVA_15.index(name) for name in JOINT_NAMES]
    out = poses[:, order]
    out[~np.isfinite(out).all(axis=(1, 2))] = np.nan  # a damaged frame is damaged in every joint
    return out


def _groundtruth_rows(path: Path, start: int | None, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(frames (G,), joints (G, J, 3)) of a poses_3d file placed at sequence frame ``start``, in [0, n_frames)."""
    if start is None:
        raise InputError("HumanEva poses need groundtruth_start (--groundtruth-start): the sequence frame of the "
                         "file's first row", path=path, field="groundtruth_start")
    poses = read_humaneva_poses(path)
    frames = start + np.arange(len(poses))
    keep = (frames >= 0) & (frames < n_frames) & np.isfinite(poses).all(axis=(1, 2))
    if not keep.any():
        raise InputError(f"no undamaged row of its {len(poses)} falls on the sequence's frames 0-{n_frames - 1} "
                         f"with groundtruth_start = {start}", path=path, field="groundtruth_start")
    return frames[keep], poses[keep]


# --------------------------------------------------------------------------- the importer


def _survey(sources: Sequence[CameraSource]) -> tuple[dict[str, int], dict[str, tuple[int, int]], dict[str, list]]:
    """Per camera: frames available, image (width, height), and the image files (none for a video)."""
    counts, sizes, files = {}, {}, {}
    for s in sources:
        if s.frames.is_dir():
            files[s.name] = _images(s.frames)
            if not files[s.name]:
                raise InputError("image folder holds no images", path=s.frames, camera=s.name)
            first = _read(files[s.name][0], cv2.IMREAD_COLOR, s.name, 0)
            counts[s.name], sizes[s.name] = len(files[s.name]), (first.shape[1], first.shape[0])
        else:
            counts[s.name], sizes[s.name] = _video_frames(s.frames, s.name)
    return counts, sizes, files


def _frame_plan(counts: dict[str, int], videos: Sequence[str], frames: int | None, src: Path) -> tuple[int, int]:
    """``(F, stored)``: the sequence's frames, and the frames each camera's folder holds.

    ``videos`` are the cameras whose videos are kept as they are: a video cannot
    be cut without decoding it, so every camera then stores as many frames as the
    videos and ``sequence.toml``'s ``frames`` trims the sequence to F.
    """
    listing = ", ".join(f"{c}: {n}" for c, n in counts.items())
    if frames is None:
        if len(set(counts.values())) > 1:
            raise InputError(f"cameras have different frame counts ({listing}); import the first F with "
                             f"frames=F (--frames), at most {min(counts.values())}", path=src, field="frames")
        n_frames = next(iter(counts.values()))
    elif frames > min(counts.values()):
        raise InputError(f"frames = {frames}, but the cameras have only {listing}", path=src, field="frames")
    else:
        n_frames = frames
    lengths = {counts[c] for c in videos}
    if len(lengths) > 1 or (lengths and min(counts.values()) < max(lengths)):
        raise InputError(f"videos cannot be cut without decoding them, and the cameras have different frame "
                         f"counts ({listing}); use mode='extract' (--mode extract)", path=src, field="mode")
    return n_frames, (lengths.pop() if lengths else n_frames)


def _copy_images(files: Sequence[Path], out: Path, link: bool, image_format: str, camera: str) -> None:
    """Frame files as ``out/000000.png, ...``: PNG/JPEG copied (or linked), other formats converted."""
    out.mkdir(parents=True)
    for f, path in enumerate(files):
        suffix = {".jpeg": ".jpg"}.get(path.suffix.lower(), path.suffix.lower())
        if suffix in (".png", ".jpg"):
            _place(path, out / f"{f:06d}{suffix}", link)
        else:  # a format the sequence reader does not take
            _write(out / f"{f:06d}.{image_format}", _read(path, cv2.IMREAD_COLOR, camera, f))


def _extract_video(video: Path, n: int, out: Path, size: tuple[int, int], image_format: str, camera: str) -> None:
    """The first n frames of a video as ``out/000000.png, ...``."""
    out.mkdir(parents=True)
    for f, image in enumerate(_decode(video, n, camera)):
        _check_size(image, size, video, camera, f)
        _write(out / f"{f:06d}.{image_format}", image)


def _write_masks(files: Sequence[Path], out: Path, size: tuple[int, int], camera: str, nonzero: bool) -> None:
    """Masks as 0/255 PNG ``out/000000.png, ...`` (see :func:`_mask`)."""
    out.mkdir(parents=True)
    for f, path in enumerate(files):
        mask = _read(path, cv2.IMREAD_GRAYSCALE, camera, f)
        _check_size(mask, size, path, camera, f)
        _write(out / f"{f:06d}.png", _mask(mask, nonzero))


_OWNED = ("images", "video", "masks", "background", "calibration.toml", "sequence.toml",
          "init_joints.csv", "groundtruth.csv")


def _install(tmp: Path, dst: Path, overwrite: bool) -> None:
    """Move an imported sequence from ``tmp`` into ``dst`` (replacing its sequence only if ``overwrite``)."""
    if any((dst / d).exists() for d in _OWNED[:5]):
        if not overwrite:
            raise InputError("already holds a sequence; pass overwrite=True (--overwrite) to replace it",
                             path=dst, field="dst")
        for d in _OWNED:
            target = dst / d
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            elif target.exists() or target.is_symlink():
                target.unlink()
    dst.mkdir(parents=True, exist_ok=True)
    for entry in tmp.iterdir():
        os.replace(entry, dst / entry.name)


def import_humaneva(
    src: str | Path,
    dst: str | Path,
    *,
    trial: str | None = None,
    cameras: Sequence[str] | None = None,
    fps: float = 60.0,
    frames: int | None = None,
    mode: str = "copy",
    name: str | None = None,
    init_joints: str | Path | None = None,
    groundtruth: str | Path | None = None,
    groundtruth_start: int | None = None,
    image_format: str = "png",
    overwrite: bool = False,
) -> SequenceFolder:
    """Convert a HumanEva-style folder into a sequence folder (DESIGN.md §4).

    Everything is checked before anything is written, and the sequence is
    written into a temporary folder beside ``dst`` that replaces it only when
    complete, so a failed import leaves ``dst`` as it was.

    Parameters
    ----------
    src:
        The HumanEva-style folder (layout in the module docstring).
    dst:
        The sequence folder to write.
    trial:
        Which trial, when ``src`` holds several (``"Walking_1"``).
    cameras:
        Which cameras (default: every ``.cal`` file).
    fps:
        Frame rate (HumanEva-I video: 60 Hz).
    frames:
        Import only the first F frames (default: all, which must then be
        equally many in every camera).
    mode:
        Videos: ``"copy"`` (default), ``"link"`` (symlink; images are
        symlinked too) or ``"extract"`` (decode into ``images/``, needed to
        cut videos of different lengths to F frames).
    name:
        The sequence's name (default: ``trial``, else ``dst``'s name).
    init_joints, groundtruth:
        Joint CSV files (DESIGN.md §4) to copy in, checked first. Without
        ``init_joints``, a PARSEC bodytrack folder's ``InitialPose.txt`` (with
        ``BodyShapeParameters.txt``) gives the joints at frame 0. ``groundtruth``
        may also be HumanEva poses, a ``.mat`` file with ``poses_3d``
        (:func:`read_humaneva_poses`), written out as ``groundtruth.csv``.
    groundtruth_start:
        The sequence frame of a ``.mat`` ground truth's first row (required
        with one, refused with a CSV).
    image_format:
        ``"png"`` or ``"jpg"`` for extracted video frames and converted images.
    overwrite:
        Replace an existing sequence in ``dst``.

    Returns
    -------
    markerless.io.sequence.Sequence
        The imported sequence, opened and validated.

    Raises
    ------
    InputError
        Anything missing or inconsistent; the message names the file, camera,
        frame and field.
    """
    from markerless.io.joints_csv import read_joints_csv, write_joints_csv
    from markerless.io.sequence import open_sequence

    src, dst = Path(src), Path(dst)
    if mode not in MODES:
        raise InputError(f"mode must be one of {list(MODES)}, got {mode!r}", field="mode")
    if image_format not in ("png", "jpg"):
        raise InputError(f"must be 'png' or 'jpg', got {image_format!r}", field="image_format")
    if isinstance(fps, bool) or not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise InputError(f"must be a positive number, got {fps!r}", field="fps")
    if frames is not None and (isinstance(frames, bool) or not isinstance(frames, int) or frames < 1):
        raise InputError(f"must be a positive integer, got {frames!r}", field="frames")
    if not overwrite and any((dst / d).exists() for d in _OWNED[:5]):
        raise InputError("already holds a sequence; pass overwrite=True (--overwrite) to replace it",
                         path=dst, field="dst")
    mat = groundtruth is not None and Path(groundtruth).suffix.lower() == ".mat"
    truth_csv = None if mat else groundtruth
    if groundtruth_start is not None and (isinstance(groundtruth_start, bool) or not isinstance(groundtruth_start, int)
                                          or not mat):
        raise InputError("must be an integer, and is only for HumanEva poses (a .mat ground truth), got "
                         f"{groundtruth_start!r}", field="groundtruth_start")
    for csv_path in (init_joints, truth_csv):
        if csv_path is not None:
            read_joints_csv(csv_path)
    sources = find_camera_sources(src, trial=trial, cameras=cameras)
    counts, sizes, files = _survey(sources)
    kept = [s.name for s in sources if not s.frames.is_dir() and mode != "extract"]
    n_frames, stored = _frame_plan(counts, kept, frames, src)
    truth = _groundtruth_rows(Path(groundtruth), groundtruth_start, n_frames) if mat else None  # (frames, joints)
    initial = None
    if init_joints is None and (src / "CALIB").is_dir() and (src / "InitialPose.txt").is_file():
        from markerless.io.bodytrack import bodytrack_joints, read_body_shape, read_pose

        pose, shape = read_pose(src / "InitialPose.txt"), read_body_shape(src / "BodyShapeParameters.txt")
        with np.errstate(over="ignore", invalid="ignore"):
            initial = bodytrack_joints(pose, shape.lengths)
        if not np.isfinite(initial).all():
            raise InputError("the pose and BodyShapeParameters.txt give joints beyond floating point",
                             path=src / "InitialPose.txt")
    rig = Rig(tuple(read_cal(s.calibration, sizes[s.name], s.name) for s in sources))
    masks = {}
    for s in sources:
        if s.masks is not None:
            masks[s.name] = _images(s.masks)[:stored]
            if len(masks[s.name]) < stored:
                raise InputError(f"{len(masks[s.name])} masks for {stored} frames", path=s.masks, camera=s.name)

    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", suffix=".importing", dir=dst.parent))
    try:
        for s in sources:
            link = mode == "link"
            if s.name in kept:
                (tmp / "video").mkdir(exist_ok=True)
                _place(s.frames, tmp / "video" / f"{s.name}{s.frames.suffix.lower()}", link)
            elif s.frames.is_dir():
                _copy_images(files[s.name][:stored], tmp / "images" / s.name, link, image_format, s.name)
            else:
                _extract_video(s.frames, n_frames, tmp / "images" / s.name, sizes[s.name], image_format, s.name)
            if s.masks is not None:
                _write_masks(masks[s.name], tmp / "masks" / s.name, sizes[s.name], s.name, s.masks_nonzero)
            if s.background is not None:
                (tmp / "background").mkdir(exist_ok=True)
                _write(tmp / "background" / f"{s.name}.png", _plate(s.background, s.name, sizes[s.name]))
        save_calibration(rig, tmp / "calibration.toml")
        (tmp / "sequence.toml").write_text(f"[sequence]\nname = {toml_string(name or trial or dst.name)}\n"
                                          f"fps = {toml_float(fps)}\nframes = {n_frames}\n", encoding="utf-8")
        for csv_path, target in ((init_joints, "init_joints.csv"), (truth_csv, "groundtruth.csv")):
            if csv_path is not None:
                shutil.copyfile(csv_path, tmp / target)
        if truth is not None:
            truth_frames, truth_joints = truth
            write_joints_csv(tmp / "groundtruth.csv", truth_joints, truth_frames)
        if initial is not None:
            write_joints_csv(tmp / "init_joints.csv", initial, [0])
        _install(tmp, dst, overwrite)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return open_sequence(dst)
