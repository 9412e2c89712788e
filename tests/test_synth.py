"""Synthetic sequences: the mesh, the rasteriser, the sequence folder, the `synth` command."""

from __future__ import annotations

import math
import tomllib

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from markerless.body import load_preset, part_poses, segment_endpoints
from markerless.cameras import Camera, Rig, default_rig
from markerless.cli import app
from markerless.errors import InputError
from markerless.io.calibration import load_calibration
from markerless.io.joints_csv import read_joints_csv
from markerless.io.sequence import open_sequence
from markerless.mocap import load_motion_joints, motion_joints
from markerless.synth.gait import gait_motion
from markerless.synth.render import (
    EXTRA_SHAPES,
    MATERIALS,
    SEGMENTS,
    Appearance,
    body_mesh,
    make_backgrounds,
    posed_vertices,
    random_appearance,
    random_shape,
    render_views,
)
from markerless.synth.sequence import (
    STATES_FILE,
    SynthSettings,
    brightness_gains,
    centre_motion,
    corrupt_mask,
    synthesize,
)

N_FRAMES = 4


@pytest.fixture(scope="module")
def model():
    return load_preset("default")


@pytest.fixture(scope="module")
def rig2():
    return default_rig(2)


@pytest.fixture(scope="module")
def gait():
    return motion_joints(gait_motion(n_frames=N_FRAMES, fps=60.0))


@pytest.fixture(scope="module")
def exact_seq(tmp_path_factory, gait, rig2):
    out = tmp_path_factory.mktemp("synth") / "exact"
    synthesize(gait, 60.0, out, rig2, SynthSettings(masks="exact", seed=1), name="gait")
    return out


def _standing(model):
    x = model.rest_state()
    x[model.dof_index("root_tz")] = 1000.0
    return x


# --------------------------------------------------------------------------- mesh


def _signed_volume(vertices, faces):
    tri = vertices[faces]
    return np.einsum("ti,ti->t", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0


def test_mesh_pieces_are_closed_and_oriented_outwards(model):
    mesh = body_mesh(model, random_shape(model, np.random.default_rng(0)))
    for i, name in enumerate(mesh.shape_names):
        faces = mesh.faces[mesh.face_shape == i]
        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        directed = {tuple(e) for e in edges.tolist()}
        # closed and consistently oriented: every directed edge appears once, its reverse once
        assert len(directed) == len(edges), name
        assert all((b, a) in directed for a, b in directed), name
        assert _signed_volume(mesh.vertices, faces) > 0, name  # normals point outwards


def test_cone_volume_is_the_polygonal_frustum(model):
    """The torso (elliptical, depth ratio 0.62) has exactly the volume of its polygonal frustum."""
    mesh = body_mesh(model)
    k = model.part_names.index("torso")
    faces = mesh.faces[mesh.face_shape == mesh.shape_names.index("torso")]
    r0, r1 = model.radii[k]
    q, h = model.depth_ratios[k], model.parts[k].length
    area = lambda r: 0.5 * SEGMENTS * r * r * math.sin(2 * math.pi / SEGMENTS) * q  # noqa: E731
    expected = h / 3 * (area(r0) + area(r1) + math.sqrt(area(r0) * area(r1)))
    assert _signed_volume(mesh.vertices, faces) == pytest.approx(expected, rel=1e-9)


def test_shape_factors_scale_radii_only(model):
    rng = np.random.default_rng(3)
    shape = random_shape(model, rng, 0.15)
    assert shape.radius_scale.shape == (model.K, 2) and shape.extra_scale.shape == (len(EXTRA_SHAPES), 3)
    assert np.all(np.abs(shape.radius_scale - 1) <= 0.15) and np.all(np.abs(shape.extra_scale - 1) <= 0.15)
    plain, varied = body_mesh(model), body_mesh(model, shape)
    k = model.part_names.index("l_thigh")
    for mesh, scale in ((plain, np.ones(2)), (varied, shape.radius_scale[k])):
        v = mesh.vertices[mesh.faces[mesh.face_shape == mesh.shape_names.index("l_thigh")]].reshape(-1, 3)
        radial = np.linalg.norm(v[:, :2], axis=1)
        top, bottom = v[:, 2] > -1e-9, v[:, 2] < -model.parts[k].length + 1e-9
        assert radial[top].max() == pytest.approx(model.radii[k, 0] * scale[0])
        assert radial[bottom].max() == pytest.approx(model.radii[k, 1] * scale[1])
        assert v[:, 2].min() == pytest.approx(-model.parts[k].length)  # length unchanged


def test_skull_top_is_the_head_joint(model):
    from markerless.body import joint_positions

    x = _standing(model)
    for shape in (None, random_shape(model, np.random.default_rng(5))):
        mesh = body_mesh(model, shape)
        X = posed_vertices(model, mesh, x)
        skull = np.unique(mesh.faces[mesh.face_shape == mesh.shape_names.index("skull")])
        head = joint_positions(model, x[None])[0, 2]
        assert X[skull, 2].max() == pytest.approx(head[2])


# --------------------------------------------------------------------------- rasteriser


def test_render_leaves_background_outside_the_mask(model, rig2):
    rng = np.random.default_rng(0)
    backgrounds = make_backgrounds(rig2, rng)
    images, masks = render_views(model, _standing(model), rig2, backgrounds, random_appearance(rng))
    assert images.shape == (2, 480, 640, 3) and images.dtype == np.uint8 and masks.shape == (2, 480, 640)
    np.testing.assert_array_equal(images[~masks], backgrounds[~masks])
    assert np.all(masks.sum((1, 2)) > 2000)
    assert np.mean(np.any(images[masks] != backgrounds[masks], axis=-1)) > 0.95


def test_nearer_part_is_drawn_over_farther_one(model):
    """A forearm held across the chest hides the chest from a camera in front (painter + culling)."""
    rig = default_rig(4).subset(["C2"])  # on the +x axis, looking at the person's front
    x = _standing(model)
    x[model.dof_index("l_shoulder_flex")] = 0.6
    x[model.dof_index("l_elbow_flex")] = 1.57
    x[model.dof_index("l_shoulder_rot")] = -1.5
    R, t = part_poses(model, x[None])
    start, end = segment_endpoints(model, R, t)
    k = model.part_names.index("l_larm")
    forearm = 0.5 * (start[0, k] + end[0, k])
    chest = np.array([90.0, 0.0, 1120.0])  # on the torso's front, below the forearm
    colours = np.zeros((len(MATERIALS), 3))
    colours[MATERIALS.index("shirt")] = (0, 0, 255)  # red shirt, green sleeves
    colours[MATERIALS.index("sleeve")] = (0, 255, 0)
    images, masks = render_views(model, x, rig, np.zeros((1, 480, 640, 3), np.uint8),
                                 Appearance(colours=colours))
    (u, v), (cu, cv) = np.round(rig.project(np.stack([forearm, chest]))[0]).astype(int)
    assert masks[0, v, u] and masks[0, cv, cu]
    assert images[0, v, u, 1] > 40 and images[0, v, u, 2] == 0  # the sleeve, not the shirt behind it
    assert images[0, cv, cu, 2] > 40 and images[0, cv, cu, 1] == 0


def test_render_uses_the_lens_distortion(model):
    cam = default_rig(4)["C2"]
    barrel = Rig((Camera(cam.name, cam.size, cam.K, [-0.3, 0.08, 0.0, 0.0, 0.0], cam.rvec, cam.tvec),))
    pinhole = Rig((cam,))
    x = _standing(model)
    x[model.dof_index("root_ty")] = 1200.0  # off the optical axis, where distortion is strong
    blank = np.zeros((1, 480, 640, 3), np.uint8)
    _, m_barrel = render_views(model, x, barrel, blank, random_appearance(np.random.default_rng(0)))
    _, m_pinhole = render_views(model, x, pinhole, blank, random_appearance(np.random.default_rng(0)))
    assert m_barrel.sum() < m_pinhole.sum() - 50  # barrel distortion pulls the person towards the centre
    assert (m_barrel != m_pinhole).sum() > 1000
    points = np.array([[0.0, 1200.0, 1260.0], [0.0, 1200.0, 1700.0], [0.0, 1290.0, 600.0]])  # torso, head, thigh
    for rig, mask in ((barrel, m_barrel), (pinhole, m_pinhole)):
        u, v = np.round(rig.project(points)[0]).astype(int).T
        assert mask[0, v, u].all()


def test_backgrounds_are_seeded_and_floor_is_darker(rig2):
    a = make_backgrounds(rig2, np.random.default_rng(4))
    b = make_backgrounds(rig2, np.random.default_rng(4))
    c = make_backgrounds(rig2, np.random.default_rng(5))
    assert a.shape == (2, 480, 640, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c).mean() > 5
    # the default cameras look down at the floor: bottom rows are floor, the middle ones wall
    assert np.all(a[:, -60:].mean((1, 2, 3)) < a[:, 150:200].mean((1, 2, 3)) - 20)


# --------------------------------------------------------------------------- degradations


def test_brightness_gains_stay_within_the_drift():
    g = brightness_gains(600, 60.0, 0.05, np.random.default_rng(0))
    assert g.shape == (600,) and np.all(np.abs(g - 1) <= 0.05 + 1e-12)
    assert np.ptp(g) > 0.02 and np.abs(np.diff(g)).max() < 0.05 * 2 * np.pi / 60  # slow: < one period per s


def test_corrupt_mask():
    mask = np.zeros((120, 160), bool)
    cv2.ellipse(mask.view(np.uint8), (80, 60), (20, 45), 0, 0, 360, 1, -1)
    np.testing.assert_array_equal(corrupt_mask(mask, np.random.default_rng(0), 0.0), mask)
    rng = np.random.default_rng(1)
    noisy = [corrupt_mask(mask, rng) for _ in range(50)]
    iou = [np.sum(m & mask) / np.sum(m | mask) for m in noisy]
    assert min(iou) > 0.75 and np.mean([np.any(m != mask) for m in noisy]) > 0.9


def test_settings_are_validated():
    with pytest.raises(InputError, match="masks"):
        SynthSettings(masks="sometimes")
    with pytest.raises(InputError, match="image_noise"):
        SynthSettings(image_noise=-1.0)


# --------------------------------------------------------------------------- the sequence folder


def test_sequence_folder_contract(exact_seq, gait, rig2):
    meta = tomllib.loads((exact_seq / "sequence.toml").read_text())["sequence"]
    assert meta == {"name": "gait", "fps": 60.0, "frames": N_FRAMES}
    assert load_calibration(exact_seq / "calibration.toml").names == rig2.names == ("C1", "C2")
    for cam in rig2.names:
        files = sorted((exact_seq / "images" / cam).iterdir())
        assert [f.name for f in files] == [f"{f:06d}.jpg" for f in range(N_FRAMES)]
        assert cv2.imread(str(files[0])).shape == (480, 640, 3)
        assert len(list((exact_seq / "masks" / cam).iterdir())) == N_FRAMES
        assert cv2.imread(str(exact_seq / "background" / f"{cam}.png")).shape == (480, 640, 3)
    frames, init = read_joints_csv(exact_seq / "init_joints.csv")
    assert frames.tolist() == [0]
    np.testing.assert_array_equal(init[0], gait[0])
    frames, truth = read_joints_csv(exact_seq / "groundtruth.csv")
    assert frames.tolist() == list(range(N_FRAMES))
    np.testing.assert_array_equal(truth, gait)  # the motion's own joints, not the fitted model's

    seq = open_sequence(exact_seq)
    assert (seq.n_frames, seq.camera_names, seq.fps) == (N_FRAMES, ("C1", "C2"), 60.0)
    assert [f for f, _ in seq.iter_frames()] == list(range(N_FRAMES))

    with np.load(exact_seq / STATES_FILE, allow_pickle=False) as npz:
        model = load_preset(SynthSettings().body).articulated()  # the person, with feet of its own
        assert npz["states"].shape == (N_FRAMES, model.D)
        assert tuple(npz["dof_names"]) == model.dof_names
        assert npz["residuals_mm"].shape == (N_FRAMES, 15) and npz["residuals_mm"].mean() < 15.0
        assert npz["radius_scale"].shape == (model.K, 2)
        assert npz["extra_scale"].shape == (len(EXTRA_SHAPES), 3)
        assert not np.allclose(npz["radius_scale"], 1.0)  # the rendered person is not the model


def _joints_near_masks(seq_dir, joints, tolerance_px):
    seq = open_sequence(seq_dir)
    uv = seq.rig.project(joints)  # (V, F, 15, 2)
    worst = 0.0
    for f, masks in seq.iter_masks():
        for v, mask in enumerate(masks):
            outside = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5)  # px to the mask
            u, w = np.round(uv[v, f]).astype(int).T
            assert np.all((u >= 0) & (u < mask.shape[1]) & (w >= 0) & (w < mask.shape[0]))
            worst = max(worst, float(outside[w, u].max()))
    assert worst <= tolerance_px
    print(f"{seq_dir.name}: worst joint {worst:.2f} px outside the mask")
    return worst


def test_ground_truth_projects_inside_the_person(exact_seq, gait):
    _joints_near_masks(exact_seq, gait, tolerance_px=3.0)


def test_same_seed_same_images_other_seed_other_noise(tmp_path, gait, rig2):
    settings = SynthSettings(masks="none", seed=7)
    for name, s in (("a", settings), ("b", settings), ("c", SynthSettings(masks="none", seed=8))):
        synthesize(gait[:2], 60.0, tmp_path / name, rig2, s, name="gait")
    assert not (tmp_path / "a" / "masks").exists()
    for f in ("images/C1/000001.jpg", "images/C2/000000.jpg", "background/C1.png"):
        a, b, c = (cv2.imread(str(tmp_path / n / f)).astype(int) for n in "abc")
        np.testing.assert_array_equal(a, b)
        assert np.abs(a - c).mean() > 2.0


def test_sequence_refuses_to_mix_frames(tmp_path, gait, rig2):
    synthesize(gait[:1], 60.0, tmp_path / "s", rig2, SynthSettings(masks="none"))
    with pytest.raises(FileExistsError):
        synthesize(gait[:1], 60.0, tmp_path / "s", rig2, SynthSettings(masks="none"))


def test_cmu_clip(tmp_path, rig2, cmu_clip):
    joints, fps = load_motion_joints(cmu_clip("131_01"), 60.0)
    joints, offset = centre_motion(joints[:5])
    assert offset[2] == 0.0
    out = synthesize(joints, fps, tmp_path / "cmu", rig2, SynthSettings(masks="exact", seed=2), name="131_01")
    _, truth = read_joints_csv(out / "groundtruth.csv")
    np.testing.assert_array_equal(truth, joints)
    assert open_sequence(out).n_frames == 5
    _joints_near_masks(out, joints, tolerance_px=4.0)


# --------------------------------------------------------------------------- the command


def test_cli_synth(tmp_path):
    out = tmp_path / "seq"
    args = ["synth", "--out", str(out), "--frames", "2", "--cameras", "2", "--seed", "3", "--masks", "exact"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    seq = open_sequence(out)
    assert (seq.n_frames, seq.camera_names) == (2, ("C1", "C2"))
    assert seq.has_masks("C1") and seq.init_joints_path is not None
    again = CliRunner().invoke(app, args)  # an existing sequence is not overwritten silently
    assert again.exit_code == 2 and "--overwrite" in again.output


def test_cli_bad_motion_file(tmp_path):
    missing = tmp_path / "no_such_motion.bvh"
    result = CliRunner().invoke(app, ["synth", "--motion", str(missing), "--out", str(tmp_path / "seq")])
    assert result.exit_code == 2
    assert "no_such_motion.bvh" in result.output and "Traceback" not in result.output
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    result = CliRunner().invoke(app, ["synth", "--motion", str(bad), "--out", str(tmp_path / "seq")])
    assert result.exit_code == 2 and "broken.bvh" in result.output
    assert len(result.output.strip().splitlines()) == 1
