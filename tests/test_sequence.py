"""Tests of markerless.io.sequence: folder validation, streaming, truncation, writing."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from markerless.errors import InputError
from markerless.io.calibration import load_calibration
from markerless.io.joints_csv import read_joints_csv
from markerless.io.sequence import (
    Sequence,
    SequenceWarning,
    SequenceWriter,
    open_sequence,
)

W, H = 64, 48

CAMERA_TABLE = """
[cam_{i}]
name = "{name}"
size = [{w}, {h}]
matrix = [[60.0, 0.0, {cx}], [0.0, 60.0, {cy}], [0.0, 0.0, 1.0]]
distortions = [0.0, 0.0, 0.0, 0.0, 0.0]
rotation = [1.5707963267948966, 0.0, 0.0]
translation = [{tx}, 900.0, 3000.0]
"""


def write_calibration(root: Path, sizes: dict[str, tuple[int, int]]) -> None:
    """A literal calibration.toml for cameras of the given (width, height)."""
    tables = [
        CAMERA_TABLE.format(i=i, name=name, w=w, h=h, cx=(w - 1) / 2, cy=(h - 1) / 2, tx=1000.0 * i)  # cameras 1 m apart
        for i, (name, (w, h)) in enumerate(sizes.items())
    ]
    text = "".join(tables) + '\n[metadata]\nunits = "mm"\n'
    root.mkdir(parents=True, exist_ok=True)
    (root / "calibration.toml").write_text(text, encoding="utf-8")


def frame_image(camera: int, f: int, size: tuple[int, int] = (W, H)) -> np.ndarray:
    """A distinctive (H, W, 3) uint8 image for camera index ``camera`` at frame ``f``."""
    w, h = size
    yy, xx = np.mgrid[:h, :w]
    channels = [(xx * 3 + f) % 256, (yy * 5 + 7 * camera) % 256, np.full_like(xx, 10 * f + camera)]
    image = np.stack(channels, -1)
    return image.astype(np.uint8)


def make_image_sequence(
    root: Path,
    n_frames: dict[str, int] | None = None,
    sizes: dict[str, tuple[int, int]] | None = None,
    toml: str | None = '[sequence]\nname = "tiny"\nfps = 30.0\n',
) -> Path:
    """A sequence folder with images/<cam>/NNNNNN.png for each camera."""
    n_frames = n_frames or {"C1": 4, "C2": 4}
    sizes = sizes or {name: (W, H) for name in n_frames}
    write_calibration(root, sizes)
    if toml is not None:
        (root / "sequence.toml").write_text(toml, encoding="utf-8")
    for v, (name, n) in enumerate(n_frames.items()):
        folder = root / "images" / name
        folder.mkdir(parents=True)
        for f in range(n):
            assert cv2.imwrite(str(folder / f"{f:06d}.png"), frame_image(v, f, sizes[name]))
    return root


def write_video(path: Path, n_frames: int, fourcc: str, levels: bool = True) -> None:
    """A video whose frame f is the uniform grey level 20 + 10 f (or random noise)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30.0, (W, H))
    assert writer.isOpened()
    rng = np.random.default_rng(0)
    for f in range(n_frames):
        image = (
            np.full((H, W, 3), 20 + 10 * f, np.uint8)
            if levels
            else rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        )
        writer.write(image)
    writer.release()


def open_error(root: Path) -> InputError:
    with pytest.raises(InputError) as info:
        open_sequence(root)
    return info.value


# ---------------------------------------------------------------- image folders


def test_open_and_stream_image_sequence(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "seq")
    seq = open_sequence(root)
    assert isinstance(seq, Sequence)
    assert (seq.name, seq.fps, seq.n_frames) == ("tiny", 30.0, 4)
    assert seq.camera_names == ("C1", "C2") and seq.image_size("C2") == (W, H)
    assert seq.init_joints_path is None and seq.groundtruth_path is None
    items = list(seq.iter_frames())
    assert [f for f, _ in items] == [0, 1, 2, 3]
    for f, images in items:
        assert images.shape == (2, H, W, 3) and images.dtype == np.uint8
        np.testing.assert_array_equal(images[0], frame_image(0, f))
        np.testing.assert_array_equal(images[1], frame_image(1, f))
    sub = list(seq.iter_frames(cameras=["C2"], start=1, stop=3))
    assert [f for f, _ in sub] == [1, 2] and sub[0][1].shape == (1, H, W, 3)
    np.testing.assert_array_equal(sub[1][1][0], frame_image(1, 2))
    np.testing.assert_array_equal(seq.read_frame("C1", 3), frame_image(0, 3))
    assert [f for f, _ in seq.frames("C1", start=2)] == [2, 3]
    assert seq.complete and seq.usable_frames == 4


def test_sequence_toml_defaults_and_validation(tmp_path: Path) -> None:
    seq = open_sequence(make_image_sequence(tmp_path / "walk", toml=None))
    assert (seq.name, seq.fps) == ("walk", 60.0)
    root = make_image_sequence(tmp_path / "b", toml="[sequence]\nfps = -5\n")
    error = open_error(root)
    assert error.field == "fps" and "sequence.toml" in str(error)
    root = make_image_sequence(tmp_path / "c", toml="[sequence\n")
    assert "not valid TOML" in str(open_error(root))


def test_declared_frames_trim_or_fail(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "a", toml="[sequence]\nframes = 3\n")
    seq = open_sequence(root)
    assert seq.n_frames == 3 and len(list(seq.iter_frames())) == 3
    root = make_image_sequence(tmp_path / "b", toml="[sequence]\nframes = 9\n")
    error = open_error(root)
    assert error.field == "frames" and "only 4" in str(error)


def test_missing_calibration(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "seq")
    (root / "calibration.toml").unlink()
    assert "missing calibration.toml" in str(open_error(root))
    assert "not found" in str(open_error(tmp_path / "nowhere"))


def test_missing_camera_folder_names_camera_and_what_is_missing(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "seq", {"C1": 3, "C2": 3, "C3": 3})
    shutil.rmtree(root / "images" / "C2")
    error = open_error(root)
    assert error.camera == "C2"
    message = str(error)
    assert "images/C2/" in message and "video/C2.mp4" in message
    assert "['C1', 'C3']" in message  # what was found instead


def test_wrong_image_size_names_camera_frame_and_file(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "seq")
    bad = root / "images" / "C2" / "000000.png"
    cv2.imwrite(str(bad), np.zeros((H, W + 2, 3), np.uint8))
    error = open_error(root)
    assert (error.camera, error.frame, error.path) == ("C2", 0, bad)
    assert f"{W + 2}x{H}" in str(error) and f"{W}x{H}" in str(error)


def test_wrong_image_size_later_in_the_sequence_is_caught_when_read(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "seq")
    bad = root / "images" / "C1" / "000002.png"
    cv2.imwrite(str(bad), np.zeros((H - 1, W, 3), np.uint8))
    seq = open_sequence(root)
    frames = []
    with pytest.raises(InputError) as info:
        for f, _ in seq.iter_frames():
            frames.append(f)
    assert frames == [0, 1]
    assert (info.value.camera, info.value.frame, info.value.path) == ("C1", 2, bad)


def test_differing_frame_counts_say_which(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "seq", {"C1": 4, "C2": 3, "C3": 4})
    message = str(open_error(root))
    assert "different frame counts" in message
    assert "C1: 4" in message and "C2: 3" in message and "C3: 4" in message


def test_empty_folder_and_gap_in_numbering(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "a", {"C1": 3, "C2": 0})
    error = open_error(root)
    assert error.camera == "C2" and "no frame images" in str(error)
    root = make_image_sequence(tmp_path / "b", {"C1": 4, "C2": 4})
    (root / "images" / "C1" / "000001.png").unlink()
    error = open_error(root)
    assert (error.camera, error.frame) == ("C1", 1) and "000001.png" in str(error)
    root = make_image_sequence(tmp_path / "c")
    shutil.copy(root / "images" / "C1" / "000001.png", root / "images" / "C1" / "000001.jpg")
    assert "two files" in str(open_error(root))


def test_unknown_camera_and_bad_range(tmp_path: Path) -> None:
    seq = open_sequence(make_image_sequence(tmp_path / "seq"))
    with pytest.raises(InputError) as info:
        list(seq.iter_frames(cameras=["C9"]))
    assert info.value.camera == "C9" and "['C1', 'C2']" in str(info.value)
    with pytest.raises(InputError, match="outside"):
        list(seq.iter_frames(start=2, stop=9))


def test_cameras_of_different_sizes_stream_each_at_its_own_size(tmp_path: Path) -> None:
    root = make_image_sequence(
        tmp_path / "seq", {"C1": 2, "C2": 2}, sizes={"C1": (W, H), "C2": (32, 24)}
    )
    seq = open_sequence(root)
    f, images = next(seq.iter_frames())
    assert f == 0 and [im.shape for im in images] == [(H, W, 3), (24, 32, 3)]
    np.testing.assert_array_equal(images[1], seq.read_frame("C2", 0))
    assert next(seq.iter_frames(["C2"]))[1].shape == (1, 24, 32, 3)  # one size: one array, as before


def test_extra_folder_is_warned_about(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "seq", {"C1": 2, "C2": 2})
    (root / "images" / "C7").mkdir()
    with pytest.warns(SequenceWarning, match="C7"):
        open_sequence(root)


# ---------------------------------------------------------------- masks and plates


def test_masks_backgrounds_and_joint_files(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "seq")
    truth = np.zeros((4, 2, H, W), bool)
    for f in range(4):
        truth[f, :, 10 + f : 30, 5 : 20 + f] = True
    for v, cam in enumerate(("C1", "C2")):
        (root / "masks" / cam).mkdir(parents=True)
        for f in range(4):
            path = root / "masks" / cam / f"{f:06d}.png"
            cv2.imwrite(str(path), truth[f, v].astype(np.uint8) * 255)
    (root / "background").mkdir()
    cv2.imwrite(str(root / "background" / "C1.png"), frame_image(0, 99))
    (root / "init_joints.csv").write_text("frame\n")
    (root / "groundtruth.csv").write_text("frame\n")
    seq = open_sequence(root)
    assert seq.has_masks("C1") and seq.has_masks("C2")
    assert seq.has_background("C1") and not seq.has_background("C2")
    np.testing.assert_array_equal(seq.read_background("C1"), frame_image(0, 99))
    with pytest.raises(InputError, match="background/C2.png"):
        seq.read_background("C2")
    masks = list(seq.iter_masks(start=1))
    assert [f for f, _ in masks] == [1, 2, 3]
    for f, m in masks:
        assert m.dtype == bool and m.shape == (2, H, W)
        np.testing.assert_array_equal(m, truth[f])
    np.testing.assert_array_equal(seq.read_mask("C2", 0), truth[0, 1])
    assert seq.init_joints_path == root / "init_joints.csv"
    assert seq.groundtruth_path == root / "groundtruth.csv"


def test_mask_count_and_plate_size_are_checked(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "a")
    (root / "masks" / "C2").mkdir(parents=True)
    for f in range(3):
        cv2.imwrite(str(root / "masks" / "C2" / f"{f:06d}.png"), np.zeros((H, W), np.uint8))
    error = open_error(root)
    assert error.camera == "C2" and "3 masks" in str(error) and "4 frames" in str(error)
    root = make_image_sequence(tmp_path / "b")
    (root / "background").mkdir()
    plate = root / "background" / "C1.png"
    cv2.imwrite(str(plate), np.zeros((10, 10, 3), np.uint8))
    error = open_error(root)
    assert (error.camera, error.path) == ("C1", plate) and "10x10" in str(error)
    root = make_image_sequence(tmp_path / "c")
    seq = open_sequence(root)
    with pytest.raises(InputError, match="no masks/C1/"):
        next(seq.iter_masks())


def test_unreadable_mask_or_image_stops_with_a_warning(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "seq")
    for cam in ("C1", "C2"):
        (root / "masks" / cam).mkdir(parents=True)
        for f in range(4):
            cv2.imwrite(str(root / "masks" / cam / f"{f:06d}.png"), np.zeros((H, W), np.uint8))
    bad_mask = root / "masks" / "C1" / "000002.png"
    bad_mask.write_bytes(b"not a png")
    bad_image = root / "images" / "C2" / "000003.png"
    bad_image.write_bytes(b"")
    seq = open_sequence(root)
    with pytest.warns(SequenceWarning, match=r"'C1': cannot read frame 2 of 4 from .*000002\.png"):
        assert [f for f, _ in seq.iter_masks()] == [0, 1]
    with pytest.warns(SequenceWarning, match=r"'C2': cannot read frame 3 .*stopping after frame 2"):
        assert [f for f, _ in seq.iter_frames()] == [0, 1, 2]
    assert seq.truncated == {"C1": 2, "C2": 3} and seq.usable_frames == 2


# ---------------------------------------------------------------- videos


def make_video_sequence(root: Path, n_frames: int = 12, fourcc: str = "mp4v",
                        suffix: str = ".mp4", levels: bool = True) -> Path:
    write_calibration(root, {"C1": (W, H), "C2": (W, H)})
    for name in ("C1", "C2"):
        write_video(root / "video" / f"{name}{suffix}", n_frames, fourcc, levels)
    return root


class CountingCapture:
    """cv2.VideoCapture that counts decoded frames (to prove streaming)."""

    reads = 0

    def __init__(self, *args: object) -> None:
        self._cap = _REAL_CAPTURE(*args)

    def read(self) -> tuple[bool, np.ndarray]:
        CountingCapture.reads += 1
        return self._cap.read()

    def __getattr__(self, name: str) -> object:
        return getattr(self._cap, name)


_REAL_CAPTURE = cv2.VideoCapture


def test_video_frames_stream_lazily(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seq = open_sequence(make_video_sequence(tmp_path / "seq"))
    assert seq.n_frames == 12 and seq.cameras["C1"].video == tmp_path / "seq/video/C1.mp4"
    monkeypatch.setattr(cv2, "VideoCapture", CountingCapture)
    stream = seq.iter_frames()
    CountingCapture.reads = 0
    f, images = next(stream)
    assert f == 0 and images.shape == (2, H, W, 3)
    assert CountingCapture.reads == 2  # one frame per camera, not the whole video
    levels = [images.mean(axis=(1, 2, 3))]
    levels += [images.mean(axis=(1, 2, 3)) for _, images in stream]
    assert len(levels) == 12 and CountingCapture.reads == 24
    expected = np.repeat((20 + 10 * np.arange(12.0))[:, None], 2, axis=1)
    np.testing.assert_allclose(np.array(levels), expected, atol=4.5)  # < half a step: right frame
    f, images = next(seq.iter_frames(start=7))
    assert f == 7 and abs(images.mean() - 90) < 4.5
    assert abs(seq.read_frame("C2", 5).mean() - 70) < 4.5
    assert seq.complete


def test_truncated_video_stops_at_last_good_frame(tmp_path: Path) -> None:
    root = make_video_sequence(tmp_path / "seq", 30, "MJPG", ".avi", levels=False)
    video = root / "video" / "C2.avi"
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 2])  # an interrupted copy
    seq = open_sequence(root)
    assert seq.n_frames == 30  # the container still announces 30
    with pytest.warns(SequenceWarning) as record:
        frames = [f for f, _ in seq.iter_frames()]
    assert 5 < len(frames) < 25 and frames == list(range(len(frames)))
    message = str(record[0].message)
    assert "'C2'" in message and f"frame {len(frames)}" in message and "C2.avi" in message
    assert seq.truncated == {"C2": len(frames)} and not seq.complete
    assert seq.usable_frames == len(frames)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(list(seq.iter_frames(["C1"]))) == 30  # the intact camera is unaffected


def test_unreadable_or_wrong_size_video_fails_at_open(tmp_path: Path) -> None:
    root = make_video_sequence(tmp_path / "a")
    video = root / "video" / "C1.mp4"
    video.write_bytes(video.read_bytes()[:200])  # index (moov atom) lost
    error = open_error(root)
    assert (error.camera, error.path) == ("C1", video) and "cannot open" in str(error)
    root = make_video_sequence(tmp_path / "b")
    write_calibration(root, {"C1": (W, H), "C2": (W * 2, H)})
    error = open_error(root)
    assert error.camera == "C2" and f"{W}x{H}" in str(error) and f"{2 * W}x{H}" in str(error)


def test_video_and_image_folder_for_one_camera_is_ambiguous(tmp_path: Path) -> None:
    root = make_video_sequence(tmp_path / "seq", 3)
    (root / "images" / "C1").mkdir(parents=True)
    error = open_error(root)
    assert error.camera == "C1" and "keep one" in str(error)


def test_several_videos_or_plates_for_one_camera_are_ambiguous(tmp_path: Path) -> None:
    root = make_video_sequence(tmp_path / "a", 3)
    shutil.copy(root / "video" / "C2.mp4", root / "video" / "C2.avi")
    error = open_error(root)
    assert (error.camera, error.path) == ("C2", root / "video")
    assert str(error).endswith("several videos for one camera: ['C2.mp4', 'C2.avi']; keep one")
    root = make_image_sequence(tmp_path / "b")
    (root / "background").mkdir()
    for suffix in (".png", ".jpeg"):  # found before anything is read
        (root / "background" / f"C1{suffix}").write_bytes(b"")
    error = open_error(root)
    assert (error.camera, error.path) == ("C1", root / "background")
    assert str(error).endswith("several background plates for one camera: ['C1.png', 'C1.jpeg']; keep one")


# ---------------------------------------------------------------- writing


def test_sequence_writer_round_trip(tmp_path: Path) -> None:
    calib = tmp_path / "calib"
    write_calibration(calib, {"C1": (W, H), "C2": (W, H)})
    rig = load_calibration(calib / "calibration.toml")
    rng = np.random.default_rng(3)
    images = rng.integers(0, 256, (3, 2, H, W, 3), dtype=np.uint8)
    masks = rng.random((3, 2, H, W)) < 0.3
    plates = rng.integers(0, 256, (2, H, W, 3), dtype=np.uint8)
    joints = rng.normal(scale=500.0, size=(3, 15, 3))
    root = tmp_path / "out"
    with SequenceWriter(root, rig, 'walk "fast"', fps=50.0) as out:
        out.write_background(plates)
        for f in range(3):
            out.write_frame(f, images[f], masks[f])
        with pytest.raises(ValueError, match="out of order"):
            out.write_frame(5, images[0], masks[0])
        with pytest.raises(ValueError, match="every frame or for none"):
            out.write_frame(3, images[0])
        out.write_init_joints(joints[0])
        out.write_groundtruth(joints)
    seq = open_sequence(root)
    assert (seq.name, seq.fps, seq.n_frames) == ('walk "fast"', 50.0, 3)
    assert "frames = 3" in (root / "sequence.toml").read_text()
    np.testing.assert_array_equal(np.stack([im for _, im in seq.iter_frames()]), images)
    np.testing.assert_array_equal(np.stack([m for _, m in seq.iter_masks()]), masks)
    np.testing.assert_array_equal(seq.read_background("C2"), plates[1])
    np.testing.assert_array_equal(seq.read_init_joints()[1], joints[0])
    assert seq.groundtruth_path is not None
    assert read_joints_csv(seq.groundtruth_path)[1].tobytes() == joints.tobytes()
    np.testing.assert_allclose(seq.rig[1].K, rig[1].K)
    with pytest.raises(FileExistsError):
        SequenceWriter(root, rig, "again")
    SequenceWriter(root, rig, "again", overwrite=True).close()
    assert not (root / "masks").exists()


def test_sequence_writer_checks_shapes(tmp_path: Path) -> None:
    write_calibration(tmp_path / "calib", {"C1": (W, H), "C2": (W, H)})
    rig = load_calibration(tmp_path / "calib" / "calibration.toml")
    out = SequenceWriter(tmp_path / "out", rig, "x")
    with pytest.raises(ValueError, match="1 views given"):
        out.write_frame(0, np.zeros((1, H, W, 3), np.uint8))
    with pytest.raises(ValueError, match="'C1' needs shape"):
        out.write_frame(0, np.zeros((2, H, W + 1, 3), np.uint8))


def _write_easymocap(rig, root: Path, sizes: bool) -> None:
    """``intri.yml`` / ``extri.yml`` of a rig as EasyMocap writes them (T in metres; H_/W_ optional)."""
    intri = cv2.FileStorage(str(root / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    extri = cv2.FileStorage(str(root / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    for fs in (intri, extri):
        fs.startWriteStruct("names", cv2.FileNode_SEQ)
        for cam in rig:
            fs.write("", cam.name)
        fs.endWriteStruct()
    for cam in rig:
        intri.write(f"K_{cam.name}", cam.K)
        intri.write(f"dist_{cam.name}", cam.dist[None])
        if sizes:
            intri.write(f"W_{cam.name}", int(cam.size[0]))
            intri.write(f"H_{cam.name}", int(cam.size[1]))
        extri.write(f"R_{cam.name}", cam.rvec[:, None])
        extri.write(f"T_{cam.name}", cam.tvec[:, None] / 1000.0)
    intri.release()
    extri.release()


@pytest.mark.parametrize("sizes", [True, False], ids=["with H_/W_", "sizes from the frames"])
def test_easymocap_calibration_opens_a_sequence(tmp_path: Path, sizes: bool) -> None:
    """intri.yml + extri.yml and no calibration.toml: the sequence opens; calibration.toml wins when both are there."""
    root = make_image_sequence(tmp_path / "seq")
    rig = load_calibration(root / "calibration.toml")
    (root / "calibration.toml").unlink()
    _write_easymocap(rig, root, sizes)
    seq = open_sequence(root)
    assert seq.calibration_path == root / "extri.yml" and seq.camera_names == ("C1", "C2")
    np.testing.assert_array_equal(seq.rig.sizes, rig.sizes)
    np.testing.assert_array_equal(seq.rig.K, rig.K)
    np.testing.assert_allclose(seq.rig.t, rig.t, rtol=1e-12)
    assert next(seq.iter_frames())[1].shape == (2, H, W, 3)
    # both: calibration.toml is read (here: one camera only, so C2's folder is ignored with a warning)
    write_calibration(root, {"C1": (W, H)})
    with pytest.warns(SequenceWarning, match=r"\['C2'\] not in calibration.toml"):
        both = open_sequence(root)
    assert both.calibration_path == root / "calibration.toml" and both.camera_names == ("C1",)


def test_easymocap_needs_both_files(tmp_path: Path) -> None:
    root = make_image_sequence(tmp_path / "seq")
    rig = load_calibration(root / "calibration.toml")
    (root / "calibration.toml").unlink()
    _write_easymocap(rig, root, sizes=False)
    (root / "extri.yml").unlink()
    with pytest.raises(InputError, match=f"^{root}: intri.yml without extri.yml: an EasyMocap calibration is both"):
        open_sequence(root)
    (root / "intri.yml").unlink()
    with pytest.raises(InputError, match=r"missing calibration.toml \(or EasyMocap's intri.yml and extri.yml\)"):
        open_sequence(root)


def test_a_damaged_image_beside_its_mask_is_warned_of_and_recorded(tmp_path: Path) -> None:
    """With masks the images are not needed, but a damaged one is named (file, frame) and kept in ``damaged``."""
    root = make_image_sequence(tmp_path / "seq", {"C1": 3, "C2": 3})
    for name in ("C1", "C2"):
        (root / "masks" / name).mkdir(parents=True)
        for f in range(3):
            cv2.imwrite(str(root / "masks" / name / f"{f:06d}.png"), np.full((H, W), 255, np.uint8))
    broken = root / "images" / "C2" / "000001.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\n damaged")
    cv2.imwrite(str(root / "images" / "C1" / "000002.png"), np.zeros((H + 2, W, 3), np.uint8))
    seq = open_sequence(root)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert [f for f, _ in seq.iter_masks()] == [0, 1, 2] and seq.damaged == {}  # not checked: not read
        assert [f for f, _ in seq.iter_masks(check_images=True)] == [0, 1, 2]
    assert seq.damaged == {("C2", 1): broken, ("C1", 2): root / "images" / "C1" / "000002.png"}
    messages = [str(w.message) for w in caught if issubclass(w.category, SequenceWarning)]
    assert messages == [f"{broken}, camera 'C2', frame 1: cannot read this image (truncated or damaged file); its "
                        "mask is used, so the frame is kept",
                        f"{root / 'images' / 'C1' / '000002.png'}, camera 'C1', frame 2: image is 64x50 pixels, "
                        "but the calibration says 64x48; its mask is used, so the frame is kept"]
    with warnings.catch_warnings():  # the same check, with the images it decoded handed on
        warnings.simplefilter("ignore", SequenceWarning)
        images = {f: i for f, _, i in seq.iter_checked_masks(colour=True)}
    assert [i is None for f in range(3) for i in images[f]] == [False, False, False, True, True, False]
    np.testing.assert_array_equal(images[0][0], cv2.imread(str(root / "images" / "C1" / "000000.png")))
