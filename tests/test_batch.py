"""markerless.batch: planning, manifests, resuming, and real Dask clusters.

The cluster tests run 4 tiny synthetic sequences (1 camera, 2-3 frames, exact
masks, a 10 + 10 particle budget) on a LocalCluster of 2 worker processes,
then on a ``dask scheduler`` / ``dask worker`` process pair on 127.0.0.1
(plain TCP, and TLS with a throw-away self-signed certificate). One test kills
a worker with SIGKILL in the middle of a 120-frame job and checks that the job
resumes on the other worker to the undisturbed run's outputs.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from markerless.batch import (  # noqa: E402
    DEFAULT_LABEL,
    SUMMARY_COLUMNS,
    DaskSettings,
    JobResult,
    SequenceSpec,
    find_sequences,
    job_label,
    load_manifest,
    open_client,
    parse_assignments,
    plan_jobs,
    run_batch,
    run_job,
    run_state,
    security_from_files,
    write_summary,
)
from markerless.cli import batch_command  # noqa: E402
from markerless.errors import InputError  # noqa: E402
from markerless.track import CHECKPOINT, TrackConfig, track_sequence  # noqa: E402

TINY = ["coarse=10", "fine=10"]
CONFIG = TrackConfig(coarse=10, fine=10)


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    """4 sequence folders s0..s3 (2 or 3 frames, 1 camera 96x72, exact masks, ground truth)."""
    from markerless.cameras import default_rig
    from markerless.mocap import motion_joints
    from markerless.synth.gait import gait_motion
    from markerless.synth.sequence import SynthSettings, synthesize

    root = tmp_path_factory.mktemp("batch") / "data"
    joints = motion_joints(gait_motion(n_frames=3, fps=60.0))
    settings = dict(masks="exact", image_format="png", image_noise=0.0, shadows=False)
    for i in range(4):
        synthesize(joints[: 2 + i % 2], 60.0, root / f"s{i}", default_rig(1, size=(96, 72)),
                   SynthSettings(seed=i, **settings), name=f"s{i}")
    return root


def _summary(out: Path) -> list[dict[str, str]]:
    with (out / "summary.csv").open(newline="") as fh:
        return list(csv.DictReader(fh))


def _statuses(results: list[JobResult]) -> dict[tuple[str, str], str]:
    return {(r.sequence, r.label): r.status for r in results}


def _mtimes(out: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.name != "summary.csv"}


# --------------------------------------------------------------------------- planning (no cluster)


def test_sweep_is_the_cartesian_product_in_key_order(data: Path) -> None:
    specs = [SequenceSpec(path=data / "s0", name="s0")]
    jobs = plan_jobs(specs, "/runs", {"fine": 10}, {"coarse": (50, 300), "seed": (0, 1, 2)})
    assert [j.label for j in jobs] == [f"coarse={c},seed={s}" for c in (50, 300) for s in (0, 1, 2)]
    assert [(j.config.coarse, j.config.seed, j.config.fine) for j in jobs] == [
        (c, s, 10) for c in (50, 300) for s in (0, 1, 2)]
    assert jobs[4].out == Path("/runs/s0/coarse=300,seed=1")


def test_sequence_settings_win_over_the_sweep_and_its_own_sweep_replaces(data: Path) -> None:
    specs = [SequenceSpec(data / "s0", "s0", settings={"coarse": 77}),
             SequenceSpec(data / "s1", "s1", sweep={"seed": (5,)}),
             SequenceSpec(data / "s2", "s2")]
    jobs = plan_jobs(specs, "/r", {"coarse": 1}, {"coarse": (50, 300), "seed": (0, 1)})
    by_seq: dict[str, list[tuple[str, int, int]]] = {}
    for j in jobs:
        by_seq.setdefault(j.name, []).append((j.label, j.config.coarse, j.config.seed))
    assert by_seq["s0"] == [("seed=0", 77, 0), ("seed=1", 77, 1)]  # coarse not swept for s0
    assert by_seq["s1"] == [("coarse=50,seed=5", 50, 5), ("coarse=300,seed=5", 300, 5)]
    assert len(by_seq["s2"]) == 4


def test_no_sweep_gives_the_default_label_and_bad_settings_name_the_job(data: Path) -> None:
    jobs = plan_jobs([SequenceSpec(data / "s0", "s0")], "/r")
    assert [j.label for j in jobs] == [DEFAULT_LABEL] and jobs[0].config == TrackConfig()
    with pytest.raises(InputError, match=r"'coarse'.*sequence 's0', settings coarse=0"):
        plan_jobs([SequenceSpec(data / "s0", "s0")], "/r", sweep={"coarse": (0,)})
    with pytest.raises(InputError, match="no sequences"):
        plan_jobs([], "/r")


def test_labels_are_folder_names() -> None:
    assert job_label({"views": ("C1", "C2"), "delta_scale": 0.5}) == "views=C1+C2,delta_scale=0.5"
    assert job_label({"body": "a/b c"}) == "body=a_b_c"
    assert job_label({}) == DEFAULT_LABEL


def test_assignments_from_the_command_line() -> None:
    assert parse_assignments(["coarse=50", "views=C1,C2", "delta_scale=1"], sweep=False, option="--set") == {
        "coarse": 50, "views": ("C1", "C2"), "delta_scale": 1.0}
    assert parse_assignments(["seed=0,1,2", 'filter=["hpf", "apf"]'], sweep=True, option="--sweep") == {
        "seed": (0, 1, 2), "filter": ("hpf", "apf")}
    for bad, match in (("coarse", "KEY=VALUE"), ("coarse=lots", "integer"), ("colour=red", "unknown setting"),
                       ("coarse=1.5", "integer"), ("delta_scale=inf", "finite")):
        with pytest.raises(InputError, match=match):
            parse_assignments([bad], sweep=False, option="--set")
    with pytest.raises(InputError, match="repeat"):
        parse_assignments(["seed=1,1"], sweep=True, option="--sweep")


def test_find_sequences_from_folders_and_globs(data: Path, tmp_path: Path) -> None:
    everything = [(data / f"s{i}").resolve() for i in range(4)]
    assert find_sequences(data) == everything
    assert find_sequences(data / "s2") == [everything[2]]
    assert find_sequences(str(data / "s[13]")) == [everything[1], everything[3]]
    assert find_sequences("s*", base=data) == everything
    with pytest.raises(InputError, match="no sequence folder"):
        find_sequences(str(data / "x*"))
    with pytest.raises(InputError, match="neither a sequence folder"):
        find_sequences(tmp_path)
    with pytest.raises(InputError, match="no such folder"):
        find_sequences(tmp_path / "missing")


def test_manifest(data: Path, tmp_path: Path) -> None:
    (tmp_path / "ca.pem").write_text("x")
    manifest = tmp_path / "batch.toml"
    manifest.write_text(f"""
[batch]
out = "runs"
sequences = ["{data}/s[01]"]

[settings]
fine = 20

[sweep]
seed = [0, 1]

[[sequence]]
path = "{data / 's1'}"
name = "walk"
settings = {{ views = ["C1"] }}

[dask]
scheduler = "tls://127.0.0.1:8786"
tls_ca_file = "ca.pem"
""")
    m = load_manifest(manifest)
    assert m.out == tmp_path / "runs"
    assert [(s.name, dict(s.settings)) for s in m.sequences] == [("s0", {}), ("walk", {"views": ("C1",)})]
    assert m.settings == {"fine": 20} and m.sweep == {"seed": (0, 1)}
    assert m.dask == DaskSettings(scheduler="tls://127.0.0.1:8786", tls_ca_file=tmp_path / "ca.pem")
    jobs = plan_jobs(m.sequences, m.out, m.settings, m.sweep)
    assert [(j.name, j.label, j.config.views) for j in jobs] == [
        ("s0", "seed=0", ()), ("s0", "seed=1", ()), ("walk", "seed=0", ("C1",)), ("walk", "seed=1", ("C1",))]


@pytest.mark.parametrize("text, field", [
    ("[settings]\ncoarse = 'many'", "settings.coarse"),
    ("[settings]\ncolour = 1", "settings.colour"),
    ("[sweep]\nseed = 3", "sweep.seed"),
    ("[sweep]\nseed = []", "sweep.seed"),
    ("[[sequence]]\nname = 'x'", "sequence[0].path"),
    ("[[sequence]]\npath = 'nowhere'", "sequence[0].path"),
    ("[batch]\nsequences = ['nowhere/*']", "batch.sequences"),
    ("[batch]\nouts = 'x'", "batch"),
    ("[dask]\nworkers = 0", "dask.workers"),
    ("[dask]\nport = 1", "dask"),
    ("[extra]\n", "extra"),
])
def test_manifest_errors_name_the_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "m.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_manifest(path)
    assert info.value.field == field and info.value.path == path


def test_manifest_that_is_not_toml(tmp_path: Path) -> None:
    path = tmp_path / "m.toml"
    path.write_text("[batch\n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_manifest(path)


def test_tls_needs_its_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="tls_ca_file, tls_client_cert and tls_client_key"):
        with open_client(DaskSettings(scheduler="tls://127.0.0.1:1")):
            pass
    with pytest.raises(InputError) as info:
        security_from_files(tmp_path / "ca.pem", tmp_path / "c.pem", tmp_path / "k.pem")
    assert info.value.field == "dask.tls_ca_file"


def test_unreachable_scheduler_is_an_input_error() -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(InputError, match="cannot reach the Dask scheduler"):
        with open_client(DaskSettings(scheduler=f"tcp://127.0.0.1:{port}"), timeout_s=1.0):
            pass
    assert time.monotonic() - t0 < 15
    with pytest.raises(InputError, match="tcp://HOST:PORT"):
        with open_client(DaskSettings(scheduler="ucx://127.0.0.1:1")):
            pass


# --------------------------------------------------------------------------- one job, in process


def test_run_state_and_resume_of_an_interrupted_run(data: Path, tmp_path: Path) -> None:
    """new -> partial (checkpoint) -> resumed to the uninterrupted result -> tracked -> complete."""
    seq, out = data / "s1", tmp_path / "job"
    config = TrackConfig(coarse=10, fine=10, checkpoint_every=1)
    assert run_state(out, config, 3) == "new"

    class Stop(Exception):
        pass

    def interrupt(f, *_):
        if f == 1:
            raise Stop

    with pytest.raises(Stop):
        track_sequence(seq, out, config, progress=interrupt)
    assert (out / CHECKPOINT / "state.npz").is_file()
    assert run_state(out, config, 3) == "partial"
    assert run_state(out, TrackConfig(coarse=11, fine=10, checkpoint_every=1), 3) == "new"

    from markerless.batch import Job

    job = Job(seq.resolve(), "s1", "x", config, out)
    result = run_job(job)
    assert result.status == "resumed" and result.metrics["frames"] == 3
    reference = track_sequence(seq, tmp_path / "reference", config)
    with np.load(out / "track.npz", allow_pickle=False) as npz:
        assert np.array_equal(npz["states"], reference.states)
    (out / "metrics.json").unlink()
    assert run_state(out, config, 3) == "tracked"
    assert run_job(job).status == "evaluated"
    assert run_state(out, config, 3) == "complete"
    assert run_job(job).status == "skipped"
    assert run_state(out, config, 4) == "partial"  # the sequence grew


def test_bad_input_is_a_failed_job_not_an_exception(data: Path, tmp_path: Path) -> None:
    from markerless.batch import Job

    job = Job(data / "s0", "s0", "x", TrackConfig(coarse=10, fine=10, views=("C9",)), tmp_path / "o")
    result = run_job(job)
    assert result.status == "failed" and "unknown cameras ['C9']" in result.error and not result.ok
    assert result.row()["status"] == "failed" and result.row()["mpjpe_mm"] == ""


def test_a_run_cut_short_by_a_damaged_frame_carries_the_warning(data: Path, tmp_path: Path) -> None:
    from markerless.batch import Job

    seq = tmp_path / "seq"
    shutil.copytree(data / "s1", seq)
    shutil.rmtree(seq / "masks")  # background subtraction: the images are read
    (seq / "images" / "C1" / "000001.png").write_bytes(b"not a PNG")
    result = run_job(Job(seq, "s1", "x", CONFIG, tmp_path / "o"))
    assert result.status == "done" and result.metrics["frames"] == 1
    assert result.error.startswith("warning: camera 'C1': cannot read frame 1 of 3")
    assert run_state(tmp_path / "o", CONFIG, 3) == "partial"


def test_summary_csv_columns(tmp_path: Path) -> None:
    results = [JobResult("a", "seed=0", tmp_path, "done", None, {"mpjpe_mm": 12.5, "precision": 0.5, "recall": 1,
                                                                   "seconds_per_frame": 0.25,
                                                                   "evaluations_per_frame": 100}),
               JobResult("b", "default", tmp_path, "failed", "x.toml: bad, really")]
    write_summary(tmp_path / "summary.csv", results)
    rows = _summary(tmp_path)
    assert list(rows[0]) == list(SUMMARY_COLUMNS)
    assert rows[0] == {"sequence": "a", "settings": "seed=0", "mpjpe_mm": "12.5", "precision": "0.5",
                       "recall": "1.0", "seconds_per_frame": "0.25", "evaluations_per_frame": "100.0",
                       "status": "done", "error": ""}
    assert rows[1]["error"] == "x.toml: bad, really" and rows[1]["mpjpe_mm"] == ""


# --------------------------------------------------------------------------- a LocalCluster


def test_local_cluster_batch_then_rerun_then_resume(data: Path, tmp_path: Path) -> None:
    out = tmp_path / "runs"
    results = batch_command([str(data)], out, workers=2, settings=TINY, sweep=["seed=0,1"])
    assert len(results) == 8 and all(r.status == "done" for r in results)
    rows = _summary(out)
    assert [(r["sequence"], r["settings"]) for r in rows] == [(f"s{i}", f"seed={s}") for i in range(4) for s in (0, 1)]
    for r in rows:
        job = out / r["sequence"] / r["settings"]
        metrics = json.loads((job / "metrics.json").read_text())
        assert float(r["mpjpe_mm"]) == metrics["mpjpe_mm"] and 0 < metrics["mpjpe_mm"] < 300
        assert float(r["evaluations_per_frame"]) == metrics["evaluations_per_frame"]
        assert TrackConfig.from_toml(job / "run.toml")[0] == TrackConfig(coarse=10, fine=10,
                                                                         seed=int(r["settings"][5:]))
    # A worker's run is the in-process run, bit for bit.
    direct = track_sequence(data / "s3", tmp_path / "direct", TrackConfig(coarse=10, fine=10, seed=1))
    with np.load(out / "s3" / "seed=1" / "track.npz", allow_pickle=False) as npz:
        assert np.array_equal(npz["states"], direct.states)

    # Re-running does nothing: every job is skipped and no file is touched.
    before = _mtimes(out)
    again = batch_command([str(data)], out, workers=2, settings=TINY, sweep=["seed=0,1"])
    assert {r.status for r in again} == {"skipped"} and _mtimes(out) == before
    assert [r.metrics for r in again] == [r.metrics for r in results]

    # Interrupt: one job lost its track, one its metrics, one ran with other settings,
    # and one sequence is broken (and its outputs gone).
    (out / "s0" / "seed=0" / "track.npz").unlink()
    (out / "s1" / "seed=1" / "metrics.json").unlink()
    shutil.rmtree(out / "s3" / "seed=0")
    shutil.copytree(out / "s3" / "seed=1", out / "s3" / "seed=0")
    shutil.rmtree(out / "s2")
    calibration = data / "s2" / "calibration.toml"
    saved = calibration.read_bytes()
    calibration.write_text("[cam_0]\nname = 'C1'\n")
    try:
        third = _statuses(batch_command([str(data / "s*")], out, workers=2, settings=TINY, sweep=["seed=0,1"]))
    finally:
        calibration.write_bytes(saved)
    assert third == {("s0", "seed=0"): "done", ("s0", "seed=1"): "skipped",
                     ("s1", "seed=0"): "skipped", ("s1", "seed=1"): "evaluated",
                     ("s2", "seed=0"): "failed", ("s2", "seed=1"): "failed",
                     ("s3", "seed=0"): "done", ("s3", "seed=1"): "skipped"}
    failed = [r for r in _summary(out) if r["status"] == "failed"]
    assert len(failed) == 2 and all("calibration.toml" in r["error"] and "missing field" in r["error"] for r in failed)
    assert TrackConfig.from_toml(out / "s3" / "seed=0" / "run.toml")[0].seed == 0
    # Once the input is repaired, the next run does only the failed jobs.
    fourth = _statuses(batch_command([str(data)], out, workers=2, settings=TINY, sweep=["seed=0,1"]))
    assert [k for k, v in fourth.items() if v != "skipped"] == [("s2", "seed=0"), ("s2", "seed=1")]
    assert fourth[("s2", "seed=0")] == "done"


def test_a_crashing_job_does_not_stop_the_others(data: Path, tmp_path: Path, monkeypatch) -> None:
    """An unexpected exception in a task (a bug) is recorded as 'error' with its type."""
    jobs = plan_jobs([SequenceSpec(data / "s0", "s0"), SequenceSpec(data / "s1", "s1")], tmp_path,
                     {"coarse": 10, "fine": 10})
    jobs[0] = type(jobs[0])(jobs[0].sequence, jobs[0].name, jobs[0].label, jobs[0].config, None)  # out=None: a bug
    with open_client(DaskSettings(workers=1), 1) as client:
        results = run_batch(jobs, client)
    assert results[0].status == "error" and results[0].error.startswith("TypeError")
    assert results[1].status == "done"


# --------------------------------------------------------------------------- a scheduler / worker pair


def _make_certificate(folder: Path) -> tuple[Path, Path]:
    """A throw-away self-signed certificate for 127.0.0.1 (also its own CA)."""
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
                    "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1",
                    "-keyout", str(key), "-out", str(cert)], check=True, capture_output=True, timeout=30)
    return cert, key


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=10)


@pytest.fixture(params=["tcp", "tls"])
def scheduler(request, tmp_path: Path):
    """``dask scheduler`` + ``dask worker`` on 127.0.0.1 (a free port), stopped afterwards.

    Yields (address, tls files or None).
    """
    protocol = request.param
    tls_args: list[str] = []
    files = None
    if protocol == "tls":
        if shutil.which("openssl") is None:
            pytest.skip("openssl is needed to make a test certificate")
        cert, key = _make_certificate(tmp_path)
        files = (cert, cert, key)
        tls_args = ["--tls-ca-file", str(cert), "--tls-cert", str(cert), "--tls-key", str(key)]
    info = tmp_path / "scheduler.json"
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    dask = [sys.executable, "-m", "dask"]
    logs = [open(tmp_path / f"{name}.log", "wb") for name in ("scheduler", "worker")]
    processes: list[subprocess.Popen] = []
    try:
        processes.append(subprocess.Popen(
            [*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--protocol", protocol, "--no-dashboard",
             "--scheduler-file", str(info), *tls_args], stdout=logs[0], stderr=subprocess.STDOUT, env=env))
        deadline = time.monotonic() + 30
        while not info.is_file() or not info.read_text().strip():
            if time.monotonic() > deadline or processes[0].poll() is not None:
                pytest.fail("dask scheduler did not start: " + (tmp_path / "scheduler.log").read_text()[-2000:])
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        assert address.startswith(f"{protocol}://127.0.0.1:")
        processes.append(subprocess.Popen(
            [*dask, "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--nworkers", "1",
             "--no-dashboard", "--death-timeout", "30", *tls_args],
            stdout=logs[1], stderr=subprocess.STDOUT, env=env))
        yield address, files
    finally:
        for process in reversed(processes):
            _stop(process)
        for log in logs:
            log.close()


def test_batch_on_a_running_scheduler(scheduler, data: Path, tmp_path: Path) -> None:
    address, files = scheduler
    manifest = tmp_path / "batch.toml"
    tls = "" if files is None else (f'tls_ca_file = "{files[0]}"\ntls_client_cert = "{files[1]}"\n'
                                    f'tls_client_key = "{files[2]}"\n')
    manifest.write_text(f"""
[batch]
out = "runs"
sequences = ["{data}"]

[settings]
coarse = 10
fine = 10

[[sequence]]
path = "{data / 's1'}"
sweep = {{ seed = [0, 1] }}

[dask]
scheduler = "{address}"
{tls}""")
    results = batch_command([str(manifest)])
    expected = {("s0", "default"), ("s1", "seed=0"), ("s1", "seed=1"), ("s2", "default"), ("s3", "default")}
    assert set(_statuses(results)) == expected
    assert all(r.status == "done" for r in results)
    assert len(_summary(tmp_path / "runs")) == 5
    assert {r.status for r in batch_command([str(manifest)])} == {"skipped"}
    if files is not None:  # the scheduler refuses a client without the certificate
        with pytest.raises(InputError, match="tls_ca_file"):
            batch_command([str(manifest)], tls_ca_file=tmp_path / "nope.pem")


# --------------------------------------------------------------------------- a worker killed mid-job


def _long_sequence(src: Path, dest: Path, n_frames: int) -> Path:
    """``src``'s frames repeated (0, 1, 2, 1, 0, 1, ...) to ``n_frames``: a long sequence without rendering one."""
    shutil.copytree(src, dest, ignore=shutil.ignore_patterns("images", "masks", "groundtruth.csv"))
    n = len(list((src / "images" / "C1").glob("*.png")))
    cycle = [*range(n), *range(n - 2, 0, -1)]
    for folder in ("images", "masks"):
        (dest / folder / "C1").mkdir(parents=True)
        for f in range(n_frames):
            shutil.copyfile(src / folder / "C1" / f"{cycle[f % len(cycle)]:06d}.png", dest / folder / "C1" / f"{f:06d}.png")
    (dest / "sequence.toml").write_text(f'[sequence]\nname = "long"\nfps = 60.0\nframes = {n_frames}\n')
    return dest


def test_a_job_survives_its_worker_killed_mid_run(data: Path, tmp_path: Path) -> None:
    """Issue 25, item 19: SIGKILL the worker in the middle of a tracking job (a LocalCluster of 2 one-thread
    workers on 127.0.0.1). Dask gives the job to the other worker, which resumes it from its checkpoint, and
    the outputs are those of an undisturbed run: joints3d.csv, angles.csv and every track.npz array but the
    wall times."""
    import threading

    seq = _long_sequence(data / "s1", tmp_path / "long", 120)
    config = TrackConfig(coarse=10, fine=10, checkpoint_every=5)
    jobs = plan_jobs([SequenceSpec(seq, "long")], tmp_path / "runs", {"coarse": 10, "fine": 10, "checkpoint_every": 5})
    out = jobs[0].out
    reference = tmp_path / "reference"
    track_sequence(seq, reference, config)  # undisturbed, in this process (also compiles the cached kernels)

    with open_client(DaskSettings(workers=2), 2) as client:
        pids = client.run(os.getpid)  # worker address -> process id
        results: list = []
        runner = threading.Thread(target=lambda: results.extend(run_batch(jobs, client)))
        runner.start()
        deadline = time.monotonic() + 40
        while not (out / CHECKPOINT / "state.npz").is_file() and time.monotonic() < deadline:
            time.sleep(0.005)
        (killed,) = [address for address, keys in client.processing().items() if keys]
        os.kill(pids[killed], signal.SIGKILL)
        assert not (out / "track.npz").exists(), "the job ended before its worker was killed"
        with np.load(out / CHECKPOINT / "state.npz") as npz:
            assert 5 <= int(npz["done"]) < 120  # killed between checkpoints, mid-run
        runner.join(timeout=60)
        assert not runner.is_alive()
        survivors = set(client.run(os.getpid))
    assert killed not in survivors
    (result,) = results
    assert result.status == "resumed" and result.metrics["frames"] == 120, result
    assert (out / "joints3d.csv").read_bytes() == (reference / "joints3d.csv").read_bytes()
    assert (out / "angles.csv").read_bytes() == (reference / "angles.csv").read_bytes()
    with np.load(out / "track.npz") as a, np.load(reference / "track.npz") as b:
        assert set(a.files) == set(b.files)
        for key in a.files:
            if key != "seconds":
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)
