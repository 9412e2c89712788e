"""End-to-end tracking: outputs, reproducibility, interrupted runs and resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from markerless.body import load_preset
from markerless.cameras import default_rig
from markerless.cli import app
from markerless.confidence import smooth_spread
from markerless.errors import InputError
from markerless.evaluate import evaluate_run
from markerless.io.joints_csv import read_csv_table, read_joints_csv
from markerless.io.run import subject_from_arrays
from markerless.joints import JOINT_NAMES
from markerless.likelihood import gpu_available
from markerless.mocap import motion_joints
from markerless.synth.gait import gait_motion
from markerless.synth.sequence import SynthSettings, synthesize
from markerless.track import TrackConfig, subject_arrays, track_sequence

SMALL = dict(coarse=40, fine=40, checkpoint_every=3)
FRAMES = 12


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("seq") / "walk"
    joints = motion_joints(gait_motion(n_frames=FRAMES, fps=60.0))
    synthesize(joints, 60.0, out, default_rig(2), SynthSettings(masks="exact", seed=3), name="walk",
               rng=np.random.default_rng(3))
    return out


def _files(out: Path) -> dict[str, bytes]:
    return {name: (out / name).read_bytes() for name in ("joints3d.csv", "angles.csv")}


def _arrays(out: Path) -> dict[str, np.ndarray]:
    with np.load(out / "track.npz", allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files if k != "seconds"}  # wall times differ run to run


def test_track_writes_contract_outputs_and_tracks(seq, tmp_path):
    out = tmp_path / "out"
    result = track_sequence(seq, out, TrackConfig(**SMALL))
    for name in ("joints3d.csv", "angles.csv", "track.npz", "run.toml", "motion.bvh"):
        assert (out / name).is_file(), name
    assert not (out / "checkpoint").exists()
    frames, joints = read_joints_csv(out / "joints3d.csv")
    assert frames.tolist() == list(range(FRAMES))
    np.testing.assert_array_equal(joints, result.joints3d)
    track = _arrays(out)
    assert track["states"].shape == (FRAMES, 25) and track["joints3d"].shape == (FRAMES, 15, 3)
    assert track["log_likelihood"].shape == (FRAMES,) and len(track["dof_names"]) == 25
    assert "diag_coarse_estimate" in track
    np.testing.assert_array_equal(track["joint_spread_mm"], smooth_spread(track["joint_spread_frame_mm"]))  # eq. (5)
    spread_frames, spread = read_csv_table(out / "joint_spread.csv", JOINT_NAMES)
    assert spread_frames.tolist() == list(range(FRAMES))
    np.testing.assert_allclose(spread, track["joint_spread_mm"], atol=5e-4)  # the file holds the run's eq. (5)
    metrics = evaluate_run(out, seq)
    assert metrics.frames == FRAMES and metrics.mpjpe_mm < 100.0, metrics.mpjpe_mm
    assert (out / "metrics.json").is_file()


def test_same_seed_same_output_bit_for_bit(seq, tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    track_sequence(seq, a, TrackConfig(**SMALL, stop=5))
    track_sequence(seq, b, TrackConfig(**SMALL, stop=5))
    track_sequence(seq, c, TrackConfig(**SMALL, stop=5, seed=1))
    assert _files(a) == _files(b) and _files(a) != _files(c)
    for k, v in _arrays(a).items():
        np.testing.assert_array_equal(v, _arrays(b)[k], err_msg=k)


def test_the_start_frame_reports_the_pose_init_joints_csv_gives(seq, tmp_path):
    """There the body fitted to the file's joints is the estimate, init_residuals_mm off them; the filter
    goes on from its own particles, so the later frames are those of a run that reports its own estimate."""
    given, own = tmp_path / "given", tmp_path / "own"
    track_sequence(seq, given, TrackConfig(**SMALL, stop=6))
    track_sequence(seq, own, TrackConfig(**SMALL, stop=6, start_as_given=False))
    a, b = _arrays(given), _arrays(own)
    np.testing.assert_array_equal(a["states"][0], a["initial_state"])
    assert not np.array_equal(b["states"][0], b["initial_state"])
    np.testing.assert_array_equal(a["states"][1:], b["states"][1:])
    _, truth = read_joints_csv(seq / "init_joints.csv")
    np.testing.assert_allclose(np.linalg.norm(a["joints3d"][0] - truth[0], axis=-1), a["init_residuals_mm"],
                               atol=1e-6)


def test_config_round_trip_repeats_the_run(seq, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    track_sequence(seq, a, TrackConfig(**SMALL, stop=4, filter="condensation", particles=50, views=("C2",)))
    config, named = TrackConfig.from_toml(a / "run.toml")
    assert named == seq.resolve() and config.views == ("C2",)
    result = CliRunner().invoke(app, ["track", str(seq), "--out", str(b), "--config", str(a / "run.toml")])
    assert result.exit_code == 0, result.output
    assert _files(a) == _files(b)


def test_an_older_run_toml_replays_with_the_behaviour_it_ran_with(tmp_path):
    # run.toml files from before feedback, fine rounds and exploration existed lack those keys
    current = tmp_path / "run.toml"
    current.write_text(TrackConfig().to_toml(Path("SEQ")), encoding="utf-8")
    assert TrackConfig.from_toml(current)[0] == TrackConfig()  # today's files: every key is there
    older = tmp_path / "older.toml"
    later = ("feedback", "fine_rounds", "explore", "explore_first", "edge_ksize", "limb_search", "search_limbs",
             "search_margin", "search_min_views")
    older.write_text("".join(line + "\n" for line in current.read_text().splitlines()
                             if line.split(" = ")[0] not in later), encoding="utf-8")
    config, _ = TrackConfig.from_toml(older)
    assert (config.feedback, config.fine_rounds, config.explore, config.explore_first) == (False, 1, 0.0, False)
    assert config.observe_params.edge_ksize == 5 and TrackConfig().observe_params.edge_ksize == 13
    assert config.limb_search == 0.0 and TrackConfig().limb_search == 0.4


def test_limb_search_runs_only_with_enough_views(seq, tmp_path):
    """The 2-view walk: the limb search is off below search_min_views, and on (a different run) at or above it."""
    config = TrackConfig(**SMALL, stop=3)
    assert config.search_min_views == 3 and config.limb_search > 0
    runs = {}
    for name, cfg in (("default", config), ("off", replace(config, limb_search=0.0)),
                      ("two", replace(config, search_min_views=2))):
        track_sequence(seq, tmp_path / name, cfg)
        runs[name] = _arrays(tmp_path / name)
    assert np.array_equal(runs["default"]["states"], runs["off"]["states"])  # 2 views < 3: no search
    assert not np.any(runs["default"]["diag_limb_search_gain"])
    assert not np.array_equal(runs["two"]["states"], runs["off"]["states"])  # 2 views >= 2: the search runs


@pytest.mark.parametrize("ksize", [0, 4, -3])
def test_edge_ksize_must_be_odd_and_positive(ksize):
    with pytest.raises(InputError, match="odd positive") as info:
        TrackConfig(edge_ksize=ksize)
    assert info.value.field == "edge_ksize"


def test_an_older_run_without_the_feet_rebuilds_its_subject():
    # track.npz files from before the default model had feet store the sizes of 10 parts
    model = load_preset("default")
    subject = model.with_sizes(lengths=np.array([p.length for p in model.parts]) * 1.1, radius_scale=0.9)
    stored = {k: v[:10] for k, v in subject_arrays(subject, "default").items()}  # the feet are parts 10, 11
    rebuilt = subject_from_arrays(stored)
    np.testing.assert_allclose(rebuilt.segments[:10], subject.segments[:10])
    np.testing.assert_allclose(rebuilt.offsets[:10], subject.offsets[:10])
    np.testing.assert_allclose(rebuilt.radii, model.radii * 0.9)  # the feet take the body's radius scale
    np.testing.assert_allclose(rebuilt.segments[10:], model.segments[10:])  # and the preset's length
    with pytest.raises(InputError, match="subject_lengths"):
        subject_from_arrays({k: v[:7] for k, v in stored.items()})


def test_killed_run_keeps_partial_output_and_resumes_identically(seq, tmp_path):
    full, cut = tmp_path / "full", tmp_path / "cut"
    args = ["track", str(seq), "--coarse", "40", "--fine", "40", "--checkpoint-every", "3"]
    cli = [sys.executable, "-c", "from markerless.cli import app; app()"]
    subprocess.run(cli + args + ["--out", str(full)], check=True, capture_output=True, timeout=300)
    proc = subprocess.Popen(cli + args + ["--out", str(cut)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # kill once a checkpoint and a few more frames exist
            rows = (cut / "joints3d.csv").read_text().count("\n") - 1 if (cut / "joints3d.csv").exists() else 0
            if (cut / "checkpoint" / "state.npz").exists() and rows >= 5:
                break
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    frames, _ = read_joints_csv(cut / "joints3d.csv")  # a valid partial file
    assert 0 < len(frames) < FRAMES, len(frames)
    assert frames.tolist() == list(range(len(frames)))
    done = subprocess.run(cli + args + ["--out", str(cut), "--resume"], capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert _files(full) == _files(cut)
    for k, v in _arrays(full).items():
        np.testing.assert_array_equal(v, _arrays(cut)[k], err_msg=k)


def test_resume_ignores_a_half_written_checkpoint_chunk(seq, tmp_path):
    """A crash while a chunk is written leaves a temporary file; the resume must not read it."""
    full, cut = tmp_path / "full", tmp_path / "cut"
    config = TrackConfig(coarse=40, fine=40, checkpoint_every=3)
    track_sequence(seq, full, config)

    def crash(f, *_):
        if f == 7:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        track_sequence(seq, cut, config, collectors=[crash])
    folder = cut / "checkpoint"
    assert (folder / "state.npz").is_file()
    for stray in ("frames_000000009.npz.tmp", "frames_000000009.npz.tmp.npz"):  # this and the old naming
        (folder / stray).write_bytes(b"half a file")
    track_sequence(seq, cut, config, resume=True)
    assert _files(full) == _files(cut)
    for k, v in _arrays(full).items():
        np.testing.assert_array_equal(v, _arrays(cut)[k], err_msg=k)


def _crop_camera(seq: Path, out: Path, camera: str, columns: int) -> Path:
    """A copy of ``seq`` whose ``camera`` lost its last ``columns`` columns (as a 1088-wide sensor cut to 1080)."""
    import shutil

    import cv2

    from markerless.io.calibration import load_calibration, save_calibration

    shutil.copytree(seq, out)
    rig = load_calibration(out / "calibration.toml")
    cams = [replace(c, size=(c.size[0] - columns, c.size[1])) if c.name == camera else c for c in rig]
    save_calibration(type(rig)(tuple(cams)), out / "calibration.toml")
    for path in [*(out / "images" / camera).iterdir(), *(out / "masks" / camera).iterdir(),
                 *(out / "background").glob(f"{camera}.*")]:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        assert not (path.parent.name == camera and path.parent.parent.name == "masks" and image[:, -columns:].any())
        path.unlink()
        cv2.imwrite(str(path.with_suffix(".png")), image[:, :-columns])  # lossless: the pixels as they were
    return out


def test_cameras_of_different_sizes_track_each_at_its_own_size(seq, tmp_path):
    """C2 cut 8 columns narrower (where the person never is): the run is the same run, bit for bit."""
    from markerless.io.sequence import open_sequence

    cropped = _crop_camera(seq, tmp_path / "cropped", "C2", 8)
    assert [open_sequence(cropped).image_size(c) for c in ("C1", "C2")] == [(640, 480), (632, 480)]
    config = TrackConfig(**SMALL, stop=4)
    track_sequence(seq, tmp_path / "a", config)
    track_sequence(cropped, tmp_path / "b", config)
    a, b = _arrays(tmp_path / "a"), _arrays(tmp_path / "b")
    for k, v in a.items():
        np.testing.assert_array_equal(v, b[k], err_msg=k)
    ma, mb = evaluate_run(tmp_path / "a", seq), evaluate_run(tmp_path / "b", cropped)
    assert (ma.precision, ma.recall, ma.mpjpe_mm) == (mb.precision, mb.recall, mb.mpjpe_mm)


def test_a_second_person_far_from_the_body_does_not_pull_the_track(seq, tmp_path):
    """A blob far from the person in C1's masks: kept out by near_model, the run is the run without it."""
    import shutil

    import cv2

    crowded = tmp_path / "crowded"
    shutil.copytree(seq, crowded)
    for path in (crowded / "masks" / "C1").iterdir():
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        assert not mask[10:130, 10:60].any()
        mask[10:130, 10:60] = 255  # someone standing in the corner of the room
        cv2.imwrite(str(path), mask)
    config = TrackConfig(**SMALL, stop=4)
    for name, folder, cfg in (("plain", seq, config), ("crowded", crowded, config),
                              ("unfiltered", crowded, replace(config, near_model=0.0))):
        track_sequence(folder, tmp_path / name, cfg)
    plain, crowded_run, unfiltered = (_arrays(tmp_path / n) for n in ("plain", "crowded", "unfiltered"))
    for k, v in plain.items():
        np.testing.assert_array_equal(v, crowded_run[k], err_msg=k)
    assert not np.array_equal(plain["states"], unfiltered["states"])  # without the filter the blob is scored


@pytest.fixture(scope="module")
def no_plates(tmp_path_factory) -> tuple[Path, Path]:
    """A walk rendered twice, the same images: without plates or masks, and with plates and exact masks."""
    root = tmp_path_factory.mktemp("plates")
    joints = motion_joints(gait_motion(n_frames=30, fps=60.0))
    for name, plates, masks in (("without", False, "none"), ("with", True, "exact")):
        synthesize(joints, 60.0, root / name, default_rig(2), SynthSettings(masks=masks, plates=plates, seed=4),
                   name="walk", rng=np.random.default_rng(4))
    return root / "without", root / "with"


def test_without_plates_the_plates_are_learnt_from_the_video(no_plates, tmp_path):
    """The learnt plates, refined by the light track, find the person far better than the plain median.

    In 30 frames the walker covers much of his own path, so the plain median keeps him
    (mask IoU about 0.6 against the exact masks); leaving out the tracked model's region
    gives about 0.85 (0.94 with the true plates).
    """
    import cv2

    from markerless.io.sequence import open_sequence
    from markerless.observe import PlateForeground, learn_plate, mask_iou, sample_frames
    from markerless.scene import read_plates

    without, with_plates = no_plates
    assert not (without / "background").exists()
    assert cv2.imread(str(without / "images" / "C1" / "000007.jpg")).tobytes() == \
        cv2.imread(str(with_plates / "images" / "C1" / "000007.jpg")).tobytes()  # the same frames
    out = tmp_path / "out"
    config = TrackConfig(**SMALL)
    result = track_sequence(without, out, config)
    assert result.empty_views.sum() == 0
    plates = read_plates(out)
    assert sorted(plates) == ["C1", "C2"]
    assert 'source = "median"' in (out / "learnt_plates" / "plates.toml").read_text()
    seq = open_sequence(with_plates)
    frames = sample_frames(seq.n_frames, 25)
    for cam, plate in plates.items():
        plain = learn_plate(np.stack([seq.read_frame(cam, int(f)) for f in frames]), frames).plate
        iou = {}
        for name, p in (("learnt", plate), ("plain", plain)):
            fg = PlateForeground(p)
            iou[name] = np.mean([mask_iou(fg.apply(seq.read_frame(cam, f)), seq.read_mask(cam, f))
                                 for f in range(seq.n_frames)])
        assert iou["learnt"] > 0.75 and iou["learnt"] > iou["plain"] + 0.1, (cam, iou)
    learnt, exact = evaluate_run(out, without), evaluate_run(out, with_plates)  # the run's plates; exact masks
    assert abs(learnt.precision - exact.precision) < 0.1 and abs(learnt.recall - exact.recall) < 0.1

    def crash(f, *_):
        if f == 5:
            raise KeyboardInterrupt

    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        track_sequence(without, cut, config, collectors=[crash])
    track_sequence(without, cut, config, resume=True)  # reads the plates back from the run folder
    for k, v in _arrays(out).items():
        np.testing.assert_array_equal(v, _arrays(cut)[k], err_msg=k)
    track_sequence(without, tmp_path / "mog", replace(config, background="mog", stop=2))
    assert not (tmp_path / "mog" / "learnt_plates").exists()


def test_bad_views_named(seq, tmp_path):
    result = CliRunner().invoke(app, ["track", str(seq), "--out", str(tmp_path / "o"), "--views", "C9"])
    assert result.exit_code == 2
    assert "C9" in result.output


def test_tracks_a_real_cmu_walk(tmp_path, cmu_clip):
    """Issue 4's acceptance run, short: CMU 131_01, 4 views, hierarchical filter 300 + 500."""
    from markerless.mocap import load_motion_joints
    from markerless.synth.sequence import centre_motion

    joints, fps = load_motion_joints(cmu_clip("131_01"), fps=60.0)
    joints, _ = centre_motion(joints[:30])
    seq = tmp_path / "131_01"
    synthesize(joints, fps, seq, default_rig(4), SynthSettings(seed=5), name="131_01", rng=np.random.default_rng(5))
    out = tmp_path / "out"
    track_sequence(seq, out, TrackConfig())
    metrics = evaluate_run(out, seq)
    assert metrics.mpjpe_mm < 90.0, metrics.per_joint_mm


def test_person_out_of_view_is_marked_not_fatal(seq, tmp_path):
    """An empty mask (the person left a view) keeps the filter going and flags the frame."""
    import shutil

    import cv2

    broken = tmp_path / "broken"
    shutil.copytree(seq, broken)
    mask = broken / "masks" / "C1" / "000004.png"
    cv2.imwrite(str(mask), np.zeros_like(cv2.imread(str(mask), cv2.IMREAD_GRAYSCALE)))
    result = track_sequence(broken, tmp_path / "out", TrackConfig(**SMALL, stop=7))
    assert result.empty_views.tolist() == [0, 0, 0, 0, 1, 0, 0]
    assert np.isfinite(result.states).all() and len(result.frames) == 7


def test_learn_delta_command_and_track_with_it(seq, tmp_path):
    from markerless.io.bvh import write_bvh
    from markerless.dynamics import load_delta
    from markerless.body import load_preset

    bvh = tmp_path / "walk.bvh"
    write_bvh(bvh, gait_motion(n_frames=60, fps=60.0))
    delta_file = tmp_path / "delta.toml"
    runner = CliRunner()
    result = runner.invoke(app, ["learn-delta", str(bvh), "--out", str(delta_file)])
    assert result.exit_code == 0, result.output
    delta = load_delta(load_preset(), delta_file)
    assert delta.shape == (25,) and np.all(delta > 0)
    out = tmp_path / "out"
    result = runner.invoke(app, ["track", str(seq), "--out", str(out), "--coarse", "20", "--fine", "20",
                                 "--stop", "3", "--delta", str(delta_file)])
    assert result.exit_code == 0, result.output
    config, _ = TrackConfig.from_toml(out / "run.toml")
    assert config.delta_file == str(delta_file.resolve())
    with np.load(out / "track.npz", allow_pickle=False) as npz:
        np.testing.assert_allclose(npz["delta"], delta * config.delta_scale)


@pytest.mark.skipif(gpu_available(), reason="a GPU is present: --device cuda would use it")
def test_track_device_cuda_without_a_gpu_warns_and_tracks_on_the_cpu(seq, tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["track", str(seq), "--out", str(out), "--coarse", "20", "--fine", "20",
                                      "--stop", "2", "--device", "cuda"])
    assert result.exit_code == 0, result.output
    assert "no CUDA GPU" in result.output
    assert TrackConfig.from_toml(out / "run.toml")[0].device == "cuda"  # what was asked for
    with np.load(out / "track.npz", allow_pickle=False) as npz:
        assert str(npz["likelihood_backend"]) == "numba"  # where it ran
    assert len(read_joints_csv(out / "joints3d.csv")[0]) == 2


def test_explore_limbs_must_name_parts_of_the_model(seq, tmp_path):
    with pytest.raises(InputError, match="unknown parts") as err:
        track_sequence(seq, tmp_path / "out", TrackConfig(**SMALL, explore_limbs=("l_arm",)))
    assert err.value.field == "explore_limbs"
    with pytest.raises(InputError) as err:
        TrackConfig(explore_limb_share=1.5)
    assert err.value.field == "explore_limb_share"
