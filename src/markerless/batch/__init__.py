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

The package
-----------
Three modules, one step each, whose public names are all importable from here:
:mod:`~markerless.batch.manifest` (sources and manifests: what to track),
:mod:`~markerless.batch.jobs` (planning jobs, running one, the summary) and
:mod:`~markerless.batch.cluster` (the Dask client and the running of jobs as
tasks). The console command, with its progress bars and summary table, is
``markerless batch`` (:func:`markerless.cli.batch_command`).

References
----------
- M. Rocklin, "Dask: parallel computation with blocked algorithms and task
  scheduling", *Proc. 14th Python in Science Conf.* (SciPy), 2015.
- Dask.distributed documentation, https://distributed.dask.org/
  (``LocalCluster``, ``as_completed``, TLS security).
"""

from markerless.batch.cluster import local_workers, open_client, run_batch, security_from_files
from markerless.batch.jobs import (
    DEFAULT_LABEL,
    SUMMARY_COLUMNS,
    BatchPlan,
    Job,
    JobResult,
    config_digest,
    job_label,
    plan_batch,
    plan_jobs,
    run_job,
    run_state,
    write_summary,
)
from markerless.batch.manifest import (
    DaskSettings,
    Manifest,
    SequenceSpec,
    find_sequences,
    load_manifest,
    parse_manifest,
    specs_from_sources,
)
from markerless.config import parse_assignments

__all__ = [
    "DEFAULT_LABEL",
    "BatchPlan",
    "DaskSettings",
    "Job",
    "JobResult",
    "Manifest",
    "SequenceSpec",
    "SUMMARY_COLUMNS",
    "config_digest",
    "find_sequences",
    "job_label",
    "load_manifest",
    "local_workers",
    "open_client",
    "parse_assignments",
    "parse_manifest",
    "plan_batch",
    "plan_jobs",
    "run_batch",
    "run_job",
    "run_state",
    "security_from_files",
    "specs_from_sources",
    "write_summary",
]
