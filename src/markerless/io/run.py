"""Reading a tracking run folder (DESIGN.md §5) back: ``track.npz``, ``run.toml``, ``metrics.json``.

Every later stage (evaluation, export, overlays, the report) starts from
:func:`load_run`, which validates the arrays once and rebuilds the fitted
subject's body model from the sizes stored in ``track.npz``.
"""

from __future__ import annotations

import json
import shutil
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from markerless.body import BodyModel, load_preset
from markerless.errors import InputError
from markerless.io.joints_csv import read_joints_csv
from markerless.io.sequence import Sequence, open_sequence
from markerless.joints import JOINT_NAMES



@dataclass(frozen=True)
class TrackedRun:
    """A tracking run folder (DESIGN.md §5), read once.

    Attributes
    ----------
    root:
        The run folder OUT.
    frames : (F,) int
        Frame numbers of the sequence.
    states : (F, D) float
        Estimated states (radians / mm).
    joints3d : (F, J, 3) float
        Estimated joints, mm.
    log_likelihood, n_evaluations, seconds : (F,)
        Per-frame filter diagnostics.
    views:
        Camera names the tracker used, in view order.
    model:
        The fitted subject (rebuilt from ``track.npz``'s ``subject_*`` arrays).
    settings:
        ``run.toml`` as parsed TOML tables (``{"run": {...}, "config": {...}}``).
    metrics:
        ``metrics.json`` (after ``markerless evaluate``), or None.
    arrays:
        Every array of ``track.npz`` (``diag_*`` included).
    """

    root: Path
    frames: np.ndarray
    states: np.ndarray
    joints3d: np.ndarray
    log_likelihood: np.ndarray
    n_evaluations: np.ndarray
    seconds: np.ndarray
    views: tuple[str, ...]
    model: BodyModel
    settings: dict = field(default_factory=dict)
    metrics: dict | None = None
    arrays: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    @property
    def joint_spread(self) -> np.ndarray | None:
        """``(F, J)`` mm: the per-joint spread of each frame (``joint_spread_mm``), or None for a run
        made before it was recorded (:mod:`markerless.confidence`)."""
        spread = self.arrays.get("joint_spread_mm")
        if spread is None:
            return None
        spread = np.asarray(spread, float)
        if spread.shape != (self.n_frames, len(JOINT_NAMES)):
            raise InputError(f"expected shape ({self.n_frames}, {len(JOINT_NAMES)}), got {spread.shape}",
                             path=self.root / "track.npz", field="joint_spread_mm")
        return spread

    @property
    def config(self) -> dict:
        """The ``[config]`` table of ``run.toml`` (empty when absent)."""
        return dict(self.settings.get("config", {}))

    @property
    def sequence_path(self) -> Path | None:
        """The sequence folder named in ``run.toml``'s ``[run]`` table, or None."""
        seq = self.settings.get("run", {}).get("sequence")
        return None if seq is None else Path(str(seq))


_REQUIRED = ("frames", "states", "joints3d")

RUN_FILES: tuple[str, ...] = ("joints3d.csv", "angles.csv", "track.npz", "motion.bvh", "run.toml", "first_pose.csv",
                              "joint_spread.csv", "learnt_plates", "checkpoint", "metrics.json", "report.html", "overlay")
"""Everything markerless writes into a run folder: ``track``'s outputs (``learnt_plates/`` for cameras with
neither masks nor a plate) and its ``checkpoint/``, then what
``evaluate`` (``metrics.json``), ``report`` (``report.html``) and ``report --videos`` (``overlay/``) add.
A new run into the folder replaces exactly these (``track --overwrite``, ``smooth --overwrite``); other files
stay."""

DERIVED_FILES: tuple[str, ...] = ("metrics.json", "report.html", "overlay")
"""The files of :data:`RUN_FILES` made from a finished run: a resumed run removes them, as they are of another state."""


def run_files(out_dir: str | Path) -> list[str]:
    """The names of :data:`RUN_FILES` that ``out_dir`` holds, in that order."""
    return [name for name in RUN_FILES if (Path(out_dir) / name).exists()]


def check_derived_folder(src: Path, out: Path, overwrite: bool, what: str) -> None:
    """Refuse ``out`` as the folder of a run made from the run in ``src`` (``what``: "smoothed", "refined"):
    ``src`` itself, whose run is kept, or a folder that holds a run, unless ``overwrite``."""
    if Path(out).resolve() == Path(src).resolve():
        raise InputError(f"the {what} run needs its own folder: the run it is made from is kept", path=out,
                         field="--out")
    if not overwrite and run_files(out):
        raise InputError(f"already holds a run ({', '.join(run_files(out))}); pass --overwrite to replace it",
                         path=out, field="--out")


def clear_run(out_dir: str | Path, names: tuple[str, ...] = RUN_FILES) -> None:
    """Remove ``names`` (files or folders, default :data:`RUN_FILES`) from a run folder, and nothing else."""
    for name in names:
        path = Path(out_dir) / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()


def load_run(out_dir: str | Path) -> TrackedRun:
    """Read a run folder: ``track.npz``, ``run.toml`` (optional) and ``metrics.json`` (optional).

    Raises
    ------
    InputError
        No ``track.npz``, a missing or misshapen array, or an unreadable
        ``run.toml`` / ``metrics.json``; the message names the file and field.
    """
    root = Path(out_dir)
    path = root / "track.npz"
    if not path.is_file():
        raise InputError("no track.npz: run `markerless track` first", path=path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the arrays: {exc}", path=path) from None
    for name in _REQUIRED:
        if name not in arrays:
            raise InputError("array missing", path=path, field=name)

    settings: dict = {}
    toml_path = root / "run.toml"
    if toml_path.is_file():
        try:
            settings = tomllib.loads(toml_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:  # ValueError: TOMLDecodeError, UnicodeDecodeError, huge integers
            raise InputError(f"cannot read run settings: {exc}", path=toml_path) from None
    metrics = None
    metrics_path = root / "metrics.json"
    if metrics_path.is_file():
        try:
            metrics = json.loads(metrics_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"cannot read metrics: {exc}", path=metrics_path) from None
        if not isinstance(metrics, dict):
            raise InputError("expected a JSON object", path=metrics_path)

    body = str(settings.get("config", {}).get("body", "default"))
    model = _subject(arrays, body, path)
    frames = np.asarray(arrays["frames"]).astype(np.int64).reshape(-1)
    F = len(frames)
    states = np.asarray(arrays["states"], float)
    joints3d = np.asarray(arrays["joints3d"], float)
    if states.shape != (F, model.D):
        raise InputError(f"expected shape ({F}, {model.D}), got {states.shape}", path=path, field="states")
    if joints3d.shape != (F, len(JOINT_NAMES), 3):
        raise InputError(f"expected shape ({F}, {len(JOINT_NAMES)}, 3), got {joints3d.shape}",
                         path=path, field="joints3d")

    def per_frame(name: str, fill: float) -> np.ndarray:
        value = np.asarray(arrays.get(name, np.full(F, fill)), float).reshape(-1)
        if len(value) != F:
            raise InputError(f"expected {F} values, got {len(value)}", path=path, field=name)
        return value

    if "dof_names" in arrays and tuple(str(d) for d in arrays["dof_names"]) != model.dof_names:
        raise InputError(f"the degrees of freedom differ from the {body!r} body's", path=path, field="dof_names")
    views = tuple(str(v) for v in arrays.get("views", np.array([], str)).reshape(-1))
    return TrackedRun(
        root=root, frames=frames, states=states, joints3d=joints3d,
        log_likelihood=per_frame("log_likelihood", np.nan), n_evaluations=per_frame("n_evaluations", np.nan),
        seconds=per_frame("seconds", np.nan), views=views, model=model, settings=settings,
        metrics=metrics, arrays=arrays,
    )


def subject_from_arrays(arrays, body: str = "default", path: str | Path | None = None) -> BodyModel:
    """The fitted subject stored in ``track.npz`` (inverse of :func:`markerless.track.subject_arrays`).

    A run made before the preset gained its shape-only parts (the default model's feet,
    :attr:`~markerless.body.model.BodyModel.shape_only`) stored the other parts' sizes
    only; the shape-only parts then keep the preset's sizes and the body's radius scale.
    """
    preset = load_preset(body)
    lengths, offsets, scale = (np.asarray(arrays[f"subject_{k}"], dtype=float)
                               for k in ("lengths", "offsets", "radius_scale"))
    if len(lengths) != preset.K:
        stored = np.flatnonzero(~preset.shape_only)  # (K',) the parts such a run stored
        if not len(lengths) == len(offsets) == len(scale) == len(stored):
            raise InputError(f"the run's subject has {len(lengths)} parts, body model {body!r} has {preset.K}",
                             path=path, field="subject_lengths")
        full_lengths, full_offsets = np.array([p.length for p in preset.parts]), preset.offsets.copy()
        full_scale = np.full(preset.K, scale.mean())
        full_lengths[stored], full_offsets[stored], full_scale[stored] = lengths, offsets, scale
        lengths, offsets, scale = full_lengths, full_offsets, full_scale
    return preset.with_sizes(lengths=lengths, offsets=offsets, radius_scale=scale)


def _subject(arrays: dict[str, np.ndarray], body: str, path: Path) -> BodyModel:
    """The fitted subject of ``track.npz`` (the preset itself when no sizes are stored)."""
    try:
        preset = load_preset(body)
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"cannot load body model {body!r}: {exc}", path=path, field="body") from None
    if not all(f"subject_{k}" in arrays for k in ("lengths", "offsets", "radius_scale")):
        return preset
    try:
        return subject_from_arrays(arrays, body, path)
    except InputError:
        raise
    except (IndexError, ValueError) as exc:
        raise InputError(f"subject sizes do not fit body model {body!r}: {exc}", path=path,
                         field="subject_lengths") from None


def run_sequence(run: TrackedRun, seq_dir: str | Path | None = None) -> Sequence | None:
    """Open the run's sequence: ``seq_dir``, else the folder ``run.toml`` names (None if it is gone)."""
    if seq_dir is not None:
        return open_sequence(seq_dir)
    path = run.sequence_path
    if path is None or not path.is_dir():
        return None
    return open_sequence(path)


def ground_truth(seq: Sequence, frames: np.ndarray) -> np.ndarray | None:
    """The sequence's ground truth at the run's frames.

    frames (F,) -> joints (F, J, 3) mm, NaN rows for frames that
    ``groundtruth.csv`` lacks; None when the sequence has no ground truth.
    """
    if seq.groundtruth_path is None:
        return None
    gt_frames, gt = read_joints_csv(seq.groundtruth_path)
    out = np.full((len(frames), len(JOINT_NAMES), 3), np.nan)
    if len(gt_frames) == 0:
        return out
    order = np.argsort(gt_frames, kind="stable")
    known = gt_frames[order]
    pos = np.minimum(np.searchsorted(known, frames), len(known) - 1)
    hit = known[pos] == frames
    out[hit] = gt[order][pos[hit]]
    return out
