"""Background plates learnt from the recording itself, when a camera has no empty-scene shot.

Real recordings rarely come with a clean plate: the person is in the room before the
cameras start. A plate can still be read off the video, because a person who moves
covers each pixel in only a few of the frames. The **temporal median** of frames
sampled over the whole recording is, at each pixel and in each channel, the value that
at least half of the samples reach from above and from below; where the person covers
a pixel in fewer than half of the samples, the median is a background sample
(Cucchiara et al. 2003; Piccardi 2004, §2.2)::

    frames = sample_frames(sequence.n_frames, params.n_samples)        # (K,) spread over the recording
    images = np.stack([sequence.read_frame(cam, f) for f in frames])  # (K, H, W, 3)
    learnt = learn_plate(images, frames, params)                       # LearntPlate: plate (H, W, 3), ...

The plate is then used exactly like a user's plate, through
:class:`~markerless.observe.foreground.PlateForeground` (gain compensation, shadows,
cleanup).

**How many frames.** ``n_samples = 25`` by default, evenly spaced over the whole
recording (all frames of a shorter one). The median of K noisy samples of one grey
level has a standard deviation of about 1.25 σ / √K (0.25 σ for K = 25, far below
the 25 grey levels of the colour test), and spreading the samples over the whole
recording is what keeps a walking person under half of them at every pixel; more
samples cost reading time and memory (K frames of one camera are held at once)
without changing the plate.

**When the median is not used.** :func:`learn_plate` marks a plate unreliable, and the
tracker falls back on MOG2 (:class:`~markerless.observe.foreground.MogForeground`)
for that camera, in two cases: fewer than ``min_samples`` frames (5: a median of
fewer frames keeps a person who covers a pixel in a couple of them), or a scene that
is not static: in the median sample more than ``max_changed`` (25 %) of the pixels
differ from the plate by the colour test of the foreground stage. A person covers a
few per cent of an image; a quarter of it changing means a moving camera, a light
switched on or off, a crowd, for which an adaptive model is the better guess.

**The person's own region.** Where the person stands still for more than half of
the samples, the median keeps them. :func:`temporal_median` takes ``exclude (K, H,
W)``: the pixels of each sample that must not teach the background (the tracked
model's dilated silhouettes at the sample frames); each pixel's median is then taken
over its other samples, and ``counts`` says how many there were. A pixel that the
person covers in every sample (the middle of a person walking towards the camera)
is seen in no frame; :func:`learn_plate` inpaints it from the plate around it.

References
----------
R. Cucchiara, C. Grana, M. Piccardi, A. Prati. "Detecting moving objects, ghosts,
and shadows in video streams." IEEE TPAMI 25(10), 2003 (the median background).

M. Piccardi. "Background subtraction techniques: a review." IEEE SMC 2004.

A. Telea. "An image inpainting technique based on the fast marching method." Journal
of Graphics Tools 9(1), 2004 (``cv2.INPAINT_TELEA``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from markerless.observe.foreground import ForegroundParams, _classify, _median_u8
from markerless.schema import COUNT, FRACTION, check_fields, setting

INPAINT_RADIUS = 5
"""Pixels around a hole that :func:`learn_plate`'s inpainting reads."""

__all__ = ["BackgroundParams", "LearntPlate", "changed_fractions", "learn_plate", "sample_frames", "temporal_median"]


@dataclass(frozen=True)
class BackgroundParams:
    """Settings of the learnt background plates (see the module docstring).

    Attributes
    ----------
    n_samples:
        Frames sampled evenly over the recording for the median (K). Default 25.
    min_samples:
        Fewer frames than this: no median, MOG2 instead. Default 5.
    max_changed:
        A median sample with more than this fraction of its pixels unlike the
        plate marks the scene as not static: MOG2 instead. Default 0.25.
    foreground:
        The colour test that decides "unlike the plate" (:class:`ForegroundParams`).
    """

    n_samples: int = setting(25, rule=COUNT)
    min_samples: int = setting(5, rule=COUNT)
    max_changed: float = setting(0.25, rule=FRACTION)
    foreground: ForegroundParams = field(default_factory=ForegroundParams)

    def __post_init__(self) -> None:
        check_fields(self)


def sample_frames(n_frames: int, n_samples: int) -> np.ndarray:
    """``(K,)`` int: ``min(n_samples, n_frames)`` distinct frames evenly spread over ``0 .. n_frames - 1``,
    the first and the last included."""
    if n_frames < 1 or n_samples < 1:
        raise ValueError(f"need n_frames >= 1 and n_samples >= 1, got {n_frames} and {n_samples}")
    k = min(n_samples, n_frames)
    return np.unique(np.round(np.linspace(0, n_frames - 1, k)).astype(np.int64))


def temporal_median(images: np.ndarray, exclude: np.ndarray | None = None,
                    rows: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """The per-pixel, per-channel median of K frames, leaving out excluded samples.

    Parameters
    ----------
    images : (K, H, W, C) uint8
        The sampled frames.
    exclude : (K, H, W) bool, optional
        Samples that must not count (True: pixel (y, x) of frame k is left out).
    rows:
        Image rows sorted at once (memory: K × rows × W × C × 2 bytes).

    Returns
    -------
    plate : (H, W, C) uint8
        The median of each pixel's n counted samples: the middle one for odd n, the
        rounded mean of the two middle ones for even n; where n = 0, the median of
        all K samples.
    counts : (H, W) int
        n, the samples each pixel's median was taken over.
    """
    images = np.asarray(images)
    if images.ndim != 4 or images.dtype != np.uint8 or len(images) == 0:
        raise ValueError(f"images must be (K, H, W, C) uint8 with K >= 1, got {images.shape} {images.dtype}")
    K, H, W, _ = images.shape
    if exclude is not None and np.shape(exclude) != (K, H, W):
        raise ValueError(f"exclude must be {(K, H, W)}, got {np.shape(exclude)}")
    plate = np.empty(images.shape[1:], np.uint8)
    counts = np.full((H, W), K, np.int64)
    for r in range(0, H, rows):  # row blocks bound the memory of the sort
        block = images[:, r:r + rows].astype(np.uint16)  # (K, h, W, C)
        n = np.full(block.shape[1:3], K, np.int64)
        if exclude is not None:
            out = np.asarray(exclude[:, r:r + rows], bool)
            block[out] = 256  # sorts after every grey level
            n = K - out.sum(axis=0)
        block.sort(axis=0)
        m = np.maximum(n, 1)[None, ..., None]  # (1, h, W, 1)
        lo = np.take_along_axis(block, (m - 1) // 2, axis=0)[0]
        hi = np.take_along_axis(block, m // 2, axis=0)[0]
        median = (lo + hi + 1) // 2  # (h, W, C); lo == hi for odd n
        none = n == 0
        if none.any():  # every sample excluded: the median of all of them
            every = np.sort(images[:, r:r + rows][:, none].astype(np.uint16), axis=0)  # (K, P, C)
            median[none] = (every[(K - 1) // 2] + every[K // 2] + 1) // 2
        plate[r:r + rows] = median
        counts[r:r + rows] = n
    return plate, counts


def changed_fractions(images: np.ndarray, plate: np.ndarray, params: ForegroundParams = ForegroundParams()
                      ) -> np.ndarray:
    """The fraction of each frame's pixels that the foreground stage's colour test finds unlike ``plate``.

    images (K, H, W, 3) uint8, plate (H, W, 3) uint8 -> (K,) float: the raw per-pixel test of
    :func:`markerless.observe.foreground.foreground_mask` (denoised, no gain, no cleanup),
    on every second pixel in each direction (a global statistic needs no more).
    """
    sub = (slice(None, None, 2), slice(None, None, 2))
    reference = _median_u8(plate, params.denoise_ksize)[sub].astype(np.float32)
    out = np.empty(len(images))
    for k, image in enumerate(images):  # K ~ 25 frames
        changed, _ = _classify(_median_u8(image, params.denoise_ksize)[sub].astype(np.float32), reference, params)
        out[k] = changed.mean()
    return out


@dataclass(frozen=True)
class LearntPlate:
    """A camera's plate learnt from its frames (:func:`learn_plate`).

    Attributes
    ----------
    plate : (H, W, 3) uint8
        The temporal median (BGR).
    frames : (K,) int
        The frames it was taken over.
    changed : (K,) float
        Each sample's fraction of pixels unlike the plate (:func:`changed_fractions`).
    reliable:
        False when the median is not to be used (too few frames, a scene that is
        not static): the caller falls back on MOG2.
    """

    plate: np.ndarray
    frames: np.ndarray
    changed: np.ndarray
    reliable: bool


def learn_plate(images: np.ndarray, frames: np.ndarray, params: BackgroundParams = BackgroundParams(),
                exclude: np.ndarray | None = None) -> LearntPlate:
    """The temporal median of a camera's sampled frames, and whether it can serve as its plate.

    Parameters
    ----------
    images : (K, H, W, 3) uint8
        The frames ``frames`` (K,) of one camera (:func:`sample_frames`).
    params:
        Settings.
    exclude : (K, H, W) bool, optional
        Pixels of each sample left out of the median (:func:`temporal_median`);
        a pixel left out of every sample is inpainted from the plate around it
        (Telea 2004), as no frame shows it without the person.

    Returns
    -------
    LearntPlate
        Reliable when there are at least ``min_samples`` frames and the median
        sample has at most ``max_changed`` of its pixels unlike the plate.
    """
    plate, counts = temporal_median(images, exclude)
    unseen = counts == 0  # the person covers the pixel in every sample: fill it in from around it
    if exclude is not None and unseen.any():
        plate = cv2.inpaint(plate, unseen.view(np.uint8), INPAINT_RADIUS, cv2.INPAINT_TELEA)
    changed = changed_fractions(images, plate, params.foreground)
    reliable = len(images) >= params.min_samples and float(np.median(changed)) <= params.max_changed
    return LearntPlate(plate=plate, frames=np.asarray(frames, np.int64), changed=changed, reliable=reliable)
