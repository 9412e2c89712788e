"""Sequence folders: open, validate, and stream multi-view frames; write them.

A sequence folder (DESIGN.md §4) holds one recording seen by V calibrated
cameras::

    SEQ/
      sequence.toml           [sequence] name = "walk", fps = 60.0, frames = 300
      calibration.toml        one table per camera (markerless.io.calibration) ...
      intri.yml, extri.yml    ... or EasyMocap's two files (calibration.toml wins if both are there)
      video/<cam>.mp4         one video per camera (.mp4, .avi or .mov) ...
      images/<cam>/000000.png ... or one image folder per camera (png or jpg)
      background/<cam>.png    optional empty-scene plate
      masks/<cam>/000000.png  optional foreground masks (0 background, 255 person)
      keypoints/<cam>/*.json  optional 2D keypoints per frame (markerless.io.keypoints)
      init_joints.csv         optional 15 joints at the first frame
      groundtruth.csv         optional, for evaluation only (never read here)

:func:`open_sequence` reads the two TOML files, finds each camera's frames and
checks everything that can be checked cheaply *before* any long work: that
every calibrated camera has its frames, that image sizes match the
calibration, that all cameras have the same number of frames, that no folder
is empty. Frames are then streamed, one frame per camera at a time, so a
ten-minute recording never sits in memory::

    seq = open_sequence("SEQ")
    for f, images in seq.iter_frames(start=0, stop=100):   # images (V, H, W, 3) BGR
        ...
    for f, masks in seq.iter_masks():                       # masks (V, H, W) bool
        ...

Cameras of one rig may differ in image size (DESIGN.md §4): each is streamed at
its own size, and a frame of such cameras is a list of V arrays ``(H_v, W_v, 3)``
instead of one ``(V, H, W, 3)`` array (index it per view either way).

Videos are decoded sequentially with :class:`cv2.VideoCapture`. A video that
ends before its announced length (an interrupted copy, a damaged file) does not
crash a run: iteration stops after the last frame every camera could deliver,
a :class:`SequenceWarning` names the camera and frame, and
:attr:`Sequence.truncated` records it.

Where masks are given, the tracker reads them instead of the images; with
``iter_masks(..., check_images=True)`` each camera's image file of the frame is
decoded too, and one that cannot be (or has the wrong size) gives a
:class:`SequenceWarning` naming the file and frame and is recorded in
:attr:`Sequence.damaged`, while the masks go on.

Keypoint files are indexed, not read, when the folder is opened: frame ``f`` of
a camera is the JSON file whose name ends in the number ``f``
(:func:`markerless.io.keypoints.keypoint_files`); frames without a file have no
detections. :meth:`Sequence.read_keypoints` reads one::

    det = seq.read_keypoints("C1", 12)      # Detections, or None without a file
    uv, conf = det.joints()                 # (Q, J, 2) pixels, (Q, J)

Image files are numbered from 0 (``000000.png``, ``000001.png``, ...): the file
number *is* the frame number used by ``groundtruth.csv`` and every output.

:class:`SequenceWriter` produces such a folder (the synthetic renderer uses
it): PNG images, optional masks and background plates, the TOML files, and the
paths where the caller writes ``init_joints.csv`` / ``groundtruth.csv``.
"""

from __future__ import annotations

import math
import re
import shutil
import tomllib
import warnings
from collections.abc import Iterator, Mapping, Sequence as SequenceOf
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np

from markerless.cameras import Rig
from markerless.errors import InputError, InputWarning, warn_input
from markerless.io.calibration import load_calibration, load_easymocap, save_calibration
from markerless.io.joints_csv import read_joints_csv, write_joints_csv
from markerless.io.keypoints import (
    Detections, KeypointLayout, keypoint_files, read_openpose_json, write_openpose_json,
)
from markerless.io.toml_text import toml_float, toml_string

__all__ = [
    "CameraFiles",
    "IMAGE_SUFFIXES",
    "Sequence",
    "SequenceWarning",
    "SequenceWriter",
    "VIDEO_SUFFIXES",
    "calibration_file",
    "open_sequence",
]

VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".avi", ".mov")
IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg")
_FRAME_FILE = re.compile(r"^(\d+)\.(png|jpe?g)$", re.IGNORECASE)
_DEFAULT_FPS = 60.0


class SequenceWarning(InputWarning):
    """A sequence could be used, but not all of it (e.g. a truncated video, a damaged image)."""


@dataclass(frozen=True)
class CameraFiles:
    """Where one camera's data lives in a sequence folder.

    Attributes
    ----------
    name:
        Camera name, as in ``calibration.toml``.
    size:
        ``(width, height)`` in pixels, from the calibration.
    n_frames:
        Frames available (for a video: the count its container announces).
    video:
        The video file, or None when the frames are an image folder.
    images:
        One file per frame (frame f is ``images[f]``); empty for a video.
    masks:
        One mask file per frame, or empty when the camera has no masks.
    background:
        The empty-scene plate, or None.
    keypoints:
        Frame -> OpenPose JSON file of ``keypoints/<camera>/``, in frame order;
        empty when the camera has no keypoint folder. Frames without a file
        are absent.
    """

    name: str
    size: tuple[int, int]
    n_frames: int
    video: Path | None = None
    images: tuple[Path, ...] = ()
    masks: tuple[Path, ...] = ()
    background: Path | None = None
    keypoints: Mapping[int, Path] = field(default_factory=dict)


# --------------------------------------------------------------------------- low-level readers


def _read_color(path: Path) -> np.ndarray | None:
    """An image file as (H, W, 3) uint8 BGR, or None when it cannot be decoded."""
    return cv2.imread(str(path), cv2.IMREAD_COLOR)


def _read_gray(path: Path) -> np.ndarray | None:
    """An image file as (H, W) uint8, or None when it cannot be decoded."""
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


def _check_size(
    image: np.ndarray, size: tuple[int, int], *, path: Path, camera: str, frame: int | None
) -> None:
    """Raise InputError unless ``image`` (H, W, ...) has the calibrated ``(width, height)``."""
    h, w = image.shape[:2]
    if (w, h) != tuple(size):
        raise InputError(
            f"image is {w}x{h} pixels, but calibration.toml says {size[0]}x{size[1]}",
            path=path, camera=camera, frame=frame,
        )


def _numbered_files(folder: Path, camera: str) -> tuple[Path, ...]:
    """The frame files ``000000.png, 000001.png, ...`` of a folder, in frame order.

    Raises InputError for an empty folder, a repeated number (``7.png`` and
    ``000007.jpg``) or a gap in the numbering; other files are ignored.
    """
    numbered: dict[int, Path] = {}
    for entry in folder.iterdir():
        match = _FRAME_FILE.match(entry.name)
        if match is None or not entry.is_file():
            continue
        number = int(match.group(1))
        if number in numbered:
            raise InputError(
                f"frame {number} has two files: {numbered[number].name} and {entry.name}",
                path=folder, camera=camera,
            )
        numbered[number] = entry
    if not numbered:
        raise InputError(
            "folder holds no frame images (expected 000000.png, 000001.png, ... or .jpg)",
            path=folder, camera=camera,
        )
    numbers = np.array(sorted(numbered))
    expected = np.arange(len(numbers))
    if not np.array_equal(numbers, expected):
        missing = int(expected[np.flatnonzero(numbers != expected)[0]])
        raise InputError(
            f"frame files must be numbered 0, 1, 2, ... without gaps; frame {missing} "
            f"(e.g. {missing:06d}.png) is missing",
            path=folder, camera=camera, frame=missing,
        )
    return tuple(numbered[n] for n in numbers.tolist())


def _video_info(path: Path, camera: str) -> tuple[int, tuple[int, int]]:
    """``(n_frames, (width, height))`` of a video, from its container."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise InputError(
                "cannot open the video (unknown codec, or the file is truncated "
                "and lost its index)",
                path=path, camera=camera,
            )
        size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if n <= 0:  # container does not say: count by decoding (rare, slow)
            n = 0
            while cap.grab():
                n += 1
    finally:
        cap.release()
    if n == 0:
        raise InputError("video holds no frames", path=path, camera=camera)
    return n, size


def _stream_video(path: Path, start: int, stop: int) -> Iterator[np.ndarray | None]:
    """Decode frames ``start .. stop-1`` sequentially; yields None once, then ends, on failure."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            yield None
            return
        if start > 0:
            cap.set(cv2.CAP_PROP_POS_FRAMES, start)
        for _ in range(start, stop):
            ok, image = cap.read()
            if not ok or image is None:
                yield None
                return
            yield image
    finally:
        cap.release()


def _stream_files(
    files: SequenceOf[Path], start: int, stop: int, gray: bool
) -> Iterator[np.ndarray | None]:
    """Read files ``start .. stop-1``; yields None once, then ends, for an unreadable file."""
    read = _read_gray if gray else _read_color
    for f in range(start, stop):
        image = read(files[f])
        yield image
        if image is None:
            return


# --------------------------------------------------------------------------- sequence


@dataclass
class Sequence:
    """An opened, validated sequence folder. Build it with :func:`open_sequence`.

    Attributes
    ----------
    root:
        The sequence folder.
    name, fps:
        From ``sequence.toml``.
    rig:
        The calibrated cameras (:class:`markerless.cameras.Rig`).
    n_frames:
        F, the number of frames every camera announces (trimmed to
        ``sequence.toml``'s ``frames`` when that is smaller).
    cameras:
        Per camera name, where its files are (in calibration order).
    init_joints_path, groundtruth_path:
        The optional joint CSV files, or None. Trackers never read the ground
        truth; only evaluation does.
    calibration_path:
        The calibration file read: ``calibration.toml``, or EasyMocap's ``extri.yml``
        (its ``intri.yml`` beside it).
    truncated:
        Filled while streaming: camera name -> first frame that could not be
        read (a truncated or damaged video or image). Empty when all is well.
    damaged:
        Filled by ``iter_masks(..., check_images=True)``: (camera, frame) -> the
        image file that could not be decoded or had the wrong size, although
        its mask could (the frame was streamed all the same).
    """

    root: Path
    name: str
    fps: float
    rig: Rig
    n_frames: int
    cameras: dict[str, CameraFiles]
    init_joints_path: Path | None = None
    groundtruth_path: Path | None = None
    truncated: dict[str, int] = field(default_factory=dict)
    calibration_path: Path | None = None
    damaged: dict[tuple[str, int], Path] = field(default_factory=dict)

    # ---------------------------------------------------------------- queries

    @property
    def camera_names(self) -> tuple[str, ...]:
        """Camera names, in calibration order."""
        return tuple(self.cameras)

    @property
    def complete(self) -> bool:
        """False once streaming found a frame that could not be read."""
        return not self.truncated

    @property
    def usable_frames(self) -> int:
        """Frames readable in every camera so far (``n_frames`` until a truncation is found)."""
        return min([self.n_frames, *self.truncated.values()])

    def image_size(self, camera: str) -> tuple[int, int]:
        """``(width, height)`` of a camera's images."""
        return self._camera(camera).size

    def has_masks(self, camera: str) -> bool:
        """True when ``masks/<camera>/`` holds precomputed foreground masks."""
        return bool(self._camera(camera).masks)

    def has_background(self, camera: str) -> bool:
        """True when ``background/<camera>.png`` exists."""
        return self._camera(camera).background is not None

    def has_keypoints(self, camera: str) -> bool:
        """True when ``keypoints/<camera>/`` holds keypoint files."""
        return bool(self._camera(camera).keypoints)

    # ---------------------------------------------------------------- single reads

    def read_frame(self, camera: str, frame: int) -> np.ndarray:
        """One image of one camera (random access).

        Returns
        -------
        image : (H, W, 3) uint8
            BGR, as OpenCV reads it.

        Raises
        ------
        InputError
            Unknown camera, frame out of range, or the frame cannot be read.
        """
        files = self._camera(camera)
        self._check_range(frame, frame + 1)
        if files.video is not None:
            stream = _stream_video(files.video, frame, frame + 1)
            image = next(stream)
            stream.close()  # releases the capture now
            path = files.video
        else:
            path = files.images[frame]
            image = _read_color(path)
        if image is None:
            raise InputError("cannot read this frame", path=path, camera=camera, frame=frame)
        _check_size(image, files.size, path=path, camera=camera, frame=frame)
        return image

    def read_mask(self, camera: str, frame: int) -> np.ndarray:
        """One precomputed mask.

        Returns
        -------
        mask : (H, W) bool
            True on the person (pixel value > 127).
        """
        files = self._camera(camera)
        if not files.masks:
            raise InputError("sequence has no masks for this camera", path=self.root, camera=camera)
        self._check_range(frame, frame + 1)
        path = files.masks[frame]
        mask = _read_gray(path)
        if mask is None:
            raise InputError("cannot read this mask", path=path, camera=camera, frame=frame)
        _check_size(mask, files.size, path=path, camera=camera, frame=frame)
        return mask > 127

    def read_background(self, camera: str) -> np.ndarray:
        """The empty-scene plate of one camera.

        Returns
        -------
        image : (H, W, 3) uint8
            BGR.
        """
        files = self._camera(camera)
        if files.background is None:
            raise InputError(
                f"no background plate (expected background/{camera}.png)",
                path=self.root, camera=camera,
            )
        image = _read_color(files.background)
        if image is None:
            raise InputError(
                "cannot read the background plate", path=files.background, camera=camera
            )
        _check_size(image, files.size, path=files.background, camera=camera, frame=None)
        return image

    def read_keypoints(
        self, camera: str, frame: int, layout: str | KeypointLayout | None = None
    ) -> Detections | None:
        """One camera's 2D keypoints at one frame.

        Parameters
        ----------
        camera, frame:
            Which.
        layout:
            The keypoints' layout or its name; by default told by their count
            (:func:`markerless.io.keypoints.read_openpose_json`).

        Returns
        -------
        Detections or None
            ``points (Q, B, 2)``, ``confidence (Q, B)``; None when the frame has
            no keypoint file.

        Raises
        ------
        InputError
            Unknown camera, a camera without ``keypoints/<camera>/``, a frame out
            of range, or a bad file (named, with the field).
        """
        files = self._camera(camera)
        if not files.keypoints:
            raise InputError(f"no keypoints/{camera}/ folder", path=self.root, camera=camera)
        self._check_range(frame, frame + 1)
        path = files.keypoints.get(frame)
        return None if path is None else read_openpose_json(path, layout)

    def read_init_joints(self) -> tuple[int, np.ndarray]:
        """The first row of ``init_joints.csv``.

        Returns
        -------
        frame:
            The frame the joints belong to.
        joints : (J, 3) float64
            The J = 15 joints in mm.
        """
        if self.init_joints_path is None:
            raise InputError("sequence has no init_joints.csv", path=self.root)
        frames, joints = read_joints_csv(self.init_joints_path)
        if len(frames) == 0:
            raise InputError("file has a header but no joint row", path=self.init_joints_path)
        return int(frames[0]), joints[0]

    # ---------------------------------------------------------------- streaming

    def frames(
        self, camera: str, start: int = 0, stop: int | None = None
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Stream one camera's images.

        Yields
        ------
        f : int
            Frame number.
        image : (H, W, 3) uint8
            BGR.
        """
        for f, images in self.iter_frames([camera], start, stop):
            yield f, images[0]

    def iter_frames(
        self,
        cameras: SequenceOf[str] | None = None,
        start: int = 0,
        stop: int | None = None,
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Stream frames ``start .. stop-1`` of several cameras, one frame at a time.

        Only one image per camera is in memory at once. If a camera cannot
        deliver a frame, iteration ends after the previous frame, a
        :class:`SequenceWarning` is issued and :attr:`truncated` records it.

        Parameters
        ----------
        cameras:
            V camera names (default: all, in calibration order).
        start, stop:
            Frame range (default: the whole sequence).

        Yields
        ------
        f : int
            Frame number.
        images : (V, H, W, 3) uint8
            BGR images of the V cameras; a list of V ``(H_v, W_v, 3)`` arrays when
            the cameras differ in image size.
        """
        yield from self._iterate(cameras, start, stop, masks=False)

    def iter_masks(
        self,
        cameras: SequenceOf[str] | None = None,
        start: int = 0,
        stop: int | None = None,
        check_images: bool = False,
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Stream precomputed masks like :meth:`iter_frames`.

        With ``check_images``, each camera's image of the frame (from an image
        folder; videos are not decoded) is decoded as well: one that cannot be,
        or has the wrong size, gives a :class:`SequenceWarning` naming the file
        and frame and is recorded in :attr:`damaged`; the masks go on.

        Yields
        ------
        f : int
            Frame number.
        masks : (V, H, W) bool
            True on the person; a list of V ``(H_v, W_v)`` arrays when the
            cameras differ in image size.
        """
        if not check_images:
            yield from self._iterate(cameras, start, stop, masks=True)
            return
        for f, masks, _ in self.iter_checked_masks(cameras, start, stop):
            yield f, masks

    def iter_checked_masks(
        self,
        cameras: SequenceOf[str] | None = None,
        start: int = 0,
        stop: int | None = None,
        colour: bool = False,
    ) -> Iterator[tuple[int, np.ndarray, list[np.ndarray | None]]]:
        """Stream precomputed masks like :meth:`iter_masks` with ``check_images``, and the images checked.

        Yields
        ------
        f : int
            Frame number.
        masks : (V, H, W) bool
            As :meth:`iter_masks`.
        images : V arrays (H_v, W_v) uint8, or (H_v, W_v, 3) BGR with ``colour``, or None
            Each camera's image of the frame, decoded in grey levels (enough to check it) or in
            colour (for a user of the image itself: :func:`markerless.observe.iter_observations`'s
            image edges); None where the camera has a video (not decoded) or the image is
            damaged (warned of and recorded in :attr:`damaged`).
        """
        selected = self._select(cameras)
        for f, masks in self._iterate(cameras, start, stop, masks=True):
            yield f, masks, [self._check_image(c, f, colour) if c.images else None for c in selected]

    def _check_image(self, c: CameraFiles, frame: int, colour: bool = False) -> np.ndarray | None:
        """Decode one image that the masks stand in for (in grey levels, or BGR with ``colour``); warn of, and
        record, a damaged one (None)."""
        path = c.images[frame]
        image = (_read_color if colour else _read_gray)(path)
        if image is not None and image.shape[1::-1] == tuple(c.size):
            return image
        self.damaged[c.name, frame] = path
        why = ("cannot read this image (truncated or damaged file)" if image is None else
               f"image is {image.shape[1]}x{image.shape[0]} pixels, but the calibration says {c.size[0]}x{c.size[1]}")
        warn_input(f"{why}; its mask is used, so the frame is kept", category=SequenceWarning, stacklevel=4,
                   path=path, camera=c.name, frame=frame)
        return None

    # ---------------------------------------------------------------- helpers

    def _camera(self, camera: str) -> CameraFiles:
        try:
            return self.cameras[camera]
        except KeyError:
            raise InputError(
                f"no such camera; calibration.toml has {list(self.cameras)}",
                path=self.root, camera=camera,
            ) from None

    def _check_range(self, start: int, stop: int) -> None:
        if not 0 <= start <= stop <= self.n_frames:
            raise InputError(
                f"frame range {start}..{stop} is outside the sequence's 0..{self.n_frames}",
                path=self.root, field="frames",
            )

    def _select(self, cameras: SequenceOf[str] | None) -> list[CameraFiles]:
        names = self.camera_names if cameras is None else tuple(cameras)
        if not names:
            raise InputError("no cameras selected", path=self.root, field="cameras")
        return [self._camera(name) for name in names]

    def _iterate(
        self,
        cameras: SequenceOf[str] | None,
        start: int,
        stop: int | None,
        *,
        masks: bool,
    ) -> Iterator[tuple[int, np.ndarray]]:
        selected = self._select(cameras)
        stop = self.n_frames if stop is None else stop
        self._check_range(start, stop)
        if masks:
            for files in selected:
                if not files.masks:
                    raise InputError(
                        f"no masks/{files.name}/ folder", path=self.root, camera=files.name
                    )
        one_size = len({c.size for c in selected}) == 1
        streams = [
            _stream_files(c.masks, start, stop, gray=True)
            if masks
            else (
                _stream_video(c.video, start, stop)
                if c.video is not None
                else _stream_files(c.images, start, stop, gray=False)
            )
            for c in selected
        ]
        try:
            for f in range(start, stop):
                views = [next(stream) for stream in streams]
                failed = [c for c, image in zip(selected, views) if image is None]
                if failed:
                    self._report_truncation(failed, f, masks)
                    return
                for c, image in zip(selected, views):
                    path = c.masks[f] if masks else (c.video or c.images[f])
                    _check_size(image, c.size, path=path, camera=c.name, frame=f)
                if masks:
                    views = [view > 127 for view in views]
                yield f, np.stack(views) if one_size else views
        finally:
            for stream in streams:
                stream.close()

    def _report_truncation(self, failed: list[CameraFiles], frame: int, masks: bool) -> None:
        for c in failed:
            self.truncated[c.name] = min(frame, self.truncated.get(c.name, frame))
            what = (
                c.masks[frame] if masks else (c.video if c.video is not None else c.images[frame])
            )
            last = "no frame was read" if frame == 0 else f"stopping after frame {frame - 1}"
            warnings.warn(
                f"camera {c.name!r}: cannot read frame {frame} of {self.n_frames} from {what} "
                f"(truncated or damaged file); {last}",
                SequenceWarning,
                stacklevel=4,
            )


# --------------------------------------------------------------------------- opening


def _read_sequence_toml(root: Path) -> tuple[str, float, int | None]:
    """``(name, fps, frames or None)`` from ``sequence.toml`` (defaults when the file is absent)."""
    path = root / "sequence.toml"
    if not path.exists():
        return root.name, _DEFAULT_FPS, None
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:  # TOMLDecodeError, UnicodeDecodeError, huge integers
        raise InputError(f"not valid TOML ({exc})", path=path) from None
    table = data.get("sequence")
    if not isinstance(table, dict):
        raise InputError("missing [sequence] table", path=path, field="sequence")
    name = table.get("name", root.name)
    if not isinstance(name, str) or not name:
        raise InputError(f"name must be a non-empty string, got {name!r}", path=path, field="name")
    fps = table.get("fps", _DEFAULT_FPS)
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (
        math.isfinite(fps) and fps > 0
    ):
        raise InputError(f"fps must be a positive number, got {fps!r}", path=path, field="fps")
    frames = table.get("frames")
    bad_type = isinstance(frames, bool) or not isinstance(frames, int)
    if frames is not None and (bad_type or frames < 1):
        raise InputError(
            f"frames must be a positive integer, got {frames!r}", path=path, field="frames"
        )
    return name, float(fps), frames


def _find_one(folder: Path, camera: str, suffixes: tuple[str, ...], what: str) -> Path | None:
    """The file ``folder/<camera><suffix>`` (one of ``suffixes``), or None if there is none.

    ``what`` names the files, plural, in the error raised when several exist.
    """
    found = [folder / f"{camera}{s}" for s in suffixes]
    found = [p for p in found if p.is_file()]
    if len(found) > 1:
        raise InputError(
            f"several {what} for one camera: {[p.name for p in found]}; keep one",
            path=folder, camera=camera,
        )
    return found[0] if found else None


def _listing(folder: Path, *, dirs: bool) -> list[str]:
    """Camera-like names in a folder: sub-folder names, or video file stems."""
    if not folder.is_dir():
        return []
    if dirs:
        return sorted(p.name for p in folder.iterdir() if p.is_dir())
    return sorted(p.stem for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)


def _discover_camera(root: Path, camera: str, size: tuple[int, int]) -> CameraFiles:
    """Find and check one camera's frames, masks and background plate."""
    video = _find_one(root / "video", camera, VIDEO_SUFFIXES, "videos")
    image_dir = root / "images" / camera
    has_images = image_dir.is_dir()
    if video is not None and has_images:
        raise InputError(
            f"both {video.relative_to(root)} and images/{camera}/ exist; keep one",
            path=root, camera=camera,
        )
    if video is None and not has_images:
        raise InputError(
            f"no video/{camera}.mp4 (or .avi/.mov) and no images/{camera}/ folder; "
            f"found image folders {_listing(root / 'images', dirs=True)} and videos "
            f"{_listing(root / 'video', dirs=False)}",
            path=root, camera=camera,
        )
    images: tuple[Path, ...] = ()
    if video is not None:
        n_frames, video_size = _video_info(video, camera)
        if video_size != tuple(size):
            raise InputError(
                f"video is {video_size[0]}x{video_size[1]} pixels, but calibration.toml "
                f"says {size[0]}x{size[1]}",
                path=video, camera=camera, frame=0,
            )
    else:
        images = _numbered_files(image_dir, camera)
        n_frames = len(images)
        first = _read_color(images[0])
        if first is None:
            raise InputError("cannot read this image", path=images[0], camera=camera, frame=0)
        _check_size(first, size, path=images[0], camera=camera, frame=0)

    masks: tuple[Path, ...] = ()
    mask_dir = root / "masks" / camera
    if mask_dir.is_dir():
        masks = _numbered_files(mask_dir, camera)
        if len(masks) != n_frames:
            raise InputError(
                f"{len(masks)} masks, but the camera has {n_frames} frames",
                path=mask_dir, camera=camera,
            )
        first = _read_gray(masks[0])
        if first is None:
            raise InputError("cannot read this mask", path=masks[0], camera=camera, frame=0)
        _check_size(first, size, path=masks[0], camera=camera, frame=0)

    background = _find_one(root / "background", camera, IMAGE_SUFFIXES, "background plates")
    if background is not None:
        plate = _read_color(background)
        if plate is None:
            raise InputError("cannot read the background plate", path=background, camera=camera)
        _check_size(plate, size, path=background, camera=camera, frame=None)

    keypoint_dir = root / "keypoints" / camera
    keypoints = keypoint_files(keypoint_dir, camera) if keypoint_dir.is_dir() else {}

    return CameraFiles(
        name=camera, size=tuple(size), n_frames=n_frames, video=video,
        images=images, masks=masks, background=background, keypoints=keypoints,
    )


def open_sequence(path: str | Path) -> Sequence:
    """Open a sequence folder and validate it.

    Parameters
    ----------
    path:
        The sequence folder (DESIGN.md §4).

    Returns
    -------
    Sequence
        With every camera's files found and checked.

    Raises
    ------
    InputError
        Missing folder or calibration, a calibrated camera without frames, an
        image of the wrong size, an empty or gapped frame folder, cameras with
        different frame counts, a ``frames`` count larger than the data, a
        keypoint folder of an unknown camera, an empty keypoint folder or two
        keypoint files of one frame.
        The message names the file, camera, frame and field.
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError("sequence folder not found", path=root)
    name, fps, declared = _read_sequence_toml(root)
    calibration = calibration_file(root)
    if calibration.name == "calibration.toml":
        rig = load_calibration(calibration)
    else:
        rig = load_easymocap(root / "intri.yml", calibration, fallback_size=lambda cam: _frame_size(root, cam))

    cameras = {
        cam.name: _discover_camera(root, cam.name, (int(cam.size[0]), int(cam.size[1])))
        for cam in rig
    }
    counts = {c.name: c.n_frames for c in cameras.values()}
    if len(set(counts.values())) > 1:
        listing = ", ".join(f"{cam}: {n}" for cam, n in counts.items())
        raise InputError(f"cameras have different frame counts ({listing})", path=root)
    n_frames = next(iter(counts.values()))
    if declared is not None:
        if declared > n_frames:
            raise InputError(
                f"frames = {declared}, but the cameras have only {n_frames}",
                path=root / "sequence.toml", field="frames",
            )
        n_frames = declared

    for folder, dirs in (("images", True), ("masks", True), ("video", False)):
        extra = sorted(set(_listing(root / folder, dirs=dirs)) - set(cameras))
        if extra:
            warnings.warn(
                f"{root / folder}: {extra} not in calibration.toml; ignored",
                SequenceWarning,
                stacklevel=2,
            )
    # Keypoints of an unknown camera are refused, not ignored: a misnamed folder
    # (Pose2Sim's "cam01_json") would otherwise silently leave a camera without them.
    extra = sorted(set(_listing(root / "keypoints", dirs=True)) - set(cameras))
    if extra:
        raise InputError(
            f"keypoint folders {extra} name no camera of calibration.toml "
            f"({list(cameras)}); name each folder keypoints/<camera>/",
            path=root / "keypoints",
        )

    init = root / "init_joints.csv"
    truth = root / "groundtruth.csv"
    return Sequence(
        root=root, name=name, fps=fps, rig=rig, n_frames=n_frames, cameras=cameras,
        init_joints_path=init if init.is_file() else None,
        groundtruth_path=truth if truth.is_file() else None,
        calibration_path=calibration,
    )


def calibration_file(root: str | Path) -> Path:
    """The calibration of a sequence folder: ``calibration.toml``, else EasyMocap's ``extri.yml``.

    ``calibration.toml`` wins when both are there. EasyMocap's calibration is two
    files, ``intri.yml`` (intrinsics) and ``extri.yml`` (extrinsics, metres); the
    path returned is ``extri.yml``, ``intri.yml`` is beside it.

    Raises
    ------
    InputError
        Neither is there, or only one of EasyMocap's two files.
    """
    root = Path(root)
    if (root / "calibration.toml").is_file():
        return root / "calibration.toml"
    intri, extri = (root / "intri.yml").is_file(), (root / "extri.yml").is_file()
    if intri and extri:
        return root / "extri.yml"
    if intri or extri:
        have, lack = ("intri.yml", "extri.yml") if intri else ("extri.yml", "intri.yml")
        raise InputError(f"{have} without {lack}: an EasyMocap calibration is both files "
                         "(or write calibration.toml)", path=root)
    raise InputError("missing calibration.toml (or EasyMocap's intri.yml and extri.yml)", path=root)


def _frame_size(root: Path, camera: str) -> tuple[int, int] | None:
    """``(width, height)`` of a camera's first frame (its video, or ``images/<camera>/``), or None without frames."""
    video = _find_one(root / "video", camera, VIDEO_SUFFIXES, "videos")
    if video is not None:
        return _video_info(video, camera)[1]
    folder = root / "images" / camera
    if not folder.is_dir():
        return None
    first = _read_color(_numbered_files(folder, camera)[0])
    return None if first is None else (first.shape[1], first.shape[0])


# --------------------------------------------------------------------------- writing


def _write_image(path: Path, image: np.ndarray) -> None:
    """Write an image; the suffix picks PNG or JPEG (quality 95)."""
    params = [cv2.IMWRITE_JPEG_QUALITY, 95] if path.suffix == ".jpg" else []
    if not cv2.imwrite(str(path), image, params):
        raise OSError(f"{path}: could not write the image")


class SequenceWriter:
    """Write a sequence folder frame by frame (PNG images, optional masks).

    Parameters
    ----------
    path:
        The folder to create.
    rig:
        The cameras; written to ``calibration.toml``.
    name, fps:
        Written to ``sequence.toml``.
    overwrite:
        Replace the ``images/``, ``masks/``, ``background/`` and ``keypoints/``
        folders of an existing sequence (default False: refuse, so stale frames
        never mix in).
    image_format:
        "png" (lossless) or "jpg" (JPEG quality 95: about a tenth of the size
        for noisy camera images). Masks and plates are always PNG.

    Examples
    --------
    >>> with SequenceWriter("SEQ", rig, "walk", fps=60.0) as out:   # doctest: +SKIP
    ...     out.write_background(plates)                  # (V, H, W, 3)
    ...     for f in range(F):
    ...         out.write_frame(f, images[f], masks[f])   # (V, H, W, 3), (V, H, W)
    ...     out.write_groundtruth(joints)                 # (F, 15, 3)
    ...     out.write_init_joints(joints[0])
    """

    def __init__(
        self, path: str | Path, rig: Rig, name: str, fps: float = _DEFAULT_FPS,
        *, overwrite: bool = False, image_format: str = "png",
    ) -> None:
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be positive, got {fps!r}")
        if image_format not in ("png", "jpg"):
            raise ValueError(f"image_format must be 'png' or 'jpg', got {image_format!r}")
        self.image_format = image_format
        self.root = Path(path)
        self.rig = rig
        self.name = name
        self.fps = float(fps)
        self.camera_names = tuple(cam.name for cam in rig)
        self._sizes = [(int(cam.size[0]), int(cam.size[1])) for cam in rig]
        self.n_written = 0
        self._with_masks: bool | None = None
        owned = [self.root / d for d in ("images", "masks", "background", "keypoints")]
        if any(d.exists() for d in owned):
            if not overwrite:
                raise FileExistsError(
                    f"{self.root} already holds a sequence; pass overwrite=True to replace it"
                )
            for d in owned:
                if d.exists():
                    shutil.rmtree(d)
        for cam in self.camera_names:
            (self.root / "images" / cam).mkdir(parents=True, exist_ok=True)
        save_calibration(rig, self.root / "calibration.toml")
        self._write_sequence_toml(frames=None)

    @property
    def init_joints_path(self) -> Path:
        """Where ``init_joints.csv`` goes."""
        return self.root / "init_joints.csv"

    @property
    def groundtruth_path(self) -> Path:
        """Where ``groundtruth.csv`` goes."""
        return self.root / "groundtruth.csv"

    def _write_sequence_toml(self, frames: int | None) -> None:
        lines = [
            "[sequence]",
            f"name = {toml_string(self.name)}",
            f"fps = {toml_float(self.fps)}",
        ]
        if frames is not None:
            lines.append(f"frames = {frames}")
        (self.root / "sequence.toml").write_text("\n".join(lines) + "\n", encoding="utf-8")

    def _check_views(self, arrays: np.ndarray | SequenceOf[np.ndarray], what: str,
                     channels: int | None) -> list[np.ndarray]:
        views = list(arrays)
        if len(views) != len(self._sizes):
            raise ValueError(f"{what}: {len(views)} views given, the rig has {len(self._sizes)}")
        for cam, (w, h), view in zip(self.camera_names, self._sizes, views):
            expected = (h, w) if channels is None else (h, w, channels)
            if view.shape != expected:
                raise ValueError(f"{what}: camera {cam!r} needs shape {expected}, got {view.shape}")
        return views

    def write_frame(
        self,
        f: int,
        images: np.ndarray | SequenceOf[np.ndarray],
        masks: np.ndarray | SequenceOf[np.ndarray] | None = None,
    ) -> None:
        """Write frame ``f`` (frames must come in order 0, 1, 2, ...).

        Parameters
        ----------
        f:
            Frame number; must equal the number of frames written so far.
        images : (V, H, W, 3) uint8
            BGR image per camera (a list of per-camera arrays is fine when
            camera sizes differ).
        masks : (V, H, W) bool, optional
            Foreground per camera; give it for every frame or for none.
        """
        if f != self.n_written:
            raise ValueError(f"frame {f} written out of order; expected frame {self.n_written}")
        with_masks = masks is not None
        if self._with_masks is not None and with_masks != self._with_masks:
            raise ValueError("masks must be given for every frame or for none")
        image_views = self._check_views(images, "images", channels=3)
        mask_views = self._check_views(masks, "masks", channels=None) if with_masks else []
        for cam, image in zip(self.camera_names, image_views):
            _write_image(self.root / "images" / cam / f"{f:06d}.{self.image_format}", np.asarray(image, np.uint8))
        for cam, mask in zip(self.camera_names, mask_views):
            folder = self.root / "masks" / cam
            folder.mkdir(parents=True, exist_ok=True)
            values = np.where(np.asarray(mask, dtype=bool), 255, 0).astype(np.uint8)
            _write_image(folder / f"{f:06d}.png", values)
        self._with_masks = with_masks
        self.n_written += 1

    def write_background(self, images: np.ndarray | SequenceOf[np.ndarray]) -> None:
        """Write the empty-scene plates.

        Parameters
        ----------
        images : (V, H, W, 3) uint8
            BGR plate per camera.
        """
        folder = self.root / "background"
        folder.mkdir(parents=True, exist_ok=True)
        for cam, image in zip(self.camera_names, self._check_views(images, "background", 3)):
            _write_image(folder / f"{cam}.png", np.asarray(image, np.uint8))

    def write_keypoints(self, camera: str, frame: int, points: np.ndarray,
                        confidence: np.ndarray) -> Path:
        """Write one camera's 2D keypoints at one frame, as OpenPose names them.

        Parameters
        ----------
        camera:
            A camera of the rig.
        frame:
            The frame (any order; frames without keypoints may be skipped).
        points : (Q, B, 2) float
            Q people × B keypoints of a known layout, px; NaN where missing.
        confidence : (Q, B) float
            0 where missing.

        Returns
        -------
        Path
            ``keypoints/<camera>/<camera>_<frame:012d>_keypoints.json``.
        """
        if camera not in self.camera_names:
            raise ValueError(f"no camera {camera!r} in the rig {list(self.camera_names)}")
        folder = self.root / "keypoints" / camera
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{camera}_{int(frame):012d}_keypoints.json"
        write_openpose_json(path, points, confidence)
        return path

    def write_init_joints(self, joints: np.ndarray, frame: int = 0) -> None:
        """Write ``init_joints.csv``: joints (J, 3) in mm at ``frame``."""
        write_joints_csv(self.init_joints_path, np.asarray(joints)[None], [frame])

    def write_groundtruth(self, joints: np.ndarray, frames: SequenceOf[int] | None = None) -> None:
        """Write ``groundtruth.csv``: joints (F, J, 3) in mm."""
        write_joints_csv(self.groundtruth_path, joints, frames)

    def close(self) -> None:
        """Record the number of frames written in ``sequence.toml``."""
        self._write_sequence_toml(frames=self.n_written if self.n_written else None)

    def __enter__(self) -> SequenceWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
