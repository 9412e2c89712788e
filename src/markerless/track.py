"""The tracking runner: a sequence folder in, ``markerless track`` outputs out.

Stages, in order (DESIGN.md §1): open and validate the sequence → the first
pose, from ``init_joints.csv`` or found from the images (:mod:`markerless.first_pose`)
→ fit the subject to it (and its radii to the first frames' silhouettes,
:func:`body_shape`; a search's bodies, the likelier there, and the found pose settled
over them, :func:`chosen_start`) → build the likelihood and the
filter → for each frame, observe (masks, edge maps) and step the filter → write the
results.

Results are written as frames complete: ``joints3d.csv`` and ``angles.csv``
gain one flushed row per frame, so an interrupted run keeps what it computed.
Every ``checkpoint_every`` frames the new frames' arrays and the filter's and
generator's state go to ``OUT/checkpoint/``, from which ``--resume`` continues
bit for bit; ``track.npz`` and ``motion.bvh`` (the fitted skeleton and its
rotations, for Blender) are written when the run ends. ``run.toml`` holds the
exact configuration (:class:`markerless.config.TrackConfig`), seed and version;
running the same configuration again reproduces the outputs bit for bit.
"""

from __future__ import annotations

import functools
import json
import os
import re
import shutil
import time
from collections.abc import Callable, Sequence as SequenceOf
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from markerless.body import BodyModel, joint_positions, load_preset
from markerless.body.fit import fit_subject_frames
from markerless.config import TrackConfig, make_filter
from markerless.confidence import frame_spread, off_silhouette, smooth_spread
from markerless.dynamics import load_delta
from markerless.errors import InputError
from markerless.export import write_model_bvh
from markerless.first_pose import FirstPose, find_first_poses, first_poses, search_seed, write_init
from markerless.io.joints_csv import CsvRowWriter, JointsCsvWriter
from markerless.io.run import DERIVED_FILES, clear_run, run_files
from markerless.io.sequence import Sequence, open_sequence
from markerless.joints import JOINT_NAMES
from markerless.likelihood import FrameScore, make_likelihood
from markerless.observe import KeypointFrame, frame_keypoints, iter_observations, prefetch, projected_keypoints
from markerless.outline import render_silhouettes
from markerless.initialise import prior_states, silhouette_dice
from markerless.recovery import LostDetector, RecoverySettings, joints_off_silhouettes, recover
from markerless.shape import fit_radii
from markerless.threads import ThreadGovernor
from markerless.scene import learn_plates, near_model, read_plates


@dataclass
class TrackResult:
    """What a run produced (also in ``track.npz``)."""

    frames: np.ndarray  # (F,)
    states: np.ndarray  # (F, D)
    joints3d: np.ndarray  # (F, J, 3)
    log_likelihood: np.ndarray  # (F,)
    n_evaluations: np.ndarray  # (F,)
    seconds: np.ndarray  # (F,) filter time per frame
    empty_views: np.ndarray  # (F,) views with no foreground: > 0 marks a low-confidence frame
    damaged_images: np.ndarray  # (F, V) bool: the view's image was unreadable (or wrongly sized); its mask was used
    joint_spread_mm: np.ndarray  # (F, J) per-joint spread over the run's frames, eq. (5) of markerless.confidence
    off_silhouettes: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (F,) joints off the foreground
    lost: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (F,) the track was lost there
    recovered: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (F,) ... and found again
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)  # (F, ...) each
    joint_spread_frame_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, len(JOINT_NAMES))))  # (F, J) eq. (4)


def initial_subject(model: BodyModel, joints: np.ndarray, sizing: np.ndarray | None = None
                    ) -> tuple[BodyModel, np.ndarray, np.ndarray]:
    """Fit the subject to its first pose's joints (J, 3): (model, state (D,), residuals (J,)).

    ``sizing (F, J, 3)``: frames whose joints size it, the first pose's first
    (``FirstPose.sizing``, :func:`~markerless.body.fit.fit_subject_frames`); else
    the first pose's alone.
    """
    frames = np.ascontiguousarray(joints if sizing is None else sizing, dtype=np.float64).reshape(-1, 15, 3)
    fit = _fit_subject_memo(model, frames.tobytes())
    return fit.model, fit.state.copy(), fit.residuals.copy()


@functools.lru_cache(maxsize=16)
def _fit_subject_memo(model: BodyModel, joints: bytes):
    """:func:`fit_subject_frames` once per model and joints (it is deterministic; sweeps reuse it)."""
    return fit_subject_frames(model, np.frombuffer(joints, dtype=np.float64).reshape(-1, 15, 3))


def subject_arrays(model: BodyModel, body: str) -> dict[str, np.ndarray]:
    """The fitted subject's sizes, stored in ``track.npz`` so later stages rebuild the same model."""
    preset = load_preset(body)
    return dict(
        subject_lengths=np.array([p.length for p in model.parts]),
        subject_offsets=model.offsets,
        subject_radius_scale=model.radii[:, 0] / preset.radii[:, 0],
    )


def run_delta(model: BodyModel, config: TrackConfig) -> np.ndarray:
    """δ ``(D,)`` of a run: ``config.delta_file``'s (else the one shipped for ``model``), times ``delta_scale``."""
    return load_delta(model, config.delta_file or None) * config.delta_scale


SHAPE_STREAM = 2
"""The run's seed and this number seed the shape fit's own track of the first frames."""


def body_shape(sequence: Sequence, views: tuple[str, ...], config: TrackConfig, model: BodyModel,
               state0: np.ndarray, delta: np.ndarray,
               plates: dict[str, np.ndarray] | None = None) -> tuple[BodyModel, np.ndarray, float]:
    """The subject with the radii of ``config.shape`` (an earlier run) or fitted over ``config.shape_frames``.

    The fit tracks the first frames with ``model`` (its own generator, so the run
    itself draws as it would without), then :func:`markerless.shape.fit_radii`
    finds per-part factors on the radii from those estimates. Returns the model,
    the factors ``(K,)`` (ones when neither is asked for) and the summed
    log-likelihood of those estimates with the fitted radii (NaN where nothing was
    fitted). ``plates``: the learnt background plates of the run
    (:func:`markerless.scene.learn_plates`).
    """
    if config.shape:
        earlier = Path(config.shape) / "track.npz"
        try:
            with np.load(earlier, allow_pickle=False) as npz:
                scale = np.asarray(npz["subject_radius_scale"], dtype=np.float64)
        except (OSError, KeyError, ValueError) as exc:
            raise InputError(f"cannot read the earlier run's radii: {exc}", path=earlier, field="shape") from None
        if scale.shape != (model.K,):
            raise InputError(f"holds radii for {scale.shape[0]} parts, the body model has {model.K}", path=earlier,
                             field="shape")
        factor = scale / subject_arrays(model, config.body)["subject_radius_scale"]
        return model.with_sizes(radius_scale=factor), factor, float("nan")
    if config.shape_frames == 0:
        return model, np.ones(model.K), float("nan")
    rig = sequence.rig.subset(list(views))
    flt = make_filter(config, model, delta, n_views=len(views))
    flt.initialise(state0, np.random.default_rng([config.seed, SHAPE_STREAM]))
    likelihood = make_likelihood(config.likelihood, model, rig, config.likelihood_settings, config.device)
    stop = min(config.start + config.shape_frames, sequence.n_frames)
    frames, previous = [], state0
    for _, obs in prefetch(iter_observations(sequence, config.observe_params, views, config.start, stop, plates)):
        obs = near_model(obs, model, previous, rig, config, in_place=True)  # as the run sees it: near the body
        previous = flt.step(FrameScore(likelihood, obs)).estimate
        frames.append((obs, previous))

    def total(m: BodyModel) -> float:
        lik = make_likelihood(config.likelihood, m, rig, config.likelihood_settings, config.device)
        return sum(float(lik(x[None], obs).total[0]) for obs, x in frames)

    factor = fit_radii(model, total)
    fitted = model.with_sizes(radius_scale=factor)
    return fitted, factor, total(fitted)


@dataclass(frozen=True)
class Start:
    """What a run starts from: its first pose, the subject fitted to it and the shape fit's result."""

    pose: FirstPose
    model: BodyModel  # the subject, with the shape fit's radii
    state: np.ndarray  # (D,) the subject at the first pose
    residuals: np.ndarray  # (J,) mm, the subject fit's residuals at the pose's joints
    radius_factor: np.ndarray  # (K,) the shape fit's factors
    fit_log_likelihood: float  # summed over the shape fit's frames; NaN where nothing was fitted


def likeliest_start(sequence: Sequence, views: tuple[str, ...], config: TrackConfig, poses: list[FirstPose],
                    delta: np.ndarray, plates: dict[str, np.ndarray] | None = None) -> Start:
    """The subject fitted to each first pose (:func:`initial_subject`, :func:`body_shape`); the likeliest wins.

    A search from the images finds one pose per body it sizes to the person
    (:func:`markerless.first_pose.find_first_poses`), and one frame's silhouettes tell
    the bodies' proportions apart poorly: the body that a frame's search prefers is
    often not the one whose joints lie nearer the person's (docs/tuning.md, "The body
    chosen over the first frames"). Each is tracked over the shape fit's frames and
    its radii fitted; the one whose estimates there score the higher summed
    log-likelihood wins, the first of ``poses`` (the frame's best) on a tie or where
    nothing was fitted (``shape`` given, ``shape_frames = 0``).
    """
    best = None
    for pose in poses:
        model, state0, residuals = initial_subject(load_preset(config.body), pose.joints, pose.sizing)
        model, factor, total = body_shape(sequence, views, config, model, state0, delta, plates)
        if best is None or total > best.fit_log_likelihood:  # NaN never wins
            best = Start(pose, model, state0, residuals, factor, total)
        if np.isnan(total):
            break  # nothing to compare the bodies by
    return best


SETTLE_STREAM = 4
"""The run's seed and this number seed the settling of a found first pose (:func:`settled_start`)."""


def settled_start(sequence: Sequence, views: tuple[str, ...], config: TrackConfig, start: Start,
                  delta: np.ndarray, plates: dict[str, np.ndarray] | None = None) -> Start:
    """A first pose found from the images, tracked over the shape fit's frames and back to its own frame.

    The search sees one frame; the filter, given a few, moves a misplaced limb to where
    the person's motion puts it. So the found pose is tracked forward over the
    ``shape_frames`` frames from ``config.start`` with the fitted subject (its own
    generator), then backward to ``config.start``. Where the estimate there scores higher
    than the found pose on that frame, it is the run's first pose (its silhouette
    agreement recomputed); docs/tuning.md, "The first pose settled over the first frames".
    Poses from a file or from keypoints, and runs with fewer than 2 such frames, are
    returned as they are.
    """
    n = min(config.shape_frames, sequence.n_frames - config.start)
    if start.pose.source != "search" or n < 2:
        return start
    model, rig = start.model, sequence.rig.subset(list(views))
    likelihood = make_likelihood(config.likelihood, model, rig, config.likelihood_settings, config.device)
    flt = make_filter(config, model, delta, n_views=len(views))
    flt.initialise(start.state, np.random.default_rng([config.seed, SETTLE_STREAM]))
    frames = [obs for _, obs in iter_observations(sequence, config.observe_params, views, config.start,
                                                  config.start + n, plates)]
    x = start.state
    for obs in frames + frames[-2::-1]:  # forward to the last frame, then back to the first
        x = flt.step(FrameScore(likelihood, near_model(obs, model, x, rig, config))).estimate
    before, after = likelihood(np.stack([start.state, x]), frames[0]).total  # both against the whole foreground
    if not after > before:
        return start  # the search's pose explains its frame better: the filter's own error would only add
    dice = silhouette_dice(render_silhouettes(model, x, rig), frames[0].masks)
    pose = replace(start.pose, joints=joint_positions(model, x[None])[0], confidence=dice)
    return replace(start, pose=pose, state=x)


def chosen_start(sequence: Sequence, views: tuple[str, ...], config: TrackConfig, poses: list[FirstPose],
                 delta: np.ndarray, plates: dict[str, np.ndarray] | None = None) -> Start:
    """What a run starts from, given its candidate first poses (:func:`first_poses`): the likeliest
    (:func:`likeliest_start`) and, where the search found it, settled over the first frames
    (:func:`settled_start`). ``markerless track`` and ``markerless init`` both start this way."""
    start = likeliest_start(sequence, views, config, poses, delta, plates)
    return settled_start(sequence, views, config, start, delta, plates)


def found_first_pose(sequence: Sequence, views: tuple[str, ...], config: TrackConfig,
                     motions: tuple[np.ndarray, ...] = ()) -> tuple[FirstPose, BodyModel, np.ndarray]:
    """``markerless init``: the pose at frame ``config.start`` found from the images, as a run without
    ``init_joints.csv`` starts from it (:func:`find_first_poses`, :func:`chosen_start`).

    Returns the pose, the subject fitted to it and its state (D,). ``motions``: extra
    prior clips, ``(F, 15, 3)`` joints each.
    """
    found = find_first_poses(sequence, config.start, views, config, search_seed(config.seed), motions)
    model = initial_subject(load_preset(config.body), found[0][0].joints)[0]
    start = chosen_start(sequence, views, config, [pose for pose, _, _ in found], run_delta(model, config))
    return start.pose, start.model, start.state


def keypoint_reader(sequence: Sequence, views: tuple[str, ...], rig) -> Callable[[int, np.ndarray], KeypointFrame]:
    """``read(frame, previous estimate's joints (J, 3)) -> KeypointFrame``: each view's detections at the
    frame, one person per view, the one nearest the previous estimate (:mod:`markerless.observe.keypoints`).

    Raises
    ------
    InputError
        (naming the folder) No view has a ``keypoints/<cam>/`` folder.
    """
    have = [v for v in views if sequence.has_keypoints(v)]
    if not have:
        raise InputError(f"--keypoints: none of the cameras {list(views)} has a keypoints/<cam>/ folder of 2D "
                         "keypoint files (markerless.io.keypoints)", path=sequence.root / "keypoints",
                         field="keypoints")

    def read(frame: int, joints: np.ndarray) -> KeypointFrame:
        detections = [sequence.read_keypoints(v, frame) if v in have else None for v in views]
        return frame_keypoints(detections, rig.project(joints))  # reference (V, J, 2)

    return read


def _savez_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez`` to a temporary file, then rename: a crash never leaves half a file.

    The temporary name ends in ``.tmp``, so a half-written file never looks like
    a checkpoint chunk (``frames_*.npz``) to :func:`_resume`.
    """
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:  # a file object: np.savez would append ".npz" to a name
        np.savez(fh, **arrays)
    os.replace(tmp, path)


def angles_row(model: BodyModel, frame: int, state: np.ndarray) -> list:
    """One ``angles.csv`` row: the frame, then translations in mm and rotations in degrees."""
    values = np.where(model.is_rotation, np.rad2deg(state), state)
    return [frame, *values.tolist()]


def step_spread(model: BodyModel, rig, step, masks: np.ndarray, scored: Callable, scored_parts: Callable
                ) -> np.ndarray:
    """``(J,)`` mm: a filter step's joint spread (eq. 4 of :mod:`markerless.confidence`), from the states
    ``scored(step)`` and ``scored_parts(step)`` return (``Filter.scored``, ``Filter.scored_parts``) and the
    estimate's joints against the frame's masks ``(V, H, W)``."""
    off = off_silhouette(rig, masks, joint_positions(model, step.estimate[None])[0])
    return frame_spread(model, step.estimate, *scored(step), *scored_parts(step), off)


def write_motion(out: Path, model: BodyModel, frames: np.ndarray, states: np.ndarray, fps: float) -> np.ndarray:
    """A run folder's ``joints3d.csv``, ``angles.csv`` and ``motion.bvh`` of the states ``(F, D)`` of
    ``frames (F,)``, at once (what ``smooth`` and ``refine`` write; ``track`` writes them frame by frame).
    Returns the joints ``(F, J, 3)``."""
    joints = joint_positions(model, states)
    with JointsCsvWriter(out / "joints3d.csv") as jcsv, \
            CsvRowWriter(out / "angles.csv", ["frame", *model.dof_names]) as acsv:
        for f, state, joint in zip(np.asarray(frames).tolist(), states, joints):
            jcsv.write(f, joint)
            acsv.write_row(angles_row(model, f, state))
    write_model_bvh(out / "motion.bvh", model, states, fps)
    return joints


class _Recorder:
    """The per-frame results of a run so far, as lists that become ``track.npz`` arrays.

    Each frame's joint spread (:func:`markerless.confidence.frame_spread`, eq. 4) is
    computed here from the states the filter scored (``scored(step)``,
    ``scored_parts(step)``) and the frame's masks, and the clouds are let go. The spread
    a run reports, eq. (5), is taken from those over the rows a result holds
    (:func:`~markerless.confidence.smooth_spread`): over the whole run in ``track.npz``.
    """

    KEYS = ("frames", "states", "log_likelihood", "n_evaluations", "seconds", "empty_views", "damaged_images",
            "joint_spread_frame_mm", "off_silhouettes", "lost", "recovered")

    def __init__(self, model: BodyModel, rig, scored: Callable, scored_parts: Callable) -> None:
        self.model, self.rig, self.n_views = model, rig, len(rig)
        self.scored, self.scored_parts = scored, scored_parts
        self.lists: dict[str, list] = {k: [] for k in self.KEYS}
        self.diags: dict[str, list] = {}

    def __len__(self) -> int:
        return len(self.lists["frames"])

    def append(self, f: int, step, masks: np.ndarray, seconds: float, empty_views: int, damaged: np.ndarray,
               track: tuple[float, bool, bool]) -> None:
        """One frame: its step, masks (V, H, W), filter time, empty views, damaged images (V,) and
        (joints off the silhouettes, lost, recovered) of :class:`_Recovery`."""
        values = (f, step.estimate, step.log_likelihood, step.n_evaluations, seconds, empty_views, damaged,
                  step_spread(self.model, self.rig, step, masks, self.scored, self.scored_parts), *track)
        for key, value in zip(self.KEYS, values):
            self.lists[key].append(value)
        for k, v in step.diagnostics.items():
            if np.size(v) <= self.model.D:  # scalars and states; particle clouds are not kept
                self.diags.setdefault(k, []).append(v)

    def result(self, since: int = 0) -> TrackResult:
        """The results of the frames from row ``since`` on (a checkpoint saves only its new rows)."""
        rows = {k: v[since:] for k, v in self.lists.items()}
        F, D = len(rows["frames"]), self.model.D
        states = np.array(rows["states"], dtype=np.float64).reshape(F, D)
        spread = np.array(rows["joint_spread_frame_mm"], dtype=np.float64).reshape(F, len(JOINT_NAMES))
        return TrackResult(
            frames=np.array(rows["frames"], dtype=np.int64), states=states,
            joints3d=joint_positions(self.model, states) if F else np.zeros((0, len(JOINT_NAMES), 3)),
            log_likelihood=np.array(rows["log_likelihood"], dtype=np.float64),
            n_evaluations=np.array(rows["n_evaluations"], dtype=np.int64),
            seconds=np.array(rows["seconds"], dtype=np.float64),
            empty_views=np.array(rows["empty_views"], dtype=np.int64),
            damaged_images=np.array(rows["damaged_images"], dtype=bool).reshape(F, self.n_views),
            joint_spread_mm=smooth_spread(spread),
            off_silhouettes=np.array(rows["off_silhouettes"], dtype=np.float64),
            lost=np.array(rows["lost"], dtype=bool), recovered=np.array(rows["recovered"], dtype=bool),
            diagnostics={k: np.array(v[since:]) for k, v in self.diags.items()}, joint_spread_frame_mm=spread,
        )

    def arrays(self, since: int = 0) -> dict[str, np.ndarray]:
        """The ``track.npz`` arrays of the frames from row ``since`` on."""
        r = self.result(since)
        return dict(frames=r.frames, states=r.states, joints3d=r.joints3d, log_likelihood=r.log_likelihood,
                    n_evaluations=r.n_evaluations, seconds=r.seconds, empty_views=r.empty_views,
                    damaged_images=r.damaged_images, joint_spread_mm=r.joint_spread_mm,
                    joint_spread_frame_mm=r.joint_spread_frame_mm,
                    off_silhouettes=r.off_silhouettes, lost=r.lost, recovered=r.recovered,
                    dof_names=np.array(self.model.dof_names), joint_names=np.array(JOINT_NAMES),
                    **{f"diag_{k}": v for k, v in r.diagnostics.items()})

    def restore(self, chunks: list[dict[str, np.ndarray]]) -> None:
        """Refill from checkpoint chunks, oldest first (inverse of :meth:`arrays`)."""
        for key in self.KEYS:
            self.lists[key] = [row for c in chunks for row in c[key]]
        diag_keys = [k for k in chunks[0] if k.startswith("diag_")] if chunks else []
        self.diags = {k[5:]: [row for c in chunks for row in c[k]] for k in diag_keys}


RECOVER_STREAM = 3
"""The run's seed and this number seed the searches for a lost person."""


class _Recovery:
    """The lost-track detector of a run, its searches and the last good state (:mod:`markerless.recovery`)."""

    def __init__(self, config: TrackConfig, model: BodyModel, rig, state0: np.ndarray) -> None:
        self.enabled = config.recover and len(rig) >= 2
        self.model, self.rig, self.seed = model, rig, config.seed
        self.settings = RecoverySettings(wait=config.recover_wait)
        self.detector = LostDetector(self.settings)
        self.rng = np.random.default_rng([config.seed, RECOVER_STREAM])
        self.last_good = state0
        self.next_search = 0  # the first frame a search may run: ``wait`` frames after one that found nothing better
        self._prior: np.ndarray | None = None

    def after_step(self, f: int, step, obs, score, flt, rng) -> tuple[object, tuple[float, bool, bool]]:
        """The step as it stands after the lost-track check, and (joints off, lost, recovered)."""
        off = joints_off_silhouettes(self.rig, obs.masks, joint_positions(self.model, step.estimate[None])[0])
        if not self.enabled or not obs.masks.any(axis=(1, 2)).all():  # a view without the person tells nothing
            return step, (off, False, False)
        if not self.detector.update(step.log_likelihood, off):
            self.last_good = step.estimate
            return step, (off, False, False)
        if f < self.next_search:  # lost, but the last search found nothing better a moment ago
            return step, (off, True, False)
        if self._prior is None:
            self._prior = prior_states(self.model)
        found = recover(score, self.model, self.rig, obs.masks, self.last_good, self._prior, self.rng,
                        self.settings, frame=f)
        if found is None or found.log_likelihood <= step.log_likelihood:
            self.next_search = f + self.settings.wait
            if found is None:
                return step, (off, True, False)
            return replace(step, n_evaluations=step.n_evaluations + found.evaluations), (off, True, False)  # counted
        flt.initialise(found.state, rng)  # the filter starts again from the person found
        self.detector.found(found.log_likelihood)
        self.last_good = found.state
        off = joints_off_silhouettes(self.rig, obs.masks, joint_positions(self.model, found.state[None])[0])
        return replace(step, estimate=found.state.copy(), log_likelihood=found.log_likelihood,
                       n_evaluations=step.n_evaluations + found.evaluations), (off, True, True)

    def restore(self, recorder: _Recorder, rng_state: dict) -> None:
        """The detector and last good state as they were after the recorder's frames (a resumed run)."""
        self.rng.bit_generator.state = rng_state
        lists = recorder.lists
        for f, ll, off, empty, lost, found, x in zip(lists["frames"], lists["log_likelihood"],
                                                      lists["off_silhouettes"], lists["empty_views"], lists["lost"],
                                                      lists["recovered"], lists["states"]):
            if not self.enabled or empty:
                continue
            if found:
                self.detector.found(ll)
            else:
                self.detector.update(ll, off)
            if not lost or found:
                self.last_good = np.asarray(x)
            elif f >= self.next_search:  # lost, searched and not found
                self.next_search = f + self.settings.wait


CHECKPOINT = "checkpoint"
"""The folder ``track --resume`` continues from; removed when a run completes."""


def write_spread_csv(path: Path, frames: np.ndarray, spread: np.ndarray) -> None:
    """``joint_spread.csv``: a run's joint spread ``(F, J)`` mm (eq. 5 of :mod:`markerless.confidence`) of
    ``frames (F,)``, written beside ``path`` (its name ending in ``.tmp``, as :func:`_savez_atomic`'s) and
    moved over it."""
    tmp = path.with_name(path.name + ".tmp")
    with CsvRowWriter(tmp, ["frame", *JOINT_NAMES], allow_nonfinite=True) as out:
        for f, row in zip(frames, spread):
            out.write_row([int(f), *np.round(row, 3).tolist()])
    os.replace(tmp, path)


def _write_checkpoint(out: Path, recorder: _Recorder, flt, rng: np.random.Generator, since: int,
                      recover_rng: np.random.Generator) -> None:
    """Save the frames since the last checkpoint, then the filter and generator state.

    Each checkpoint adds one small chunk file (the work is proportional to the
    frames, not to the frames squared) and replaces ``state.npz``, written last:
    a crash between the two leaves an extra chunk that the resume ignores.
    """
    folder = out / CHECKPOINT
    folder.mkdir(exist_ok=True)
    done = len(recorder)
    _savez_atomic(folder / f"frames_{done:09d}.npz", recorder.arrays(since))
    state = {f"filter_{k}": v for k, v in flt.get_state().items()}
    _savez_atomic(folder / "state.npz", {**state, "done": np.array(done),
                                         "rng_state": np.array(json.dumps(rng.bit_generator.state)),
                                         "recover_rng_state": np.array(json.dumps(recover_rng.bit_generator.state))})


def _resume(out: Path, config: TrackConfig, recorder: _Recorder, flt,
            recovery: _Recovery) -> np.random.Generator:
    """Restore a run interrupted after its last checkpoint (filter, recorder, lost-track detector);
    returns its generator."""
    folder = out / CHECKPOINT
    saved, _ = TrackConfig.from_toml(out / "run.toml")
    if saved != config:
        raise InputError("cannot resume: run.toml differs from this run's settings "
                         "(resume with --config OUT/run.toml, or start afresh)", path=out / "run.toml")
    with np.load(folder / "state.npz", allow_pickle=False) as npz:
        state = {k: npz[k] for k in npz.files}
    done = int(state["done"])
    chunks = []
    for path in sorted(folder.glob("frames_*.npz")):
        number = re.fullmatch(r"frames_(\d+)\.npz", path.name)  # not a stray half-written file
        if number is not None and int(number.group(1)) <= done:
            with np.load(path, allow_pickle=False) as npz:
                chunks.append({k: npz[k] for k in npz.files})
    recorder.restore(chunks)
    if len(recorder) != done:
        raise InputError(f"cannot resume: the checkpoint holds {len(recorder)} of {done} frames", path=folder)
    rng = np.random.default_rng()
    rng.bit_generator.state = json.loads(str(state["rng_state"]))
    flt.set_state({k[7:]: v for k, v in state.items() if k.startswith("filter_")}, rng)
    recovery.restore(recorder, json.loads(str(state["recover_rng_state"])))
    return rng


def _prepare_output(out: Path, resume: bool, overwrite: bool) -> bool:
    """Make ``out`` ready for a run; True when the run resumes from a checkpoint there.

    With ``resume`` and a checkpoint, the run continues; the files made from a
    finished run (:data:`~markerless.io.run.DERIVED_FILES`) are removed. Otherwise
    ``out`` must hold none of :data:`~markerless.io.run.RUN_FILES`, unless
    ``overwrite`` (or ``resume`` of a run stopped before its first checkpoint,
    which left no ``track.npz``): those files, and only those, are removed first.
    """
    out.mkdir(parents=True, exist_ok=True)
    if resume and (out / CHECKPOINT / "state.npz").is_file():
        clear_run(out, DERIVED_FILES)
        return True
    held = run_files(out)
    if held and not overwrite and resume and "track.npz" in held:
        raise InputError("holds a finished run, with no checkpoint to resume from; pass --overwrite to track it "
                         "again", path=out, field="--resume")
    if held and not overwrite and not resume:
        raise InputError(f"already holds a run ({', '.join(held)}); pass --overwrite to replace it, or --resume "
                         "to continue an interrupted one", path=out, field="--out")
    clear_run(out)
    return False


def track_sequence(
    seq_path: str | Path,
    out: str | Path,
    config: TrackConfig = TrackConfig(),
    progress: Callable[[int, int, float, float], None] | None = None,
    resume: bool = False,
    collectors: SequenceOf[Callable[..., None]] = (),
    started: Callable[[int, int], None] | None = None,
    overwrite: bool = False,
    say: Callable[[str], None] | None = None,
) -> TrackResult:
    """Track a sequence folder and write the outputs of DESIGN.md §5 into ``out``.

    progress(f, n_frames, fps, log_likelihood) is called after each frame, and
    so is every collector, as ``collector(f, obs, step, model, rig)`` with the
    frame's Observation and the filter's full StepResult (particle clouds
    included): viewers and loggers watch the run without touching it. With
    ``resume``, a run interrupted in ``out`` continues from its last checkpoint
    (or from the start if it had none) and ends with the same outputs as an
    uninterrupted run (all but the wall times in ``seconds``). A folder that holds
    another run is refused unless ``overwrite``, which removes that run's files
    (:data:`~markerless.io.run.RUN_FILES`, nothing else) first. ``started(first, stop)``
    is called once the sequence is open and checked and the run is set up, before
    frame ``first`` is tracked (``stop``: the frame it ends before): a progress bar
    shown from there on never stands empty above a message about bad input.
    ``say(text)`` is told what the run decided on its own (a first pose found from
    the images, because ``init_joints.csv`` has no row for the start frame).

    numba's kernels run on every core, or on one while another program keeps the
    cores busy (:class:`markerless.threads.ThreadGovernor`; ``config.threads`` fixes
    the count); the count is restored on return.
    """
    with ThreadGovernor(fixed=config.threads) as threads:
        return _track(Path(seq_path), Path(out), config, progress, resume, collectors, started, overwrite, say,
                      threads)


def _track(seq_path: Path, out: Path, config: TrackConfig, progress, resume: bool, collectors, started,
           overwrite: bool, say, threads: ThreadGovernor) -> TrackResult:
    """:func:`track_sequence`'s work, its threads chosen by ``threads`` (at the start and as frames go)."""
    sequence = open_sequence(seq_path)
    if config.start >= sequence.n_frames:
        raise InputError(f"start = {config.start} is past the end: the sequence has {sequence.n_frames} frames "
                         f"(0 to {sequence.n_frames - 1})", path=seq_path, field="start")
    views = config.views or sequence.camera_names
    unknown = [v for v in views if v not in sequence.camera_names]
    if unknown:
        raise InputError(f"unknown cameras {unknown}; the sequence has {list(sequence.camera_names)}",
                         path=sequence.calibration_path, field="views")
    rig = sequence.rig.subset(list(views))
    read_keypoints = keypoint_reader(sequence, tuple(views), rig) if config.keypoints else None
    threads.update(0)
    poses = first_poses(sequence, config, tuple(views))
    model, state0, _ = initial_subject(load_preset(config.body), poses[0].joints, poses[0].sizing)
    delta = run_delta(model, config)
    resuming = _prepare_output(out, resume, overwrite)
    plates = read_plates(out) if resuming else learn_plates(sequence, list(views), config, model, state0, delta, out)
    start = chosen_start(sequence, tuple(views), config, poses, delta, plates)
    pose, model, state0, residuals, radius_factor = start.pose, start.model, start.state, start.residuals, \
        start.radius_factor
    if pose.source != "file" and say is not None:
        where = "no init_joints.csv" if sequence.init_joints_path is None else \
            f"init_joints.csv has no row for frame {config.start}"
        if pose.source == "keypoints":
            hint = "" if config.keypoints else "; --keypoints scores every frame against them too"
            say(f"{where}: the first pose is triangulated from keypoints/ (mean confidence {pose.confidence:.2f}), "
                f"the body's sizes from {len(pose.sizing)} frames of them{hint}")
        else:
            doubt = ("; the heading is ambiguous: check OUT/first_pose.csv, and say which way the person faces with "
                     "--facing if it is wrong" if pose.ambiguous else "")
            chosen = f", the likelier of {len(poses)} bodies over the first frames" if len(poses) > 1 else ""
            say(f"{where}: found the first pose from the images (markerless init), silhouette agreement "
                f"{pose.confidence:.2f} ({pose.proportions} proportions{chosen}){doubt}")
    likelihood = make_likelihood(config.likelihood, model, rig, config.likelihood_settings, config.device)
    flt = make_filter(config, model, delta, n_views=len(views))
    recorder = _Recorder(model, rig, flt.scored, flt.scored_parts)
    extra = dict(init_residuals_mm=residuals, init_frame=np.array(pose.frame), init_source=np.array(pose.source),
                 init_confidence=np.array(pose.confidence), init_ambiguous=np.array(pose.ambiguous),
                 init_proportions=np.array(pose.proportions),
                 initial_state=state0, delta=delta, views=np.array(views), fps=np.array(float(sequence.fps)),
                 likelihood_backend=np.array(likelihood.backend), shape_radius_factor=radius_factor,
                 **subject_arrays(model, config.body))

    fitted = np.where(np.isnan(pose.joints), joint_positions(model, state0[None])[0], pose.joints)
    write_init(out / "first_pose.csv", replace(pose, joints=fitted))  # what the run started from
    recovery = _Recovery(config, model, rig, state0)
    if resuming:
        rng = _resume(out, config, recorder, flt, recovery)
    else:
        rng = np.random.default_rng(config.seed)
        flt.initialise(state0, rng)
        (out / "run.toml").write_text(config.to_toml(seq_path.resolve()))
    done = saved = len(recorder)
    stop = sequence.n_frames if config.stop is None else min(config.stop, sequence.n_frames)
    if started is not None:
        started(config.start + done, stop)
    keep = done if done else None
    with JointsCsvWriter(out / "joints3d.csv", keep_rows=keep) as jcsv, \
            CsvRowWriter(out / "angles.csv", ["frame", *model.dof_names], keep_rows=keep) as acsv, \
            CsvRowWriter(out / "joint_spread.csv", ["frame", *JOINT_NAMES], keep_rows=keep,
                         allow_nonfinite=True) as scsv:  # NaN: no state with a finite likelihood
        observations = iter_observations(sequence, config.observe_params, views, config.start + done, stop, plates)
        previous = np.asarray(recorder.lists["states"][-1]) if done else state0
        for f, obs in prefetch(observations):  # the next frame is read while this one is tracked
            threads.update(f - config.start)
            obs = near_model(obs, model, previous, rig, config, in_place=True)  # drop what is far from the body
            if f == pose.frame and pose.source == "file" and config.anchor_start:
                obs.keypoints = projected_keypoints(rig, pose.joints)  # the user's joints, as evidence
            elif config.keypoints:
                obs.keypoints = read_keypoints(f, joint_positions(model, previous[None])[0])
            empty = int((~obs.masks.any(axis=(1, 2))).sum())  # views where the person is not seen
            t0 = time.perf_counter()
            score = FrameScore(likelihood, obs)
            step = flt.step(score)
            if f == pose.frame and pose.source == "file" and config.start_as_given:
                # the user's pose as far as the body reaches it, scored as the filters score their estimates
                step = replace(step, estimate=state0.copy(), log_likelihood=float(score(state0[None]).total[0]),
                               n_evaluations=step.n_evaluations + 1)
            step, tracked = recovery.after_step(f, step, obs, score, flt, rng)
            dt = time.perf_counter() - t0
            damaged = np.array([(v, f) in sequence.damaged for v in views])
            recorder.append(f, step, obs.masks, dt, empty, damaged, tracked)
            previous = step.estimate
            jcsv.write(f, joint_positions(model, step.estimate[None])[0])
            acsv.write_row(angles_row(model, f, step.estimate))
            scsv.write_row([f, *np.round(recorder.lists["joint_spread_frame_mm"][-1], 3).tolist()])
            if len(recorder) % config.checkpoint_every == 0:
                _write_checkpoint(out, recorder, flt, rng, since=saved, recover_rng=recovery.rng)
                saved = len(recorder)
            for collect in collectors:
                collect(f, obs, step, model, rig)
            if progress is not None:
                progress(f, stop, 1.0 / max(dt, 1e-9), step.log_likelihood)
    result = recorder.result()
    write_spread_csv(out / "joint_spread.csv", result.frames, result.joint_spread_mm)  # eq. (5), in place of eq. (4)
    _savez_atomic(out / "track.npz", {**recorder.arrays(), **extra})
    shutil.rmtree(out / CHECKPOINT, ignore_errors=True)
    if len(result.frames):
        write_model_bvh(out / "motion.bvh", model, result.states, sequence.fps)
    return result
