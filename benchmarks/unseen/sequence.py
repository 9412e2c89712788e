"""One unseen sequence: a CMU clip, mirrored and placed anew, rendered into a sequence folder.

:func:`render_sequence` does, for one :class:`SequenceSpec`:

1. **Motion.** The clip's landmarks (:func:`.bodies.load_skeleton`) and its 15
   ground-truth joints (:func:`markerless.mocap.load_motion_joints`, the
   contract's reading, DESIGN.md §3); both mirrored left-right when asked,
   cut to the window, turned to a new heading and moved to a new place. The
   landmarks are checked to coincide with the joints.
2. **Body, rig, room, light.** Drawn from the spec's seed, each from its own
   child of one ``numpy.random.SeedSequence`` (so a longer window, say, does
   not change the body). The rig must keep the whole body in view of its first
   four cameras in every frame (:func:`.rigs.random_rig`, and again on the
   rendered masks).
3. **Optional distractor**: a second person, another clip, walking far away
   and seen by exactly two cameras (:func:`place_distractor`).
4. **Files** (DESIGN.md §4): ``calibration.toml`` (with the distortion),
   ``sequence.toml``, ``images/<cam>/NNNNNN.jpg`` (JPEG at the spec's quality),
   ``background/<cam>.png`` (the empty room, gain 1, its own noise; not with
   ``plates = false``), ``init_joints.csv`` (frame 0's true joints),
   ``groundtruth.csv``. No ``masks/``: the tracker must subtract the
   background itself. The exact masks of the subject go to
   ``truth/masks/<cam>/NNNNNN.png``, where no tracker looks, and
   ``truth/scene.json`` describes the body, the clothes, the light and the cameras' looks.

Everything is deterministic: the same spec gives the same files bit for bit.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from markerless.cameras import Rig
from markerless.errors import InputError
from markerless.io.sequence import SequenceWriter
from markerless.mocap import load_motion_joints

from .bodies import (BODY_MATERIALS, Skeleton, check_joints, load_skeleton, mirror, mirror_joints, place, placement,
                     pose_body, random_body, torso_scale)
from .primitives import Primitives, bounding_boxes, box_corners, concatenate
from .render import View, finish, random_lighting, random_look, random_materials
from .rigs import HEADLINE, RigSpec, random_rig
from .room import random_room

TRUTH = "truth"
"""Folder of the exact masks and the scene description inside a sequence (never read by the tracker)."""


@dataclass(frozen=True)
class MotionSpec:
    """Which motion: a CMU clip file, mirrored or not, frames [start, start + frames) at ``fps``."""

    clip: Path
    start: int
    frames: int
    mirror: bool = True
    heading_deg: float = 0.0
    offset_mm: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class SequenceSpec:
    """Everything that makes one sequence folder (parsed from ``benchmarks/unseen.toml``)."""

    name: str
    motion: MotionSpec
    seed: int
    rig: RigSpec = field(default_factory=RigSpec)
    fps: float = 60.0
    jpeg_quality: int = 88
    plates: bool = True
    distractor: MotionSpec | None = None


def load_motion(spec: MotionSpec, fps: float) -> tuple[Skeleton, np.ndarray]:
    """The landmarks and the 15 true joints (F, 15, 3) of a motion spec, mirrored, cut and placed."""
    skel = load_skeleton(spec.clip, fps)
    joints, _ = load_motion_joints(spec.clip, fps=fps)
    check_joints(skel, joints, str(spec.clip))
    if spec.mirror:
        skel, joints = mirror(skel), mirror_joints(joints)
    stop = spec.start + spec.frames
    if spec.start < 0 or spec.frames < 1 or stop > len(joints):
        raise InputError(f"frames [{spec.start}, {stop}) do not lie in the clip's {len(joints)} frames at {fps:g} fps",
                         path=spec.clip, field="start")
    skel, joints = skel.window(spec.start, stop), joints[spec.start:stop]
    R, t = placement(joints[:, 0], spec.heading_deg, spec.offset_mm)
    skel, joints = place(skel, R, t), joints @ R.T + t
    check_joints(skel, joints, str(spec.clip), tol_mm=1e-6)
    return skel, joints


def bound_points(prims: list[Primitives]) -> np.ndarray:
    """The corners of every solid's bounds in every frame: (F, 8 K, 3) mm."""
    return np.stack([box_corners(*bounding_boxes(p)).reshape(-1, 3) for p in prims])


def views_seeing(rig: Rig, points: np.ndarray) -> np.ndarray:
    """Per view, whether any of points (F, Q, 3) projects inside the image in front of the camera: (V,) bool."""
    uv = rig.project(points)
    size = rig.sizes[:, None, None, :]
    inside = (uv >= 0).all(-1) & (uv <= size - 1).all(-1) & (rig.depth(points) > 100.0)
    return inside.any(axis=(1, 2))


def place_distractor(skel: Skeleton, rig: Rig, centre: np.ndarray, rng: np.random.Generator,
                     where: str = "") -> tuple[Skeleton, float]:
    """Move a second person's motion far from the subject so that exactly two cameras see it.

    Directions around ``centre`` (3,) are tried in a random order at distances of 1.5,
    2.5 and 3.5 m beyond the farthest camera; the first placement whose landmarks are
    seen by exactly two views, and that passes no camera closer than 1 m, is kept.
    -> (placed skeleton, its largest distance from the centre, mm).
    """
    reach = float(np.hypot(*(rig.centers[:, :2] - centre[:2]).T).max())
    pelvis = skel.positions[:, 0]
    for extra in (1500.0, 2500.0, 3500.0):
        for az in rng.permutation(72) * 5.0:
            a = math.radians(az)
            spot = centre[:2] + (reach + extra) * np.array([math.cos(a), math.sin(a)])
            R, t = placement(pelvis, az + 90.0, tuple(spot))  # walking across the line of sight
            moved = place(skel, R, t)
            near = np.hypot(*(moved.positions[:, :, None, :2] - rig.centers[None, None, :, :2]).reshape(-1, 2).T).min()
            if near > 1000.0 and views_seeing(rig, moved.positions).sum() == 2:
                far = float(np.hypot(*(moved.positions[..., :2] - centre[:2]).reshape(-1, 2).T).max())
                return moved, far
    raise InputError("found no place for the distractor that exactly two cameras see", path=where or None,
                     field="distractor")


class JpegSequenceWriter(SequenceWriter):
    """:class:`SequenceWriter` whose frames are JPEG files at a chosen quality (the camera's own compression)."""

    def __init__(self, path: Path, rig: Rig, name: str, fps: float, quality: int) -> None:
        super().__init__(path, rig, name, fps, image_format="jpg")
        self.quality = int(quality)

    def write_frame(self, f: int, images, masks=None) -> None:
        if masks is not None:
            raise ValueError("unseen sequences keep their masks out of the tracker's reach (truth/masks)")
        if f != self.n_written:
            raise ValueError(f"frame {f} written out of order; expected frame {self.n_written}")
        for cam, image in zip(self.camera_names, images, strict=True):
            path = self.root / "images" / cam / f"{f:06d}.jpg"
            if not cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, self.quality]):
                raise OSError(f"{path}: could not write the image")
        self.n_written += 1


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.round(4).tolist()
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items() if k != "noise"}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float):
        return round(value, 4)
    return value


def render_sequence(spec: SequenceSpec, folder: Path, log=print) -> dict:
    """Render ``spec`` into ``folder`` (which must not hold a sequence yet); -> statistics for ``recipe.json``.

    Raises
    ------
    InputError
        Bad motion window, a rig that cannot keep the person in view of its headline
        cameras (named, with the frame), no place for a distractor.
    """
    where = spec.name
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(spec.seed).spawn(8)]
    body_rng, material_rng, rig_rng, room_rng, light_rng, look_rng, noise_rng, other_rng = streams
    skel, joints = load_motion(spec.motion, spec.fps)
    params, materials = random_body(body_rng), random_materials(material_rng)
    scale = torso_scale(skel.positions[0])
    subject = [pose_body(params, skel.positions[f], skel.frames[f], scale) for f in range(len(skel))]
    rig = random_rig(spec.rig, bound_points(subject), rig_rng, where)
    centre = np.array([*(0.5 * (joints[:, 0, :2].min(0) + joints[:, 0, :2].max(0))), 0.0])
    clear = float(np.hypot(*(rig.centers[:, :2] - centre[:2]).T).max()) + 600.0
    solids, stats = subject, {}
    if spec.distractor is not None:
        other, _ = load_motion(spec.distractor, spec.fps)
        if len(other) < len(skel):
            raise InputError(f"the distractor's motion has {len(other)} frames, the subject's {len(skel)}",
                             path=spec.distractor.clip, field="distractor")
        other, far = place_distractor(other.window(0, len(skel)), rig, centre, other_rng, where)
        other_params, other_materials = random_body(other_rng), random_materials(other_rng)
        other_scale = torso_scale(other.positions[0])
        solids = [concatenate([s, pose_body(other_params, other.positions[f], other.frames[f], other_scale,
                                            material_offset=len(BODY_MATERIALS), owner=1)])
                  for f, s in enumerate(subject)]
        materials = materials + other_materials
        clear = max(clear, far + 600.0)
        stats["distractor"] = {"body": other_params.to_dict(), "pixels_per_view": [0] * len(rig)}
    room = random_room(room_rng, clear)
    light = random_lighting(light_rng)
    views = [View(cam, room, random_look(look_rng)) for cam in rig]

    writer = JpegSequenceWriter(folder, rig, spec.name, spec.fps, spec.jpeg_quality)
    truth = folder / TRUTH / "masks"
    for cam in rig.names:
        (truth / cam).mkdir(parents=True, exist_ok=True)
    if spec.plates:
        empty = Primitives((), *(np.zeros((0,) + s) for s in ((), (3,), (3,), (3,), (3, 3), (), ())))
        plates = []
        for view in views:
            radiance, _ = view.render(empty, materials, light.direction(0.0), light.intensity(0.0), light.ambient,
                                      light.sun)
            plates.append(finish(radiance, view, 1.0, noise_rng))
        writer.write_background(plates)
    area = np.zeros((len(rig), len(skel)))
    for f in range(len(skel)):  # F frames; everything inside is whole-image numpy
        t = f / spec.fps
        direction, intensity = light.direction(t), light.intensity(t)
        images = []
        for v, view in enumerate(views):
            radiance, hits = view.render(solids[f], materials, direction, intensity, light.ambient, light.sun)
            images.append(finish(radiance, view, view.look.gain(f, spec.fps, noise_rng), noise_rng))
            owner = np.where(hits.index >= 0, solids[f].owner[np.maximum(hits.index, 0)], -1)
            mask = owner == 0
            if v < HEADLINE and (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()):
                raise InputError("the person touches the image border of a headline camera", path=where,
                                 camera=rig.names[v], frame=f)
            area[v, f] = mask.sum()
            if "distractor" in stats:
                stats["distractor"]["pixels_per_view"][v] += int((owner == 1).sum())
            cv2.imwrite(str(truth / rig.names[v] / f"{f:06d}.png"), np.where(mask, 255, 0).astype(np.uint8))
        writer.write_frame(f, images)
        if f % 30 == 0:
            log(f"    {spec.name}: frame {f}/{len(skel)}")
    writer.write_init_joints(joints[0])
    writer.write_groundtruth(joints)
    writer.close()
    scene = {"body": params.to_dict(), "materials": dict(zip(BODY_MATERIALS, (_jsonable(asdict(m)) for m in materials))),
             "light": _jsonable(asdict(light)), "looks": {c: _jsonable(asdict(v.look)) for c, v in zip(rig.names, views)},
             "room": {"half_mm": room.half.round(1).tolist(), "height_mm": round(room.height, 1),
                      "floor": room.floor_style, "walls": [w.style for w in room.walls], "furniture": len(room.furniture)}}
    (folder / TRUTH / "scene.json").write_text(json.dumps(scene, indent=1) + "\n")
    stats.update(frames=len(skel), cameras=list(rig.names), headline=list(rig.names[:HEADLINE]),
                 image_size=[int(v) for v in rig.sizes[0]], mask_pixels_min=dict(zip(rig.names, area.min(1).tolist())),
                 camera_distance_mm=dict(zip(rig.names, np.hypot(*(rig.centers[:, :2] - centre[:2]).T).round().tolist())),
                 camera_height_mm=dict(zip(rig.names, rig.centers[:, 2].round().tolist())),
                 hfov_deg=dict(zip(rig.names, [round(2 * math.degrees(math.atan(0.5 * c.size[0] / c.K[0, 0])), 1)
                                              for c in rig])))
    return stats
