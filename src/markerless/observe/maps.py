"""Edge and region maps: what the likelihood scores a body pose against, per view.

The likelihood (Dong & DeSouza, eq. 3) compares a body-model hypothesis with two
images per view: a *gradient map*, high near the person's outline, scored at
points on the projected outline of each body part; and a *region map*, the
foreground, scored at points inside each part. Both come from a foreground mask
(:mod:`markerless.observe.foreground`): :func:`edge_map` builds the gradient
map of the paper's section 2.1.2, :func:`region_map` the region map, and
:func:`observe_frame` both for all V views of a frame, as one
:class:`Observation`::

    obs = observe_frame(masks)                    # masks (V, H, W) bool
    obs.masks, obs.edges, obs.regions             # (V, H, W) each
    edges, regions = obs.padded_maps()            # (V, H + 2, W + 2), as the kernels read them

Where the frame's image is at hand, the gradient map also holds the image's own
edges *inside* the silhouette (:func:`image_edges`, merged by
:func:`observe_frame`): an arm in front of the torso has no outline in the mask,
but it has one in the image. Not in the paper; ``ObserveParams.inner_edges``,
on in ``markerless track``'s defaults (docs/tuning.md, "Root steps that hold the
limbs").

Cameras of one rig may differ in image size. :func:`observe_frame` then takes
a list of V masks ``(H_v, W_v)``, computes each view's maps at its own size and
places them in the top-left corner of common ``(V, H, W)`` arrays, H and W the
largest height and width (:attr:`Observation.sizes` holds each view's own).
Outside a view's own image its maps are 0 and its mask False, which is what a
sample outside the image reads anyway (the zero border of :meth:`~Observation.padded_maps`),
so every view scores exactly as it would alone at its own size.

References
----------
Y. Dong, G. N. DeSouza. "A new hierarchical particle filtering for markerless
human motion capture." IEEE CIVI 2009, section 2.1.2 (gradient map).
"""

from __future__ import annotations

from collections.abc import Sequence as SequenceOf
from dataclasses import dataclass, field

import cv2
import numpy as np

from markerless.observe.keypoints import KeypointFrame
from markerless.schema import ODD, ODD_OR_OFF, check_value

__all__ = ["INNER_CANNY", "INNER_ERODE", "Observation", "common_frame", "edge_map", "edge_normaliser", "image_edges",
           "observe_frame", "region_map", "remask"]


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))

INNER_CANNY = (100.0, 250.0)
"""Canny's hysteresis thresholds for :func:`image_edges` (on 8-bit grey levels; docs/tuning.md)."""

INNER_ERODE = 7
"""Image edges count only this many pixels or more inside the silhouette: nearer the outline, the
mask's own outline speaks, and the person's edge against the background is the same line."""
_INNER_DISC = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * INNER_ERODE + 1, 2 * INNER_ERODE + 1))


def image_edges(gray: np.ndarray) -> np.ndarray:
    """The image's own edges: ``gray (H, W)`` uint8 -> ``(H, W)`` bool, Canny with :data:`INNER_CANNY`."""
    return cv2.Canny(np.ascontiguousarray(gray), *INNER_CANNY) > 0


def _from_channels(images: np.ndarray, n_views: int) -> np.ndarray:
    """(H, W, V) images as (V, H, W) (cv2 drops a single channel axis)."""
    h, w = images.shape[:2]
    return np.moveaxis(images.reshape(h, w, n_views), -1, 0)


def edge_normaliser(ksize: int = 5, sigma: float = 0.0) -> float:
    """Response of the blurred boundary of a half-plane on its boundary pixels.

    The boundary of an axis-aligned straight edge is two pixels wide (one on
    each side), so after a separable Gaussian with 1-D weights ``k`` centred
    at ``c`` a boundary pixel receives ``k[c] + k[c+1]``.
    """
    k = cv2.getGaussianKernel(ksize, sigma, cv2.CV_64F).ravel()
    c = ksize // 2
    return float(k[c] + (k[c + 1] if ksize > 1 else 0.0))


def edge_map(
    mask: np.ndarray, ksize: int = 5, sigma: float = 0.0, normalise: bool = True
) -> np.ndarray:
    """The paper's "gradient map": proximity to the silhouette's outline, in [0, 1].

    Reading of Dong & DeSouza, section 2.1.2: the gradient map is computed from
    the foreground's edges and smoothed with a 5×5 Gaussian, so that its
    "value represents proximity to the edges", in [0, 1]. Here:

    1. boundary = pixels whose label differs from one of their 4-neighbours
       (morphological gradient with a 3×3 cross: one pixel on each side of
       the outline; the cross gives nearly the same response for every edge
       orientation, 1.0 at 0° and 20°, 0.94 at 45°, where a 3×3 square gives
       up to 1.31);
    2. convolve it with a ``ksize × ksize`` Gaussian;
    3. divide by the response on the boundary of a large half-plane
       (:func:`edge_normaliser`) and clip to [0, 1].

    So a pixel on a straight edge is exactly 1, the value decays with
    distance to the outline (1, 0.5, 0.1, 0 for ``ksize = 5``), and it is
    exactly 0 more than ``ksize // 2`` pixels away from every boundary pixel.
    Corners and thin parts can exceed 1 before clipping. A mask with no
    outline (empty, or foreground everywhere; the image border is not an
    outline) gives zeros.

    Only the mask's bounding box, grown by the reach of both steps, is
    filtered (:func:`_edge_box`); outside it the map is exactly 0, and inside
    it the values are those of the whole image: bit for bit with ``sigma = 0``
    (OpenCV's default weights, dyadic for ksize <= 7), to float32 rounding
    (< 1e-6) with another sigma, where OpenCV's order of summation depends on
    the row's length.

    Parameters
    ----------
    mask : (H, W) or (V, H, W) bool
        Foreground of one view, or of V views.
    ksize:
        Odd Gaussian kernel size (the paper: 5).
    sigma:
        Gaussian standard deviation in pixels; 0 takes OpenCV's default for
        ``ksize`` (1.1 for 5).
    normalise:
        Scale and clip as in step 3; False returns the raw blurred boundary
        (also in [0, 1], about 0.61 on an edge for ``ksize = 5``).

    Returns
    -------
    edges : (H, W) or (V, H, W) float32
    """
    check_value("int", ODD, ksize, "ksize")
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim not in (2, 3):
        raise ValueError(f"mask must be (H, W) or (V, H, W), got {mask.shape}")
    views = np.ascontiguousarray(mask[None] if mask.ndim == 2 else mask)
    edges = np.zeros(views.shape, dtype=np.float32)
    _fill_edge_maps(views, edges, ksize, sigma, normalise)
    return edges[0] if mask.ndim == 2 else edges


def _fill_edge_maps(masks: np.ndarray, out: np.ndarray, ksize: int, sigma: float, normalise: bool,
                    inner: list | None = None) -> None:
    """Write the edge maps of ``masks (V, H, W)`` bool into ``out (V, H, W)`` float32, zeros outside each box;
    with ``inner``, V arrays ``(H, W)`` bool of image edges (None for a view without), those inside the
    silhouette too."""
    scale = edge_normaliser(ksize, sigma) if normalise else None
    for v in range(masks.shape[0]):  # one view at a time, each on its own box
        box = _edge_box(masks[v], ksize)
        if box is not None:
            mask = np.ascontiguousarray(masks[v][box])
            out[v][box] = _edge_map_box(mask, ksize, sigma, scale)
            if inner is not None and inner[v] is not None:
                out[v][box] = np.maximum(out[v][box], _inner_map_box(mask, inner[v][box], ksize, sigma, scale))


def _inner_map_box(mask: np.ndarray, edges: np.ndarray, ksize: int, sigma: float, scale: float | None) -> np.ndarray:
    """The image ``edges (h, w)`` bool at least :data:`INNER_ERODE` pixels inside ``mask (h, w)`` bool, blurred
    and scaled as the outline is in :func:`_edge_map_box`: (h, w) float32."""
    inside = cv2.erode(mask.view(np.uint8), _INNER_DISC, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    lines = (edges & (inside > 0)).astype(np.float32)
    blurred = cv2.GaussianBlur(lines, (ksize, ksize), sigma, borderType=cv2.BORDER_REPLICATE)
    return blurred if scale is None else np.clip(blurred / scale, 0.0, 1.0)


def _edge_box(mask: np.ndarray, ksize: int) -> tuple[slice, slice] | None:
    """The part of an (H, W) bool mask where its edge map can be nonzero, plus a margin.

    The boundary reaches 1 pixel beyond the foreground and the Gaussian
    ``ksize // 2`` further; one more pixel of zeros on each side makes the
    box's own border (morphology ignores the image border, the blur
    replicates it) behave as the zeros beyond it. None if the mask is empty.
    """
    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    if w == 0 or h == 0:
        return None
    r = ksize // 2 + 2
    height, width = mask.shape
    return slice(max(y - r, 0), min(y + h + r, height)), slice(max(x - r, 0), min(x + w + r, width))


def _edge_map_box(mask: np.ndarray, ksize: int, sigma: float, scale: float | None) -> np.ndarray:
    """Steps 1-3 of :func:`edge_map` on an (h, w) bool mask: (h, w) float32 (scale None: raw)."""
    boundary = cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_GRADIENT, _CROSS).astype(np.float32)
    blurred = cv2.GaussianBlur(boundary, (ksize, ksize), sigma, borderType=cv2.BORDER_REPLICATE)
    return blurred if scale is None else np.clip(blurred / scale, 0.0, 1.0)


def region_map(mask: np.ndarray, blur_ksize: int = 0) -> np.ndarray:
    """The foreground as a float map (the paper's region term).

    Parameters
    ----------
    mask : (H, W) or (V, H, W) bool
    blur_ksize:
        Odd Gaussian kernel size for a light blur (0: off, the default), which
        softens the cost of a pixel's misalignment at the outline.

    Returns
    -------
    regions : (H, W) or (V, H, W) float32
        1 on the foreground, 0 elsewhere (values in [0, 1] when blurred).
    """
    check_value("int", ODD_OR_OFF, blur_ksize, "blur_ksize")
    mask = np.asarray(mask, dtype=bool)
    regions = mask.astype(np.float32)
    if blur_ksize <= 1 or regions.size == 0:
        return regions
    views = regions[None] if mask.ndim == 2 else regions
    blurred = cv2.GaussianBlur(
        np.ascontiguousarray(np.moveaxis(views, 0, -1)), (blur_ksize, blur_ksize), 0,
        borderType=cv2.BORDER_REPLICATE,
    )
    out = np.ascontiguousarray(_from_channels(blurred, views.shape[0]), dtype=np.float32)
    return out[0] if mask.ndim == 2 else out


# --------------------------------------------------------------------------- observations


@dataclass
class Observation:
    """What the likelihood sees of one frame, for V views of H×W pixels.

    Views of different image sizes share arrays of the largest height H and
    width W; view v's own image is the corner ``[:, :H_v, :W_v]`` (``sizes[v] =
    (W_v, H_v)``), and beyond it its mask is False and its maps are 0.

    Attributes
    ----------
    masks : (V, H, W) bool
        Foreground.
    edges : (V, H, W) float32
        Gradient maps (:func:`edge_map`), in [0, 1].
    regions : (V, H, W) float32
        Region maps (:func:`region_map`).
    sizes : (V, 2) int, optional
        Each view's own ``(width, height)``; None (the default) when every view
        is H×W.
    padded : tuple of two (V, H + 2, W + 2) float32, optional
        ``edges`` and ``regions`` inside a one-pixel border of zeros, as the
        likelihood kernels read them (a sample outside the image reads 0,
        without a test). :func:`observe_frame` computes the maps inside these
        arrays, so ``edges`` and ``regions`` are views of them and no copy is
        made; otherwise :meth:`padded_maps` makes them on first use. The maps
        are not to be changed after that.
    keypoints : KeypointFrame, optional
        One person's 2D keypoint detections per view
        (:mod:`markerless.observe.keypoints`), where the run reads them; the
        likelihood then adds its keypoint term.
    image_edges : V arrays (H_v, W_v) bool or None, optional
        Each view's image edges (:func:`image_edges`; None for a view whose image
        was not decoded), merged into :attr:`edges` inside the silhouette and kept
        so that maps made again from fewer pixels of foreground
        (:func:`markerless.observe.keep_near`) keep them too.
    """

    masks: np.ndarray
    edges: np.ndarray
    regions: np.ndarray
    padded: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    sizes: np.ndarray | None = None
    keypoints: KeypointFrame | None = None
    image_edges: list | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        V, H, W = self.masks.shape
        if self.sizes is None:
            self.sizes = np.tile(np.array([W, H], dtype=np.int64), (V, 1))
        self.sizes = np.asarray(self.sizes, dtype=np.int64).reshape(V, 2)

    @property
    def n_views(self) -> int:
        """V."""
        return int(self.masks.shape[0])

    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` of the arrays: every view's size, or the largest width and height
        when the views differ (each view's own is in :attr:`sizes`)."""
        return int(self.masks.shape[2]), int(self.masks.shape[1])

    def view_mask(self, v: int) -> np.ndarray:
        """View v's foreground at its own size, ``(H_v, W_v)`` bool (a view of :attr:`masks`)."""
        W, H = self.sizes[v]
        return self.masks[v, :H, :W]

    def padded_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """``(edges, regions)``, each (V, H + 2, W + 2) float32 with a zero border."""
        if self.padded is None:
            self.padded = (_zero_border(self.edges), _zero_border(self.regions))
        return self.padded


def _zero_border(maps: np.ndarray) -> np.ndarray:
    """(V, H, W) -> (V, H + 2, W + 2) float32: the maps inside a one-pixel border of zeros."""
    out = np.zeros((maps.shape[0], maps.shape[1] + 2, maps.shape[2] + 2), dtype=np.float32)
    out[:, 1:-1, 1:-1] = maps
    return out


def common_frame(views: SequenceOf[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """V per-view arrays of their own sizes in one array of the largest: ``(stacked, sizes)``.

    Parameters
    ----------
    views : V arrays (H_v, W_v, ...)
        E.g. one frame's masks of cameras of different image sizes.

    Returns
    -------
    stacked : (V, H, W, ...)
        View v in the corner ``[v, :H_v, :W_v]``, zeros (False) beyond it; H, W
        the largest height and width.
    sizes : (V, 2) int
        ``(W_v, H_v)`` per view.
    """
    views = [np.asarray(view) for view in views]
    if not views:
        raise ValueError("no views")
    sizes = np.array([(view.shape[1], view.shape[0]) for view in views], dtype=np.int64)
    W, H = sizes.max(axis=0)
    out = np.zeros((len(views), H, W, *views[0].shape[2:]), dtype=views[0].dtype)
    for v, view in enumerate(views):  # V ~ 4 copies
        out[v, : view.shape[0], : view.shape[1]] = view
    return out, sizes


def observe_frame(
    masks: np.ndarray | SequenceOf[np.ndarray], edge_ksize: int = 13, edge_sigma: float = 0.0, region_blur: int = 0,
    edges_in_image: SequenceOf[np.ndarray | None] | None = None,
) -> Observation:
    """Edge and region maps of one frame's masks.

    The maps are computed inside zero-bordered arrays (:attr:`Observation.padded`).

    Parameters
    ----------
    masks : (V, H, W) bool, or V arrays (H_v, W_v) bool
        Foreground per view; a list when the views differ in size. Each view's
        maps are computed at its own size (the image border is no outline) and
        placed in common arrays (:func:`common_frame`).
    edge_ksize, edge_sigma:
        Gaussian of :func:`edge_map` (default 13, as :class:`ObserveParams`).
    region_blur:
        Blur of :func:`region_map` (0: off).
    edges_in_image : V arrays (H_v, W_v) bool or None, optional
        Each view's :func:`image_edges` (None for a view without): those at least
        :data:`INNER_ERODE` pixels inside its silhouette join its gradient map, blurred
        and scaled as the outline is, by their maximum.

    Returns
    -------
    Observation
    """
    check_value("int", ODD, edge_ksize, "edge_ksize")
    check_value("int", ODD_OR_OFF, region_blur, "region_blur")
    if isinstance(masks, np.ndarray):
        if masks.ndim != 3:
            raise ValueError(f"masks must be (V, H, W), got {masks.shape}")
        masks, sizes = np.ascontiguousarray(masks, dtype=bool), None
    else:
        views = [np.asarray(m, dtype=bool) for m in masks]
        if any(m.ndim != 2 for m in views):
            raise ValueError(f"each view's mask must be (H_v, W_v), got {[m.shape for m in views]}")
        masks, sizes = common_frame(views)
        if (sizes == sizes[0]).all():
            sizes = None
    V, H, W = masks.shape
    padded = (np.zeros((V, H + 2, W + 2), np.float32), np.zeros((V, H + 2, W + 2), np.float32))
    edges, regions = (p[:, 1:-1, 1:-1] for p in padded)
    inner = None if edges_in_image is None else list(edges_in_image)
    if inner is not None and len(inner) != V:
        raise ValueError(f"edges_in_image must hold one entry per view ({V}), got {len(inner)}")
    _fill_maps(masks, sizes, edges, regions, range(V), edge_ksize, edge_sigma, region_blur, inner)
    return Observation(masks=masks, edges=edges, regions=regions, padded=padded, sizes=sizes, image_edges=inner)


def _fill_maps(masks: np.ndarray, sizes: np.ndarray | None, edges: np.ndarray, regions: np.ndarray, views,
               edge_ksize: int, edge_sigma: float, region_blur: int, inner: list | None) -> None:
    """Write the maps of ``views`` (indices) of ``masks (V, H, W)`` bool into ``edges`` and ``regions``
    (V, H, W) float32, whose maps of those views are zeros beforehand; ``sizes`` (V, 2) each view's own,
    or None where all are H×W; ``inner`` as :func:`observe_frame`'s ``edges_in_image``."""
    for v in views:  # each view at its own size
        w, h = (masks.shape[2], masks.shape[1]) if sizes is None else sizes[v].tolist()
        own = masks[v : v + 1] if sizes is None else np.ascontiguousarray(masks[v, :h, :w])[None]
        _fill_edge_maps(own, edges[v : v + 1, :h, :w], edge_ksize, edge_sigma, normalise=True,
                        inner=None if inner is None else inner[v : v + 1])
        if region_blur <= 1:  # the region map is the mask: written on its box, the zeros beyond left untouched
            x, y, bw, bh = cv2.boundingRect(own[0].view(np.uint8))
            regions[v, y : y + bh, x : x + bw] = own[0, y : y + bh, x : x + bw]
        elif sizes is not None:
            regions[v, :h, :w] = region_map(own[0], region_blur)
    if region_blur > 1 and sizes is None:
        regions[...] = region_map(masks, region_blur)  # every view: blurred, as one image of V channels


def remask(obs: Observation, masks: dict[int, np.ndarray], edge_ksize: int = 13, edge_sigma: float = 0.0,
           region_blur: int = 0) -> Observation:
    """``obs`` with the foreground of some views replaced and their maps made again, **in place**.

    masks: view index -> ``(H_v, W_v)`` bool, that view's new foreground. The maps
    are those :func:`observe_frame` makes of the new masks, bit for bit (the same
    settings, and ``obs.image_edges``), without new arrays of every view: for a
    caller that no longer needs ``obs`` as it was (the tracking loop, whose
    stream's observation is used once). Only the old maps' boxes and the new ones
    are written: the rest of the arrays' pages are never touched. Returns ``obs``.
    """
    views = sorted(masks)
    for v in views:
        W, H = obs.sizes[v]
        old = obs.masks[v, :H, :W]
        box = _edge_box(old, edge_ksize)  # the old maps are zero beyond it (a blurred region map is made anew)
        if box is not None:
            obs.edges[v][box] = 0.0
            obs.regions[v][box] = 0.0
        old[...] = masks[v]
    sizes = None if (obs.sizes == obs.sizes[0]).all() else obs.sizes
    _fill_maps(obs.masks, sizes, obs.edges, obs.regions, views, edge_ksize, edge_sigma, region_blur, obs.image_edges)
    if obs.padded is not None and not np.shares_memory(obs.padded[0], obs.edges):
        obs.padded = None  # copies of the old maps: made again on first use
    return obs
