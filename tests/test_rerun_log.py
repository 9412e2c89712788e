"""Logging a run to Rerun: the pure geometry helpers, and a tracked run read back from its .rrd file."""

from __future__ import annotations

import sys
from collections import Counter, defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest

from markerless.cameras import default_rig
from markerless.errors import InputError
from markerless.io.sequence import open_sequence
from markerless.mocap import motion_joints
from markerless.rerun_log import (
    RerunCollector,
    bone_segments,
    pixel_map,
    scaled_size,
    subsample,
    weight_colours,
    world_from_camera,
)
from markerless.synth.gait import gait_motion
from markerless.synth.sequence import SynthSettings, synthesize
from markerless.track import TrackConfig, track_sequence
from markerless.viz import BONES

FRAMES = 3


# --------------------------------------------------------------------------- pure helpers


def test_world_from_camera_inverts_the_calibration_pose():
    rig = default_rig(3)
    X = np.random.default_rng(0).normal(0.0, 1000.0, (7, 3))  # (P, 3) world mm
    x_cam = rig.to_camera(X)  # (V, P, 3): R X + t
    Rw, tw = world_from_camera(rig.R, rig.t)
    np.testing.assert_allclose(np.einsum("vij,vpj->vpi", Rw, x_cam) + tw[:, None], np.broadcast_to(X, x_cam.shape),
                               atol=1e-9)
    np.testing.assert_allclose(tw, rig.centers, atol=1e-9)


def test_pixel_map_turns_opencv_centres_into_rerun_corners_and_follows_cv2_resize():
    S = pixel_map((640, 480), (640, 480))
    np.testing.assert_array_equal(S, [[1, 0, 0.5], [0, 1, 0.5], [0, 0, 1]])  # pixel (0, 0) -> (0.5, 0.5)
    # A 4x4 block at OpenCV pixels 4..7 (centre 5.5, 9.5) halved by cv2.resize: its centre must map exactly.
    image = np.zeros((32, 24), np.uint8)
    image[8:12, 4:8] = 255
    small = cv2.resize(image, scaled_size((24, 32), 0.5), interpolation=cv2.INTER_AREA)
    rows, cols = np.nonzero(small)
    centre_rerun = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # Rerun pixel centres are at +0.5
    S = pixel_map((24, 32), small.shape[::-1])
    np.testing.assert_allclose(S[:2, :2] @ [5.5, 9.5] + S[:2, 2], centre_rerun)
    # K' = S K projects camera points to the mapped pixels.
    K = np.array([[500.0, 0.0, 319.5], [0.0, 510.0, 239.5], [0.0, 0.0, 1.0]])
    x = np.array([120.0, -80.0, 2500.0])
    uv = (K @ x)[:2] / x[2]
    uvp = (S @ K @ x)[:2] / x[2]
    np.testing.assert_allclose(uvp, S[:2, :2] @ uv + S[:2, 2])


def test_scaled_size_subsample_bones_and_weight_colours():
    assert scaled_size((640, 480), 0.5) == (320, 240) and scaled_size((3, 1), 0.1) == (1, 1)
    np.testing.assert_array_equal(subsample(5, 10), np.arange(5))
    idx = subsample(1000, 7)
    assert len(idx) == 7 == len(np.unique(idx)) and idx[0] == 0 and idx[-1] == 999
    joints = np.arange(15 * 3, dtype=float).reshape(15, 3)
    segments = bone_segments(joints)
    assert segments.shape == (len(BONES), 2, 3)
    np.testing.assert_array_equal(segments[0], joints[list(BONES[0])])
    colours = weight_colours(np.array([0.0, np.log(0.5), -np.inf, np.nan]), (1, 2, 3))
    np.testing.assert_array_equal(colours[:, :3], np.tile([1, 2, 3], (4, 1)))
    assert colours[:, 3].tolist() == [255, 148, 40, 40]  # 40 + 215 · (1, ½, 0, 0), rounded


def test_missing_rerun_is_a_clear_input_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # makes `import rerun` raise ImportError
    with pytest.raises(InputError, match="rerun-sdk"):
        RerunCollector(tmp_path / "run.rrd")


@pytest.mark.parametrize("kwargs, field", [
    (dict(max_particles=0), "max_particles"), (dict(image_scale=0.0), "image_scale"),
    (dict(image_scale=1.5), "image_scale"), (dict(jpeg_quality=0), "jpeg_quality"),
])
def test_bad_settings_name_their_field(tmp_path, kwargs, field):
    with pytest.raises(InputError) as info:
        RerunCollector(tmp_path / "run.rrd", **kwargs)
    assert info.value.field == field


# --------------------------------------------------------------------------- a tracked run


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("seq") / "walk"
    joints = motion_joints(gait_motion(n_frames=FRAMES, fps=60.0))
    synthesize(joints, 60.0, out, default_rig(2), SynthSettings(masks="exact", seed=3), name="walk",
               rng=np.random.default_rng(3))
    return out


def _read_back(path: Path) -> tuple[dict[str, set[int]], dict[str, dict[str, list]]]:
    """(entity -> frames it was logged at, entity -> component -> values in frame order) from an .rrd file."""
    from rerun.chunk import RrdReader

    rows: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))  # entity -> component -> (f, value)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        entity = chunk.entity_path.lstrip("/")
        times = batch.column("frame").to_pylist() if "frame" in batch.schema.names else [-1] * batch.num_rows
        for name in batch.schema.names:
            if ":" in name:
                rows[entity][name].extend(zip(times, batch.column(name).to_pylist()))
    frames = {e: {f for c in comps.values() for f, _ in c if f >= 0} for e, comps in rows.items()}
    values = {e: {n: [v for _, v in sorted(c, key=lambda fv: fv[0])] for n, c in comps.items()}
              for e, comps in rows.items()}
    return frames, values


def test_tracked_run_is_logged_and_reads_back(seq, tmp_path, monkeypatch):
    rr = pytest.importorskip("rerun")
    # The SDK's default batcher, told by these to flush after every row, would write a chunk per entity and
    # frame; the collector's own batching must still give every entity one chunk.
    monkeypatch.setenv("RERUN_FLUSH_TICK_SECS", "0")
    monkeypatch.setenv("RERUN_FLUSH_NUM_BYTES", "0")
    path = tmp_path / "logs" / "run.rrd"  # the folder is created
    with RerunCollector(path, images=open_sequence(seq), max_particles=8) as collector:
        result = track_sequence(seq, tmp_path / "out", TrackConfig(coarse=20, fine=20), collectors=[collector])
    assert path.is_file() and path.stat().st_size > 0
    with pytest.raises(RuntimeError, match="closed"):
        collector(0, None, None, None, None)
    collector.close()  # twice is fine
    try:
        import rerun.chunk  # noqa: F401  (the .rrd reader, rerun-sdk >= 0.41)
    except ImportError:
        pytest.skip(f"rerun-sdk {rr.__version__} has no .rrd reader; the file was written")

    frames, values = _read_back(path)
    want = set(range(FRAMES))
    from rerun.chunk import RrdReader

    chunks = Counter(chunk.entity_path.lstrip("/") for chunk in RrdReader(path).stream())
    timed_entities = [e for e in chunks if frames.get(e)]
    assert len(timed_entities) >= 20 and all(chunks[e] == 1 for e in timed_entities), chunks
    assert sum(chunks.values()) <= len(chunks) + 8  # the static rows: a few more than one chunk per entity
    timed = ["world/estimate/joints", "world/estimate/skeleton", "world/coarse/joints", "world/coarse/skeleton",
             "world/particles/coarse", "world/particles/fine", "metrics/log_likelihood", "metrics/n_evaluations",
             "metrics/ess", *(f"world/cameras/{c}/{e}" for c in ("C1", "C2")
                             for e in ("image", "mask", "outline", "skeleton", "joints"))]
    for entity in timed:
        assert frames[entity] == want, entity

    # 3D: the estimate's joints as tracked, the clouds subsampled to max_particles.
    logged = np.array(values["world/estimate/joints"]["Points3D:positions"])  # (F, J, 3) float32
    np.testing.assert_allclose(logged, result.joints3d, rtol=1e-6, atol=1e-3)
    assert [len(p) for p in values["world/particles/coarse"]["Points3D:positions"]] == [8] * FRAMES
    assert len(values["world/estimate/skeleton"]["LineStrips3D:strips"][0]) == len(BONES)
    np.testing.assert_allclose(np.ravel(values["metrics/log_likelihood"]["Scalars:scalars"]),
                               result.log_likelihood, rtol=1e-12)

    # Cameras: camera-to-world transforms and pinholes at half size with the pixel map.
    rig = open_sequence(seq).rig
    for v, cam in enumerate(rig):
        cv = values[f"world/cameras/{cam.name}"]
        (translation,), (mat3x3,) = cv["Transform3D:translation"], cv["Transform3D:mat3x3"]  # one static row each
        np.testing.assert_allclose(translation[0], cam.center, rtol=1e-6, atol=1e-3)
        np.testing.assert_allclose(np.reshape(mat3x3[0], (3, 3)).T, cam.R.T, atol=1e-6)  # stored column-major
        size = scaled_size(cam.size, 0.5)
        assert tuple(cv["Pinhole:resolution"][0][0]) == size
        K = pixel_map(cam.size, size) @ cam.K
        np.testing.assert_allclose(np.reshape(cv["Pinhole:image_from_camera"][0][0], (3, 3)).T, K, rtol=1e-6)
        # 2D joints: the OpenCV projection through the same map.
        S = pixel_map(cam.size, size)
        uv = rig.project(result.joints3d)[v] * np.diag(S)[:2] + S[:2, 2]  # (F, J, 2)
        np.testing.assert_allclose(np.array(values[f"world/cameras/{cam.name}/joints"]["Points2D:positions"]),
                                   uv, rtol=1e-6, atol=1e-3)


def test_condensation_run_logs_its_one_cloud(seq, tmp_path):
    pytest.importorskip("rerun")
    path = tmp_path / "run.rrd"
    with RerunCollector(path, image_scale=1.0) as collector:
        track_sequence(seq, tmp_path / "out", TrackConfig(filter="condensation", particles=20, views=("C2",)),
                       collectors=[collector])
    try:
        frames, values = _read_back(path)
    except ImportError:
        pytest.skip("this rerun-sdk has no .rrd reader")
    assert frames["world/particles/particles"] == set(range(FRAMES))
    assert "world/coarse/joints" not in frames and "world/cameras/C1" not in frames
    assert "world/cameras/C2/image" not in frames  # no images= : masks only
    sequence = open_sequence(seq)
    for f, (buffer,) in enumerate(values["world/cameras/C2/mask"]["SegmentationImage:buffer"]):
        logged = np.array(buffer, np.uint8).reshape(480, 640)  # full size at image_scale = 1
        np.testing.assert_array_equal(logged == 1, sequence.read_mask("C2", f))


def test_track_command_writes_a_recording(seq, tmp_path):
    pytest.importorskip("rerun")
    from typer.testing import CliRunner

    from markerless.cli import app

    rrd = tmp_path / "run.rrd"
    result = CliRunner().invoke(app, ["track", str(seq), "--out", str(tmp_path / "out"), "--coarse", "20",
                                      "--fine", "20", "--rerun", str(rrd)])
    assert result.exit_code == 0, result.output
    assert rrd.stat().st_size > 10_000
