"""Foreground masks: where the person is in each image.

With an empty-scene plate per camera,
:func:`foreground_mask` subtracts the background in the spirit of Horprasert,
Harwood & Davis (1999). Each pixel's colour I is compared with the plate's
colour B after a global gain compensation g (the per-channel median of I / B
over the image, which absorbs a slow change of illumination or exposure):

- colour distance ``d = |I - gB|``: small means background;
- brightness distortion ``α = (I · gB) / |gB|²``: how much brighter or darker
  the pixel is along the background's colour direction;
- chromaticity distortion ``CD = |I - α gB|``: how far the colour is from that
  direction.

A pixel that differs (large d) but keeps the background's chromaticity (small
CD) with ``α`` in a shadow/highlight range is a *cast shadow* (or highlight),
not the person; anything else that differs is foreground. The raw mask is then
cleaned: a morphological opening removes speckle, a closing bridges small
gaps, only the largest connected components are kept and small holes are
filled. Without plates, :class:`MogForeground` runs OpenCV's adaptive mixture
model (Zivkovic 2004) over the sequence, with its shadow label excluded.

The gain and the per-pixel test run in fused numba kernels, one pass over the
pixels (:mod:`markerless.foreground_kernels`, ≈ 3 ms per 640×480 view instead
of ≈ 25 ms); ``foreground_mask(..., backend="numpy")`` is the whole-array
reference implementation, and gives the same masks. The cleanup labels
components only inside the foreground's bounding box. Over a video,
:class:`PlateForeground` tests and cleans each frame only near the previous
frame's mask (``ForegroundParams.window_margin``) and searches the whole image
again whenever the person is not found well inside that window.

References
----------
T. Horprasert, D. Harwood, L. S. Davis. "A statistical approach for real-time
robust background subtraction and shadow detection." ICCV Frame-Rate Workshop,
1999.

Z. Zivkovic. "Improved adaptive Gaussian mixture model for background
subtraction." ICPR 2004 (``cv2.createBackgroundSubtractorMOG2``).

C. Grana, D. Borghesani, R. Cucchiara. "Optimized block-based connected
components labeling with decision trees." IEEE Trans. Image Processing 19(6),
2010; F. Bolelli, S. Allegretti, L. Baraldi, C. Grana. "Spaghetti labeling:
directed acyclic graphs for block-based connected components labeling." IEEE
Trans. Image Processing 29, 2019 (``cv2.connectedComponentsWithStats``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
from scipy import ndimage

from markerless.schema import ODD_OR_OFF, check_value

__all__ = [
    "GAIN_STRIDE",
    "ForegroundParams",
    "MaskCleanup",
    "MogForeground",
    "MogParams",
    "PlateForeground",
    "clean_mask",
    "estimate_gain",
    "fill_holes",
    "foreground_mask",
    "grow",
    "keep_largest_components",
    "keep_touching",
    "mask_iou",
]

_EPS = 1e-6


# --------------------------------------------------------------------------- mask cleanup


@dataclass(frozen=True)
class MaskCleanup:
    """How a raw foreground mask is cleaned (:func:`clean_mask`).

    Attributes
    ----------
    open_size:
        Diameter in pixels of the elliptical opening that removes speckle
        (0 or 1: off). Default 3.
    close_size:
        Diameter of the closing that bridges small gaps (0 or 1: off). Default 5.
    max_components:
        Keep at most this many connected components, largest first (a limb
        can be cut off from the body by a thin occlusion). Default 3.
    min_component_ratio:
        Drop components smaller than this fraction of the largest. Default 0.1.
    max_hole_ratio:
        Fill holes up to this fraction of the foreground area; None fills
        every hole. Default 0.02: speckle inside the person is filled, a real
        gap such as an arm akimbo is kept.
    """

    open_size: int = 3
    close_size: int = 5
    max_components: int = 3
    min_component_ratio: float = 0.1
    max_hole_ratio: float | None = 0.02

    def __post_init__(self) -> None:
        check_value("int", ODD_OR_OFF, self.open_size, "open_size")
        check_value("int", ODD_OR_OFF, self.close_size, "close_size")
        if self.max_components < 1:
            raise ValueError(f"max_components must be >= 1, got {self.max_components}")
        if not 0.0 <= self.min_component_ratio <= 1.0:
            raise ValueError(
                f"min_component_ratio must lie in [0, 1], got {self.min_component_ratio}"
            )
        if self.max_hole_ratio is not None and self.max_hole_ratio < 0:
            raise ValueError(f"max_hole_ratio must be >= 0 or None, got {self.max_hole_ratio}")


def keep_largest_components(
    mask: np.ndarray, max_components: int = 1, min_component_ratio: float = 0.0
) -> np.ndarray:
    """Keep the largest 8-connected components of a mask.

    Parameters
    ----------
    mask : (H, W) bool
    max_components:
        At most this many components are kept, largest first.
    min_component_ratio:
        Components smaller than this fraction of the largest are dropped.

    Returns
    -------
    (H, W) bool
    """
    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        mask.astype(np.uint8), connectivity=8, ltype=cv2.CV_32S
    )
    if n <= 1:
        return np.zeros(mask.shape, dtype=bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    order = np.argsort(-areas, kind="stable")[:max_components]
    order = order[areas[order] >= min_component_ratio * areas[order[0]]]
    keep = np.zeros(n, dtype=bool)
    keep[order + 1] = True
    return keep[labels]


def grow(mask: np.ndarray, radius: int) -> np.ndarray:
    """``mask (H, W) bool`` dilated by OpenCV's elliptical disc of ``radius`` pixels.

    The dilation runs on the mask's bounding box grown by the radius, where all
    of it lies (a copy; ``radius`` 0 or an empty mask: the mask itself).
    """
    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    if h == 0 or radius <= 0:
        return mask
    H, W = mask.shape
    box = slice(max(y - radius, 0), min(y + h + radius, H)), slice(max(x - radius, 0), min(x + w + radius, W))
    out = mask.copy()
    out[box] = cv2.dilate(np.ascontiguousarray(mask[box]).view(np.uint8), _disc(radius)) > 0
    return out


def _disc(radius: int) -> np.ndarray:
    """OpenCV's elliptical structuring element, ``(2r + 1, 2r + 1)`` uint8, symmetric about its centre."""
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def keep_touching(mask: np.ndarray, region: np.ndarray, radius: int = 0) -> np.ndarray:
    """Keep the 8-connected components of a mask that touch a region, whole.

    Parameters
    ----------
    mask : (H, W) bool
    region : (H, W) bool
        Where the wanted object may be (e.g. the tracked body's projection).
    radius:
        The region counts as grown by this many pixels (:func:`grow`). The result
        is that of ``keep_touching(mask, grow(region, radius))``, but the growing is
        done only around the components that do not overlap the region itself:
        a component within ``radius`` of it, dilated, is tested against it (the disc
        is symmetric), one component at a time, on the component's box grown by
        the radius.

    Returns
    -------
    (H, W) bool
        The components with a pixel in ``region``; ``mask`` itself when none
        touches it (with nothing near the region, there is nothing to go by).
    """
    box = _foreground_box(mask.view(np.uint8))
    if box is None:
        return mask
    # the labels alone: OpenCV's statistics cost 7x the labelling, and the boxes are needed only here and there
    n, labels = cv2.connectedComponents(mask[box].view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    keep = np.zeros(n, dtype=bool)
    keep[labels[region[box]]] = True
    keep[0] = False  # the background
    if radius > 0 and not keep[1:].all():
        _keep_within(keep, labels, _component_boxes(labels, n), (box[0].start, box[1].start), region, radius)
    if not keep.any() or keep[1:].all():
        return mask
    out = np.zeros_like(mask)
    out[box] = keep[labels]
    return out


def _component_boxes(labels: np.ndarray, n: int) -> np.ndarray:
    """(n, 4) int ``(left, top, width, height)`` of each label of ``labels (h, w)`` in ``0 .. n-1``, as
    ``cv2.connectedComponentsWithStats`` gives its first four columns (row 0, the background: zeros)."""
    boxes = np.zeros((n, 4), dtype=np.int64)
    for c, found in enumerate(ndimage.find_objects(labels, max_label=n - 1), start=1):  # one pass over the labels
        if found is not None:
            rows, cols = found
            boxes[c] = cols.start, rows.start, cols.stop - cols.start, rows.stop - rows.start
    return boxes


def _keep_within(keep: np.ndarray, labels: np.ndarray, boxes: np.ndarray, corner: tuple[int, int],
                 region: np.ndarray, radius: int) -> None:
    """Set ``keep[c]`` for each component ``c`` not yet kept that lies within ``radius`` of ``region``.

    ``labels (h, w)`` the components of the mask's box, whose top-left pixel is
    ``corner`` (row, column) of the image, and ``boxes (n, 4)`` their boxes
    (:func:`_component_boxes`); ``region (H, W)`` bool, the whole image. A component whose box,
    grown by the radius, holds none of the region's box is skipped without dilating.
    """
    H, W = region.shape
    rx, ry, rw, rh = cv2.boundingRect(region.view(np.uint8))
    x0, y0 = boxes[:, 0] + corner[1] - radius, boxes[:, 1] + corner[0] - radius  # (n,) in the image
    x1, y1 = x0 + boxes[:, 2] + 2 * radius, y0 + boxes[:, 3] + 2 * radius
    near = (x0 < rx + rw) & (x1 > rx) & (y0 < ry + rh) & (y1 > ry) & ~keep
    near[0] = False
    disc = _disc(radius)
    for c in np.flatnonzero(near):  # the few components by the body that miss its projection
        rows, cols = slice(max(y0[c], 0), min(y1[c], H)), slice(max(x0[c], 0), min(x1[c], W))
        left, top, width, height = boxes[c]  # the component's own box, in the mask's box
        own = np.zeros((rows.stop - rows.start, cols.stop - cols.start), np.uint8)
        r, q = top + corner[0] - rows.start, left + corner[1] - cols.start  # ... and in the window
        own[r:r + height, q:q + width] = labels[top:top + height, left:left + width] == c
        keep[c] = bool((cv2.dilate(own, disc).view(bool) & region[rows, cols]).any())


def fill_holes(mask: np.ndarray, max_hole_ratio: float | None = None) -> np.ndarray:
    """Fill background regions enclosed by the foreground.

    A hole is a 4-connected background component that does not touch the
    image border (4-connectivity is the dual of the foreground's 8).

    Parameters
    ----------
    mask : (H, W) bool
    max_hole_ratio:
        Fill only holes of at most this fraction of the foreground area;
        None fills all.

    Returns
    -------
    (H, W) bool
    """
    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        (~mask).astype(np.uint8), connectivity=4, ltype=cv2.CV_32S
    )
    if n <= 1:
        return mask.copy()
    border = np.unique(
        np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    )
    fill = np.ones(n, dtype=bool)
    fill[0] = False  # label 0 is the foreground itself
    fill[border] = False
    if max_hole_ratio is not None:
        fill &= stats[:, cv2.CC_STAT_AREA] <= max_hole_ratio * np.count_nonzero(mask)
    return mask | fill[labels]


def _ellipse(size: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))


def _foreground_box(mask: np.ndarray) -> tuple[slice, slice] | None:
    """Bounding box of the nonzero pixels of an (H, W) uint8 mask, or None if there are none.

    Its top-left corner is moved to even coordinates: OpenCV labels 8-connected
    components block by block (2×2 blocks, Grana et al. 2010; Bolelli et al.
    2019), so a crop on the same block grid numbers the components in the same
    order as the whole image does, and ties in area are broken alike.
    """
    x, y, w, h = cv2.boundingRect(mask)
    if w == 0 or h == 0:
        return None
    return slice(y & ~1, y + h), slice(x & ~1, x + w)


def clean_mask(mask: np.ndarray, cleanup: MaskCleanup = MaskCleanup()) -> np.ndarray:
    """Open, close, keep the largest components, fill holes.

    The component and hole steps run on the bounding box of what the
    morphology leaves (:func:`_foreground_box`), typically a tenth of the
    image: every foreground component lies inside it, and a background region
    in the box touches the box's border exactly when it reaches the image
    border outside, so the result equals that of the whole image.

    Parameters
    ----------
    mask : (H, W) bool or uint8
        Raw foreground (uint8: nonzero is foreground).
    cleanup:
        The settings.

    Returns
    -------
    (H, W) bool
    """
    m = np.asarray(mask).astype(np.uint8, copy=False)
    if cleanup.open_size > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _ellipse(cleanup.open_size))
    if cleanup.close_size > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _ellipse(cleanup.close_size))
    out = np.zeros(m.shape, dtype=bool)
    box = _foreground_box(m)
    if box is None:
        return out
    kept = keep_largest_components(m[box] > 0, cleanup.max_components, cleanup.min_component_ratio)
    inner = _foreground_box(kept.view(np.uint8))
    if inner is not None:
        kept[inner] = fill_holes(kept[inner], cleanup.max_hole_ratio)
    out[box] = kept
    return out


# --------------------------------------------------------------------------- background subtraction


@dataclass(frozen=True)
class ForegroundParams:
    """Settings of :func:`foreground_mask` (intensities in 8-bit grey levels).

    Attributes
    ----------
    denoise_ksize:
        Median filter of image and plate before the per-pixel tests, odd
        kernel size (0: off). Suppresses sensor noise without smearing the
        outline outwards, as a Gaussian would (a 5×5 Gaussian cost 5 IoU
        points on a 40-pixel-wide synthetic person). Default 3.
    gain_compensation:
        Divide out a global per-channel gain (median of image / plate over
        the pixels judged background), for slow illumination or exposure
        changes. Default True.
    color_threshold:
        Colour distance ``|I - gB|`` below which a pixel is background.
        Default 25.
    chroma_floor, chroma_ratio:
        A pixel keeps the background's chromaticity when
        ``CD <= max(chroma_floor, chroma_ratio * α |gB|)``: an absolute
        allowance for noise on dark pixels (default 10) and a relative one,
        about the angle in radians between the two colours (default 0.1).
    shadow_min, highlight_max:
        Brightness distortion range ``[shadow_min, highlight_max]`` in which a
        pixel of unchanged chromaticity is a shadow or highlight, i.e.
        background. A pixel darker than ``shadow_min`` times the background is
        foreground whatever its colour (black clothes). Defaults 0.55 and 1.3
        (0.55 tuned on the built-in walk, seeds 0-1: mask IoU 0.935 at 0.4,
        0.957 at 0.55, 0.937 at 0.65; dark clothes over a grey floor otherwise
        pass for shadow).
    cleanup:
        Morphological cleanup of the raw mask (:class:`MaskCleanup`).
    window_margin:
        Pixels around the previous frame's mask that :class:`PlateForeground`
        searches in the next frame (the person moves a few pixels per frame);
        0 searches the whole image every frame. Default 32. See
        :meth:`PlateForeground.apply`.
    """

    denoise_ksize: int = 3
    gain_compensation: bool = True
    color_threshold: float = 25.0
    chroma_floor: float = 10.0
    chroma_ratio: float = 0.1
    shadow_min: float = 0.55
    highlight_max: float = 1.3
    cleanup: MaskCleanup = field(default_factory=MaskCleanup)
    window_margin: int = 32

    def __post_init__(self) -> None:
        check_value("int", ODD_OR_OFF, self.denoise_ksize, "denoise_ksize")
        if self.window_margin < 0:
            raise ValueError(f"window_margin must be >= 0, got {self.window_margin}")
        if not 0.0 < self.shadow_min <= 1.0 <= self.highlight_max:
            raise ValueError(
                "need 0 < shadow_min <= 1 <= highlight_max, "
                f"got {self.shadow_min}, {self.highlight_max}"
            )
        for name in ("color_threshold", "chroma_floor", "chroma_ratio"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


def estimate_gain(
    image: np.ndarray, background: np.ndarray, valid: np.ndarray | None = None
) -> np.ndarray:
    """Global per-channel gain between an image and its background plate.

    The median of ``image / background`` over well-exposed pixels (plate
    value in 16..250): robust as long as fewer than half the pixels are
    foreground or shadow.

    Parameters
    ----------
    image, background : (H, W, 3) float
    valid : (H, W) bool, optional
        Pixels to use (e.g. those already judged background).

    Returns
    -------
    gain : (3,) float
        ``image ≈ gain * background`` on the background (1 where a channel
        has no usable pixel).
    """
    usable = (background >= 16.0) & (background <= 250.0)
    if valid is not None:
        usable &= valid[..., None]
    ratio = image / np.maximum(background, _EPS)
    gain = np.ones(image.shape[-1])
    for c in range(image.shape[-1]):  # one median per channel
        values = ratio[..., c][usable[..., c]]
        if values.size:
            gain[c] = float(np.median(values))
    return gain


def _classify(
    image: np.ndarray, background: np.ndarray, params: ForegroundParams
) -> tuple[np.ndarray, np.ndarray]:
    """Horprasert-style per-pixel test.

    Parameters
    ----------
    image, background : (H, W, 3) float32
        Denoised image and gain-compensated plate.

    Returns
    -------
    foreground, shadow : (H, W) bool
        Pixels that differ from the plate, and pixels explained as a shadow
        or highlight of it (disjoint).
    """
    diff = image - background
    distance = np.sqrt(np.einsum("hwc,hwc->hw", diff, diff))          # d = |I - B|
    bb = np.einsum("hwc,hwc->hw", background, background) + _EPS
    alpha = np.einsum("hwc,hwc->hw", image, background) / bb          # α = I·B / |B|²
    residual = image - alpha[..., None] * background
    chroma = np.sqrt(np.einsum("hwc,hwc->hw", residual, residual))    # CD = |I - αB|
    allowed = np.maximum(params.chroma_floor, params.chroma_ratio * alpha * np.sqrt(bb))
    changed = distance > params.color_threshold
    shadow = (
        changed
        & (chroma <= allowed)
        & (alpha >= params.shadow_min)
        & (alpha <= params.highlight_max)
    )
    return changed & ~shadow, shadow


def _median_u8(image: np.ndarray, ksize: int) -> np.ndarray:
    """Median-filtered (H, W, 3) uint8 image, contiguous (ksize 0/1: unfiltered)."""
    image = np.ascontiguousarray(image, dtype=np.uint8)
    return cv2.medianBlur(image, ksize) if ksize > 1 else image


GAIN_STRIDE = 4
"""Pixel stride of the subsample on which :func:`foreground_mask` estimates the gain."""

Backend = Literal["numba", "numpy"]


def _gain_numpy(img: np.ndarray, plate: np.ndarray, params: ForegroundParams) -> np.ndarray:
    """Reference path of the global gain: ``img, plate (H, W, 3) uint8`` (denoised) -> (3,) float32.

    The gain is a global statistic: every GAIN_STRIDE-th pixel in each direction
    (1/16 of them) gives the same medians at a sixteenth of the cost. It is
    estimated twice, the second time on the pixels that the first judged
    background.
    """
    if not params.gain_compensation:
        return np.ones(3, np.float32)
    grid = (slice(None, None, GAIN_STRIDE), slice(None, None, GAIN_STRIDE))
    img_s, plate_s = img[grid].astype(np.float32), plate[grid].astype(np.float32)
    gain = estimate_gain(img_s, plate_s)
    foreground, shadow = _classify(img_s, plate_s * gain.astype(np.float32), params)
    return estimate_gain(img_s, plate_s, valid=~(foreground | shadow)).astype(np.float32)


def _test_numpy(img: np.ndarray, plate: np.ndarray, gain: np.ndarray, params: ForegroundParams) -> np.ndarray:
    """Reference path of the per-pixel test.

    Parameters
    ----------
    img, plate : (h, w, 3) uint8
        Denoised frame and plate (or the same window of both).
    gain : (3,) float32

    Returns
    -------
    foreground : (h, w) bool
        Before cleanup.
    """
    return _classify(img.astype(np.float32), plate.astype(np.float32) * gain, params)[0]


def _gain_numba(img: np.ndarray, plate: np.ndarray, params: ForegroundParams) -> np.ndarray:
    """Fast path of :func:`_gain_numpy` (:mod:`markerless.foreground_kernels`); equal to it."""
    from markerless import foreground_kernels as fk

    if not params.gain_compensation:
        return np.ones(3, np.float32)
    return fk.subsample_gain(img, plate, GAIN_STRIDE, params.color_threshold)


def _test_numba(img: np.ndarray, plate: np.ndarray, gain: np.ndarray, params: ForegroundParams) -> np.ndarray:
    """Fast path of :func:`_test_numpy`, one pass over the pixels: (h, w) uint8, 1 on the foreground."""
    from markerless import foreground_kernels as fk

    f32 = np.float32
    return fk.foreground_u8(
        np.ascontiguousarray(img), np.ascontiguousarray(plate), gain, f32(params.color_threshold),
        f32(params.chroma_floor), f32(params.chroma_ratio), f32(params.shadow_min), f32(params.highlight_max),
    )


_BACKENDS = {"numba": (_gain_numba, _test_numba), "numpy": (_gain_numpy, _test_numpy)}


def foreground_mask(
    image: np.ndarray,
    background: np.ndarray,
    params: ForegroundParams = ForegroundParams(),
    backend: Backend = "numba",
) -> np.ndarray:
    """Foreground by background subtraction against an empty-scene plate.

    Robust to sensor noise (median pre-filter), a global brightness change (gain
    compensation, re-estimated once on the pixels first judged background)
    and cast shadows (brightness/chromaticity distortion test); see the
    module docstring.

    Parameters
    ----------
    image : (H, W, 3) uint8
        The frame (BGR).
    background : (H, W, 3) uint8
        The plate of the same camera.
    params:
        Thresholds and cleanup.
    backend:
        ``"numba"`` (default): gain and per-pixel test in fused kernels, one
        pass over the pixels; ``"numpy"``: the reference path with whole-array
        operations. Both give the same mask (the tests compare them).

    Returns
    -------
    mask : (H, W) bool
        True on the person.
    """
    return PlateForeground(background, params, backend).apply(image)


class PlateForeground:
    """:func:`foreground_mask` for one camera's frames, in order.

    The plate is denoised once, not per frame, and each frame is searched only
    near where the person was in the previous one (:meth:`apply`).

    Parameters
    ----------
    background : (H, W, 3) uint8
        The camera's plate (BGR).
    params, backend:
        As for :func:`foreground_mask`.
    """

    def __init__(self, background: np.ndarray, params: ForegroundParams = ForegroundParams(),
                 backend: Backend = "numba") -> None:
        if background.ndim != 3 or background.shape[2] != 3:
            raise ValueError(f"the background must be (H, W, 3), got {background.shape}")
        if backend not in _BACKENDS:
            raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
        self.params, self.backend = params, backend
        self._plate = _median_u8(background, params.denoise_ksize)
        self._window: tuple[slice, slice] | None = None  # where to search the next frame

    def apply(self, image: np.ndarray) -> np.ndarray:
        """The foreground of the next frame, ``image (H, W, 3) uint8`` BGR -> ``(H, W)`` bool.

        The gain is estimated on the whole image. The per-pixel test and the
        cleanup run on the previous mask's bounding box grown by
        ``params.window_margin`` pixels, and on the whole image on the first
        frame, after an empty mask, and whenever the mask found in the window is
        empty or reaches the window's edge inside the image. Inside the window
        the test is pixel for pixel that of the whole image, so the mask is the
        whole image's, except that foreground far from the person (a second
        person, a moved object), which the cleanup could have kept as another
        component, is not looked for.
        """
        if image.shape != self._plate.shape:
            raise ValueError(
                f"image and background must both be (H, W, 3); got {image.shape} and {self._plate.shape}"
            )
        global_gain, _ = _BACKENDS[self.backend]
        img = _median_u8(image, self.params.denoise_ksize)
        gain = global_gain(img, self._plate, self.params)
        mask = None if self._window is None else self._segment(img, gain, self._window)
        if mask is None:
            mask = self._segment(img, gain, (slice(0, img.shape[0]), slice(0, img.shape[1])))
        self._window = self._next_window(mask)
        return mask

    def _segment(self, img: np.ndarray, gain: np.ndarray, window: tuple[slice, slice]) -> np.ndarray | None:
        """(H, W) bool mask found in ``window`` of the denoised image, or None if it must be searched wider."""
        _, test = _BACKENDS[self.backend]
        found = clean_mask(test(img[window], self._plate[window], gain, self.params), self.params.cleanup)
        (y, x), (H, W) = (window[0].start, window[1].start), img.shape[:2]
        h, w = found.shape
        reaches_edge = ((y > 0 and found[0].any()) or (y + h < H and found[-1].any())
                        or (x > 0 and found[:, 0].any()) or (x + w < W and found[:, -1].any()))
        if (h, w) != (H, W) and (reaches_edge or not found.any()):
            return None
        mask = np.zeros((H, W), dtype=bool)
        mask[window] = found
        return mask

    def _next_window(self, mask: np.ndarray) -> tuple[slice, slice] | None:
        """The previous mask's bounding box grown by the margin (None: search the whole image)."""
        margin = self.params.window_margin
        x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
        if margin == 0 or w == 0:
            return None
        H, W = mask.shape
        return slice(max(y - margin, 0), min(y + h + margin, H)), slice(max(x - margin, 0), min(x + w + margin, W))


@dataclass(frozen=True)
class MogParams:
    """Settings of :class:`MogForeground`.

    Attributes
    ----------
    method:
        ``"mog2"`` (Zivkovic's Gaussian mixture) or ``"knn"``.
    history:
        Frames the model remembers. Default 500.
    threshold:
        MOG2's ``varThreshold`` (squared Mahalanobis distance, default 16) or
        KNN's ``dist2Threshold`` (default 400); None takes OpenCV's default.
    shadow_threshold:
        OpenCV's shadow threshold τ: a pixel darker than the background by a
        factor in [τ, 1] with similar colour is labelled shadow (and excluded).
        Default 0.5.
    learning_rate:
        Per-frame learning rate; negative lets OpenCV choose (1 / history).
    cleanup:
        Morphological cleanup (:class:`MaskCleanup`).
    """

    method: Literal["mog2", "knn"] = "mog2"
    history: int = 500
    threshold: float | None = None
    shadow_threshold: float = 0.5
    learning_rate: float = -1.0
    cleanup: MaskCleanup = field(default_factory=MaskCleanup)

    def __post_init__(self) -> None:
        if self.method not in ("mog2", "knn"):
            raise ValueError(f"method must be 'mog2' or 'knn', got {self.method!r}")
        if self.history < 1:
            raise ValueError(f"history must be >= 1, got {self.history}")


class MogForeground:
    """Adaptive background subtraction for one camera without a plate.

    Feed the camera's frames in order; the model learns the background as it
    goes, so the first frames (and a person standing still from the start)
    are segmented poorly. Shadow pixels (OpenCV label 127) are not foreground.

    Parameters
    ----------
    params:
        Method, history, thresholds and cleanup.
    """

    def __init__(self, params: MogParams = MogParams()) -> None:
        self.params = params
        if params.method == "mog2":
            threshold = 16.0 if params.threshold is None else params.threshold
            self._model = cv2.createBackgroundSubtractorMOG2(
                history=params.history, varThreshold=threshold, detectShadows=True
            )
        else:
            threshold = 400.0 if params.threshold is None else params.threshold
            self._model = cv2.createBackgroundSubtractorKNN(
                history=params.history, dist2Threshold=threshold, detectShadows=True
            )
        self._model.setShadowThreshold(params.shadow_threshold)

    def apply(self, image: np.ndarray) -> np.ndarray:
        """Update the model with the next frame and return its foreground.

        Parameters
        ----------
        image : (H, W, 3) uint8
            BGR frame.

        Returns
        -------
        mask : (H, W) bool
        """
        labels = self._model.apply(image, learningRate=self.params.learning_rate)
        return clean_mask(labels == 255, self.params.cleanup)  # 127 = shadow, 0 = background

    def background_image(self) -> np.ndarray:
        """The model's current background estimate, (H, W, 3) uint8."""
        return self._model.getBackgroundImage()


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two masks of the same shape (any shape).

    Returns 1.0 when both are empty.
    """
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"masks differ in shape: {a.shape} and {b.shape}")
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union
