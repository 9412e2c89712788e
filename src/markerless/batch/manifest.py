"""Batch manifests and sources: which sequences to track, with which settings, on which cluster.

Sources are sequence folders, folders of sequence folders and glob patterns
(:func:`find_sequences`, :func:`specs_from_sources`), or a TOML manifest
(:func:`load_manifest`; ``docs/batch.md`` has a commented example) that also
holds settings for every job, sweeps, per-sequence settings and the Dask
cluster to use. Every setting and sweep is checked by the one checker of the
run's settings (:func:`markerless.config.check_setting`) when the manifest is
read, so a mistake is reported with the manifest and the field before any job
starts.
"""

from __future__ import annotations

import glob as globlib
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from markerless.config import check_setting, check_sweep
from markerless.errors import InputError

__all__ = ["DaskSettings", "Manifest", "SequenceSpec", "find_sequences", "load_manifest", "merge_specs",
           "parse_manifest", "specs_from_sources"]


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
    """A folder with a calibration (``calibration.toml``, or EasyMocap's ``intri.yml`` + ``extri.yml``)."""
    return (path / "calibration.toml").is_file() or all((path / f).is_file() for f in ("intri.yml", "extri.yml"))


def find_sequences(source: str | Path, base: Path | None = None) -> list[Path]:
    """The sequence folders named by one source.

    Parameters
    ----------
    source:
        A sequence folder (it holds ``calibration.toml`` or EasyMocap's files), a folder of sequence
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
            raise InputError(f"no sequence folder (with calibration.toml or intri.yml + extri.yml) matches "
                             f"{text!r}", path=path)
    elif not path.is_dir():
        raise InputError("no such folder", path=path)
    elif _is_sequence(path):
        found = [path]
    else:
        found = _children(path)
        if not found:
            raise InputError("neither a sequence folder (no calibration.toml, or intri.yml + extri.yml) nor a "
                             "folder of sequence folders", path=path)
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


def merge_specs(specs: Iterable[SequenceSpec]) -> tuple[SequenceSpec, ...]:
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
            raise InputError(f"{folder} is not a sequence folder (no calibration.toml, or intri.yml + extri.yml)",
                             path=path, field=f"{at}.path")
        folder = folder.resolve()
        name = _check_name(entry.get("name", folder.name), path=path, field=f"{at}.name")
        specs.append(SequenceSpec(
            path=folder, name=name,
            settings=_settings_table(entry.get("settings", {}), path=path, field=f"{at}.settings"),
            sweep=_sweep_table(entry.get("sweep", {}), path=path, field=f"{at}.sweep")))
    try:
        merged = merge_specs(specs)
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
