"""Analytic solids and their ray intersections: round cones, ellipsoids and boxes.

The unseen family's people are made of three kinds of solid, none of which the
tracker's body model uses (its parts are truncated cones and a rigid torso):

- a **round cone** (a tapered capsule): the convex hull of a ball of radius
  ``ra`` at ``A`` and one of radius ``rb`` at ``B``; with ``ra = rb`` a capsule;
- an **ellipsoid**: centre ``c``, axes the columns of a rotation ``F`` and
  semi-axes ``r``: ``|diag(1/r) Fᵀ (X − c)| ≤ 1``;
- a **box**: centre ``c``, axes ``F``, half sizes ``h``: ``|Fᵀ (X − c)| ≤ h``.

Every function takes a batch of rays ``X(t) = O + t D`` — origins ``O (3,)``
(one camera) or ``(P, 3)`` (shadow rays from P floor points), unit
directions ``D (P, 3)`` — and answers for all P rays at once with numpy: no
loop over pixels. :func:`intersect` returns the distance ``t`` to the first
intersection in front of the origin (``inf`` where the ray misses) and the
outward unit normal there.

Round cone (after Quílez's "rounded cone", solved here as a union): the
solid is the union of its two balls and the truncated cone tangent to both.
With ``L = |B − A|``, ``u = (B − A) / L`` and ``sin α = (ra − rb) / L``, the
tangent cone has radius ``ρ(s) = c0 + k s`` at axial coordinate ``s`` with
``k = −tan α`` and ``c0 = ra / cos α``, and touches the balls between
``s = ra sin α`` and ``s = L + rb sin α``. A ray enters the union where it
first enters any of the three pieces, so ``t`` is the smallest of the
balls' and the lateral surface's first roots. For the lateral surface, with
``w = O − A``, ``a = D·u``, ``b = w·u``::

    |w + tD|² − (b + t a)² = (c0 + k (b + t a))²                 (quadratic in t)
    (1 − (1 + k²) a²) t² + 2 (w·D − a b − k a (c0 + k b)) t + |w|² − b² − (c0 + k b)² = 0

and its normal is ``q − s u − k ρ(s) u`` for ``q = X − A``, ``s = q·u``.

Ellipsoid: in the scaled frame ``o = diag(1/r) Fᵀ (O − c)``, ``d = diag(1/r) Fᵀ D``
the ray meets the unit sphere, ``|o + t d|² = 1``; the normal is ``F diag(1/r) (o + t d)``.
Box: the slab method (Kay & Kajiya) in the box's frame.

:func:`raycast` builds a z-buffer over an image: each solid is intersected
only with the rays of its projected bounding box (:func:`image_boxes`), and a
pixel keeps the nearest solid.

References
----------
- I. Quílez, "Intersectors" (sphere, ellipsoid, box, rounded cone),
  https://iquilezles.org/articles/intersectors/
- T. L. Kay, J. T. Kajiya, "Ray tracing complex scenes", SIGGRAPH 1986 (slabs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from markerless.cameras import Camera

ROUND_CONE, ELLIPSOID, BOX = 0, 1, 2
KINDS = {"round_cone": ROUND_CONE, "ellipsoid": ELLIPSOID, "box": BOX}

_EPS = 1e-6  # mm: roots closer than this to the origin are not "in front"


@dataclass(frozen=True)
class Primitives:
    """K solids, stacked.

    Attributes
    ----------
    names : (K,) str
    kind : (K,) int — :data:`ROUND_CONE`, :data:`ELLIPSOID` or :data:`BOX`.
    a : (K, 3) float — round cone: A; ellipsoid, box: the centre (mm).
    b : (K, 3) float — round cone: B; unused otherwise.
    size : (K, 3) float — round cone: (ra, rb, 0); ellipsoid: semi-axes; box: half sizes (mm).
    frame : (K, 3, 3) float — rotation whose columns are the solid's local axes
        in world coordinates (textures are laid in this frame).
    material : (K,) int — index into the renderer's materials.
    owner : (K,) int — 0 the subject, 1 a distractor.
    """

    names: tuple[str, ...]
    kind: np.ndarray
    a: np.ndarray
    b: np.ndarray
    size: np.ndarray
    frame: np.ndarray
    material: np.ndarray
    owner: np.ndarray

    def __len__(self) -> int:
        return len(self.names)

    def subset(self, index) -> Primitives:
        """The solids at ``index`` (a boolean mask or indices)."""
        idx = np.arange(len(self))[index]
        return Primitives(tuple(self.names[i] for i in idx), self.kind[idx], self.a[idx], self.b[idx],
                          self.size[idx], self.frame[idx], self.material[idx], self.owner[idx])

    def reflected(self, axis: int = 0) -> Primitives:
        """The mirror image in the plane ``x_axis = 0`` (a left-right mirrored person).

        Points and frame columns are reflected; one local axis is flipped too so that
        frames stay rotations (the solids are symmetric about it, so the shapes are
        exactly the mirror images).
        """
        M = np.ones(3)
        M[axis] = -1.0
        frame = self.frame * M[None, :, None] * M[None, None, :]  # M F M: a rotation again
        return Primitives(self.names, self.kind, self.a * M, self.b * M, self.size, frame, self.material, self.owner)


def concatenate(parts: list[Primitives]) -> Primitives:
    """One :class:`Primitives` of several (e.g. the subject and a distractor)."""
    return Primitives(sum((p.names for p in parts), ()), *(np.concatenate([getattr(p, f) for p in parts]) for f in
                                                            ("kind", "a", "b", "size", "frame", "material", "owner")))


# --------------------------------------------------------------------------- intersections


def _first_root(hb: np.ndarray, qa: np.ndarray, qc: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Smallest root > eps of ``qa t² + 2 hb t + qc = 0`` (inf where none); qa > 0 where valid."""
    disc = hb * hb - qa * qc
    ok = valid & (disc >= 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.where(ok, disc, 0.0))
        t1 = (-hb - root) / qa
        t2 = (-hb + root) / qa
    t = np.where(ok & (t1 > _EPS), t1, np.where(ok & (t2 > _EPS), t2, np.inf))
    return t


def sphere_hits(O: np.ndarray, D: np.ndarray, C: np.ndarray, r: float) -> np.ndarray:
    """t of the first hit of rays (O (3,) or (P, 3), D (P, 3) unit) with the ball (C (3,), r): (P,)."""
    w = O - C
    hb = np.einsum("pi,pi->p", np.broadcast_to(w, D.shape), D)
    qc = np.einsum("pi,pi->p", np.broadcast_to(w, D.shape), np.broadcast_to(w, D.shape)) - r * r
    return _first_root(hb, np.ones_like(hb), qc, np.ones(len(D), bool))


def round_cone_hits(O: np.ndarray, D: np.ndarray, A: np.ndarray, B: np.ndarray, ra: float, rb: float,
                    with_normals: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """First hit of rays with the round cone (A, ra)–(B, rb): t (P,) and normals (P, 3) or None.

    See the module docstring for the equations. ``|ra − rb| < |B − A|`` is required
    (otherwise one ball contains the other: the solid is that ball).
    """
    axis = B - A
    L = float(np.linalg.norm(axis))
    if L <= abs(ra - rb):  # one ball swallows the other
        big = (A, ra) if ra >= rb else (B, rb)
        t = sphere_hits(O, D, *big)
        n = _unit(O + t[:, None] * D - big[0]) if with_normals else None
        return t, n
    u = axis / L
    sin_a = (ra - rb) / L
    cos_a = np.sqrt(1.0 - sin_a * sin_a)
    k, c0 = -sin_a / cos_a, ra / cos_a
    s_lo, s_hi = ra * sin_a, L + rb * sin_a
    w = np.broadcast_to(O - A, D.shape)
    a = D @ u                                                     # (P,)
    b = w @ u
    qa = 1.0 - (1.0 + k * k) * a * a
    hb = np.einsum("pi,pi->p", w, D) - a * b - k * a * (c0 + k * b)
    qc = np.einsum("pi,pi->p", w, w) - b * b - (c0 + k * b) ** 2
    disc = hb * hb - qa * qc
    ok = (np.abs(qa) > 1e-12) & (disc >= 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.where(ok, disc, 0.0))
        roots = np.stack([(-hb - root) / qa, (-hb + root) / qa])  # (2, P)
    s = b + roots * a
    good = ok & (roots > _EPS) & (s >= s_lo) & (s <= s_hi)
    t_side = np.where(good, roots, np.inf).min(axis=0)
    t_a, t_b = sphere_hits(O, D, A, ra), sphere_hits(O, D, B, rb)
    t = np.minimum(t_side, np.minimum(t_a, t_b))
    if not with_normals:
        return t, None
    hit = np.isfinite(t)
    q = np.where(hit[:, None], O + np.where(hit, t, 0.0)[:, None] * D - A, 0.0)
    s_hit = q @ u
    n_side = q - s_hit[:, None] * u - (k * (c0 + k * s_hit))[:, None] * u
    n = np.where((t == t_side)[:, None], n_side, np.where((t == t_a)[:, None], q, q - axis))
    return t, _unit(n)


def ellipsoid_hits(O: np.ndarray, D: np.ndarray, c: np.ndarray, F: np.ndarray, r: np.ndarray,
                   with_normals: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """First hit of rays with the ellipsoid (c, F, r): t (P,) and normals (P, 3) or None."""
    o = np.broadcast_to((O - c) @ F / r, D.shape)   # rows: diag(1/r) Fᵀ (O − c)
    d = D @ F / r
    qa = np.einsum("pi,pi->p", d, d)
    hb = np.einsum("pi,pi->p", o, d)
    qc = np.einsum("pi,pi->p", o, o) - 1.0
    t = _first_root(hb, qa, qc, np.ones(len(D), bool))
    if not with_normals:
        return t, None
    local = o + np.where(np.isfinite(t), t, 0.0)[:, None] * d
    return t, _unit((local / r) @ F.T)


def box_hits(O: np.ndarray, D: np.ndarray, c: np.ndarray, F: np.ndarray, h: np.ndarray,
             with_normals: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """First hit of rays with the box (c, F, h) by the slab method: t (P,) and normals (P, 3) or None."""
    o = np.broadcast_to((O - c) @ F, D.shape)
    d = D @ F
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1, t2 = (-h - o) * inv, (h - o) * inv                   # (P, 3) each
    lo = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf)            # a ray in a slab's plane: 0·inf
    hi = np.nan_to_num(np.maximum(t1, t2), nan=np.inf)
    t_in, t_out = lo.max(axis=1), hi.min(axis=1)
    hit = t_out >= np.maximum(t_in, _EPS)
    t = np.where(hit, np.where(t_in > _EPS, t_in, t_out), np.inf)
    if not with_normals:
        return t, None
    face = lo.argmax(axis=1)
    n_local = np.zeros_like(d)
    n_local[np.arange(len(d)), face] = -np.sign(d[np.arange(len(d)), face])
    return t, n_local @ F.T


def intersect(prims: Primitives, k: int, O: np.ndarray, D: np.ndarray,
              with_normals: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """First hit of rays (O (3,) or (P, 3), D (P, 3) unit) with solid k: t (P,) (inf: miss), normals (P, 3)."""
    kind = int(prims.kind[k])
    if kind == ROUND_CONE:
        return round_cone_hits(O, D, prims.a[k], prims.b[k], float(prims.size[k, 0]), float(prims.size[k, 1]),
                               with_normals)
    if kind == ELLIPSOID:
        return ellipsoid_hits(O, D, prims.a[k], prims.frame[k], prims.size[k], with_normals)
    return box_hits(O, D, prims.a[k], prims.frame[k], prims.size[k], with_normals)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


# --------------------------------------------------------------------------- bounds and the z-buffer


def bounding_boxes(prims: Primitives) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounds of every solid: lo, hi, each (K, 3) mm."""
    lo, hi = np.empty((len(prims), 3)), np.empty((len(prims), 3))
    cone = prims.kind == ROUND_CONE
    ra, rb = prims.size[:, :1], prims.size[:, 1:2]
    lo[cone] = np.minimum(prims.a - ra, prims.b - rb)[cone]
    hi[cone] = np.maximum(prims.a + ra, prims.b + rb)[cone]
    ell = prims.kind == ELLIPSOID
    half = np.sqrt(np.einsum("kij,kj->ki", prims.frame ** 2, prims.size ** 2))  # |F diag(r)| row norms
    box_half = np.einsum("kij,kj->ki", np.abs(prims.frame), prims.size)
    half = np.where(ell[:, None], half, box_half)
    lo[~cone], hi[~cone] = (prims.a - half)[~cone], (prims.a + half)[~cone]
    return lo, hi


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners of axis-aligned boxes lo, hi (K, 3): (K, 8, 3)."""
    pick = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], bool)  # (8, 3)
    return np.where(pick[None], hi[:, None, :], lo[:, None, :])


def image_boxes(prims: Primitives, camera: Camera, pad: int = 3) -> np.ndarray:
    """Pixel box (x0, y0, x1, y1), end-exclusive and clipped, of every solid in ``camera``: (K, 4) int.

    The projected corners of each solid's world bounds, padded by ``pad`` px for the
    bending of lines by lens distortion. A solid that reaches behind the camera gets
    the whole image; one outside the image an empty box.
    """
    W, H = camera.size
    corners = box_corners(*bounding_boxes(prims))                   # (K, 8, 3)
    uv = camera.project(corners)                                    # (K, 8, 2)
    behind = (camera.depth(corners) <= 1.0).any(axis=1)
    x0 = np.floor(uv[..., 0].min(1)) - pad
    y0 = np.floor(uv[..., 1].min(1)) - pad
    x1 = np.ceil(uv[..., 0].max(1)) + pad + 1
    y1 = np.ceil(uv[..., 1].max(1)) + pad + 1
    boxes = np.stack([np.clip(x0, 0, W), np.clip(y0, 0, H), np.clip(x1, 0, W), np.clip(y1, 0, H)], 1)
    boxes[behind] = (0, 0, W, H)
    return boxes.astype(np.int64)


@dataclass
class Hits:
    """A z-buffer: for every pixel of an H×W image, the nearest solid along its ray.

    t (H, W) float64 — distance along the unit ray (inf: no solid); index (H, W) int
    — which solid (−1: none); normal (H, W, 3) float64 — outward unit normal there.
    """

    t: np.ndarray
    index: np.ndarray
    normal: np.ndarray


def raycast(prims: Primitives, origin: np.ndarray, rays: np.ndarray, boxes: np.ndarray,
            t_max: np.ndarray | None = None) -> Hits:
    """Z-buffer of the solids seen along ``rays`` from ``origin``.

    Parameters
    ----------
    prims:
        K solids.
    origin : (3,) float
        The camera centre, mm.
    rays : (H, W, 3) float
        Unit world direction of every pixel's ray.
    boxes : (K, 4) int
        Pixel boxes (x0, y0, x1, y1) outside which a solid is not looked for
        (:func:`image_boxes`).
    t_max : (H, W) float, optional
        What lies behind (the room): solids farther along the ray are hidden.

    Returns
    -------
    Hits
    """
    H, W = rays.shape[:2]
    out = Hits(np.full((H, W), np.inf) if t_max is None else np.array(t_max, float, copy=True),
               np.full((H, W), -1, np.int64), np.zeros((H, W, 3)))
    for k in range(len(prims)):  # K solids (a few dozen), each vectorised over its pixels
        x0, y0, x1, y1 = (int(v) for v in boxes[k])
        if x1 <= x0 or y1 <= y0:
            continue
        block = rays[y0:y1, x0:x1].reshape(-1, 3)
        t, n = intersect(prims, k, origin, block)
        t = t.reshape(y1 - y0, x1 - x0)
        nearer = t < out.t[y0:y1, x0:x1]
        if not nearer.any():
            continue
        out.t[y0:y1, x0:x1][nearer] = t[nearer]
        out.index[y0:y1, x0:x1][nearer] = k
        out.normal[y0:y1, x0:x1][nearer] = n.reshape(y1 - y0, x1 - x0, 3)[nearer]
    return out


def occluded(prims: Primitives, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Whether each ray from ``origins (P, 3)`` along the unit ``direction (3,)`` meets any solid: (P,) bool.

    The shadow test of floor points towards a directional light. A solid is only
    tried on the points whose ray can reach its bounding box (a cheap slab test first).
    """
    hit = np.zeros(len(origins), bool)
    if len(origins) == 0:
        return hit
    D = np.broadcast_to(direction, origins.shape)
    lo, hi = bounding_boxes(prims)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / direction
    for k in range(len(prims)):
        t1, t2 = (lo[k] - origins) * inv, (hi[k] - origins) * inv   # (P, 3)
        near = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf).max(1)
        far = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(1)
        cand = ~hit & (far >= np.maximum(near, 0.0))
        if cand.any():
            t, _ = intersect(prims, k, origins[cand], D[cand], with_normals=False)
            hit[np.flatnonzero(cand)[np.isfinite(t)]] = True
    return hit
