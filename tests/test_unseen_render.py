"""The unseen evaluation family's renderer (benchmarks/unseen/): geometry, bodies, rigs, sequence folders."""

from __future__ import annotations

import hashlib
import sys
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from markerless.cameras import Camera, look_at
from markerless.errors import InputError
from markerless.io.sequence import open_sequence
from markerless.joints import JOINT_INDEX
from markerless.mocap import load_motion_joints

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from unseen import bodies  # noqa: E402
from unseen.primitives import (BOX, ELLIPSOID, ROUND_CONE, Primitives, concatenate, image_boxes,  # noqa: E402
                               intersect, occluded, raycast)
from unseen.render import pixel_rays  # noqa: E402
from unseen.rigs import HEADLINE, RigSpec, full_view, random_rig  # noqa: E402
from unseen.sequence import MotionSpec, SequenceSpec, bound_points, render_sequence  # noqa: E402


def camera(size=(96, 72), eye=(0.0, -1500.0, 300.0), target=(0.0, 0.0, 0.0), f=150.0,
           dist=(-0.12, 0.03, 0.001, -0.0008, 0.0)) -> Camera:
    """A small camera with real distortion looking at the origin."""
    R, t = look_at(np.array(eye), np.array(target))
    K = np.array([[f, 0, (size[0] - 1) / 2 + 1.3], [0, f, (size[1] - 1) / 2 - 0.7], [0, 0, 1]])
    return Camera.from_rotation("C1", size, K, np.array(dist), R, t)


def solids(*rows) -> Primitives:
    """Primitives from (kind, a, b, size, frame) rows."""
    kind, a, b, size, frame = zip(*rows)
    n = len(rows)
    return Primitives(tuple(f"s{i}" for i in range(n)), np.array(kind), np.array(a, float), np.array(b, float),
                      np.array(size, float), np.array(frame, float), np.zeros(n, int), np.zeros(n, int))


def mask_of(prims: Primitives, cam: Camera) -> np.ndarray:
    rays = pixel_rays(cam)
    return raycast(prims, cam.center, rays, image_boxes(prims, cam)).index >= 0


def ray_distance(points: np.ndarray, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """Distance of points (Q, 3) from every ray's half-line (P, 3): (P, Q)."""
    w = points[None] - origin                                     # (1, Q, 3)
    t = np.clip(np.einsum("pi,pqi->pq", rays, np.broadcast_to(w, (len(rays),) + w.shape[1:])), 0, None)
    return np.linalg.norm(w - t[..., None] * rays[:, None, :], axis=-1)


ROT = np.eye(3)
TILT = cv2.Rodrigues(np.array([0.3, -0.5, 0.8]))[0]


# --------------------------------------------------------------------------- solids


@pytest.mark.parametrize("ra, rb", [(60.0, 60.0), (90.0, 35.0), (30.0, 80.0)])
def test_round_cone_silhouette_matches_a_point_test(ra, rb):
    """The ray-cast silhouette of a (tapered) capsule is the set of rays that pass within r(λ) of a point
    C(λ) of its axis for some λ: the round cone is the union of those balls."""
    cam = camera()
    A, B = np.array([-260.0, 40.0, -120.0]), np.array([230.0, -60.0, 170.0])
    mask = mask_of(solids((ROUND_CONE, A, B, (ra, rb, 0.0), ROT)), cam)
    lam = np.linspace(0, 1, 4001)
    centres, radii = A + lam[:, None] * (B - A), ra + lam * (rb - ra)
    rays = pixel_rays(cam).reshape(-1, 3)
    gap = (ray_distance(centres, cam.center, rays) - radii).min(axis=1).reshape(mask.shape)  # <= 0: the ray hits
    sure = np.abs(gap) > 0.05
    assert mask.sum() > 500 and (~mask).sum() > 500
    assert np.array_equal(mask[sure], (gap <= 0)[sure])
    assert (~sure).mean() < 0.002  # rays grazing the surface within 0.05 mm


def test_round_cone_surface_projects_inside_its_silhouette():
    """Points on the surface (projected with the camera's distortion) fall on the silhouette."""
    cam = camera()
    A, B, ra, rb = np.array([-200.0, 0.0, -100.0]), np.array([220.0, 30.0, 150.0]), 70.0, 40.0
    mask = mask_of(solids((ROUND_CONE, A, B, (ra, rb, 0.0), ROT)), cam)
    rng = np.random.default_rng(0)
    lam = rng.uniform(0, 1, 4000)
    d = rng.standard_normal((4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    inside = A + lam[:, None] * (B - A) + 0.98 * (ra + lam * (rb - ra))[:, None] * d   # inside the hull
    uv = np.rint(cam.project(inside)).astype(int)
    ok = (uv >= 0).all(1) & (uv[:, 0] < cam.size[0]) & (uv[:, 1] < cam.size[1])
    assert ok.sum() > 3000
    near = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0  # a point near the outline rounds
    assert near[uv[ok, 1], uv[ok, 0]].all() and mask[uv[ok, 1], uv[ok, 0]].mean() > 0.95  # to a pixel next to it


@pytest.mark.parametrize("kind", [ELLIPSOID, BOX])
def test_ellipsoid_and_box_hits_match_points_sampled_along_the_rays(kind):
    cam = camera()
    c, size = np.array([20.0, 10.0, -15.0]), np.array([230.0, 120.0, 70.0])
    prims = solids((kind, c, np.zeros(3), size, TILT))
    rays = pixel_rays(cam)
    hits = raycast(prims, cam.center, rays, image_boxes(prims, cam))
    t = np.linspace(1000.0, 2200.0, 2401)
    local = ((cam.center + t[None, :, None] * rays.reshape(-1, 1, 3)) - c) @ TILT / size   # (P, T, 3)
    inside = (np.linalg.norm(local, axis=-1) <= 1) if kind == ELLIPSOID else (np.abs(local) <= 1).all(-1)
    sampled = inside.any(axis=1).reshape(hits.t.shape)
    mask = hits.index >= 0
    assert mask.sum() > 500
    assert (mask != sampled).mean() < 0.003  # sampling at 0.5 mm steps may miss a grazing ray
    first = np.where(inside.any(1), t[inside.argmax(1)], np.inf).reshape(mask.shape)
    both = mask & sampled
    assert np.abs(hits.t[both] - first[both]).max() < 0.6
    normals = hits.normal[mask]
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert (np.einsum("pi,pi->p", normals, rays[mask]) < 0).all()  # facing the camera


def test_mask_is_the_union_of_the_solids_and_the_nearest_wins():
    cam = camera()
    prims = solids((ROUND_CONE, (-250, 0, -100), (200, 0, 120), (50, 30, 0), ROT),
                   (ELLIPSOID, (40, -150, 0), (0, 0, 0), (90, 40, 160), TILT),
                   (BOX, (-60, 120, 60), (0, 0, 0), (120, 80, 60), TILT.T))
    rays = pixel_rays(cam)
    hits = raycast(prims, cam.center, rays, image_boxes(prims, cam))
    alone = [raycast(prims.subset([k]), cam.center, rays, image_boxes(prims.subset([k]), cam)) for k in range(3)]
    assert np.array_equal(hits.index >= 0, np.logical_or.reduce([a.index >= 0 for a in alone]))
    assert np.array_equal(hits.t, np.minimum.reduce([a.t for a in alone]))
    assert all((hits.index == k).any() for k in range(3))
    # a room in front of everything hides it all; one behind hides nothing
    assert not (raycast(prims, cam.center, rays, image_boxes(prims, cam), t_max=np.full(hits.t.shape, 10.0)).index >= 0).any()


def test_shadow_rays_and_reflection():
    prims = solids((ELLIPSOID, (0, 0, 900), (0, 0, 0), (150, 150, 400), ROT))
    light = np.array([0.0, 0.6, 0.8])
    floor = np.array([[0.0, -900 * 0.75, 0.0], [0.0, -500.0, 0.0], [0.0, 0.0, 0.0], [400.0, -675.0, 0.0]])
    assert occluded(prims, floor, light).tolist() == [True, True, False, False]
    # a reflected solid is the mirror image: mirrored rays meet it where the rays meet the original
    tilted = solids((BOX, (50, 20, 0), (0, 0, 0), (200, 90, 60), TILT),
                    (ELLIPSOID, (-30, 40, 10), (0, 0, 0), (150, 60, 90), TILT),
                    (ROUND_CONE, (-100, 0, -50), (120, 60, 80), (70, 30, 0), TILT))
    mirrored = tilted.reflected()
    assert np.allclose(np.linalg.det(mirrored.frame), 1.0)
    rng = np.random.default_rng(1)
    O = np.array([300.0, -1400.0, 400.0])
    D = (rng.uniform(-150, 150, (3000, 3)) - O)
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    M = np.array([-1.0, 1.0, 1.0])
    for k in range(3):
        t1, n1 = intersect(tilted, k, O, D)
        t2, n2 = intersect(mirrored, k, O * M, D * M)
        hit = np.isfinite(t1)
        assert 300 < hit.sum() < 2900 and np.array_equal(hit, np.isfinite(t2))
        assert np.allclose(t1[hit], t2[hit]) and np.allclose(n1[hit] * M, n2[hit])


# --------------------------------------------------------------------------- bodies


@pytest.mark.parametrize("name", ["16_27", "131_01"])
def test_landmarks_sit_on_the_ground_truth_joints(name, cmu_clip):
    """Both CMU export styles: the body's landmarks are the contract's 15 joints (load_motion_joints)."""
    path = cmu_clip(name)
    skel = bodies.load_skeleton(path)
    joints, _ = load_motion_joints(path)
    bodies.check_joints(skel, joints)
    assert np.allclose(np.linalg.det(skel.frames), 1.0)
    spine = skel.positions[:, [bodies.LANDMARK_INDEX[n] for n in ("hips", "spine", "spine1", "neck")]]
    assert (np.linalg.norm(np.diff(spine, axis=1), axis=-1).sum(1) > 150).all()  # a spine chain, not one point


def test_mirrored_motion_swaps_sides(cmu_clip):
    path = cmu_clip("16_27")
    skel = bodies.load_skeleton(path)
    joints, _ = load_motion_joints(path)
    mirrored, mj = bodies.mirror(skel), bodies.mirror_joints(joints)
    flip = np.array([-1.0, 1.0, 1.0])
    assert np.allclose(mj[:, JOINT_INDEX["l_wrist"]], joints[:, JOINT_INDEX["r_wrist"]] * flip)
    assert np.allclose(mj[:, JOINT_INDEX["pelvis"]], joints[:, JOINT_INDEX["pelvis"]] * flip)
    assert np.allclose(bodies.skeleton_joints(mirrored), mj)
    assert np.allclose(bodies.mirror(mirrored).positions, skel.positions)
    assert np.allclose(np.linalg.det(mirrored.frames), 1.0)
    for s, j in ((skel, joints), (mirrored, mj)):  # the person's left is on the left of its hips' frame
        left = s.frames[:, bodies.LANDMARK_INDEX["hips"], :, 0]
        assert (np.einsum("fi,fi->f", j[:, JOINT_INDEX["l_hip"]] - j[:, JOINT_INDEX["r_hip"]], left) > 0).all()
        forward = s.frames[:, bodies.LANDMARK_INDEX["hips"], :, 2]
        toes = s.positions[:, bodies.LANDMARK_INDEX["l_toe_tip"]] - s.positions[:, bodies.LANDMARK_INDEX["l_ankle"]]
        assert np.median(np.einsum("fi,fi->f", toes, forward)) > 0  # and the toes point forward
    # the body follows: its left hand is at the mirrored motion's left wrist
    prims = bodies.pose_body(bodies.BodyParams(), mirrored.positions[0], mirrored.frames[0])
    hand = prims.a[prims.names.index("l_hand")]
    assert np.linalg.norm(hand - mj[0, JOINT_INDEX["l_wrist"]]) < 150
    assert np.linalg.norm(hand - mj[0, JOINT_INDEX["r_wrist"]]) > np.linalg.norm(hand - mj[0, JOINT_INDEX["l_wrist"]])


def test_the_torso_bends_with_the_spine(cmu_clip):
    """Same pelvis and neck, a bent against a straight spine: the silhouettes differ."""
    skel = bodies.load_skeleton(cmu_clip("16_27"))
    P, Fr = skel.positions[0].copy(), skel.frames[0].copy()
    L = bodies.LANDMARK_INDEX
    bent_P, bent_F = P.copy(), Fr.copy()
    forward = Fr[L["hips"]][:, 2]
    left = Fr[L["hips"]][:, 0]
    for name, shift, angle in (("spine", 45.0, 0.35), ("spine1", 30.0, 0.2), ("lower_back", 0.0, 0.35)):
        bent_P[L[name]] += shift * forward
        bent_F[L[name]] = cv2.Rodrigues(angle * left)[0] @ Fr[L[name]]
    params = bodies.BodyParams()
    straight, bent = bodies.pose_body(params, P, Fr), bodies.pose_body(params, bent_P, bent_F)
    for n in ("pelvis", "neck", "head", "l_thigh"):  # the rest of the body has not moved
        k = straight.names.index(n)
        assert np.allclose(straight.a[k], bent.a[k]) and np.allclose(straight.frame[k], bent.frame[k])
    centre = P[L["spine"]]
    side = camera(size=(120, 120), eye=centre + 2500 * left, target=centre, f=220.0)
    a, b = mask_of(straight, side), mask_of(bent, side)
    iou = (a & b).sum() / (a | b).sum()
    assert a.sum() > 1500 and iou < 0.95


# --------------------------------------------------------------------------- rigs


def test_headline_cameras_see_the_whole_person(cmu_clip):
    skel = bodies.load_skeleton(cmu_clip("16_27"))
    prims = [bodies.pose_body(bodies.BodyParams(), skel.positions[f], skel.frames[f]) for f in range(0, len(skel), 4)]
    points = bound_points(prims)
    spec = RigSpec(cameras=7, size=(320, 240))
    for seed in range(3):
        rig = random_rig(spec, points, np.random.default_rng(seed))
        assert len(rig) == 7 and len(set(rig.names)) == 7
        assert full_view(rig.subset(rig.names[:HEADLINE]), points, spec.margin_px).all()
        assert np.abs(rig.dist[:, :2]).max() > 0.005  # real distortion
        az = np.degrees(np.arctan2(*(rig.centers[:HEADLINE, :2] - points.reshape(-1, 3)[:, :2].mean(0)).T[::-1]))
        gaps = np.sort((np.diff(np.sort(az)).tolist() + [360 - np.ptp(az)]))
        assert gaps.min() > 30 and gaps.max() < 150  # spread around the person, not evenly
        heights = rig.centers[:, 2]
        assert (heights >= spec.height_mm[0]).all() and (heights <= spec.height_mm[1]).all()
    with pytest.raises(InputError, match="field of view"):
        random_rig(RigSpec(cameras=4, size=(320, 240), distance_mm=(1300.0, 1400.0), max_hfov_deg=40.0,
                           hfov_deg=(30.0, 35.0), clearance_mm=100.0), points, np.random.default_rng(0))


# --------------------------------------------------------------------------- sequence folders


def small_spec(clip: Path, **kw) -> SequenceSpec:
    """Three frames of ``clip`` (CMU 23_22) on a small 5-camera rig."""
    motion = MotionSpec(clip=clip, start=10, frames=3, mirror=True, heading_deg=40.0, offset_mm=(100.0, 0.0))
    return SequenceSpec(name="tiny", motion=motion, seed=7, rig=RigSpec(cameras=5, size=(200, 150)), **kw)


def digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_sequence_folder_is_deterministic_and_opens_without_masks(tmp_path, cmu_clip):
    spec = small_spec(cmu_clip("23_22"))
    stats = render_sequence(spec, tmp_path / "a", log=lambda m: None)
    render_sequence(spec, tmp_path / "b", log=lambda m: None)
    a, b = digest(tmp_path / "a"), digest(tmp_path / "b")
    assert a == b and len(a) > 30  # bit for bit
    seq = open_sequence(tmp_path / "a")
    assert seq.n_frames == 3 and seq.camera_names == ("C1", "C2", "C3", "C4", "C5")
    assert not any(seq.has_masks(c) for c in seq.camera_names)
    assert all(seq.has_background(c) for c in seq.camera_names)
    assert not (tmp_path / "a" / "masks").exists() and seq.init_joints_path and seq.groundtruth_path
    assert np.abs(seq.rig.dist).max() > 0
    assert stats["headline"] == ["C1", "C2", "C3", "C4"] and min(stats["mask_pixels_min"].values()) > 0
    truth = cv2.imread(str(tmp_path / "a" / "truth" / "masks" / "C2" / "000001.png"), cv2.IMREAD_GRAYSCALE)
    assert truth.shape == (150, 200) and set(np.unique(truth)) == {0, 255}
    joints, _ = load_motion_joints(spec.motion.clip)
    from markerless.io.joints_csv import read_joints_csv
    _, gt = read_joints_csv(seq.groundtruth_path)
    mirrored = bodies.mirror_joints(joints)[10:13]
    step = np.diff(gt, axis=0)  # the same motion, moved rigidly: frame-to-frame distances kept
    assert np.allclose(np.linalg.norm(step, axis=-1), np.linalg.norm(np.diff(mirrored, axis=0), axis=-1))
    # the headline cameras see the whole person: the exact masks never touch the border
    for cam in seq.camera_names[:HEADLINE]:
        m = cv2.imread(str(tmp_path / "a" / "truth" / "masks" / cam / "000002.png"), cv2.IMREAD_GRAYSCALE) > 0
        assert m.any() and not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())
    # a different seed is another person, rig and room
    other = render_sequence(SequenceSpec(**{**spec.__dict__, "seed": 8}), tmp_path / "c", log=lambda m: None)
    assert other["camera_height_mm"] != stats["camera_height_mm"]


def test_variants_without_plates_and_with_a_distractor(tmp_path, cmu_clip):
    walk = cmu_clip("23_22")
    spec = small_spec(walk, plates=False)
    render_sequence(spec, tmp_path / "np", log=lambda m: None)
    seq = open_sequence(tmp_path / "np")
    assert not (tmp_path / "np" / "background").exists() and not any(seq.has_background(c) for c in seq.camera_names)
    other = MotionSpec(clip=cmu_clip("131_01"), start=0, frames=3)
    stats = render_sequence(small_spec(walk, distractor=other), tmp_path / "d", log=lambda m: None)
    seen = [v for v, n in enumerate(stats["distractor"]["pixels_per_view"]) if n > 0]
    assert 1 <= len(seen) <= 2
    # the exact masks hold the subject only
    plain = render_sequence(small_spec(walk), tmp_path / "p", log=lambda m: None)
    for cam in ("C1", "C2"):
        a = cv2.imread(str(tmp_path / "d" / "truth" / "masks" / cam / "000000.png"), cv2.IMREAD_GRAYSCALE)
        b = cv2.imread(str(tmp_path / "p" / "truth" / "masks" / cam / "000000.png"), cv2.IMREAD_GRAYSCALE)
        assert (a > 0).sum() <= (b > 0).sum() and ((a > 0) & ~(b > 0)).sum() == 0
    assert plain["cameras"] == stats["cameras"]


def test_bad_window_is_an_input_error(tmp_path, cmu_clip):
    spec = small_spec(cmu_clip("23_22"))
    bad = SequenceSpec(**{**spec.__dict__, "motion": MotionSpec(clip=spec.motion.clip, start=80, frames=50)})
    with pytest.raises(InputError, match="do not lie in the clip"):
        render_sequence(bad, tmp_path / "x", log=lambda m: None)
    with pytest.raises(InputError, match="3 to 8 cameras"):
        RigSpec(cameras=9)


def test_concatenate_keeps_owners():
    a = solids((ELLIPSOID, (0, 0, 0), (0, 0, 0), (1, 1, 1), ROT))
    b = Primitives(("x",), np.array([BOX]), np.zeros((1, 3)), np.zeros((1, 3)), np.ones((1, 3)), np.eye(3)[None],
                   np.array([6]), np.array([1]))
    both = concatenate([a, b])
    assert both.names == ("s0", "x") and both.owner.tolist() == [0, 1] and both.material.tolist() == [0, 6]


# --------------------------------------------------------------------------- the recipe file


def test_recipe_file_parses_and_hashes(tmp_path, cmu_dir, cmu_clip):
    from make_unseen import RECIPES, load_family, recipe_record

    doc = tomllib.loads(RECIPES.read_text())
    for name in {t["clip"] for t in doc["sequence"] + doc["variant"]} | {doc["family"]["distractor_clip"]}:
        cmu_clip(name)  # skipped unless every clip of the family is there
    family = load_family()
    assert len(family.sequences) == 8 and len(family.variants) == 2
    assert all(r.spec.motion.mirror and r.source_set in ("test", "tuning") for r in family.sequences)
    assert all(4 <= r.spec.rig.cameras <= 8 and r.headline == ("C1", "C2", "C3", "C4") for r in family.sequences)
    assert {r.spec.plates for r in family.variants} == {False, True} and any(r.spec.distractor for r in family.variants)
    quick = family.selection(quick=True)
    assert quick and all(r.quick and r.spec.motion.frames <= 30 and r.folder_name.endswith("-first30") for r in quick)
    record = recipe_record(family.sequences[0])
    assert record == recipe_record(family.sequences[0]) and str(cmu_dir) not in str(record)
    text = RECIPES.read_text()
    edited = tmp_path / "unseen.toml"
    edited.write_text(text.replace("heading_deg = 57.0", "heading_deg = 58.0", 1))
    assert recipe_record(load_family(edited).sequences[0])["hash"] != record["hash"]
    edited.write_text(text.replace("heading_deg = 57.0", "heading = 57.0", 1))
    with pytest.raises(InputError, match="unknown keys"):
        load_family(edited)
    edited.write_text(text.replace("cameras = 5, size", "lenses = 5, size", 1))
    with pytest.raises(InputError, match="unknown rig keys"):
        load_family(edited)


def test_tuning_family_draws_only_tuning_clips_apart_from_the_unseen_family(cmu_clip):
    """benchmarks/unseen_tuning.toml: the tuning clips, not mirrored, none of the family's seeds."""
    from make_unseen import load_family
    from tune import TUNING_FAMILY

    for name in {t["clip"] for t in tomllib.loads(TUNING_FAMILY.read_text())["sequence"]}:
        cmu_clip(name)
    tuning, family = load_family(TUNING_FAMILY), load_family()
    assert tuning.sequences and all(r.source_set == "tuning" and not r.spec.motion.mirror for r in tuning.sequences)
    assert all(r.headline == ("C1", "C2", "C3", "C4") for r in tuning.sequences)
    seeds = {r.table["seed"] for r in family.sequences + family.variants}
    assert not seeds & {r.table["seed"] for r in tuning.sequences}
    assert not {r.name for r in tuning.sequences} & {r.name for r in family.sequences + family.variants}


def test_tune_pairs_each_setting_with_the_first_seed_by_seed():
    """benchmarks/tune.py's rule for adopting a setting: the paired difference beyond twice its standard error."""
    from tune import paired_difference

    reference = np.array([36.0, 30.0, 34.0, 32.0])
    assert paired_difference(reference - np.array([2.0, 2.2, 1.8, 2.0]), reference).strip().startswith("-2.0 ± 0.1 mm")
    assert "4 of 4 seeds nearer; beyond" in paired_difference(reference - 2.0 + np.array([0, .1, -.1, 0]), reference)
    noisy = paired_difference(reference + np.array([-3.0, 2.0, -2.0, 2.6]), reference)  # the seeds disagree
    assert noisy.strip().startswith("-0.1 ±") and "2 of 4 seeds nearer; within" in noisy
