"""Finding the person's first pose from the images alone (``markerless init``).

A tracker needs a starting pose. Without motion capture nobody can write the 15
joints of ``init_joints.csv`` in world millimetres, so this stage finds them from
the foreground of one frame:

1. **Where.** The visual hull (Laurentini 1994): a point of space belongs to the
   person when it projects onto the foreground in the views that see it. It is
   evaluated on a voxel grid over the floor area the cameras surround, coarsely,
   then finely around the largest connected blob (:func:`locate_person`). The
   blob gives the person's position on the floor and height (its top is the top
   of the head).
2. **How big.** The body model sized to that height (:func:`sized_model`), twice
   (:func:`sized_bodies`): with the preset's own proportions, and with those of the 15
   joints on motion-capture skeletons, learnt from the tuning clips
   (:func:`load_proportions`; on CMU's skeletons the pelvis sits 100 mm above the hips'
   centres and the neck, where the clavicles branch, only 0.17 of the height above the
   pelvis). Silhouettes do not tell where the joint centres lie inside a body, so both
   are searched (steps 3 and 4). One frame tells them apart poorly: the run chooses
   between the two poses over its first frames, after fitting each body's radii
   (:func:`markerless.track.likeliest_start`, :mod:`markerless.shape`).
3. **Which pose, facing where.** Poses of real motion (:func:`prior_states`: the
   built-in walk of :mod:`markerless.synth.gait`, standing with the arms down, in
   an A- and a T-pose, and any clips the caller gives) are put at the blob, turned to ``headings`` headings and all
   scored in one batch with the tracker's own likelihood. The best of each quarter
   of headings are refined apart (:func:`search_pose`): layers of an annealed
   search (weigh by β·ℓ with β chosen for a survival rate, resample, diffuse with
   a shrinking noise; Deutscher & Reid) interleaved with a search of each limb
   drawn uniformly within its joint limits, then of each of its distal parts with
   the twist of the part above (:func:`search_groups`): arms raised in a T-pose
   are found though no prior pose has them. Of ``hull_pool`` times as many draws as
   are scored, only those whose bones lie most in the visual hull of step 1 are
   scored (:func:`_in_hull`; the 3D evidence of Mikić et al. 2003 and Cheung et al.
   2003, used here as a cheap filter of the proposals).
4. **Facing which way.** Silhouettes look almost the same from the front and the
   back. The user may say which way the person faces (``TrackConfig.facing``, passed
   as ``travel``). Where the person walks (the blob moves by more than
   :data:`MOVING_MM` over :data:`MOTION_FRAMES` frames) the heading is taken
   within 90° of the direction of travel. Otherwise the best pose is put
   against its *twin* (:func:`coronal_twin`): the same joints reflected through
   the body's coronal plane and relabelled left for right, which is what the
   same silhouettes show of a person facing the other way; the twin is refined
   like a sector, and the better of the two wins.
   :attr:`FirstPose.ambiguous` says when the loser scored within
   :data:`AMBIGUOUS_MARGIN` of the winner, and always for a person who stands
   still: there the likelihood prefers the true heading to the twin's by less than
   one log unit, no more than two climbs of the same pose differ, and a third of the
   standing starts of ``benchmarks/standing_starts.py`` come out backwards.

The result's :attr:`FirstPose.confidence` is the silhouette agreement of the
posed model with the frame's foreground, the Dice coefficient 2|M∩S| / (|M| + |S|)
averaged over the views: 1 for a perfect overlap; the model's cones cover only
part of a clothed person, so even a right pose stays well below 1 (0.7-0.85 on
the project's renders).

The search never sees an image: it is given a ``score(states (N, D)) ->
LikelihoodResult`` callable (:class:`markerless.likelihood.FrameScore`), so it
can be tested with any score.

References
----------
- A. Laurentini, "The visual hull concept for silhouette-based image
  understanding", IEEE TPAMI 16(2):150-162, 1994.
- J. Deutscher and I. Reid, "Articulated body motion capture by stochastic
  search", IJCV 61(2):185-205, 2005 (annealing layers, survival rate).
- I. Mikić, M. Trivedi, E. Hunter, P. Cosman, "Human body model acquisition and
  tracking using voxel data", IJCV 53(3):199-223, 2003; K. M. Cheung, S. Baker,
  T. Kanade, "Shape-from-silhouette of articulated objects and its use for human
  body kinematics estimation and motion capture", CVPR 2003 (the hull as 3D evidence).
- D. A. Winter, "Biomechanics and Motor Control of Human Movement", 4th ed.,
  Wiley, 2009, ch. 4 (segment lengths as fractions of height: the ankle at 0.039 H).
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from markerless.body import BodyModel, joint_positions
from markerless.body.kinematics import standing_height
from markerless.cameras import Rig
from markerless.dynamics import predict
from markerless.errors import InputError
from markerless.filters.annealing import annealing_noise_scales, beta_for_survival
from markerless.filters.hpf import limb_masks, redraw_range
from markerless.filters.resampling import resample
from markerless.filters.weights import as_log_weights, normalise
from markerless.joints import JOINT_INDEX
from markerless.schema import COUNT, NON_NEGATIVE, OPEN_UNIT, POSITIVE, check_fields, setting
from markerless.scoring import ScoreFn

__all__ = [
    "AMBIGUOUS_MARGIN",
    "InitSettings",
    "Inside",
    "PersonBlob",
    "PoseSearch",
    "hull_occupancy",
    "load_proportions",
    "locate_person",
    "calibration_poses",
    "coronal_twin",
    "prior_states",
    "refine",
    "search_groups",
    "search_pose",
    "silhouette_dice",
    "sized_bodies",
    "sized_model",
    "standing_root_height",
]

ANKLE_HEIGHT = 0.039
"""The ankle's height above the floor as a fraction of the body's height (Winter 2009)."""

MOVING_MM = 150.0
"""How far the blob must move over :data:`MOTION_FRAMES` frames for the heading to follow the travel."""

MOTION_FRAMES = 15
"""Frames between the two looks at the blob that tell the direction of travel."""

AMBIGUOUS_MARGIN = 0.5
"""Log-likelihood within which a pose facing the other way makes the heading ambiguous."""

BONES = np.array([[JOINT_INDEX[a], JOINT_INDEX[b]] for a, b in (
    ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"),
    ("l_hip", "l_knee"), ("l_knee", "l_ankle"), ("r_hip", "r_knee"), ("r_knee", "r_ankle"), ("neck", "head"))])
"""The bones whose points a limb draw must put in the visual hull, (B, 2) joint indices."""

BONE_STEPS = np.linspace(0.0, 1.0, 5)[1:]
"""Where along each bone its points lie (its far joint included)."""

Inside = Callable[[NDArray[np.float64]], NDArray[np.bool_]]
"""A hull test: points (P, 3) world mm -> (P,) bool."""

LIMBS = ("l_uarm", "r_uarm", "l_thigh", "r_thigh", "head")
"""The subtrees the first-pose search redraws whole (those the model has)."""


@dataclass(frozen=True)
class InitSettings:
    """Settings of the first-pose search (validated on construction)."""

    coarse_voxel: float = setting(100.0, "Voxel of the visual hull's coarse pass, mm.", POSITIVE)
    fine_voxel: float = setting(40.0, "Voxel of the visual hull's fine pass, mm.", POSITIVE)
    ceiling: float = setting(2400.0, "Top of the searched volume above the floor, mm.", POSITIVE)
    headings: int = setting(16, "Headings tried for every prior pose, evenly over 360°.", COUNT)
    sectors: int = setting(4, "Sectors of headings refined apart.", COUNT)
    seeds: int = setting(12, "Best prior hypotheses of each sector that seed its refinement.", COUNT)
    layers: int = setting(8, "Annealing layers of a sector's refinement.", COUNT)
    particles: int = setting(300, "Particles per annealing layer.", COUNT)
    survival_rate: float = setting(0.5, "α of the annealing: the fraction kept per layer.", OPEN_UNIT)
    limb_draws: int = setting(150, "Uniform draws per limb group in the limb search.", COUNT)
    limb_rounds: int = setting(3, "Rounds of the limb search between the annealing layers.", NON_NEGATIVE)
    hull_pool: int = setting(8, "Limb draws made per draw scored: those whose bones lie most in the visual "
                                "hull are scored (1: every draw is).", COUNT)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.sectors > self.headings:
            raise InputError(f"at most headings = {self.headings}, got {self.sectors}", field="sectors")


# ------------------------------------------------------------------ where


def hull_occupancy(rig: Rig, masks: NDArray[np.bool_], points: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Which points lie inside the visual hull of the masks.

    A point is inside when at least two views see it (it projects inside their
    images, in front of them) and it lies on the foreground of all of them, or of
    all but one where four or more see it (a hole in one view's mask does not cut
    the person in two).

    rig: V cameras; masks (V, H, W) bool (each view's own image in its top-left
    corner when sizes differ); points (P, 3) world mm -> (P,) bool.
    """
    V = masks.shape[0]
    uv = np.rint(rig.project(points))  # (V, P, 2)
    front = rig.depth(points) > 0  # (V, P)
    u, v = uv[..., 0], uv[..., 1]
    W, H = rig.sizes[:, 0, None], rig.sizes[:, 1, None]  # (V, 1) each camera's own size
    seen = front & (u >= 0) & (u < W) & (v >= 0) & (v < H)  # (V, P)
    views = np.arange(V)[:, None]
    on = seen & masks[views, np.where(seen, v, 0).astype(np.intp), np.where(seen, u, 0).astype(np.intp)]
    n_seen, n_on = seen.sum(axis=0), on.sum(axis=0)
    return (n_seen >= 2) & (n_on >= n_seen - (n_seen >= 4))


def _grid(lo: NDArray[np.float64], hi: NDArray[np.float64], step: float) -> tuple[NDArray[np.float64], tuple]:
    """Voxel centres of the box [lo, hi] (3,) at ``step`` mm -> (P, 3) and the grid's shape."""
    axes = [np.arange(a + step / 2, b, step) for a, b in zip(lo, hi)]
    shape = tuple(len(a) for a in axes)
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3), shape


def _floor_box(rig: Rig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(lo (2,), hi (2,)): the floor area the cameras surround, widened by a metre (4 m square
    ahead of cameras that stand in a line)."""
    centres = rig.centers[:, :2]
    lo, hi = centres.min(axis=0) - 1000.0, centres.max(axis=0) + 1000.0
    if np.any(hi - lo < 3000.0):
        mid = (lo + hi) / 2
        lo, hi = mid - 4000.0, mid + 4000.0
    return lo, hi


def _largest_blob(occupied: NDArray[np.bool_], shape: tuple) -> NDArray[np.bool_]:
    """The largest 26-connected component of an occupancy grid, flat (P,) bool."""
    labels, n = ndimage.label(occupied.reshape(shape), structure=np.ones((3, 3, 3)))
    if n == 0:
        return np.zeros(occupied.size, dtype=bool)
    sizes = np.bincount(labels.ravel())[1:]
    return (labels == 1 + int(np.argmax(sizes))).ravel()


@dataclass(frozen=True)
class PersonBlob:
    """The person's visual hull at one frame.

    points: (P, 3) centres of the occupied fine voxels, world mm; centre: (3,) their
    centroid; top: the highest voxel's top, mm (the top of the head).
    """

    points: NDArray[np.float64]
    centre: NDArray[np.float64]
    top: float


def locate_person(rig: Rig, masks: NDArray[np.bool_], settings: InitSettings = InitSettings(),
                  frame: int | None = None) -> PersonBlob:
    """The person's visual hull: a coarse pass over the floor, then a fine one around the largest blob.

    rig: V cameras (at least 2); masks (V, H, W) bool.

    Raises
    ------
    InputError
        (naming ``frame``) With fewer than 2 views, or when the views' foregrounds
        meet nowhere in space.
    """
    if len(rig) < 2:
        raise InputError("finding the person from the images needs at least 2 views (with one view, give "
                         "init_joints.csv)", frame=frame)
    lo, hi = _floor_box(rig)
    step = settings.coarse_voxel
    points, shape = _grid(np.r_[lo, 0.0], np.r_[hi, settings.ceiling], step)
    blob = _largest_blob(hull_occupancy(rig, masks, points), shape)
    if not blob.any():
        raise InputError("no person found: the views' foregrounds meet nowhere in space (empty masks, or a "
                         "wrong calibration?)", frame=frame)
    box_lo = np.maximum(points[blob].min(axis=0) - 1.5 * step, [-np.inf, -np.inf, 0.0])
    box_hi = np.minimum(points[blob].max(axis=0) + 1.5 * step, [np.inf, np.inf, settings.ceiling])
    points, shape = _grid(box_lo, box_hi, settings.fine_voxel)
    blob = _largest_blob(hull_occupancy(rig, masks, points), shape)
    if blob.sum() < 8:
        raise InputError("no person found: the fine visual hull is empty", frame=frame)
    inside = points[blob]
    return PersonBlob(points=inside, centre=inside.mean(axis=0), top=float(inside[:, 2].max() + settings.fine_voxel / 2))


# ------------------------------------------------------------------ sizes and prior


Proportions = tuple[NDArray[np.float64], NDArray[np.float64]]
"""A body's lengths (K,) and offsets (K, 3) as fractions of its standing height."""


def load_proportions(model: BodyModel) -> Proportions | None:
    """The proportions of the 15 joints on motion-capture skeletons shipped for ``model``'s preset:
    lengths ``(K,)`` and offsets ``(K, 3)`` as fractions of the standing height
    (``markerless/data/proportions_<name>.toml``, written by ``benchmarks/learn_proportions.py``
    from the tuning clips), or None where none ship."""
    ref = resources.files("markerless.data").joinpath(f"proportions_{model.name}.toml")
    if not ref.is_file():
        return None
    try:
        table = tomllib.loads(ref.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"is not valid TOML: {err}", path=str(ref)) from None
    missing = [p.name for p in model.parts if p.name not in table]
    if missing:
        raise InputError(f"has no proportions for the parts {missing}", path=str(ref))
    lengths, offsets = [], []
    for p in model.parts:
        entry = table[p.name]
        try:
            lengths.append(float(entry["length"]))
            offsets.append([float(v) for v in entry["offset"]])
        except (KeyError, TypeError, ValueError):
            raise InputError("needs a number length and an offset of 3 numbers", path=str(ref),
                             field=p.name) from None
        if len(offsets[-1]) != 3:
            raise InputError(f"needs an offset of 3 numbers, got {len(offsets[-1])}", path=str(ref),
                             field=f"{p.name}.offset")
    return np.array(lengths), np.array(offsets)


def sized_model(model: BodyModel, top: float, proportions: Proportions | None = None) -> BodyModel:
    """The preset scaled so that a person standing on the floor reaches ``top`` mm with the top of
    the head (the ankle at :data:`ANKLE_HEIGHT` of the height).

    Lengths and offsets keep the preset's proportions, or take ``proportions`` (lengths
    ``(K,)``, offsets ``(K, 3)`` as fractions of the height, :func:`load_proportions`);
    radii scale with the height.
    """
    if not top > 0:
        raise InputError(f"must be positive, got {top}", field="top")
    height = (1.0 - ANKLE_HEIGHT) * top
    radius_scale = height / standing_height(model)
    if proportions is not None:
        model = model.with_sizes(lengths=proportions[0] * height, offsets=proportions[1] * height)
    s = height / standing_height(model)  # the proportions' own height, brought to this one
    lengths = np.array([p.length for p in model.parts]) * s
    return model.with_sizes(lengths=lengths, offsets=model.offsets * s, radius_scale=radius_scale)


def sized_bodies(model: BodyModel, top: float) -> dict[str, BodyModel]:
    """The bodies a first-pose search tries, sized to ``top`` (:func:`sized_model`): ``"preset"``, the
    preset's own proportions, and ``"mocap"``, those of motion-capture skeletons where they ship
    (:func:`load_proportions`). The likelihood over the run's first frames chooses between
    them (module docstring, step 2); the preset comes first, so that where its body wins a
    search gives what it gave before the second body (its draws come first from the generator)."""
    bodies = {"preset": sized_model(model, top)}
    proportions = load_proportions(model)
    if proportions is not None:
        bodies["mocap"] = sized_model(model, top, proportions)
    return bodies


def standing_root_height(model: BodyModel, states: NDArray[np.float64], ankle: float) -> NDArray[np.float64]:
    """root_tz that puts the lower ankle of each pose ``ankle`` mm above the floor.

    states (N, D), their root at any height -> (N,) root heights, mm.
    """
    x = np.array(states, dtype=np.float64)
    x[:, model.dof_index("root_tz")] = 0.0
    ankles = joint_positions(model, x)[:, [JOINT_INDEX["l_ankle"], JOINT_INDEX["r_ankle"]], 2]  # (N, 2)
    return ankle - ankles.min(axis=1)


CALIBRATION_ABDUCTION_DEG = (0.0, 45.0, 90.0)
"""Arm abductions of the standing poses recordings often start with: arms down, the A-pose and the T-pose."""


def calibration_poses(model: BodyModel) -> NDArray[np.float64]:
    """Standing poses with the arms down, in an A-pose and in a T-pose: (3, D), root at the origin.

    The arms are raised by the model's ``l_shoulder_abd`` / ``r_shoulder_abd`` where it has them.
    """
    x = np.repeat(model.rest_state()[None], len(CALIBRATION_ABDUCTION_DEG), axis=0)
    for name in ("l_shoulder_abd", "r_shoulder_abd"):
        if name in model.dof_names:
            x[:, model.dof_index(name)] = np.deg2rad(CALIBRATION_ABDUCTION_DEG)
    return model.clip(x)


def prior_states(model: BodyModel, motions: tuple[NDArray[np.float64], ...] = (), n_gait: int = 60,
                 per_clip: int = 60) -> NDArray[np.float64]:
    """Poses of real motion as states of ``model``, root at the origin, heading 0.

    Standing with the arms down, in an A-pose and in a T-pose (:func:`calibration_poses`,
    the poses recordings often start with), one cycle of the built-in walk (``n_gait`` poses) and
    ``per_clip`` poses spread over each of ``motions`` (``(F, 15, 3)`` joints, e.g.
    CMU clips read with :func:`markerless.mocap.load_motion_joints`), each fitted
    with :func:`markerless.body.fit.fit_poses`. -> (P, D).
    """
    from markerless.body.fit import fit_poses, fit_subject
    from markerless.mocap import motion_joints
    from markerless.synth.gait import gait_motion

    walk = motion_joints(gait_motion(n_frames=n_gait, fps=float(n_gait), speed_mm_s=1200.0, radius_mm=np.inf))
    states = [calibration_poses(model)]
    for joints in (walk, *motions):
        joints = np.asarray(joints, dtype=np.float64)
        pick = np.unique(np.linspace(0, len(joints) - 1, min(per_clip, len(joints))).round().astype(int))
        subject = fit_subject(model, joints[pick[0]])
        states.append(fit_poses(subject.model, joints[pick], x0=subject.state))
    x = np.concatenate(states)
    for name in ("root_tx", "root_ty", "root_tz", "root_yaw"):
        x[:, model.dof_index(name)] = 0.0
    return model.clip(x)


# ------------------------------------------------------------------ search


def search_groups(model: BodyModel, heads: tuple[str, ...]) -> NDArray[np.bool_]:
    """The rotation groups a limb search redraws, ``(G, D)`` bool.

    Each named limb's subtree whole; then each of its parts below the first,
    with the twist of that part's parent (its rotation about the parent's own
    segment: the upper arm's ``shoulder_rot``, which swings a bent forearm). A
    uniform draw of a whole arm rarely puts the forearm right too; this second
    group finds it on the upper arm as drawn.
    """
    parts, whole = limb_masks(model, heads, field="limbs")
    groups = list(whole)
    rotations = np.asarray(model.is_rotation, dtype=bool)
    for i, head in enumerate(heads):
        for k in np.flatnonzero(parts[i]):
            own = (model.part_of_dof == k) & rotations
            if model.part_names[k] == head or not own.any():
                continue
            p = model.parents[k]
            along = model.segments[p] / max(np.linalg.norm(model.segments[p]), 1e-9)
            twist = (model.part_of_dof == p) & rotations & (np.abs(model.dof_axes @ along) > 0.99)
            groups.append(own | twist)
    return np.array(groups).reshape(-1, model.D)


def _in_hull(model: BodyModel, states: NDArray[np.float64], inside: Inside) -> NDArray[np.int64]:
    """How many of each state's :data:`BONES` points lie in the visual hull: states (S, D) -> (S,)."""
    joints = joint_positions(model, states)  # (S, J, 3)
    a, b = joints[:, BONES[:, 0]], joints[:, BONES[:, 1]]  # (S, B, 3)
    t = BONE_STEPS[None, None, :, None]
    points = a[:, :, None] + t * (b - a)[:, :, None]  # (S, B, T, 3)
    return inside(points.reshape(-1, 3)).reshape(len(states), -1).sum(axis=1)


def _search_groups(score: ScoreFn, model: BodyModel, x: NDArray[np.float64], lx: float, groups: NDArray[np.bool_],
                   draws: int, rng: np.random.Generator, inside: Inside | None = None, pool: int = 1
                   ) -> tuple[NDArray[np.float64], float, int]:
    """Each group of ``groups (G, D)`` redrawn ``draws`` times uniformly on ``x (D,)``, one after the
    other; the best whole body replaces ``x`` when it scores higher. -> (state, score, evaluations).

    With a hull test ``inside``, ``pool`` × ``draws`` are drawn and only the ``draws`` that put the most
    of their bones' points in the visual hull (:func:`_in_hull`; the first drawn among equals) are
    scored: a uniform draw rarely lands an arm where the person's is, and the hull says cheaply where
    it cannot be."""
    for group in groups:
        n = draws * (pool if inside is not None else 1)
        cand = np.repeat(x[None], n, axis=0)  # (S, D)
        cand[:, group] = rng.uniform(*redraw_range(cand[:, group], model.lower[group], model.upper[group]))
        if n > draws:
            cand = cand[np.argsort(-_in_hull(model, cand, inside), kind="stable")[:draws]]
        total = as_log_weights(score(cand).total)  # (S,)
        b = int(np.argmax(total))
        if total[b] > lx:
            x, lx = cand[b], float(total[b])
    return x, lx, len(groups) * draws


def _noise(model: BodyModel) -> NDArray[np.float64]:
    """(D,) the first annealing layer's noise: 80 mm across the floor, 40 mm up, 0.3 rad of
    heading, 0.2 rad for every other rotation."""
    sigma = np.where(model.is_rotation, 0.2, 40.0)
    for name, value in (("root_tx", 80.0), ("root_ty", 80.0), ("root_yaw", 0.3)):
        sigma[model.dof_index(name)] = value
    return sigma


def _anneal(score: ScoreFn, model: BodyModel, x: NDArray[np.float64], lx: NDArray[np.float64],
            groups: NDArray[np.bool_], rng: np.random.Generator, settings: InitSettings,
            inside: Inside | None = None) -> tuple[NDArray[np.float64], float, int]:
    """Annealing from the particles ``x (n, D)`` scored ``lx (n,)``, with the limb search on the best
    state between some of the layers (its draws picked by the hull test ``inside`` where given).
    -> (best state (D,), its score, evaluations)."""
    N, L = settings.particles, settings.layers
    sigma = np.sqrt(annealing_noise_scales(L, settings.survival_rate))[:, None] * _noise(model)  # (L, D)
    b = int(np.argmax(lx))
    best, best_ll, n_eval = x[b].copy(), float(lx[b]), 0
    search_after = set(np.linspace(0, L - 1, settings.limb_rounds).round().astype(int).tolist())
    for m in range(L):
        beta = beta_for_survival(lx, settings.survival_rate)  # D(β ℓ) = α
        ancestors = resample("systematic", normalise(beta * lx), N, rng)
        x = predict(x[ancestors], best, best, A=0.0, B=sigma[m], rng=rng, lower=model.lower, upper=model.upper)
        lx = as_log_weights(score(x).total)
        n_eval += N
        b = int(np.argmax(lx))
        if lx[b] > best_ll:
            best, best_ll = x[b].copy(), float(lx[b])
        if settings.limb_rounds and m in search_after:
            best, best_ll, n = _search_groups(score, model, best, best_ll, groups, settings.limb_draws, rng,
                                              inside, settings.hull_pool)
            n_eval += n
            w = int(np.argmin(lx))
            x[w], lx[w] = best, best_ll  # the searched body joins the set
    return best, best_ll, n_eval


@dataclass(frozen=True)
class PoseSearch:
    """What :func:`search_pose` found.

    state: (D,) the best state; log_likelihood: its score; evaluations: states scored;
    sector_states: (S, D) the best state of each heading sector, best first;
    sector_scores: (S,) their scores.
    """

    state: NDArray[np.float64]
    log_likelihood: float
    evaluations: int
    sector_states: NDArray[np.float64]
    sector_scores: NDArray[np.float64]


def search_pose(score: ScoreFn, model: BodyModel, prior: NDArray[np.float64], centre: NDArray[np.float64],
                rng: np.random.Generator, settings: InitSettings = InitSettings(),
                travel: NDArray[np.float64] | None = None, heading0: float = 0.0, inside: Inside | None = None
                ) -> PoseSearch:
    """The best state for one frame: prior poses × headings at the blob, refined sector by sector.

    The scan's hypotheses are kept apart by heading: each of ``settings.sectors``
    equal sectors of 360° is refined from its own ``seeds`` best (:func:`_anneal`),
    so that a body seen from behind cannot win only because its sector alone was
    refined; the best refined state wins.

    Parameters
    ----------
    score: the frame's likelihood, ``states (N, D) -> LikelihoodResult``.
    model: the (sized) body model.
    prior: (P, D) root-relative poses (:func:`prior_states`).
    centre: (3,) the person's position (the hull's centroid; x and y are used).
    rng: the generator of every draw.
    settings: the search's sizes.
    travel: (2,) the direction the person walks on the floor, or None: the winner
        then faces within 90° of it.
    heading0: the first of the evenly spaced headings tried (rad).
    inside: the frame's hull test (points (P, 3) -> (P,) bool, :func:`hull_occupancy`), which
        picks the limb draws that are scored (``settings.hull_pool``); None scores every draw.
    """
    ix, iy, iz, iyaw = (model.dof_index(n) for n in ("root_tx", "root_ty", "root_tz", "root_yaw"))
    headings = heading0 + 2 * np.pi * np.arange(settings.headings) / settings.headings  # (Hd,)
    hyp = np.repeat(prior, settings.headings, axis=0)  # (P·Hd, D)
    hyp[:, iyaw] = np.tile(headings, len(prior))
    hyp[:, ix], hyp[:, iy] = centre[0], centre[1]
    hyp[:, iz] = standing_root_height(model, hyp, ANKLE_HEIGHT * standing_height(model))
    hyp = model.clip(hyp)
    ll = as_log_weights(score(hyp).total)
    n_eval = len(hyp)
    sector = np.tile(np.arange(settings.headings) * settings.sectors // settings.headings, len(prior))
    groups = search_groups(model, tuple(n for n in LIMBS if n in model.part_names))
    found = []
    for k in range(settings.sectors):
        idx = np.flatnonzero(sector == k)
        top = idx[np.argsort(-ll[idx], kind="stable")[: settings.seeds]]
        x, lx, n = _anneal(score, model, hyp[top], ll[top], groups, rng, settings, inside)
        n_eval += n
        found.append((lx, x))
    order = sorted(range(len(found)), key=lambda i: -found[i][0])
    states = np.array([found[i][1] for i in order])
    scores = np.array([found[i][0] for i in order])
    pick = 0
    if travel is not None:
        facing = np.stack([np.cos(states[:, iyaw]), np.sin(states[:, iyaw])], axis=1) @ travel  # (S,)
        ahead = np.flatnonzero(facing > 0)
        pick = int(ahead[0]) if len(ahead) else 0
    return PoseSearch(state=states[pick].copy(), log_likelihood=float(scores[pick]), evaluations=n_eval,
                      sector_states=states, sector_scores=scores)


def coronal_twin(model: BodyModel, state: NDArray[np.float64]) -> NDArray[np.float64]:
    """The pose facing the other way that the same silhouettes show: state (D,) -> (D,).

    The joints are reflected through the body's coronal plane (vertical, through
    the pelvis, square to the heading) and their left and right labels
    exchanged; the state fitted to them (:func:`markerless.body.fit.fit_pose`,
    from the state turned by 180°) is the twin. A standing or T-posed body and its
    twin differ only in what faces forwards (the feet, the bend of knees and
    elbows).
    """
    from markerless.body.fit import fit_pose
    from markerless.triangulate import MIRROR

    iyaw = model.dof_index("root_yaw")
    joints = joint_positions(model, np.asarray(state, float)[None])[0]  # (J, 3)
    facing = np.array([np.cos(state[iyaw]), np.sin(state[iyaw]), 0.0])
    pelvis = joints[JOINT_INDEX["pelvis"]]
    reflected = joints - 2.0 * ((joints - pelvis) @ facing)[:, None] * facing
    x0 = np.array(state, dtype=np.float64)
    x0[iyaw] += np.pi
    return fit_pose(model, reflected[MIRROR], x0=model.clip(x0))


def refine(score: ScoreFn, model: BodyModel, x: NDArray[np.float64], rng: np.random.Generator,
           settings: InitSettings = InitSettings(), inside: Inside | None = None
           ) -> tuple[NDArray[np.float64], float, int]:
    """One state (D,) refined as a sector's seeds are (:func:`_anneal`, ``inside`` as for
    :func:`search_pose`): -> (state, score, evaluations)."""
    groups = search_groups(model, tuple(n for n in LIMBS if n in model.part_names))
    x = np.asarray(x, float)[None]
    return _anneal(score, model, x, as_log_weights(score(x).total), groups, rng, settings, inside)


def silhouette_dice(model_masks: NDArray[np.bool_], masks: NDArray[np.bool_]) -> float:
    """2|M∩S| / (|M| + |S|) of the posed model's silhouettes M against the foreground S,
    averaged over the views. model_masks, masks (V, H, W) bool -> [0, 1]."""
    inter = (model_masks & masks).sum(axis=(1, 2))
    total = model_masks.sum(axis=(1, 2)) + masks.sum(axis=(1, 2))
    return float(np.mean(2.0 * inter / np.maximum(total, 1)))
