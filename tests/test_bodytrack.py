"""PARSEC bodytrack data (markerless.io.bodytrack and its layout in import_humaneva).

``make_bodytrack`` writes a tiny folder in bodytrack's exact layout
(``TrackingModel::Initialize`` / ``GetObservation``): ``CALIB/Camera<k>.cal``
with all 25 numbers, grey ``CAM<k>/image0000.bmp ...``, ``FG<k>/`` maps,
``BodyShapeParameters.txt``, ``InitialPose.txt`` and ``PoseParameters.txt``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from markerless.cameras import default_rig
from markerless.errors import InputError
from markerless.io.bodytrack import N_ANGLES, bodytrack_joints, read_body_shape, read_pose
from markerless.io.calibration import load_calibration
from markerless.io.humaneva import find_camera_sources, format_cal, import_humaneva, parse_cal
from markerless.joints import JOINT_INDEX, JOINT_NAMES

W, H = 40, 30

# A body and pose with every angle in use. GOLDEN is what bodytrack's own BodyGeometry::ComputeGeometry
# gives for them (its DMatrix and ComputeGeometry transcribed from pkgs/apps/bodytrack/src/TrackingBenchmark
# into a C++ program, compiled with g++ 12 and run once; the joints are its cylinders' ends and the thorax
# origin). The transcription and this port agreed to 0.0003 mm on 200 random poses and bodies.
LENGTHS = [500, 100, 430, 420, 0, 100, 430, 420, 0, 180, 290, 260, 0, 180, 290, 260, 0, 250]
POSE = [0.1, -0.2, 0.7, 300, -150, 950, 0.3, -0.1, 0.2, 0.6, -0.2, 0.1, -0.3, 0.4, 0.2, -0.1, 1.2, 0.3, -0.5, 0.8,
        -0.15, 0.05, -1.1, 0.2, 0.4, 0.9, 0.1, -0.2, 0.3, 0.1, -0.4]
GOLDEN = {
    "pelvis": (300.000, -150.000, 950.000),
    "neck": (293.818, -220.145, 1445.017),
    "head": (234.761, -200.279, 1687.127),
    "l_shoulder": (195.261, -70.391, 1428.886),
    "l_elbow": (-39.655, 99.635, 1426.548),
    "l_wrist": (-216.885, 166.179, 1604.766),
    "r_shoulder": (386.542, -367.142, 1398.175),
    "r_elbow": (141.520, -215.222, 1429.554),
    "r_wrist": (-16.785, -123.838, 1244.652),
    "l_hip": (235.900, -73.898, 959.983),
    "l_knee": (159.525, 80.438, 565.969),
    "l_ankle": (247.303, 384.366, 289.703),
    "r_hip": (364.100, -226.102, 940.017),
    "r_knee": (488.220, -180.141, 530.893),
    "r_ankle": (745.806, -84.734, 213.172),
}


def test_joints_match_bodytracks_own_model():
    joints = bodytrack_joints(np.array(POSE), np.array(LENGTHS, float))
    assert joints.shape == (15, 3)
    np.testing.assert_allclose(joints, [GOLDEN[name] for name in JOINT_NAMES], atol=2e-3)


def test_segments_have_the_body_shapes_lengths():
    rng = np.random.default_rng(4)
    L = rng.uniform(80.0, 500.0, 18)
    poses = rng.uniform(-np.pi, np.pi, (50, N_ANGLES))
    poses[:, 3:6] = rng.normal(0.0, 1000.0, (50, 3))
    joints = bodytrack_joints(poses, L)  # (N, J, 3)

    def dist(a: str, b: str) -> np.ndarray:
        return np.linalg.norm(joints[:, JOINT_INDEX[a]] - joints[:, JOINT_INDEX[b]], axis=-1)

    for (a, b), length in {("pelvis", "neck"): L[0], ("l_hip", "l_knee"): L[2], ("l_knee", "l_ankle"): L[3],
                           ("r_hip", "r_knee"): L[6], ("r_knee", "r_ankle"): L[7], ("neck", "l_shoulder"): L[9],
                           ("l_shoulder", "l_elbow"): L[10], ("l_elbow", "l_wrist"): L[11],
                           ("neck", "r_shoulder"): L[13], ("r_shoulder", "r_elbow"): L[14],
                           ("r_elbow", "r_wrist"): L[15], ("neck", "head"): L[17], ("l_hip", "r_hip"): L[1] + L[5],
                           ("pelvis", "l_hip"): L[1]}.items():
        np.testing.assert_allclose(dist(a, b), length, rtol=1e-9, err_msg=f"{a}-{b}")
    np.testing.assert_array_equal(joints[:, JOINT_INDEX["pelvis"]], poses[:, 3:6])
    np.testing.assert_allclose(bodytrack_joints(poses[7], L), joints[7])  # one pose (31,) -> (J, 3)


def test_zero_pose_stands_along_z_with_left_at_plus_y():
    """All angles 0: legs straight down, neck and head straight up, left hip and shoulder at +y."""
    L = np.array(LENGTHS, float)
    j = bodytrack_joints(np.r_[0, 0, 0, 10, 20, 1000, np.zeros(25)], L)
    J = JOINT_INDEX
    np.testing.assert_allclose(j[J["l_hip"]], [10, 20 + L[1], 1000])
    np.testing.assert_allclose(j[J["l_ankle"]], [10, 20 + L[1], 1000 - L[2] - L[3]], atol=1e-9)
    np.testing.assert_allclose(j[J["head"]], [10, 20, 1000 + L[0] + L[17]], atol=1e-9)
    np.testing.assert_allclose(j[J["l_shoulder"]], [10, 20 + L[9], 1000 + L[0]], atol=1e-9)
    np.testing.assert_allclose(j[J["r_shoulder"]], [10, 20 - L[13], 1000 + L[0]], atol=1e-9)


# --------------------------------------------------------------------------- the folder layout


def _grey(k: int, f: int) -> np.ndarray:
    yy, xx = np.mgrid[:H, :W]
    return ((xx * 5 + yy * 3 + 40 * k + 17 * f) % 256).astype(np.uint8)


def _fg(f: int) -> np.ndarray:
    m = np.zeros((H, W), np.uint8)
    m[5:15 + f, 12:22] = 7  # a small non-zero value is still the person (BinaryImage::ConvertToBinary)
    m[5, 12] = 255
    return m


def make_bodytrack(root: Path, n_frames: int = 4, cameras: int = 4, masks: bool = True) -> Path:
    (root / "CALIB").mkdir(parents=True)
    for k, cam in enumerate(default_rig(cameras, size=(W, H)), start=1):
        (root / "CALIB" / f"Camera{k}.cal").write_text(format_cal(cam, rodrigues=True))
        for kind, image in (("CAM", _grey), ("FG", None)):
            if kind == "FG" and not masks:
                continue
            folder = root / f"{kind}{k}"
            folder.mkdir()
            for f in range(n_frames):
                cv2.imwrite(str(folder / f"image{f:04d}.bmp"), _grey(k, f) if image else _fg(f))
    limbs = np.tile([60.0, 50.0, 1.0, 0.9], (10, 1))
    (root / "BodyShapeParameters.txt").write_text(
        "\n".join(" ".join(f"{v:g}" for v in row) for row in limbs) + "\n" + " ".join(map(str, LENGTHS)) + "\n")
    (root / "InitialPose.txt").write_text(" ".join(map(str, POSE)) + "\n")
    (root / "PoseParameters.txt").write_text(" ".join(["0.1"] * 31) + "\n" + " ".join(["-3"] * 31) + "\n"
                                             + " ".join(["3"] * 31) + "\n")
    return root


def test_import_a_bodytrack_folder(tmp_path):
    src = make_bodytrack(tmp_path / "sequenceB_4")
    seq = import_humaneva(src, tmp_path / "seq", fps=30.0)
    assert seq.camera_names == ("C1", "C2", "C3", "C4") and seq.n_frames == 4 and seq.fps == 30.0
    rig = load_calibration(tmp_path / "seq" / "calibration.toml")
    for k, cam in enumerate(rig, start=1):
        expected = parse_cal((src / "CALIB" / f"Camera{k}.cal").read_text(), cam.name, (W, H))
        assert cam.size == (W, H) and np.array_equal(cam.K, expected.K) and np.array_equal(cam.tvec, expected.tvec)
    for f in (0, 3):
        image = seq.read_frame("C2", f)  # grey BMP -> colour PNG, losslessly
        assert image.shape == (H, W, 3) and np.array_equal(image[..., 0], _grey(2, f))
        mask = seq.read_mask("C3", f)
        np.testing.assert_array_equal(mask, _fg(f) > 0)
    frame, joints = seq.read_init_joints()
    assert frame == 0
    np.testing.assert_allclose(joints, bodytrack_joints(np.array(POSE), np.array(LENGTHS, float)), atol=1e-6)
    assert not (tmp_path / "seq" / "groundtruth.csv").exists()  # bodytrack has none


def test_bodytrack_cameras_masks_and_the_init_pose_are_optional(tmp_path):
    src = make_bodytrack(tmp_path / "b", n_frames=2, cameras=3, masks=False)
    (src / "InitialPose.txt").unlink()
    seq = import_humaneva(src, tmp_path / "seq", cameras=["C3", "C1"])
    assert seq.camera_names == ("C3", "C1") and not (tmp_path / "seq" / "masks").exists()
    assert not (tmp_path / "seq" / "init_joints.csv").exists()
    sources = find_camera_sources(src)
    assert [s.frames.name for s in sources] == ["CAM1", "CAM2", "CAM3"] and all(s.masks is None for s in sources)


@pytest.mark.parametrize("damage, words, camera, frame", [
    (lambda src: (src / "CAM2" / "image0002.bmp").unlink(), "image0002.bmp) is missing", "C2", 2),
    (lambda src: (src / "FG3" / "image0001.bmp").rename(src / "FG3" / "frame1.bmp"), "not named like bodytrack",
     "C3", None),
    (lambda src: __import__("shutil").rmtree(src / "FG4"), "no FG4/ foreground folder", "C4", None),
    (lambda src: __import__("shutil").rmtree(src / "CAM1"), "no CAM1/ image folder for Camera1.cal", "C1", None),
])
def test_bodytrack_layout_errors_name_the_camera(tmp_path, damage, words, camera, frame):
    src = make_bodytrack(tmp_path / "b")
    damage(src)
    with pytest.raises(InputError) as info:
        import_humaneva(src, tmp_path / "seq")
    assert words in str(info.value) and info.value.camera == camera and info.value.frame == frame
    assert not (tmp_path / "seq").exists()


def test_bad_pose_and_shape_files(tmp_path):
    src = make_bodytrack(tmp_path / "b", n_frames=1)
    (src / "InitialPose.txt").write_text("0.1 0.2 nan\n")
    with pytest.raises(InputError, match="needs 31 numbers, found 3") as info:
        import_humaneva(src, tmp_path / "seq")
    assert info.value.path == src / "InitialPose.txt"
    (src / "InitialPose.txt").write_text(" ".join(["0"] * 30 + ["x1"]))
    with pytest.raises(InputError, match="number 31 of the pose .* 'x1'"):
        read_pose(src / "InitialPose.txt")
    (src / "InitialPose.txt").write_text(" ".join(map(str, POSE)))
    (src / "BodyShapeParameters.txt").write_text(" ".join(["1"] * 40 + ["1e308"] * 18))
    with pytest.raises(InputError, match="beyond floating point"):
        import_humaneva(src, tmp_path / "seq")
    assert not (tmp_path / "seq").exists()
    (src / "BodyShapeParameters.txt").write_text(" ".join(["1"] * 57 + ["-5"]))
    with pytest.raises(InputError, match="length 17 is negative"):
        read_body_shape(src / "BodyShapeParameters.txt")
    (src / "CALIB" / "Camera1.cal").rename(src / "CALIB" / "cam1.txt")
    for k in (2, 3, 4):
        (src / "CALIB" / f"Camera{k}.cal").unlink()
    with pytest.raises(InputError, match=r"no Camera<k>\.cal files"):
        find_camera_sources(src)
