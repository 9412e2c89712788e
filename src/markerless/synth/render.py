"""A small rasteriser that draws a posed person into calibrated camera images.

Synthetic sequences (:mod:`markerless.synth.sequence`) need images of a person
whose pose is known exactly. This module draws them. It is deliberately *not*
the tracker's likelihood model: it renders a closed triangle mesh with hands,
feet and a round head that the tracker's truncated cones do not have, so that a
tracker scored on these images cannot win by matching its own shapes
(DESIGN.md §7, "no inverse crime").

The mesh
--------
Every shape is a *lathe*: rings of an elliptical cross-section swept along an
axis, closed by two end caps. A point of ring ``l`` at angle ``φ`` is::

    p = o + s_l a + r_l (cos φ e_lat + q sin φ e_fwd)

with origin ``o``, unit axis ``a``, lateral direction ``e_lat`` (the part
frame's y, made orthogonal to ``a``), ``e_fwd = a × e_lat``, and ``q`` the ratio
of the two semi-axes (the body model's ``depth_ratio``). Two profiles cover
everything:

- a **truncated cone** (``s`` from 0 to the segment length, ``r`` linear from the
  proximal to the distal radius): one per body part of the tracker's model,
  split into rings at most :data:`MAX_RING_SPACING` mm apart so that the
  painter's algorithm below sorts short triangles;
- an **ellipsoid** (``s = −c cos θ``, ``r = b sin θ``, closed by fans to its
  poles): the skull (hair on its top and back), the hands and the feet, which
  the tracker's model does not have (its head is a cone).

The tracker's head cone is replaced by a short neck cone and the skull, and a
hip piece fills the gap the tracker's model leaves between torso and thighs.
All the extra shapes are sized in fractions of their part's length, and every
radius or semi-axis can be scaled by a :class:`BodyShape` (the synthetic
sequences scale them by random factors in ``1 ± 0.15``). Each shape is a
closed, outward-oriented surface.

Drawing
-------
:func:`render_views` poses the mesh with :func:`~markerless.body.part_poses`,
projects every vertex into every view with the cameras' own projection
(distortion included) and then, per view:

1. **back-face culling** — a triangle with outward normal ``n`` is kept when
   ``n · (C_v − p) > 0`` (it faces the camera centre ``C_v``);
2. **painter's algorithm** — the kept triangles are sorted far to near by the
   mean depth of their vertices and filled in that order
   (``cv2.fillConvexPoly`` with 4 bits of sub-pixel precision), so nearer
   triangles overwrite farther ones;
3. **flat shading** — a triangle's colour is its material colour times
   ``ambient + (1 − ambient) max(0, n · l)`` for a fixed light direction ``l``
   (Lambert's cosine law).

Triangles are drawn into a 4-channel buffer (BGR + coverage), so the mask is the
exact union of the drawn triangles. Projection, normals, culling, shading and the
depth sort are vectorised over vertices, triangles and views; only the fill is a
loop over triangles, which is cheap next to the tracker's work and not on its
hot path.

Backgrounds
-----------
:func:`make_backgrounds` builds one empty-scene plate per camera by casting a
ray through every pixel into a box-shaped room (floor at z = 0, four walls, a
ceiling): the floor is darker and tiled, the walls carry smooth value noise and
a few rectangles ("posters", "doors"), a rug lies on the floor. Because the
texture lives in world coordinates the plates of all cameras show one
consistent scene.

References
----------
- J. D. Foley, A. van Dam, S. K. Feiner, J. F. Hughes, *Computer Graphics:
  Principles and Practice*, 2nd ed., Addison-Wesley, 1990: back-face culling
  (§15.2.4), the depth-sort / painter's algorithm (§15.5), Lambert shading
  (§16.1-16.2).
- K. Perlin, "An image synthesizer", SIGGRAPH 1985 (lattice value noise).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from scipy.ndimage import map_coordinates

from markerless.body.kinematics import part_poses
from markerless.body.model import BodyModel
from markerless.cameras import Rig
from markerless.errors import InputError
from markerless.joints import JOINT_INDEX

__all__ = [
    "MATERIALS",
    "EXTRA_SHAPES",
    "MAX_RING_SPACING",
    "Appearance",
    "BodyShape",
    "BodyMesh",
    "random_appearance",
    "random_shape",
    "body_mesh",
    "posed_vertices",
    "render_views",
    "make_backgrounds",
]

MATERIALS: tuple[str, ...] = ("shirt", "sleeve", "trousers", "skin", "shoes", "hair")
"""Material names; :attr:`Appearance.colours` has one row per material, in this order."""

EXTRA_SHAPES: tuple[str, ...] = ("neck", "skull", "pelvis", "l_hand", "r_hand", "l_foot", "r_foot")
"""Shapes drawn beyond the tracker's cones; :attr:`BodyShape.extra_scale` has one row each."""

SEGMENTS = 16
"""Vertices around every ring."""

MAX_RING_SPACING = 60.0
"""Largest distance (mm) between two rings of a cone, so that triangles stay short."""

ELLIPSOID_RINGS = 7
"""Rings of an ellipsoid, poles excluded."""

NEAR_MM = 50.0
"""Triangles with a vertex closer than this to a camera (or behind it) are not drawn."""

# Extra shapes, in fractions of their part's length L (semi-axes: along, lateral, forward).
# neck: a cone on the head part, from the neck joint up.
_NECK_LENGTH, _NECK_RADIUS = 0.42, (0.2, 0.19)
# skull: an ellipsoid whose top is the head joint (the part's tip), its centre a little forward.
_SKULL_AXES, _SKULL_FORWARD = (0.46, 0.31, 0.39), 0.03
# pelvis: from the torso's base down past the hip joints by this many thigh radii, narrowing.
_PELVIS_BELOW_HIPS, _PELVIS_TAPER = 0.5, 0.88
# hand: an ellipsoid along the forearm, starting just before the wrist; thin sideways
# (the palm faces the thigh in the rest pose), wide forward.
_HAND_AXES, _HAND_OVERLAP = (0.34, 0.085, 0.16), 0.04
# foot: an ellipsoid pointing forward (part frame +x), below the ankle, heel behind it.
_FOOT_AXES, _FOOT_FORWARD, _FOOT_DOWN = (0.325, 0.115, 0.11), 0.175, 0.1


# --------------------------------------------------------------------------- appearance


@dataclass(frozen=True)
class Appearance:
    """How the person looks: material colours and the light.

    Attributes
    ----------
    colours : (M, 3) float
        BGR colour (0-255) of each material of :data:`MATERIALS`.
    light : (3,) float
        Unit direction *towards* the light, world frame.
    ambient : float
        Fraction of the colour that unlit surfaces keep.
    """

    colours: np.ndarray
    light: np.ndarray = (0.35, 0.25, 0.9)
    ambient: float = 0.4

    def __post_init__(self) -> None:
        colours = np.asarray(self.colours, float)
        if colours.shape != (len(MATERIALS), 3):
            raise ValueError(f"colours must have shape ({len(MATERIALS)}, 3), got {colours.shape}")
        light = np.asarray(self.light, float)
        object.__setattr__(self, "colours", colours)
        object.__setattr__(self, "light", light / np.linalg.norm(light))

    def colour(self, material: str) -> np.ndarray:
        """(3,) BGR colour of one material."""
        return self.colours[MATERIALS.index(material)]


_SKIN_BGR = np.array([[150, 180, 230], [120, 150, 200], [90, 120, 170], [60, 80, 120], [45, 60, 90]], float)
_HAIR_BGR = np.array([[20, 20, 25], [30, 45, 70], [60, 90, 130], [110, 160, 200], [150, 150, 150]], float)
_TROUSERS_BGR = np.array([[120, 70, 40], [60, 60, 60], [30, 30, 30], [110, 150, 170], [90, 40, 30]], float)


def random_appearance(rng: np.random.Generator) -> Appearance:
    """A random set of clothes and skin.

    A saturated shirt of random hue, with long or short sleeves (sleeve = skin),
    trousers from a palette (jeans, grey, black, khaki, navy), a skin tone from a
    light-to-dark palette, dark shoes, dark to fair hair; each colour jittered by
    a few levels.

    Parameters
    ----------
    rng:
        The random generator (the only source of randomness).
    """
    hue = rng.uniform(0, 180)  # OpenCV's hue range
    hsv = np.array([[[hue, rng.uniform(120, 230), rng.uniform(110, 220)]]], np.uint8)
    shirt = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0].astype(float)
    skin = _SKIN_BGR[rng.integers(len(_SKIN_BGR))] + rng.uniform(-8, 8, 3)
    trousers = _TROUSERS_BGR[rng.integers(len(_TROUSERS_BGR))] + rng.uniform(-10, 10, 3)
    shoes = np.full(3, rng.uniform(20, 50)) + rng.uniform(-5, 5, 3)
    sleeve = shirt if rng.random() < 0.5 else skin
    hair = _HAIR_BGR[rng.integers(len(_HAIR_BGR))] + rng.uniform(-6, 6, 3)
    colours = np.stack([shirt, sleeve, trousers, skin, shoes, hair])
    return Appearance(colours=np.clip(colours, 0, 255))


# --------------------------------------------------------------------------- shape variation


@dataclass(frozen=True)
class BodyShape:
    """Scale factors of the rendered shapes relative to the body model.

    Attributes
    ----------
    radius_scale : (K, 2) float
        Factor on the proximal and distal radius of each part's cone.
    extra_scale : (E, 3) float
        Factor on the (along, lateral, forward) size of each of the
        :data:`EXTRA_SHAPES`.
    """

    radius_scale: np.ndarray
    extra_scale: np.ndarray

    @classmethod
    def identity(cls, model: BodyModel) -> BodyShape:
        """No change: every factor 1."""
        return cls(np.ones((model.K, 2)), np.ones((len(EXTRA_SHAPES), 3)))


def random_shape(model: BodyModel, rng: np.random.Generator, variation: float = 0.15) -> BodyShape:
    """Independent uniform factors in ``[1 − variation, 1 + variation]``.

    Parameters
    ----------
    model:
        The body model (for K).
    rng:
        The random generator.
    variation:
        Half-width of the factor range (0 gives :meth:`BodyShape.identity`).
    """
    if not 0.0 <= variation < 1.0:
        raise ValueError(f"variation must be in [0, 1), got {variation!r}")
    lo, hi = 1.0 - variation, 1.0 + variation
    return BodyShape(rng.uniform(lo, hi, (model.K, 2)), rng.uniform(lo, hi, (len(EXTRA_SHAPES), 3)))


# --------------------------------------------------------------------------- mesh


@dataclass(frozen=True)
class BodyMesh:
    """A closed triangle mesh of the person, each vertex attached to one body part.

    Attributes
    ----------
    vertices : (P, 3) float
        Vertex positions in the frame of the part that carries them, mm.
    vertex_part : (P,) int
        The part (0..K-1) that carries each vertex.
    faces : (T, 3) int
        Vertex indices of each triangle, counter-clockwise seen from outside
        (so ``(v1 − v0) × (v2 − v0)`` points outwards).
    face_shape : (T,) int
        Index into ``shape_names`` of the shape each triangle belongs to.
    face_material : (T,) int
        Index into :data:`MATERIALS` of each triangle's material.
    shape_names : tuple of str
        The model's part names (except the replaced head) and the extra shapes.
    """

    vertices: np.ndarray
    vertex_part: np.ndarray
    faces: np.ndarray
    face_shape: np.ndarray
    face_material: np.ndarray
    shape_names: tuple[str, ...]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _lateral(axis: np.ndarray) -> np.ndarray:
    """The part frame's y (left) made orthogonal to ``axis`` (3,); x when y is parallel."""
    for guess in (np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])):
        v = guess - axis * (guess @ axis)
        if np.linalg.norm(v) > 1e-6:
            return _unit(v)
    raise ValueError("axis must not be zero")  # pragma: no cover - axes are unit vectors


def _lathe(s: np.ndarray, r: np.ndarray, origin: np.ndarray, axis: np.ndarray,
           lateral: np.ndarray, ratio: float | np.ndarray, caps: tuple[float, float] | None = None,
           segments: int = SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    """A closed lathe surface with elliptical rings.

    Parameters
    ----------
    s : (L,) float
        Position of each ring along ``axis``, mm (increasing).
    r : (L,) float
        Lateral semi-axis of each ring, mm (the forward one is ``ratio * r``).
    origin, axis, lateral : (3,) float
        Where ``s = 0`` is, the unit axis, and a unit vector orthogonal to it.
    ratio : float or (L,) float
        Forward / lateral semi-axis, for all rings or per ring.
    caps:
        Positions along ``axis`` of the two cap centres (default ``s[0]``,
        ``s[-1]``: flat caps); beyond the end rings they make pointed ends.

    Returns
    -------
    vertices : (L·S + 2, 3)
        Ring vertices, then the centres of the first and last cap.
    faces : (T, 3) int
        Triangles, oriented outwards: a closed surface.
    """
    S, L = segments, len(s)
    forward = np.cross(axis, lateral)
    phi = 2 * np.pi * np.arange(S) / S
    q = np.broadcast_to(np.asarray(ratio, float), (L,))
    ring_lat = np.cos(phi)[:, None] * lateral  # (S, 3)
    ring_fwd = np.sin(phi)[:, None] * forward
    rings = origin + s[:, None, None] * axis + r[:, None, None] * (
        ring_lat + q[:, None, None] * ring_fwd)  # (L, S, 3)
    caps = (s[0], s[-1]) if caps is None else caps
    centres = origin + np.asarray(caps, float)[:, None] * axis  # (2, 3)
    vertices = np.concatenate([rings.reshape(-1, 3), centres])
    l, j = np.meshgrid(np.arange(L - 1), np.arange(S), indexing="ij")
    a, b = l * S + j, l * S + (j + 1) % S  # ring l
    c, d = a + S, b + S  # ring l + 1
    sides = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)]).reshape(-1, 3)
    j = np.arange(S)
    first = np.stack([np.full(S, L * S), (j + 1) % S, j], -1)
    last = np.stack([np.full(S, L * S + 1), (L - 1) * S + j, (L - 1) * S + (j + 1) % S], -1)
    faces = np.concatenate([sides, first, last])
    return vertices, _orient_outwards(vertices, faces)


def _orient_outwards(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Flip faces (T, 3) of a convex closed surface to point away from its centre.

    Degenerate triangles (from a ring of radius 0) are dropped: they draw nothing.
    """
    tri = vertices[faces]  # (T, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(normal, axis=1)
    outward = np.einsum("tc,tc->t", normal, tri.mean(1) - vertices.mean(0)) >= 0
    faces = np.where(outward[:, None], faces, faces[:, ::-1])
    return faces[area > 1e-6 * area.max()]


def _ellipsoid(centre: np.ndarray, axis: np.ndarray, lateral: np.ndarray,
               semi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An ellipsoid with semi-axes ``semi = (along axis, lateral, forward)`` (3,) mm, as a lathe.

    ELLIPSOID_RINGS rings at polar angles ``θ_i = π i / (n + 1)``, closed by fans to the poles.
    """
    theta = np.pi * np.arange(1, ELLIPSOID_RINGS + 1) / (ELLIPSOID_RINGS + 1)
    along, lat, fwd = semi
    return _lathe(-along * np.cos(theta), lat * np.sin(theta), centre, axis, lateral, fwd / lat,
                  caps=(-along, along))


class _Piece(NamedTuple):
    """One closed shape of the mesh, in the frame of the part that carries it."""

    name: str
    part: int
    vertices: np.ndarray  # (P, 3)
    faces: np.ndarray  # (T, 3)
    material: np.ndarray  # (T,) index into MATERIALS


def _piece(name: str, part: int, material: str, surface: tuple[np.ndarray, np.ndarray]) -> _Piece:
    vertices, faces = surface
    return _Piece(name, part, vertices, faces, np.full(len(faces), MATERIALS.index(material)))


def _forward_in(axis: np.ndarray) -> np.ndarray:
    """The part frame's x (forward) made orthogonal to ``axis``."""
    forward = np.array([1.0, 0.0, 0.0])
    return _unit(forward - axis * (forward @ axis))


def _part_material(model: BodyModel, k: int) -> str:
    """Material of part k, told by the joints it carries (DESIGN.md §3 names)."""
    def part_of(*joints: str) -> set[int]:
        return {model.joint_parts[JOINT_INDEX[j]] for j in joints}

    if k in part_of("l_elbow", "r_elbow"):  # the forearms carry the elbow at their origin
        return "sleeve"
    if k in part_of("l_hip", "r_hip", "l_knee", "r_knee"):
        return "trousers"
    return "shirt"


def _cone_piece(model: BodyModel, k: int, scale: np.ndarray) -> _Piece:
    """Part k's truncated cone, radii times ``scale`` (2,), rings <= MAX_RING_SPACING apart."""
    part = model.parts[k]
    axis = np.asarray(part.axis)
    n_rings = max(2, int(np.ceil(part.length / MAX_RING_SPACING)) + 1)
    s = np.linspace(0.0, part.length, n_rings)
    r0, r1 = np.asarray(part.radius) * scale
    r = r0 + (r1 - r0) * s / part.length
    surface = _lathe(s, r, np.zeros(3), axis, _lateral(axis), part.depth_ratio)
    return _piece(part.name, k, _part_material(model, k), surface)


def _head_pieces(model: BodyModel, neck: np.ndarray, skull: np.ndarray) -> list[_Piece]:
    """Neck cone and skull ellipsoid (hair on its top and back) on the head part."""
    k = model.joint_parts[JOINT_INDEX["head"]]
    part = model.parts[k]
    L, axis = part.length, np.asarray(part.axis)
    lat, fwd = _lateral(axis), _forward_in(axis)
    s = np.array([0.0, _NECK_LENGTH * L * neck[0]])
    r = np.array(_NECK_RADIUS) * L * neck[1]
    pieces = [_piece("neck", k, "skin", _lathe(s, r, np.zeros(3), axis, lat, neck[2] / neck[1]))]
    semi = np.array(_SKULL_AXES) * L * skull
    centre = axis * (L - semi[0]) + fwd * _SKULL_FORWARD * L  # top of the skull = head joint
    vertices, faces = _ellipsoid(centre, axis, lat, semi)
    rel = vertices[faces].mean(1) - centre  # (T, 3) face centroids
    up, ahead = rel @ axis / semi[0], rel @ fwd / semi[2]
    hair = (up > 0.3) | ((ahead < -0.2) & (up > -0.55))
    material = np.where(hair, MATERIALS.index("hair"), MATERIALS.index("skin"))
    pieces.append(_Piece("skull", k, vertices, faces, material))
    return pieces


def _pelvis_piece(model: BodyModel, scale: np.ndarray, torso_scale: float) -> _Piece:
    """Hips: the root's cross-section continued down past the hip joints (trousers).

    The tracker's torso cone ends at the pelvis joint and its thighs start at the
    hip joints lower down; a real body is not hollow in between.
    """
    k = model.joint_parts[JOINT_INDEX["pelvis"]]
    part = model.parts[k]
    axis = np.asarray(part.axis)
    hips = [model.joint_parts[JOINT_INDEX[j]] for j in ("l_hip", "r_hip")]
    hip_s = float(np.mean(model.offsets[hips] @ axis))  # hips along the root axis (< 0)
    thigh_r = float(np.mean(model.radii[hips, 0]))
    bottom = min(hip_s, 0.0) - _PELVIS_BELOW_HIPS * thigh_r * scale[0]
    r_top = part.radius[0] * torso_scale
    s = np.array([bottom, 0.0])
    r = np.array([_PELVIS_TAPER * r_top * scale[1], r_top])
    ratio = np.array([part.depth_ratio * scale[2], part.depth_ratio])
    return _piece("pelvis", k, "trousers", _lathe(s, r, np.zeros(3), axis, _lateral(axis), ratio))


def _hand_piece(model: BodyModel, side: str, scale: np.ndarray) -> _Piece:
    """A hand hanging from the wrist, along the forearm."""
    k = model.joint_parts[JOINT_INDEX[f"{side}_wrist"]]
    part = model.parts[k]
    L, axis = part.length, np.asarray(part.axis)
    semi = np.array(_HAND_AXES) * L * scale
    centre = axis * (L * (1.0 - _HAND_OVERLAP) + semi[0])
    return _piece(f"{side}_hand", k, "skin", _ellipsoid(centre, axis, _lateral(axis), semi))


def _foot_piece(model: BodyModel, side: str, scale: np.ndarray) -> _Piece:
    """A foot below the ankle, pointing forward, the heel a little behind the ankle."""
    k = model.joint_parts[JOINT_INDEX[f"{side}_ankle"]]
    part = model.parts[k]
    L, axis = part.length, np.asarray(part.axis)
    semi = np.array(_FOOT_AXES) * L * scale
    foot_axis = _forward_in(axis)
    centre = axis * L * (1.0 + _FOOT_DOWN) + foot_axis * _FOOT_FORWARD * L
    # along = forward, lateral = the part's y, third semi-axis = vertical thickness
    return _piece(f"{side}_foot", k, "shoes", _ellipsoid(centre, foot_axis, _lateral(foot_axis), semi))


def body_mesh(model: BodyModel, shape: BodyShape | None = None) -> BodyMesh:
    """The triangle mesh of ``model``, its shapes scaled by ``shape``.

    Parameters
    ----------
    model:
        The body model (subject sizes). Its cones give the limbs and torso
        (not its :attr:`~markerless.body.model.BodyModel.shape_only` parts);
        its head cone is replaced by a neck and a skull; hips fill the gap between
        the torso and the thighs; hands hang at the parts that carry the wrists
        and feet at the parts that carry the ankles.
    shape:
        Scale factors (default: none).

    Returns
    -------
    BodyMesh
        Vertices in part frames; pose it with :func:`posed_vertices`.
    """
    shape = BodyShape.identity(model) if shape is None else shape
    if shape.radius_scale.shape != (model.K, 2) or shape.extra_scale.shape != (len(EXTRA_SHAPES), 3):
        raise ValueError("shape factors do not match the body model")
    extra = dict(zip(EXTRA_SHAPES, shape.extra_scale))
    head = model.joint_parts[JOINT_INDEX["head"]]
    root = model.joint_parts[JOINT_INDEX["pelvis"]]
    pieces = [_cone_piece(model, k, shape.radius_scale[k]) for k in range(model.K)
              if k != head and not model.shape_only[k]]  # the person has its own feet, not the tracker's cones
    pieces += _head_pieces(model, extra["neck"], extra["skull"])
    pieces.append(_pelvis_piece(model, extra["pelvis"], shape.radius_scale[root, 0]))
    for side in ("l", "r"):
        pieces.append(_hand_piece(model, side, extra[f"{side}_hand"]))
        pieces.append(_foot_piece(model, side, extra[f"{side}_foot"]))

    starts = np.cumsum([0] + [len(p.vertices) for p in pieces[:-1]])
    return BodyMesh(
        vertices=np.concatenate([p.vertices for p in pieces]),
        vertex_part=np.concatenate([np.full(len(p.vertices), p.part) for p in pieces]),
        faces=np.concatenate([p.faces + start for p, start in zip(pieces, starts)]),
        face_shape=np.concatenate([np.full(len(p.faces), i) for i, p in enumerate(pieces)]),
        face_material=np.concatenate([p.material for p in pieces]),
        shape_names=tuple(p.name for p in pieces),
    )


def posed_vertices(model: BodyModel, mesh: BodyMesh, state: np.ndarray) -> np.ndarray:
    """World positions of the mesh's vertices in pose ``state`` (D,) -> (P, 3) mm."""
    R, t = part_poses(model, np.asarray(state, float)[None])  # (1, K, 3, 3), (1, K, 3)
    R, t = R[0, mesh.vertex_part], t[0, mesh.vertex_part]  # (P, 3, 3), (P, 3)
    return np.einsum("pij,pj->pi", R, mesh.vertices) + t


# --------------------------------------------------------------------------- rendering

_SHIFT = 4  # sub-pixel bits of cv2.fillConvexPoly


def _check_backgrounds(rig: Rig, backgrounds: np.ndarray) -> np.ndarray:
    backgrounds = np.asarray(backgrounds)
    sizes = rig.sizes
    if (sizes != sizes[0]).any():
        raise InputError("the renderer needs cameras of one image size", field="size")
    W, H = (int(v) for v in sizes[0])
    if backgrounds.shape != (len(rig), H, W, 3):
        raise ValueError(f"backgrounds must have shape ({len(rig)}, {H}, {W}, 3), got {backgrounds.shape}")
    return backgrounds


def render_views(
    model: BodyModel,
    state: np.ndarray,
    rig: Rig,
    backgrounds: np.ndarray,
    appearance: Appearance,
    shape: BodyShape | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw the person in pose ``state`` over every camera's background.

    Parameters
    ----------
    model:
        The body model (sizes and kinematics).
    state : (D,) float
        The pose (radians / mm).
    rig:
        The V cameras (one image size for all).
    backgrounds : (V, H, W, 3) uint8
        BGR image each person is drawn over (not modified).
    appearance:
        Material colours and light.
    shape:
        Scale factors of the rendered shapes (default: the model's own sizes).

    Returns
    -------
    images : (V, H, W, 3) uint8
        BGR renderings.
    masks : (V, H, W) bool
        True where a triangle was drawn: the exact silhouette.
    """
    backgrounds = _check_backgrounds(rig, backgrounds)
    mesh = body_mesh(model, shape)
    X = posed_vertices(model, mesh, state)  # (P, 3)
    tri = X[mesh.faces]  # (T, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    # Lambert: c = c_material (ambient + (1 - ambient) max(0, n · l))
    lit = appearance.ambient + (1.0 - appearance.ambient) * np.clip(normal @ appearance.light, 0.0, None)
    colours = appearance.colours[mesh.face_material] * lit[:, None]  # (T, 3)
    fill = np.concatenate([colours, np.full((len(colours), 1), 255.0)], axis=1).tolist()  # BGR + coverage

    depth = rig.depth(X)[:, mesh.faces]  # (V, T, 3)
    facing = np.einsum("tc,vtc->vt", normal, rig.centers[:, None, :] - tri[None, :, 0]) > 0  # (V, T)
    visible = facing & (depth > NEAR_MM).all(-1)
    key = np.where(visible, depth.mean(-1), -np.inf)  # culled faces sort last and are skipped
    order = np.argsort(-key, axis=1, kind="stable")  # far to near
    n_visible = visible.sum(1)

    W, H = (int(v) for v in rig.sizes[0])
    uv = rig.project(X)  # (V, P, 2)
    bound = 8 * max(W, H)  # keep fixed-point coordinates far from int32 overflow
    pix = np.round(np.clip(uv, -bound, bound) * (1 << _SHIFT)).astype(np.int32)
    pix = np.ascontiguousarray(pix[:, mesh.faces])  # (V, T, 3, 2), as cv2 wants each (3, 2)

    images = np.empty_like(backgrounds, dtype=np.uint8)
    masks = np.empty(backgrounds.shape[:3], bool)
    for v in range(len(rig)):
        buffer = np.zeros((H, W, 4), np.uint8)
        buffer[..., :3] = backgrounds[v]
        polygons = pix[v]
        for i in order[v, : n_visible[v]].tolist():
            cv2.fillConvexPoly(buffer, polygons[i], fill[i], lineType=cv2.LINE_8, shift=_SHIFT)
        images[v] = buffer[..., :3]
        masks[v] = buffer[..., 3] > 0
    return images, masks


# --------------------------------------------------------------------------- backgrounds

ROOM_HALF_MM = 4500.0
"""The room is the box |x|, |y| <= this, 0 <= z <= :data:`ROOM_HEIGHT_MM`."""

ROOM_HEIGHT_MM = 3000.0


@dataclass(frozen=True)
class _Room:
    """Random scene description shared by all cameras (colours BGR 0-255)."""

    floor: np.ndarray  # (3,)
    walls: np.ndarray  # (4, 3) walls x = +L, y = +L, x = -L, y = -L
    ceiling: np.ndarray  # (3,)
    noise: np.ndarray  # (5, G, G) value-noise lattices: floor, 4 walls
    posters: tuple[tuple[int, float, float, float, float, np.ndarray], ...]  # wall, u0, u1, z0, z1, colour
    rug: tuple[float, float, float, float, np.ndarray]  # x, y, rx, ry, colour
    tile_mm: float


_NOISE_CELLS = 24


def _random_room(rng: np.random.Generator) -> _Room:
    base = rng.uniform(150, 215)
    walls = np.clip(base + rng.uniform(-15, 15, (4, 3)), 0, 255)
    floor = np.clip(rng.uniform(60, 105) + rng.uniform(-8, 8, 3), 0, 255)
    posters = []
    for _ in range(int(rng.integers(3, 7))):
        wall = int(rng.integers(4))
        u0 = rng.uniform(-ROOM_HALF_MM + 300, ROOM_HALF_MM - 1500)
        z0 = rng.uniform(0, 1500)
        posters.append((wall, u0, u0 + rng.uniform(400, 1400), z0, z0 + rng.uniform(400, 1600),
                        rng.uniform(20, 235, 3)))
    rug = (rng.uniform(-1500, 1500), rng.uniform(-1500, 1500), rng.uniform(500, 1200),
           rng.uniform(400, 900), rng.uniform(30, 160, 3))
    return _Room(floor=floor, walls=walls, ceiling=np.full(3, base + 20.0),
                 noise=rng.uniform(-1, 1, (5, _NOISE_CELLS, _NOISE_CELLS)),
                 posters=tuple(posters), rug=rug, tile_mm=float(rng.choice([400.0, 500.0, 600.0])))


def _pixel_rays(rig: Rig, v: int) -> tuple[np.ndarray, np.ndarray]:
    """Camera centre (3,) and world ray direction of every pixel (H·W, 3) of view v."""
    W, H = (int(x) for x in rig.sizes[v])
    u, w = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    pts = np.stack([u.ravel(), w.ravel()], -1)[:, None, :]
    normalised = cv2.undistortPoints(pts, rig.K[v], rig.dist[v]).reshape(-1, 2)  # undoes distortion
    d_cam = np.concatenate([normalised, np.ones((len(normalised), 1))], axis=1)
    return rig.centers[v], d_cam @ rig.R[v]  # R^T d for row vectors


def _lookup(lattice: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smooth value noise at world coordinates a, b (mm) on a lattice (G, G) spanning the room."""
    scale = (lattice.shape[0] - 1) / (2 * ROOM_HALF_MM)
    coords = np.stack([(a + ROOM_HALF_MM) * scale, (b + ROOM_HALF_MM) * scale])
    return map_coordinates(lattice, coords, order=3, mode="nearest")


def _shade_room(room: _Room, C: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Colour (P, 3) where rays from C (3,) along d (P, 3) first hit the room."""
    L, Hc = ROOM_HALF_MM, ROOM_HEIGHT_MM
    with np.errstate(divide="ignore", invalid="ignore"):
        # distance along the ray to each plane: floor, ceiling, x = ±L, y = ±L
        planes = np.stack([
            -C[2] / d[:, 2], (Hc - C[2]) / d[:, 2],
            (L - C[0]) / d[:, 0], (L - C[1]) / d[:, 1], (-L - C[0]) / d[:, 0], (-L - C[1]) / d[:, 1],
        ], axis=1)  # (P, 6)
    planes = np.where(planes > 1e-6, planes, np.inf)
    which = np.argmin(planes, axis=1)  # the nearest plane in front: the room is convex
    hit = C + planes[np.arange(len(d)), which, None] * d  # (P, 3)
    x, y, z = hit.T
    out = np.empty((len(d), 3))

    floor = which == 0
    fx, fy = x[floor], y[floor]
    tone = 1.0 + 0.12 * _lookup(room.noise[0], fx, fy)
    colour = room.floor * tone[:, None]
    rx, ry, rrx, rry, rug_colour = room.rug
    on_rug = ((fx - rx) / rrx) ** 2 + ((fy - ry) / rry) ** 2 < 1.0
    colour[on_rug] = rug_colour * tone[on_rug, None]
    grout = (np.abs((fx / room.tile_mm + 0.5) % 1.0 - 0.5) * room.tile_mm < 8) | (
        np.abs((fy / room.tile_mm + 0.5) % 1.0 - 0.5) * room.tile_mm < 8)
    colour[grout & ~on_rug] *= 0.7
    out[floor] = colour

    out[which == 1] = room.ceiling
    for i, plane in enumerate((2, 3, 4, 5)):  # walls x=+L, y=+L, x=-L, y=-L
        sel = which == plane
        u = (y if plane in (2, 4) else x)[sel]
        h = z[sel]
        colour = room.walls[i] * (1.0 + 0.1 * _lookup(room.noise[1 + i], u, h * 2 * L / Hc - L))[:, None]
        for wall, u0, u1, z0, z1, poster in room.posters:
            if wall == i:
                colour[(u > u0) & (u < u1) & (h > z0) & (h < z1)] = poster
        colour[h < 100.0] *= 0.6  # skirting board
        out[sel] = colour
    return out


def make_backgrounds(rig: Rig, rng: np.random.Generator) -> np.ndarray:
    """Empty-scene plates: one consistent textured room seen by every camera.

    Parameters
    ----------
    rig:
        The V cameras (one image size for all), standing inside the room
        (|x|, |y| < 4.5 m, 0 < z < 3 m).
    rng:
        The random generator: colours, noise lattices, posters, the rug.

    Returns
    -------
    (V, H, W, 3) uint8
        BGR plates, noise-free (sequences add sensor noise per frame).
    """
    W, H = (int(v) for v in rig.sizes[0])
    _check_backgrounds(rig, np.zeros((len(rig), H, W, 3), np.uint8))
    room = _random_room(rng)
    plates = np.empty((len(rig), H, W, 3), np.uint8)
    for v in range(len(rig)):
        C, d = _pixel_rays(rig, v)
        image = _shade_room(room, C, d).reshape(H, W, 3)
        image = cv2.GaussianBlur(image, (0, 0), 0.7)  # soften aliased tile and poster edges
        plates[v] = np.clip(np.round(image), 0, 255).astype(np.uint8)
    return plates
