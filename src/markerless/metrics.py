"""Evaluation metrics: 3D joint error, 2D joint error, silhouette precision and recall.

- 3D error of a frame (DESIGN.md §3): the mean Euclidean distance over the 15
  joints, in mm (MPJPE); the error of a sequence is the mean over its frames.
- 2D error: the same in pixels, per view, of the projected joints.
- Depth split (:func:`depth_split`): a 3D error's components along and across one
  camera's line of sight, which shows what a single view cannot see.
- Silhouette overlap (DESIGN.md §6, the paper's Tables 1-2): with M the rendered
  estimate and S the observed foreground, precision = |M∩S| / |M| and
  recall = |M∩S| / |S|, averaged over frames and views. For the hierarchical
  filter the same is measured for its coarse (sub-optimal) estimate X̂_c, the
  "coarse" columns of the paper's Table 1.

Several sequences and seeds are combined in two steps (DESIGN.md §7): per
seed, :func:`pooled` takes the frame-weighted mean over sequences (the mean
over all their frames); over seeds, :func:`spread` gives mean ± standard
deviation::

    per_seed = [pooled([m.mpjpe_mm for m in runs[s]], [m.frames for m in runs[s]]) for s in seeds]
    print(spread(per_seed))            # e.g. "41.2 ± 3.1" (n = 3 seeds)

References
----------
- L. Sigal, A. O. Balan, M. J. Black, "HumanEva: synchronized video and motion
  capture dataset and baseline algorithm for evaluation of articulated human
  motion", IJCV 87, 2010 (the 3D error measure).
- Y. Dong, G. N. DeSouza, "A new hierarchical particle filtering for markerless
  human motion capture", 2009 (precision and recall, Tables 1-2).
"""

from __future__ import annotations

from dataclasses import dataclass

import math
from collections.abc import Sequence

import numpy as np

from markerless.cameras import Rig
from markerless.joints import JOINT_NAMES


def joint_errors(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Euclidean distance per joint. estimate, truth (F, J, 3) mm -> (F, J) mm."""
    return np.linalg.norm(np.asarray(estimate, float) - np.asarray(truth, float), axis=-1)


def mpjpe(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Mean 3D error per frame. estimate, truth (F, J, 3) -> (F,) mm."""
    return joint_errors(estimate, truth).mean(axis=-1)


def joint_errors_2d(estimate: np.ndarray, truth: np.ndarray, rig: Rig) -> np.ndarray:
    """Pixel distance of the projected joints. (F, J, 3) each -> (V, F, J) pixels."""
    return np.linalg.norm(rig.project(estimate) - rig.project(truth), axis=-1)


def depth_split(estimate: np.ndarray, truth: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A joint error split along and across one camera's line of sight to the true joint.

    With ``e = X̂ − X`` and ``r`` the unit ray from the camera centre to the true
    joint X, the *depth* error is ``|e · r|`` (what one view cannot see) and the
    *lateral* error ``|e − (e · r) r|`` (what moves the joint in that image), so
    ``depth² + lateral² = |e|²``.

    Parameters
    ----------
    estimate, truth : (F, J, 3) mm
    centre : (3,) mm
        The camera centre (:attr:`markerless.cameras.Camera.center`).

    Returns
    -------
    depth, lateral : (F, J) mm each
    """
    estimate, truth = np.asarray(estimate, float), np.asarray(truth, float)
    ray = truth - np.asarray(centre, float)
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    e = estimate - truth
    along = (e * ray).sum(axis=-1)  # (F, J)
    return np.abs(along), np.linalg.norm(e - along[..., None] * ray, axis=-1)


def silhouette_overlap(model_masks: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Precision and recall of rendered against observed silhouettes.

    model_masks, observed: (..., H, W) bool -> precision, recall (...,).
    Precision is 1 where the model covers no pixel, recall 1 where nothing is observed.
    """
    m = np.asarray(model_masks, bool)
    s = np.asarray(observed, bool)
    both = (m & s).sum(axis=(-2, -1))
    nm, ns = m.sum(axis=(-2, -1)), s.sum(axis=(-2, -1))
    precision = np.where(nm > 0, both / np.maximum(nm, 1), 1.0)
    recall = np.where(ns > 0, both / np.maximum(ns, 1), 1.0)
    return precision, recall


def mean_per_view(values: np.ndarray, names: Sequence[str]) -> dict[str, float]:
    """Mean over frames of a per-view, per-frame quantity: (V, F) -> {view name: mean}."""
    values = np.asarray(values, float)
    return {str(n): float(v) for n, v in zip(names, values.mean(axis=1))}


def pooled(values: Sequence[float], frames: Sequence[int]) -> float:
    """Frame-weighted mean of per-sequence means: the mean over all the frames of the sequences.

    values, frames: (S,) per-sequence means and frame counts -> float (NaN if no frames).
    """
    v, w = np.asarray(values, float), np.asarray(frames, float)
    if v.shape != w.shape:
        raise ValueError(f"values and frames differ in shape: {v.shape} and {w.shape}")
    total = w.sum()
    return float((v * w).sum() / total) if total > 0 else math.nan


@dataclass(frozen=True)
class Spread:
    """Mean and sample standard deviation (ddof = 1; 0 for one value) of n values, e.g. over seeds."""

    mean: float
    std: float
    n: int

    def __str__(self) -> str:
        return self.format()

    def format(self, digits: int = 1, scale: float = 1.0, suffix: str = "") -> str:
        """``"mean ± std"`` with ``digits`` decimals after multiplying by ``scale``."""
        if self.n == 0 or not math.isfinite(self.mean):
            return "n/a"
        return f"{self.mean * scale:.{digits}f} ± {self.std * scale:.{digits}f}{suffix}"


def spread(values: Sequence[float]) -> Spread:
    """:class:`Spread` of values (N,); non-finite values are left out."""
    v = np.asarray([x for x in values if x is not None], float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return Spread(math.nan, math.nan, 0)
    return Spread(float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size))


@dataclass(frozen=True)
class SequenceMetrics:
    """Metrics of one tracked sequence (written to ``metrics.json``).

    precision, recall: silhouette overlap of the estimate, mean over views and
    frames; ``*_per_view``: mean over frames per camera. coarse_precision,
    coarse_recall: the same for the hierarchical filter's coarse estimate X̂_c
    (None for other filters). log_likelihood: mean of what the filter reported
    per frame (see :class:`markerless.filters.StepResult`);
    estimate_log_likelihood / per_frame_log_likelihood: the run's likelihood
    of the estimate itself, recomputed by the evaluation for every filter alike.
    """

    frames: int
    mpjpe_mm: float | None
    per_joint_mm: dict[str, float] | None
    per_frame_mm: list[float] | None
    mpjpe_2d_px: dict[str, float] | None
    precision: float
    recall: float
    log_likelihood: float
    evaluations_per_frame: float
    seconds_per_frame: float
    precision_per_view: dict[str, float] | None = None
    recall_per_view: dict[str, float] | None = None
    coarse_precision: float | None = None
    coarse_recall: float | None = None
    estimate_log_likelihood: float | None = None
    per_frame_log_likelihood: list[float] | None = None

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def summarise(
    estimate: np.ndarray,
    truth: np.ndarray | None,
    rig: Rig,
    precision: np.ndarray,
    recall: np.ndarray,
    log_likelihood: np.ndarray,
    n_evaluations: np.ndarray,
    seconds: np.ndarray,
    coarse_precision: np.ndarray | None = None,
    coarse_recall: np.ndarray | None = None,
    estimate_log_likelihood: np.ndarray | None = None,
) -> SequenceMetrics:
    """Collect the metrics of a run.

    estimate, truth: (F, J, 3) mm (truth None without ground truth);
    precision, recall: (V, F); log_likelihood, n_evaluations, seconds: (F,);
    coarse_precision, coarse_recall: (V, F) of the coarse estimate, or None;
    estimate_log_likelihood: (F,) the estimate's own log-likelihood, or None.
    """
    F = len(estimate)
    err3, per_joint, err2 = None, None, None
    if truth is not None:
        e = joint_errors(estimate, truth)
        err3 = e.mean(axis=1)
        per_joint = {name: float(v) for name, v in zip(JOINT_NAMES, e.mean(axis=0))}
        err2 = {name: float(v) for name, v in zip(rig.names, joint_errors_2d(estimate, truth, rig).mean(axis=(1, 2)))}
    return SequenceMetrics(
        frames=F,
        mpjpe_mm=None if err3 is None else float(err3.mean()),
        per_joint_mm=per_joint,
        per_frame_mm=None if err3 is None else [float(v) for v in err3],
        mpjpe_2d_px=err2,
        precision=float(np.mean(precision)),
        recall=float(np.mean(recall)),
        log_likelihood=float(np.mean(log_likelihood)),
        evaluations_per_frame=float(np.mean(n_evaluations)),
        seconds_per_frame=float(np.mean(seconds)),
        precision_per_view=mean_per_view(precision, rig.names),
        recall_per_view=mean_per_view(recall, rig.names),
        coarse_precision=None if coarse_precision is None else float(np.mean(coarse_precision)),
        coarse_recall=None if coarse_recall is None else float(np.mean(coarse_recall)),
        estimate_log_likelihood=None if estimate_log_likelihood is None else float(np.mean(estimate_log_likelihood)),
        per_frame_log_likelihood=None if estimate_log_likelihood is None else [float(v) for v in estimate_log_likelihood],
    )
