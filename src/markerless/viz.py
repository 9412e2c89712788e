"""Overlay videos: the tracked body drawn over every camera's images.

A tracking run (``markerless track SEQ --out OUT``) is easiest to judge by eye:
the estimated body model drawn over the images it was fitted to. This module
draws, for every frame and camera,

- the **model outline**: the projected outline of each truncated cone
  (:func:`markerless.outline.outline_polygons`), the shape the likelihood
  compares with the image;
- the **estimated joints**: the 15 evaluation joints and the bones between
  them (:data:`BONES`);
- the **ground truth** joints, when the sequence has ``groundtruth.csv``, in
  another colour, so that an error shows as two skeletons drifting apart;
- a label with the camera, the frame number and the frame's 3D error (mean
  distance over the 15 joints, DESIGN.md §3).

Colours (:data:`PALETTE`) are shared with the HTML report
(:mod:`markerless.report`): outline sky blue, estimate orange, ground truth
magenta.

Usage::

    run = load_run("OUT")                       # track.npz, run.toml, metrics.json
    seq = open_sequence("SEQ")
    paths = write_overlays("OUT", seq, run)     # OUT/overlay/<cam>.mp4 + mosaic.mp4
    frames = write_mosaic("mosaic.mp4", run, seq, width=720)   # every frame, one video
    stills = overlay_stills(run, seq, n=36)     # [(frame, JPEG bytes), ...]

:func:`write_overlays` streams: images are read one frame at a time
(:meth:`markerless.io.sequence.Sequence.frames`), the model's image geometry is
computed for chunks of frames at once (vectorised over frames, parts and
views), and every drawn frame goes straight to the video encoder, so memory
does not grow with the length of the recording. The mosaic tiles the V views
on a grid of ⌈√V⌉ columns (2 × 2 for four cameras).

The videos are H.264 (x264, yuv420p, index at the front), which browsers
play, written by the ffmpeg that the ``imageio-ffmpeg`` wheel carries;
OpenCV's wheels write only MPEG-4 Part 2 (``mp4v``), which they do not.

Drawing is done with OpenCV's anti-aliased primitives at 4 bits of sub-pixel
precision. Parts and joints behind a camera are left out.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Sequence as SequenceOf
from dataclasses import dataclass
from pathlib import Path

import cv2
import imageio_ffmpeg
import numpy as np

from markerless.body import BodyModel, joint_positions
from markerless.cameras import Rig
from markerless.errors import InputError
from markerless.io.run import TrackedRun, ground_truth, load_run, run_sequence
from markerless.io.sequence import Sequence
from markerless.joints import JOINT_INDEX
from markerless.outline import OUTLINE_LAYOUT, SampleLayout, outline_polygons, project_parts

__all__ = [
    "BONES",
    "OverlayGeometry",
    "PALETTE",
    "Palette",
    "draw_overlay",
    "frame_label",
    "iter_overlays",
    "overlay_geometry",
    "overlay_stills",
    "tile_views",
    "write_mosaic",
    "write_overlays",
]


def _bones(*pairs: tuple[str, str]) -> tuple[tuple[int, int], ...]:
    return tuple((JOINT_INDEX[a], JOINT_INDEX[b]) for a, b in pairs)


BONES: tuple[tuple[int, int], ...] = _bones(
    ("pelvis", "neck"), ("neck", "head"),
    ("neck", "l_shoulder"), ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"),
    ("neck", "r_shoulder"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"),
    ("pelvis", "l_hip"), ("l_hip", "l_knee"), ("l_knee", "l_ankle"),
    ("pelvis", "r_hip"), ("r_hip", "r_knee"), ("r_knee", "r_ankle"),
)
"""The skeleton drawn between the 15 joints: (parent, child) indices into JOINT_NAMES."""


@dataclass(frozen=True)
class Palette:
    """Drawing colours as RGB triples (0-255); :meth:`bgr` gives OpenCV's order."""

    outline: tuple[int, int, int] = (64, 196, 255)
    estimate: tuple[int, int, int] = (255, 150, 20)
    truth: tuple[int, int, int] = (235, 40, 220)
    text: tuple[int, int, int] = (255, 255, 255)
    shade: tuple[int, int, int] = (20, 20, 20)

    def bgr(self, name: str) -> tuple[int, int, int]:
        r, g, b = getattr(self, name)
        return (b, g, r)

    def hex(self, name: str) -> str:
        """CSS colour, e.g. ``"#ff9614"``."""
        return "#{:02x}{:02x}{:02x}".format(*getattr(self, name))


PALETTE = Palette()
"""The colours of the overlay videos and of the HTML report."""


def _views_rig(run: TrackedRun, seq: Sequence) -> Rig:
    """The rig of the cameras the run used (all of the sequence's when the run names none)."""
    views = run.views or seq.camera_names
    for name in views:
        if name not in seq.camera_names:
            raise InputError(f"the run used this camera, the sequence has {list(seq.camera_names)}",
                             path=seq.root, camera=name)
    return seq.rig.subset(views)


# --------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class OverlayGeometry:
    """What is drawn, in pixels, for F frames in V views (NaN where behind a camera).

    Attributes
    ----------
    polygons : (V, F, K, P, 2)
        Closed outline of every part.
    joints2d : (V, F, J, 2)
        Projected estimated joints.
    truth2d : (V, F, J, 2) or None
        Projected ground-truth joints (NaN for frames without ground truth).
    error_mm : (F,) or None
        3D error per frame: mean Euclidean distance over the J joints, mm.
    """

    polygons: np.ndarray
    joints2d: np.ndarray
    truth2d: np.ndarray | None
    error_mm: np.ndarray | None


def _project_visible(rig: Rig, X: np.ndarray) -> np.ndarray:
    """World points (..., 3) -> pixels (V, ..., 2), NaN where a point is not in front of a camera."""
    uv = rig.project(X)
    return np.where((rig.depth(X) > 0)[..., None], uv, np.nan)


def overlay_geometry(
    model: BodyModel,
    states: np.ndarray,
    rig: Rig,
    joints3d: np.ndarray | None = None,
    truth: np.ndarray | None = None,
    layout: SampleLayout = OUTLINE_LAYOUT,
) -> OverlayGeometry:
    """Image geometry of F estimated states in every view, vectorised over frames, parts and views.

    Parameters
    ----------
    model:
        The subject's body model.
    states : (F, D)
        Estimated states.
    rig:
        The V cameras.
    joints3d : (F, J, 3), optional
        Estimated joints in mm (default: :func:`joint_positions` of ``states``).
    truth : (F, J, 3), optional
        Ground-truth joints in mm (NaN rows allowed).
    layout:
        Outline sampling (default: the dense drawing layout).
    """
    states = np.atleast_2d(np.asarray(states, float))
    joints3d = joint_positions(model, states) if joints3d is None else np.asarray(joints3d, float)
    proj = project_parts(model, states, rig, layout)
    polygons = outline_polygons(proj)  # (V, F, K, P, 2)
    polygons = np.where((proj.depth > 0)[..., None, None], polygons, np.nan)
    truth2d, error = None, None
    if truth is not None:
        truth = np.asarray(truth, float)
        truth2d = _project_visible(rig, truth)
        error = np.linalg.norm(joints3d - truth, axis=-1).mean(axis=-1)
    return OverlayGeometry(polygons=polygons, joints2d=_project_visible(rig, joints3d),
                           truth2d=truth2d, error_mm=error)


# --------------------------------------------------------------------------- drawing

_SHIFT = 4  # sub-pixel bits of cv2's fixed-point coordinates
_BOUND = 1 << 15  # pixel coordinates are clipped to ±this before fixed-point conversion


def _fixed(points: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) float -> int32 fixed point with :data:`_SHIFT` fractional bits."""
    return np.round(np.clip(points, -_BOUND, _BOUND) * (1 << _SHIFT)).astype(np.int32)


def _skeleton(image: np.ndarray, joints2d: np.ndarray, colour: tuple[int, int, int],
              thickness: int, radius: int) -> None:
    """Draw bones and joints (J, 2) in place; joints that are not finite are left out."""
    joints2d = np.asarray(joints2d, float)
    segments = joints2d[np.array(BONES)]  # (B, 2, 2)
    ok = np.isfinite(segments).all(axis=(1, 2))
    if ok.any():
        cv2.polylines(image, list(_fixed(segments[ok])), False, colour, thickness, cv2.LINE_AA, _SHIFT)
    for point in _fixed(joints2d[np.isfinite(joints2d).all(axis=1)]):  # J = 15 circles, not a hot path
        cv2.circle(image, tuple(int(c) for c in point), radius << _SHIFT, colour, -1, cv2.LINE_AA, _SHIFT)


def _text_box(image: np.ndarray, text: str, origin: tuple[int, int], scale: float, thickness: int,
              colour: tuple[int, int, int], palette: Palette) -> int:
    """Write ``text`` on a dark box with its top-left corner at ``origin``; returns the box height."""
    font = cv2.FONT_HERSHEY_SIMPLEX
    (w, h), base = cv2.getTextSize(text, font, scale, thickness)
    pad = max(2, h // 3)
    x, y = origin
    cv2.rectangle(image, (x, y), (x + w + 2 * pad, y + h + base + 2 * pad), palette.bgr("shade"), -1)
    cv2.putText(image, text, (x + pad, y + pad + h), font, scale, colour, thickness, cv2.LINE_AA)
    return h + base + 2 * pad


def draw_overlay(
    image: np.ndarray,
    polygons: np.ndarray,
    joints2d: np.ndarray,
    truth2d: np.ndarray | None = None,
    text: str = "",
    *,
    palette: Palette = PALETTE,
    legend: bool = True,
) -> np.ndarray:
    """Draw one view's estimate (and ground truth) over its image.

    Parameters
    ----------
    image : (H, W, 3) uint8
        BGR image; not modified.
    polygons : (K, P, 2)
        Outline of every part in pixels; parts with a non-finite point are skipped.
    joints2d : (J, 2)
        Estimated joints in pixels (non-finite: not drawn).
    truth2d : (J, 2), optional
        Ground-truth joints in pixels, drawn under the estimate.
    text:
        Label written at the top left (e.g. :func:`frame_label`).
    palette:
        Colours.
    legend:
        Write a small colour key at the bottom left.

    Returns
    -------
    (H, W, 3) uint8
        A drawn copy of ``image``.
    """
    image = np.array(image, dtype=np.uint8, copy=True)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) BGR image, got shape {image.shape}")
    H = image.shape[0]
    unit = max(1, round(H / 240))  # line width that stays visible on large images
    polygons = np.asarray(polygons, float)
    ok = np.isfinite(polygons).all(axis=(1, 2))
    if ok.any():
        cv2.polylines(image, list(_fixed(polygons[ok])), True, palette.bgr("outline"), unit, cv2.LINE_AA, _SHIFT)
    if truth2d is not None:
        _skeleton(image, truth2d, palette.bgr("truth"), unit, unit + 1)
    _skeleton(image, joints2d, palette.bgr("estimate"), unit + 1, unit + 2)
    scale = max(0.35, 0.6 * H / 480)  # font scale: legible from 120 px to 1080 px high
    thick = max(1, round(H / 480))
    if text:
        _text_box(image, text, (4 * unit, 4 * unit), scale, thick, palette.bgr("text"), palette)
    if legend:
        items = [("model", "outline"), ("estimate", "estimate")] + ([("truth", "truth")] if truth2d is not None else [])
        small = 0.8 * scale
        (_, h), base = cv2.getTextSize("Ag", cv2.FONT_HERSHEY_SIMPLEX, small, thick)
        y = H - 4 * unit - (h + base + 2 * max(2, h // 3))
        x = 4 * unit
        for word, colour in items:
            (w, _), _ = cv2.getTextSize(word, cv2.FONT_HERSHEY_SIMPLEX, small, thick)
            _text_box(image, word, (x, y), small, thick, palette.bgr(colour), palette)
            x += w + 2 * max(2, h // 3) + 2 * unit
    return image


def frame_label(camera: str, frame: int, error_mm: float | None) -> str:
    """The overlay's caption, e.g. ``"C1  frame 12  3D error 41.3 mm"``."""
    err = "n/a" if error_mm is None or not math.isfinite(error_mm) else f"{error_mm:.1f} mm"
    return f"{camera}  frame {frame}  3D error {err}"


def tile_views(images: SequenceOf[np.ndarray], columns: int | None = None, width: int | None = None) -> np.ndarray:
    """Tile V images side by side on a grid (2 × 2 for four views).

    Parameters
    ----------
    images : V arrays (H_v, W_v, 3) uint8
        Every view is resized to the first view's size.
    columns:
        Grid columns (default ⌈√V⌉).
    width:
        Resize the mosaic to this width (height follows; both rounded to even
        numbers, which video codecs prefer). Default: no resizing.

    Returns
    -------
    (rows·H, columns·W, 3) uint8
        Empty grid cells are black.
    """
    images = list(images)
    if not images:
        raise ValueError("no images to tile")
    V = len(images)
    cols = columns or math.ceil(math.sqrt(V))
    rows = math.ceil(V / cols)
    H, W = images[0].shape[:2]
    grid = np.zeros((rows * H, cols * W, 3), np.uint8)
    for i, img in enumerate(images):  # V tiles
        if img.shape[:2] != (H, W):
            img = cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA)
        r, c = divmod(i, cols)
        grid[r * H:(r + 1) * H, c * W:(c + 1) * W] = img
    if width is not None:
        w = max(2, int(width) // 2 * 2)
        h = max(2, round(grid.shape[0] * w / grid.shape[1] / 2) * 2)
        grid = cv2.resize(grid, (w, h), interpolation=cv2.INTER_AREA)
    return grid


# --------------------------------------------------------------------------- streaming


def _image_stream(seq: Sequence, views: SequenceOf[str], frames: np.ndarray) -> Iterator[tuple[int, list[np.ndarray]]]:
    """The V images of each requested frame, one frame in memory at a time.

    A contiguous range is streamed (sequential decoding); scattered frames are
    read one by one (random access).
    """
    if len(frames) == 0:
        return
    start, stop = int(frames[0]), int(frames[-1]) + 1
    if np.array_equal(frames, np.arange(start, stop)):
        streams = [seq.frames(cam, start, stop) for cam in views]
        try:
            for items in zip(*streams):
                yield items[0][0], [image for _, image in items]
        finally:
            for s in streams:
                s.close()
    else:
        for f in frames.tolist():
            yield f, [seq.read_frame(cam, f) for cam in views]


def iter_overlays(
    run: TrackedRun,
    seq: Sequence,
    rows: np.ndarray | None = None,
    truth: np.ndarray | None = None,
    *,
    chunk: int = 64,
    palette: Palette = PALETTE,
) -> Iterator[tuple[int, list[np.ndarray]]]:
    """Yield ``(frame, [V drawn images])`` for the run's frames, streaming.

    Parameters
    ----------
    run, seq:
        The run and its sequence (the cameras are the run's views).
    rows : (F',) int, optional
        Which of the run's frames (indices into ``run.frames``, increasing);
        default all of them.
    truth : (F, J, 3), optional
        Ground truth aligned with ``run.frames`` (:func:`ground_truth`).
    chunk:
        Frames whose geometry is computed in one vectorised call.

    Yields
    ------
    frame : int
        Frame number.
    images : list of V (H, W, 3) uint8
        The drawn BGR images, in view order.
    """
    rig = _views_rig(run, seq)
    rows = np.arange(run.n_frames) if rows is None else np.asarray(rows, np.int64)
    if len(rows) and (np.any(np.diff(rows) <= 0) or rows[0] < 0 or rows[-1] >= run.n_frames):
        raise ValueError("rows must be increasing indices into run.frames")
    stream = _image_stream(seq, rig.names, run.frames[rows])
    try:
        for lo in range(0, len(rows), chunk):
            sel = rows[lo:lo + chunk]
            geo = overlay_geometry(run.model, run.states[sel], rig, run.joints3d[sel],
                                   None if truth is None else truth[sel])
            for i, f_expected in enumerate(run.frames[sel].tolist()):
                item = next(stream, None)
                if item is None:  # the sequence ended early (truncated video)
                    return
                f, images = item
                if f != f_expected:
                    raise InputError(f"expected frame {f_expected}, the sequence gave {f}", path=seq.root, frame=f)
                error = None if geo.error_mm is None else float(geo.error_mm[i])
                yield f, [
                    draw_overlay(images[v], geo.polygons[v, i], geo.joints2d[v, i],
                                 None if geo.truth2d is None else geo.truth2d[v, i],
                                 frame_label(name, f, error), palette=palette)
                    for v, name in enumerate(rig.names)
                ]
    finally:
        stream.close()


_SAFE_NAME = re.compile(r"[^A-Za-z0-9._-]")


def _video_name(camera: str) -> str:
    """A file name for a camera's video (characters outside ``[A-Za-z0-9._-]`` become ``_``)."""
    name = _SAFE_NAME.sub("_", camera).strip(".") or "camera"
    return f"{name}.mp4"


VIDEO_CRF = 23
"""x264's constant rate factor for the overlay videos (its default; lower is better and larger)."""


class _Video:
    """An H.264 MP4 file written frame by frame, opened on the first frame (when the size is known).

    The frames go to the ffmpeg executable that the ``imageio-ffmpeg`` wheel
    carries (OpenCV's wheels cannot write H.264), encoded with x264 as
    ``yuv420p`` and with the index at the front (``+faststart``): the form every
    browser plays. yuv420p needs an even width and height, so an odd-sized
    image gets its last column or row repeated.
    """

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps, self.writer, self.size = path, fps, None, None

    def write(self, image: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 BGR frame (resized to the first frame's size if it differs)."""
        size = (image.shape[1], image.shape[0])
        if self.writer is None:
            self.size = size
            even = (size[0] + size[0] % 2, size[1] + size[1] % 2)
            self.writer = imageio_ffmpeg.write_frames(
                str(self.path), even, fps=self.fps, codec="libx264", pix_fmt_in="bgr24", pix_fmt_out="yuv420p",
                quality=None, macro_block_size=1, ffmpeg_log_level="error",
                output_params=["-crf", str(VIDEO_CRF), "-movflags", "+faststart"])
            self.writer.send(None)  # starts ffmpeg
        if size != self.size:
            image = cv2.resize(image, self.size, interpolation=cv2.INTER_AREA)
        W, H = self.size
        if W % 2 or H % 2:
            image = cv2.copyMakeBorder(image, 0, H % 2, 0, W % 2, cv2.BORDER_REPLICATE)
        self.writer.send(np.ascontiguousarray(image, dtype=np.uint8))

    def close(self) -> None:
        """Finish the file (waits for ffmpeg)."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def write_overlays(
    out_dir: str | Path,
    seq: Sequence | str | Path | None = None,
    run: TrackedRun | None = None,
    *,
    mosaic: bool = True,
    mosaic_width: int | None = 1280,
    fps: float | None = None,
    palette: Palette = PALETTE,
) -> dict[str, Path]:
    """Write ``OUT/overlay/<cam>.mp4`` for every view and ``OUT/overlay/mosaic.mp4``.

    Parameters
    ----------
    out_dir:
        The run folder OUT.
    seq:
        The sequence (an opened one or its folder; default: the folder named
        in ``run.toml``).
    run:
        The run, if already loaded (default: :func:`load_run` of ``out_dir``).
    mosaic:
        Also write the tiled mosaic of all views.
    mosaic_width:
        Width of the mosaic in pixels (None: full size, V tiles at camera resolution).
    fps:
        Video frame rate (default: the sequence's).

    Returns
    -------
    dict
        Camera name (and ``"mosaic"``) -> video path.
    """
    out_dir = Path(out_dir)
    run = load_run(out_dir) if run is None else run
    if not isinstance(seq, Sequence):
        seq = run_sequence(run, seq)
        if seq is None:
            raise InputError("the sequence named in run.toml is not there; give the sequence folder",
                             path=out_dir / "run.toml", field="sequence")
    truth = ground_truth(seq, run.frames)
    views = _views_rig(run, seq).names
    folder = out_dir / "overlay"
    folder.mkdir(parents=True, exist_ok=True)
    paths = {cam: folder / _video_name(cam) for cam in views}
    if len(set(paths.values())) < len(paths) or folder / "mosaic.mp4" in paths.values():
        raise InputError(f"camera names {list(views)} do not give distinct video file names", path=folder)
    if mosaic:
        paths["mosaic"] = folder / "mosaic.mp4"
    rate = float(fps or seq.fps)
    videos = {key: _Video(path, rate) for key, path in paths.items()}
    try:
        for _, images in iter_overlays(run, seq, truth=truth, palette=palette):
            for cam, image in zip(views, images):
                videos[cam].write(image)
            if mosaic:
                videos["mosaic"].write(tile_views(images, width=mosaic_width))
    finally:
        for video in videos.values():
            video.close()
    return paths


def write_mosaic(
    path: str | Path,
    run: TrackedRun,
    seq: Sequence,
    *,
    width: int | None = 720,
    fps: float | None = None,
    truth: np.ndarray | None = None,
    palette: Palette = PALETTE,
) -> list[int]:
    """Write the overlay mosaic of every frame of the run as one H.264 video (for the HTML report).

    Parameters
    ----------
    path:
        The ``.mp4`` file to write.
    run, seq:
        The run and its sequence.
    width:
        Width of the mosaic in pixels (None: full size).
    fps:
        Frame rate (default: the sequence's, so that the video plays in real time).
    truth : (F, J, 3), optional
        Ground truth aligned with ``run.frames`` (default: read from the sequence).

    Returns
    -------
    list of int
        The frame numbers in the video, in order: all of the run's, or fewer if
        a video of the sequence ends early.
    """
    truth = ground_truth(seq, run.frames) if truth is None else truth
    video = _Video(Path(path), float(fps or seq.fps))
    frames = []
    try:
        for f, images in iter_overlays(run, seq, truth=truth, palette=palette):
            video.write(tile_views(images, width=width))
            frames.append(f)
    finally:
        video.close()
    return frames


def overlay_stills(
    run: TrackedRun,
    seq: Sequence,
    n: int = 36,
    *,
    width: int = 720,
    quality: int = 80,
    truth: np.ndarray | None = None,
    palette: Palette = PALETTE,
) -> list[tuple[int, bytes]]:
    """A few evenly spaced overlay mosaics as JPEG files, for the HTML report.

    Parameters
    ----------
    run, seq:
        The run and its sequence.
    n:
        How many frames (fewer if the run is shorter).
    width:
        Width of each mosaic in pixels.
    quality:
        JPEG quality, 0-100.
    truth : (F, J, 3), optional
        Ground truth aligned with ``run.frames`` (default: read from the sequence).

    Returns
    -------
    list of (frame, bytes)
        Frame number and JPEG file contents, in frame order.
    """
    if run.n_frames == 0 or n < 1:
        return []
    truth = ground_truth(seq, run.frames) if truth is None else truth
    rows = np.unique(np.round(np.linspace(0, run.n_frames - 1, min(n, run.n_frames))).astype(np.int64))
    stills = []
    for f, images in iter_overlays(run, seq, rows, truth, palette=palette):
        ok, data = cv2.imencode(".jpg", tile_views(images, width=width), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        if not ok:
            raise OSError(f"cannot encode frame {f} as JPEG")
        stills.append((f, data.tobytes()))
    return stills
