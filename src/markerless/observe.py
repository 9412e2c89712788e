"""The observation stage: foreground masks, edge (gradient) maps and region maps.

The likelihood (paper eq. 3) compares a body-model hypothesis with two images
per view: a *gradient map*, high near the person's outline, scored at points on
the projected outline of each body part; and a *region map*, the foreground,
scored at points inside each part. Both come from a foreground mask, so this
module has two halves.

**Foreground masks.** With an empty-scene plate per camera,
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

**Edge and region maps.** :func:`edge_map` builds the gradient map of paper
section 2.1.2 from a mask; :func:`region_map` the region map;
:func:`observe_frame` both for all V views; :func:`iter_observations` streams
them over a sequence, taking per camera the precomputed masks when the folder
has them, else background subtraction against the plate, else MOG2::

    seq = open_sequence("SEQ")
    for f, obs in iter_observations(seq, ObserveParams()):
        obs.masks, obs.edges, obs.regions          # (V, H, W) each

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

Y. Dong, G. N. DeSouza. "A new hierarchical particle filtering for markerless
human motion capture." IEEE CIVI 2009, section 2.1.2 (gradient map).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence as SequenceOf
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import cv2
import numpy as np

from markerless.schema import ODD, ODD_OR_OFF, check_fields, check_value, setting

if TYPE_CHECKING:
    from markerless.io.sequence import Sequence

__all__ = [
    "ForegroundParams",
    "MaskCleanup",
    "MogForeground",
    "MogParams",
    "Observation",
    "ObserveParams",
    "PlateForeground",
    "clean_mask",
    "edge_map",
    "edge_normaliser",
    "estimate_gain",
    "fill_holes",
    "foreground_mask",
    "iter_observations",
    "keep_largest_components",
    "mask_source",
    "mask_iou",
    "observe_frame",
    "region_map",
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


# --------------------------------------------------------------------------- edge and region maps


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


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


def _fill_edge_maps(masks: np.ndarray, out: np.ndarray, ksize: int, sigma: float, normalise: bool) -> None:
    """Write the edge maps of ``masks (V, H, W)`` bool into ``out (V, H, W)`` float32, zeros outside each box."""
    scale = edge_normaliser(ksize, sigma) if normalise else None
    for v in range(masks.shape[0]):  # one view at a time, each on its own box
        box = _edge_box(masks[v], ksize)
        if box is not None:
            out[v][box] = _edge_map_box(np.ascontiguousarray(masks[v][box]), ksize, sigma, scale)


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

    Attributes
    ----------
    masks : (V, H, W) bool
        Foreground.
    edges : (V, H, W) float32
        Gradient maps (:func:`edge_map`), in [0, 1].
    regions : (V, H, W) float32
        Region maps (:func:`region_map`).
    padded : tuple of two (V, H + 2, W + 2) float32, optional
        ``edges`` and ``regions`` inside a one-pixel border of zeros, as the
        likelihood kernels read them (a sample outside the image reads 0,
        without a test). :func:`observe_frame` computes the maps inside these
        arrays, so ``edges`` and ``regions`` are views of them and no copy is
        made; otherwise :meth:`padded_maps` makes them on first use. The maps
        are not to be changed after that.
    """

    masks: np.ndarray
    edges: np.ndarray
    regions: np.ndarray
    padded: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def n_views(self) -> int:
        """V."""
        return int(self.masks.shape[0])

    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)``."""
        return int(self.masks.shape[2]), int(self.masks.shape[1])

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


def observe_frame(
    masks: np.ndarray, edge_ksize: int = 13, edge_sigma: float = 0.0, region_blur: int = 0
) -> Observation:
    """Edge and region maps of one frame's masks.

    The maps are computed inside zero-bordered arrays (:attr:`Observation.padded`).

    Parameters
    ----------
    masks : (V, H, W) bool
        Foreground per view.
    edge_ksize, edge_sigma:
        Gaussian of :func:`edge_map` (default 13, as :class:`ObserveParams`).
    region_blur:
        Blur of :func:`region_map` (0: off).

    Returns
    -------
    Observation
    """
    masks = np.ascontiguousarray(masks, dtype=bool)
    if masks.ndim != 3:
        raise ValueError(f"masks must be (V, H, W), got {masks.shape}")
    check_value("int", ODD, edge_ksize, "edge_ksize")
    check_value("int", ODD_OR_OFF, region_blur, "region_blur")
    V, H, W = masks.shape
    padded = (np.zeros((V, H + 2, W + 2), np.float32), np.zeros((V, H + 2, W + 2), np.float32))
    edges, regions = (p[:, 1:-1, 1:-1] for p in padded)
    _fill_edge_maps(masks, edges, edge_ksize, edge_sigma, normalise=True)
    regions[...] = region_map(masks, region_blur)
    return Observation(masks=masks, edges=edges, regions=regions, padded=padded)


@dataclass(frozen=True)
class ObserveParams:
    """Settings of the observation stage.

    Attributes
    ----------
    foreground:
        Background subtraction against plates (:class:`ForegroundParams`).
    mog:
        Adaptive subtraction where a camera has no plate (:class:`MogParams`).
    edge_ksize, edge_sigma:
        Gaussian of the gradient map; sigma 0 = OpenCV's default (2.3 px for
        13). Default 13, where the paper has 5×5: the tracked model's radii are
        a guess and the person is not made of cones, so the model's outline
        lies a few pixels off the observed one, beyond the 2 px that a 5×5 map
        reaches. Chosen on CMU 131_01 (docs/tuning.md, "The gradient map's
        width"); ``markerless track --config`` with ``edge_ksize = 5`` gives
        the paper's map.
    region_blur:
        Blur of the region map (0: off).
    """

    foreground: ForegroundParams = field(default_factory=ForegroundParams)
    mog: MogParams = field(default_factory=MogParams)
    edge_ksize: int = setting(13, rule=ODD)
    edge_sigma: float = setting(0.0)
    region_blur: int = setting(0, rule=ODD_OR_OFF)

    def __post_init__(self) -> None:
        check_fields(self)


def mask_source(sequence: Sequence, camera: str) -> Literal["masks", "background", "mog"]:
    """Where :func:`iter_observations` takes a camera's foreground from."""
    if sequence.has_masks(camera):
        return "masks"
    if sequence.has_background(camera):
        return "background"
    return "mog"


def iter_observations(
    sequence: Sequence,
    params: ObserveParams = ObserveParams(),
    cameras: SequenceOf[str] | None = None,
    start: int = 0,
    stop: int | None = None,
) -> Iterator[tuple[int, Observation]]:
    """Stream the observations of a sequence, one frame at a time.

    Per camera the foreground comes from ``masks/<cam>/`` when present, else
    from background subtraction against ``background/<cam>.png``, else from
    MOG2 learnt from frame ``start`` on (see :func:`mask_source`). Videos are
    decoded only for cameras that need them. Iteration ends early, with a
    warning, if a video is truncated (see :meth:`Sequence.iter_frames`).

    Parameters
    ----------
    sequence:
        An opened sequence.
    params:
        Settings.
    cameras:
        V camera names (default: all, in calibration order).
    start, stop:
        Frame range (default: all frames).

    Yields
    ------
    f : int
        Frame number.
    observation : Observation
        V views, in the order of ``cameras``.
    """
    names = tuple(sequence.camera_names if cameras is None else cameras)
    sources = {name: mask_source(sequence, name) for name in names}
    from_masks = [n for n in names if sources[n] == "masks"]
    from_images = [n for n in names if sources[n] != "masks"]
    subtractors = {n: PlateForeground(sequence.read_background(n), params.foreground) if sources[n] == "background"
                   else MogForeground(params.mog) for n in from_images}
    stop = sequence.n_frames if stop is None else stop

    mask_stream = sequence.iter_masks(from_masks, start, stop) if from_masks else None
    image_stream = sequence.iter_frames(from_images, start, stop) if from_images else None
    try:
        for f in range(start, stop):
            views: dict[str, np.ndarray] = {}
            if mask_stream is not None:
                item = next(mask_stream, None)
                if item is None:
                    return
                views.update(zip(from_masks, item[1]))
            if image_stream is not None:
                item = next(image_stream, None)
                if item is None:
                    return
                for name, image in zip(from_images, item[1]):
                    views[name] = subtractors[name].apply(image)
            masks = np.stack([views[n] for n in names])
            yield f, observe_frame(masks, params.edge_ksize, params.edge_sigma, params.region_blur)
    finally:
        for stream in (mask_stream, image_stream):
            if stream is not None:
                stream.close()


def prefetch(items: Iterator, depth: int = 2) -> Iterator:
    """Run an iterator in a background thread, ``depth`` items ahead of its consumer.

    Decoding images, background subtraction and edge maps (OpenCV, which releases
    the GIL) then overlap with the filter of the previous frame. Items arrive in
    order; an exception in the producer is raised in the consumer; closing the
    returned generator stops the producer.
    """
    import queue
    import threading

    buffer: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def produce() -> None:
        try:
            for item in items:
                while not stop.is_set():
                    try:
                        buffer.put(("item", item), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    break
            buffer.put(("end", done))
        except BaseException as exc:  # handed to the consumer, which re-raises it
            buffer.put(("error", exc))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()

    thread = threading.Thread(target=produce, name="markerless-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            kind, value = buffer.get()
            if kind == "end":
                return
            if kind == "error":
                raise value
            yield value
    finally:
        stop.set()
        while thread.is_alive():  # drain so a producer blocked on put() can finish
            try:
                buffer.get(timeout=0.1)
            except queue.Empty:
                pass
        thread.join()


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
