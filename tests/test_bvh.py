"""Tests of markerless.io.bvh (parse, write, forward kinematics) and markerless.mocap."""

from __future__ import annotations

import time

import numpy as np
import pytest

from markerless.errors import InputError
from markerless.io.bvh import (
    BvhSkeleton,
    Motion,
    format_bvh,
    global_positions,
    global_transforms,
    parse_bvh,
    read_bvh,
    rotation_matrices,
    write_bvh,
)
from markerless.joints import JOINT_INDEX
from markerless.mocap import (
    BVH_TO_WORLD,
    UNIT_MM,
    detect_style,
    detect_units,
    has_reference_frame,
    load_motion_joints,
    mocap_dir,
    motion_joints,
    resample,
)

J = JOINT_INDEX

TOY = """\
HIERARCHY
ROOT Root
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT A
\t{
\t\tOFFSET 1 0 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT B
\t\t{
\t\t\tOFFSET 0 2 0
\t\t\tCHANNELS 2 Yposition Zrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 0 3
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 5
Frame Time: 0.0083333
0 0 0 0 0 0 0 0 0 0 0
0 0 0 90 0 0 0 0 0 0 0
10 20 30 0 0 0 0 90 0 0 0
0 0 0 90 90 0 0 0 0 0 0
0 0 0 0 0 0 0 0 0 0.5 90
"""
# Line numbers in TOY: CHANNELS of Root = 5, of A = 9, of B = 13; Frames: = 22,
# Frame Time: = 23; frames 0-4 are lines 24-28.


def toy() -> Motion:
    return parse_bvh(TOY, "toy.bvh")


# ----------------------------------------------------------------------------- parsing


def test_parse_toy_hierarchy():
    m = toy()
    sk = m.skeleton
    assert sk.names == ["Root", "A", "B"]
    assert sk.parents.tolist() == [-1, 0, 1]
    np.testing.assert_array_equal(sk.offsets, [[0, 0, 0], [1, 0, 0], [0, 2, 0]])
    assert sk.channels[0] == ("Xposition", "Yposition", "Zposition",
                              "Zrotation", "Xrotation", "Yrotation")
    assert sk.channels[2] == ("Yposition", "Zrotation")
    assert np.isnan(sk.end_sites[:2]).all()
    np.testing.assert_array_equal(sk.end_sites[2], [0, 0, 3])
    assert m.values.shape == (5, 11) and sk.n_channels == 11
    assert sk.channel_starts.tolist() == [0, 6, 9]
    assert sk.column("B", "Zrotation") == 10
    assert m.frame_time == 0.0083333 and m.fps == 120.0


def test_parse_crlf_and_brace_on_joint_line():
    text = TOY.replace("\n", "\r\n").replace("JOINT A\r\n\t{", "JOINT A {")
    m = parse_bvh(text)
    assert m.skeleton.names == ["Root", "A", "B"]
    np.testing.assert_array_equal(m.values, toy().values)


# ------------------------------------------------------------------------ kinematics


def test_rotation_matrices_right_handed():
    np.testing.assert_allclose(rotation_matrices("Z", np.array([90.0]))[0] @ [1, 0, 0],
                               [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rotation_matrices("X", np.array([90.0]))[0] @ [0, 1, 0],
                               [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rotation_matrices("Y", np.array([90.0]))[0] @ [0, 0, 1],
                               [1, 0, 0], atol=1e-15)


def test_global_positions_hand_computed():
    pos, end = global_positions(toy())
    expected_pos = [
        [[0, 0, 0], [1, 0, 0], [1, 2, 0]],             # rest pose
        [[0, 0, 0], [0, 1, 0], [-2, 1, 0]],            # root Z 90: x -> y, y -> -x
        [[10, 20, 30], [11, 20, 30], [11, 20, 32]],    # translated; A X 90: y -> z
        [[0, 0, 0], [0, 1, 0], [0, 1, 2]],             # root Rz(90) @ Rx(90), in that order
        [[0, 0, 0], [1, 0, 0], [1, 2.5, 0]],           # Yposition on a non-root joint
    ]
    expected_end = [[1, 2, 3], [-2, 1, 3], [11, 17, 32], [3, 1, 2], [1, 2.5, 3]]
    np.testing.assert_allclose(pos, expected_pos, atol=1e-12)
    np.testing.assert_allclose(end[:, 2], expected_end, atol=1e-12)
    assert np.isnan(end[:, :2]).all()


def _reference_fk(motion: Motion) -> np.ndarray:
    """Slow, obvious forward kinematics with 4x4 matrices, frame by frame."""
    sk = motion.skeleton
    out = np.zeros((motion.n_frames, len(sk.names), 3))
    for f in range(motion.n_frames):
        glob = []
        col = 0
        for b in range(len(sk.names)):
            local = np.eye(4)
            local[:3, 3] = sk.offsets[b]
            rot = np.eye(3)
            for ch in sk.channels[b]:
                v = motion.values[f, col]
                col += 1
                if ch.endswith("position"):
                    local[:3, 3]["XYZ".index(ch[0])] += v
                else:
                    a = np.deg2rad(v)
                    c, s = np.cos(a), np.sin(a)
                    r = {"X": [[1, 0, 0], [0, c, -s], [0, s, c]],
                         "Y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
                         "Z": [[c, -s, 0], [s, c, 0], [0, 0, 1]]}[ch[0]]
                    rot = rot @ np.array(r)
            local[:3, :3] = rot
            g = local if sk.parents[b] < 0 else glob[sk.parents[b]] @ local
            glob.append(g)
            out[f, b] = g[:3, 3]
    return out


def test_global_positions_match_reference_on_random_poses():
    rng = np.random.default_rng(0)
    m = toy()
    m = Motion(m.skeleton, m.frame_time, rng.uniform(-180, 180, (7, m.skeleton.n_channels)))
    np.testing.assert_allclose(global_positions(m)[0], _reference_fk(m), atol=1e-12)


def test_global_transforms_are_rotations():
    rng = np.random.default_rng(1)
    m = toy()
    m = Motion(m.skeleton, m.frame_time, rng.uniform(-180, 180, (4, m.skeleton.n_channels)))
    _, rot = global_transforms(m)
    eye = np.broadcast_to(np.eye(3), rot.shape)
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2), eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)


# ------------------------------------------------------------------------ round trip


def test_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    sk = toy().skeleton
    m = Motion(sk, 1.0 / 60.0, rng.normal(0, 50, (20, sk.n_channels)))
    path = tmp_path / "rt.bvh"
    write_bvh(path, m, precision=6)
    back = read_bvh(path)
    assert back.skeleton.names == sk.names and back.skeleton.channels == sk.channels
    np.testing.assert_array_equal(back.skeleton.parents, sk.parents)
    np.testing.assert_array_equal(back.skeleton.end_sites[2], sk.end_sites[2])
    assert back.frame_time == m.frame_time                   # printed exactly
    printed = np.array([[float(f"{v:.6f}") for v in row] for row in m.values])
    np.testing.assert_array_equal(back.values, printed)      # exact to the printed digits
    assert np.abs(back.values - m.values).max() <= 0.5e-6 + 1e-12
    assert format_bvh(back) == path.read_text()              # a fixed point


def test_real_clips_round_trip_exactly(tmp_path, cmu_clips):
    for clip in cmu_clips:
        m = read_bvh(clip)
        write_bvh(tmp_path / clip.name, m)
        back = read_bvh(tmp_path / clip.name)
        np.testing.assert_array_equal(back.values, m.values)
        np.testing.assert_array_equal(back.skeleton.offsets, m.skeleton.offsets)
        assert back.skeleton.names == m.skeleton.names


def test_parse_5000_frames_fast(tmp_path):
    rng = np.random.default_rng(3)
    folder = mocap_dir()
    if folder is not None and any(folder.glob("*.bvh")):
        sk = read_bvh(sorted(folder.glob("*.bvh"))[0]).skeleton      # 31 joints, 96 channels
    else:
        from markerless.synth.gait import gait_skeleton

        sk = gait_skeleton()                                          # 18 joints, 57 channels
    m = Motion(sk, 1 / 120, rng.uniform(-180, 180, (5000, sk.n_channels)))
    path = tmp_path / "big.bvh"
    write_bvh(path, m, precision=4)
    start = time.perf_counter()
    back = read_bvh(path)
    elapsed = time.perf_counter() - start
    assert back.values.shape == (5000, sk.n_channels)
    assert elapsed < 1.0, f"parsing 5000 frames took {elapsed:.2f} s"


# --------------------------------------------------------------------- malformed input


def _bad(text: str, line: int, words: str) -> None:
    with pytest.raises(InputError) as err:
        parse_bvh(text, "bad.bvh")
    msg = str(err.value)
    assert msg.startswith("bad.bvh: ") and f"line {line}:" in msg and words in msg, msg


def _replace_line(text: str, line: int, new: str) -> str:
    lines = text.split("\n")
    lines[line - 1] = new
    return "\n".join(lines)


def test_malformed_channel_count():
    _bad(TOY.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                     "CHANNELS 3 Zrotation Xrotation"), 9, "says 3 but lists 2")


def test_malformed_unknown_channel():
    _bad(TOY.replace("CHANNELS 2 Yposition Zrotation", "CHANNELS 2 Yposition Wrotation"),
         13, "unknown channel 'Wrotation'")


def test_malformed_offset():
    _bad(TOY.replace("OFFSET 0 2 0", "OFFSET 0 two 0"), 12, "'two' is not a number")


def test_truncated_frame():
    text = TOY.rstrip("\n").rsplit(" ", 3)[0] + "\n"
    _bad(text, 28, "truncated frame 4 has 8 values, expected 11")


def test_frame_with_wrong_count_mid_file():
    _bad(_replace_line(TOY, 25, "0 0 0 90 0 0 0 0 0 0 0 7"), 25, "frame 1 has 12 values")


def test_non_numeric_value():
    _bad(_replace_line(TOY, 26, "10 20 30 0 0 0 0 9O 0 0 0"), 26, "'9O' is not a number")


@pytest.mark.parametrize("bad", ["nan", "inf", "-Infinity"])
def test_non_finite_value(bad):
    _bad(_replace_line(TOY, 27, f"0 0 0 90 90 0 0 {bad} 0 0 0"), 27, "is not finite")


def test_frames_count_mismatch():
    _bad(TOY.replace("Frames: 5", "Frames: 6"), 22, "Frames: says 6 but 5 frame lines follow")
    _bad(TOY.replace("Frames: 5", "Frames: 4"), 22, "Frames: says 4 but 5 frame lines follow")


def test_bad_header_and_structure():
    _bad(TOY.replace("Frame Time: 0.0083333", "Frame Time: -1"), 23, "must be positive")
    _bad(TOY.replace("Frames: 5", "Frames: five"), 22, "not a frame count")
    _bad(TOY.replace("MOTION", "MOTON"), 28, "no MOTION section")
    _bad(TOY.replace("\t\t\tEnd Site\n", "\t\t\tEnd Zone\n"), 14, "expected 'End Site'")
    _bad(TOY.replace("JOINT B", "JOINT A"), 10, "appears twice")


def test_unreadable_file(tmp_path):
    with pytest.raises(InputError, match="missing.bvh"):
        read_bvh(tmp_path / "missing.bvh")


def test_skeleton_validates_parents():
    with pytest.raises(ValueError):
        BvhSkeleton(["a", "b"], np.array([-1, 1]), np.zeros((2, 3)), [(), ()],
                    np.full((2, 3), np.nan))


# ------------------------------------------------------------------------------- mocap


def test_bvh_to_world_is_a_proper_rotation():
    np.testing.assert_array_equal(BVH_TO_WORLD @ [1, 2, 3], [1, -3, 2])
    assert np.linalg.det(BVH_TO_WORLD) == 1.0
    np.testing.assert_array_equal(BVH_TO_WORLD @ BVH_TO_WORLD.T, np.eye(3))


def test_clip_styles_units_and_reference_frames(cmu_clips):
    for clip in cmu_clips:
        m = read_bvh(clip)
        assert detect_style(m) == ("older" if clip.stem == "131_01" else "cgspeed"), clip
        assert detect_units(m) == "cmu", clip
        assert has_reference_frame(m) == (clip.stem != "131_01"), clip


def test_clip_joints_rigid_upright_and_sized(cmu_clips):
    for clip in cmu_clips:
        m = read_bvh(clip)
        joints = motion_joints(m)
        assert joints.shape == (m.n_frames, 15, 3)
        for a, b in [("l_knee", "l_ankle"), ("r_knee", "r_ankle"), ("l_hip", "l_knee"),
                     ("l_elbow", "l_wrist"), ("r_shoulder", "r_elbow")]:  # one BVH bone each
            length = np.linalg.norm(joints[:, J[a]] - joints[:, J[b]], axis=1)
            assert np.ptp(length) < 0.1, (clip.name, a, b)
            assert 150 < length.mean() < 600, (clip.name, a, b, length.mean())
        z = joints[..., 2]
        assert 800 < np.median(z[:, J["pelvis"]]) < 1100, clip.name
        assert np.mean(z[:, J["head"]] > z[:, J["pelvis"]]) > 0.95, clip.name
        ankles = np.maximum(z[:, J["l_ankle"]], z[:, J["r_ankle"]])
        assert np.mean(z[:, J["pelvis"]] > ankles) > 0.95, clip.name


def test_clip_left_is_on_the_left(cmu_clips):
    """A proper (not mirrored) axis change: the left hip is on the walker's left."""
    for clip in cmu_clips:
        if clip.stem not in ("16_27", "23_22", "127_04"):  # walking clips
            continue
        joints, fps = load_motion_joints(clip)
        vel = np.gradient(joints[:, J["pelvis"], :2], axis=0) * fps    # (F, 2) mm/s
        moving = np.linalg.norm(vel, axis=1) > 500.0
        left = np.stack([-vel[:, 1], vel[:, 0]], axis=1)               # z x forward
        side = np.sum((joints[:, J["l_hip"], :2] - joints[:, J["r_hip"], :2]) * left, axis=1)
        assert moving.sum() > 30 and np.mean(side[moving] > 0) > 0.95, clip.name


def test_load_motion_joints_skips_reference_and_resamples(cmu_clips):
    for clip in cmu_clips:
        m = read_bvh(clip)
        full = motion_joints(m)
        joints, fps = load_motion_joints(clip, fps=60.0)
        assert fps == 60.0
        start = 0 if clip.stem == "131_01" else 1
        kept = full[start:]
        np.testing.assert_allclose(joints, kept[::2], atol=1e-9)        # 120 -> 60 Hz exactly
        raw, raw_fps = load_motion_joints(clip, fps=None, skip_reference_frame=False)
        assert raw_fps == 120.0 and raw.shape[0] == m.n_frames


def test_reference_frame_detection_rules():
    m = toy()
    vals = m.values.copy()
    vals[1:, 3:] += 0.25                       # captured frames are not whole degrees
    assert has_reference_frame(Motion(m.skeleton, m.frame_time, vals))
    vals[0, 3] = 0.5                           # a fractional angle: not a reference pose
    assert not has_reference_frame(Motion(m.skeleton, m.frame_time, vals))
    assert not has_reference_frame(m)          # integer angles throughout: real motion


def test_units_detection_and_explicit_units():
    from markerless.synth.gait import gait_skeleton

    sk = gait_skeleton(1750.0)                 # in mm
    vals = np.zeros((1, sk.n_channels))
    for unit in ("mm", "cm", "m", "cmu"):
        scale = 1.0 / UNIT_MM[unit]
        scaled = BvhSkeleton(sk.names, sk.parents, sk.offsets * scale, sk.channels,
                             sk.end_sites * scale)
        m = Motion(scaled, 1 / 60, vals)
        assert detect_units(m) == unit
        np.testing.assert_allclose(motion_joints(m), motion_joints(Motion(sk, 1 / 60, vals)),
                                   rtol=1e-12, atol=1e-9)
    m = Motion(sk, 1 / 60, vals)
    np.testing.assert_allclose(motion_joints(m, units="cm"), 10 * motion_joints(m, units="mm"))
    tiny = BvhSkeleton(sk.names, sk.parents, sk.offsets * 1e-6, sk.channels, sk.end_sites * 1e-6)
    with pytest.raises(InputError, match="units"):
        motion_joints(Motion(tiny, 1 / 60, vals))
    with pytest.raises(InputError, match="unknown units"):
        motion_joints(m, units="furlong")


def test_missing_joint_is_named():
    m = toy()
    with pytest.raises(InputError) as err:
        motion_joints(m, path="toy.bvh")
    assert "toy.bvh" in str(err.value) and "Hips" in str(err.value)
    from markerless.synth.gait import gait_skeleton

    sk = gait_skeleton()
    names = ["LeftForeArmX" if n == "LeftForeArm" else n for n in sk.names]
    broken = BvhSkeleton(names, sk.parents, sk.offsets, sk.channels, sk.end_sites)
    with pytest.raises(InputError, match="LeftForeArm"):
        motion_joints(Motion(broken, 1 / 60, np.zeros((1, sk.n_channels))))
    no_top = sk.end_sites.copy()
    no_top[sk.index("Head")] = np.nan
    headless = BvhSkeleton(sk.names, sk.parents, sk.offsets, sk.channels, no_top)
    with pytest.raises(InputError, match="Head has no End Site"):
        motion_joints(Motion(headless, 1 / 60, np.zeros((1, sk.n_channels))))


def test_resample_identities():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(11, 15, 3))
    np.testing.assert_array_equal(resample(x, 60, 60), x)
    np.testing.assert_array_equal(resample(x, 120, 60), x[::2])
    up = resample(x, 60, 120)
    assert up.shape[0] == 21
    np.testing.assert_allclose(up[::2], x, atol=1e-15)
    np.testing.assert_allclose(up[1::2], (x[:-1] + x[1:]) / 2, atol=1e-15)
    # Linear motion stays exactly linear at any rate.
    t = np.arange(25) / 120
    lin = (3.0 * t - 1.0)[:, None, None] * np.ones((1, 2, 3))
    out = resample(lin, 120, 50)
    t_out = np.arange(out.shape[0]) / 50
    assert out.shape[0] == int(np.floor(24 / 120 * 50)) + 1
    np.testing.assert_allclose(out[:, 0, 0], 3.0 * t_out - 1.0, atol=1e-12)
    with pytest.raises(ValueError):
        resample(x, 0, 60)


def test_mocap_dir_env_var(tmp_path, monkeypatch):
    monkeypatch.setenv("MARKERLESS_MOCAP_DIR", str(tmp_path))
    assert mocap_dir() == tmp_path
    layout = tmp_path / "shared" / "data" / "mocap" / "cmu"  # the developer layout, around the working directory
    layout.mkdir(parents=True)
    (layout / "01_01.bvh").write_text("")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MARKERLESS_MOCAP_DIR")
    assert mocap_dir() is None  # the package does not look for it
    monkeypatch.setenv("MARKERLESS_MOCAP_DIR", str(tmp_path / "nope"))
    with pytest.raises(InputError, match="MARKERLESS_MOCAP_DIR"):
        mocap_dir()
