"""Batch jobs: one sequence tracked with one combination of settings, and what it left behind.

:func:`plan_jobs` expands sequences × sweep combinations into :class:`Job` s
(:func:`plan_batch` does it from a command's sources and options); each job
writes ``OUT/<sequence>/<settings>/``, and :func:`run_job` runs one on
whichever machine it lands (see "Resuming" in :mod:`markerless.batch`);
:func:`write_summary` writes ``OUT/summary.csv``.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
import time
import warnings
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from markerless.batch.manifest import DaskSettings, SequenceSpec, load_manifest, merge_specs, specs_from_sources
from markerless.config import TrackConfig, parse_assignments
from markerless.errors import InputError, InputWarning

__all__ = ["DEFAULT_LABEL", "SUMMARY_COLUMNS", "BatchPlan", "Job", "JobResult", "config_digest", "job_label",
           "plan_batch", "plan_jobs", "run_job", "run_state", "write_summary"]

SUMMARY_COLUMNS: tuple[str, ...] = (
    "sequence", "settings", "mpjpe_mm", "precision", "recall", "seconds_per_frame",
    "evaluations_per_frame", "status", "error",
)
"""Columns of ``OUT/summary.csv``: one row per job; empty cells where a value is missing."""

DEFAULT_LABEL = "default"
"""The settings folder of a job without swept settings."""

@dataclass(frozen=True)
class Job:
    """One sequence × one settings combination = one Dask task.

    Attributes
    ----------
    sequence:
        The sequence folder (absolute).
    name:
        The sequence's name (first level of the output tree).
    label:
        The settings' name (second level), e.g. ``"coarse=50,seed=0"``.
    config:
        The complete tracking configuration.
    out:
        ``OUT/<name>/<label>`` (absolute).
    """

    sequence: Path
    name: str
    label: str
    config: TrackConfig
    out: Path


@dataclass(frozen=True)
class JobResult:
    """What a job did.

    status: ``"done"`` (tracked now), ``"resumed"`` (continued from a
    checkpoint), ``"evaluated"`` (tracking was complete, metrics were not),
    ``"skipped"`` (already complete), ``"failed"`` (bad input; see
    ``error``) or ``"error"`` (an unexpected exception: a bug).
    error: the message of a failed job; for a job that ran, the warnings of a
    run cut short by a damaged frame (``"warning: ..."``), else None.
    metrics: the contents of ``metrics.json`` (None when there is none).
    seconds: wall time of the job.
    """

    sequence: str
    label: str
    out: Path
    status: str
    error: str | None = None
    metrics: Mapping[str, Any] | None = None
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        """False for a failed or crashed job."""
        return self.status not in ("failed", "error")

    def row(self) -> dict[str, str]:
        """The job's ``summary.csv`` row."""
        m = self.metrics or {}

        def num(key: str) -> str:
            value = m.get(key)
            return "" if value is None else repr(float(value))

        return {
            "sequence": self.sequence, "settings": self.label,
            "mpjpe_mm": num("mpjpe_mm"), "precision": num("precision"), "recall": num("recall"),
            "seconds_per_frame": num("seconds_per_frame"),
            "evaluations_per_frame": num("evaluations_per_frame"),
            "status": self.status, "error": self.error or "",
        }


# --------------------------------------------------------------------------- planning


def _label_value(value: Any) -> str:
    if isinstance(value, tuple):
        return "+".join(value) if value else "all"
    return repr(value) if isinstance(value, float) else str(value)


def job_label(swept: Mapping[str, Any]) -> str:
    """The settings folder name of a job: its swept values, e.g. ``"coarse=50,seed=0"``.

    Characters other than letters, digits and ``._+-=,`` become ``_``; a job
    with nothing swept is :data:`DEFAULT_LABEL`.
    """
    if not swept:
        return DEFAULT_LABEL
    text = ",".join(f"{k}={_label_value(v)}" for k, v in swept.items())
    return "".join(c if c.isalnum() or c in "._+-=," else "_" for c in text)


def config_digest(config: TrackConfig) -> str:
    """8 hex digits identifying a configuration (stable across processes and machines)."""
    body = config.to_toml(Path("."))
    body = body[body.index("[config]"):]
    return hashlib.sha256(body.encode()).hexdigest()[:8]


def plan_jobs(
    sequences: Sequence[SequenceSpec],
    out: str | Path,
    settings: Mapping[str, Any] | None = None,
    sweep: Mapping[str, Sequence[Any]] | None = None,
) -> list[Job]:
    """Expand sequences × sweep combinations into jobs.

    Parameters
    ----------
    sequences:
        The sequences, with their own settings and sweeps.
    out:
        The output root: job folders are ``out/<name>/<label>``.
    settings:
        Settings of every job (validated TrackConfig values).
    sweep:
        Values per swept setting; jobs are the Cartesian product, in the order
        the keys are given (the last key varies fastest).

    Returns
    -------
    list of Job
        Sequence by sequence, combination by combination. Combinations that
        give the same configuration (a sequence overriding a swept key) appear
        once.

    Raises
    ------
    InputError
        No sequences, or settings that TrackConfig rejects (naming the job).
    """
    if not sequences:
        raise InputError("no sequences to track", field="sequences")
    out = Path(out).resolve()
    settings = dict(settings or {})
    jobs: list[Job] = []
    for spec in sequences:
        grid = {k: tuple(v) for k, v in (sweep or {}).items() if k not in spec.settings}
        grid.update(spec.sweep)
        seen: dict[TrackConfig, str] = {}
        for combo in itertools.product(*grid.values()):
            swept = dict(zip(grid, combo))
            values = {**settings, **swept, **spec.settings}
            label = job_label(swept)
            try:
                config = TrackConfig(**values)
            except InputError as exc:
                raise InputError(f"{exc} (sequence {spec.name!r}, settings {label})", field=exc.field) from None
            if config in seen:
                continue
            seen[config] = label
            jobs.append(Job(sequence=spec.path, name=spec.name, label=label, config=config,
                            out=out / spec.name / label))
    labels = [(j.name, j.label) for j in jobs]
    if len(set(labels)) != len(labels):  # two values print alike (e.g. after sanitising)
        jobs = [Job(j.sequence, j.name, f"{j.label}-{config_digest(j.config)}", j.config,
                    j.out.with_name(f"{j.label}-{config_digest(j.config)}")) for j in jobs]
    return jobs


@dataclass(frozen=True)
class BatchPlan:
    """What a batch will do (:func:`plan_batch`).

    Attributes
    ----------
    jobs:
        The jobs, sequence by sequence, combination by combination.
    n_sequences:
        The sequences they track.
    out:
        The output root (``summary.csv`` goes there).
    dask:
        Where they run.
    """

    jobs: tuple[Job, ...]
    n_sequences: int
    out: Path
    dask: DaskSettings


def plan_batch(
    sources: Sequence[str | Path],
    out: str | Path | None = None,
    *,
    settings: Sequence[str] = (),
    sweep: Sequence[str] = (),
    dask: DaskSettings = DaskSettings(),
) -> BatchPlan:
    """Plan ``markerless batch``: its sources and options into jobs.

    Parameters
    ----------
    sources:
        Sequence folders, folders of sequence folders, glob patterns, and at
        most one manifest (``.toml``).
    out:
        Output root (default: the manifest's ``[batch] out``).
    settings, sweep:
        ``--set KEY=VALUE`` and ``--sweep KEY=V1,V2`` options; they override
        the manifest's ``[settings]`` and ``[sweep]`` per key.
    dask:
        The command's cluster options; each one given (not None or False)
        overrides the manifest's ``[dask]`` table.

    Raises
    ------
    InputError
        Bad sources, manifest or options (before any job runs).
    """
    manifests = [Path(s) for s in sources if str(s).endswith(".toml")]
    if len(manifests) > 1:
        raise InputError(f"give at most one manifest, got {[str(m) for m in manifests]}", field="SOURCES")
    manifest = load_manifest(manifests[0]) if manifests else None
    others = [s for s in sources if not str(s).endswith(".toml")]
    specs = merge_specs([*(manifest.sequences if manifest else ()), *specs_from_sources(others)])
    out = Path(out) if out is not None else (manifest.out if manifest else None)
    if out is None:
        raise InputError("name the output folder with --out (or [batch] out in a manifest)", field="--out")
    base = manifest.dask if manifest else DaskSettings()
    dask = DaskSettings(**{f.name: getattr(dask, f.name) or getattr(base, f.name) for f in fields(DaskSettings)})
    all_settings = {**(manifest.settings if manifest else {}),
                    **parse_assignments(settings, sweep=False, option="--set")}
    all_sweep = {**(manifest.sweep if manifest else {}), **parse_assignments(sweep, sweep=True, option="--sweep")}
    return BatchPlan(tuple(plan_jobs(specs, out, all_settings, all_sweep)), len(specs), out, dask)


# --------------------------------------------------------------------------- one job (runs on a worker)


def _expected_frames(config: TrackConfig, n_frames: int) -> int:
    stop = n_frames if config.stop is None else min(config.stop, n_frames)
    return max(stop - config.start, 0)


def _tracked_frames(path: Path) -> int | None:
    """Frames in a ``track.npz``, or None when it is missing or unreadable."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return int(len(npz["frames"]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def _read_metrics(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def run_state(out: Path, config: TrackConfig, n_frames: int) -> str:
    """What a job's output folder holds.

    Parameters
    ----------
    out:
        The job's folder.
    config:
        The job's configuration.
    n_frames:
        F, the sequence's frames.

    Returns
    -------
    str
        ``"new"`` (no run, or a run with other settings: track afresh),
        ``"partial"`` (same settings, not every frame: resume),
        ``"tracked"`` (every frame, no ``metrics.json``: evaluate) or
        ``"complete"`` (skip).
    """
    from markerless.track import CHECKPOINT

    try:
        saved, _ = TrackConfig.from_toml(out / "run.toml")
    except InputError:
        return "new"
    if saved != config:
        return "new"
    if (out / CHECKPOINT).exists() or _tracked_frames(out / "track.npz") != _expected_frames(config, n_frames):
        return "partial"
    if _read_metrics(out / "metrics.json") is None:
        return "tracked"
    return "complete"


def run_job(job: Job) -> JobResult:
    """Run one job: skip, evaluate, resume or track (see :func:`run_state`), then evaluate.

    Bad input is returned as a ``"failed"`` result carrying the message; an
    :class:`~markerless.errors.InputWarning` (a damaged frame ended the run
    early, a calibration looks unusual) is kept in the result's ``error`` as
    ``"warning: ..."``. Any
    other exception propagates (Dask records it with the task).
    """
    from markerless.evaluate import evaluate_run
    from markerless.io.sequence import open_sequence
    from markerless.track import CHECKPOINT, track_sequence

    t0 = time.perf_counter()
    resumed = False

    def result(status: str, error: str | None = None) -> JobResult:
        metrics = _read_metrics(job.out / "metrics.json") if status != "failed" else None
        return JobResult(job.name, job.label, job.out, status, error, metrics, time.perf_counter() - t0)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InputWarning)
        try:
            sequence = open_sequence(job.sequence)
            state = run_state(job.out, job.config, sequence.n_frames)
            if state == "complete":
                return result("skipped")
            if state in ("new", "partial"):  # the job replaces a run with other settings, or one it cannot resume
                resumed = state == "partial" and (job.out / CHECKPOINT).exists()
                track_sequence(job.sequence, job.out, job.config, resume=state == "partial", overwrite=True)
            evaluate_run(job.out, job.sequence)
        except InputError as exc:
            return result("failed", str(exc))
    notes = list(dict.fromkeys(str(w.message) for w in caught if issubclass(w.category, InputWarning)))
    return result("evaluated" if state == "tracked" else "resumed" if resumed else "done",
                  "; ".join(f"warning: {n}" for n in notes) or None)


# --------------------------------------------------------------------------- summary


def write_summary(path: str | Path, results: Iterable[JobResult]) -> None:
    """Write ``summary.csv`` (:data:`SUMMARY_COLUMNS`, one row per job)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=SUMMARY_COLUMNS)
        writer.writeheader()
        for r in results:
            writer.writerow(r.row())
    os.replace(tmp, path)
