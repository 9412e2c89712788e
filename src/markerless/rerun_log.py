"""Log a tracking run to a Rerun recording, to scrub through it frame by frame.

`Rerun <https://rerun.io>`_ is a viewer for time-indexed 3D and 2D data. A
:class:`RerunCollector` is handed to :func:`markerless.track.track_sequence`
as a collector; after every frame it logs what the filter saw and did to an
``.rrd`` file, which the viewer opens with ``rerun run.rrd``::

    from markerless.rerun_log import RerunCollector
    from markerless.track import TrackConfig, track_sequence

    with RerunCollector("OUT/run.rrd") as rerun:
        track_sequence("SEQ", "OUT", TrackConfig(), collectors=[rerun])

or, from the command line, ``markerless track SEQ --out OUT --rerun OUT/run.rrd``.
Rerun is an optional extra: ``pip install "markerless[rerun]"``.

What is logged
--------------
Everything is indexed by the sequence timeline ``frame`` (the frame number f),
so dragging the time slider replays the run. World units are mm, z up
(DESIGN.md §2). Entity paths:

=====================================  ===============================================
``world``                              view coordinates: right-handed, z up (static)
``world/estimate/joints``              Points3D: the estimate's J = 15 joints
``world/estimate/skeleton``            LineStrips3D: its bones (:data:`markerless.viz.BONES`)
``world/coarse/…``                     the coarse estimate X̂_c (hierarchical filter)
``world/particles/<cloud>``            Points3D: the pelvis of each particle (at most
                                       ``max_particles``); clouds ``coarse`` and ``fine``
                                       (hierarchical filter) or ``particles``
                                       (Condensation, APF); weighted clouds are shaded
                                       by weight
``world/cameras/<cam>``                Transform3D + Pinhole of each view (static)
``world/cameras/<cam>/image``          the camera image, JPEG (with ``images=``)
``world/cameras/<cam>/mask``           SegmentationImage: the observed foreground
``world/cameras/<cam>/outline``        LineStrips2D: the estimate's projected outline
``world/cameras/<cam>/skeleton``       LineStrips2D: its projected bones
``world/cameras/<cam>/joints``         Points2D: its projected joints
``metrics/<name>``                     Scalars: log-likelihood, evaluations, ESS
=====================================  ===============================================

Chunks
------
Rerun stores a recording as *chunks*: columns of one entity's rows. The SDK's
batcher closes a chunk for every entity at each of its ticks (200 ms), so a
run tracked at a few frames a second got about one chunk per entity and frame.
The collector's recording stream batches by size instead
(:data:`CHUNK_BYTES`, 64 MiB): rows wait in memory until that much is logged
or the collector is closed, and then each entity gets one chunk holding all
its frames since the last one. Four 640×480 views with images log about
360 KB a frame (per view a 320×240 mask of 77 KB and a JPEG of 10-20 KB),
so a run of up to about 180 frames is one chunk per entity,
plus the static rows; the memory held is bounded by :data:`CHUNK_BYTES`.

Conventions
-----------
*Cameras.* The project's calibration maps world to camera, ``x_cam = R X + t``
(OpenCV, DESIGN.md §2). A Rerun ``Transform3D`` logged at an entity maps that
entity's space to its parent's, here camera to world: ``X = Rᵀ x_cam − Rᵀ t``
(:func:`world_from_camera`). The camera axes are OpenCV's (x right, y down, z
forward), which is Rerun's default ``RDF`` pinhole.

*Pixels.* OpenCV puts integer coordinates at pixel centres; Rerun puts the
centre of the top-left pixel at (0.5, 0.5) (rerun-io/rerun#3896). 2D content is
also logged at ``image_scale`` of the camera's size to keep the file small.
Both are one affine map, ``u' = s (u + ½)`` (:func:`pixel_map`), applied to
every logged pixel and, through ``K' = S K``, to the pinhole, so that the 3D
view's frustum images line up with the 2D overlays. Rerun's pinhole has no
lens distortion: the 2D overlays are projected with distortion (they match the
images), the 3D frustum view is exact only for undistorted cameras.

References
----------
Rerun, "Rerun SDK documentation", https://rerun.io/docs (recordings, entity
paths, ``Transform3D``, ``Pinhole``).
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from markerless.body import BodyModel, joint_positions
from markerless.cameras import Rig
from markerless.errors import InputError
from markerless.filters.weights import normalise
from markerless.joints import JOINT_INDEX, JOINT_NAMES
from markerless.viz import BONES, PALETTE, overlay_geometry

if TYPE_CHECKING:
    from markerless.filters.base import StepResult
    from markerless.io.sequence import Sequence
    from markerless.observe import Observation

__all__ = [
    "CHUNK_BYTES",
    "PARTICLE_CLOUDS",
    "RerunCollector",
    "bone_segments",
    "pixel_map",
    "scaled_size",
    "subsample",
    "weight_colours",
    "world_from_camera",
]

PARTICLE_CLOUDS: tuple[tuple[str, str | None, str], ...] = (
    ("coarse_particles", "coarse_log_weights", "coarse"),
    ("fine_particles", None, "fine"),
    ("particles", "log_weights", "particles"),
)
"""(diagnostics key of the (N, D) cloud, key of its (N,) log-weights or None, entity name)."""

SCALAR_DIAGNOSTICS: dict[str, str] = {
    "coarse_log_likelihood": "coarse_log_likelihood",
    "coarse_ess": "ess",
    "ess": "ess",
}
"""Scalar diagnostics logged under ``metrics/``: diagnostics key -> series name."""

COARSE_COLOUR = (80, 200, 120)
FINE_COLOUR = (170, 170, 170)
_CLOUD_COLOURS = {"coarse": COARSE_COLOUR, "fine": FINE_COLOUR}
PERSON_CLASS = 1
CHUNK_BYTES = 64 << 20
"""Logged bytes held before they are written out as one chunk per entity (and at :meth:`RerunCollector.close`)."""
_NEVER_S = 365 * 24 * 3600.0  # the batcher's time tick: never, so that only CHUNK_BYTES and close() flush
_BONES = np.asarray(BONES)  # (B, 2)
_PELVIS = JOINT_INDEX["pelvis"]


# --------------------------------------------------------------------------- pure helpers


def world_from_camera(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Invert world-to-camera poses ``x_cam = R X + t`` into camera-to-world ``X = R' x_cam + t'``.

    Parameters
    ----------
    R : (V, 3, 3)
        World-to-camera rotations.
    t : (V, 3)
        World-to-camera translations, mm.

    Returns
    -------
    R' : (V, 3, 3)
        ``Rᵀ``.
    t' : (V, 3)
        ``−Rᵀ t``: the camera centres in world mm.
    """
    Rt = np.swapaxes(np.asarray(R, float), -1, -2)
    return Rt, -np.einsum("vij,vj->vi", Rt, np.asarray(t, float))


def scaled_size(size: tuple[int, int], image_scale: float) -> tuple[int, int]:
    """(W, H) pixels -> the (W', H') of an image resized by ``image_scale`` (at least 1×1)."""
    W, H = size
    return max(1, round(W * image_scale)), max(1, round(H * image_scale))


def pixel_map(size: tuple[int, int], logged: tuple[int, int]) -> np.ndarray:
    """The affine map from OpenCV pixels of a (W, H) image to Rerun pixels of its (W', H') copy.

    ``u' = s_x (u + ½)``, ``v' = s_y (v + ½)`` with ``s = W'/W, H'/H``: OpenCV's
    integer coordinates are pixel centres, Rerun's are pixel corners, and a
    resize (``cv2.resize``) scales about the image's corner.

    Returns
    -------
    S : (3, 3)
        Homogeneous map; apply as ``K' = S K`` or ``uv' = uv · diag(S)[:2] + S[:2, 2]``.
    """
    sx, sy = logged[0] / size[0], logged[1] / size[1]
    return np.array([[sx, 0.0, 0.5 * sx], [0.0, sy, 0.5 * sy], [0.0, 0.0, 1.0]])


def _apply(S: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) through the affine map S (3, 3) -> (..., 2)."""
    return uv * np.diag(S)[:2] + S[:2, 2]


def bone_segments(joints: np.ndarray) -> np.ndarray:
    """Joints (..., J, C) -> bone segments (..., B, 2, C) for the B bones of :data:`BONES` (C = 2 or 3)."""
    return np.asarray(joints)[..., _BONES, :]


def subsample(n: int, max_n: int) -> np.ndarray:
    """Evenly spaced indices (min(n, max_n),) into n items: all of them when n <= max_n."""
    if n <= max_n:
        return np.arange(n)
    return np.round(np.linspace(0, n - 1, max_n)).astype(np.int64)


def weight_colours(log_weights: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    """RGBA colours (N, 4) uint8 of N particles: opacity from 40 (weight ≈ 0) to 255 (the heaviest).

    log_weights (N,); -inf and NaN mean weight 0 (:func:`markerless.filters.weights.normalise`).
    """
    W = normalise(log_weights)
    rel = W / W.max()  # W sums to 1, so W.max() > 0
    colours = np.empty((len(W), 4), np.uint8)
    colours[:, :3] = rgb
    colours[:, 3] = np.round(40 + 215 * rel).astype(np.uint8)
    return colours


def _finite_rows(a: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """The entries of a along its first axis whose values over ``axes`` are all finite."""
    return a[np.isfinite(a).all(axis=axes)]


def _resize(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an (H, W[, 3]) uint8 image to ``size`` = (W', H') by pixel-area averaging."""
    if (image.shape[1], image.shape[0]) == tuple(size):
        return image
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


def _import_rerun() -> Any:
    try:
        import rerun
    except ImportError as exc:
        raise InputError('logging to Rerun needs the rerun-sdk package: pip install "markerless[rerun]"',
                         field="rerun") from exc
    return rerun


# --------------------------------------------------------------------------- collector


class RerunCollector:
    """A :func:`~markerless.track.track_sequence` collector that logs every frame to an ``.rrd`` file.

    Parameters
    ----------
    path:
        The recording to write (its folder is created; an existing file is replaced).
    images:
        The tracked sequence, to log each view's camera image (JPEG) every
        frame; None (default) logs only the masks.
    max_particles:
        At most this many particles of each cloud are logged (evenly spaced).
    image_scale:
        2D content (images, masks, overlays) is logged at this fraction of the
        camera's size, in (0, 1].
    jpeg_quality:
        JPEG quality (1-100) of the logged images.
    frustum_mm:
        Depth at which the viewer draws each camera's image plane.

    Call as ``collector(f, obs, step, model, rig)`` after each frame, then
    :meth:`close` (or use it as a context manager).
    """

    def __init__(
        self,
        path: str | Path,
        images: Sequence | None = None,
        max_particles: int = 500,
        image_scale: float = 0.5,
        jpeg_quality: int = 80,
        frustum_mm: float = 400.0,
    ) -> None:
        path = Path(path)
        if not isinstance(max_particles, int) or max_particles < 1:
            raise InputError(f"must be a positive integer, got {max_particles!r}", field="max_particles")
        if not 0.0 < image_scale <= 1.0:
            raise InputError(f"must be in (0, 1], got {image_scale!r}", field="image_scale")
        if not 1 <= jpeg_quality <= 100:
            raise InputError(f"must be in [1, 100], got {jpeg_quality!r}", field="jpeg_quality")
        if path.is_dir():
            raise InputError("the Rerun recording must be a file, this is a folder", path=path, field="rerun")
        rr = _import_rerun()
        self._rr = rr
        self.path = path
        self.images = images
        self.max_particles = max_particles
        self.image_scale = float(image_scale)
        self.jpeg_quality = int(jpeg_quality)
        self.frustum_mm = float(frustum_mm)
        path.parent.mkdir(parents=True, exist_ok=True)
        # One chunk per entity for every CHUNK_BYTES logged, not one per entity per 200 ms tick (the SDK default).
        self._rec = rr.RecordingStream("markerless", batcher_config=rr.ChunkBatcherConfig(
            flush_tick=_NEVER_S, flush_num_bytes=CHUNK_BYTES))
        self._rec.save(path)
        self._rec.send_recording_name(path.stem)
        self._cameras: dict[str, tuple[str, tuple[int, int], np.ndarray]] = {}  # name -> (entity, size', S)
        self._closed = False

    # ------------------------------------------------------------------ static

    def _camera_entity(self, name: str) -> str:
        return f"world/cameras/{self._rr.escape_entity_path_part(name)}"

    def _log_static(self, rig: Rig) -> None:
        """World axes, the mask colour and every camera's pose and pinhole, once."""
        rr, rec = self._rr, self._rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world", rr.AnnotationContext([(PERSON_CLASS, "person", (*PALETTE.outline, 110))]), static=True)
        Rw, tw = world_from_camera(rig.R, rig.t)
        for v, cam in enumerate(rig):
            entity = self._camera_entity(cam.name)
            size = scaled_size(cam.size, self.image_scale)
            S = pixel_map(cam.size, size)
            rec.log(entity, rr.Transform3D(translation=tw[v], mat3x3=Rw[v]), static=True)
            rec.log(entity, rr.Pinhole(image_from_camera=S @ cam.K, resolution=size,
                                       image_plane_distance=self.frustum_mm), static=True)
            self._cameras[cam.name] = (entity, size, S)
        self._send_blueprint()

    def _send_blueprint(self) -> None:
        """One 3D view, the log-likelihood plot, and one 2D view per camera."""
        rrb = self._rr.blueprint
        views = [rrb.Spatial2DView(origin=entity, name=name) for name, (entity, _, _) in self._cameras.items()]
        self._rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="world", name="3D"), rrb.TimeSeriesView(origin="metrics"),
                         row_shares=[3, 1]),
            rrb.Grid(*views),
        ), collapse_panels=True))

    # ------------------------------------------------------------------ per frame

    def __call__(self, f: int, obs: Observation, step: StepResult, model: BodyModel, rig: Rig) -> None:
        """Log frame f: the estimate, the particle clouds, the views and the scalars."""
        if self._closed:
            raise RuntimeError(f"the Rerun recording {self.path} is closed")
        if not self._cameras:
            self._log_static(rig)
        self._rec.set_time("frame", sequence=int(f))
        self._log_3d(step, model)
        self._log_views(f, obs, step, model, rig)
        self._log_scalars(step)

    def _log_skeleton(self, entity: str, joints: np.ndarray, rgb: tuple[int, int, int]) -> None:
        """joints (J, 3) mm as points and bones."""
        rr = self._rr
        self._rec.log(f"{entity}/joints", rr.Points3D(joints, radii=18.0, colors=rgb, labels=list(JOINT_NAMES),
                                                      show_labels=False))
        self._rec.log(f"{entity}/skeleton", rr.LineStrips3D(bone_segments(joints), radii=7.0, colors=rgb))

    def _log_3d(self, step: StepResult, model: BodyModel) -> None:
        rr, diag = self._rr, step.diagnostics
        # One forward-kinematics call for every state drawn: the estimate, X̂_c, the subsampled clouds.
        states = [np.asarray(step.estimate, float)[None]]
        if "coarse_estimate" in diag:
            states.append(np.asarray(diag["coarse_estimate"], float)[None])
        clouds = []  # (entity name, colour, log-weights or None, number of particles)
        for key, weights_key, name in PARTICLE_CLOUDS:
            if key in diag:
                keep = subsample(len(diag[key]), self.max_particles)
                states.append(np.asarray(diag[key], float)[keep])
                lw = np.asarray(diag[weights_key], float)[keep] if weights_key in diag else None
                clouds.append((name, _CLOUD_COLOURS.get(name, PALETTE.estimate), lw, len(keep)))
        joints = joint_positions(model, np.concatenate(states))  # (S, J, 3)
        self._log_skeleton("world/estimate", joints[0], PALETTE.estimate)
        if "coarse_estimate" in diag:
            self._log_skeleton("world/coarse", joints[1], COARSE_COLOUR)
        pelvis = joints[1 + ("coarse_estimate" in diag):, _PELVIS]  # (N' + M', 3)
        for name, rgb, lw, n in clouds:
            colours = rgb if lw is None else weight_colours(lw, rgb)
            self._rec.log(f"world/particles/{name}", rr.Points3D(pelvis[:n], radii=8.0, colors=colours))
            pelvis = pelvis[n:]

    def _log_views(self, f: int, obs: Observation, step: StepResult, model: BodyModel, rig: Rig) -> None:
        rr, rec = self._rr, self._rec
        geometry = overlay_geometry(model, np.asarray(step.estimate, float)[None], rig)
        for v, cam in enumerate(rig):
            entity, size, S = self._cameras[cam.name]
            s = float(S[0, 0])
            if self.images is not None:
                image = _resize(self.images.read_frame(cam.name, f), size)
                ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
                if ok:
                    rec.log(f"{entity}/image", rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg",
                                                               draw_order=0.0))
            mask = _resize(obs.view_mask(v).astype(np.uint8) * 255, size) > 127
            rec.log(f"{entity}/mask", rr.SegmentationImage(mask.astype(np.uint8) * PERSON_CLASS, draw_order=1.0))
            polygons = _finite_rows(_apply(S, geometry.polygons[v, 0]), (1, 2))  # (K', P, 2)
            rec.log(f"{entity}/outline", rr.LineStrips2D(polygons, radii=max(0.6, 1.2 * s),
                                                         colors=PALETTE.outline, draw_order=2.0))
            joints2d = _apply(S, geometry.joints2d[v, 0])  # (J, 2), NaN behind the camera
            bones = _finite_rows(bone_segments(joints2d), (1, 2))  # (B', 2, 2)
            rec.log(f"{entity}/skeleton", rr.LineStrips2D(bones, radii=max(0.6, 1.5 * s),
                                                          colors=PALETTE.estimate, draw_order=3.0))
            visible = np.isfinite(joints2d).all(axis=1)
            rec.log(f"{entity}/joints", rr.Points2D(joints2d[visible], radii=max(1.0, 3.0 * s),
                                                    colors=PALETTE.estimate,
                                                    labels=[n for n, ok in zip(JOINT_NAMES, visible) if ok],
                                                    show_labels=False, draw_order=4.0))

    def _log_scalars(self, step: StepResult) -> None:
        rr, rec = self._rr, self._rec
        rec.log("metrics/log_likelihood", rr.Scalars(float(step.log_likelihood)))
        rec.log("metrics/n_evaluations", rr.Scalars(float(step.n_evaluations)))
        for key, name in SCALAR_DIAGNOSTICS.items():
            if key in step.diagnostics:
                rec.log(f"metrics/{name}", rr.Scalars(float(step.diagnostics[key])))

    # ------------------------------------------------------------------ closing

    def close(self) -> None:
        """Write everything logged so far and close the file (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        self._rec.flush()
        self._rec.disconnect()

    def __enter__(self) -> RerunCollector:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
