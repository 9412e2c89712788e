"""The scene around the person in a run: learnt plates, and the foreground kept near the body.

Two things a real recording needs that a rendered one with plates does not.

**Plates for cameras without one** (:func:`learn_plates`). A camera with neither
``masks/`` nor ``background/`` gets a plate learnt from its own frames before tracking
(setting ``background = "median"``): the temporal median of frames sampled over the
run's frames (:mod:`markerless.observe.background`, which also says how many frames
and when the median is not trusted, and MOG2 takes over for that camera). Where the
person stands in the same pixels for more than half the samples, the median keeps
them; so, with ``background_refine``, a light track (the run's filter with a quarter
of its particles) runs over the frames against the median plates and finds the
person, and each camera's median is taken again without the pixels that the tracked
model's dilated silhouette covers in each sample (:func:`markerless.outline.model_regions`).
The plates go to ``OUT/learnt_plates/<cam>.png`` (lossless PNG) with
``plates.toml``, what was decided per camera; ``markerless evaluate`` subtracts the
same plates, and ``--resume`` reads them back instead of learning them again::

    plates = learn_plates(sequence, views, config, model, state0, delta, out)   # {camera: (H, W, 3) uint8}
    for f, obs in iter_observations(sequence, params, views, start, stop, plates): ...

**Only the foreground near the body** (:func:`near_model`). A second person or a
moving object elsewhere in a view must not pull the track: each view keeps the
foreground components that touch the previous frame's estimate, projected and grown
by ``near_model`` times its height (:func:`markerless.observe.keep_near`). It runs
where the estimate is known, in the tracking loop, after the prefetch thread has made
the frame's masks.
"""

from __future__ import annotations

import shutil
import warnings
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from markerless.body import BodyModel
from markerless.cameras import Rig
from markerless.config import TrackConfig, make_filter
from markerless.io.sequence import Sequence, SequenceWarning
from markerless.io.toml_text import toml_value
from markerless.likelihood import FrameScore, make_likelihood
from markerless.observe import (
    BackgroundParams, Observation, keep_near, learn_plate, mask_source, iter_observations, prefetch, sample_frames,
)
from markerless.outline import model_regions, region_radii, render_silhouettes

__all__ = ["PLATES", "learn_plates", "near_model", "read_plates"]

PLATES = "learnt_plates"
"""The run folder's sub-folder of learnt plates, ``<cam>.png`` each, and ``plates.toml``."""

LIGHT_SHARE = 4
"""The refining track uses the run's particle counts divided by this."""

EXCLUDE_MARGIN = 0.15
"""The refined median leaves out the tracked model's silhouette grown by this fraction of its
height: generous, for clothes and hair the model lacks and for the light track's errors."""


def near_model(obs: Observation, model: BodyModel, state: np.ndarray, rig: Rig, config: TrackConfig,
               in_place: bool = False) -> Observation:
    """``obs`` with only the foreground near ``state (D,)``'s projection (setting ``near_model``; 0: ``obs``).
    ``in_place``: ``obs`` itself is changed, for a caller that does not use it again (:func:`keep_near`)."""
    if config.near_model <= 0:
        return obs
    silhouettes = render_silhouettes(model, state, rig)  # (V, H, W)
    return keep_near(obs, silhouettes, config.observe_params, region_radii(silhouettes, config.near_model), in_place)


def _frame_range(sequence: Sequence, config: TrackConfig) -> tuple[int, int]:
    stop = sequence.n_frames if config.stop is None else min(config.stop, sequence.n_frames)
    return config.start, stop


def _locate(sequence: Sequence, views: list[str], plates: dict[str, np.ndarray], config: TrackConfig,
            model: BodyModel, state0: np.ndarray, delta: np.ndarray, frames: np.ndarray) -> dict[int, np.ndarray]:
    """The light track: the estimate ``(D,)`` at each of ``frames`` (K,), the run's filter at a quarter of its
    particles against ``plates``, from ``state0`` and the run's seed."""
    light = replace(config, coarse=max(1, config.coarse // LIGHT_SHARE), fine=max(1, config.fine // LIGHT_SHARE),
                    particles=max(1, config.particles // LIGHT_SHARE))
    rig = sequence.rig.subset(views)
    likelihood = make_likelihood(light.likelihood, model, rig, light.likelihood_settings, light.device)
    flt = make_filter(light, model, delta, n_views=len(views))
    flt.initialise(state0, np.random.default_rng(light.seed))
    wanted, found, previous = set(frames.tolist()), {}, state0
    start, _ = _frame_range(sequence, config)
    stream = iter_observations(sequence, light.observe_params, views, start, int(frames.max()) + 1, plates)
    for f, obs in prefetch(stream):
        obs = near_model(obs, model, previous, rig, light, in_place=True)  # the stream's, used once
        previous = flt.step(FrameScore(likelihood, obs)).estimate
        if f in wanted:
            found[f] = previous
    return found


def learn_plates(sequence: Sequence, views: list[str], config: TrackConfig, model: BodyModel, state0: np.ndarray,
                 delta: np.ndarray, out: Path | None = None, params: BackgroundParams = BackgroundParams()
                 ) -> dict[str, np.ndarray]:
    """Plates for the cameras of ``views`` that have neither masks nor a plate (setting ``background``).

    Parameters
    ----------
    sequence, views:
        The sequence and the run's cameras.
    config:
        The run's settings (``background``, ``background_refine``, the frame range,
        the filter of the refining track).
    model, state0, delta:
        The fitted body model, its state ``(D,)`` at the first frame and δ ``(D,)``,
        for the refining track.
    out:
        The run folder; the plates are written to ``out/learnt_plates/`` (None: not written).
    params:
        How many frames, and when a median is not trusted.

    Returns
    -------
    dict
        Camera name -> ``(H, W, 3)`` uint8 BGR plate, for each camera whose median is
        reliable; the others (and every camera with ``background = "mog"``) are left
        to MOG2.
    """
    if out is not None:
        shutil.rmtree(Path(out) / PLATES, ignore_errors=True)  # never a plate of an earlier run
    cameras = [v for v in views if mask_source(sequence, v) == "mog"]
    if config.background != "median" or not cameras:
        return {}
    start, stop = _frame_range(sequence, config)
    frames = start + sample_frames(stop - start, params.n_samples)  # (K,)

    def images(cam: str) -> np.ndarray:  # (K, H, W, 3): one camera's samples in memory at a time
        return np.stack([sequence.read_frame(cam, int(f)) for f in frames])

    learnt = {cam: learn_plate(images(cam), frames, params) for cam in cameras}
    plates = {cam: lp.plate for cam, lp in learnt.items() if lp.reliable}
    for cam in sorted(set(cameras) - set(plates)):
        changed = float(np.median(learnt[cam].changed))
        why = (f"only {len(frames)} frames (fewer than {params.min_samples})" if len(frames) < params.min_samples
               else f"{changed:.0%} of a frame's pixels unlike their median: not a static scene")
        warnings.warn(f"camera {cam!r}: no plate can be learnt from its frames ({why}); MOG2 learns the background "
                      f"as it goes instead, which misses a person in view from the start: put an empty-scene shot "
                      f"in background/{cam}.png", SequenceWarning, stacklevel=2)
    refined: dict[str, float] = {}
    if config.background_refine and plates:
        states = _locate(sequence, views, plates, config, model, state0, delta, frames)
        rig = sequence.rig.subset(views)
        regions = {f: model_regions(model, x, rig, EXCLUDE_MARGIN) for f, x in states.items()}
        for cam in plates:
            v = views.index(cam)
            W, H = sequence.image_size(cam)
            exclude = np.stack([regions[int(f)][v, :H, :W] if int(f) in regions else np.zeros((H, W), bool)
                                for f in frames])  # (K, H, W)
            again = learn_plate(images(cam), frames, params, exclude)
            refined[cam] = float(np.mean(np.abs(again.plate.astype(np.int16) - plates[cam]).max(axis=-1) > 0))
            plates[cam] = again.plate
    if out is not None:
        _write_plates(Path(out), plates, learnt, refined)
    return plates


def _write_plates(out: Path, plates: dict[str, np.ndarray], learnt: dict, refined: dict[str, float]) -> None:
    folder = out / PLATES
    folder.mkdir(parents=True, exist_ok=True)
    lines = ["# Plates learnt from the video (markerless.scene.learn_plates); <camera>.png each where used.", ""]
    for cam, lp in learnt.items():
        lines += [f"[{toml_value(cam)}]", f"source = {toml_value('median' if cam in plates else 'mog')}",
                  f"frames = {toml_value([int(f) for f in lp.frames])}",
                  f"changed_median = {toml_value(float(np.median(lp.changed)))}"]
        if cam in refined:
            lines.append(f"refined_pixels = {toml_value(refined[cam])}")
        lines.append("")
        if cam in plates and not cv2.imwrite(str(folder / f"{cam}.png"), plates[cam]):
            raise OSError(f"{folder / cam}.png: could not write the plate")
    (folder / "plates.toml").write_text("\n".join(lines), encoding="utf-8")


def read_plates(out: str | Path) -> dict[str, np.ndarray]:
    """The plates a run learnt (``OUT/learnt_plates/<cam>.png``), by camera; empty when it learnt none."""
    folder = Path(out) / PLATES
    plates = {}
    for path in sorted(folder.glob("*.png")) if folder.is_dir() else ():
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is not None:
            plates[path.stem] = image
    return plates
