"""Offline refinement of a tracked run: the run's filter taken backwards, fused with the forward run.

A causal filter that loses a limb at frame t may find it again at t + 30, but the frames
between keep the lost limb. Offline, the frames after t are at hand. ``markerless refine
OUT --out REFINED`` (:func:`refine_run`) runs the same filter, with the run's body, δ,
likelihood and settings, from the run's last frame back to its first, and at every
frame keeps the likelier of two estimates, both scored with the likelihood of eq. (3)
of Dong & DeSouza against the frame's whole foreground:

    X_b(t) = the filter's estimate at frame t, tracked from X(t + 1)     (the backward step)
    X(t)   = argmax ℓ(x | frame t) over x ∈ {X_b(t), X_f(t)}             (the fusion)

where X_f(t) is the forward run's estimate and X(T) = X_f(T) at the last frame. Where the
forward estimate wins, the backward filter starts again from it (:func:`fuse_pass`).
So every frame scores at least as high as in the forward run, and a limb the forward
run found late is carried back through the frames where it had lost it. A second pass
goes forwards again over X in the same way, and so on, in turn (:data:`PASSES`).

On the tuning set one pass lowered the mean 3D error in every one of 9 runs (46.7 →
42.1 mm), where the forward filter with twice the particles, the same evaluations, did
not (47.1 mm); a second pass took it to 40.7 (docs/tuning.md, "A backward pass, fused
with the forward run"). Each pass costs the filter's time again, so this is a step of its
own, like ``markerless smooth``, and the forward run is kept.

The refined run is a run folder of the same layout (DESIGN.md §5): ``joints3d.csv``,
``angles.csv``, ``joint_spread.csv``, ``track.npz`` (every array of the source, with
``states``, ``joints3d``, ``log_likelihood`` and the spread those of the refined
estimates, plus ``refined_pass (F,)``, the pass each estimate comes from, 0 for the
forward run, and ``refine_n_evaluations (F,)``, the passes' likelihood evaluations beside
the forward run's ``n_evaluations``), ``run.toml`` (the source's, plus a ``[refine]``
table) and ``motion.bvh``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from markerless.body import joint_positions
from markerless.config import TrackConfig, make_filter
from markerless.confidence import smooth_spread
from markerless.errors import InputError
from markerless.export import run_fps
from markerless.filters.base import Filter
from markerless.io.run import check_derived_folder, clear_run, load_run
from markerless.io.sequence import open_sequence
from markerless.io.toml_text import toml_string
from markerless.joints import JOINT_NAMES
from markerless.likelihood import FrameScore, make_likelihood
from markerless.observe import Observation, iter_observations
from markerless.scene import near_model, read_plates
from markerless.track import keypoint_reader, step_spread, write_motion, write_spread_csv

__all__ = ["BLOCK_FRAMES", "PASSES", "REFINE_STREAM", "Pass", "RefineResult", "fuse_pass", "refine_run"]

REFINE_STREAM = 5
"""The run's seed, this number and the pass's number seed each pass's generator."""

PASSES = 2
"""Refining passes by default, backwards then forwards again: each gains about 1 mm on the tuning set for
the filter's time again, and 2 is a choice of cost (docs/tuning.md, "A backward pass, fused with the forward run")."""

BLOCK_FRAMES = 25
"""Frames read forwards at a time and tracked backwards: a video is decoded forwards."""


@dataclass(frozen=True)
class Pass:
    """One refining pass over F frames, in the pass's order (:func:`fuse_pass`)."""

    states: NDArray[np.float64]  # (F, D) X(t)
    kept: NDArray[np.bool_]  # (F,) where the previous estimate won
    log_likelihood: NDArray[np.float64]  # (F,) each step's estimate as the filter scored it; NaN where kept
    spread: NDArray[np.float64]  # (F, J) mm, each step's joint spread (eq. 4); NaN where kept
    n_evaluations: NDArray[np.int64]  # (F,) the pass's likelihood evaluations


@dataclass(frozen=True)
class RefineResult:
    """What :func:`refine_run` wrote: the folder, the frames, the passes, and in how many frames the forward
    run's estimate was kept."""

    out: Path
    n_frames: int
    passes: int
    n_from_forward: int


def fuse_pass(previous: NDArray[np.float64], observations: Iterable[Observation], flt: Filter,
              step_score: Callable[[int, Observation, NDArray[np.float64]], FrameScore],
              whole_score: Callable[[Observation, NDArray[np.float64]], NDArray[np.float64]],
              rng: np.random.Generator, spread: Callable[[object, Observation], NDArray[np.float64]]) -> Pass:
    """One pass of the module docstring, over F frames in the pass's order (backwards: the last frame first).

    Parameters
    ----------
    previous : (F, D)
        The estimates of the pass before (the forward run's, for the first), in the pass's order.
    observations:
        The F frames' observations, in the pass's order.
    flt:
        The run's filter (its settings, body and δ); (re)initialised here.
    step_score:
        ``(i, obs, x (D,)) -> FrameScore``: what the filter scores the pass's i-th frame with,
        given the estimate x of the frame before it in the pass (the run's foreground near the
        body, its keypoints).
    whole_score:
        ``(obs, states (2, D)) -> (2,)``: the log-likelihood of the two candidates against the
        frame's whole foreground.
    rng:
        The pass's generator.
    spread:
        ``(step, obs) -> (J,)``: a step's joint spread (eq. 4 of :mod:`markerless.confidence`).

    Returns
    -------
    Pass
    """
    F, D = previous.shape
    states, kept = np.empty((F, D)), np.ones(F, dtype=bool)
    log_likelihood, spreads = np.full(F, np.nan), np.full((F, len(JOINT_NAMES)), np.nan)
    evaluations = np.zeros(F, dtype=np.int64)
    x = previous[0]  # the pass's first frame is the last of the pass before: nothing to fuse there
    flt.initialise(x, rng)
    seen = 0
    for i, obs in enumerate(observations):
        if i > 0:
            step = flt.step(step_score(i, obs, x))
            mine, theirs = whole_score(obs, np.stack([step.estimate, previous[i]]))  # eq. (3), the fusion
            evaluations[i] = step.n_evaluations + 2
            if mine >= theirs:
                x, kept[i] = step.estimate, False
                log_likelihood[i], spreads[i] = step.log_likelihood, spread(step, obs)
            else:
                x = previous[i]
                flt.initialise(x, rng)  # the filter starts again from the previous estimate
        states[i] = x
        seen = i + 1
    if seen != F:
        raise ValueError(f"observations of {seen} frames for a pass over {F}")
    return Pass(states, kept, log_likelihood, spreads, evaluations)


def _backwards(sequence, config: TrackConfig, views: list[str], frames: NDArray[np.int64], plates):
    """The observations of ``frames`` (consecutive), last first, read forwards in blocks of BLOCK_FRAMES."""
    stop = int(frames[-1]) + 1
    while stop > frames[0]:
        start = max(int(frames[0]), stop - BLOCK_FRAMES)
        block = [obs for _, obs in iter_observations(sequence, config.observe_params, views, start, stop, plates)]
        if len(block) != stop - start:
            raise InputError(f"frames {start}-{stop - 1} could not all be read", path=sequence.root, frame=start)
        yield from reversed(block)
        stop = start


def refine_run(src: str | Path, out: str | Path, sequence: str | Path | None = None, passes: int = PASSES,
               overwrite: bool = False) -> RefineResult:
    """Write the run in ``src``, refined by ``passes`` passes (module docstring), as a run folder ``out``.

    ``sequence``: the run's sequence folder, if not where ``run.toml`` says.

    Raises
    ------
    InputError
        ``out`` is ``src`` or already holds a run (and not ``overwrite``); the source is not
        a complete run, was smoothed or refined already, or its frames are not consecutive;
        the sequence cannot be found.
    """
    src, out = Path(src), Path(out)
    if isinstance(passes, bool) or not isinstance(passes, int) or passes < 1:
        raise InputError(f"must be a whole number of 1 or more, got {passes!r}", field="passes")
    check_derived_folder(src, out, overwrite, "refined")
    run = load_run(src)
    for done in ("smoothing", "refine"):
        if done in run.settings:
            raise InputError(f"this run was {'smoothed' if done == 'smoothing' else 'refined'} already; refine the "
                             "forward run instead", path=src / "run.toml", field=done)
    if run.n_frames < 2 or np.any(np.diff(run.frames) != 1):
        raise InputError("a run of two consecutive frames or more is needed", path=src / "track.npz", field="frames")
    config, named = TrackConfig.from_toml(src / "run.toml")
    seq_path = Path(sequence) if sequence is not None else named
    if seq_path is None or not seq_path.is_dir():
        raise InputError(f"the run's sequence {str(seq_path)!r} is not a folder: pass --sequence",
                         path=src / "run.toml", field="sequence")
    seq = open_sequence(seq_path)
    views = list(run.views)
    model, rig = run.model, seq.rig.subset(views)
    likelihood = make_likelihood(config.likelihood, model, rig, config.likelihood_settings, config.device)
    flt = make_filter(config, model, np.asarray(run.arrays["delta"], dtype=np.float64), n_views=len(views))
    read_keypoints = keypoint_reader(seq, tuple(views), rig) if config.keypoints else None

    def step_score(t: int, obs: Observation, previous: np.ndarray) -> FrameScore:
        obs = near_model(obs, model, previous, rig, config)  # as the forward run saw its frames
        if read_keypoints is not None:
            obs.keypoints = read_keypoints(int(run.frames[t]), joint_positions(model, previous[None])[0])
        return FrameScore(likelihood, obs)

    states = run.states
    source = np.zeros(run.n_frames, dtype=np.int64)  # (F,) the pass each estimate comes from; 0: the forward run
    log_likelihood = run.log_likelihood.copy()
    frame_spreads = np.asarray(run.arrays["joint_spread_frame_mm"], dtype=np.float64).copy()
    evaluations = np.zeros(run.n_frames, dtype=np.int64)
    plates = read_plates(src)
    # the start frame's pose is the user's (init_joints.csv, TrackConfig.start_as_given): no pass replaces it
    given = config.start_as_given and str(run.arrays.get("init_source", "")) == "file"
    for k in range(1, passes + 1):
        backward = k % 2 == 1
        order = np.arange(run.n_frames)[::-1] if backward else np.arange(run.n_frames)  # (F,) rows, in pass order
        obs = (_backwards(seq, config, views, run.frames, plates) if backward else
               (o for _, o in iter_observations(seq, config.observe_params, views, int(run.frames[0]),
                                                int(run.frames[-1]) + 1, plates)))
        done = fuse_pass(states[order], obs, flt, lambda i, o, x: step_score(int(order[i]), o, x),
                         lambda o, x: likelihood(x, o).total, np.random.default_rng([config.seed, REFINE_STREAM, k]),
                         lambda step, o: step_spread(model, rig, step, o.masks, flt.scored, flt.scored_parts))
        states = done.states[::-1] if backward else done.states
        won = ~done.kept & ~(given & (order == 0))  # (F,) in pass order: the frames this pass's estimate won
        if given:
            states[0] = run.states[0]
        rows = order[won]
        source[rows], log_likelihood[rows] = k, done.log_likelihood[won]
        frame_spreads[rows] = done.spread[won]
        evaluations[order] += done.n_evaluations

    out.mkdir(parents=True, exist_ok=True)
    clear_run(out)  # a previous run's files (metrics, report, overlays) no longer apply
    joints = write_motion(out, model, run.frames, states, run_fps(run, src, None, default=seq.fps)[0])
    reported = smooth_spread(frame_spreads)
    write_spread_csv(out / "joint_spread.csv", run.frames, reported)
    arrays = {**run.arrays, "states": states, "joints3d": joints, "log_likelihood": log_likelihood,
              "joint_spread_frame_mm": frame_spreads, "joint_spread_mm": reported,
              "refined_pass": source, "refine_n_evaluations": evaluations}
    np.savez(out / "track.npz", **arrays)
    text = (src / "run.toml").read_text(encoding="utf-8")
    (out / "run.toml").write_text(
        text.rstrip("\n") + "\n\n# `markerless refine`: the run in `source`, taken backwards (then forwards, in "
        "turn) and fused\n# with its own estimates (markerless.refine).\n"
        f"[refine]\nsource = {toml_string(str(src.resolve()))}\npasses = {passes}\n"
        f"from_forward = {int((source == 0).sum())}\n", encoding="utf-8")
    return RefineResult(out, run.n_frames, passes, int((source == 0).sum()))
