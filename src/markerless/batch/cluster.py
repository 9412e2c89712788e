"""The Dask cluster a batch runs on, and the running of its jobs as tasks.

By default :func:`open_client` starts a :class:`distributed.LocalCluster`:
one worker process per core (at most one per job), one thread each, numba
and BLAS limited to one thread, listening on 127.0.0.1 only, no dashboard
(or one on 127.0.0.1). With a scheduler address it connects to a running
cluster instead (``tcp://`` or ``tls://``, for which a
:class:`distributed.security.Security` is built from certificate files);
its workers must have ``markerless`` installed and see the same paths.
:func:`run_batch` submits one task per job and collects the results.

References
----------
- Dask.distributed documentation, https://distributed.dask.org/
  (``LocalCluster``, ``as_completed``, TLS security).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from markerless.batch.jobs import Job, JobResult, run_job
from markerless.batch.manifest import DaskSettings
from markerless.errors import InputError

__all__ = ["local_workers", "open_client", "run_batch", "security_from_files"]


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
