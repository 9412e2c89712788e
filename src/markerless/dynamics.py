"""Motion model and state-space quantisation shared by the particle filters.

Every filter here moves its particles with the first-order model of Dong &
DeSouza's eq. (2) (after Azad et al. 2004)::

    s_j(t+1) = s_j(t) + A (X̂(t) − X̂(t−1)) + B ω,      ω ~ N(0, I)

a random walk around the particle plus a fraction ``A`` (0.2 in the paper) of
the estimated velocity; ``B = diag(δ)`` where δ, per degree of freedom, is the
typical change of that degree of freedom from one frame to the next, learned
from motion capture (:func:`learn_delta`, shipped for the default body model
and read by :func:`load_delta`).  Joint limits are enforced by clipping.

The hierarchical filter's coarse level also *quantises* the state space (paper
§2.1.1): the range ``[θ_L, θ_H]`` of degree of freedom i is divided into
``n^i = ⌈(θ_H − θ_L) / δ^i⌉`` equal cells and each predicted particle is
snapped to the centre of its cell, so that particles landing in the same cell
of every dimension are one state, scored once.

Example
-------
>>> import numpy as np
>>> lower, upper, delta = np.array([0.0]), np.array([1.0]), np.array([0.3])
>>> grid_shape(lower, upper, delta)                  # ⌈1 / 0.3⌉ = 4 cells of 0.25
array([4.])
>>> quantise(np.array([[0.0], [0.26], [0.99], [5.0]]), delta, lower, upper).ravel()
array([0.125, 0.375, 0.875, 0.875])

Conventions
-----------
Shapes use N particles, D degrees of freedom, F frames.  Rotations are in
radians and translations in mm (DESIGN.md §2).  ``lower``/``upper`` may be
``∓inf`` (the default model's root position and heading are unbounded).

References
----------
- Y. Dong and G. N. DeSouza, "A new hierarchical particle filtering for
  markerless human motion capture", IEEE Workshop on Computational
  Intelligence for Visual Intelligence (CIVI), 2009: eq. (2), §2.1.1.
- P. Azad, A. Ude, R. Dillmann and G. Cheng, "A full body human motion
  capture system using particle filtering and on-the-fly edge detection",
  IEEE Humanoids 2004 (the first-order dynamic model).
- M. Isard and A. Blake, "CONDENSATION -- conditional density propagation
  for visual tracking", IJCV 29(1):5-28, 1998.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from markerless.errors import InputError

if TYPE_CHECKING:
    from markerless.body.model import BodyModel

__all__ = [
    "DEFAULT_DELTA_FILE",
    "MIN_DELTA_ROTATION",
    "MIN_DELTA_TRANSLATION",
    "grid_shape",
    "learn_delta",
    "load_delta",
    "predict",
    "quantise",
]

#: Smallest δ learned for a rotation (rad): 0.5°, so that no degree of freedom is frozen.
MIN_DELTA_ROTATION = math.radians(0.5)
#: Smallest δ learned for a translation (mm).
MIN_DELTA_TRANSLATION = 1.0
#: File name of the shipped δ of a body model (in ``markerless.data``), by the model's name.
DEFAULT_DELTA_FILE = "delta_{model}.toml"


# ------------------------------------------------------------------- checks
def _states(states: ArrayLike, what: str = "states") -> NDArray[np.float64]:
    out = np.asarray(states, dtype=np.float64)
    if out.ndim != 2:
        raise ValueError(f"{what} must have shape (N, D), got shape {out.shape}")
    return out


def _per_dof(value: ArrayLike | None, D: int, what: str, default: float) -> NDArray[np.float64]:
    """A scalar or ``(D,)`` argument broadcast to ``(D,)`` float64."""
    if value is None:
        return np.full(D, default)
    out = np.asarray(value, dtype=np.float64)
    if out.ndim == 0:
        return np.full(D, float(out))
    if out.shape != (D,):
        raise ValueError(f"{what} must be a scalar or have shape (D,) = ({D},), got shape {out.shape}")
    return out


def _limits(lower: ArrayLike | None, upper: ArrayLike | None, D: int) -> tuple[NDArray, NDArray]:
    lo = _per_dof(lower, D, "lower", -np.inf)
    hi = _per_dof(upper, D, "upper", np.inf)
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
        raise ValueError("limits must satisfy lower <= upper (no NaN)")
    return lo, hi


def _delta(delta: ArrayLike, D: int) -> NDArray[np.float64]:
    d = _per_dof(delta, D, "delta", np.nan)
    if not np.all(np.isfinite(d) & (d > 0)):
        raise ValueError(f"delta must be finite and > 0 in every dimension, got {d!r}")
    return d


# ----------------------------------------------------------------- dynamics
def predict(
    states: ArrayLike,
    x_hat: ArrayLike,
    x_hat_prev: ArrayLike,
    *,
    A: ArrayLike = 0.2,
    B: ArrayLike,
    rng: np.random.Generator,
    lower: ArrayLike | None = None,
    upper: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Propagate particles with the first-order model of eq. (2), within limits.

    ``s' = clip(s + A (x_hat − x_hat_prev) + B ω, lower, upper)`` with one
    standard normal ``ω`` per particle and degree of freedom; ``A`` and ``B``
    are the diagonals of the paper's diagonal matrices.

    Parameters
    ----------
    states:
        ``(N, D)`` particles s_j(t).
    x_hat, x_hat_prev:
        ``(D,)`` the estimates X̂(t) and X̂(t−1); their difference is the
        velocity, of which the fraction A is added to every particle.
    A:
        Scalar or ``(D,)`` velocity gain (paper: 0.2 in every dimension).
    B:
        Scalar or ``(D,)`` noise standard deviations (paper: δ), >= 0.
    rng:
        Source of the ``(N, D)`` normal draws (drawn in one call, so a given
        generator state always gives the same particles).
    lower, upper:
        ``(D,)`` joint limits (or scalars; ``None`` = unbounded); the
        propagated particles are clipped into them.

    Returns
    -------
    ``(N, D)`` float64 propagated particles s_j(t+1).
    """
    s = _states(states)
    N, D = s.shape
    if np.shape(x_hat) != (D,) or np.shape(x_hat_prev) != (D,):
        raise ValueError(f"x_hat and x_hat_prev must have shape (D,) = ({D},)")
    velocity = np.asarray(x_hat, dtype=np.float64) - np.asarray(x_hat_prev, dtype=np.float64)
    drift = _per_dof(A, D, "A", 0.2) * velocity  # (D,) A (X̂(t) − X̂(t−1))
    b = _per_dof(B, D, "B", np.nan)
    if not np.all(np.isfinite(b) & (b >= 0)):
        raise ValueError(f"B (noise standard deviations) must be finite and >= 0, got {b!r}")
    lo, hi = _limits(lower, upper, D)
    omega = rng.standard_normal((N, D))  # (N, D) ω ~ N(0, I)
    return np.clip(s + drift + b * omega, lo, hi)  # eq. (2), limits by clipping


# ------------------------------------------------------------- quantisation
def grid_shape(lower: ArrayLike, upper: ArrayLike, delta: ArrayLike) -> NDArray[np.float64]:
    """Number of quantisation cells per degree of freedom, ``⌈(θ_H − θ_L) / δ⌉``.

    Parameters
    ----------
    lower, upper:
        ``(D,)`` limits θ_L, θ_H (may be infinite).
    delta:
        ``(D,)`` (or scalar) quantisation steps δ > 0.

    Returns
    -------
    ``(D,)`` float64 cell counts: ``inf`` where a limit is infinite, and 1 for
    a degenerate range ``θ_L = θ_H`` (a fixed degree of freedom is one cell).
    """
    lo = np.asarray(lower, dtype=np.float64).ravel()
    D = lo.size
    lo, hi = _limits(lo, upper, D)
    d = _delta(delta, D)
    with np.errstate(invalid="ignore"):  # inf − inf: handled by the where
        n = np.ceil((hi - lo) / d)
    bounded = np.isfinite(lo) & np.isfinite(hi)
    return np.where(bounded, np.maximum(n, 1.0), np.inf)


def quantise(
    states: ArrayLike, delta: ArrayLike, lower: ArrayLike | None = None, upper: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Snap states to the centres of their quantisation cells (paper §2.1.1).

    Per degree of freedom i, with ``n = ⌈(θ_H − θ_L) / δ⌉`` (:func:`grid_shape`):

    - **bounded** range: the n *equal* cells of width ``w = (θ_H − θ_L) / n``
      (``<= δ``) anchored at θ_L, exactly as the paper divides the range; they
      tile ``[θ_L, θ_H]``, so every centre lies within the limits;
    - **half-bounded** or **unbounded**: cells of width δ anchored at the
      finite limit (so again every centre is within the limits), or at 0
      where both limits are infinite, extending without end on the open
      side(s);

    and a value is mapped to the centre ``anchor + (k + ½) w`` of the cell
    ``k = ⌊(θ − anchor) / w⌋``, with k clamped into the valid cells (a value
    outside the limits goes to the nearest edge cell).  The map is idempotent:
    quantising cell centres returns them unchanged.

    Parameters
    ----------
    states:
        ``(N, D)`` states.
    delta:
        ``(D,)`` (or scalar) quantisation steps δ > 0.
    lower, upper:
        ``(D,)`` limits (or scalars; ``None`` = unbounded).

    Returns
    -------
    ``(N, D)`` float64 cell centres.
    """
    s = _states(states)
    D = s.shape[1]
    lo, hi = _limits(lower, upper, D)
    d = _delta(delta, D)
    n = grid_shape(lo, hi, d)  # (D,)
    bounded = np.isfinite(n)
    width = np.where(bounded, (hi - lo) / np.where(bounded, n, 1.0), d)  # (D,)
    width = np.where(width > 0, width, d)  # θ_L = θ_H: one cell (centre set below)
    # Anchor at θ_L, else at a finite θ_H (cells extending downwards), else at 0.
    anchor = np.where(np.isfinite(lo), lo, np.where(np.isfinite(hi), hi, 0.0))
    # k_min / k_max: first / last valid cell index (±inf on an open side).
    k_min = np.where(np.isfinite(lo), 0.0, -np.inf)
    k_max = np.where(bounded, n - 1.0, np.where(np.isfinite(hi), -1.0, np.inf))
    k = np.clip(np.floor((s - anchor) / width), k_min, k_max)  # (N, D) cell index
    centres = anchor + (k + 0.5) * width
    fixed = bounded & (hi == lo)
    return np.where(fixed, lo, centres)


# ----------------------------------------------------------------- learning δ
def learn_delta(
    state_sequences: Sequence[ArrayLike],
    is_rotation: ArrayLike,
    *,
    min_rotation: float = MIN_DELTA_ROTATION,
    min_translation: float = MIN_DELTA_TRANSLATION,
) -> NDArray[np.float64]:
    """Quantisation steps δ from training motion: the spread of per-frame changes.

    The paper sets δ^i from "the variance in angular values between
    consecutive frames" of a training sequence; following DESIGN.md §6 we use
    the **standard deviation** (same units as θ^i, as a step size must be):

        δ^i = std{ θ^i_s(f+1) − θ^i_s(f) : every frame f of every sequence s },

    pooled over all the sequences (one mean and one spread of all their
    differences, each sequence differenced on its own so no change is taken
    across two clips).  Rotations are unwrapped (``np.unwrap``) before
    differencing so that a heading passing ±π is not a jump of 2π.  The result
    is clipped from below at ``min_rotation`` / ``min_translation`` so that no
    degree of freedom that happens not to move in the training clips is frozen
    by a zero step.

    Parameters
    ----------
    state_sequences:
        Sequence of ``(F_s, D)`` state trajectories at the tracking frame rate
        (δ depends on it), each with F_s >= 2 frames.
    is_rotation:
        ``(D,)`` bool, True for rotations (radians), False for translations (mm).
    min_rotation:
        Lower bound of δ for rotations, rad (default 0.5°).
    min_translation:
        Lower bound of δ for translations, mm (default 1 mm).

    Returns
    -------
    ``(D,)`` float64 δ, > 0.

    Raises
    ------
    InputError
        If there is no sequence, a sequence has the wrong shape, fewer than 2
        frames or non-finite values (the message names the sequence).
    """
    rot = np.asarray(is_rotation, dtype=bool)
    if rot.ndim != 1:
        raise InputError(f"is_rotation must have shape (D,), got shape {rot.shape}", field="is_rotation")
    D = rot.size
    if len(state_sequences) == 0:
        raise InputError("no training sequence given", field="state_sequences")
    diffs = []
    for i, seq in enumerate(state_sequences):
        x = np.asarray(seq, dtype=np.float64)
        where = f"state_sequences[{i}]"
        if x.ndim != 2 or x.shape[1] != D:
            raise InputError(f"expected shape (F, {D}), got {x.shape}", field=where)
        if x.shape[0] < 2:
            raise InputError("needs at least 2 frames", field=where)
        if not np.all(np.isfinite(x)):
            raise InputError("contains non-finite values", field=where)
        x = x.copy()
        x[:, rot] = np.unwrap(x[:, rot], axis=0)
        diffs.append(np.diff(x, axis=0))  # (F_s - 1, D)
    delta = np.concatenate(diffs, axis=0).std(axis=0)  # (D,) pooled standard deviation
    return np.maximum(delta, np.where(rot, min_rotation, min_translation))


def load_delta(model: BodyModel, path: str | Path | None = None) -> NDArray[np.float64]:
    """The quantisation steps δ of ``model``'s degrees of freedom from a TOML file.

    The file holds one ``dof_name = value`` per degree of freedom (radians for
    rotations, mm for translations, as in the state); keys that are not
    degrees of freedom of ``model`` are ignored.  ``benchmarks/learn_delta.py``
    writes such a file; one per shipped body model ships with the package
    (``markerless/data/delta_<model>.toml``).

    Parameters
    ----------
    model:
        The body model; its ``dof_names`` say which values to read and in
        which order.
    path:
        The TOML file, or ``None`` for the one shipped for the model's preset.

    Returns
    -------
    ``(D,)`` float64 δ in ``model.dof_names`` order.

    Raises
    ------
    InputError
        If the file cannot be read or parsed, lacks a degree of freedom of the
        model, or holds a value that is not a finite number > 0.
    """
    if path is None:
        name = DEFAULT_DELTA_FILE.format(model=model.name)
        ref = resources.files("markerless.data").joinpath(name)
        where: str | Path = f"markerless/data/{name}"
        if not ref.is_file():
            raise InputError(f"no δ ships for body model {model.name!r}: learn one with `markerless learn-delta` "
                             "and pass it with --delta", path=where)
        try:
            text = ref.read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(f"cannot read the shipped δ file: {exc}", path=where) from None
    else:
        where = Path(path)
        try:
            text = where.read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(f"cannot read δ file: {exc.strerror}", path=where) from None
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, and tomllib's limit on huge integers
        raise InputError(f"not valid TOML: {exc}", path=where) from None
    out = np.empty(model.D)
    for i, name in enumerate(model.dof_names):
        if name not in data:
            raise InputError(
                f"no δ for degree of freedom {name!r} of body model {model.name!r}", path=where, field=name
            )
        value = data[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            raise InputError(f"must be a finite number > 0, got {value!r}", path=where, field=name)
        out[i] = float(value)
    return out


def learn_delta_from_motions(model: BodyModel, motions: list[np.ndarray]) -> NDArray[np.float64]:
    """δ of ``model`` from motions given as joints, one (F, 15, 3) array per clip (mm, one fps).

    Each clip gets its own subject (:func:`markerless.body.fit.fit_subject` on frame 0),
    every frame's pose is fitted (:func:`~markerless.body.fit.fit_poses`), and δ is
    :func:`learn_delta` of the fitted state sequences. -> (D,).
    """
    from markerless.body.fit import fit_poses, fit_subject

    sequences = []
    for joints in motions:
        subject = fit_subject(model, joints[0])
        sequences.append(fit_poses(subject.model, joints, x0=subject.state))
    return learn_delta(sequences, model.is_rotation)


def format_delta(model: BodyModel, delta: NDArray[np.float64], header: str) -> str:
    """The TOML text :func:`load_delta` reads: ``header`` as comments, then ``dof = value`` lines."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()] + [""]
    for name, rot, value in zip(model.dof_names, model.is_rotation, delta):
        note = f"{math.degrees(value):.3f} deg" if rot else "mm"
        lines.append(f"{name} = {value:.6g}  # {note}")
    return "\n".join(lines) + "\n"

