"""Overlay drawing, geometry, videos and stills (markerless.viz).

:func:`make_run` builds a small but complete run folder without the tracker: a
sequence written with :class:`SequenceWriter` (images showing the true
silhouette, ground truth, init joints) and a ``track.npz`` / ``run.toml`` /
``metrics.json`` whose estimate is the true walk plus fixed-seed noise.
``tests/test_report.py`` uses it too.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import struct
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from markerless.body import joint_positions, load_preset
from markerless.cameras import Rig, default_rig
from markerless.errors import InputError
from markerless.io.sequence import SequenceWarning, SequenceWriter, open_sequence
from markerless.io.run import ground_truth, load_run
from markerless.joints import JOINT_NAMES
from markerless.outline import render_silhouettes
from markerless.track import subject_arrays
from markerless.viz import (
    BONES,
    PALETTE,
    draw_overlay,
    frame_label,
    iter_overlays,
    overlay_geometry,
    overlay_stills,
    tile_views,
    write_mosaic,
    write_overlays,
)

FPS = 30.0


def walk_states(model, n_frames: int, fps: float = FPS) -> np.ndarray:
    """A plausible walk along +x: (F, D) states with swinging legs and arms."""
    t = np.arange(n_frames) / fps
    phase = 2 * np.pi * t
    s = np.tile(model.rest_state(), (n_frames, 1))
    i = model.dof_index
    s[:, i("root_tx")] = -300 + 600 * t
    s[:, i("root_tz")] = 950 + 15 * np.cos(2 * phase)
    s[:, i("l_hip_flex")], s[:, i("r_hip_flex")] = 0.4 * np.sin(phase), -0.4 * np.sin(phase)
    s[:, i("l_knee_flex")] = 0.5 * (1 + np.sin(phase + 1))
    s[:, i("r_knee_flex")] = 0.5 * (1 - np.sin(phase + 1))
    s[:, i("l_shoulder_flex")], s[:, i("r_shoulder_flex")] = -0.35 * np.sin(phase), 0.35 * np.sin(phase)
    s[:, i("l_elbow_flex")] = s[:, i("r_elbow_flex")] = 0.4
    return model.clip(s)


def make_run(
    root: Path,
    name: str = "walk",
    cameras: tuple[str, ...] = ("C1", "C2", "C3", "C4"),
    n_frames: int = 6,
    size: tuple[int, int] = (160, 120),
    seed: int = 0,
    extra_settings: str = "",
    metrics: bool = True,
) -> tuple[Path, Path]:
    """Write ``root/seq`` and ``root/out`` (a run of the default body); returns (out, seq)."""
    rng = np.random.default_rng(seed)
    model = load_preset("default")
    rig = Rig(tuple(dataclasses.replace(c, name=n) for c, n in zip(default_rig(len(cameras), size), cameras)))
    true_states = walk_states(model, n_frames)
    noise = np.where(model.is_rotation, rng.normal(0, 0.05, true_states.shape), rng.normal(0, 20, true_states.shape))
    states = model.clip(true_states + noise)
    truth, joints = joint_positions(model, true_states), joint_positions(model, states)
    seq, out = root / "seq", root / "out"
    out.mkdir(parents=True)
    W, H = size
    yy, xx = np.mgrid[0:H, 0:W]
    background = np.stack([60 + 80 * yy / H, 70 + 40 * xx / W, 90 + 0 * xx], -1).astype(np.uint8)
    with SequenceWriter(seq, rig, name, fps=FPS) as writer:
        for f in range(n_frames):
            masks = render_silhouettes(model, true_states[f], rig)
            writer.write_frame(f, np.where(masks[..., None], np.uint8(190), background).astype(np.uint8), masks)
        writer.write_groundtruth(truth)
        writer.write_init_joints(truth[0])
    frames = np.arange(n_frames)
    np.savez(
        out / "track.npz", frames=frames, states=states, joints3d=joints,
        log_likelihood=-500 + rng.normal(0, 20, n_frames), n_evaluations=np.full(n_frames, 800),
        seconds=0.05 + rng.uniform(0, 0.02, n_frames), dof_names=np.array(model.dof_names),
        joint_names=np.array(JOINT_NAMES), views=np.array(cameras), diag_coarse_estimate=states,
        **subject_arrays(model, "default"),
    )
    (out / "run.toml").write_text(
        f'[run]\nversion = "0.1.0"\nsequence = {json.dumps(str(seq))}\n\n[config]\nfilter = "hpf"\n'
        f"coarse = 300\nfine = 500\nseed = {seed}\nviews = {json.dumps(list(cameras))}\n{extra_settings}",
        encoding="utf-8",
    )
    if metrics:
        err = np.linalg.norm(joints - truth, axis=-1)
        (out / "metrics.json").write_text(json.dumps(dict(
            frames=n_frames, mpjpe_mm=float(err.mean()), per_joint_mm=dict(zip(JOINT_NAMES, err.mean(0).tolist())),
            per_frame_mm=err.mean(1).tolist(), mpjpe_2d_px={c: 3.0 for c in cameras}, precision=0.8, recall=0.7,
            log_likelihood=-500.0, evaluations_per_frame=800.0, seconds_per_frame=0.05,
        )))
    return out, seq


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory) -> tuple[Path, Path]:
    return make_run(tmp_path_factory.mktemp("viz"))


def mp4_video_track(path: Path) -> dict:
    """The first video track of an MP4 file, read from its boxes (ISO/IEC 14496-12 and -15).

    Returns ``codec`` (the sample entry: ``avc1`` for H.264, ``mp4v`` for MPEG-4
    Part 2), ``avcC`` (the H.264 configuration record is there), ``profile``
    (its AVCProfileIndication: 66 baseline, 77 main, 100 high), ``size`` (width,
    height) and ``faststart`` (``moov`` comes before ``mdat``).
    """
    data = Path(path).read_bytes()

    def boxes(start: int, end: int):
        while start + 8 <= end:
            size, kind = struct.unpack(">I4s", data[start:start + 8])
            head = 8
            if size == 1:
                size, head = struct.unpack(">Q", data[start + 8:start + 16])[0], 16
            elif size == 0:
                size = end - start
            yield kind.decode("latin-1"), start + head, start + size
            start += size

    def child(kind: str, start: int, end: int) -> tuple[int, int]:
        return next((b, e) for k, b, e in boxes(start, end) if k == kind)

    top = [k for k, _, _ in boxes(0, len(data))]
    moov = child("moov", 0, len(data))
    for kind, b, e in boxes(*moov):
        if kind != "trak":
            continue
        mdia = child("mdia", b, e)
        hb, _ = child("hdlr", *mdia)
        if data[hb + 8:hb + 12] != b"vide":
            continue
        stbl = child("stbl", *child("minf", *mdia))
        sb, se = child("stsd", *stbl)
        (codec, eb, ee), = list(boxes(sb + 8, se))[:1]  # version/flags, entry count, then the first entry
        width, height = struct.unpack(">HH", data[eb + 24:eb + 28])
        avcc = next(((b2, e2) for k, b2, e2 in boxes(eb + 78, ee) if k == "avcC"), None)  # after the 78-byte entry
        return dict(codec=codec, avcC=avcc is not None, profile=None if avcc is None else data[avcc[0] + 1],
                    size=(width, height), faststart=top.index("moov") < top.index("mdat"))
    raise AssertionError(f"{path}: no video track")


def _near(image: np.ndarray, point, colour_bgr, tol: int = 40, radius: int = 1) -> bool:
    """True if some pixel within ``radius`` of ``point`` (x, y) has roughly ``colour_bgr``."""
    x, y = (int(round(c)) for c in point)
    patch = image[y - radius:y + radius + 1, x - radius:x + radius + 1].astype(int)
    return bool((np.abs(patch - np.array(colour_bgr)).max(axis=-1) <= tol).any())


# --------------------------------------------------------------------------- skeleton and drawing


def test_bones_form_a_tree_over_the_15_joints():
    J = len(JOINT_NAMES)
    assert len(BONES) == J - 1
    reached, frontier = {0}, [0]
    while frontier:
        a = frontier.pop()
        for p, c in BONES:
            for u, v in ((p, c), (c, p)):
                if u == a and v not in reached:
                    reached.add(v)
                    frontier.append(v)
    assert reached == set(range(J))


def test_draw_overlay_colours_and_leaves_the_input_alone():
    image = np.zeros((240, 320, 3), np.uint8)
    square = np.array([[[40, 40], [120, 40], [120, 120], [40, 120]]], float)  # (K=1, P=4, 2)
    behind = np.full((1, 4, 2), np.nan)  # a part behind the camera: skipped
    joints = np.tile([200.0, 60.0], (15, 1)) + np.arange(15)[:, None] * [0.0, 10.0]
    truth = joints + [60.0, 0.0]
    joints[3] = np.nan  # a joint behind the camera
    out = draw_overlay(image, np.concatenate([square, behind]), joints, truth, "frame 7", legend=False)
    assert out is not image and not image.any()
    assert _near(out, (80, 40), PALETTE.bgr("outline"))  # middle of the square's top edge
    assert _near(out, (40, 80), PALETTE.bgr("outline"))
    assert not out[60:100, 60:100].any()  # outline only, not filled
    assert _near(out, joints[0], PALETTE.bgr("estimate"), tol=10)
    assert _near(out, truth[0], PALETTE.bgr("truth"), tol=10)
    assert _near(out, truth[3], PALETTE.bgr("truth"), tol=10)
    assert out[2:20, 2:60].max() > 200  # white label text at the top left


def test_draw_overlay_without_truth_and_far_off_points():
    image = np.full((120, 160, 3), 50, np.uint8)
    polygons = np.array([[[1e12, 1e12], [-1e12, 5], [5, 5]]])  # absurd but finite: clipped, not overflowed
    out = draw_overlay(image, polygons, np.full((15, 2), 80.0), None, "")
    assert out.shape == image.shape and out.dtype == np.uint8
    with pytest.raises(ValueError):
        draw_overlay(np.zeros((10, 10)), polygons, np.zeros((15, 2)))


def test_frame_label():
    assert frame_label("C1", 12, 41.26) == "C1  frame 12  3D error 41.3 mm"
    assert frame_label("C2", 0, None) == "C2  frame 0  3D error n/a"
    assert frame_label("C2", 0, float("nan")).endswith("n/a")


def test_tile_views_places_views_on_a_grid():
    views = [np.full((4, 6, 3), v * 40, np.uint8) for v in range(1, 4)]
    grid = tile_views(views)  # 3 views -> 2 x 2, last cell black
    assert grid.shape == (8, 12, 3)
    assert (grid[:4, :6] == 40).all() and (grid[:4, 6:] == 80).all() and (grid[4:, :6] == 120).all()
    assert not grid[4:, 6:].any()
    assert tile_views(views, columns=3).shape == (4, 18, 3)
    assert tile_views([np.zeros((4, 6, 3), np.uint8), np.zeros((8, 12, 3), np.uint8)]).shape == (4, 12, 3)
    assert tile_views(views, width=101).shape == (66, 100, 3)  # 100 · 8/12 = 66.7 -> even sizes


# --------------------------------------------------------------------------- geometry


def test_overlay_geometry_is_the_projection_of_the_run(run_dirs):
    out, seq_dir = run_dirs
    run, seq = load_run(out), open_sequence(seq_dir)
    truth = ground_truth(seq, run.frames)
    geo = overlay_geometry(run.model, run.states, seq.rig, run.joints3d, truth)
    V, F, K = len(seq.rig), run.n_frames, run.model.K
    assert geo.polygons.shape[:3] == (V, F, K) and geo.polygons.shape[-1] == 2
    np.testing.assert_allclose(geo.joints2d, seq.rig.project(run.joints3d))
    np.testing.assert_allclose(geo.truth2d, seq.rig.project(truth))
    np.testing.assert_allclose(geo.error_mm, np.linalg.norm(run.joints3d - truth, axis=-1).mean(-1))
    np.testing.assert_allclose(geo.error_mm, json.loads((out / "metrics.json").read_text())["per_frame_mm"])
    # joints computed from the states when not given
    np.testing.assert_allclose(overlay_geometry(run.model, run.states, seq.rig).joints2d, geo.joints2d)


def test_points_behind_a_camera_are_not_drawn():
    model = load_preset("default")
    rig = default_rig(1, (160, 120))
    state = model.rest_state()
    state[model.dof_index("root_tz")] = 950
    state[model.dof_index("root_ty")] = -3500 - 1200  # C1 stands at y = -3500 looking along +y
    geo = overlay_geometry(model, state[None], rig)
    assert np.isnan(geo.joints2d).all() and np.isnan(geo.polygons).all()


def test_ground_truth_aligns_frames_and_marks_missing(run_dirs):
    _, seq_dir = run_dirs
    seq = open_sequence(seq_dir)
    from markerless.io.joints_csv import read_joints_csv

    _, gt = read_joints_csv(seq.groundtruth_path)
    got = ground_truth(seq, np.array([3, 0, 99]))
    np.testing.assert_array_equal(got[0], gt[3])
    np.testing.assert_array_equal(got[1], gt[0])
    assert np.isnan(got[2]).all()


# --------------------------------------------------------------------------- run folders


def test_load_run_reads_everything(run_dirs):
    out, seq_dir = run_dirs
    run = load_run(out)
    assert run.n_frames == 6 and run.views == ("C1", "C2", "C3", "C4")
    assert run.states.shape == (6, run.model.D) and run.joints3d.shape == (6, 15, 3)
    assert run.config["filter"] == "hpf" and run.sequence_path == seq_dir
    assert run.metrics["precision"] == 0.8
    assert "diag_coarse_estimate" in run.arrays
    np.testing.assert_allclose(joint_positions(run.model, run.states), run.joints3d)


def test_load_run_names_the_bad_file_and_field(tmp_path):
    with pytest.raises(InputError, match="track.npz"):
        load_run(tmp_path)
    np.savez(tmp_path / "track.npz", frames=np.arange(3), states=np.zeros((3, 4)), joints3d=np.zeros((3, 15, 3)))
    with pytest.raises(InputError, match="'states'"):
        load_run(tmp_path)
    np.savez(tmp_path / "track.npz", frames=np.arange(3), states=np.zeros((3, 25)))
    with pytest.raises(InputError, match="'joints3d'"):
        load_run(tmp_path)
    np.savez(tmp_path / "track.npz", frames=np.arange(3), states=np.zeros((3, 25)), joints3d=np.zeros((3, 15, 3)))
    (tmp_path / "run.toml").write_text("[run\n")
    with pytest.raises(InputError, match="run.toml"):
        load_run(tmp_path)
    (tmp_path / "run.toml").unlink()
    (tmp_path / "metrics.json").write_text("{")
    with pytest.raises(InputError, match="metrics.json"):
        load_run(tmp_path)


# --------------------------------------------------------------------------- videos and stills


def test_write_overlays_writes_one_video_per_camera_and_a_mosaic(run_dirs):
    out, seq_dir = run_dirs
    paths = write_overlays(out, seq_dir, mosaic_width=None)
    assert set(paths) == {"C1", "C2", "C3", "C4", "mosaic"}
    assert paths["C2"] == out / "overlay" / "C2.mp4" and paths["mosaic"] == out / "overlay" / "mosaic.mp4"
    run, seq = load_run(out), open_sequence(seq_dir)
    geo = overlay_geometry(run.model, run.states, seq.rig, run.joints3d)
    for key, (w, h) in {"C1": (160, 120), "mosaic": (320, 240)}.items():
        track = mp4_video_track(paths[key])  # H.264, as browsers play it: avc1 with its avcC, moov first
        assert track == dict(codec="avc1", avcC=True, profile=track["profile"], size=(w, h), faststart=True)
        assert track["profile"] in (66, 77, 100)  # baseline, main or high
        cap = cv2.VideoCapture(str(paths[key]))
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == run.n_frames
        assert (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))) == (w, h)
        ok, first = cap.read()
        cap.release()
        assert ok
    raw = seq.read_frame("C4", 0)
    cap = cv2.VideoCapture(str(paths["C4"]))
    _, drawn = cap.read()
    cap.release()
    assert np.abs(drawn.astype(int) - raw).mean() > 1  # something was drawn
    pelvis = geo.joints2d[3, 0, 0]
    assert _near(drawn, pelvis, PALETTE.bgr("estimate"), tol=70, radius=2)  # survives H.264 compression
    # the mosaic's bottom-right tile is camera C4
    assert np.abs(first[120:, 160:].astype(int) - drawn).mean() < 12


def test_odd_image_sizes_become_even_videos(tmp_path):
    """yuv420p needs even sizes: a 161×121 camera gives a 162×122 video, its last column and row repeated."""
    out, seq_dir = make_run(tmp_path, n_frames=3, cameras=("C1",), size=(161, 121))
    path = write_overlays(out, seq_dir, mosaic=False)["C1"]
    assert mp4_video_track(path)["size"] == (162, 122)
    cap = cv2.VideoCapture(str(path))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    cap.release()
    assert ok and n == 3 and frame.shape == (122, 162, 3)
    assert np.abs(frame[:, 161].astype(int) - frame[:, 160]).mean() < 8  # the repeated column


def test_write_mosaic_holds_every_frame(run_dirs, tmp_path):
    out, seq_dir = run_dirs
    run, seq = load_run(out), open_sequence(seq_dir)
    frames = write_mosaic(tmp_path / "m.mp4", run, seq, width=240)
    assert frames == run.frames.tolist()
    assert mp4_video_track(tmp_path / "m.mp4")["codec"] == "avc1"
    cap = cv2.VideoCapture(str(tmp_path / "m.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == run.n_frames and cap.get(cv2.CAP_PROP_FPS) == FPS
    cap.release()


def test_overlays_stream_frame_by_frame(tmp_path):
    """Images are read lazily: frames deleted after the first was drawn end the stream there."""
    out, seq_dir = make_run(tmp_path, n_frames=5, cameras=("C1", "C2"))
    run, seq = load_run(out), open_sequence(seq_dir)
    gen = iter_overlays(run, seq)
    f0, images = next(gen)
    assert f0 == 0 and len(images) == 2 and images[0].shape == (120, 160, 3)
    for path in (seq_dir / "images" / "C2").glob("00000[2-4].png"):
        path.unlink()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rest = [f for f, _ in gen]
    assert rest == [1]
    assert any(issubclass(w.category, SequenceWarning) for w in caught)


def test_camera_names_become_safe_file_names(tmp_path):
    out, seq_dir = make_run(tmp_path, n_frames=2, cameras=("cam 1", "C2&<b>"))
    paths = write_overlays(out, seq_dir, mosaic=False)
    assert sorted(p.name for p in paths.values()) == ["C2__b_.mp4", "cam_1.mp4"]
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths.values())


def test_write_overlays_needs_its_sequence(tmp_path):
    out, seq_dir = make_run(tmp_path, n_frames=2)
    shutil.rmtree(seq_dir)  # run.toml names a folder that is gone
    with pytest.raises(InputError, match="sequence"):
        write_overlays(out)


def test_overlay_stills_are_evenly_spaced_jpegs(run_dirs):
    out, seq_dir = run_dirs
    run, seq = load_run(out), open_sequence(seq_dir)
    stills = overlay_stills(run, seq, n=3, width=240)
    assert [f for f, _ in stills] == [0, 2, 5]  # round(linspace(0, 5, 3))
    for _, jpeg in stills:
        assert jpeg[:2] == b"\xff\xd8"
        image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (180, 240, 3)
    assert [f for f, _ in overlay_stills(run, seq, n=50)] == list(range(6))
    assert overlay_stills(run, seq, n=0) == []
