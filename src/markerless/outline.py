"""The projected outline of the body: sample points and silhouettes of the cones.

Each body part is a truncated cone from ``start`` to ``end`` with radius
r(s) = (1 − s) r0 + s r1 at fraction s of its length (the model's
``shape_starts``, ``shape_segments`` and ``shape_radii``: a part whose preset
sets ``extent`` > 1 goes on past its distal joint, e.g. a forearm carrying a
hand, and one that sets ``base`` > 0 begins before its proximal joint, e.g. a
foot reaching behind the ankle). Seen from a camera, its outline is bounded by
two *contour lines*: the points

    X(s, ±1) = start + s (end − start) ± r_e(s) e,     e = unit(u × v)

where u is the cone's axis and v the viewing ray to the axis point, so e is
perpendicular to both; r_e is the radius of the (possibly elliptical) cross
section in the direction e. Points ``X(s, q)`` with |q| < 1 lie inside the
outline. This is the usual "projected cone" of model-based trackers (Deutscher
& Reid 2005, Azad et al. 2004 [24] in the paper); for a cone with r0 ≠ r1 the
true contour generator deviates slightly from ±r e, which is ignored.

Points are built in camera coordinates, view by view, and mapped to pixels with
the cameras' intrinsics and distortion. Occlusion between parts is ignored: a
part hidden behind another still contributes its samples (as in the paper).

The sample layout is fixed per part: ``edge_s`` (Pe,) fractions along the axis,
each used on both contour lines (2·Pe edge points), and ``region_s``,
``region_q`` (Pr,) for the interior points.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from markerless.body import BodyModel, part_poses
from markerless.cameras import Rig, camera_to_pixels
from markerless.observe.foreground import grow


@dataclass(frozen=True)
class SampleLayout:
    """Where, on each part, the edge and region sample points lie.

    Attributes
    ----------
    edge_s: (Pe,) fractions along the axis of the edge samples (each on both sides).
    region_s, region_q: (Pr,) fraction along the axis and signed fraction of the
        radius across it of the region samples.
    """

    edge_s: np.ndarray
    region_s: np.ndarray
    region_q: np.ndarray

    @classmethod
    def regular(cls, n_edge: int = 8, n_region: int = 12, region_width: float = 0.6) -> SampleLayout:
        """An even layout: ``n_edge`` points on each contour line, ``n_region`` inside.

        The region points sit on three lines at q = −w, 0, +w (w = ``region_width``)
        so that they stay inside the outline of a slightly misplaced part.
        """
        if n_edge < 1 or n_region < 1:
            raise ValueError("n_edge and n_region must be positive")
        edge_s = (np.arange(n_edge) + 0.5) / n_edge
        lines = np.array([-region_width, 0.0, region_width])
        per_line = -(-n_region // 3)
        s = (np.arange(per_line) + 0.5) / per_line
        region_s = np.tile(s, 3)[:n_region]
        region_q = np.repeat(lines, per_line)[:n_region]
        return cls(edge_s=edge_s, region_s=region_s, region_q=region_q)

    @property
    def n_edge_points(self) -> int:
        """Edge points per part (both contour lines)."""
        return 2 * len(self.edge_s)

    @property
    def n_region_points(self) -> int:
        return len(self.region_s)


@dataclass(frozen=True)
class ProjectedParts:
    """The image geometry of every part of N states in V views.

    Attributes
    ----------
    axis_start, axis_end: (V, N, K, 2) pixels of each cone's axis end points.
    depth: (V, N, K) camera depth of each part's axis midpoint, mm.
    edge: (V, N, K, 2·Pe, 2) edge sample points, pixels (first Pe on one side).
    region: (V, N, K, Pr, 2) region sample points, pixels.
    """

    axis_start: np.ndarray
    axis_end: np.ndarray
    depth: np.ndarray
    edge: np.ndarray
    region: np.ndarray


def _cross_section_radius(e: np.ndarray, Rc: np.ndarray, radius: np.ndarray, depth_ratio: np.ndarray) -> np.ndarray:
    """Radius of each cross-section along directions e.

    The cross-section has semi-axis ``radius`` along the part's y axis and
    ``radius · depth_ratio`` along its x axis (support function of the ellipse).
    e (V, N, K, 3) in camera coordinates; Rc (V, N, K, 3, 3) part frames in camera
    coordinates; radius (..., K, S) radii at S fractions; depth_ratio (K,)
    -> (V, N, K, S).
    """
    ey = np.einsum("vnki,vnki->vnk", e, Rc[..., :, 1])
    ex = np.einsum("vnki,vnki->vnk", e, Rc[..., :, 0])
    scale = np.sqrt(ey**2 + (depth_ratio * ex) ** 2)  # (V, N, K)
    return radius * scale[..., None]


def project_parts(model: BodyModel, states: np.ndarray, rig: Rig, layout: SampleLayout,
                  backend: str = "numpy") -> ProjectedParts:
    """Outline samples of every part of every state in every view.

    states (N, D) -> :class:`ProjectedParts` with arrays (V, N, K, ...). ``backend``: the
    forward kinematics of :func:`markerless.body.part_poses` (``"numpy"``, the reference
    that the likelihood kernels are tested against) or its numba twin (``"numba"``, ≈ 1 ms
    less for one state).
    """
    if backend == "numba":
        from markerless.body.kernels import part_poses_fast

        R, t = part_poses_fast(model, np.asarray(states, dtype=float))
    elif backend == "numpy":
        R, t = part_poses(model, states)  # (N, K, 3, 3), (N, K, 3)
    else:
        raise ValueError(f"backend must be 'numpy' or 'numba', got {backend!r}")
    start = t + np.einsum("nkij,kj->nki", R, model.shape_starts)  # (N, K, 3) each cone's two ends
    end = start + np.einsum("nkij,kj->nki", R, model.shape_segments)
    # World -> camera for every view: X_c = R_v X + t_v.   (V, N, K, 3)
    Rv, tv = rig.R, rig.t
    cs = np.einsum("vij,nkj->vnki", Rv, start) + tv[:, None, None, :]
    ce = np.einsum("vij,nkj->vnki", Rv, end) + tv[:, None, None, :]
    Rc = np.einsum("vij,nkjl->vnkil", Rv, R)  # part frames in camera coordinates (V, N, K, 3, 3)
    axis = ce - cs
    mid = 0.5 * (cs + ce)
    e = np.cross(axis, mid)  # ⟂ axis and viewing ray
    e /= np.maximum(np.linalg.norm(e, axis=-1, keepdims=True), 1e-9)
    r0, r1 = model.shape_radii[:, 0, None], model.shape_radii[:, 1, None]  # (K, 1)

    def along(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Axis points (V, N, K, S, 3) and cross-section radii (V, N, K, S) at fractions s (S,)."""
        points = cs[..., None, :] + s[:, None] * axis[..., None, :]
        radius = _cross_section_radius(e, Rc, (1 - s) * r0 + s * r1, model.depth_ratios)
        return points, radius

    p_edge, r_edge = along(layout.edge_s)
    off = r_edge[..., None] * e[..., None, :]  # (V, N, K, Pe, 3)
    edge3 = np.concatenate([p_edge + off, p_edge - off], axis=-2)
    p_reg, r_reg = along(layout.region_s)
    region3 = p_reg + (layout.region_q * r_reg)[..., None] * e[..., None, :]

    K, dist = rig.K, rig.dist
    return ProjectedParts(
        axis_start=camera_to_pixels(cs, K, dist),
        axis_end=camera_to_pixels(ce, K, dist),
        depth=mid[..., 2],
        edge=camera_to_pixels(edge3, K, dist),
        region=camera_to_pixels(region3, K, dist),
    )


def outline_polygons(proj: ProjectedParts) -> np.ndarray:
    """Closed outline of each part: one contour line, then the other reversed.

    -> (V, N, K, 2·Pe + 2, 2) polygons in pixels (the axis end points close the ends).
    """
    Pe = proj.edge.shape[-2] // 2
    side_a = proj.edge[..., :Pe, :]
    side_b = proj.edge[..., Pe:, :][..., ::-1, :]
    return np.concatenate(
        [proj.axis_start[..., None, :], side_a, proj.axis_end[..., None, :], side_b], axis=-2
    )


OUTLINE_LAYOUT = SampleLayout.regular(n_edge=12, n_region=3)
"""Dense contour sampling used for drawing and rendering silhouettes."""


def render_silhouettes(model: BodyModel, state: np.ndarray, rig: Rig, layout: SampleLayout = OUTLINE_LAYOUT) -> np.ndarray:
    """The model's silhouette in every view: filled projected cones.

    state (D,) -> masks (V, H, W) bool, each view drawn at its camera's own size
    ``rig.sizes[v]`` in the corner ``[v, :H_v, :W_v]`` of arrays of the largest
    height H and width W (False beyond it), as :class:`markerless.observe.Observation`
    holds the observed masks. Parts behind a camera are left out.
    """
    proj = project_parts(model, np.asarray(state, float)[None], rig, layout, backend="numba")
    corners = np.round(outline_polygons(proj)[:, 0] * 16).astype(np.int32)  # (V, K, P, 2), 1/16 px
    sizes = np.asarray(rig.sizes, dtype=np.int64)  # (V, 2) width, height
    W, H = sizes.max(axis=0)
    masks = np.zeros((len(rig), H, W), np.uint8)
    for v, (w, h) in enumerate(sizes.tolist()):
        fills = (w, h) == (W, H)
        own = masks[v] if fills else np.zeros((h, w), np.uint8)  # drawn in place where it fills the frame
        for k in np.flatnonzero(proj.depth[v, 0] > 0):  # one convex polygon per part
            cv2.fillConvexPoly(own, corners[v, k], 1, lineType=cv2.LINE_8, shift=4)
        if not fills:
            masks[v, :h, :w] = own
    return masks.view(bool)  # the 0s and 1s as they are


def model_regions(model: BodyModel, state: np.ndarray, rig: Rig, margin: float,
                  layout: SampleLayout = OUTLINE_LAYOUT) -> np.ndarray:
    """Where the person can be, near the model in pose ``state``: its silhouettes, dilated.

    state (D,) -> (V, H, W) bool as :func:`render_silhouettes`, each view's silhouette
    grown by :func:`region_radii` (``margin`` times its own height; a view without
    silhouette stays empty).
    """
    masks = render_silhouettes(model, state, rig, layout)
    return np.stack([grow(m, r) for m, r in zip(masks, region_radii(masks, margin).tolist())])


def region_radii(masks: np.ndarray, margin: float) -> np.ndarray:
    """(V, H, W) bool silhouettes -> (V,) int: ``margin`` times each one's height in pixels, rounded up.

    At least 1 pixel; 0 for a view without silhouette. :func:`model_regions` grows
    the silhouettes by these radii, and the observation stage keeps only the
    foreground within them (:func:`markerless.observe.keep_near`), so that another
    person or a moving object elsewhere in a view does not pull the track.
    """
    height = np.array([cv2.boundingRect(m.view(np.uint8))[3] for m in masks], dtype=np.int64)  # (V,)
    return np.where(height > 0, np.maximum(1, np.ceil(margin * height)), 0).astype(np.int64)
