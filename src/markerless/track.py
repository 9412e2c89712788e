"""The tracking runner: a sequence folder in, ``markerless track`` outputs out.

Stages, in order (DESIGN.md §1): open and validate the sequence → fit the
subject to ``init_joints.csv`` → build the likelihood and the filter → for each
frame, observe (masks, edge maps) and step the filter → write the results.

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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from markerless.body import BodyModel, joint_positions, load_preset
from markerless.body.fit import fit_subject
from markerless.config import TrackConfig, make_filter
from markerless.confidence import joint_spread
from markerless.dynamics import load_delta
from markerless.errors import InputError
from markerless.export import write_model_bvh
from markerless.io.joints_csv import CsvRowWriter, JointsCsvWriter, read_joints_csv
from markerless.io.run import DERIVED_FILES, clear_run, run_files
from markerless.io.sequence import Sequence, open_sequence
from markerless.joints import JOINT_NAMES
from markerless.likelihood import FrameScore, make_likelihood
from markerless.observe import iter_observations, prefetch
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
    joint_spread_mm: np.ndarray  # (F, J) per-joint spread of the scored states (markerless.confidence)
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)  # (F, ...) each


def initial_subject(model: BodyModel, sequence: Sequence) -> tuple[BodyModel, np.ndarray, np.ndarray]:
    """Fit the subject to the sequence's ``init_joints.csv``: (model, state (D,), residuals (J,))."""
    if sequence.init_joints_path is None:
        raise InputError("init_joints.csv is required to initialise the tracker", path=sequence.root)
    _, joints = read_joints_csv(sequence.init_joints_path)
    if len(joints) == 0:
        raise InputError("no frame: the tracker is initialised from the joints of the first row",
                         path=sequence.init_joints_path)
    fit = _fit_subject_memo(model, np.ascontiguousarray(joints[0], dtype=np.float64).tobytes())
    return fit.model, fit.state.copy(), fit.residuals.copy()


@functools.lru_cache(maxsize=16)
def _fit_subject_memo(model: BodyModel, joints: bytes):
    """:func:`fit_subject` once per model and joints (it is deterministic; sweeps reuse it)."""
    return fit_subject(model, np.frombuffer(joints, dtype=np.float64).reshape(-1, 3))


def subject_arrays(model: BodyModel, body: str) -> dict[str, np.ndarray]:
    """The fitted subject's sizes, stored in ``track.npz`` so later stages rebuild the same model."""
    preset = load_preset(body)
    return dict(
        subject_lengths=np.array([p.length for p in model.parts]),
        subject_offsets=model.offsets,
        subject_radius_scale=model.radii[:, 0] / preset.radii[:, 0],
    )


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


class _Recorder:
    """The per-frame results of a run so far, as lists that become ``track.npz`` arrays.

    Each frame's joint spread (:func:`markerless.confidence.joint_spread`) is computed
    here from the states the filter scored (``scored(step)``), and the clouds are let go.
    """

    KEYS = ("frames", "states", "log_likelihood", "n_evaluations", "seconds", "empty_views", "damaged_images",
            "joint_spread_mm")

    def __init__(self, model: BodyModel, n_views: int, scored: Callable) -> None:
        self.model, self.n_views, self.scored = model, n_views, scored
        self.lists: dict[str, list] = {k: [] for k in self.KEYS}
        self.diags: dict[str, list] = {}

    def __len__(self) -> int:
        return len(self.lists["frames"])

    def spread(self, step) -> np.ndarray:
        """``(J,)`` mm: the step's joint spread, from the states ``scored(step)`` returns."""
        states, ll = self.scored(step)
        centre = joint_positions(self.model, step.estimate[None])[0]
        return joint_spread(joint_positions(self.model, states), ll, centre)

    def append(self, f: int, step, seconds: float, empty_views: int, damaged: np.ndarray) -> None:
        values = (f, step.estimate, step.log_likelihood, step.n_evaluations, seconds, empty_views, damaged,
                  self.spread(step))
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
        return TrackResult(
            frames=np.array(rows["frames"], dtype=np.int64), states=states,
            joints3d=joint_positions(self.model, states) if F else np.zeros((0, len(JOINT_NAMES), 3)),
            log_likelihood=np.array(rows["log_likelihood"], dtype=np.float64),
            n_evaluations=np.array(rows["n_evaluations"], dtype=np.int64),
            seconds=np.array(rows["seconds"], dtype=np.float64),
            empty_views=np.array(rows["empty_views"], dtype=np.int64),
            damaged_images=np.array(rows["damaged_images"], dtype=bool).reshape(F, self.n_views),
            joint_spread_mm=np.array(rows["joint_spread_mm"], dtype=np.float64).reshape(F, len(JOINT_NAMES)),
            diagnostics={k: np.array(v[since:]) for k, v in self.diags.items()},
        )

    def arrays(self, since: int = 0) -> dict[str, np.ndarray]:
        """The ``track.npz`` arrays of the frames from row ``since`` on."""
        r = self.result(since)
        return dict(frames=r.frames, states=r.states, joints3d=r.joints3d, log_likelihood=r.log_likelihood,
                    n_evaluations=r.n_evaluations, seconds=r.seconds, empty_views=r.empty_views,
                    damaged_images=r.damaged_images, joint_spread_mm=r.joint_spread_mm,
                    dof_names=np.array(self.model.dof_names), joint_names=np.array(JOINT_NAMES),
                    **{f"diag_{k}": v for k, v in r.diagnostics.items()})

    def restore(self, chunks: list[dict[str, np.ndarray]]) -> None:
        """Refill from checkpoint chunks, oldest first (inverse of :meth:`arrays`)."""
        for key in self.KEYS:
            self.lists[key] = [row for c in chunks for row in c[key]]
        diag_keys = [k for k in chunks[0] if k.startswith("diag_")] if chunks else []
        self.diags = {k[5:]: [row for c in chunks for row in c[k]] for k in diag_keys}


CHECKPOINT = "checkpoint"
"""The folder ``track --resume`` continues from; removed when a run completes."""


def _write_checkpoint(out: Path, recorder: _Recorder, flt, rng: np.random.Generator, since: int) -> None:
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
                                         "rng_state": np.array(json.dumps(rng.bit_generator.state))})


def _resume(out: Path, config: TrackConfig, recorder: _Recorder, flt) -> np.random.Generator:
    """Restore a run interrupted after its last checkpoint; returns its generator."""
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
    """
    seq_path, out = Path(seq_path), Path(out)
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
    model, state0, residuals = initial_subject(load_preset(config.body), sequence)
    delta = load_delta(model, config.delta_file or None) * config.delta_scale
    likelihood = make_likelihood(config.likelihood, model, rig, config.likelihood_settings, config.device)
    flt = make_filter(config, model, delta, n_views=len(views))
    recorder = _Recorder(model, len(views), flt.scored)
    extra = dict(init_residuals_mm=residuals, initial_state=state0, delta=delta, views=np.array(views),
                 fps=np.array(float(sequence.fps)),
                 likelihood_backend=np.array(likelihood.backend),
                 **subject_arrays(model, config.body))

    resuming = _prepare_output(out, resume, overwrite)
    plates = read_plates(out) if resuming else learn_plates(sequence, list(views), config, model, state0, delta, out)
    if resuming:
        rng = _resume(out, config, recorder, flt)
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
            obs = near_model(obs, model, previous, rig, config)  # drop foreground far from the body
            empty = int((~obs.masks.any(axis=(1, 2))).sum())  # views where the person is not seen
            t0 = time.perf_counter()
            step = flt.step(FrameScore(likelihood, obs))
            dt = time.perf_counter() - t0
            recorder.append(f, step, dt, empty, np.array([(v, f) in sequence.damaged for v in views]))
            previous = step.estimate
            jcsv.write(f, joint_positions(model, step.estimate[None])[0])
            acsv.write_row(angles_row(model, f, step.estimate))
            scsv.write_row([f, *np.round(recorder.lists["joint_spread_mm"][-1], 3).tolist()])
            if len(recorder) % config.checkpoint_every == 0:
                _write_checkpoint(out, recorder, flt, rng, since=saved)
                saved = len(recorder)
            for collect in collectors:
                collect(f, obs, step, model, rig)
            if progress is not None:
                progress(f, stop, 1.0 / max(dt, 1e-9), step.log_likelihood)
    result = recorder.result()
    _savez_atomic(out / "track.npz", {**recorder.arrays(), **extra})
    shutil.rmtree(out / CHECKPOINT, ignore_errors=True)
    if len(result.frames):
        write_model_bvh(out / "motion.bvh", model, result.states, sequence.fps)
    return result
