"""markerless.io.humaneva: the .cal camera format and the HumanEva-style folder importer."""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from markerless.cameras import Camera
from markerless.errors import InputError
from markerless.io.calibration import load_calibration
from markerless.io.humaneva import (
    CAL_FIELDS,
    find_camera_sources,
    format_cal,
    import_humaneva,
    nearest_rotation,
    parse_cal,
    read_cal,
)
from markerless.io.joints_csv import write_joints_csv

W, H = 32, 24

# A HumanEva-I-like camera as such a file prints it: 6 decimals, R orthonormal
# only to the printed precision, with skew and distortion.
CAL_TEXT = """\
  1.141255e+03  1.139602e+03
  3.151839e+02  2.476297e+02
  1.000000e-03
 -2.087830e-01  2.129210e-01 -1.470000e-04  5.380000e-04  0.000000e+00
  0.091706 -0.957611 -0.273078
 -0.081478  0.266098 -0.960496
  0.992447  0.110333 -0.053621
  -36.514378  1172.107178  5623.478516
"""


def bouguet_project(X: np.ndarray, fc, cc, alpha, kc, R, T) -> np.ndarray:
    """Bouguet's ``project_points2`` written out, for (P, 3) world points -> (P, 2) pixels."""
    Xc = X @ np.asarray(R).T + T
    x = Xc[:, :2] / Xc[:, 2:]
    r2 = (x**2).sum(1)
    radial = 1 + kc[0] * r2 + kc[1] * r2**2 + kc[4] * r2**3
    dx = np.stack([2 * kc[2] * x[:, 0] * x[:, 1] + kc[3] * (r2 + 2 * x[:, 0] ** 2),
                   kc[2] * (r2 + 2 * x[:, 1] ** 2) + 2 * kc[3] * x[:, 0] * x[:, 1]], 1)
    xd = x * radial[:, None] + dx
    return np.stack([fc[0] * (xd[:, 0] + alpha * xd[:, 1]) + cc[0], fc[1] * xd[:, 1] + cc[1]], 1)


# --------------------------------------------------------------------------- .cal


def test_cal_file_gives_bouguets_projection() -> None:
    cam = parse_cal(CAL_TEXT, "C1", (640, 480))
    v = np.array(CAL_TEXT.split(), dtype=float)
    assert cam.K[0, 1] == pytest.approx(1e-3 * 1141.255)
    assert np.array_equal(cam.dist, v[5:10]) and np.array_equal(cam.tvec, v[19:22])
    assert np.abs(cam.R - v[10:19].reshape(3, 3)).max() < 1e-6  # only the print's rounding is removed
    X = np.random.default_rng(0).uniform([-1500, -1500, 0], [1500, 1500, 1800], (50, 3))
    expected = bouguet_project(X, v[0:2], v[2:4], v[4], v[5:10], cam.R, v[19:22])
    np.testing.assert_allclose(cam.project(X), expected, rtol=0, atol=1e-9)


def test_cal_round_trip_is_exact_with_and_without_rodrigues() -> None:
    cam = parse_cal(CAL_TEXT, "C1", (640, 480))
    for rodrigues in (False, True):
        text = format_cal(cam, rodrigues)
        assert len(text.split()) == (25 if rodrigues else 22)
        back = parse_cal(text, "C1", (640, 480))
        for a, b in ((back.K, cam.K), (back.dist, cam.dist), (back.tvec, cam.tvec)):
            assert np.array_equal(a, b)
        np.testing.assert_allclose(back.R, cam.R, atol=1e-15)


def test_rodrigues_vector_must_agree_with_R() -> None:
    cam = parse_cal(CAL_TEXT, "C1", (640, 480))
    omc = cam.rvec
    assert parse_cal(CAL_TEXT + " ".join(repr(float(x)) for x in omc), "C1", (640, 480)).K[0, 0] == 1141.255
    tilted = omc * (1 + 0.01 / np.linalg.norm(omc))  # 0.01 rad = 0.57 degrees off
    with pytest.raises(InputError) as info:
        parse_cal(CAL_TEXT + " ".join(repr(float(x)) for x in tilted), "C1", (640, 480), "C1.cal")
    assert info.value.field == "omc[0]" and "0.573 degrees" in str(info.value) and "line 9" in str(info.value)


def test_nearest_rotation() -> None:
    rng = np.random.default_rng(1)
    R, _ = cv2.Rodrigues(rng.normal(size=3))
    noisy = R + rng.normal(scale=1e-4, size=(3, 3))
    Q = nearest_rotation(noisy)
    np.testing.assert_allclose(Q @ Q.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(Q) == pytest.approx(1.0) and np.abs(Q - R).max() < 3e-4


def _replace_token(text: str, index: int, new: str) -> str:
    tokens = text.split()
    tokens[index] = new
    return " ".join(tokens[:5]) + "\n" + " ".join(tokens[5:])


@pytest.mark.parametrize("text, field, line, words", [
    (_replace_token(CAL_TEXT, 3, "2,476e2"), "cc[1]", 1, "'2,476e2' is not a number"),
    (_replace_token(CAL_TEXT, 19, "NaN"), "T[0]", 2, "'NaN' is not finite"),
    (_replace_token(CAL_TEXT, 0, "-1141"), "fc[0]", 1, "focal length must be positive"),
    (_replace_token(CAL_TEXT, 12, "0.5"), "R[0][0]", 2, "not a rotation matrix"),
    (" ".join(CAL_TEXT.split()[:21]), "T[2]", 1, "found 21: T[2] is missing"),
    ("", "fc[0]", 1, "found 0"),
    (CAL_TEXT + "1 2 3 4", None, 9, "found 26: unexpected '4'"),
])
def test_cal_errors_name_line_and_field(text: str, field: str | None, line: int, words: str) -> None:
    with pytest.raises(InputError) as info:
        parse_cal(text, "C1", (640, 480), "C1.cal")
    message = str(info.value)
    assert info.value.field == field and f"line {line}:" in message and words in message
    assert message.startswith("C1.cal, camera 'C1'")


def test_reflection_is_refused() -> None:
    tokens = CAL_TEXT.split()
    tokens[10:13] = [str(-float(t)) for t in tokens[10:13]]  # negate a row: det = -1
    with pytest.raises(InputError, match="reflection"):
        parse_cal(" ".join(tokens), "C1", (640, 480))


def test_read_cal(tmp_path: Path) -> None:
    path = tmp_path / "BW1.cal"
    path.write_text(CAL_TEXT)
    cam = read_cal(path, (640, 480))
    assert isinstance(cam, Camera) and cam.name == "BW1" and cam.size == (640, 480)
    path.write_bytes(b"\xff\xfe1 2")
    with pytest.raises(InputError, match="not a text file"):
        read_cal(path, (640, 480))
    with pytest.raises(InputError, match="cannot read"):
        read_cal(tmp_path / "none.cal", (640, 480))
    assert len(CAL_FIELDS) == 25


# --------------------------------------------------------------------------- a HumanEva-style folder


def _frame(camera: int, f: int) -> np.ndarray:
    yy, xx = np.mgrid[:H, :W]
    return np.stack([(xx * 8 + 20 * f) % 256, (yy * 10 + 60 * camera) % 256, np.full_like(xx, 30 * f)],
                    -1).astype(np.uint8)


def _write_video(path: Path, images: list[np.ndarray]) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, (W, H))
    assert writer.isOpened()
    for image in images:
        writer.write(image)
    writer.release()


def _cal_for(i: int) -> str:
    from markerless.cameras import default_rig

    cam = default_rig(3, size=(W, H))[i]
    return format_cal(cam, rodrigues=i == 1)


def make_humaneva(root: Path, n_frames: tuple[int, int, int] = (5, 5, 5), masks: bool = True) -> Path:
    """C1: an AVI, C2: a BMP folder named img1..imgN, C3: PNGs; masks 0/1 and 0/255; a background video."""
    (root / "Calibration_Data").mkdir(parents=True)
    (root / "Image_Data").mkdir()
    (root / "Background").mkdir()
    for i, cam in enumerate(("C1", "C2", "C3")):
        (root / "Calibration_Data" / f"{cam}.cal").write_text(_cal_for(i))
    _write_video(root / "Image_Data" / "Walking_1_(C1).avi", [_frame(0, f) for f in range(n_frames[0])])
    for i, ext in ((1, "bmp"), (2, "png")):
        folder = root / "Image_Data" / f"Walking_1_(C{i + 1})"
        folder.mkdir()
        for f in range(n_frames[i]):
            cv2.imwrite(str(folder / f"img{f + 1}.{ext}"), _frame(i, f))
    _write_video(root / "Background" / "Background_1_(C1).avi", [_frame(0, 0)] * 3)
    if masks:
        for i in range(3):
            folder = root / "Masks" / f"Walking_1_(C{i + 1})"
            folder.mkdir(parents=True)
            for f in range(n_frames[i]):
                m = np.zeros((H, W), np.uint8)
                m[1:1 + 2 * f + 2, 10:20] = 1 if i == 1 else 255  # C2's masks are 0/1
                cv2.imwrite(str(folder / f"m_{f:03d}.png"), m)
    return root


def test_import_a_humaneva_folder(tmp_path: Path) -> None:
    src = make_humaneva(tmp_path / "S1", n_frames=(11, 11, 11))
    joints = np.random.default_rng(0).normal(size=(1, 15, 3)) * 100 + 900
    write_joints_csv(tmp_path / "init.csv", joints, [0])
    seq = import_humaneva(src, tmp_path / "seq", fps=60.0, init_joints=tmp_path / "init.csv")
    assert seq.name == "seq" and seq.n_frames == 11 and seq.camera_names == ("C1", "C2", "C3")
    copied = (tmp_path / "seq" / "video" / "C1.avi").read_bytes()
    assert copied == (src / "Image_Data" / "Walking_1_(C1).avi").read_bytes()
    for f in (0, 1, 9, 10):  # natural order: img10.bmp is frame 9, after img9.bmp
        assert np.array_equal(seq.read_frame("C2", f), _frame(1, f))  # BMP converted losslessly to PNG
        assert np.array_equal(seq.read_frame("C3", f), _frame(2, f))
        for cam in ("C1", "C2", "C3"):
            mask = seq.read_mask(cam, f)
            assert mask.sum() == (2 * f + 2) * 10 and mask[1, 10] and not mask[0, 10]
    assert seq.has_background("C1") and not seq.has_background("C2")
    assert np.abs(seq.read_background("C1").astype(int) - _frame(0, 0)).max() < 12  # MJPEG
    # The calibration is the .cal files', exactly.
    rig = load_calibration(tmp_path / "seq" / "calibration.toml")
    for i, cam in enumerate(rig):
        expected = parse_cal(_cal_for(i), cam.name, (W, H))
        assert cam.size == (W, H) and np.array_equal(cam.K, expected.K) and np.array_equal(cam.rvec, expected.rvec)
    assert seq.read_init_joints()[1] == pytest.approx(joints[0])


def test_import_modes_link_and_extract(tmp_path: Path) -> None:
    src = make_humaneva(tmp_path / "S1", masks=False)
    linked = import_humaneva(src, tmp_path / "linked", mode="link", name="walk")
    video = tmp_path / "linked" / "video" / "C1.avi"
    assert video.is_symlink() and os.readlink(video) == str((src / "Image_Data" / "Walking_1_(C1).avi").resolve())
    assert (tmp_path / "linked" / "images" / "C3" / "000000.png").is_symlink() and linked.name == "walk"
    extracted = import_humaneva(src, tmp_path / "extracted", mode="extract", frames=3)
    assert extracted.n_frames == 3 and not (tmp_path / "extracted" / "video").exists()
    cap = cv2.VideoCapture(str(src / "Image_Data" / "Walking_1_(C1).avi"))
    for f in range(3):
        assert np.array_equal(extracted.read_frame("C1", f), cap.read()[1])
    cap.release()
    assert len(list((tmp_path / "extracted" / "images" / "C3").iterdir())) == 3


def test_different_frame_counts(tmp_path: Path) -> None:
    src = make_humaneva(tmp_path / "S1", n_frames=(5, 4, 6))
    with pytest.raises(InputError, match=r"different frame counts \(C1: 5, C2: 4, C3: 6\).*at most 4") as info:
        import_humaneva(src, tmp_path / "a")
    assert info.value.field == "frames"
    with pytest.raises(InputError, match="mode='extract'"):
        import_humaneva(src, tmp_path / "b", frames=4)
    with pytest.raises(InputError, match="frames = 5, but"):
        import_humaneva(src, tmp_path / "c", frames=5, mode="extract")
    seq = import_humaneva(src, tmp_path / "d", frames=4, mode="extract")
    assert seq.n_frames == 4 and len(list((tmp_path / "d" / "masks" / "C3").iterdir())) == 4
    assert not (tmp_path / "a").exists()  # nothing written before the checks


def test_same_length_videos_are_trimmed_by_sequence_toml(tmp_path: Path) -> None:
    src = make_humaneva(tmp_path / "S1", n_frames=(5, 6, 7))
    seq = import_humaneva(src, tmp_path / "seq", frames=3)
    assert seq.n_frames == 3 and seq.cameras["C1"].video is not None
    assert len(seq.cameras["C3"].images) == 5  # as many as C1's video


def test_trials_and_camera_choice(tmp_path: Path) -> None:
    src = make_humaneva(tmp_path / "S1", masks=False)
    _write_video(src / "Image_Data" / "Walking_10_(C1).avi", [_frame(0, 0)] * 2)
    with pytest.raises(InputError, match=r"several videos or image folders.*Walking_10_\(C1\).avi.*trial="):
        import_humaneva(src, tmp_path / "a")
    seq = import_humaneva(src, tmp_path / "b", trial="Walking_1")
    assert seq.name == "Walking_1" and seq.n_frames == 5
    only = import_humaneva(src, tmp_path / "c", trial="Walking_10", cameras=["C1"])
    assert only.camera_names == ("C1",) and only.n_frames == 2
    with pytest.raises(InputError, match=r"no \.cal file for cameras \['C7'\]"):
        find_camera_sources(src, cameras=["C7"])
    with pytest.raises(InputError, match="no video or image folder") as info:
        find_camera_sources(src, trial="Jog_1", cameras=["C2"])
    assert info.value.camera == "C2"


def test_import_errors_name_the_file(tmp_path: Path) -> None:
    src = make_humaneva(tmp_path / "S1")
    (src / "Calibration_Data" / "C2.cal").write_text(CAL_TEXT.replace("0.091706", "zero"))
    with pytest.raises(InputError) as info:
        import_humaneva(src, tmp_path / "a")
    assert info.value.path == src / "Calibration_Data" / "C2.cal" and info.value.field == "R[0][0]"
    (src / "Calibration_Data" / "C2.cal").write_text(_cal_for(1))
    os.remove(next((src / "Masks" / "Walking_1_(C3)").iterdir()))
    with pytest.raises(InputError, match="4 masks for 5 frames"):
        import_humaneva(src, tmp_path / "a")
    import shutil

    shutil.rmtree(src / "Masks" / "Walking_1_(C3)")
    with pytest.raises(InputError, match="give every camera masks, or none"):
        import_humaneva(src, tmp_path / "a")
    shutil.rmtree(src / "Masks")
    import_humaneva(src, tmp_path / "a")
    with pytest.raises(InputError, match="already holds a sequence"):
        import_humaneva(src, tmp_path / "a")
    assert import_humaneva(src, tmp_path / "a", overwrite=True, fps=30).fps == 30.0
    with pytest.raises(InputError, match="no .cal camera files"):
        import_humaneva(tmp_path / "a", tmp_path / "b")
    for kwargs, field in ((dict(mode="move"), "mode"), (dict(fps=math.nan), "fps"), (dict(frames=0), "frames")):
        with pytest.raises(InputError) as info:
            import_humaneva(src, tmp_path / "b", **kwargs)
        assert info.value.field == field


def test_wrong_mask_size_is_refused(tmp_path: Path) -> None:
    src = make_humaneva(tmp_path / "S1")
    first = sorted((src / "Masks" / "Walking_1_(C2)").iterdir())[0]
    cv2.imwrite(str(first), np.zeros((H, W + 1), np.uint8))
    with pytest.raises(InputError, match=f"image is {W + 1}x{H} pixels") as info:
        import_humaneva(src, tmp_path / "a")
    assert info.value.camera == "C2" and info.value.frame == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["S1"]  # nothing left behind, not even a temporary


def test_a_failed_overwrite_keeps_the_old_sequence(tmp_path: Path) -> None:
    """The error comes while writing (a mask of the wrong size at the last frame of the last camera)."""
    src = make_humaneva(tmp_path / "S1")
    import_humaneva(src, tmp_path / "seq")
    before = {p: p.read_bytes() for p in (tmp_path / "seq").rglob("*") if p.is_file()}
    cv2.imwrite(str(sorted((src / "Masks" / "Walking_1_(C3)").iterdir())[-1]), np.zeros((H + 2, W), np.uint8))
    with pytest.raises(InputError, match="frame 4: image is"):
        import_humaneva(src, tmp_path / "seq", overwrite=True)
    assert {p: p.read_bytes() for p in (tmp_path / "seq").rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["S1", "seq"]


# --------------------------------------------------------------------------- HumanEva's mocap poses (.mat)


def _poses_3d(n: int, joints: int = 15, seed: int = 0) -> np.ndarray:
    """poses_3d as ConvertHumanEva.m saves it: (F, 15 or 20, 3) mm, its own joint order."""
    return np.random.default_rng(seed).normal(0.0, 300.0, (n, joints, 3)) + [0.0, 0.0, 1000.0]


def test_humaneva_poses_become_groundtruth(tmp_path: Path) -> None:
    from scipy.io import savemat

    from markerless.io.humaneva import HUMANEVA_15, read_humaneva_poses
    from markerless.io.joints_csv import read_joints_csv
    from markerless.joints import JOINT_NAMES

    poses = _poses_3d(6)
    poses[2] = np.nan  # a damaged mocap frame
    savemat(tmp_path / "Walking_1.mat", {"poses_3d": poses, "poses_2d": np.zeros((3, 6, 15, 2))})
    read = read_humaneva_poses(tmp_path / "Walking_1.mat")
    for name in ("pelvis", "neck", "head", "l_wrist", "r_ankle"):  # ExtractPose15: thorax is row 2, head row 15
        np.testing.assert_array_equal(read[:, JOINT_NAMES.index(name)], poses[:, HUMANEVA_15.index(name)])
    assert HUMANEVA_15.index("neck") == 1 and HUMANEVA_15.index("head") == 14
    src = make_humaneva(tmp_path / "S1", masks=False)  # 5 frames
    seq = import_humaneva(src, tmp_path / "seq", groundtruth=tmp_path / "Walking_1.mat", groundtruth_start=1)
    frames, truth = read_joints_csv(tmp_path / "seq" / "groundtruth.csv")
    assert frames.tolist() == [1, 2, 4]  # rows 0, 1, 3 at frames 1, 2, 4; row 2 damaged; rows 4, 5 past the end
    np.testing.assert_allclose(truth, read[[0, 1, 3]], atol=1e-6)
    assert seq.groundtruth_path is not None


def test_twenty_joint_poses_are_averaged_as_the_toolbox_does(tmp_path: Path) -> None:
    from scipy.io import savemat

    from markerless.io.humaneva import read_humaneva_poses
    from markerless.joints import JOINT_NAMES

    poses = _poses_3d(2, joints=20)
    savemat(tmp_path / "Box_1.mat", {"poses_3d": poses})
    read = read_humaneva_poses(tmp_path / "Box_1.mat")
    np.testing.assert_allclose(read[:, JOINT_NAMES.index("neck")], (poses[:, 1] + poses[:, 2]) / 2)  # torso/head proximal
    np.testing.assert_allclose(read[:, JOINT_NAMES.index("l_elbow")], (poses[:, 4] + poses[:, 5]) / 2)
    np.testing.assert_allclose(read[:, JOINT_NAMES.index("r_knee")], (poses[:, 16] + poses[:, 17]) / 2)
    np.testing.assert_array_equal(read[:, JOINT_NAMES.index("head")], poses[:, 19])


def test_humaneva_pose_errors(tmp_path: Path) -> None:
    from scipy.io import savemat

    from markerless.io.humaneva import read_humaneva_poses

    src = make_humaneva(tmp_path / "S1", masks=False)
    savemat(tmp_path / "ok.mat", {"poses_3d": _poses_3d(3)})
    with pytest.raises(InputError, match="groundtruth_start") as info:
        import_humaneva(src, tmp_path / "a", groundtruth=tmp_path / "ok.mat")
    assert info.value.field == "groundtruth_start"
    with pytest.raises(InputError, match="no undamaged row of its 3"):
        import_humaneva(src, tmp_path / "a", groundtruth=tmp_path / "ok.mat", groundtruth_start=5)
    write_joints_csv(tmp_path / "gt.csv", _poses_3d(1)[0], [0])
    with pytest.raises(InputError, match="only for HumanEva poses"):
        import_humaneva(src, tmp_path / "a", groundtruth=tmp_path / "gt.csv", groundtruth_start=0)
    savemat(tmp_path / "other.mat", {"Markers": np.zeros((3, 40, 3))})  # a raw Mocap_Data file: markers, not joints
    with pytest.raises(InputError, match="no poses_3d array") as info:
        read_humaneva_poses(tmp_path / "other.mat")
    assert info.value.field == "poses_3d"
    savemat(tmp_path / "flat.mat", {"poses_3d": np.zeros((3, 45))})
    with pytest.raises(InputError, match=r"\(F, 15, 3\) or \(F, 20, 3\), got \(3, 45\)"):
        read_humaneva_poses(tmp_path / "flat.mat")
    header = b"MATLAB 7.3 MAT-file, HDF5 schema 1.00 .".ljust(116) + b" " * 8 + (0x0200).to_bytes(2, "little") + b"IM"
    (tmp_path / "v73.mat").write_bytes(header + bytes(400))  # Matlab's save -v7.3 header (an HDF5 file follows)
    with pytest.raises(InputError, match="v7.3"):
        read_humaneva_poses(tmp_path / "v73.mat")
    (tmp_path / "text.mat").write_text("not a mat file")
    with pytest.raises(InputError, match="not a MATLAB .mat file"):
        read_humaneva_poses(tmp_path / "text.mat")
    assert not (tmp_path / "a").exists()


def test_import_command_takes_bodytrack_folders_and_humaneva_poses(tmp_path: Path) -> None:
    from scipy.io import savemat
    from typer.testing import CliRunner

    from markerless.cli import app
    from test_bodytrack import make_bodytrack

    runner = CliRunner()
    result = runner.invoke(app, ["import-humaneva", str(make_bodytrack(tmp_path / "B", n_frames=2)),
                                 "--out", str(tmp_path / "b")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "b" / "init_joints.csv").is_file() and (tmp_path / "b" / "masks" / "C4").is_dir()
    savemat(tmp_path / "Walking_1.mat", {"poses_3d": _poses_3d(3)})
    args = ["import-humaneva", str(make_humaneva(tmp_path / "S1", masks=False)), "--out", str(tmp_path / "h"),
            "--groundtruth", str(tmp_path / "Walking_1.mat")]
    result = runner.invoke(app, args)
    assert result.exit_code == 2 and "--groundtruth-start" in result.output
    result = runner.invoke(app, [*args, "--groundtruth-start", "0"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "h" / "groundtruth.csv").read_text().count("\n") == 4  # header and frames 0-2
