"""Offline smoothing of a tracked motion: a zero-phase low-pass filter over time.

A particle filter's estimate is causal and jittery: each frame's X̂(t) is the best of a
few hundred noisy samples, and it moves by several millimetres from frame to frame where
the person does not. Biomechanics has long removed such noise from marker trajectories
with a low-pass Butterworth filter run forwards and backwards (zero phase lag; Winter
recommends a cut-off near 6 Hz for gait). The same filter on the *states* (joint angles
and the root's position) keeps every segment's length, unlike smoothing joint positions
one by one, and the joints follow by forward kinematics::

    >>> smoothed = lowpass_states(run.states, fps=60.0, cutoff_hz=4.0,
    ...                           is_rotation=model.is_rotation)  # doctest: +SKIP

``markerless smooth OUT --out SMOOTHED`` (:func:`smooth_run`) writes a run folder of the
same layout (DESIGN.md §5) from a finished run, so ``markerless evaluate``, ``export`` and
``report`` read it as they read any run; the raw run is left as it was.

The filter is a Butterworth of order ``order`` (default 2) applied by
:func:`scipy.signal.sosfiltfilt`: forwards then backwards, so a 2nd-order design acts as
the 4th-order zero-lag filter of the biomechanics literature, with its −6 dB point at
``cutoff_hz``. Rotations are unwrapped over time first (an unbounded yaw crossing ±π is
continuous); the straight line between the first and last frames is taken out before
filtering and put back after, so that steady motion (a walk's root) has no transients at
the ends; and the result is clipped to the model's joint limits.

How much it helps is measured, not assumed: ``python benchmarks/smoothing.py`` tracks the
tuning and test sets and prints the 3D error before and after each cut-off
(docs/tuning.md, "Smoothing"). 4 Hz was chosen there on the tuning set.

The smoothed states are no longer the filter's estimates: ``track.npz``'s
``log_likelihood`` stays what the filter reported for its own estimate, and
``markerless evaluate`` scores the smoothed estimate afresh (``estimate_log_likelihood``).

References
----------
- D. A. Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed., Wiley, 2009,
  §3.4 (digital filtering of kinematic data, the choice of cut-off).
- F. Gustafsson, "Determining the initial states in forward-backward filtering", IEEE
  Trans. Signal Processing 44(4):988-992, 1996 (the forward-backward filter with odd
  padding, as in SciPy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import butter, sosfiltfilt

from markerless.errors import InputError
from markerless.export import run_fps
from markerless.io.run import check_derived_folder, clear_run, load_run
from markerless.io.toml_text import toml_float, toml_string
from markerless.track import write_motion

__all__ = ["DEFAULT_CUTOFF_HZ", "SmoothResult", "lowpass_states", "min_frames", "smooth_run"]

DEFAULT_CUTOFF_HZ = 4.0
"""The cut-off chosen on the tuning set (docs/tuning.md, "Smoothing"), Hz."""


def _design(fps: float, cutoff_hz: float, order: int) -> NDArray[np.float64]:
    """Second-order sections of a low-pass Butterworth, after checking the arguments."""
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"the frame rate must be a positive number of Hz, got {fps!r}", field="fps")
    if not (math.isfinite(cutoff_hz) and 0 < cutoff_hz < fps / 2):
        raise InputError(f"the cut-off must lie between 0 and half the frame rate ({fps / 2:g} Hz), "
                         f"got {cutoff_hz!r}", field="cutoff")
    if not (isinstance(order, int) and 1 <= order <= 8):
        raise InputError(f"the filter order must be an integer from 1 to 8, got {order!r}", field="order")
    return butter(order, cutoff_hz, btype="low", fs=fps, output="sos")


def min_frames(order: int = 2) -> int:
    """The fewest frames :func:`lowpass_states` can filter: SciPy's padding needs more than it pads."""
    sos = butter(order, 0.25, output="sos")
    zeros = min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    return 3 * (2 * len(sos) + 1 - zeros) + 1  # sosfiltfilt's default padlen, plus one


def lowpass_states(
    states: ArrayLike,
    fps: float,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    *,
    is_rotation: ArrayLike,
    lower: ArrayLike | None = None,
    upper: ArrayLike | None = None,
    order: int = 2,
) -> NDArray[np.float64]:
    """Zero-phase low-pass of each degree of freedom over time.

    Parameters
    ----------
    states:
        ``(F, D)`` states, one row per consecutive frame (radians / mm).
    fps:
        Frame rate, Hz.
    cutoff_hz:
        Cut-off (−6 dB after the forward and backward passes), below ``fps / 2``.
    is_rotation:
        ``(D,)`` bool: rotations are unwrapped over time before filtering.
    lower, upper:
        ``(D,)`` joint limits to clip the result to (``±inf`` for none), or None.
    order:
        Order of the Butterworth design (each pass).

    Returns
    -------
    ``(F, D)`` smoothed states. Rotations stay unwrapped (continuous over time).

    Raises
    ------
    InputError
        A bad rate, cut-off or order, fewer than :func:`min_frames` frames, or
        non-finite states.
    """
    sos = _design(float(fps), float(cutoff_hz), order)
    X = np.array(states, dtype=np.float64)
    rotation = np.asarray(is_rotation, dtype=bool)
    if X.ndim != 2 or rotation.shape != (X.shape[1],):
        raise InputError(f"expected states (F, D) and is_rotation (D,), got {X.shape} and {rotation.shape}",
                         field="states")
    if len(X) < min_frames(order):
        raise InputError(f"needs at least {min_frames(order)} frames to filter, got {len(X)}", field="frames")
    if not np.isfinite(X).all():
        raise InputError("the states hold non-finite values", field="states")
    X[:, rotation] = np.unwrap(X[:, rotation], axis=0)
    ramp = np.linspace(0.0, 1.0, len(X))[:, None]  # (F, 1)
    line = X[0] + ramp * (X[-1] - X[0])  # (F, D) the straight path between the two ends
    Y = line + sosfiltfilt(sos, X - line, axis=0)  # forwards and backwards: no phase lag
    if lower is not None or upper is not None:
        Y = np.clip(Y, -np.inf if lower is None else lower, np.inf if upper is None else upper)
    return Y


@dataclass(frozen=True)
class SmoothResult:
    """What :func:`smooth_run` wrote: the folder, its frames, the rate and the cut-off used."""

    out: Path
    n_frames: int
    fps: float
    cutoff_hz: float
    fps_source: str



def smooth_run(
    src: str | Path,
    out: str | Path,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    order: int = 2,
    fps: float | None = None,
    overwrite: bool = False,
) -> SmoothResult:
    """Write the run in ``src``, low-passed (:func:`lowpass_states`), as a run folder ``out``.

    ``out`` gets ``joints3d.csv``, ``angles.csv``, ``track.npz`` (every array of the
    source, with ``states`` and ``joints3d`` smoothed, plus ``smoothing_cutoff_hz``,
    ``smoothing_order`` and ``fps``), ``run.toml`` (the source's, plus a ``[smoothing]``
    table) and ``motion.bvh``. ``fps`` defaults to the run's (:func:`markerless.export.run_fps`).

    Raises
    ------
    InputError
        ``out`` is ``src``, or already holds a run and ``overwrite`` is False; the source
        is not a complete run, its frames are not consecutive, or the rate is unknown.
    """
    src, out = Path(src), Path(out)
    check_derived_folder(src, out, overwrite, "smoothed")
    run = load_run(src)
    if "smoothing" in run.settings:
        raise InputError("this run was smoothed already; smooth the raw run instead", path=src / "run.toml",
                         field="smoothing")
    if run.n_frames and np.any(np.diff(run.frames) != 1):
        gap = int(np.flatnonzero(np.diff(run.frames) != 1)[0])
        raise InputError(f"the frames are not consecutive ({run.frames[gap]} is followed by {run.frames[gap + 1]})",
                         path=src / "track.npz", field="frames")
    rate, source = run_fps(run, src, fps, default=None)
    toml = _smoothed_toml(src, cutoff_hz, order, rate)
    model = run.model
    states = lowpass_states(run.states, rate, cutoff_hz, is_rotation=model.is_rotation,
                            lower=model.lower, upper=model.upper, order=order)

    out.mkdir(parents=True, exist_ok=True)
    clear_run(out)  # a previous run's files (metrics, report, overlays) no longer apply
    joints = write_motion(out, model, run.frames, states, rate)  # (F, J, 3)
    arrays = {**run.arrays, "states": states, "joints3d": joints, "fps": np.array(rate),
              "smoothing_cutoff_hz": np.array(float(cutoff_hz)), "smoothing_order": np.array(order)}
    np.savez(out / "track.npz", **arrays)
    (out / "run.toml").write_text(toml, encoding="utf-8")
    return SmoothResult(out, run.n_frames, rate, float(cutoff_hz), source)


def _smoothed_toml(src: Path, cutoff_hz: float, order: int, fps: float) -> str:
    """The source's ``run.toml`` with a ``[smoothing]`` table that says how it was smoothed."""
    path = src / "run.toml"
    text = path.read_text(encoding="utf-8") if path.is_file() else ""
    return (text.rstrip("\n") + "\n\n# `markerless smooth`: the states of the run in `source` "
            "(tracked with the settings above),\n# low-passed over time (markerless.smooth).\n"
            f"[smoothing]\nsource = {toml_string(str(src.resolve()))}\ncutoff_hz = {toml_float(cutoff_hz)}\n"
            f"order = {order}\nfps = {toml_float(fps)}\n")
