"""``markerless batch``: many sequences × many settings, on a Dask cluster.

A *job* is one sequence tracked with one combination of settings; it writes
its own output folder ``OUT/<sequence>/<settings>/`` (the files of
``markerless track`` plus ``metrics.json``) and is one Dask task. Jobs come
from sources — a sequence folder, a folder of sequence folders, a glob
pattern, or a TOML *manifest* — and from sweeps, whose Cartesian product
gives the settings combinations::

    manifest = load_manifest("batch.toml")
    jobs = plan_jobs(manifest.sequences, "runs", manifest.settings, manifest.sweep)
    with open_client(manifest.dask) as client:          # LocalCluster by default
        results = run_batch(jobs, client)              # [JobResult], in job order
    write_summary("runs/summary.csv", results)

The manifest (``docs/batch.md`` has a commented example)::

    [batch]
    out = "runs"                       # relative to the manifest
    sequences = ["data/*"]            # folders, folders of folders, globs

    [settings]                         # every job (TrackConfig fields)
    fine = 200

    [sweep]                            # one job per combination: 2 x 3 = 6
    coarse = [50, 300]
    seed = [0, 1, 2]

    [[sequence]]                       # a sequence with its own settings
    path = "data/walk"
    settings = { views = ["C1", "C2"] }

    [dask]
    scheduler = "tls://scheduler.example.org:8786"   # default: a LocalCluster
    tls_ca_file = "ca.pem"
    tls_client_cert = "client.pem"
    tls_client_key = "client.key"

Settings are resolved from the least to the most specific: the defaults of
:class:`~markerless.track.TrackConfig`, ``[settings]``, the sweep, a
sequence's own ``settings`` (a key a sequence sets itself is not swept for
it) — and a sequence's own ``sweep`` replaces the global values of its keys.

Resuming
--------
Each job first looks at its folder (:func:`run_state`). A folder whose
``run.toml`` holds the *same* configuration, whose ``track.npz`` has every
frame and which holds ``metrics.json`` is complete and the job is skipped;
with the tracking complete but no metrics, only the evaluation runs; a run
interrupted after a checkpoint continues from it (``track --resume``); a
folder with other settings, or none, is tracked afresh. Running the same
batch again therefore only does what is missing.

Failures
--------
A job whose input is bad (an :class:`~markerless.errors.InputError`: a
missing calibration, an unknown camera, ...) is recorded with its message as
``failed`` and the others go on; any other exception in a job is a bug, and
is recorded the same way as ``error`` with its type (Dask returns it with the
task). ``OUT/summary.csv`` lists every job.

The cluster
-----------
By default :func:`open_client` starts a :class:`distributed.LocalCluster`:
one worker process per core (at most one per job), one thread each, numba
and BLAS limited to one thread, listening on 127.0.0.1 only, no dashboard
(or one on 127.0.0.1). With a scheduler address it connects to a running
cluster instead (``tcp://`` or ``tls://``, for which a
:class:`distributed.security.Security` is built from certificate files);
its workers must have ``markerless`` installed and see the same paths.

References
----------
- M. Rocklin, "Dask: parallel computation with blocked algorithms and task
  scheduling", *Proc. 14th Python in Science Conf.* (SciPy), 2015.
- Dask.distributed documentation, https://distributed.dask.org/
  (``LocalCluster``, ``as_completed``, TLS security).
"""

from __future__ import annotations

import csv
import glob as globlib
import hashlib
import itertools
import json
import os
import shutil
import time
import tomllib
import uuid
import warnings
import zipfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from markerless.errors import InputError
from markerless.config import TrackConfig, check_setting, check_sweep, parse_assignments

__all__ = [
    "DEFAULT_LABEL",
    "DaskSettings",
    "Job",
    "JobResult",
    "Manifest",
    "SequenceSpec",
    "SUMMARY_COLUMNS",
    "batch_command",
    "config_digest",
    "find_sequences",
    "job_label",
    "load_manifest",
    "local_workers",
    "open_client",
    "parse_assignments",
    "parse_manifest",
    "plan_jobs",
    "run_batch",
    "run_job",
    "run_state",
    "security_from_files",
    "specs_from_sources",
    "summary_table",
    "write_summary",
]

SUMMARY_COLUMNS: tuple[str, ...] = (
    "sequence", "settings", "mpjpe_mm", "precision", "recall", "seconds_per_frame",
    "evaluations_per_frame", "status", "error",
)
"""Columns of ``OUT/summary.csv``: one row per job; empty cells where a value is missing."""

DEFAULT_LABEL = "default"
"""The settings folder of a job without swept settings."""

# --------------------------------------------------------------------------- data


@dataclass(frozen=True)
class SequenceSpec:
    """A sequence to track, with its own settings.

    Attributes
    ----------
    path:
        The sequence folder (DESIGN.md §4).
    name:
        Its output folder name ``OUT/<name>/`` (default: the folder's name).
    settings:
        TrackConfig fields for this sequence only (already validated values).
    sweep:
        Sweep values for this sequence only; replace the global ones per key.
    """

    path: Path
    name: str
    settings: Mapping[str, Any] = field(default_factory=dict)
    sweep: Mapping[str, tuple] = field(default_factory=dict)


@dataclass(frozen=True)
class DaskSettings:
    """Where the jobs run: the ``[dask]`` table of a manifest.

    Attributes
    ----------
    scheduler:
        Address of a running scheduler (``tcp://HOST:PORT``, ``tls://HOST:PORT``);
        None for an embedded LocalCluster.
    workers:
        LocalCluster worker processes (default: one per core, at most one per job).
    dashboard:
        LocalCluster: serve the dashboard on 127.0.0.1 (needs bokeh).
    tls_ca_file, tls_client_cert, tls_client_key:
        PEM files for a ``tls://`` scheduler.
    """

    scheduler: str | None = None
    workers: int | None = None
    dashboard: bool = False
    tls_ca_file: Path | None = None
    tls_client_cert: Path | None = None
    tls_client_key: Path | None = None


@dataclass(frozen=True)
class Manifest:
    """A parsed batch manifest (see the module docstring)."""

    path: Path
    sequences: tuple[SequenceSpec, ...]
    settings: Mapping[str, Any]
    sweep: Mapping[str, tuple]
    dask: DaskSettings
    out: Path | None = None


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


# --------------------------------------------------------------------------- settings values


def _settings_table(raw: Any, **where: Any) -> dict[str, Any]:
    if not isinstance(raw, Mapping):
        raise InputError(f"expected a table, got {raw!r}", **where)
    field_name = where.pop("field")
    return {k: check_setting(k, v, field=f"{field_name}.{k}", **where) for k, v in raw.items()}


def _sweep_table(raw: Any, **where: Any) -> dict[str, tuple]:
    if not isinstance(raw, Mapping):
        raise InputError(f"expected a table, got {raw!r}", **where)
    field_name = where.pop("field")
    return {k: check_sweep(k, v, field=f"{field_name}.{k}", **where) for k, v in raw.items()}


# --------------------------------------------------------------------------- sources


def _is_sequence(path: Path) -> bool:
    return (path / "calibration.toml").is_file()


def find_sequences(source: str | Path, base: Path | None = None) -> list[Path]:
    """The sequence folders named by one source.

    Parameters
    ----------
    source:
        A sequence folder (it holds ``calibration.toml``), a folder of sequence
        folders, or a glob pattern (``data/*``, ``data/**/S*``) matching either.
    base:
        Folder that relative sources are relative to (default: the current one).

    Returns
    -------
    list of Path
        Sorted, absolute.

    Raises
    ------
    InputError
        Nothing found.
    """
    text = str(source)
    path = Path(text).expanduser()
    if base is not None and not path.is_absolute():
        path = base / path
    if globlib.has_magic(text):
        matches = [Path(p) for p in sorted(globlib.glob(str(path), recursive=True))]
        found = [p for m in matches if m.is_dir() for p in ([m] if _is_sequence(m) else _children(m))]
        if not found:
            raise InputError(f"no sequence folder (with calibration.toml) matches {text!r}", path=path)
    elif not path.is_dir():
        raise InputError("no such folder", path=path)
    elif _is_sequence(path):
        found = [path]
    else:
        found = _children(path)
        if not found:
            raise InputError("neither a sequence folder (no calibration.toml) nor a folder of "
                             "sequence folders", path=path)
    return sorted({p.resolve() for p in found})


def _children(folder: Path) -> list[Path]:
    return [p for p in sorted(folder.iterdir()) if p.is_dir() and _is_sequence(p)]


def _check_name(name: Any, **where: Any) -> str:
    if not isinstance(name, str) or not name.strip() or name in (".", "..") or any(
            c in name for c in "/\\") or any(ord(c) < 32 for c in name):
        raise InputError(f"a sequence name must be usable as a folder name, got {name!r}", **where)
    return name


def specs_from_sources(sources: Iterable[str | Path], base: Path | None = None) -> list[SequenceSpec]:
    """One :class:`SequenceSpec` (no own settings) per sequence folder the sources name."""
    return [SequenceSpec(path=p, name=p.name) for s in sources for p in find_sequences(s, base)]


def _merge_specs(specs: Iterable[SequenceSpec]) -> tuple[SequenceSpec, ...]:
    """Drop repeated folders (a later spec with settings wins) and check names are unique."""
    by_path: dict[Path, SequenceSpec] = {}
    for spec in specs:
        old = by_path.get(spec.path)
        if old is None or spec.settings or spec.sweep or spec.name != spec.path.name:
            by_path[spec.path] = spec
    by_name: dict[str, Path] = {}
    for spec in by_path.values():
        if spec.name in by_name:
            raise InputError(f"two sequences are named {spec.name!r} ({by_name[spec.name]} and {spec.path}); "
                             "give them distinct names in a manifest ([[sequence]] name = ...)", field="name")
        by_name[spec.name] = spec.path
    return tuple(by_path.values())


# --------------------------------------------------------------------------- manifest


def _manifest_path(raw: Any, base: Path, **where: Any) -> Path:
    if not isinstance(raw, str) or not raw:
        raise InputError(f"expected a path, got {raw!r}", **where)
    path = Path(raw).expanduser()
    return path if path.is_absolute() else base / path


def _dask_table(raw: Any, base: Path, path: Path) -> DaskSettings:
    if not isinstance(raw, Mapping):
        raise InputError("expected a table", path=path, field="dask")
    known = {f.name for f in fields(DaskSettings)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise InputError(f"unknown keys {unknown}; known: {sorted(known)}", path=path, field="dask")
    scheduler = raw.get("scheduler")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler):
        raise InputError(f"expected an address like tcp://HOST:8786, got {scheduler!r}", path=path,
                         field="dask.scheduler")
    workers = raw.get("workers")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise InputError(f"expected a positive integer, got {workers!r}", path=path, field="dask.workers")
    dashboard = raw.get("dashboard", False)
    if not isinstance(dashboard, bool):
        raise InputError(f"expected true or false, got {dashboard!r}", path=path, field="dask.dashboard")
    files = {k: None if raw.get(k) is None else _manifest_path(raw[k], base, path=path, field=f"dask.{k}")
             for k in ("tls_ca_file", "tls_client_cert", "tls_client_key")}
    return DaskSettings(scheduler=scheduler, workers=workers, dashboard=dashboard, **files)


def parse_manifest(doc: Mapping[str, Any], path: str | Path) -> Manifest:
    """Build a :class:`Manifest` from a parsed TOML document.

    Relative paths are relative to the manifest's folder. Raises
    :class:`InputError` naming the manifest and the offending field.
    """
    path = Path(path)
    base = path.parent.resolve()
    unknown = sorted(set(doc) - {"batch", "settings", "sweep", "sequence", "dask"})
    if unknown:
        raise InputError(f"unknown tables {unknown}; a manifest has [batch], [settings], [sweep], "
                         "[[sequence]] and [dask]", path=path, field=unknown[0])
    batch = doc.get("batch", {})
    if not isinstance(batch, Mapping):
        raise InputError("expected a table", path=path, field="batch")
    bad = sorted(set(batch) - {"out", "sequences"})
    if bad:
        raise InputError(f"unknown keys {bad}; [batch] has out and sequences", path=path, field="batch")
    out = None if batch.get("out") is None else _manifest_path(batch["out"], base, path=path, field="batch.out")
    sources = batch.get("sequences", [])
    if isinstance(sources, str):
        sources = [sources]
    if not isinstance(sources, list) or not all(isinstance(s, str) and s for s in sources):
        raise InputError(f"expected a list of folders or glob patterns, got {sources!r}", path=path,
                         field="batch.sequences")
    specs: list[SequenceSpec] = []
    for source in sources:
        try:
            specs.extend(specs_from_sources([source], base))
        except InputError as exc:
            raise InputError(str(exc), path=path, field="batch.sequences") from None
    entries = doc.get("sequence", [])
    if not isinstance(entries, list) or not all(isinstance(e, Mapping) for e in entries):
        raise InputError("expected [[sequence]] tables", path=path, field="sequence")
    for i, entry in enumerate(entries):
        at = f"sequence[{i}]"
        bad = sorted(set(entry) - {"path", "name", "settings", "sweep"})
        if bad:
            raise InputError(f"unknown keys {bad}; a [[sequence]] has path, name, settings and sweep",
                             path=path, field=at)
        if "path" not in entry:
            raise InputError("missing", path=path, field=f"{at}.path")
        folder = _manifest_path(entry["path"], base, path=path, field=f"{at}.path")
        if not _is_sequence(folder):
            raise InputError(f"{folder} is not a sequence folder (no calibration.toml)", path=path,
                             field=f"{at}.path")
        folder = folder.resolve()
        name = _check_name(entry.get("name", folder.name), path=path, field=f"{at}.name")
        specs.append(SequenceSpec(
            path=folder, name=name,
            settings=_settings_table(entry.get("settings", {}), path=path, field=f"{at}.settings"),
            sweep=_sweep_table(entry.get("sweep", {}), path=path, field=f"{at}.sweep")))
    try:
        merged = _merge_specs(specs)
    except InputError as exc:
        raise InputError(str(exc), path=path, field="sequence") from None
    return Manifest(
        path=path, sequences=merged,
        settings=_settings_table(doc.get("settings", {}), path=path, field="settings"),
        sweep=_sweep_table(doc.get("sweep", {}), path=path, field="sweep"),
        dask=_dask_table(doc.get("dask", {}), base, path), out=out)


def load_manifest(path: str | Path) -> Manifest:
    """Read a batch manifest (TOML); see :func:`parse_manifest`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the manifest: {exc}", path=path) from None
    try:
        doc = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, and tomllib's limit on huge integers
        raise InputError(f"not valid TOML: {exc}", path=path) from None
    return parse_manifest(doc, path)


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

    Bad input is returned as a ``"failed"`` result carrying the message; a
    :class:`~markerless.io.sequence.SequenceWarning` (a damaged frame ended the
    run early) is kept in the result's ``error`` as ``"warning: ..."``. Any
    other exception propagates (Dask records it with the task).
    """
    from markerless.evaluate import evaluate_run
    from markerless.io.sequence import SequenceWarning, open_sequence
    from markerless.track import CHECKPOINT, track_sequence

    t0 = time.perf_counter()
    resumed = False

    def result(status: str, error: str | None = None) -> JobResult:
        metrics = _read_metrics(job.out / "metrics.json") if status != "failed" else None
        return JobResult(job.name, job.label, job.out, status, error, metrics, time.perf_counter() - t0)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SequenceWarning)
        try:
            sequence = open_sequence(job.sequence)
            state = run_state(job.out, job.config, sequence.n_frames)
            if state == "complete":
                return result("skipped")
            if state == "new":
                (job.out / "metrics.json").unlink(missing_ok=True)
                shutil.rmtree(job.out / CHECKPOINT, ignore_errors=True)
            if state in ("new", "partial"):
                resumed = state == "partial" and (job.out / CHECKPOINT).exists()
                track_sequence(job.sequence, job.out, job.config, resume=state == "partial")
            evaluate_run(job.out, job.sequence)
        except InputError as exc:
            return result("failed", str(exc))
    notes = list(dict.fromkeys(str(w.message) for w in caught if issubclass(w.category, SequenceWarning)))
    return result("evaluated" if state == "tracked" else "resumed" if resumed else "done",
                  "; ".join(f"warning: {n}" for n in notes) or None)


# --------------------------------------------------------------------------- the cluster


def security_from_files(ca_file: str | Path, cert: str | Path, key: str | Path):
    """A :class:`distributed.security.Security` for a ``tls://`` scheduler, from PEM files.

    Raises
    ------
    InputError
        A file is missing (naming the manifest field it came from).
    """
    from distributed.security import Security

    for name, value in (("tls_ca_file", ca_file), ("tls_client_cert", cert), ("tls_client_key", key)):
        if value is None or not Path(value).is_file():
            raise InputError("TLS needs this file and it is not there" if value is not None
                             else "a tls:// scheduler needs tls_ca_file, tls_client_cert and tls_client_key",
                             path=value, field=f"dask.{name}")
    return Security(tls_ca_file=str(ca_file), tls_client_cert=str(cert), tls_client_key=str(key),
                    require_encryption=True)


def local_workers(n_jobs: int, requested: int | None = None) -> int:
    """Worker processes of a LocalCluster: ``requested``, else one per usable core; at most one per job."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(requested or cores, max(n_jobs, 1)))


def _distributed():
    """``(Client, LocalCluster)``, or a one-line hint when Dask is not installed."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ModuleNotFoundError("markerless batch needs Dask: pip install 'dask[distributed]>=2024.1' "
                                  "(or 'markerless[batch]')") from exc
    return Client, LocalCluster


@contextmanager
def open_client(settings: DaskSettings, n_jobs: int = 1, timeout_s: float = 20.0) -> Iterator[Any]:
    """A :class:`distributed.Client`: to ``settings.scheduler``, or to a new LocalCluster.

    The LocalCluster has :func:`local_workers` processes with one thread each
    (``NUMBA_NUM_THREADS=1``; Dask already sets the BLAS/OpenMP variables),
    listens on 127.0.0.1 only and serves no dashboard unless
    ``settings.dashboard`` (then on 127.0.0.1:8787). Both are closed on exit.

    Raises
    ------
    InputError
        The scheduler cannot be reached within ``timeout_s``, or TLS files are missing.
    """
    Client, LocalCluster = _distributed()
    if settings.scheduler is None:
        with LocalCluster(
                n_workers=local_workers(n_jobs, settings.workers), threads_per_worker=1, processes=True,
                host="127.0.0.1", dashboard_address="127.0.0.1:8787" if settings.dashboard else None,
                env={"NUMBA_NUM_THREADS": "1"}) as cluster, Client(cluster) as client:
            yield client
        return
    address = settings.scheduler
    security = None
    if address.startswith("tls://"):
        security = security_from_files(settings.tls_ca_file, settings.tls_client_cert, settings.tls_client_key)
    elif "://" in address and not address.startswith("tcp://"):
        raise InputError(f"expected tcp://HOST:PORT or tls://HOST:PORT, got {address!r}", field="--scheduler")
    try:
        client = Client(address, security=security, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}", field="--scheduler") from None
    try:
        yield client
    finally:
        client.close()


# --------------------------------------------------------------------------- running


def _failure(job: Job, future: Any) -> JobResult:
    """The result of a task that raised (a bug) or was lost (a worker died, cancelled)."""
    if future.status == "error":
        exc = future.exception()
        return JobResult(job.name, job.label, job.out, "error", f"{type(exc).__name__}: {exc}")
    return JobResult(job.name, job.label, job.out, "error", f"task {future.status}")


def run_batch(
    jobs: Sequence[Job],
    client: Any,
    on_result: Callable[[JobResult], None] | None = None,
) -> list[JobResult]:
    """Run the jobs as Dask tasks and collect their results.

    Parameters
    ----------
    jobs:
        From :func:`plan_jobs`.
    client:
        A :class:`distributed.Client`.
    on_result:
        Called with each result as its task completes (in completion order).

    Returns
    -------
    list of JobResult
        In job order. No job's failure stops the others.
    """
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    futures = {
        client.submit(run_job, job, key=f"track-{job.name}/{job.label}-{token}", pure=False, retries=0): i
        for i, job in enumerate(jobs)
    }
    results: list[JobResult | None] = [None] * len(jobs)
    for future in as_completed(futures):
        i = futures[future]
        results[i] = future.result() if future.status == "finished" else _failure(jobs[i], future)
        future.release()
        if on_result is not None:
            on_result(results[i])
    return [r for r in results if r is not None]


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


def summary_table(results: Iterable[JobResult]):
    """A :class:`rich.table.Table` of the results (errors shortened)."""
    from rich.table import Table

    table = Table(title="batch summary", show_header=True)
    for name, justify in (("sequence", "left"), ("settings", "left"), ("3D error mm", "right"),
                          ("precision", "right"), ("recall", "right"), ("ms / frame", "right"),
                          ("evals / frame", "right"), ("status", "left")):
        table.add_column(name, justify=justify)
    for r in results:
        m = r.metrics or {}

        def fmt(key: str, spec: str, scale: float = 1.0) -> str:
            value = m.get(key)
            return "" if value is None else format(float(value) * scale, spec)

        status = r.status if r.error is None else f"{r.status}: {_shorten(r.error, 70)}"
        style = None if r.ok else "red"
        table.add_row(r.sequence, r.label, fmt("mpjpe_mm", ".1f"), fmt("precision", ".3f"), fmt("recall", ".3f"),
                      fmt("seconds_per_frame", ".0f", 1e3), fmt("evaluations_per_frame", ".0f"), status,
                      style=style)
    return table


def _shorten(text: str, limit: int) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


# --------------------------------------------------------------------------- the command


def batch_command(
    sources: Sequence[str | Path],
    out: str | Path | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    settings: Sequence[str] = (),
    sweep: Sequence[str] = (),
    dashboard: bool = False,
    tls_ca_file: Path | None = None,
    tls_client_cert: Path | None = None,
    tls_client_key: Path | None = None,
    console: Any = None,
    err_console: Any = None,
) -> list[JobResult]:
    """Everything ``markerless batch`` does: plan, run with progress bars, summarise.

    Parameters
    ----------
    sources:
        Sequence folders, folders of sequence folders, glob patterns, and at
        most one manifest (``.toml``).
    out:
        Output root (default: the manifest's ``[batch] out``).
    scheduler, workers, dashboard, tls_*:
        Override the manifest's ``[dask]`` table.
    settings, sweep:
        ``--set KEY=VALUE`` and ``--sweep KEY=V1,V2`` options; they override
        the manifest's ``[settings]`` and ``[sweep]`` per key.
    console, err_console:
        rich consoles for the summary (stdout) and progress (stderr).

    Returns
    -------
    list of JobResult
        Also written to ``OUT/summary.csv`` and printed.

    Raises
    ------
    InputError
        Bad sources, manifest or options (before any job runs).
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = console or Console()
    err_console = err_console or Console(stderr=True)
    manifests = [Path(s) for s in sources if str(s).endswith(".toml")]
    if len(manifests) > 1:
        raise InputError(f"give at most one manifest, got {[str(m) for m in manifests]}", field="SOURCES")
    manifest = load_manifest(manifests[0]) if manifests else None
    others = [s for s in sources if not str(s).endswith(".toml")]
    specs = list(manifest.sequences if manifest else ()) + specs_from_sources(others)
    specs = list(_merge_specs(specs))
    out = Path(out) if out is not None else (manifest.out if manifest else None)
    if out is None:
        raise InputError("name the output folder with --out (or [batch] out in a manifest)", field="--out")
    base_dask = manifest.dask if manifest else DaskSettings()
    dask_settings = DaskSettings(
        scheduler=scheduler or base_dask.scheduler, workers=workers or base_dask.workers,
        dashboard=dashboard or base_dask.dashboard,
        tls_ca_file=tls_ca_file or base_dask.tls_ca_file,
        tls_client_cert=tls_client_cert or base_dask.tls_client_cert,
        tls_client_key=tls_client_key or base_dask.tls_client_key)
    all_settings = {**(manifest.settings if manifest else {}),
                    **parse_assignments(settings, sweep=False, option="--set")}
    all_sweep = {**(manifest.sweep if manifest else {}), **parse_assignments(sweep, sweep=True, option="--sweep")}
    jobs = plan_jobs(specs, out, all_settings, all_sweep)

    where = dask_settings.scheduler or f"a local cluster of {local_workers(len(jobs), dask_settings.workers)} workers"
    err_console.print(f"{len(jobs)} jobs ({len(specs)} sequences) on {where}", highlight=False)
    per_sequence: dict[str, int] = {}
    for job in jobs:
        per_sequence[job.name] = per_sequence.get(job.name, 0) + 1
    with open_client(dask_settings, len(jobs)) as client, Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("jobs"),
            TextColumn("{task.fields[failed]}"), TimeElapsedColumn(), console=err_console) as progress:
        overall = progress.add_task("all", total=len(jobs), failed="")
        tasks = {name: progress.add_task(f"  {name}", total=n, failed="") for name, n in per_sequence.items()}
        failures: dict[str, int] = {}

        def report(result: JobResult) -> None:
            if not result.ok:
                failures[result.sequence] = failures.get(result.sequence, 0) + 1
                failures["all"] = failures.get("all", 0) + 1
            for task, key in ((tasks[result.sequence], result.sequence), (overall, "all")):
                n_failed = failures.get(key, 0)
                progress.update(task, advance=1, failed=f"[red]{n_failed} failed[/]" if n_failed else "")

        results = run_batch(jobs, client, on_result=report)
    out.mkdir(parents=True, exist_ok=True)
    write_summary(out / "summary.csv", results)
    console.print(summary_table(results))
    counts = {s: sum(r.status == s for r in results) for s in dict.fromkeys(r.status for r in results)}
    console.print(f"wrote {out / 'summary.csv'}: " + ", ".join(f"{n} {s}" for s, n in counts.items()),
                  highlight=False, soft_wrap=True)
    return results
