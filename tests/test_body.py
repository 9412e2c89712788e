"""Body model: preset parsing, forward kinematics against hand-computed poses, limits, fitting."""

from __future__ import annotations

import numpy as np
import pytest

from markerless.body import joint_positions, load_preset, part_poses
from markerless.body.fit import fit_pose, fit_subject, fit_subject_frames
from markerless.body.kinematics import axis_angle_matrices, standing_height
from markerless.body.model import parse_preset
from markerless.errors import InputError
from markerless.joints import JOINT_INDEX as JI


@pytest.fixture(scope="module")
def model():
    return load_preset("default")


def test_default_preset_sizes(model):
    assert model.D == 25 and model.K == 12 and model.J == 15
    assert list(model.parents) == [-1, 0, 0, 2, 0, 4, 0, 6, 0, 8, 7, 9]  # the feet last, on the shins
    assert all(model.parents[k] < k for k in range(model.K))
    assert model.dof_names[:6] == ("root_tx", "root_ty", "root_tz", "root_yaw", "root_pitch", "root_roll")
    assert np.bincount(model.part_of_dof).tolist() == [6, 3, 3, 1, 3, 1, 3, 1, 3, 1]


def test_standing_height_spans_the_rest_pose_from_the_ankles_to_the_head_top(model):
    j = joint_positions(model, model.rest_state()[None], backend="numpy")[0]
    assert standing_height(model) == pytest.approx(j[JI["head"], 2] - j[JI["l_ankle"], 2])
    assert 1500 < standing_height(model) < 1900


def test_rest_pose_joints(model):
    j = joint_positions(model, np.zeros((1, model.D)))[0]
    np.testing.assert_allclose(j[JI["neck"]], [0, 0, 520])
    np.testing.assert_allclose(j[JI["head"]], [0, 0, 770])
    np.testing.assert_allclose(j[JI["l_shoulder"]], [0, 185, 470])
    np.testing.assert_allclose(j[JI["l_wrist"]], [0, 185, 470 - 290 - 260])
    np.testing.assert_allclose(j[JI["r_ankle"]], [0, -90, -60 - 840])


def test_a_cone_with_extent_goes_on_past_its_distal_joint(model):
    hands = parse_preset(_edited(lambda d: d["parts"][3].__setitem__("extent", 1.6)))  # l_larm
    k = hands.part_names.index("l_larm")
    np.testing.assert_allclose(hands.shape_segments[k], [0, 0, -1.6 * 260])
    np.testing.assert_allclose(hands.shape_radii[k], [38, 38 - 1.6 * 10])  # the taper goes on
    np.testing.assert_array_equal(hands.segments, model.segments)  # the joints stay where they were
    others = (np.arange(model.K) != k) & ~np.isin(model.part_names, ["l_foot", "r_foot"])
    np.testing.assert_array_equal(hands.shape_segments[others], model.segments[others])
    np.testing.assert_array_equal(model.shape_radii[others], model.radii[others])  # extent 1, base 0
    assert hands.with_sizes(radius_scale=2.0).parts[k].extent == 1.6


def test_a_cone_with_base_begins_before_its_proximal_joint(model):
    hips = parse_preset(_edited(lambda d: d["parts"][0].__setitem__("base", 0.25)))  # torso: 520 mm, r 145 -> 160
    np.testing.assert_allclose(hips.shape_starts[0], [0, 0, -130])
    np.testing.assert_allclose(hips.shape_segments[0], [0, 0, 650])  # from 130 mm below the pelvis to the neck
    np.testing.assert_allclose(hips.shape_radii[0], [145 - 0.25 * 15, 160])
    np.testing.assert_array_equal(hips.segments, model.segments)  # the joints stay where they were
    np.testing.assert_array_equal(model.shape_starts[:10], np.zeros((10, 3)))  # base 0 but for the feet


def test_the_feet_ride_on_the_shins_and_move_no_joint(model):
    skeleton = model.articulated()  # the model without its shape-only parts
    assert skeleton.part_names == model.part_names[:10] and (skeleton.K, skeleton.D) == (10, model.D)
    assert skeleton.joint_parts == model.joint_parts
    rng = np.random.default_rng(0)
    states = model.clip(rng.normal(0, 0.5, (5, model.D)))
    np.testing.assert_allclose(joint_positions(model, states), joint_positions(skeleton, states))
    R, t = part_poses(model, states)
    for side in ("l", "r"):
        foot, shin = model.part_names.index(f"{side}_foot"), model.part_names.index(f"{side}_shin")
        np.testing.assert_allclose(R[:, foot], R[:, shin])  # turns with the shin
        np.testing.assert_allclose(t[:, foot], joint_positions(model, states)[:, JI[f"{side}_ankle"]])  # at the ankle
        np.testing.assert_allclose(model.shape_starts[foot], -0.3 * np.asarray(model.parts[foot].axis) * 180)  # heel
    assert skeleton.articulated() is skeleton


def test_hand_computed_poses(model):
    x = np.zeros(model.D)
    x[model.dof_index("root_tx")] = 100.0
    x[model.dof_index("root_tz")] = 900.0
    x[model.dof_index("root_yaw")] = np.pi / 2  # facing +y: the body's left (+y) becomes -x
    x[model.dof_index("l_elbow_flex")] = np.pi / 2  # forearm points forward
    x[model.dof_index("l_knee_flex")] = np.pi / 2  # shin points backward
    j = joint_positions(model, x[None])[0]
    np.testing.assert_allclose(j[JI["pelvis"]], [100, 0, 900], atol=1e-9)
    np.testing.assert_allclose(j[JI["l_shoulder"]], [100 - 185, 0, 900 + 470], atol=1e-9)
    np.testing.assert_allclose(j[JI["l_elbow"]], [100 - 185, 0, 900 + 180], atol=1e-9)
    # forward is +y after the quarter turn: the forearm points along +y
    np.testing.assert_allclose(j[JI["l_wrist"]], [100 - 185, 260, 900 + 180], atol=1e-9)
    np.testing.assert_allclose(j[JI["l_knee"]], [100 - 90, 0, 900 - 480], atol=1e-9)
    np.testing.assert_allclose(j[JI["l_ankle"]], [100 - 90, -420, 900 - 480], atol=1e-9)


def test_shoulder_flexion_and_abduction_signs(model):
    x = np.zeros((2, model.D))
    x[0, model.dof_index("r_shoulder_flex")] = np.pi / 2
    x[1, model.dof_index("r_shoulder_abd")] = np.pi / 2
    j = joint_positions(model, x)
    np.testing.assert_allclose(j[0, JI["r_elbow"]], [290, -185, 470], atol=1e-9)  # arm forward
    np.testing.assert_allclose(j[1, JI["r_elbow"]], [0, -185 - 290, 470], atol=1e-9)  # arm out to the right


def test_fk_batched_equals_one_by_one(model):
    rng = np.random.default_rng(0)
    states = model.clip(rng.normal(0, 0.6, (7, model.D)) * np.where(model.is_rotation, 1, 500))
    batch = joint_positions(model, states)
    single = np.stack([joint_positions(model, s[None])[0] for s in states])
    np.testing.assert_array_equal(batch, single)
    R, _ = part_poses(model, states)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)


def test_numba_kinematics_equal_numpy(model):
    rng = np.random.default_rng(5)
    states = model.clip(rng.normal(0, 0.8, (300, model.D)) * np.where(model.is_rotation, 1, 800))
    np.testing.assert_allclose(joint_positions(model, states, backend="numba"),
                               joint_positions(model, states, backend="numpy"), atol=1e-9)


def test_axis_angle_matches_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(1)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angles = rng.uniform(-3, 3, 5)
    np.testing.assert_allclose(axis_angle_matrices(axis, angles), Rotation.from_rotvec(angles[:, None] * axis).as_matrix(), atol=1e-12)


def test_joint_limits_enforced(model):
    x = np.full((1, model.D), 10.0)
    clipped = model.clip(x)
    assert np.all(clipped <= model.upper) and np.all(clipped >= model.lower)
    assert clipped[0, model.dof_index("l_knee_flex")] == pytest.approx(model.upper[model.dof_index("l_knee_flex")])
    assert clipped[0, model.dof_index("root_tx")] == 10.0  # unbounded translation


def _symmetric_subject(model, rng):
    lengths = np.array([p.length for p in model.parts]) * rng.uniform(0.9, 1.1, model.K)
    for k, p in enumerate(model.parts):
        if p.mirror >= 0:
            lengths[k] = lengths[p.mirror]
    return model.with_sizes(lengths=lengths)


def test_fit_subject_recovers_exact_joints(model):
    rng = np.random.default_rng(2)
    subject = _symmetric_subject(model, rng)
    x = subject.rest_state()
    for name, v in [("root_tx", 400), ("root_ty", -300), ("root_tz", 950), ("root_yaw", 2.0),
                    ("l_hip_flex", 0.4), ("r_hip_flex", -0.2), ("l_knee_flex", 0.3),
                    ("l_elbow_flex", 0.5), ("r_shoulder_flex", 0.3)]:
        x[model.dof_index(name)] = v
    joints = joint_positions(subject, x[None])[0]
    fit = fit_subject(model, joints)
    assert fit.mean_residual < 2.0
    np.testing.assert_allclose(fit.model.parts[7].length, subject.parts[7].length, rtol=0.02)
    assert fit.model.radii[0, 0] != model.radii[0, 0]  # radii follow the body size


def test_fit_subject_on_real_frame(model, cmu_clip):
    from markerless.mocap import load_motion_joints

    joints, _ = load_motion_joints(cmu_clip("131_01"), fps=60.0)
    for f in (0, 100):
        fit = fit_subject(model, joints[f])
        assert fit.mean_residual < 15.0, (f, fit.residuals)


def test_fit_subject_frames_takes_each_size_from_the_median_of_the_frames(model):
    """Ten frames of noisy joints (25 mm, as 2D keypoints triangulated give) size the subject
    nearer its truth than the first frame alone; a frame of wrong joints and one the fit
    refuses change little; one frame is fit_subject's result."""
    rng = np.random.default_rng(3)
    subject = _symmetric_subject(model, rng)
    x = np.tile(subject.rest_state(), (10, 1))
    x[:, :4] = [300.0, -200.0, 950.0, 0.7]
    for name, low, high in [("l_hip_flex", -0.4, 0.6), ("r_hip_flex", -0.4, 0.6), ("l_knee_flex", 0.0, 0.9),
                            ("r_knee_flex", 0.0, 0.9), ("l_elbow_flex", 0.2, 1.5), ("r_elbow_flex", 0.2, 1.5),
                            ("l_shoulder_flex", -0.3, 0.8), ("r_shoulder_flex", -0.3, 0.8)]:
        x[:, model.dof_index(name)] = rng.uniform(low, high, 10)
    truth = joint_positions(subject, x)  # (10, J, 3)
    joints = truth + rng.normal(0.0, 25.0, truth.shape)
    joints[:, JI["head"]] = np.nan  # BODY_25 has no head top
    joints[4, JI["r_wrist"]] += 400.0  # a wrong detection
    joints[7, [JI["l_hip"], JI["l_shoulder"]]] = np.nan  # a frame fit_subject refuses

    def length_error(fitted):
        return np.mean([abs(fitted.parts[k].length - subject.parts[k].length) for k in range(model.K)
                        if model.parts[k].name != "head"])

    one = fit_subject_frames(model, joints[:1])
    alone = fit_subject(model, joints[0])
    assert one.model == alone.model and np.array_equal(one.state, alone.state)
    many = fit_subject_frames(model, joints)
    assert length_error(many.model) < 0.6 * length_error(alone.model), (length_error(many.model),
                                                                         length_error(alone.model))
    assert many.residuals.shape == (15,) and np.isnan(many.residuals[JI["head"]])
    assert np.nanmean(many.residuals) < 60.0  # frame 0's joints, with the sizes of all ten


def test_fit_pose_tracks_a_moved_pose(model):
    x = model.rest_state()
    x[:4] = [0, 0, 950, 0.3]
    x[model.dof_index("r_knee_flex")] = 0.8
    joints = joint_positions(model, x[None])[0]
    y = fit_pose(model, joints)
    assert np.abs(joint_positions(model, y[None])[0] - joints).max() < 1.0


def test_bad_preset_names_the_field():
    with pytest.raises(InputError, match=r"parts\[1\]\.parent"):
        parse_preset({"parts": [{"name": "a", "axis": [0, 0, 1], "length": 1, "radius": [1, 1]},
                                {"name": "b", "parent": "zzz", "axis": [0, 0, 1], "length": 1, "radius": [1, 1]}]})
    with pytest.raises(InputError, match="no body-model preset"):
        load_preset("nonexistent")


def test_bad_joints_named(model):
    joints = np.zeros((15, 3))
    joints[JI["l_knee"]] = np.inf
    with pytest.raises(InputError, match="l_knee"):
        fit_subject(model, joints)
    joints[JI["l_knee"]] = (0.0, np.nan, 0.0)  # partly missing: not a missing joint
    with pytest.raises(InputError, match="l_knee"):
        fit_subject(model, joints)
    joints = np.zeros((15, 3))
    joints[[JI["pelvis"], JI["r_hip"]]] = np.nan
    with pytest.raises(InputError, match="pelvis and a hip"):
        fit_subject(model, joints)


def _posed_joints(model):
    x = model.rest_state()
    for name, v in [("root_tx", 300), ("root_ty", -200), ("root_tz", 950), ("root_yaw", 0.7),
                    ("l_hip_flex", 0.5), ("r_knee_flex", 0.6), ("l_elbow_flex", 0.9),
                    ("r_shoulder_flex", 0.4)]:
        x[model.dof_index(name)] = v
    return joint_positions(model, x[None])[0]


def test_fit_residuals_weigh_present_joints_exactly(model):
    """With every joint present the weights are all 1.0, and x * 1.0 == x: the residuals,
    hence the fits, are bit for bit those of the unweighted sum of squares."""
    from markerless.body.fit import RIDGE, _check_joints, _pose_residuals

    joints, weights = _check_joints(_posed_joints(model), "joints")
    assert np.array_equal(weights, np.ones((15, 1)))
    states = model.rest_state()[None] + np.random.default_rng(0).normal(0, 0.1, (3, model.D))
    rot = np.flatnonzero(model.is_rotation & np.isfinite(model.lower) & np.isfinite(model.upper))
    plain = np.concatenate([(joint_positions(model, states) - joints).reshape(3, -1),
                            states[:, rot] * RIDGE], axis=1)
    assert np.array_equal(_pose_residuals(model, states, joints, rot, weights), plain)


def test_fit_subject_without_a_joint(model):
    """A missing head top (BODY_25, COCO) or wrist leaves the other joints' fit intact."""
    joints = _posed_joints(model)
    full = fit_subject(model, joints)
    for name in ("head", "r_wrist", "pelvis"):
        partial = joints.copy()
        partial[JI[name]] = np.nan
        fit = fit_subject(model, partial)
        assert np.isnan(fit.residuals[JI[name]])
        others = np.delete(fit.residuals, JI[name])
        assert others.max() < 5.0, (name, fit.residuals)
        assert fit.mean_residual < full.mean_residual + 2.0
        # the missing joint lands where the body puts it, near the truth
        placed = joint_positions(fit.model, fit.state[None])[0, JI[name]]
        assert np.linalg.norm(placed - joints[JI[name]]) < 80.0, name
    x = fit_pose(full.model, np.where(np.arange(15)[:, None] == JI["l_ankle"], np.nan, joints))
    assert np.isfinite(x).all()


# --------------------------------------------------------------------------- preset validation (regressions)


def _default_doc() -> dict:
    import tomllib
    from importlib import resources

    return tomllib.loads(resources.files("markerless.presets").joinpath("default.toml").read_text())


def _edited(edit) -> dict:
    doc = _default_doc()
    edit(doc)
    return doc


BAD_PRESET_VALUES = {  # what is wrong -> (edit, field, words); each once an AttributeError/TypeError/... or accepted
    "part not a table": (lambda d: d["parts"].__setitem__(1, "head"), "parts[1]", "expected a table, got 'head'"),
    "parent not a string": (lambda d: d["parts"][1].__setitem__("parent", ["torso"]), "parts[1].parent",
                            "expected a string"),
    "mirror not a string": (lambda d: d["parts"][2].__setitem__("mirror", 3), "parts[2].mirror", "expected a string"),
    "dofs not a list": (lambda d: d["parts"][1].__setitem__("dofs", {"a": 1}), "parts[1].dofs",
                        "expected a list of tables"),
    "dof not a table": (lambda d: d["parts"][1]["dofs"].__setitem__(2, 5), "parts[1].dofs[2]", "expected a table"),
    "dof name not a string": (lambda d: d["parts"][1]["dofs"][0].__setitem__("name", 5), "parts[1].dofs[0].name",
                              "expected a non-empty string, got 5"),
    "dof kind a list": (lambda d: d["parts"][1]["dofs"][0].__setitem__("kind", ["rotation"]), "parts[1].dofs[0].kind",
                        "kind must be one of"),
    "joints not a table": (lambda d: d.__setitem__("joints", [1]), "joints", "expected a table"),
    "joint part a list": (lambda d: d["joints"].__setitem__("neck", [["torso"], "tip"]), "joints.neck",
                          'expected ["<part>", "origin" | "tip"]'),
    "model not a table": (lambda d: d.__setitem__("model", "default"), "model", "expected a table"),
    "model description a number": (lambda d: d["model"].__setitem__("description", 1.5), "model.description",
                                   "expected a string"),
    "part axis zero": (lambda d: d["parts"][1].__setitem__("axis", [0, 0, 0.0]), "parts[1].axis",
                       "axis must not be zero"),
    "dof axis zero": (lambda d: d["parts"][1]["dofs"][0].__setitem__("axis", [0, 0, 0]), "parts[1].dofs[0].axis",
                      "axis must not be zero"),
    "offset with a 401-digit integer": (lambda d: d["parts"][3].__setitem__("offset", [0, 10**400, 0]),
                                        "parts[3].offset", "number too large for a float"),
    "limits with a 401-digit integer": (lambda d: d["parts"][1]["dofs"][0].__setitem__("limits", [-10**400, 1]),
                                        "parts[1].dofs[0].limits", "number too large for a float"),
    "length a 401-digit integer": (lambda d: d["parts"][1].__setitem__("length", 10**400), "parts[1].length",
                                   "must be a finite positive number of mm"),
    "length inf": (lambda d: d["parts"][1].__setitem__("length", float("inf")), "parts[1].length",
                   "must be a finite positive number of mm, got inf"),
    "length nan": (lambda d: d["parts"][1].__setitem__("length", float("nan")), "parts[1].length",
                   "must be a finite positive number of mm, got nan"),
    "radius with nan": (lambda d: d["parts"][1].__setitem__("radius", [60.0, float("nan")]), "parts[1].radius",
                        "numbers must not be NaN"),
    "radius with inf": (lambda d: d["parts"][1].__setitem__("radius", [float("inf"), 60.0]), "parts[1].radius",
                        "numbers must be finite"),
    "depth_ratio inf": (lambda d: d["parts"][0].__setitem__("depth_ratio", float("inf")), "parts[0].depth_ratio",
                        "must be a finite positive number, got inf"),
    "limits with nan": (lambda d: d["parts"][1]["dofs"][0].__setitem__("limits", [float("nan"), 1.0]),
                        "parts[1].dofs[0].limits", "numbers must not be NaN"),
    "extent below 1": (lambda d: d["parts"][3].__setitem__("extent", 0.8), "parts[3].extent", "must be >= 1"),
    "extent tapering to a negative radius": (lambda d: d["parts"][3].__setitem__("extent", 5.0), "parts[3].extent",
                                             "must stay positive"),
    "base below 0": (lambda d: d["parts"][0].__setitem__("base", -0.1), "parts[0].base", "must be a finite number >= 0"),
    "base tapering to a negative radius": (lambda d: d["parts"][0].__setitem__("base", 10.0), "parts[0].base",
                                           "must stay positive"),
    "offset a bool": (lambda d: d["parts"][3].__setitem__("offset", [0, True, 0]), "parts[3].offset",
                      "expected a number, got True"),
}


@pytest.mark.parametrize("case", list(BAD_PRESET_VALUES))
def test_bad_preset_values_name_the_file_and_field(case):
    edit, field, words = BAD_PRESET_VALUES[case]
    with np.errstate(all="raise"), pytest.raises(InputError) as caught:
        parse_preset(_edited(edit), "my.toml")
    assert str(caught.value).startswith(f"my.toml, field '{field}': ")
    assert words in str(caught.value)


def test_preset_axes_are_normalised_without_overflow_or_underflow():
    """Any non-zero direction is accepted and scaled to unit length exactly, even at the ends of the float range."""
    doc = _edited(lambda d: (d["parts"][1].__setitem__("axis", [0.0, 0.0, 1e-300]),
                             d["parts"][2].__setitem__("axis", [0.0, 3e200, -4e200]),
                             d["parts"][1]["dofs"][0].__setitem__("axis", [0, 0, 7])))
    with np.errstate(all="raise"):
        model = parse_preset(doc)
    assert model.parts[1].axis == (0.0, 0.0, 1.0)
    assert model.parts[2].axis == pytest.approx((0.0, 0.6, -0.8), abs=1e-15)
    assert model.parts[1].dofs[0].axis == (0.0, 0.0, 1.0)
    assert model.D == 25


def test_preset_integers_are_accepted_as_numbers():
    """TOML integers stand for floats (length = 250, limits = [-1, 1]): parsed as floats."""
    doc = _edited(lambda d: (d["parts"][1].__setitem__("length", 250),
                             d["parts"][1]["dofs"][0].__setitem__("limits", [-1, 1])))
    model = parse_preset(doc)
    assert type(model.parts[1].length) is float and model.parts[1].length == 250.0
    assert (model.parts[1].dofs[0].lower, model.parts[1].dofs[0].upper) == (-1.0, 1.0)


def test_load_preset_refuses_unreadable_files(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("[model]\nname = 'caf\xe9'\n".encode("latin-1"))
    with pytest.raises(InputError, match=r"latin1\.toml: not UTF-8 text"):
        load_preset(bad)
    huge = tmp_path / "huge.toml"
    huge.write_text("[model]\nname = 'x'\n[[parts]]\nlength = " + "9" * 5000 + "\n")
    with pytest.raises(InputError, match=r"huge\.toml: not valid TOML"):
        load_preset(huge)
