"""Tests of markerless.cameras: projection against OpenCV, rigs, calibration I/O."""

from __future__ import annotations

import tomllib
from decimal import Decimal
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from markerless.cameras import (
    Camera,
    Rig,
    camera_depth,
    camera_to_pixels,
    default_rig,
    look_at,
    project_points,
    rig_findings,
    world_to_camera,
)
from markerless.errors import InputError, InputWarning
from markerless.io.calibration import (
    format_calibration,
    load_calibration,
    load_easymocap,
    parse_calibration,
    save_calibration,
)


def random_camera(rng: np.random.Generator, name: str, distorted: bool = True) -> Camera:
    """A camera 3-5 m from the origin looking roughly at it, with random intrinsics."""
    eye = rng.normal(size=3)
    eye *= rng.uniform(3000.0, 5000.0) / np.linalg.norm(eye)
    R, t = look_at(eye, rng.normal(scale=200.0, size=3), up=rng.normal(size=3))
    # Roll the camera a little so R is a general rotation.
    R = cv2.Rodrigues(rng.normal(scale=0.1, size=3))[0] @ R
    t = -R @ eye
    w, h = int(rng.integers(320, 1920)), int(rng.integers(240, 1080))
    f = rng.uniform(0.8, 1.5) * w
    K = np.array([[f, 0.0, w / 2 + rng.normal(scale=5)],
                  [0.0, f * rng.uniform(0.98, 1.02), h / 2 + rng.normal(scale=5)],
                  [0.0, 0.0, 1.0]])
    dist = (rng.uniform([-0.3, -0.1, -2e-3, -2e-3, -0.02], [0.3, 0.1, 2e-3, 2e-3, 0.02])
            if distorted else np.zeros(5))
    return Camera.from_rotation(name, (w, h), K, dist, R, t)


@pytest.fixture()
def rig() -> Rig:
    rng = np.random.default_rng(7)
    return Rig(tuple(random_camera(rng, f"cam{v}") for v in range(5)))


def cv2_project(cam: Camera, X: np.ndarray) -> np.ndarray:
    uv, _ = cv2.projectPoints(X.reshape(-1, 3), cam.rvec, cam.tvec, cam.K, cam.dist)
    return uv.reshape(X.shape[:-1] + (2,))


# ---------------------------------------------------------------- projection


def test_project_points_matches_opencv(rig: Rig) -> None:
    rng = np.random.default_rng(1)
    X = rng.uniform(-1000.0, 1000.0, size=(50, 40, 3))  # (N, P, 3)
    uv = rig.project(X)
    assert uv.shape == (5, 50, 40, 2)
    for v, cam in enumerate(rig):
        np.testing.assert_allclose(uv[v], cv2_project(cam, X), rtol=0, atol=1e-6)
        np.testing.assert_array_equal(cam.project(X), uv[v])


def test_points_behind_the_camera_are_projected_like_opencv(rig: Rig) -> None:
    cam = rig[0]
    rng = np.random.default_rng(2)
    X_cam = np.column_stack([rng.uniform(-500, 500, 20), rng.uniform(-500, 500, 20),
                             rng.uniform(-3000, -500, 20)])
    X = (X_cam - cam.tvec) @ cam.R  # camera -> world: R.T (x - t)
    assert np.all(cam.depth(X) < 0)
    np.testing.assert_allclose(cam.project(X), cv2_project(cam, X), rtol=0, atol=1e-6)


def test_projection_without_distortion_is_K_times_normalised_point() -> None:
    cam = random_camera(np.random.default_rng(3), "A", distorted=False)
    X = np.array([[100.0, -50.0, 300.0], [0.0, 0.0, 0.0]])
    x = cam.to_camera(X)
    expected = (x @ cam.K.T)[:, :2] / x[:, 2:]
    np.testing.assert_allclose(cam.project(X), expected, rtol=1e-13)


def test_camera_frames_depth_and_centre(rig: Rig) -> None:
    X = np.random.default_rng(4).normal(scale=800.0, size=(7, 3))
    Xc = rig.to_camera(X)
    assert Xc.shape == (5, 7, 3)
    np.testing.assert_allclose(rig.depth(X), Xc[..., 2], rtol=1e-12)
    np.testing.assert_allclose(camera_depth(X, rig.R, rig.t), Xc[..., 2], rtol=1e-12)
    for v, cam in enumerate(rig):
        np.testing.assert_allclose(Xc[v], X @ cam.R.T + cam.tvec, rtol=1e-12)
        np.testing.assert_allclose(cam.to_camera(cam.center), 0.0, atol=1e-9)
        np.testing.assert_allclose(rig.centers[v], cam.center, atol=1e-9)
        np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
        assert cam.focal == (cam.K[0, 0], cam.K[1, 1])


def test_kernel_shapes_and_single_point(rig: Rig) -> None:
    X = np.array([10.0, 20.0, 30.0])
    assert project_points(X, rig.R, rig.t, rig.K, rig.dist).shape == (5, 2)
    assert world_to_camera(X, rig.R, rig.t).shape == (5, 3)
    assert rig.depth(X).shape == (5,)
    assert rig[1].project(X).shape == (2,)
    with pytest.raises(ValueError):
        project_points(np.zeros((4, 2)), rig.R, rig.t, rig.K, rig.dist)
    with pytest.raises(ValueError):
        camera_to_pixels(np.zeros((4, 3)), rig.K, rig.dist)  # V = 5 views expected


def test_camera_to_pixels_is_the_second_half_of_project_points(rig: Rig) -> None:
    X = np.random.default_rng(9).uniform(-1000.0, 1000.0, size=(6, 4, 3))
    Xc = world_to_camera(X, rig.R, rig.t)  # (V, 6, 4, 3)
    np.testing.assert_array_equal(camera_to_pixels(Xc, rig.K, rig.dist), rig.project(X))


# ---------------------------------------------------------------- Camera / Rig


def test_rig_stacks_access_and_subset(rig: Rig) -> None:
    assert rig.names == ("cam0", "cam1", "cam2", "cam3", "cam4")
    assert len(rig) == 5 and [c.name for c in rig] == list(rig.names)
    assert rig.R.shape == (5, 3, 3) and rig.t.shape == (5, 3) and rig.K.shape == (5, 3, 3)
    assert rig.dist.shape == (5, 5) and rig.sizes.shape == (5, 2)
    assert rig["cam3"] is rig[3]
    np.testing.assert_array_equal(rig.sizes[2], rig[2].size)
    sub = rig.subset(["cam4", "cam1"])
    assert sub.names == ("cam4", "cam1")
    X = np.random.default_rng(5).normal(size=(3, 3))
    np.testing.assert_array_equal(sub.project(X), rig.project(X)[[4, 1]])
    with pytest.raises(InputError, match="'nope'"):
        rig.subset(["cam1", "nope"])
    with pytest.raises(InputError, match="'nope'"):
        rig["nope"]


def test_rig_and_camera_are_immutable(rig: Rig) -> None:
    with pytest.raises(ValueError):
        rig.R[0, 0, 0] = 1.0
    with pytest.raises(ValueError):
        rig[0].K[0, 0] = 1.0
    with pytest.raises(AttributeError):
        rig[0].name = "x"  # type: ignore[misc]


def test_rig_rejects_duplicate_names(rig: Rig) -> None:
    with pytest.raises(InputError, match="duplicate"):
        Rig((rig[0], rig[0]))


@pytest.mark.parametrize("field, kwargs", [
    ("K", {"K": np.eye(2)}),
    ("K", {"K": np.diag([-1.0, 1.0, 1.0])}),
    ("dist", {"dist": np.zeros(4)}),
    ("tvec", {"tvec": [0.0, np.nan, 0.0]}),
    ("size", {"size": (0, 480)}),
    ("name", {"name": "a/b"}),
    ("R", {"R": np.diag([1.0, 1.0, -1.0])}),
])
def test_camera_validates_its_fields(field: str, kwargs: dict) -> None:
    args = dict(name="A", size=(640, 480), K=np.eye(3), dist=np.zeros(5), rvec=np.zeros(3),
                tvec=np.zeros(3))
    args.update(kwargs)
    with pytest.raises(InputError, match=f"field '{field}'"):
        if "R" in args:
            del args["rvec"]
            Camera.from_rotation(**args)
        else:
            Camera(**args)


# ---------------------------------------------------------------- look_at / default_rig


def test_look_at_puts_target_on_the_optical_axis() -> None:
    eye, target = np.array([2500.0, -3000.0, 1700.0]), np.array([100.0, 200.0, 900.0])
    R, t = look_at(eye, target)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    x = R @ target + t
    np.testing.assert_allclose(x[:2], 0.0, atol=1e-9)
    assert x[2] == pytest.approx(np.linalg.norm(target - eye))
    np.testing.assert_allclose(R @ eye + t, 0.0, atol=1e-9)
    # World up is image up (negative camera y), and the image x axis is horizontal.
    assert (R @ np.array([0.0, 0.0, 1.0]))[1] < 0
    assert R[0, 2] == pytest.approx(0.0, abs=1e-15)
    cam = Camera.from_rotation("A", (640, 480), np.array(
        [[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]), np.zeros(5), R, t)
    np.testing.assert_allclose(cam.project(target), [319.5, 239.5], atol=1e-9)
    with pytest.raises(InputError, match="up"):
        look_at([0.0, 0.0, 3000.0], [0.0, 0.0, 0.0])


@pytest.mark.parametrize("n_cameras", [1, 3, 4, 7])
def test_default_rig_sees_the_whole_capture_volume(n_cameras: int) -> None:
    rig = default_rig(n_cameras)
    assert rig.names == tuple(f"C{i + 1}" for i in range(n_cameras))
    centers = rig.centers
    np.testing.assert_allclose(np.hypot(centers[:, 0], centers[:, 1]), 3500.0, rtol=1e-12)
    np.testing.assert_allclose(centers[:, 2], 1600.0, atol=1e-9)
    azimuths = np.sort(np.arctan2(centers[:, 1], centers[:, 0]))
    np.testing.assert_allclose(np.diff(azimuths), 2 * np.pi / n_cameras, atol=1e-9)
    assert np.all(rig.dist == 0)
    # A 1.8 m person anywhere within 1.5 m of the centre: the cylinder r = 1500 mm,
    # 0 <= z <= 1800 mm.  Its image is the convex hull of the images of its rims
    # (a pinhole camera maps convex sets in front of it to convex sets).
    a = np.linspace(0.0, 2.0 * np.pi, 2000, endpoint=False)
    rims = np.concatenate([np.column_stack([1500.0 * np.cos(a), 1500.0 * np.sin(a),
                                            np.full_like(a, z)]) for z in (0.0, 1800.0)])
    inside = np.random.default_rng(6).uniform([-1000, -1000, 0], [1000, 1000, 1800], (500, 3))
    X = np.concatenate([rims, inside])
    assert np.all(rig.depth(X) > 0)
    uv = rig.project(X)
    W, H = 640, 480
    assert np.all(uv[..., 0] >= 20) and np.all(uv[..., 0] <= W - 1 - 20)
    assert np.all(uv[..., 1] >= 20) and np.all(uv[..., 1] <= H - 1 - 20)
    # The target is at the image centre of every camera.
    centre = np.tile([319.5, 239.5], (n_cameras, 1))
    np.testing.assert_allclose(rig.project([0.0, 0.0, 900.0]), centre, atol=1e-9)


def test_default_rig_field_of_view() -> None:
    cam = default_rig(1, size=(800, 600), fov_deg=90.0)[0]
    assert cam.focal == pytest.approx((400.0, 400.0))
    assert cam.K[0, 2] == 399.5 and cam.K[1, 2] == 299.5


# ---------------------------------------------------------------- calibration.toml


@pytest.mark.parametrize("units", ["mm", "m"])
def test_calibration_round_trip_is_exact(rig: Rig, tmp_path: Path, units: str) -> None:
    path = tmp_path / "calibration.toml"
    save_calibration(rig, path, units=units)
    back = load_calibration(path)
    assert back.names == rig.names
    for name in ("K", "dist", "t", "R", "sizes"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rig, name))
    for a, b in zip(back, rig):
        np.testing.assert_array_equal(a.rvec, b.rvec)
    doc = tomllib.loads(path.read_text())
    assert doc["metadata"]["units"] == units
    scale = 1000.0 if units == "m" else 1.0
    np.testing.assert_allclose(np.array(doc["cam_2"]["translation"]) * scale, rig.t[2], rtol=1e-15)
    assert doc["cam_2"]["name"] == "cam2" and doc["cam_2"]["size"] == list(rig[2].size)


@settings(max_examples=200, deadline=None)
@given(t=st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=3, max_size=3),
       units=st.sampled_from(["mm", "m"]))
def test_any_translation_round_trips_exactly(t: list[float], units: str) -> None:
    cam = Camera("A", (640, 480), np.eye(3), np.zeros(5), np.zeros(3), t)
    text = format_calibration(Rig((cam,)), units=units)
    back = parse_calibration(tomllib.loads(text, parse_float=Decimal), check=False)  # any t, even implausible
    np.testing.assert_array_equal(back.t[0], cam.tvec)
    assert np.array_equal(np.signbit(back.t[0]), np.signbit(cam.tvec))  # even -0.0


def test_plain_float_documents_parse_too(rig: Rig) -> None:
    back = parse_calibration(tomllib.loads(format_calibration(rig)))
    np.testing.assert_array_equal(back.t, rig.t)
    np.testing.assert_array_equal(back.K, rig.K)


def test_calibration_text_is_stable(rig: Rig, tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    save_calibration(rig, path, units="m")
    assert format_calibration(load_calibration(path), units="m") == path.read_text()


ANIPOSE_EXAMPLE = """\
[cam_0]
name = "A"
size = [ 1280, 1024,]
matrix = [ [ 1578.3, 0.0, 639.5,], [ 0.0, 1578.3, 511.5,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.22, 0.1, 0.0, 0.0, 0.0,]
rotation = [ 1.5707963267948966, 0.0, 0.0,]
translation = [ 10.5, -20, 3000.25,]
fisheye = false

[cam_1]
name = "B"
size = [ 1280, 1024,]
matrix = [ [ 1600, 0, 640,], [ 0, 1601, 512,], [ 0, 0, 1,],]
distortions = [ 0.01, 0, 0.001, -0.001, 0,]
rotation = [ 1.2, -0.3, 0.4,]
translation = [ -100.0, 50.0, 4000.0,]
fisheye = false

[metadata]
adjusted = false
error = 0.5412
"""


def test_load_aniposelib_example(tmp_path: Path) -> None:
    path = tmp_path / "calibration.toml"
    path.write_text(ANIPOSE_EXAMPLE)
    rig = load_calibration(path)
    assert rig.names == ("A", "B")
    np.testing.assert_array_equal(rig.sizes, [[1280, 1024], [1280, 1024]])
    np.testing.assert_array_equal(rig.K[1], [[1600, 0, 640], [0, 1601, 512], [0, 0, 1]])
    np.testing.assert_array_equal(rig.dist[0], [-0.22, 0.1, 0, 0, 0])
    np.testing.assert_array_equal(rig.t[0], [10.5, -20.0, 3000.25])  # no units => mm
    np.testing.assert_allclose(rig.R[0], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)


def test_metres_are_converted_to_mm(tmp_path: Path) -> None:
    path = tmp_path / "calibration.toml"
    path.write_text(ANIPOSE_EXAMPLE.replace("adjusted = false", 'units = "m"'))
    rig = load_calibration(path, check=False)  # a rig in mm read as metres: km apart (refused when checked)
    np.testing.assert_array_equal(rig.t[0], [10500.0, -20000.0, 3000250.0])
    np.testing.assert_array_equal(rig.t[1], [-100000.0, 50000.0, 4000000.0])


def test_cameras_are_ordered_by_table_index(tmp_path: Path) -> None:
    cam0, cam1 = ANIPOSE_EXAMPLE.split("[cam_1]")
    cam1, meta = cam1.split("[metadata]")
    path = tmp_path / "c.toml"
    path.write_text("[cam_10]" + cam1 + cam0.replace("[cam_0]", "[cam_2]"))
    assert load_calibration(path).names == ("A", "B")


BAD_CASES = {
    # id: (old text, new text, camera named in the message, field named in the message)
    "missing matrix": ('matrix = [ [ 1578.3', 'matrx = [ [ 1578.3', "'A'", "cam_0.matrix"),
    "matrix 2x3": ("[ 0.0, 0.0, 1.0,],]", "]", "'A'", "cam_0.matrix"),
    "matrix ragged": ("[ 0.0, 0.0, 1.0,],]", "[ 0.0, 1.0,],]", "'A'", "cam_0.matrix"),
    "matrix text": ("1578.3, 0.0, 639.5", '1578.3, "0", 639.5', "'A'", "cam_0.matrix"),
    "matrix zero focal": ("[ 1578.3, 0.0, 639.5,]", "[ 0.0, 0.0, 639.5,]", "'A'", "cam_0.matrix"),
    "distortions short": ("-0.22, 0.1, 0.0, 0.0, 0.0,", "-0.22, 0.1, 0.0, 0.0,", "'A'",
                          "cam_0.distortions"),
    "distortions nan": ("-0.22, 0.1,", "nan, 0.1,", "'A'", "cam_0.distortions"),
    "distortions bool": ("-0.22, 0.1,", "true, 0.1,", "'A'", "cam_0.distortions"),
    "rotation scalar": ("rotation = [ 1.2, -0.3, 0.4,]", "rotation = 1.2", "'B'", "cam_1.rotation"),
    "translation inf": ("[ -100.0, 50.0,", "[ -inf, 50.0,", "'B'", "cam_1.translation"),
    "missing translation": ("translation = [ -100.0, 50.0, 4000.0,]", "", "'B'",
                            "cam_1.translation"),
    "size zero": ("size = [ 1280, 1024,]\nmatrix = [ [ 1600",
                  "size = [ 0, 1024,]\nmatrix = [ [ 1600", "'B'", "cam_1.size"),
    "size float": ("size = [ 1280, 1024,]\nmatrix = [ [ 1600",
                   "size = [ 1280.5, 1024,]\nmatrix = [ [ 1600", "'B'", "cam_1.size"),
    "size three": ("size = [ 1280, 1024,]\nmatrix = [ [ 1600",
                   "size = [ 1280, 1024, 3]\nmatrix = [ [ 1600", "'B'", "cam_1.size"),
    "name missing": ('name = "B"', "", "'cam_1'", "cam_1.name"),
    "name number": ('name = "B"', "name = 2", "'cam_1'", "cam_1.name"),
    "duplicate name": ('name = "B"', 'name = "A"', "'A'", "cam_1.name"),
    "fisheye": ("fisheye = false\n\n[cam_1]", "fisheye = true\n\n[cam_1]", "'A'", "cam_0.fisheye"),
    "bad units": ("adjusted = false", 'units = "cm"', None, "metadata.units"),
    "units list": ("adjusted = false", 'units = ["m"]', None, "metadata.units"),
    "not toml": ('name = "B"', 'name = "B', None, None),
}


@pytest.mark.parametrize("case", BAD_CASES, ids=list(BAD_CASES))
def test_malformed_calibration_names_file_camera_and_field(tmp_path: Path, case: str) -> None:
    old, new, camera, field = BAD_CASES[case]
    assert old in ANIPOSE_EXAMPLE
    path = tmp_path / "calibration.toml"
    path.write_text(ANIPOSE_EXAMPLE.replace(old, new, 1))
    with pytest.raises(InputError) as info:
        load_calibration(path)
    message = str(info.value)
    assert str(path) in message
    if camera is not None:
        assert f"camera {camera}" in message
    if field is not None:
        assert f"field '{field}'" in message


def test_calibration_without_cameras_or_file(tmp_path: Path) -> None:
    path = tmp_path / "calibration.toml"
    path.write_text('[metadata]\nunits = "mm"\n')
    with pytest.raises(InputError, match="no camera tables"):
        load_calibration(path)
    with pytest.raises(InputError, match="cannot read"):
        load_calibration(tmp_path / "missing.toml")
    with pytest.raises(InputError, match="units"):
        save_calibration(default_rig(1), path, units="cm")


# ---------------------------------------------------------------- EasyMocap


def write_easymocap(rig: Rig, folder: Path, *, sizes: bool = True, rot: bool = True,
                    rvec: bool = True, skip: str | None = None, scale: float = 1e-3) -> tuple[Path, Path]:
    """intri.yml / extri.yml in EasyMocap's layout, written with cv2.FileStorage (T in m: mm × ``scale``)."""
    intri, extri = folder / "intri.yml", folder / "extri.yml"
    for path, part in ((intri, "intri"), (extri, "extri")):
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        fs.startWriteStruct("names", cv2.FileNode_SEQ)
        for cam in rig:
            fs.write("", cam.name)
        fs.endWriteStruct()
        for cam in rig:
            entries = ({f"K_{cam.name}": cam.K, f"dist_{cam.name}": cam.dist[None]}
                       if part == "intri" else {f"T_{cam.name}": cam.tvec[:, None] * scale})
            if part == "extri" and rvec:
                entries[f"R_{cam.name}"] = cam.rvec[:, None]
            if part == "extri" and rot:
                entries[f"Rot_{cam.name}"] = cam.R
            for key, value in entries.items():
                if key != skip:
                    fs.write(key, np.ascontiguousarray(value))
            if part == "intri" and sizes:
                fs.write(f"W_{cam.name}", int(cam.size[0]))
                fs.write(f"H_{cam.name}", int(cam.size[1]))
        fs.release()
    return intri, extri


def assert_same_rig(a: Rig, b: Rig) -> None:
    assert a.names == b.names
    np.testing.assert_array_equal(a.sizes, b.sizes)
    np.testing.assert_array_equal(a.K, b.K)
    np.testing.assert_array_equal(a.dist, b.dist)
    np.testing.assert_allclose(a.R, b.R, atol=1e-12)
    np.testing.assert_allclose(a.t, b.t, rtol=1e-14, atol=1e-9)
    X = np.random.default_rng(8).uniform(-1000, 1000, (30, 3))
    np.testing.assert_allclose(a.project(X), b.project(X), atol=1e-6)


def test_easymocap_round_trip(rig: Rig, tmp_path: Path) -> None:
    intri, extri = write_easymocap(rig, tmp_path)
    assert_same_rig(load_easymocap(intri, extri), rig)


@pytest.mark.parametrize("which", ["only Rot", "only R"])
def test_easymocap_either_rotation(rig: Rig, tmp_path: Path, which: str) -> None:
    intri, extri = write_easymocap(rig, tmp_path, rot=which == "only R", rvec=which == "only Rot")
    assert_same_rig(load_easymocap(intri, extri), rig)


def test_easymocap_size_argument(rig: Rig, tmp_path: Path) -> None:
    intri, extri = write_easymocap(rig, tmp_path, sizes=False)
    with pytest.raises(InputError, match="pass size"):
        load_easymocap(intri, extri)
    loaded = load_easymocap(intri, extri, size=(640, 480), check=False)  # principal points outside 640x480
    np.testing.assert_array_equal(loaded.sizes, np.tile([640, 480], (5, 1)))
    per_camera = {cam.name: cam.size for cam in rig}
    assert_same_rig(load_easymocap(intri, extri, size=per_camera), rig)
    del per_camera["cam3"]
    with pytest.raises(InputError, match="camera 'cam3'"):
        load_easymocap(intri, extri, size=per_camera)


def test_easymocap_units_mm(rig: Rig, tmp_path: Path) -> None:
    intri, extri = write_easymocap(rig, tmp_path)
    np.testing.assert_allclose(load_easymocap(intri, extri, units="mm", check=False).t, rig.t / 1000.0,
                               rtol=1e-15)


EASYMOCAP_LITERAL_INTRI = """%YAML:1.0\r
---\r
names:\r
  - "1"\r
  - "2"\r
K_1: !!opencv-matrix\r
  rows: 3\r
  cols: 3\r
  dt: d\r
  data: [1000.000000, 0.000000, 511.500000, 0.000000, 1001.000000, 383.500000,\r
    0.000000, 0.000000, 1.000000]\r
dist_1: !!opencv-matrix\r
  rows: 1\r
  cols: 5\r
  dt: d\r
  data: [0.010000, -0.020000, 0.000000, 0.000000, 0.000000]\r
K_2: !!opencv-matrix\r
  rows: 3\r
  cols: 3\r
  dt: d\r
  data: [900.000000, 0.000000, 512.000000, 0.000000, 900.000000, 384.000000,\r
    0.000000, 0.000000, 1.000000]\r
dist_2: !!opencv-matrix\r
  rows: 1\r
  cols: 4\r
  dt: d\r
  data: [0.000000, 0.000000, 0.001000, 0.000000]\r
"""

EASYMOCAP_LITERAL_EXTRI = """%YAML:1.0\r
---\r
names:\r
  - "1"\r
  - "2"\r
R_1: !!opencv-matrix\r
  rows: 3\r
  cols: 1\r
  dt: d\r
  data: [0.000000, 0.000000, 0.000000]\r
Rot_1: !!opencv-matrix\r
  rows: 3\r
  cols: 3\r
  dt: d\r
  data: [1.000000, 0.000000, 0.000000, 0.000000, 1.000000, 0.000000, 0.000000, 0.000000, 1.000000]\r
T_1: !!opencv-matrix\r
  rows: 3\r
  cols: 1\r
  dt: d\r
  data: [0.100000, -0.200000, 3.500000]\r
R_2: !!opencv-matrix\r
  rows: 3\r
  cols: 1\r
  dt: d\r
  data: [0.000000, 1.570796, 0.000000]\r
T_2: !!opencv-matrix\r
  rows: 3\r
  cols: 1\r
  dt: d\r
  data: [0.000000, 0.000000, 4.000000]\r
"""


def test_easymocap_literal_files(tmp_path: Path) -> None:
    intri, extri = tmp_path / "intri.yml", tmp_path / "extri.yml"
    intri.write_bytes(EASYMOCAP_LITERAL_INTRI.encode())
    extri.write_bytes(EASYMOCAP_LITERAL_EXTRI.encode())
    rig = load_easymocap(intri, extri, size=(1024, 768))
    assert rig.names == ("1", "2")
    np.testing.assert_array_equal(rig.K[0], [[1000, 0, 511.5], [0, 1001, 383.5], [0, 0, 1]])
    np.testing.assert_array_equal(rig.dist[1], [0, 0, 0.001, 0, 0])  # 1x4 => k3 = 0
    np.testing.assert_allclose(rig.t, [[100, -200, 3500], [0, 0, 4000]], rtol=1e-15)
    np.testing.assert_allclose(rig.R[1], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-6)


@pytest.mark.parametrize("problem, field, in_file", [
    ("missing K", "K_cam2", "intri"),
    ("missing dist", "dist_cam2", "intri"),
    ("missing T", "T_cam2", "extri"),
    ("missing rotation", "R_cam2", "extri"),
    ("inconsistent rotation", "R_cam2", "extri"),
])
def test_easymocap_errors_name_file_camera_and_field(rig: Rig, tmp_path: Path, problem: str,
                                                     field: str, in_file: str) -> None:
    if problem == "missing rotation":
        intri, extri = write_easymocap(rig, tmp_path, rot=False, skip="R_cam2")
    elif problem == "inconsistent rotation":
        other = Camera(rig[2].name, rig[2].size, rig[2].K, rig[2].dist, rig[2].rvec + 0.01,
                       rig[2].tvec)
        intri, extri = write_easymocap(Rig((rig[0], rig[1], other)), tmp_path, rot=False)
        fs = cv2.FileStorage(str(extri), cv2.FILE_STORAGE_APPEND)
        for cam in (rig[0], rig[1], rig[2]):
            fs.write(f"Rot_{cam.name}", cam.R)
        fs.release()
    else:
        intri, extri = write_easymocap(rig, tmp_path, skip=field)
    with pytest.raises(InputError) as info:
        load_easymocap(intri, extri)
    message = str(info.value)
    assert str(intri if in_file == "intri" else extri) in message
    assert "camera 'cam2'" in message and f"field '{field}'" in message


def test_easymocap_bad_files(tmp_path: Path) -> None:
    bad = tmp_path / "intri.yml"
    bad.write_text("%YAML:1.0\n---\na: [1, 2\nb: {")
    with pytest.raises(InputError, match="intri.yml"):
        load_easymocap(bad, bad)
    with pytest.raises(InputError, match="file not found"):
        load_easymocap(tmp_path / "none.yml", bad)
    empty = tmp_path / "empty.yml"
    empty.write_text("%YAML:1.0\n---\nx: 1\n")
    with pytest.raises(InputError, match="field 'names'"):
        load_easymocap(empty, empty)



# ---------------------------------------------------------------- plausibility


def _cal_text(rig: Rig, units: str | None) -> str:
    """calibration.toml of a rig whose translations are written in ``units`` (None: metres, no [metadata])."""
    text = format_calibration(rig, units="m" if units is None else units)
    return text.replace('[metadata]\nunits = "m"\n', "") if units is None else text


def test_real_looking_rigs_are_plausible(real_static: Path, rig: Rig, tmp_path: Path) -> None:
    """The shared real recording's calibration, default rigs, a HumanEva-I camera and random rigs: no finding."""
    import warnings

    from markerless.io.humaneva import parse_cal
    from test_humaneva import CAL_TEXT

    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        real = load_calibration(real_static / "calibration.toml")
        (tmp_path / "anipose.toml").write_text(ANIPOSE_EXAMPLE)
        rigs = [real, rig, load_calibration(tmp_path / "anipose.toml"), Rig((parse_cal(CAL_TEXT, "C1", (640, 480)),)),
                *(default_rig(n) for n in (1, 2, 4, 7)), default_rig(2, size=(64, 48))]
    for r in rigs:
        assert rig_findings(r) == [], r.names


def test_metres_without_units_are_refused_naming_the_cause(real_static: Path, tmp_path: Path) -> None:
    """The real rig written in metres: refused without [metadata] units, or with units = "mm"; read with "m"."""
    real = load_calibration(real_static / "calibration.toml")
    path = tmp_path / "calibration.toml"
    path.write_text(_cal_text(real, None))
    with pytest.raises(InputError) as err:
        load_calibration(path)
    assert str(err.value) == (f"{path}, field 'metadata.units': the cameras lie within 6.69 mm of each other "
                              "(cam02 to cam04); a rig that sees a whole person spans metres: looks like metres: "
                              'add [metadata] units = "m"')
    path.write_text(_cal_text(real, "m").replace('units = "m"', 'units = "mm"'))
    with pytest.raises(InputError, match='looks like metres, but \\[metadata\\] says units = "mm"'):
        load_calibration(path)
    path.write_text(_cal_text(real, "m"))
    np.testing.assert_allclose(load_calibration(path).t, real.t, rtol=1e-12)
    # ... and millimetres said to be metres: kilometres apart
    path.write_text(_cal_text(real, "mm").replace('units = "mm"', 'units = "m"'))
    with pytest.raises(InputError, match='6.69 km of each other .*looks like millimetres, but .* units = "m"'):
        load_calibration(path)


def _with_camera(rig: Rig, i: int, **change) -> Rig:
    cam = rig[i]
    values = dict(name=cam.name, size=cam.size, K=cam.K, dist=cam.dist, rvec=cam.rvec, tvec=cam.tvec) | change
    return Rig(tuple(Camera(**values) if v == i else c for v, c in enumerate(rig)))


def _K(fx: float, cx: float, cy: float, fy: float | None = None) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fx if fy is None else fy, cy], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("change, fatal, words", [
    (dict(K=_K(1500.0, 959.5, 539.5)), True,
     "principal point (959.5, 539.5) lies outside the 640x480 image; was the camera calibrated at another "
     "resolution (about 1920x1080)?"),
    (dict(K=_K(8.0, 319.5, 239.5)), True, "fx = 8 px gives the 640 px wide image a 177° field of view; a focal "
                                          "length in mm"),
    (dict(K=_K(1.2, 0.5, 0.4)), True, "K = [[1.2, 0, 0.5], [0, 1.2, 0.4], [0, 0, 1]] looks normalised"),
    (dict(K=_K(80.0, 319.5, 239.5)), False, "a 152° field of view"),
    (dict(K=_K(20000.0, 319.5, 239.5)), False, "a 1.8° field of view"),
    (dict(K=_K(417.0, 500.0, 239.5)), False, "principal point (500.0, 239.5) is far from the centre"),
    (dict(K=_K(417.0, 319.5, 239.5, fy=520.0)), False, "differ by 25%"),
])
def test_implausible_intrinsics(change: dict, fatal: bool, words: str, tmp_path: Path) -> None:
    """Principal point and focal lengths against the image size: an error where impossible, else a warning."""
    rig = _with_camera(default_rig(3), 1, **change)
    finding, = rig_findings(rig)
    assert (finding.fatal, finding.camera, finding.entry) == (fatal, "C2", "matrix") and words in finding.message
    path = tmp_path / "calibration.toml"
    path.write_text(format_calibration(rig))
    if fatal:
        with pytest.raises(InputError, match=f"^{path}, camera 'C2', field 'cam_1.matrix': "):
            load_calibration(path)
    else:
        with pytest.warns(InputWarning, match=f"^{path}, camera 'C2', field 'cam_1.matrix': ") as caught:
            assert load_calibration(path).names == ("C1", "C2", "C3")
        assert len(caught) == 1


def test_unusual_rig_spans_warn(tmp_path: Path) -> None:
    """A stereo pair 12 cm apart, or a rig 300 m wide, is unusual (a warning); 2 cameras at one point are refused."""
    rig = default_rig(2)
    near = _with_camera(rig, 1, rvec=rig[0].rvec, tvec=rig[0].tvec + [120.0, 0.0, 0.0])
    far = Rig(tuple(_with_camera(rig, v, tvec=rig[v].tvec * 60).cameras[v] for v in range(2)))
    same = _with_camera(rig, 1, rvec=rig[0].rvec, tvec=rig[0].tvec)
    (warn_near,), (warn_far,), (error,) = rig_findings(near), rig_findings(far), rig_findings(same)
    assert not warn_near.fatal and warn_near.message.startswith("the cameras lie within 120 mm of each other (C1 to C2)")
    assert not warn_far.fatal and "420 m of each other" in warn_far.message and warn_far.cause == "millimetres"
    assert error.fatal and error.message.startswith("the cameras lie within 0 mm") and error.cause == "metres"
    one = Rig((Camera("C1", (640, 480), rig[0].K, np.zeros(5), np.zeros(3), np.zeros(3)),))
    assert rig_findings(one) == []  # one camera at the origin: the world is its frame
    path = tmp_path / "calibration.toml"
    path.write_text(format_calibration(near))
    with pytest.warns(InputWarning, match="field 'metadata.units': the cameras lie within 120 mm"):
        load_calibration(path)


def test_easymocap_in_millimetres_is_refused(rig: Rig, tmp_path: Path) -> None:
    intri, extri = write_easymocap(rig, tmp_path, scale=1.0)  # T in mm, where EasyMocap writes metres
    with pytest.raises(InputError, match=f"^{extri}, field 'T_\\*': the cameras lie within .* km .*load with "
                                         'units="mm"'):
        load_easymocap(intri, extri)
    assert_same_rig(load_easymocap(intri, extri, units="mm"), rig)
