"""A person made of round cones, ellipsoids and boxes, posed by the BVH skeleton itself.

The tracker's model is fitted to 15 joints and draws a rigid torso and cones.
This body is posed from *every* joint of the CMU skeleton — the spine chain
(``Hips``, ``LowerBack``, ``Spine``, ``Spine1``), the clavicles, the neck, the
hands' finger and thumb ends, the toes — and from each joint's own global
rotation, so its torso bends and twists with the spine and its hands and feet
turn with the wrists and ankles::

    skel = load_skeleton(clip_path("16_27"), fps=60.0)     # positions (F, L, 3), frames (F, L, 3, 3)
    skel = mirror(skel)                                    # left-right mirrored motion
    params = random_body(rng)                              # proportions and clothes
    prims = pose_body(params, skel.positions[f], skel.frames[f])   # K solids of frame f

**Landmarks** (L of them, :data:`LANDMARKS`) are named BVH joints or End Sites
of either CMU export style (:data:`BVH_LANDMARKS`). Each has a position and a
*frame*: the world rotation of its BVH joint (an End Site takes its parent's),
whose columns are the joint's local axes. In a CMU rest pose every joint's
axes are the file's, so after the y-up to z-up turn
(:data:`markerless.mocap.BVH_TO_WORLD`) local x points to the person's left,
y up along the segment and z forward; the torso's ellipsoids are laid along
those axes.

**Mirroring** (:func:`mirror`) reflects the motion in the plane x = 0 and swaps
left and right names: a proper human motion in which the lead side changes.
A frame ``F`` becomes ``M F M`` (``M = diag(−1, 1, 1)``): reflected and with
its local x flipped, so that local x still points to the (mirrored) person's
left. :func:`mirror_joints` does the same to the 15 evaluation joints.

**The body** (:func:`pose_body`) has 20 solids: a 3-piece torso (pelvis, abdomen,
chest ellipsoids on the ``Hips``, ``LowerBack`` and ``Spine1`` frames), clavicle
round cones from the neck to the shoulders, a neck, an ellipsoid head with a
hair cap, tapered round-cone limbs, ellipsoid hands (wrist → finger end, flat
across the thumb) and box feet (heel → toe end). :func:`random_body` draws its
proportions per sequence (a global radius factor, belly, shoulder and hip
breadth, left/right asymmetry) and clothing-like widening (flared trousers,
loose sleeves, a loose shirt). The forearms wear the "sleeve" material: the shirt's,
or the skin's for short sleeves.

Ground truth is never taken from this body: it is the motion's 15 joints as
:func:`markerless.mocap.load_motion_joints` reads them (DESIGN.md §3);
:func:`check_joints` confirms that the landmarks agree with them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from markerless.errors import InputError
from markerless.io.bvh import global_transforms, read_bvh
from markerless.joints import JOINT_NAMES
from markerless.mocap import BVH_TO_WORLD, UNIT_MM, detect_style, detect_units, has_reference_frame, resample

from .primitives import BOX, ELLIPSOID, ROUND_CONE, Primitives

SIDES = ("l", "r")
_CENTRE = ("hips", "lower_back", "spine", "spine1", "neck", "neck1", "head", "head_top")
_SIDED = ("clavicle", "shoulder", "elbow", "wrist", "fingers", "fingertip", "thumb", "hip", "knee", "ankle", "toe",
          "toe_tip")
LANDMARKS: tuple[str, ...] = _CENTRE + tuple(f"{s}_{n}" for s in SIDES for n in _SIDED)
"""The L landmarks a body is posed from."""
LANDMARK_INDEX = {n: i for i, n in enumerate(LANDMARKS)}

_END = "end:"  # "end:Head" = the End Site of BVH joint Head
_BVH_CENTRE = {
    "cgspeed": ("Hips", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head", "end:Head"),
    "older": ("Hips", "lowerback", "Chest", "Chest2", "lowerneck", "Neck", "Head", "end:Head"),
}
_BVH_SIDED = {  # with {S} = Left / Right, {s} = L / R
    "cgspeed": ("{S}Shoulder", "{S}Arm", "{S}ForeArm", "{S}Hand", "{S}HandIndex1", "end:{S}HandIndex1", "end:{s}Thumb",
                "{S}UpLeg", "{S}Leg", "{S}Foot", "{S}ToeBase", "end:{S}ToeBase"),
    "older": ("{S}Collar", "{S}Shoulder", "{S}Elbow", "{S}Wrist", "{S}Fingers", "end:{S}Fingers", "end:{s}Thumb",
              "{S}Hip", "{S}Knee", "{S}Ankle", "{S}Toe", "end:{S}Toe"),
}
_FINGERS_OLDER = {"LeftFingers": "LFingers", "RightFingers": "RFingers"}


def _bvh_names(style: str) -> tuple[str, ...]:
    sided = []
    for s, (S, short) in zip(SIDES, (("Left", "L"), ("Right", "R"))):
        for pattern in _BVH_SIDED[style]:
            name = pattern.format(S=S, s=short)
            end = name.startswith(_END)
            bare = name[len(_END):] if end else name
            bare = _FINGERS_OLDER.get(bare, bare)
            sided.append(_END + bare if end else bare)
    return _BVH_CENTRE[style] + tuple(sided)


BVH_LANDMARKS: dict[str, tuple[str, ...]] = {style: _bvh_names(style) for style in _BVH_CENTRE}
"""Per CMU export style, the BVH joint (or ``end:`` End Site) of every landmark, in :data:`LANDMARKS` order."""

JOINT_LANDMARKS: tuple[str, ...] = tuple(
    {"pelvis": "hips", "neck": "neck", "head": "head_top"}.get(j, j) for j in JOINT_NAMES)
"""The landmark at each of the 15 evaluation joints (DESIGN.md §3: pelvis = Hips, head = End Site of Head, ...)."""


@dataclass(frozen=True)
class Skeleton:
    """A motion's landmarks: positions (F, L, 3) mm and frames (F, L, 3, 3) (columns: local axes), world z up."""

    positions: np.ndarray
    frames: np.ndarray
    fps: float

    def __len__(self) -> int:
        return len(self.positions)

    def window(self, start: int, stop: int) -> Skeleton:
        return Skeleton(self.positions[start:stop], self.frames[start:stop], self.fps)


def _orthonormalise(R: np.ndarray) -> np.ndarray:
    """The nearest rotations (polar factor) of (..., 3, 3) matrices."""
    u, _, vt = np.linalg.svd(R)
    return u @ vt


def load_skeleton(path: str | Path, fps: float = 60.0) -> Skeleton:
    """The landmarks of a CMU BVH file at ``fps``, in mm and world axes.

    The same steps as :func:`markerless.mocap.load_motion_joints` — units from the
    rest-pose hip height, the converter's reference frame dropped, the y-up to z-up
    turn, linear resampling in time — applied to all landmarks and their frames
    (interpolated frames are made rotations again).

    Raises
    ------
    InputError
        A skeleton of neither CMU style, or one that lacks a landmark's joint or End Site.
    """
    motion = read_bvh(path)
    style = detect_style(motion, path)
    sk = motion.skeleton
    unit = UNIT_MM[detect_units(motion, path)]
    pos, rot = global_transforms(motion)                                  # (F, B, 3), (F, B, 3, 3)
    positions, frames = [], []
    for name in BVH_LANDMARKS[style]:
        end = name.startswith(_END)
        bvh = name[len(_END):] if end else name
        if bvh not in sk.names:
            raise InputError(f"BVH skeleton has no joint {bvh!r} (landmarks of the {style} style)", path=path, field=bvh)
        b = sk.index(bvh)
        p = pos[:, b]
        if end:
            if np.isnan(sk.end_sites[b]).any():
                raise InputError(f"BVH joint {bvh} has no End Site", path=path, field=bvh)
            p = p + np.einsum("fij,j->fi", rot[:, b], sk.end_sites[b])
        positions.append(p * unit)
        frames.append(rot[:, b])
    positions = np.stack(positions, axis=1) @ BVH_TO_WORLD.T               # (F, L, 3)
    frames = BVH_TO_WORLD @ np.stack(frames, axis=1)                         # (F, L, 3, 3)
    if has_reference_frame(motion):
        positions, frames = positions[1:], frames[1:]
    positions = resample(positions, motion.fps, fps)
    frames = _orthonormalise(resample(frames, motion.fps, fps))
    return Skeleton(positions, frames, float(fps))


def skeleton_joints(skel: Skeleton) -> np.ndarray:
    """The 15 evaluation joints read off the landmarks: (F, 15, 3) mm."""
    return skel.positions[:, [LANDMARK_INDEX[n] for n in JOINT_LANDMARKS]]


def check_joints(skel: Skeleton, joints: np.ndarray, where: str = "", tol_mm: float = 1e-6) -> None:
    """Raise unless the landmarks sit exactly on the ground-truth joints (F, 15, 3) (same reading of the BVH)."""
    off = np.abs(skeleton_joints(skel) - joints).max() if len(joints) == len(skel) else np.inf
    if not off <= tol_mm:
        raise InputError(f"the body's landmarks are {off:.3g} mm off the ground-truth joints", path=where or None)


# --------------------------------------------------------------------------- mirroring and placing

_M = np.diag([-1.0, 1.0, 1.0])


def _swap_sides(names: tuple[str, ...]) -> np.ndarray:
    """Indices that exchange every l_* with its r_* name."""
    index = {n: i for i, n in enumerate(names)}
    other = {"l": "r", "r": "l"}
    return np.array([index[other[n[0]] + n[1:]] if n[:2] in ("l_", "r_") else index[n] for n in names])


def mirror(skel: Skeleton) -> Skeleton:
    """The left-right mirrored motion: x negated, left and right landmarks swapped, frames ``M F M``."""
    swap = _swap_sides(LANDMARKS)
    return Skeleton(skel.positions[:, swap] @ _M, (_M @ skel.frames @ _M)[:, swap], skel.fps)


def mirror_joints(joints: np.ndarray) -> np.ndarray:
    """The 15 joints (F, 15, 3) of the mirrored motion: x negated, l_* and r_* swapped."""
    return np.asarray(joints)[:, _swap_sides(JOINT_NAMES)] @ _M


def placement(pelvis: np.ndarray, heading_deg: float, offset_mm: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion that places a clip anew: (R (3, 3), t (3,)), ``X -> R X + t``.

    The pelvis path (F, 3)'s horizontal bounding box is centred on the origin, the
    whole motion turned by ``heading_deg`` about the vertical and shifted by
    ``offset_mm`` (x, y). Heights are kept (the floor stays at z = 0).
    """
    centre = np.zeros(3)
    centre[:2] = 0.5 * (pelvis[:, :2].min(0) + pelvis[:, :2].max(0))
    a = np.radians(heading_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return R, np.array([offset_mm[0], offset_mm[1], 0.0]) - R @ centre


def place(skel: Skeleton, R: np.ndarray, t: np.ndarray) -> Skeleton:
    """The skeleton moved by ``X -> R X + t`` (frames turned by R)."""
    return Skeleton(skel.positions @ R.T + t, R @ skel.frames, skel.fps)


# --------------------------------------------------------------------------- the body

SKIN, HAIR, SHIRT, SLEEVE, TROUSERS, SHOES = range(6)
BODY_MATERIALS = ("skin", "hair", "shirt", "sleeve", "trousers", "shoes")
"""The material slots of one body (indices SKIN ... SHOES); the renderer holds their colours."""


@dataclass(frozen=True)
class BodyParams:
    """Proportions and clothes of one rendered person (all lengths in mm).

    radius: global factor on every limb, neck and torso radius; belly: depth factor of
    the abdomen (pushed forward); shoulders, hips: breadth factors of chest and pelvis;
    asymmetry: per-side factors (left, right) on the limbs; head: head size factor;
    sleeve: widening of the forearm towards the wrist (loose sleeves, 1 = tight);
    flare: widening of the shin towards the ankle (flared trousers); shirt: looseness
    of the shirt around the torso and upper arms; hand_length: wrist to finger tips;
    foot_width: half the width of the shoe; hair: whether a hair cap is worn.
    """

    radius: float = 1.0
    belly: float = 1.0
    shoulders: float = 1.0
    hips: float = 1.0
    asymmetry: tuple[float, float] = (1.0, 1.0)
    head: float = 1.0
    sleeve: float = 1.0
    flare: float = 1.0
    shirt: float = 1.0
    hand_length: float = 185.0
    foot_width: float = 50.0
    hair: bool = True

    def to_dict(self) -> dict:
        return asdict(self)


def random_body(rng: np.random.Generator) -> BodyParams:
    """Per-sequence proportions: radii ±20 %, belly, shoulders, hips, asymmetry, clothes."""
    return BodyParams(
        radius=float(rng.uniform(0.82, 1.2)),
        belly=float(rng.uniform(0.95, 1.3)),
        shoulders=float(rng.uniform(0.85, 1.2)),
        hips=float(rng.uniform(0.9, 1.2)),
        asymmetry=tuple(float(v) for v in rng.uniform(0.95, 1.05, 2)),
        head=float(rng.uniform(0.92, 1.08)),
        sleeve=float(rng.choice([1.0, rng.uniform(1.1, 1.5)])),
        flare=float(rng.choice([1.0, rng.uniform(1.15, 1.7)])),
        shirt=float(rng.uniform(1.0, 1.15)),
        hand_length=float(rng.uniform(170.0, 200.0)),
        foot_width=float(rng.uniform(44.0, 56.0)),
        hair=bool(rng.uniform() < 0.8),
    )


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def _frame(axis: np.ndarray, hint: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Rotation with columns (lateral, axis, normal): ``axis``, ``hint`` made orthogonal to it, their cross product."""
    y = _unit(axis)
    x = hint - (hint @ y) * y
    if np.linalg.norm(x) < 1e-3 * max(np.linalg.norm(hint), 1e-9):
        x = fallback - (fallback @ y) * y
    x = _unit(x)
    return np.stack([x, y, np.cross(x, y)], axis=1)


class _Builder:
    """Collects solids; ``add`` takes one solid's parameters."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, name: str, kind: int, a, b, size, frame, material: int) -> None:
        self.rows.append((name, kind, np.asarray(a, float), np.broadcast_to(np.asarray(b, float), (3,)), np.asarray(size, float),
                          np.asarray(frame, float), material))

    def cone(self, name: str, A, B, ra: float, rb: float, frame, material: int) -> None:
        self.add(name, ROUND_CONE, A, B, (ra, rb, 0.0), frame, material)

    def build(self, material_offset: int, owner: int) -> Primitives:
        names, kind, a, b, size, frame, material = zip(*self.rows)
        return Primitives(tuple(names), np.array(kind), np.stack(a), np.stack(b), np.stack(size), np.stack(frame),
                          np.array(material) + material_offset, np.full(len(names), owner))


def pose_body(params: BodyParams, positions: np.ndarray, frames: np.ndarray, torso_scale: float = 1.0,
              material_offset: int = 0, owner: int = 0) -> Primitives:
    """The person's 20 solids in one frame.

    Parameters
    ----------
    params:
        Proportions and clothes.
    positions : (L, 3) float
        Landmark positions, mm (:data:`LANDMARKS` order).
    frames : (L, 3, 3) float
        Landmark frames (columns: local left, up, forward in world axes).
    torso_scale:
        Vertical scale of the torso pieces: the skeleton's spine chain against a
        typical CMU skeleton's (:func:`torso_scale`).
    material_offset, owner:
        Added to the material slots; the owner label of every solid (0: subject).

    Returns
    -------
    Primitives
        K = 20 solids (19 without hair).
    """
    P = {n: positions[i] for n, i in LANDMARK_INDEX.items()}
    Fr = {n: frames[i] for n, i in LANDMARK_INDEX.items()}
    g, out = params.radius, _Builder()
    shirt = params.shirt * g
    ts = torso_scale

    def local(name: str, offset) -> np.ndarray:  # a point given in a landmark's frame
        return P[name] + Fr[name] @ np.asarray(offset, float)

    # torso: three ellipsoids on the spine chain's frames (x left, y up, z forward)
    hip_half = 0.5 * np.linalg.norm(P["l_hip"] - P["r_hip"])
    out.add("pelvis", ELLIPSOID, local("hips", (0, -40 * ts, 8)), 0,
            (params.hips * (hip_half + 70 * g), 118 * ts, 102 * g), Fr["hips"], TROUSERS)
    belly = params.belly
    out.add("abdomen", ELLIPSOID, local("lower_back", (0, 95 * ts, 4 + 45 * (belly - 1))), 0,
            (136 * shirt, 112 * ts, 92 * shirt * belly), Fr["lower_back"], SHIRT)
    out.add("chest", ELLIPSOID, local("spine1", (0, 22 * ts, 4)), 0,
            (150 * params.shoulders * shirt, 118 * ts, 102 * shirt), Fr["spine1"], SHIRT)
    # neck, head, hair
    out.cone("neck", P["neck"], P["head"], 56 * g, 48 * g, Fr["neck1"], SKIN)
    head_up = Fr["head"][:, 1]
    s = params.head
    centre = P["head_top"] - 112 * s * head_up + Fr["head"] @ np.array([0.0, 0.0, 14 * s])
    out.add("head", ELLIPSOID, centre, 0, (77 * s, 112 * s, 97 * s), Fr["head"], SKIN)
    if params.hair:
        out.add("hair", ELLIPSOID, centre + Fr["head"] @ np.array([0.0, 14 * s, -14 * s]), 0,
                (81 * s, 106 * s, 99 * s), Fr["head"], HAIR)
    for side, k in zip(SIDES, (0, 1)):
        a = g * params.asymmetry[k]
        n = lambda x: f"{side}_{x}"  # noqa: E731
        # clavicle volume (trapezius and shoulder), arms
        out.cone(n("clavicle"), P[n("clavicle")], P[n("shoulder")], 60 * shirt * params.shoulders, 50 * shirt,
                 Fr[n("clavicle")], SHIRT)
        out.cone(n("upper_arm"), P[n("shoulder")], P[n("elbow")], 50 * a * params.shirt, 39 * a * params.shirt,
                 Fr[n("shoulder")], SHIRT)
        out.cone(n("forearm"), P[n("elbow")], P[n("wrist")], 38 * a * params.sleeve ** 0.3, 27 * a * params.sleeve,
                 Fr[n("elbow")], SLEEVE)
        # hand: flat ellipsoid from the wrist towards the finger end, wide across the thumb
        wrist = P[n("wrist")]
        hf = _frame(P[n("fingertip")] - wrist, P[n("thumb")] - wrist, Fr[n("wrist")][:, 2])
        half = 0.5 * params.hand_length
        out.add(n("hand"), ELLIPSOID, wrist + hf[:, 1] * (half - 10.0), 0, (42 * a, half, 16 * a), hf, SKIN)
        # legs
        out.cone(n("thigh"), P[n("hip")], P[n("knee")], 84 * a, 56 * a, Fr[n("hip")], TROUSERS)
        out.cone(n("shin"), P[n("knee")], P[n("ankle")], 53 * a, 38 * a * params.flare, Fr[n("knee")], TROUSERS)
        # foot: a box from the heel to the toe end, its top towards the knee
        ankle = P[n("ankle")]
        toe = P[n("toe_tip")] - ankle
        ff = _frame(toe, P[n("knee")] - ankle, Fr[n("ankle")][:, 1])      # columns: up-ish, along, lateral
        along, up = ff[:, 1], ff[:, 0]
        length = np.linalg.norm(toe) + 55.0
        centre = ankle + along * (0.5 * length - 55.0) - up * 38.0
        out.add(n("foot"), BOX, centre, 0, (36.0, 0.5 * length, params.foot_width), ff, SHOES)
    return out.build(material_offset, owner)


def torso_scale(positions: np.ndarray) -> float:
    """The length of the spine chain hips → spine → spine1 → neck (positions (L, 3) of one frame; rigid
    segments, so any frame gives it) over 241 mm, a typical CMU skeleton's."""
    chain = positions[[LANDMARK_INDEX[n] for n in ("hips", "spine", "spine1", "neck")]]
    return float(np.linalg.norm(np.diff(chain, axis=0), axis=1).sum() / 241.0)
