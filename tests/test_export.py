"""Tests of markerless.export: BVH, TRC and C3D files of tracked motion.

The synthetic "run" is the default body model with a non-default subject (other
lengths and offsets), posed in varied states (angles spread over the joint
limits) on a walking root that turns more than a full circle. Every format is
read back — the BVH also with an independent reader (bvhio) — and must
reproduce the model's 15 joints.
"""

from __future__ import annotations

import tomllib
import warnings
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from markerless.body import joint_positions, load_preset
from markerless.body.model import parse_preset
from markerless.errors import InputError
from markerless.export import (
    EULER_ORDERS,
    bvh_joints,
    bvh_names,
    export_run,
    joint_sites,
    model_motion,
    write_model_bvh,
)
from markerless.io.bvh import read_bvh
from markerless.io.c3d import read_c3d, write_c3d
from markerless.io.run import load_run
from markerless.io.trc import format_trc, read_trc, write_trc
from markerless.io.units import UNIT_MM, WORLD_TO_Y_UP, axes_matrix
from markerless.joints import JOINT_INDEX, JOINT_NAMES
from markerless.mocap import BVH_TO_WORLD

F = 9
FPS = 60.0


def _subject():
    """The default model with a fitted-looking subject: other lengths and offsets."""
    base = load_preset("default")
    scale = np.linspace(0.9, 1.12, base.K)
    offsets = base.offsets + np.array([6.0, -4.0, 9.0])
    return base.with_sizes(lengths=np.array([p.length for p in base.parts]) * scale,
                           offsets=offsets, radius_scale=1.05)


def _states(model, n_frames=F, seed=3):
    """(F, D) varied states within the limits, a walking root turning 450 degrees."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi)
    states = rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), size=(n_frames, model.D))
    turn = np.linspace(0.0, 2.5 * np.pi, n_frames)
    states[:, model.dof_index("root_tx")] = 1200.0 * np.cos(turn)
    states[:, model.dof_index("root_ty")] = 1200.0 * np.sin(turn)
    states[:, model.dof_index("root_tz")] = 930.0 + 15.0 * np.sin(3 * turn)
    states[:, model.dof_index("root_yaw")] = turn + np.pi / 2
    return states


@pytest.fixture(scope="module")
def subject():
    return _subject()


@pytest.fixture(scope="module")
def states(subject):
    return _states(subject)


@pytest.fixture(scope="module")
def joints(subject, states):
    return joint_positions(subject, states)                              # (F, 15, 3)


# --------------------------------------------------------------------------- BVH


CASES = [("cm", False), ("cm", True), ("m", False), ("m", True), ("mm", True)]
DEPTH_FIRST = ["Hips", "Head", "LeftArm", "LeftForeArm", "RightArm", "RightForeArm",
               "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot"]
"""The default model's BVH joints, as the file lists them (depth first)."""


@pytest.mark.parametrize("units,y_up", CASES)
def test_bvh_round_trip_with_project_reader(tmp_path, subject, states, joints, units, y_up):
    path = tmp_path / "walk.bvh"
    write_model_bvh(path, subject, states, FPS, units=units, y_up=y_up)
    motion = read_bvh(path)
    assert motion.n_frames == F
    assert motion.frame_time == 1.0 / FPS
    assert motion.skeleton.names == DEPTH_FIRST
    assert motion.skeleton.channels[0] == (
        "Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    assert all(c == ("Zrotation", "Xrotation", "Yrotation") for c in motion.skeleton.channels[1:])
    err = np.linalg.norm(bvh_joints(motion, subject, units=units, y_up=y_up) - joints, axis=-1)
    assert err.max() < 0.01                                              # mm (goal: < 1 mm)


def _bvhio_joints(path, model):
    """The 15 joints by bvhio's own forward kinematics, in file units and axes (F, 15, 3).

    bvhio keeps End Sites out of its joint hierarchy and turns each joint's frame
    so that the bone points along its local +y; a leaf's End Site is therefore at
    local (0, |End Site|, 0).
    """
    bvhio = pytest.importorskip("bvhio")
    glm = pytest.importorskip("glm")
    container = bvhio.readAsBvh(str(path))
    root = bvhio.readAsHierarchy(str(path))
    ends = {j.Name: glm.length(j.EndSite) for j, _, _ in container.Root.layout() if not j.Children}
    by_name = {j.Name: j for j, _, _ in root.layout()}
    names = bvh_names(model)
    parts, at_end = joint_sites(model)
    out = np.empty((container.FrameCount, len(parts), 3))
    for f in range(container.FrameCount):
        root.loadPose(f)
        for i, (k, end) in enumerate(zip(parts, at_end)):
            joint = by_name[names[k]]
            point = joint.pointToWorld(glm.vec3(0.0, ends[names[k]], 0.0)) if end else joint.PositionWorld
            out[f, i] = tuple(point)
    return container, [j.Name for j, _, _ in root.layout()], out


@pytest.mark.parametrize("units,y_up", CASES)
def test_bvh_round_trip_with_bvhio(tmp_path, subject, states, joints, units, y_up):
    path = tmp_path / "walk.bvh"
    write_model_bvh(path, subject, states, FPS, units=units, y_up=y_up)
    container, names, points = _bvhio_joints(path, subject)
    assert container.FrameCount == F
    assert container.FrameTime == pytest.approx(1.0 / FPS, rel=1e-12)
    assert names == DEPTH_FIRST
    world = (points * UNIT_MM[units]) @ axes_matrix(y_up)               # undo units and axes
    err = np.linalg.norm(world - joints, axis=-1)
    assert err.max() < 0.01                                              # mm; bvhio is float32


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_every_euler_order_reproduces_the_joints(subject, states, joints, order):
    motion = model_motion(subject, states, FPS, units="cm", y_up=True, order=order)
    assert motion.skeleton.channels[1] == tuple(f"{a}rotation" for a in order)
    err = np.linalg.norm(bvh_joints(motion, subject, units="cm", y_up=True) - joints, axis=-1)
    assert err.max() < 1e-6


def test_y_up_rest_pose_stands_along_y(subject):
    rest = subject.rest_state()[None]
    up = model_motion(subject, rest, FPS, units="cm", y_up=True).skeleton
    flat = model_motion(subject, rest, FPS, units="cm", y_up=False).skeleton
    head, foot = up.index("Head"), up.index("LeftFoot")
    torso_length = subject.parts[0].length
    np.testing.assert_allclose(up.offsets[head], [0.0, torso_length / 10, 0.0], atol=1e-12)
    np.testing.assert_allclose(flat.offsets[head], [0.0, 0.0, torso_length / 10], atol=1e-12)
    assert up.offsets[foot][1] < 0 and flat.offsets[foot][2] < 0  # the ankle is below the knee
    left_arm = up.offsets[up.index("LeftArm")]
    assert left_arm[2] < 0                                               # the left side is -z
    # The change of axes is the inverse of the one markerless.mocap reads y-up BVH with.
    np.testing.assert_allclose(WORLD_TO_Y_UP, BVH_TO_WORLD.T)


def test_root_yaw_is_unwrapped(subject):
    """A subject turning 450 degrees upright: the root's Z angle is the yaw, no 360 jumps."""
    states = np.tile(subject.rest_state(), (F, 1))
    yaw = np.linspace(0.0, 2.5 * np.pi, F)
    states[:, subject.dof_index("root_yaw")] = yaw
    motion = model_motion(subject, states, FPS, units="cm", y_up=False, order="ZXY")
    z = motion.values[:, motion.skeleton.column("Hips", "Zrotation")]
    np.testing.assert_allclose(z, np.rad2deg(yaw), atol=1e-9)
    y_axis = model_motion(subject, states, FPS, y_up=True, order="ZXY")
    yaw_up = y_axis.values[:, y_axis.skeleton.column("Hips", "Yrotation")]
    np.testing.assert_allclose(yaw_up, np.rad2deg(yaw), atol=1e-9)       # about +y when y is up


def test_joint_sites_of_the_default_model(subject):
    parts, at_end = joint_sites(subject)
    names = bvh_names(subject)
    site = {j: (names[k], bool(e)) for j, k, e in zip(JOINT_NAMES, parts, at_end)}
    assert site["pelvis"] == ("Hips", False)
    assert site["neck"] == ("Head", False)                               # the torso's tip
    assert site["head"] == ("Head", True)
    assert site["l_shoulder"] == ("LeftArm", False)
    assert site["l_elbow"] == ("LeftForeArm", False)
    assert site["l_wrist"] == ("LeftForeArm", True)
    assert site["r_knee"] == ("RightLeg", False)
    assert site["r_ankle"] == ("RightFoot", False)                       # the foot starts at the ankle
    assert bvh_names(subject, {}) == list(subject.part_names)


def test_parts_not_listed_depth_first(tmp_path):
    """A model whose parts are not in depth-first order is written depth first."""
    data = tomllib.loads(resources.files("markerless.presets").joinpath("default.toml").read_text())
    parts = {p["name"]: p for p in data["parts"]}
    order = ["torso", "head", "l_uarm", "r_uarm", "l_thigh", "r_thigh",
             "l_larm", "r_larm", "l_shin", "r_shin", "l_foot", "r_foot"]
    data["parts"] = [parts[n] for n in order]
    model = parse_preset(data)
    states = _states(model, n_frames=4, seed=8)
    path = tmp_path / "reordered.bvh"
    write_model_bvh(path, model, states, 30.0, units="cm", y_up=True)
    motion = read_bvh(path)
    assert motion.skeleton.names == DEPTH_FIRST
    err = np.abs(bvh_joints(motion, model, units="cm", y_up=True) - joint_positions(model, states))
    assert err.max() < 0.01


def test_bvh_bad_input(subject, states):
    with pytest.raises(InputError, match="states"):
        model_motion(subject, states[:, :-1], FPS)
    with pytest.raises(InputError, match="Euler order"):
        model_motion(subject, states, FPS, order="XYX")
    with pytest.raises(InputError, match="units"):
        model_motion(subject, states, FPS, units="inch")
    with pytest.raises(InputError, match="frame rate"):
        model_motion(subject, states, 0.0)
    with pytest.raises(ValueError, match="single words"):
        bvh_names(subject, {"torso": "Left Hip"})


# --------------------------------------------------------------------------- TRC


@pytest.mark.parametrize("units,y_up", [("mm", True), ("m", True), ("cm", False), ("mm", False)])
def test_trc_round_trip(tmp_path, joints, units, y_up):
    path = tmp_path / "markers.trc"
    frames = np.arange(F) + 20
    write_trc(path, joints, 50.0, units=units, y_up=y_up, frames=frames)
    trc = read_trc(path, y_up=y_up)
    assert trc.names == JOINT_NAMES
    assert trc.rate == 50.0 and trc.units == units
    np.testing.assert_array_equal(trc.frames, frames)
    np.testing.assert_allclose(trc.times, frames / 50.0, atol=1e-8)
    assert np.abs(trc.points - joints).max() < 0.01                     # mm


def test_trc_layout_is_opensims(joints):
    text = format_trc(joints, 60.0, units="mm", y_up=True, frames=np.arange(F) + 5,
                      filename="walk.trc")
    lines = text.split("\n")
    assert lines[0] == "PathFileType\t4\t(X/Y/Z)\twalk.trc"
    assert lines[1].split("\t") == ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units",
                                    "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames"]
    assert lines[2].split("\t") == ["60.0", "60.0", str(F), "15", "mm", "60.0", "6", str(F)]
    assert lines[3] == "Frame#\tTime\t" + "".join(f"{n}\t\t\t" for n in JOINT_NAMES)
    assert lines[4].split("\t")[:5] == ["", "", "X1", "Y1", "Z1"]
    assert lines[4].split("\t")[-1] == "Z15"
    assert lines[5] == ""
    row = lines[6].split("\t")
    assert row[0] == "6" and float(row[1]) == pytest.approx(5 / 60.0, abs=1e-8)
    assert len(row) == 2 + 45
    pelvis = joints[0, JOINT_INDEX["pelvis"]]
    # y up: file Y is the world's height, file Z the world's -y (OpenSim: z to the right).
    np.testing.assert_allclose([float(v) for v in row[2:5]],
                               [pelvis[0], pelvis[2], -pelvis[1]], atol=1e-5)


def test_trc_missing_markers_are_blank(tmp_path, joints):
    gappy = joints.copy()
    gappy[2, JOINT_INDEX["l_wrist"]] = np.nan
    gappy[4, -1] = np.nan                                                # the last column
    path = tmp_path / "gaps.trc"
    write_trc(path, gappy, FPS)
    row = path.read_text().split("\n")[6 + 4].split("\t")
    assert row[-3:] == ["", "", ""]
    trc = read_trc(path)
    np.testing.assert_array_equal(np.isnan(trc.points), np.isnan(gappy))
    ok = ~np.isnan(gappy)
    assert np.abs(trc.points[ok] - gappy[ok]).max() < 0.01


def test_trc_reader_names_the_line(tmp_path, joints):
    good = format_trc(joints, FPS).split("\n")
    bad_keys = good.copy()
    bad_keys[1] = bad_keys[1].replace("Units", "Unit")
    short_row = good.copy()
    short_row[8] = "\t".join(short_row[8].split("\t")[:-3])
    wrong_count = good.copy()
    wrong_count[2] = wrong_count[2].replace(f"\t{F}\t", f"\t{F + 1}\t", 1)
    for lines, where in ((bad_keys, "line 2"), (short_row, "line 9"), (wrong_count, "NumFrames")):
        path = tmp_path / "bad.trc"
        path.write_text("\n".join(lines))
        with pytest.raises(InputError, match=where):
            read_trc(path)
    with pytest.raises(InputError, match="cannot read"):
        read_trc(tmp_path / "absent.trc")


# --------------------------------------------------------------------------- C3D


def test_c3d_round_trip(tmp_path, joints):
    pytest.importorskip("c3d")
    gappy = joints.copy()
    gappy[3, JOINT_INDEX["head"]] = np.nan
    path = tmp_path / "points.c3d"
    write_c3d(path, gappy, FPS, first_frame=12)
    data = read_c3d(path)
    assert data.names == JOINT_NAMES
    assert data.rate == FPS and data.first_frame == 12
    assert data.points.shape == (F, 15, 3)
    np.testing.assert_array_equal(np.isnan(data.points), np.isnan(gappy))
    ok = ~np.isnan(gappy)
    assert np.abs(data.points[ok] - gappy[ok]).max() < 0.01             # float32 storage


def test_c3d_residuals_round_trip(tmp_path, joints):
    """Residuals (the tracker's joint spread) in steps of |POINT:SCALE|: 1 mm up to 255 mm, coarser beyond."""
    pytest.importorskip("c3d")
    rng = np.random.default_rng(0)
    small = rng.uniform(0.2, 200.0, joints.shape[:2])
    small[0, 0], small[0, 1] = 0.0, np.nan  # no residual
    gappy = joints.copy()
    gappy[2, 3] = np.nan  # an invalid point: residual -1 in the file, NaN back
    path = tmp_path / "r.c3d"
    write_c3d(path, gappy, FPS, residuals=small)
    data = read_c3d(path)
    want = np.where(small > 0, np.maximum(np.rint(small), 1.0), 0.0)
    want[0, 1], want[2, 3] = 0.0, np.nan
    np.testing.assert_array_equal(data.residuals, want)
    large = small * 4  # up to 800 mm: steps of 800 / 255 mm
    write_c3d(path, joints, FPS, residuals=np.nan_to_num(large))
    got = read_c3d(path).residuals
    assert np.abs(got - np.nan_to_num(large)).max() <= 0.5 * np.nanmax(large) / 255 + 1e-3
    assert (read_c3d(tmp_path / "r.c3d").residuals >= 0).all()
    with pytest.raises(InputError, match="residuals"):
        write_c3d(path, joints, FPS, residuals=-np.ones(joints.shape[:2]))


def test_c3d_reader_rejects_other_files(tmp_path):
    pytest.importorskip("c3d")
    for name, content in (("short.c3d", b"hello"), ("text.c3d", b"PathFileType 4" * 100)):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(InputError, match="not a readable C3D file"):
            read_c3d(tmp_path / name)
    with pytest.raises(InputError, match="cannot read"):
        read_c3d(tmp_path / "absent.c3d")


def test_c3d_y_up_round_trip(tmp_path, joints):
    pytest.importorskip("c3d")
    path = tmp_path / "up.c3d"
    write_c3d(path, joints, 59.94, y_up=True)
    data = read_c3d(path, y_up=True)
    assert data.rate == pytest.approx(59.94, rel=1e-7)
    assert np.abs(data.points - joints).max() < 0.01


def test_c3d_read_by_ezc3d(tmp_path, joints):
    """An independent reader (ezc3d, the pyomeca C++ library) sees the same points."""
    pytest.importorskip("c3d")
    ezc3d = pytest.importorskip("ezc3d")
    path = tmp_path / "points.c3d"
    write_c3d(path, joints, FPS, first_frame=7)
    c = ezc3d.c3d(str(path))
    point = c["parameters"]["POINT"]
    assert list(point["LABELS"]["value"]) == list(JOINT_NAMES)
    assert point["RATE"]["value"][0] == FPS
    assert point["UNITS"]["value"][0].strip() == "mm"
    assert c["header"]["points"]["first_frame"] == 7                     # ezc3d counts from 0
    xyz = c["data"]["points"][:3].transpose(2, 1, 0)                     # (3, P, F) -> (F, P, 3)
    assert np.abs(xyz - joints).max() < 0.01


# --------------------------------------------------------------------------- runs


def _make_run(root: Path, model, states, frames, sequence: str | None, body="default"):
    from markerless.track import subject_arrays

    out = root / "out"
    out.mkdir(parents=True)
    np.savez(out / "track.npz", states=states, joints3d=joint_positions(model, states),
             frames=frames, dof_names=np.array(model.dof_names),
             joint_names=np.array(JOINT_NAMES), log_likelihood=np.zeros(len(frames)),
             **subject_arrays(model, body))
    lines = ["[run]", 'version = "0.1.0"']
    if sequence is not None:
        lines.append(f'sequence = "{sequence}"')
    lines += ["", "[config]", f'body = "{body}"']
    (out / "run.toml").write_text("\n".join(lines) + "\n")
    return out


def _tiny_sequence(root: Path, fps: float) -> Path:
    from markerless.cameras import default_rig
    from markerless.io.sequence import SequenceWriter

    rig = default_rig(n_cameras=1, size=(16, 12))
    seq = root / "seq"
    with SequenceWriter(seq, rig, "tiny", fps=fps) as writer:
        writer.write_frame(0, np.zeros((1, 12, 16, 3), np.uint8))
    return seq


def test_export_run_writes_all_three(tmp_path, subject, states, joints):
    seq = _tiny_sequence(tmp_path, fps=50.0)
    frames = np.arange(F) + 3
    out = _make_run(tmp_path, subject, states, frames, str(seq))
    run = load_run(out)
    np.testing.assert_allclose(run.model.offsets, subject.offsets)
    files = {"bvh": tmp_path / "x" / "walk.bvh", "trc": tmp_path / "walk.trc",
             "c3d": tmp_path / "walk.c3d"}
    have_c3d = True
    try:
        import c3d  # noqa: F401
    except ImportError:
        have_c3d = False
        files.pop("c3d")
    result = export_run(out, **files, units="m", y_up=True)
    assert result.fps == 50.0 and result.fps_source == f"sequence {seq}"
    assert result.n_frames == F and result.written == files

    motion = read_bvh(files["bvh"])
    assert motion.frame_time == 1 / 50.0
    assert np.abs(bvh_joints(motion, subject, units="m", y_up=True) - joints).max() < 0.01
    trc = read_trc(files["trc"])                                         # mm, y up by default
    np.testing.assert_allclose(trc.times, frames / 50.0, atol=1e-8)
    assert trc.units == "mm" and np.abs(trc.points - joints).max() < 0.01
    if have_c3d:
        data = read_c3d(files["c3d"])                                    # mm, z up
        assert data.first_frame == 3 and data.rate == 50.0
        assert np.abs(data.points - joints).max() < 0.01
        assert not data.residuals.any()  # a run made before the joint spread: no residuals


def test_export_run_writes_the_joint_spread_as_c3d_residuals(tmp_path, subject, states):
    pytest.importorskip("c3d")
    out = _make_run(tmp_path, subject, states, np.arange(F), None)
    spread = np.linspace(1.0, 90.0, F * 15).reshape(F, 15)
    with np.load(out / "track.npz") as npz:
        arrays = dict(npz)
    np.savez(out / "track.npz", **arrays, joint_spread_mm=spread)
    np.testing.assert_array_equal(load_run(out).joint_spread, spread)
    export_run(out, c3d=tmp_path / "s.c3d", fps=60.0)
    np.testing.assert_array_equal(read_c3d(tmp_path / "s.c3d").residuals, np.rint(spread))


def test_export_run_frame_rate_sources(tmp_path, subject, states):
    out = _make_run(tmp_path, subject, states, np.arange(F), str(tmp_path / "moved"))
    with pytest.warns(UserWarning, match="assuming 60 fps"):
        result = export_run(out, trc=tmp_path / "a.trc")
    assert (result.fps, result.fps_source) == (60.0, "default")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = export_run(out, bvh=tmp_path / "a.bvh", fps=25.0)
    assert (result.fps, result.fps_source) == (25.0, "argument")
    assert read_bvh(tmp_path / "a.bvh").frame_time == 1 / 25.0
    with np.load(out / "track.npz") as npz:  # a run that stored its rate needs no sequence
        np.savez(out / "track.npz", fps=np.array(30.0), **{k: npz[k] for k in npz.files})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = export_run(out, trc=tmp_path / "b.trc")
    assert (result.fps, result.fps_source) == (30.0, "track.npz")


def test_export_run_bad_input(tmp_path, subject, states):
    with pytest.raises(InputError, match="no track.npz"):
        export_run(tmp_path, bvh=tmp_path / "a.bvh")
    out = _make_run(tmp_path, subject, states, np.arange(F), None)
    with pytest.raises(InputError, match="nothing to export"):
        export_run(out)
    with pytest.raises(InputError, match="units"):
        export_run(out, bvh=tmp_path / "a.bvh", units="ft", fps=30)
    arrays = dict(np.load(out / "track.npz"))
    arrays["states"] = arrays["states"][:, :-2]
    np.savez(out / "track.npz", **arrays)
    with pytest.raises(InputError, match="states"):
        export_run(out, bvh=tmp_path / "a.bvh", fps=30)
