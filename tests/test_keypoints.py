"""2D keypoints: the OpenPose JSON format, sequence folders, robust triangulation.

The triangulation tests project KNOWN joints (a fixed pose of the body model, and
frames of a CMU clip when one is present) into calibrated rigs, corrupt the
detections as a detector would — Gaussian noise of 5 px per axis, 10 % of them
missing, 5 % of the left/right pairs swapped in a view — and measure the 3D error
of what comes back. The target of issue 23 is a mean joint error of at most 30 mm.

Why 1920×1080. Noise of 5 px limits any triangulation from below: on
``default_rig(4)`` at its 640×480 (f ≈ 417 px, 3.5 m away: 5 px ≈ 43 mm across each
ray) even least squares with the true correspondences and no outliers is off by
more than 30 mm on average (test_noise_floor_depends_on_resolution), while at
1920×1080 (f ≈ 1251 px, as the real rigs' HD cameras) it is about 13 mm. The
accuracy tests therefore use the same rig at 1920×1080.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from markerless.body.fit import fit_subject
from markerless.body.kinematics import joint_positions
from markerless.body.model import load_preset
from markerless.cameras import Camera, Rig, default_rig
from markerless.errors import InputError
from markerless.io.keypoints import (
    BODY_25, COCO_17, COCO_18, HALPE_26, LAYOUTS, frame_number, joints_to_layout,
    keypoint_files, layout_to_joints, read_openpose_json, write_openpose_json,
)
from markerless.io.sequence import SequenceWriter, open_sequence
from markerless.joints import JOINT_INDEX as JI, JOINT_NAMES
from markerless.synth.keypoints import detect
from markerless.triangulate import (
    LR_PAIRS, MIRROR, dlt, fix_swaps, refine, reprojection_error, select_people, triangulate,
    triangulate_points, triangulate_sequence_frame, undistort_points,
)

HD = (1920, 1080)
NOISE_PX = 5.0  # detect()'s defaults: 5 px, 10 % dropouts, 5 % swaps


# --------------------------------------------------------------------------- helpers


def _pose() -> np.ndarray:
    """A fixed pose (J, 3) of the default body model: walking, one arm forward."""
    model = load_preset()
    x = model.rest_state()
    for name, v in [("root_tx", 150.0), ("root_ty", -100.0), ("root_tz", 930.0), ("root_yaw", 0.6),
                    ("l_hip_flex", 0.45), ("r_hip_flex", -0.3), ("l_knee_flex", 0.35),
                    ("r_knee_flex", 0.6), ("l_shoulder_flex", -0.5), ("r_shoulder_flex", 0.6),
                    ("l_elbow_flex", 0.4), ("r_elbow_flex", 1.1), ("l_shoulder_abd", 0.25)]:
        x[model.dof_index(name)] = v
    return joint_positions(model, x[None])[0]


def _cmu_frames(clip: Path, n: int = 50) -> np.ndarray:
    """n frames (n, J, 3) of a CMU clip (the ``cmu_clip`` fixture's), centred in the capture volume."""
    from markerless.mocap import load_motion_joints
    from markerless.synth.sequence import centre_motion

    joints = centre_motion(load_motion_joints(clip, fps=60.0)[0])[0]
    return joints[:: len(joints) // n][:n]


def _distorted(rig: Rig) -> Rig:
    """The rig with strong barrel distortion (a wide-angle lens), same poses."""
    dist = np.array([-0.28, 0.09, 0.0008, -0.0006, -0.012])
    return Rig(tuple(Camera(c.name, c.size, c.K, dist, c.rvec, c.tvec) for c in rig))


def _plain_dlt(rig: Rig, uv: np.ndarray, conf: np.ndarray) -> np.ndarray:
    """The baseline without the robust parts: confidence-weighted DLT over all views."""
    return dlt(undistort_points(uv, rig.K, rig.dist), conf, rig.R, rig.t)


def _errors(rig: Rig, poses: np.ndarray, seed: int, **kw) -> tuple[float, float, float]:
    """Mean joint error of the robust and of the plain DLT triangulation, and the share of
    joints the robust one returns, over the poses (F, J, 3)."""
    rng = np.random.default_rng(seed)
    robust, plain, found = [], [], []
    for X in poses:
        uv, conf = detect(rig, X, rng, **kw)
        result = triangulate(rig, uv, conf)
        e = np.linalg.norm(result.joints - X, axis=-1)
        robust.append(np.nanmean(e))
        found.append(np.isfinite(e).mean())
        plain.append(np.nanmean(np.linalg.norm(_plain_dlt(rig, uv, conf) - X, axis=-1)))
    return float(np.mean(robust)), float(np.mean(plain)), float(np.mean(found))


# --------------------------------------------------------------------------- the file format


@pytest.mark.parametrize("layout", list(LAYOUTS.values()), ids=list(LAYOUTS))
def test_openpose_json_round_trip(tmp_path, layout):
    rng = np.random.default_rng(1)
    points = rng.uniform(0.0, 1900.0, (3, layout.size, 2))  # three people
    conf = rng.uniform(0.05, 1.0, (3, layout.size))
    conf[rng.random(conf.shape) < 0.2] = 0.0
    points[conf == 0] = np.nan
    path = tmp_path / "cam01_000000000012_keypoints.json"
    write_openpose_json(path, points, conf)
    det = read_openpose_json(path)
    assert det.layout is layout and det.n_people == 3 and det.path == path
    np.testing.assert_array_equal(det.points, points)  # bit for bit, NaN where missing
    np.testing.assert_array_equal(det.confidence, conf)
    doc = json.loads(path.read_text())  # what OpenPose writes: missing as 0, 0, 0
    first = np.flatnonzero(conf[0] == 0)[0]
    assert doc["people"][0]["pose_keypoints_2d"][3 * first: 3 * first + 3] == [0.0, 0.0, 0.0]
    assert read_openpose_json(path, layout.name.lower()).layout is layout


def test_layouts_map_to_the_15_joints():
    uv = np.random.default_rng(2).uniform(0, 1000, (15, 2))
    conf = np.linspace(0.4, 1.0, 15)
    mid_hips = (uv[JI["l_hip"]] + uv[JI["r_hip"]]) / 2
    mid_shoulders = (uv[JI["l_shoulder"]] + uv[JI["r_shoulder"]]) / 2
    limbs = [JI[n] for n in JOINT_NAMES if n[:2] in ("l_", "r_")]
    for layout in LAYOUTS.values():
        points, c = joints_to_layout(layout, uv, conf)
        back, back_conf = layout_to_joints(layout, points, c)
        np.testing.assert_array_equal(back[limbs], uv[limbs], err_msg=layout.name)
        np.testing.assert_allclose(back[JI["pelvis"]], mid_hips)  # the hips' midpoint first
        assert back_conf[JI["pelvis"]] == min(conf[JI["l_hip"]], conf[JI["r_hip"]])
        neck = mid_shoulders if layout is COCO_17 else uv[JI["neck"]]
        np.testing.assert_allclose(back[JI["neck"]], neck, err_msg=layout.name)
        if layout is HALPE_26:  # only Halpe marks the top of the head
            np.testing.assert_array_equal(back[JI["head"]], uv[JI["head"]])
        else:
            assert np.isnan(back[JI["head"]]).all() and back_conf[JI["head"]] == 0
    # BODY_25 with a hip missing: its own MidHip stands in for the pelvis
    points, c = joints_to_layout(BODY_25, uv, conf)
    c[BODY_25.keypoints.index("LHip")] = 0.0
    back, back_conf = layout_to_joints(BODY_25, points, c)
    np.testing.assert_array_equal(back[JI["pelvis"]], uv[JI["pelvis"]])
    assert np.isnan(back[JI["l_hip"]]).all() and back_conf[JI["l_hip"]] == 0
    # keypoint orders as the detectors document them (a few spot checks)
    assert BODY_25.keypoints[:9] == ("Nose", "Neck", "RShoulder", "RElbow", "RWrist",
                                     "LShoulder", "LElbow", "LWrist", "MidHip")
    assert COCO_17.keypoints[5:7] == ("left_shoulder", "right_shoulder")
    assert HALPE_26.keypoints[17:20] == ("Head", "Neck", "Hip")
    assert COCO_18.keypoints[8] == "RHip"


def test_frame_numbers_from_file_names(tmp_path):
    assert frame_number("cam01_000000000012_keypoints.json") == 12
    assert frame_number("Static_cam_01.00012.json") == 12
    assert frame_number("000007.json") == 7
    with pytest.raises(InputError, match="no frame number"):
        frame_number(tmp_path / "keypoints.json")
    for f in (3, 0, 11):
        write_openpose_json(tmp_path / f"c1_{f:012d}_keypoints.json", np.zeros((0, 25, 2)),
                            np.zeros((0, 25)))
    (tmp_path / "notes.txt").write_text("not a keypoint file")
    files = keypoint_files(tmp_path)
    assert list(files) == [0, 3, 11]  # in frame order; frames 1, 2, 4.. are simply absent
    (tmp_path / "c1_3.json").write_text('{"people": []}')
    with pytest.raises(InputError, match="frame 3 has two files") as err:
        keypoint_files(tmp_path, "C1")
    assert "c1_000000000003_keypoints.json" in str(err.value) and "c1_3.json" in str(err.value)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="no keypoint files"):
        keypoint_files(empty)


def test_people_and_no_people(tmp_path):
    path = tmp_path / "f_0.json"
    path.write_text('{"version": 1.3, "people": []}')
    det = read_openpose_json(path)
    assert det.n_people == 0 and det.layout is None  # nothing tells the layout
    uv, conf = det.joints()
    assert uv.shape == (0, 15, 2) and conf.shape == (0, 15)
    assert read_openpose_json(path, "HALPE_26").points.shape == (0, 26, 2)
    two = np.random.default_rng(3).uniform(0, 500, (2, 17, 2))
    write_openpose_json(path, two, np.ones((2, 17)))
    uv, conf = read_openpose_json(path).joints()
    assert uv.shape == (2, 15, 2)
    np.testing.assert_array_equal(uv[1, JI["r_knee"]], two[1, COCO_17.keypoints.index("right_knee")])


@pytest.mark.parametrize("text, field, message", [
    ("{not json", None, "not valid JSON"),
    ('{"persons": []}', "people", "no \"people\" list"),
    ('{"people": {}}', "people", "expected a list"),
    ('{"people": [{"face_keypoints_2d": []}]}', "people[0].pose_keypoints_2d", "missing"),
    ('{"people": [{"pose_keypoints_2d": "1, 2, 3"}]}', "people[0].pose_keypoints_2d", "list"),
    ('{"people": [{"pose_keypoints_2d": [1, 2]}]}', "people[0].pose_keypoints_2d", "triples"),
    ('{"people": [{"pose_keypoints_2d": [1, 2, 3, 4, 5, 6]}]}', "people[0].pose_keypoints_2d",
     "fits no known layout"),
    ('{"people": [{"pose_keypoints_2d": [1, 2, true' + ", 0" * 72 + ']}]}',
     "people[0].pose_keypoints_2d", "item 2"),
    ('{"people": [{"pose_keypoints_2d": [1, 2, null' + ", 0" * 72 + ']}]}',
     "people[0].pose_keypoints_2d", "not a number"),
    ('{"people": [{"pose_keypoints_2d": [1, 2, -0.5' + ", 0" * 72 + ']}]}',
     "people[0].pose_keypoints_2d", "confidence"),
    ('{"people": [{"pose_keypoints_2d": [NaN, 2, 0.5' + ", 0" * 72 + ']}]}',
     "people[0].pose_keypoints_2d", "not finite"),
    ('{"people": [{"pose_keypoints_2d": [1' + "0" * 400 + ', 2, 0.5' + ", 0" * 72 + ']}]}',
     "people[0].pose_keypoints_2d", "too large"),
    ('{"people": [{"pose_keypoints_2d": [' + ", ".join(["0"] * 75) + ']}, '
     '{"pose_keypoints_2d": [' + ", ".join(["0"] * 51) + ']}]}',
     "people[1].pose_keypoints_2d", r"people\[0\] has 25"),
])
def test_malformed_file_names_file_and_field(tmp_path, text, field, message):
    path = tmp_path / "cam01_000000000004_keypoints.json"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as err:
        read_openpose_json(path)
    assert err.value.path == path and str(path) in str(err.value)
    assert err.value.field == field


def test_layout_argument_is_checked(tmp_path):
    path = tmp_path / "f_1.json"
    write_openpose_json(path, np.zeros((1, 17, 2)), np.ones((1, 17)))
    with pytest.raises(InputError, match="layout HALPE_26 has 26"):
        read_openpose_json(path, HALPE_26)
    with pytest.raises(InputError, match="unknown keypoint layout"):
        read_openpose_json(path, "BODY_135")


# --------------------------------------------------------------------------- sequence folders


def _keypoint_sequence(root: Path, rig: Rig, poses: np.ndarray, layout=BODY_25,
                       skip: tuple[str, int] | None = None) -> None:
    """A sequence folder with blank images and exact keypoint files of ``poses`` (F, J, 3)."""
    with SequenceWriter(root, rig, "kp") as out:
        for f, X in enumerate(poses):
            out.write_frame(f, [np.zeros((h, w, 3), np.uint8) for w, h in rig.sizes])
            uv = rig.project(X)
            for v, cam in enumerate(rig.names):
                if (cam, f) != skip:
                    points, conf = joints_to_layout(layout, uv[v], np.full(15, 0.9))
                    out.write_keypoints(cam, f, points[None], conf[None])


def test_sequence_indexes_keypoint_folders(tmp_path):
    rig = default_rig(2, size=(64, 48))
    _keypoint_sequence(tmp_path, rig, np.stack([_pose()] * 3), skip=("C2", 1))
    seq = open_sequence(tmp_path)
    assert seq.has_keypoints("C1") and list(seq.cameras["C2"].keypoints) == [0, 2]
    assert seq.read_keypoints("C2", 1) is None  # a frame without a file: no detections
    det = seq.read_keypoints("C1", 2)
    assert det.layout is BODY_25 and det.n_people == 1
    with pytest.raises(InputError, match="outside"):
        seq.read_keypoints("C1", 3)
    (tmp_path / "keypoints" / "cam01_json").mkdir()  # Pose2Sim's folder name
    with pytest.raises(InputError, match="cam01_json") as err:
        open_sequence(tmp_path)
    assert "C1" in str(err.value)
    (tmp_path / "keypoints" / "cam01_json").rmdir()
    for f in (tmp_path / "keypoints" / "C2").iterdir():
        f.unlink()
    with pytest.raises(InputError, match="no keypoint files") as err:
        open_sequence(tmp_path)
    assert err.value.camera == "C2"
    (tmp_path / "keypoints" / "C2").rmdir()
    seq = open_sequence(tmp_path)
    assert not seq.has_keypoints("C2")
    with pytest.raises(InputError, match="no keypoints/C2/"):
        seq.read_keypoints("C2", 0)


def test_triangulate_sequence_frame_then_fit(tmp_path):
    """Keypoint files of a fixed pose in, the joints and a fitted body out; BODY_25 has no
    head top, so the head comes back missing and the fit leaves it out."""
    rig = default_rig(4, size=(160, 120))
    X = _pose()
    _keypoint_sequence(tmp_path, rig, X[None])
    result = triangulate_sequence_frame(open_sequence(tmp_path), 0)
    present = np.arange(15) != JI["head"]
    assert np.isnan(result.joints[JI["head"]]).all() and result.confidence[JI["head"]] == 0
    expected = X.copy()
    expected[JI["pelvis"]] = (X[JI["l_hip"]] + X[JI["r_hip"]]) / 2  # the hips' midpoint
    err = np.linalg.norm(result.joints - expected, axis=-1)[present]
    assert err.max() < 1.0, err  # exact keypoints: exact joints
    np.testing.assert_allclose(result.confidence[present], 0.9)
    assert (result.n_views[present] == 4).all() and not result.swapped.any()
    fit = fit_subject(load_preset(), result.joints)
    assert np.isnan(fit.residuals[JI["head"]]) and fit.mean_residual < 25.0, fit.residuals
    with pytest.raises(InputError, match="two cameras"):
        triangulate_sequence_frame(open_sequence(tmp_path), 0, cameras=["C1"])


def test_the_first_pose_from_keypoints_sizes_the_body_over_the_frames_after_it(tmp_path):
    """Without init_joints.csv the run starts from the start frame's keypoints, and the
    subject's sizes come from that frame and the SIZING_FRAMES - 1 after it, where there are."""
    from markerless.config import TrackConfig
    from markerless.first_pose import SIZING_FRAMES, first_poses

    rig = default_rig(4, size=(160, 120))
    X = _pose() + np.arange(SIZING_FRAMES + 3)[:, None, None] * [10.0, 0.0, 0.0]  # walking along x
    _keypoint_sequence(tmp_path, rig, X, skip=("C2", 2))
    seq = open_sequence(tmp_path)
    [pose] = first_poses(seq, TrackConfig(), rig.names)
    assert pose.source == "keypoints" and pose.sizing.shape == (SIZING_FRAMES, 15, 3)
    assert np.array_equal(pose.sizing[0], pose.joints, equal_nan=True)
    np.testing.assert_allclose(pose.sizing[2, JI["l_knee"]], X[2, JI["l_knee"]], atol=1.0)  # three views left
    [late] = first_poses(seq, TrackConfig(start=8), rig.names)
    assert late.frame == 8 and late.sizing.shape == (len(X) - 8, 15, 3)  # to the end of the sequence


# --------------------------------------------------------------------------- numeric kernels


def test_dlt_undistort_and_refine_are_exact():
    X = _pose()
    for rig in (default_rig(4, size=HD), _distorted(default_rig(4, size=HD))):
        uv = rig.project(X)
        xn = undistort_points(uv, rig.K, rig.dist)
        Xc = rig.to_camera(X)
        np.testing.assert_allclose(xn, Xc[..., :2] / Xc[..., 2:], atol=1e-9)
        np.testing.assert_allclose(dlt(xn, np.ones((4, 15)), rig.R, rig.t), X, atol=1e-6)
        start = X + 30.0  # 52 mm off
        np.testing.assert_allclose(refine(rig, start, uv, np.ones((4, 15))), X, atol=1e-6)
        assert reprojection_error(rig, X, uv).max() < 1e-6
    one_view = np.zeros((4, 15))
    one_view[0] = 1.0
    assert np.isnan(dlt(xn, one_view, rig.R, rig.t)).all()  # one view: no point


def test_noise_floor_depends_on_resolution():
    """Why the accuracy tests use 1920×1080: with 5 px of noise, least squares from the true
    correspondences (no outliers, no dropouts) is off by more than 30 mm at 640×480."""
    X = _pose()
    floors = {}
    for size in ((640, 480), HD):
        rig = default_rig(4, size=size)
        rng = np.random.default_rng(4)
        e = [np.linalg.norm(refine(rig, X, rig.project(X) + rng.normal(0, NOISE_PX, (4, 15, 2)),
                                   np.ones((4, 15)), iterations=8) - X, axis=-1).mean()
             for _ in range(40)]
        floors[size] = np.mean(e)
    assert floors[(640, 480)] > 30.0 > 2 * floors[HD], floors


def test_reprojection_error_behind_a_camera():
    rig = default_rig(4)
    behind = rig.cameras[0].center - 500.0 * rig.R[0, 2]  # half a metre behind camera C1
    err = reprojection_error(rig, behind[None], rig.project(behind[None]))
    assert np.isinf(err[0, 0]) and np.isfinite(err[1:, 0]).all()


# --------------------------------------------------------------------------- robustness


def test_detect_is_seeded_and_corrupts_as_stated():
    rig = default_rig(4, size=HD)
    X = _pose()
    first = detect(rig, X, np.random.default_rng(1))
    again = detect(rig, X, np.random.default_rng(1))
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(2)
    uv, conf = map(np.stack, zip(*(detect(rig, X, rng) for _ in range(300))))  # (T, V, J, ...)
    truth = rig.project(X)
    assert abs((conf == 0).mean() - 0.10) < 0.01 and np.isnan(uv[conf == 0]).all()
    assert conf[conf > 0].min() >= 0.5
    own = np.linalg.norm(uv - truth, axis=-1)
    mirrored = np.linalg.norm(uv - truth[:, MIRROR], axis=-1)
    apart = np.linalg.norm(truth - truth[:, MIRROR], axis=-1) > 60.0  # (V, J): pairs told apart
    paired = apart & (MIRROR != np.arange(15))
    seen = (conf > 0) & paired
    assert abs((mirrored < own)[seen].mean() - 0.05) < 0.01  # swapped labels
    kept = seen & (own < mirrored) | (conf > 0) & (MIRROR == np.arange(15))
    assert abs((uv - truth)[kept].std() - NOISE_PX) < 0.1


@pytest.mark.parametrize("distorted", [False, True], ids=["pinhole", "distorted"])
def test_fixed_pose_within_30_mm(distorted):
    """The issue's target on a fixed synthetic pose (no data needed), 50 seeded trials."""
    rig = default_rig(4, size=HD)
    rig = _distorted(rig) if distorted else rig
    robust, plain, found = _errors(rig, np.stack([_pose()] * 50), seed=5)
    assert robust <= 30.0 and found > 0.95, (robust, found)
    assert plain > 30.0 and plain > 1.5 * robust, (robust, plain)  # the robust parts are needed


@pytest.mark.parametrize("distorted", [False, True], ids=["pinhole", "distorted"])
def test_real_motion_within_30_mm(distorted, cmu_clip):
    """The issue's target on 50 frames of a real CMU clip."""
    rig = default_rig(4, size=HD)
    rig = _distorted(rig) if distorted else rig
    robust, plain, found = _errors(rig, _cmu_frames(cmu_clip("131_01"), 50), seed=6)
    assert robust <= 30.0 and found > 0.95, (robust, found)
    assert plain > 30.0 and plain > 1.5 * robust, (robust, plain)


def test_noise_only_matches_least_squares():
    """Without dropouts or swaps, the robust steps cost nothing: every view is an inlier
    and the result is the least-squares point."""
    rig = default_rig(4, size=HD)
    rng = np.random.default_rng(7)
    X = _pose()
    for _ in range(10):
        uv, conf = detect(rig, X, rng, dropout=0.0, swap=0.0)
        result = triangulate(rig, uv, conf)
        assert result.inliers.all() and not result.swapped.any()
        np.testing.assert_allclose(result.joints, refine(rig, X, uv, conf, iterations=8),
                                   atol=1e-6)


def test_two_views():
    """Two views leave no redundancy: nothing can be told to be wrong, so nothing is
    changed (the result is the plain two-view one), and a joint one view misses is lost."""
    rig = default_rig(4, size=HD).subset(["C1", "C2"])
    robust, plain, found = _errors(rig, np.stack([_pose()] * 50), seed=8, swap=0.0)
    assert robust <= 30.0 and abs(robust - plain) < 1.0, (robust, plain)
    assert 0.7 < found < 0.9  # 10 % dropouts in either view: about 19 % of the joints lost


def test_whole_view_mirrored():
    """A detector that mirrors the whole person in one view (all six pairs)."""
    rig = default_rig(4, size=HD)
    rng = np.random.default_rng(9)
    X = _pose()
    for v in range(4):
        uv, conf = detect(rig, X, rng, dropout=0.0, swap=0.0)
        uv[v], conf[v] = uv[v][MIRROR], conf[v][MIRROR]
        fixed, fixed_conf, swapped = fix_swaps(rig, uv, conf)
        assert swapped[v, LR_PAIRS.ravel()].all() and not np.delete(swapped, v, axis=0).any()
        np.testing.assert_array_equal(fixed[v], uv[v][MIRROR])
        result = triangulate(rig, uv, conf)
        assert result.inliers.all()
        assert np.linalg.norm(result.joints - X, axis=-1).mean() < 15.0


def test_a_wrong_detection_is_an_outlier():
    rig = default_rig(4, size=HD)
    X = _pose()
    uv = rig.project(X)
    uv[2, JI["r_wrist"]] += (150.0, -80.0)  # a hand found on something else
    X_hat, inliers = triangulate_points(rig, uv, np.ones((4, 15)))
    assert not inliers[2, JI["r_wrist"]] and inliers.sum() == 4 * 15 - 1
    np.testing.assert_allclose(X_hat, X, atol=1e-6)


def test_distractor_person():
    """A second person in two of the four views, listed first there: the subject is kept."""
    rig = default_rig(4, size=HD)
    rng = np.random.default_rng(10)
    X = _pose()
    other = X + (900.0, -700.0, 0.0)  # someone standing 1.1 m away
    errors = []
    for _ in range(20):
        uv, conf = detect(rig, X, rng)
        uv2, conf2 = detect(rig, other, rng)
        people = [np.stack([uv2[v], uv[v]]) if v in (0, 2) else uv[v][None] for v in range(4)]
        people_conf = [np.stack([conf2[v], conf[v]]) if v in (0, 2) else conf[v][None]
                       for v in range(4)]
        result = triangulate(rig, people, people_conf)
        np.testing.assert_array_equal(result.person, [1, 0, 1, 0])
        errors.append(np.nanmean(np.linalg.norm(result.joints - X, axis=-1)))
    assert np.mean(errors) <= 30.0, errors
    # a view holding only the other person is left out, not believed
    only_other = [uv2[0][None], uv[1][None], uv[2][None], uv[3][None]]
    chosen_uv, _, person = select_people(rig, only_other, [conf2[0][None], conf[1][None],
                                                          conf[2][None], conf[3][None]])
    assert person[0] == -1 and np.isnan(chosen_uv[0]).all()


def test_real_hand_annotations_match_the_peer(real_static: Path):
    """The real recording's hand-placed 2D joints (frame 0, four views) triangulate to the
    peer's joints, which were made from them by DLT and least squares over all views. Its
    calibration disagrees between views by 20-50 px (its README), so the inlier threshold
    is raised to 3 % of the diagonal (66 px); at the default 2 % three joints lose a view."""
    root = real_static
    seq = open_sequence(root)
    annotations = json.loads((root / "annotations" / "frame0_joints_2d.json").read_text())
    names = list(annotations)
    uv = np.full((len(names), 15, 2), np.nan)
    for v, cam in enumerate(names):
        for joint, xy in annotations[cam].items():
            uv[v, JI[joint]] = xy
    conf = np.isfinite(uv[..., 0]).astype(float)
    _, peer = seq.read_init_joints()
    result = triangulate(seq.rig.subset(names), uv, conf, threshold=0.03)
    given = conf.any(axis=0)  # the annotations have no pelvis
    assert np.isnan(result.joints[~given]).all()
    np.testing.assert_allclose(result.joints[given], peer[given], atol=1.0)
    assert not result.swapped.any() and result.inliers[:, given].all()
