"""Fused numba kernels of the background subtraction in :func:`markerless.observe.foreground_mask`.

The numpy reference path of :mod:`markerless.observe` builds a dozen float32
(H, W) and (H, W, 3) temporaries per view (denoised images, the gain-corrected
plate, differences, dot products, residuals, boolean masks). The kernels here
compute the same thing one pixel at a time, reading the two 8-bit images and
writing one (H, W) uint8 mask, with every intermediate in registers:

- :func:`subsample_gain`: the global gain of :func:`markerless.observe.estimate_gain`,
  estimated twice on the subsample (all usable pixels, then those within the
  colour threshold of the first gain's plate);
- :func:`foreground_u8`: the Horprasert-style test of ``observe.foreground._classify``
  (colour distance, brightness distortion α, chromaticity distortion CD,
  shadow range), with the raw foreground as 0/1.

**Same results, to the bit.** Every value is float32 and is computed with the
same operations in the same order as numpy does (``(p0 + p1) + p2`` for the
three-channel dot products, as ``np.einsum`` accumulates; no fused
multiply-adds: the kernels are compiled *without* fastmath), and the thresholds
arrive as float32, as numpy casts Python floats next to float32 arrays. So the
masks equal the reference path's exactly (the tests compare them; d, α, CD and
the chromaticity allowance also agreed bit for bit on 307,200 random pixels
with a non-unit gain, where summing the dot product in another order changes
α on a fifth of them).

**Medians by counting.** The gain is a per-channel median of ``I / B`` over
8-bit values with ``16 <= B <= 250``: a ratio takes one of at most 256 × 256
values (39,895 distinct float32 values). :func:`ratio_table` ranks them once;
a median is then a histogram over the ranks of the samples and a walk to the
middle counts, O(n + 39,895) with no sort and no copy of the samples, and the
same float32 value that ``np.median`` returns (the mean of the two middle
values, in float32, when n is even).

The kernels are serial and release the GIL (``nogil``): in tracking, the views
are segmented in a background thread (:func:`markerless.observe.prefetch`)
while the filter's own parallel kernels use the cores.

References
----------
T. Horprasert, D. Harwood, L. S. Davis. "A statistical approach for real-time
robust background subtraction and shadow detection." ICCV Frame-Rate Workshop,
1999.
"""

from __future__ import annotations

from functools import cache

import numba as nb
import numpy as np

__all__ = ["PLATE_MAX", "PLATE_MIN", "foreground_u8", "ratio_table", "subsample_gain"]

# No fastmath: contraction into fused multiply-adds or reassociation would change the
# float32 results, and with them the pixels at the thresholds.
_KERNEL = dict(cache=True, nogil=True)
_HELPER = dict(cache=True, nogil=True)  # called by the kernels; LLVM inlines it (numba's inlining only compiles slower)

PLATE_MIN = 16
PLATE_MAX = 250
"""Plate values used for the gain (well exposed), as in :func:`markerless.observe.estimate_gain`."""

_EPS = np.float32(1e-6)  # observe.foreground._EPS next to float32 arrays


@cache
def ratio_table() -> tuple[np.ndarray, np.ndarray]:
    """Every ratio of two 8-bit values: its rank among the distinct ratios, and their values.

    Returns
    -------
    rank : (65536,) int32
        ``rank[256 * b + i]`` is the rank of ``float32(i) / float32(max(b, eps))``
        (numpy's ``image / np.maximum(background, eps)`` in float32) among the
        distinct values, in increasing order; equal ratios share a rank.
    value : (R,) float32
        The distinct ratios in increasing order (R <= 65536).
    """
    b, i = np.divmod(np.arange(256 * 256), 256)
    ratio = i.astype(np.float32) / np.maximum(b.astype(np.float32), _EPS)
    value, rank = np.unique(ratio, return_inverse=True)
    return rank.astype(np.int32), value.astype(np.float32)


# --------------------------------------------------------------------------- per pixel


@nb.njit(**_HELPER)
def _distance(i0, i1, i2, b0, b1, b2):
    """Colour distance ``d = |I - B|`` (float32)."""
    d0, d1, d2 = i0 - b0, i1 - b1, i2 - b2
    return np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@nb.njit(**_HELPER)
def _is_foreground(i0, i1, i2, b0, b1, b2, color_threshold, chroma_floor, chroma_ratio,
                   shadow_min, highlight_max):
    """Horprasert's test of one pixel, colour I against gain-corrected plate B (all float32).

    Foreground = changed (``d > color_threshold``) and not a shadow/highlight,
    where a shadow keeps the chromaticity (``CD <= max(floor, ratio · α |B|)``)
    with ``α`` in ``[shadow_min, highlight_max]``.
    """
    if not _distance(i0, i1, i2, b0, b1, b2) > color_threshold:
        return False
    bb = (b0 * b0 + b1 * b1 + b2 * b2) + _EPS
    alpha = (i0 * b0 + i1 * b1 + i2 * b2) / bb                       # α = I·B / |B|²
    r0, r1, r2 = i0 - alpha * b0, i1 - alpha * b1, i2 - alpha * b2
    chroma = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)                     # CD = |I - αB|
    allowed = chroma_ratio * alpha * np.sqrt(bb)
    if chroma_floor > allowed:
        allowed = chroma_floor
    shadow = chroma <= allowed and alpha >= shadow_min and alpha <= highlight_max
    return not shadow


@nb.njit(**_KERNEL)
def foreground_u8(image, plate, gain, color_threshold, chroma_floor, chroma_ratio,
                  shadow_min, highlight_max):
    """Raw foreground of ``observe.foreground._classify``, one pass over the pixels.

    Parameters
    ----------
    image, plate : (H, W, 3) uint8
        Denoised frame and plate.
    gain : (3,) float32
        Per-channel gain applied to the plate (``plate * gain`` in float32).
    color_threshold, chroma_floor, chroma_ratio, shadow_min, highlight_max : float32
        As in :class:`markerless.observe.ForegroundParams`.

    Returns
    -------
    mask : (H, W) uint8
        1 on the foreground, 0 on background, shadows and highlights.
    """
    H, W = image.shape[0], image.shape[1]
    g0, g1, g2 = gain[0], gain[1], gain[2]
    out = np.empty((H, W), np.uint8)
    for y in range(H):
        for x in range(W):
            fg = _is_foreground(
                np.float32(image[y, x, 0]), np.float32(image[y, x, 1]), np.float32(image[y, x, 2]),
                np.float32(plate[y, x, 0]) * g0, np.float32(plate[y, x, 1]) * g1,
                np.float32(plate[y, x, 2]) * g2,
                color_threshold, chroma_floor, chroma_ratio, shadow_min, highlight_max,
            )
            out[y, x] = 1 if fg else 0
    return out


# --------------------------------------------------------------------------- gain


@nb.njit(**_HELPER)
def _median_of_counts(counts, n, value):
    """``np.median`` of n values given as counts per rank, (R,) int32 (float32; n >= 1)."""
    k_lo, k_hi = (n - 1) // 2, n // 2  # 0-based ranks of the two middle values (equal if n odd)
    lo = value[0]
    seen = 0
    for r in range(counts.shape[0]):
        seen += counts[r]
        if seen > k_lo and seen - counts[r] <= k_lo:
            lo = value[r]
        if seen > k_hi:
            return (lo + value[r]) / np.float32(2.0)  # np.mean of the middle pair, in float32
    return np.float32(1.0)  # not reached for n >= 1


@nb.njit(**_HELPER)
def _gain_pass(image, plate, stride, prior, color_threshold, rank, value, counts):
    """Per-channel median of I / B on the stride grid, over plate values in 16..250.

    With ``color_threshold >= 0`` only pixels within that colour distance of
    ``prior * plate`` count (those ``observe.foreground._classify`` judges neither
    foreground nor shadow). A channel without usable pixels has gain 1.
    ``counts`` (3, R) int32 is scratch space.
    """
    H, W = image.shape[0], image.shape[1]
    counts[:] = 0
    n = np.zeros(3, np.int64)
    p0, p1, p2 = prior[0], prior[1], prior[2]
    for y in range(0, H, stride):
        for x in range(0, W, stride):
            if color_threshold >= 0:
                d = _distance(
                    np.float32(image[y, x, 0]), np.float32(image[y, x, 1]), np.float32(image[y, x, 2]),
                    np.float32(plate[y, x, 0]) * p0, np.float32(plate[y, x, 1]) * p1,
                    np.float32(plate[y, x, 2]) * p2,
                )
                if d > color_threshold:
                    continue
            for c in range(3):
                b = plate[y, x, c]
                if PLATE_MIN <= b and b <= PLATE_MAX:
                    counts[c, rank[256 * np.int64(b) + image[y, x, c]]] += 1
                    n[c] += 1
    gain = np.ones(3, np.float32)
    for c in range(3):
        if n[c] > 0:
            gain[c] = _median_of_counts(counts[c], n[c], value)
    return gain


@nb.njit(**_KERNEL)
def _subsample_gain(image, plate, stride, color_threshold, rank, value):
    counts = np.empty((3, value.shape[0]), np.int32)
    first = _gain_pass(image, plate, stride, np.ones(3, np.float32), np.float32(-1.0), rank, value, counts)
    return _gain_pass(image, plate, stride, first, color_threshold, rank, value, counts)


def subsample_gain(image: np.ndarray, plate: np.ndarray, stride: int, color_threshold: float) -> np.ndarray:
    """The two-pass gain of :func:`markerless.observe.foreground_mask`, from 8-bit images.

    Parameters
    ----------
    image, plate : (H, W, 3) uint8
        Denoised frame and plate; every ``stride``-th pixel in each direction is used.
    stride:
        Subsampling step (``observe.foreground.GAIN_STRIDE``).
    color_threshold:
        Colour distance below which a pixel counts as background for the
        second estimate.

    Returns
    -------
    gain : (3,) float32
        Equal to ``estimate_gain(I_s, B_s, valid=~changed).astype(float32)`` of the
        numpy path.
    """
    rank, value = ratio_table()
    return _subsample_gain(image, plate, int(stride), np.float32(color_threshold), rank, value)
