"""The start of a run: the person's pose at its first frame, from ``init_joints.csv`` or from the images.

A run starts at frame ``start``. Its pose comes, in this order of preference:

1. from the sequence's ``init_joints.csv`` when the file holds a row for that
   frame (checked for plausible units and placement, :func:`check_init_joints`);
2. from the 2D keypoints of ``keypoints/<cam>/`` when two cameras or more have a
   file for that frame, triangulated (:mod:`markerless.triangulate`); a joint that
   fewer than two views agree on is left to the subject fit's preset. The subject's
   sizes come from that frame and the :data:`SIZING_FRAMES` − 1 after it
   (:func:`~markerless.body.fit.fit_subject_frames`);
3. from the images, by the search of :mod:`markerless.initialise`
   (:func:`find_first_poses`): one pose for each body it sizes to the person. The
   run keeps the one whose body its shape fit's frames find likelier
   (:func:`markerless.track.likeliest_start`) and settles it over those frames
   (:func:`markerless.track.settled_start`), which is also what ``markerless
   init`` runs and writes down (:func:`write_init`: the joints with their frame and
   a confidence, and an overlay to check them by eye).

The search draws from its own generator, seeded from the run's seed, so a run
that finds its first pose tracks with the same draws as one given that pose in a
file, and the same seed finds the same pose bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from markerless.body import BodyModel, joint_positions, load_preset
from markerless.cameras import Rig
from markerless.config import TrackConfig
from markerless.errors import InputError
from markerless.initialise import (
    AMBIGUOUS_MARGIN,
    MOTION_FRAMES,
    MOVING_MM,
    InitSettings,
    Inside,
    coronal_twin,
    hull_occupancy,
    locate_person,
    prior_states,
    refine,
    search_pose,
    silhouette_dice,
    sized_bodies,
)
from markerless.io.joints_csv import CsvRowWriter, read_joints_csv
from markerless.io.sequence import Sequence
from markerless.joints import CSV_COLUMNS, JOINT_INDEX
from markerless.likelihood import FrameScore, make_likelihood
from markerless.observe import iter_observations
from markerless.outline import render_silhouettes
from markerless.triangulate import Triangulation, triangulate_sequence_frame

__all__ = ["FACING_AXES", "NEAR_MM", "SIZING_FRAMES", "FirstPose", "check_init_joints", "facing_direction",
           "find_first_poses", "first_poses", "search_seed", "write_init"]

SEARCH_STREAM = 1
"""The run's seed and this number seed the search's own generator (``default_rng([seed, 1])``)."""


@dataclass(frozen=True)
class FirstPose:
    """The pose a run starts from.

    frame: the frame it belongs to; joints: (15, 3) world mm (NaN: a joint the
    keypoints miss); source: ``"file"`` (init_joints.csv), ``"keypoints"``
    (triangulated) or ``"search"`` (found from the images); confidence: for a
    search, the posed model's silhouette agreement with the frame (Dice, 0-1), for
    keypoints their mean detector confidence, NaN for a file;
    ambiguous: the best pose facing the other way scored within
    :data:`~markerless.initialise.AMBIGUOUS_MARGIN` of it (the heading may be wrong);
    proportions: for a search, the body it was found with (``"preset"`` or ``"mocap"``,
    :func:`~markerless.initialise.sized_bodies`), else empty;
    sizing: for keypoints, (F, 15, 3) world mm, the joints triangulated at ``frame``
    and the frames after it that size the subject (``sizing[0]`` is ``joints``), else None.
    """

    frame: int
    joints: NDArray[np.float64]
    source: str
    confidence: float = float("nan")
    ambiguous: bool = False
    proportions: str = ""
    sizing: NDArray[np.float64] | None = None


FACING_AXES = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}
"""The world axes a ``facing`` hint may name."""

SIZING_FRAMES = 10
"""Frames of triangulated keypoints, from the first pose's on, that size the subject: one frame's
joints are tens of mm off (docs/tuning.md, "The subject's sizes from several frames of keypoints")."""

NEAR_MM = 100.0
"""A camera nearer than this to the person on the floor gives no direction to face."""


def facing_direction(facing: str, rig: Rig, centre: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
    """The direction on the floor (2,) that a person at ``centre (3,)`` faces, by the hint ``facing``
    (``TrackConfig.facing``), read in this order: a camera of ``rig`` (he faces it), a world axis
    of :data:`FACING_AXES`, or a heading in degrees from +x towards +y. None for no hint, and
    for a camera when ``centre`` is None (the hint only checked).

    Raises
    ------
    InputError
        (field ``facing``) For anything else, naming the cameras; for a camera that stands
        within :data:`NEAR_MM` of the person on the floor (above him: no direction).
    """
    if not facing:
        return None
    if facing in rig.names:
        if centre is None:
            return None
        towards = rig.centers[list(rig.names).index(facing), :2] - np.asarray(centre, float)[:2]  # (2,)
        if np.hypot(*towards) < NEAR_MM:
            raise InputError(f"camera {facing!r} stands above the person: name another camera, an axis or a "
                             "heading", field="facing")
        return towards / np.hypot(*towards)
    if facing in FACING_AXES:
        return np.array(FACING_AXES[facing])
    try:
        heading = np.deg2rad(float(facing))
    except ValueError:
        raise InputError(f"must be a camera ({', '.join(rig.names)}), one of {', '.join(FACING_AXES)}, or a "
                         f"heading in degrees; got {facing!r}", field="facing") from None
    if not np.isfinite(heading):
        raise InputError(f"must be a finite heading in degrees, got {facing!r}", field="facing")
    return np.array([np.cos(heading), np.sin(heading)])


def search_seed(seed: int) -> np.random.Generator:
    """The search's generator for a run of seed ``seed``: apart from the filter's."""
    return np.random.default_rng([seed, SEARCH_STREAM])


# ------------------------------------------------------------------ from the file


def check_init_joints(joints: NDArray[np.float64], rig: Rig, path: Path, frame: int) -> None:
    """Refuse joints (15, 3) whose scale or place cannot be right, naming the likely cause.

    - A body smaller than 0.3 m or taller than 3 m (pelvis to head top and
      ankles) is in the wrong units: 1.7 m written in metres spans 1.7 units.
    - A pelvis that no camera sees (behind all of them or outside all their
      images) is in another frame of reference or the wrong units.
    """
    span = float(np.linalg.norm(np.nanmax(joints, axis=0) - np.nanmin(joints, axis=0)))
    if span < 300.0:
        hint = " (metres? the file must be in mm)" if 0.3 < span < 3.0 else ""
        raise InputError(f"the 15 joints span only {span:.3g} mm{hint}", path=path, frame=frame)
    if span > 3000.0:
        hint = " (cm? the file must be in mm)" if span < 30000.0 else ""
        raise InputError(f"the 15 joints span {span:.3g} mm, more than a person{hint}", path=path, frame=frame)
    pelvis = np.nanmean(joints[[JOINT_INDEX[n] for n in ("pelvis", "l_hip", "r_hip")]], axis=0)
    uv = rig.project(pelvis[None])[:, 0]  # (V, 2)
    seen = (rig.depth(pelvis[None])[:, 0] > 0) & (uv >= 0).all(axis=1) & (uv < rig.sizes).all(axis=1)
    if not seen.any():
        raise InputError(f"no camera sees the pelvis at {np.round(pelvis).tolist()} mm: the joints are not in "
                         "the calibration's world (other axes, origin or units?)", path=path, frame=frame,
                         field="pelvis")


def _from_file(sequence: Sequence, frame: int, rig: Rig) -> FirstPose | None:
    """The row of ``init_joints.csv`` for ``frame``, checked; None if there is no file or no such row."""
    path = sequence.init_joints_path
    if path is None:
        return None
    frames, joints = read_joints_csv(path)
    rows = np.flatnonzero(frames == frame)
    if len(rows) == 0:
        return None
    check_init_joints(joints[rows[0]], rig, path, frame)
    return FirstPose(frame=frame, joints=joints[rows[0]], source="file")


def _triangulated(sequence: Sequence, frame: int, views: tuple[str, ...]
                  ) -> tuple[Triangulation, list[str]] | None:
    """The keypoint files of ``frame`` triangulated, and the views that have them; None with fewer than
    two such views or more than 5 of the 15 joints missing (the body is not there, whatever the files say)."""
    names = [v for v in views if sequence.has_keypoints(v) and sequence.read_keypoints(v, frame) is not None]
    if len(names) < 2:
        return None
    tri = triangulate_sequence_frame(sequence, frame, names)
    if np.isnan(tri.joints).all(axis=1).sum() > 5:
        return None
    return tri, names


def _from_keypoints(sequence: Sequence, frame: int, views: tuple[str, ...]) -> FirstPose | None:
    """The joints triangulated from the keypoint files of ``frame``, and of the frames after it for the
    subject's sizes (:data:`SIZING_FRAMES`); None with fewer than two views with keypoints at ``frame``."""
    found = _triangulated(sequence, frame, views)
    if found is None:
        return None
    tri, names = found
    check_init_joints(tri.joints, sequence.rig.subset(names), sequence.root / "keypoints", frame)
    sizing = [tri.joints]
    for f in range(frame + 1, min(frame + SIZING_FRAMES, sequence.n_frames)):
        later = _triangulated(sequence, f, views)
        if later is not None:
            sizing.append(later[0].joints)
    return FirstPose(frame=frame, joints=tri.joints, source="keypoints",
                     confidence=float(np.nanmean(np.where(np.isnan(tri.joints[:, 0]), np.nan, tri.confidence))),
                     sizing=np.stack(sizing))


# ------------------------------------------------------------------ from the images


def _masks(sequence: Sequence, config: TrackConfig, views: tuple[str, ...], frame: int):
    """The foreground of one frame, (V, H, W) bool, as the run would see it."""
    for _, obs in iter_observations(sequence, config.observe_params, views, frame, frame + 1):
        return obs
    raise InputError(f"the sequence has no frame {frame}", path=sequence.root, frame=frame)


def _search_body(score: FrameScore, model: BodyModel, blob_centre: NDArray[np.float64],
                 travel: NDArray[np.float64] | None, rng: np.random.Generator,
                 motions: tuple[NDArray[np.float64], ...], settings: InitSettings, inside: Inside
                 ) -> tuple[NDArray[np.float64], float, float]:
    """The best state (D,) of one sized body, its score, and the best score of a pose facing the
    other way (:mod:`markerless.initialise`, steps 3 and 4). blob_centre (3,) mm; travel (2,) the
    direction to face, or None; inside: the frame's hull test."""
    found = search_pose(score, model, prior_states(model, motions), blob_centre, rng, settings, travel,
                        inside=inside)
    state, best = found.state, found.log_likelihood
    iyaw = model.dof_index("root_yaw")
    cos_to_best = np.cos(found.sector_states[:, iyaw] - state[iyaw])  # (S,) against the winner's heading
    rival = float(found.sector_scores[cos_to_best < 0].max(initial=-np.inf))
    if travel is None:  # nothing tells the heading: the twin facing the other way (step 4)
        twin, twin_score, _ = refine(score, model, coronal_twin(model, state), rng, settings, inside)
        if twin_score > best:
            state, best, twin_score = twin, twin_score, best
        rival = max(rival, twin_score)
    return state, best, rival


def find_first_poses(sequence: Sequence, frame: int, views: tuple[str, ...], config: TrackConfig,
                     rng: np.random.Generator, motions: tuple[NDArray[np.float64], ...] = (),
                     settings: InitSettings = InitSettings()
                     ) -> list[tuple[FirstPose, BodyModel, NDArray[np.float64]]]:
    """The person's pose at ``frame`` from the images alone, one per body (:mod:`markerless.initialise`).

    Each body of :func:`~markerless.initialise.sized_bodies` is searched in turn, from the
    same generator. Returns, for each, the pose, the sized model it was found with and its
    state (D,), the best-scoring first (ties in the bodies' order). With no ``facing`` hint, a
    pose is ambiguous when the person does not walk (nothing tells front from back) or when a
    pose facing the other way, of either body, scores within
    :data:`~markerless.initialise.AMBIGUOUS_MARGIN` of it. ``motions``: extra prior clips,
    ``(F, 15, 3)`` joints each.
    """
    facing_direction(config.facing, sequence.rig, None)  # a bad hint fails before the search
    rig = sequence.rig.subset(list(views))
    obs = _masks(sequence, config, views, frame)
    blob = locate_person(rig, obs.masks, settings, frame=frame)
    travel = facing_direction(config.facing, sequence.rig, blob.centre)  # the user's hint first
    later = frame + MOTION_FRAMES
    if travel is None and later < sequence.n_frames:
        try:
            moved = locate_person(rig, _masks(sequence, config, views, later).masks, settings).centre - blob.centre
        except InputError:  # nobody found at the later frame: no direction of travel
            moved = np.zeros(3)
        if np.hypot(moved[0], moved[1]) > MOVING_MM:
            travel = moved[:2] / np.hypot(moved[0], moved[1])
    in_hull = partial(hull_occupancy, rig, obs.masks)  # the frame's hull test, points (P, 3) -> (P,) bool
    found = []  # (name, model, state, score, rival) per body
    for name, model in sized_bodies(load_preset(config.body), blob.top).items():
        score = FrameScore(make_likelihood(config.likelihood, model, rig, config.likelihood_settings, config.device),
                           obs)
        found.append((name, model, *_search_body(score, model, blob.centre, travel, rng, motions, settings,
                                                 in_hull)))
    poses = []
    for name, model, state, value, rival in sorted(found, key=lambda f: -f[3]):  # stable: the first of the best
        iyaw = model.dof_index("root_yaw")
        for _, other, x, other_value, _ in found:  # another body's pose facing the other way rivals it too
            if np.cos(x[other.dof_index("root_yaw")] - state[iyaw]) < 0:
                rival = max(rival, other_value)
        dice = silhouette_dice(render_silhouettes(model, state, rig), obs.masks)
        # a person who stands still is always in doubt: the likelihood prefers his true heading to the
        # twin's by 0.1-0.9 log units, no more than two climbs of one pose differ (docs/tuning.md, "The
        # heading of a person who stands still")
        doubt = travel is None or rival > value - AMBIGUOUS_MARGIN
        pose = FirstPose(frame=frame, joints=joint_positions(model, state[None])[0], source="search",
                         confidence=dice, ambiguous=not config.facing and doubt, proportions=name)
        poses.append((pose, model, state))
    return poses


def first_poses(sequence: Sequence, config: TrackConfig, views: tuple[str, ...]) -> list[FirstPose]:
    """The pose at frame ``config.start``: the file's row for that frame, else the keypoints', else those
    found from the images, one per body, the best-scoring first (the module docstring's order)."""
    rig = sequence.rig.subset(list(views))
    facing_direction(config.facing, sequence.rig, None)  # a bad hint is an error, file or not
    pose = _from_file(sequence, config.start, rig) or _from_keypoints(sequence, config.start, views)
    if pose is not None:
        return [pose]
    return [p for p, _, _ in find_first_poses(sequence, config.start, views, config, search_seed(config.seed))]


# ------------------------------------------------------------------ writing


def write_init(path: Path, pose: FirstPose) -> None:
    """``init_joints.csv``: the pose's row, with a last column ``confidence`` (readers ignore it)."""
    with CsvRowWriter(path, [*CSV_COLUMNS, "confidence"], allow_nonfinite=True) as out:
        out.write_row([pose.frame, *pose.joints.reshape(-1).tolist(), pose.confidence])


def init_overlay(sequence: Sequence, views: tuple[str, ...], model: BodyModel, state: NDArray[np.float64],
                 frame: int, path: Path, caption: str = "") -> None:
    """An image to check a first pose by eye: the frame in every view, the posed model drawn on it.

    state (D,) of ``model``; written as PNG to ``path``.
    """
    from markerless.viz import draw_overlay, overlay_geometry, tile_views

    rig = sequence.rig.subset(list(views))
    geo = overlay_geometry(model, np.asarray(state, float)[None], rig)
    tiles = [draw_overlay(sequence.read_frame(name, frame), geo.polygons[v, 0], geo.joints2d[v, 0],
                          text=f"{name}  frame {frame}  {caption}") for v, name in enumerate(views)]
    cv2.imwrite(str(path), tile_views(tiles, width=1600))
