"""Tests of markerless.observe: background subtraction, edge/region maps, streaming."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import ndimage

from markerless.cameras import default_rig
from markerless.io.sequence import SequenceWriter, open_sequence
from markerless import foreground_kernels
from markerless.observe import foreground as obs_mod
from markerless.observe import (
    GAIN_STRIDE,
    ForegroundParams,
    MaskCleanup,
    MogForeground,
    MogParams,
    Observation,
    ObserveParams,
    PlateForeground,
    clean_mask,
    edge_map,
    edge_normaliser,
    estimate_gain,
    fill_holes,
    foreground_mask,
    image_edges,
    iter_observations,
    keep_near,
    keep_largest_components,
    mask_iou,
    mask_source,
    observe_frame,
    region_map,
    remask,
)

H, W = 240, 320
PERSON_BGR = (40.0, 90.0, 200.0)
# A standing figure, legs apart (the gap between them must stay background).
PERSON = np.array(
    [[150, 40], [175, 40], [180, 80], [200, 150], [190, 220], [175, 220], [165, 160],
     [158, 220], [142, 220], [135, 150], [140, 80]], np.int32,
)


def textured_plate(rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) float: blotchy colours from 60 to 200 plus fine texture."""
    coarse = rng.uniform(60.0, 200.0, (H // 16 + 1, W // 16 + 1, 3)).astype(np.float32)
    plate = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
    plate += rng.normal(0.0, 12.0, (H, W, 3)).astype(np.float32)
    return np.clip(cv2.GaussianBlur(plate, (3, 3), 0), 0.0, 255.0)


def person_mask() -> np.ndarray:
    mask = np.zeros((H, W), np.uint8)
    cv2.fillPoly(mask, [PERSON], 1)
    return mask.astype(bool)


def soft_shadow(mask: np.ndarray) -> np.ndarray:
    """(H, W) in [0, 1]: a blurred ellipse on the floor beside the person's feet."""
    shadow = np.zeros((H, W), np.float32)
    cv2.ellipse(shadow, (230, 215), (45, 12), 0, 0, 360, 1.0, -1)
    shadow = cv2.GaussianBlur(shadow, (31, 31), 0)
    shadow[mask] = 0.0
    return shadow


def scene(
    seed: int, gain: float = 1.10, person_bgr: tuple[float, float, float] | None = PERSON_BGR,
    person_scale: float | None = None, noise: float = 3.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Synthetic frame and plate.

    Returns image (H, W, 3) uint8, plate (H, W, 3) uint8, the exact person mask
    (H, W) bool and the shadow strength (H, W): a textured background, a filled
    polygon person (a flat colour, or the background scaled by ``person_scale``),
    a soft shadow darker by 30 %, a global brightness change ``gain`` and
    Gaussian sensor noise of ``noise`` grey levels on both frame and plate.
    """
    rng = np.random.default_rng(seed)
    background = textured_plate(rng)
    mask = person_mask()
    image = background.copy()
    if person_scale is not None:
        image[mask] *= person_scale
    else:
        image[mask] = person_bgr
    shadow = soft_shadow(mask)
    image *= (1.0 - 0.3 * shadow)[..., None]
    image *= gain
    image += rng.normal(0.0, noise, image.shape)
    plate = background + rng.normal(0.0, noise, background.shape)
    as_u8 = lambda a: np.clip(np.rint(a), 0, 255).astype(np.uint8)  # noqa: E731
    return as_u8(image), as_u8(plate), mask, shadow


# ---------------------------------------------------------------- background subtraction


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_foreground_mask_with_noise_gain_and_soft_shadow(seed: int) -> None:
    image, plate, truth, shadow = scene(seed)
    mask = foreground_mask(image, plate)
    assert mask.dtype == bool and mask.shape == (H, W)
    iou = mask_iou(mask, truth)
    assert iou >= 0.95, iou  # measured 0.994 for seeds 0-2
    assert np.count_nonzero(mask & (shadow > 0.05)) < 20  # the shadow is not the person
    assert not truth[205:220, 163:171].any() and not mask[205:220, 163:171].any()  # legs apart


def test_shadow_test_is_what_removes_the_shadow() -> None:
    image, plate, truth, shadow = scene(0)
    no_shadows = ForegroundParams(shadow_min=1.0, highlight_max=1.0)
    mask = foreground_mask(image, plate, no_shadows)
    assert np.count_nonzero(mask & (shadow > 0.3)) > 1000
    assert mask_iou(mask, truth) < 0.85


def test_gain_compensation_handles_a_large_brightness_change() -> None:
    image, plate, truth, _ = scene(1, gain=1.45, person_bgr=(30.0, 40.0, 120.0))
    assert mask_iou(foreground_mask(image, plate), truth) >= 0.95
    without = foreground_mask(image, plate, ForegroundParams(gain_compensation=False))
    assert mask_iou(without, truth) < 0.5
    background = ~truth & (soft_shadow(truth) == 0)
    gain = estimate_gain(image.astype(float), plate.astype(float), valid=background)
    np.testing.assert_allclose(gain, 1.45, atol=0.02)


def test_dark_clothes_of_the_background_colour_are_foreground() -> None:
    image, plate, truth, _ = scene(2, person_scale=0.25)  # far darker than any shadow
    assert mask_iou(foreground_mask(image, plate), truth) >= 0.95


def test_foreground_params_are_validated() -> None:
    with pytest.raises(ValueError, match="denoise_ksize"):
        ForegroundParams(denoise_ksize=4)
    with pytest.raises(ValueError, match="shadow_min"):
        ForegroundParams(shadow_min=1.2)
    with pytest.raises(ValueError, match="close_size"):
        MaskCleanup(close_size=-3)
    with pytest.raises(ValueError, match="window_margin"):
        ForegroundParams(window_margin=-1)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        foreground_mask(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5, 3), np.uint8))


def moving_person(seed: int, shifts: list[tuple[int, int]], blob_from: int | None = None
                  ) -> tuple[np.ndarray, list[np.ndarray]]:
    """Plate and frames (H, W, 3) uint8 of the polygon person moved by each (dx, dy) in pixels.

    From frame ``blob_from`` on, a 30×30 square of another colour stands in a corner, far from
    the person and a fifth of its area: the cleanup keeps it as a second component.
    """
    rng = np.random.default_rng(seed)
    background = textured_plate(rng)
    as_u8 = lambda a: np.clip(np.rint(a + rng.normal(0.0, 3.0, a.shape)), 0, 255).astype(np.uint8)  # noqa: E731
    frames = []
    for f, (dx, dy) in enumerate(shifts):
        mask = np.zeros((H, W), np.uint8)
        cv2.fillPoly(mask, [PERSON + np.array([dx, dy], np.int32)], 1)
        image = background.copy()
        image[mask > 0] = PERSON_BGR
        if blob_from is not None and f >= blob_from:
            image[5:35, 5:35] = (200.0, 60.0, 30.0)
        frames.append(as_u8(image))
    return as_u8(background), frames


def test_plate_foreground_searches_near_the_last_mask_and_equals_the_whole_image() -> None:
    # 3 px per frame, then jumps of 40 px (the person reaches the window's edge) and of
    # -100 px (it leaves the window): the whole image is searched again, and every mask
    # equals the one found on the whole image.
    shifts = [(3 * f, 0) for f in range(8)] + [(61, 0), (64, 0), (-36, 0), (-33, 2), (-30, 4)]
    plate, frames = moving_person(0, shifts)
    windowed, whole = PlateForeground(plate), PlateForeground(plate, ForegroundParams(window_margin=0))
    for f, image in enumerate(frames):
        mask = windowed.apply(image)
        np.testing.assert_array_equal(mask, whole.apply(image), err_msg=f"frame {f}")
        assert mask.sum() > 4000
        rows, cols = windowed._window
        assert (rows.stop - rows.start) * (cols.stop - cols.start) < 0.5 * H * W  # a window, not the image


def test_plate_foreground_does_not_look_for_foreground_far_from_the_person() -> None:
    plate, frames = moving_person(1, [(2 * f, 0) for f in range(4)], blob_from=2)
    windowed, whole = PlateForeground(plate), PlateForeground(plate, ForegroundParams(window_margin=0))
    for f, image in enumerate(frames):
        mask, everything = windowed.apply(image), whole.apply(image)
        assert everything[10:30, 10:30].all() if f >= 2 else not everything[:40, :40].any()  # kept: a component
        assert not mask[:40, :40].any()
        everything[:40, :40] = False
        np.testing.assert_array_equal(mask, everything)  # and otherwise the same person
    # A fresh subtractor (or foreground_mask) searches the whole image on its first frame.
    assert foreground_mask(frames[-1], plate)[10:30, 10:30].all()


# ---------------------------------------------------------------- numba path = numpy reference


def _raw(image: np.ndarray, plate: np.ndarray, params: ForegroundParams, backend: str) -> np.ndarray:
    """(H, W) bool raw foreground (before cleanup) of one backend."""
    img = obs_mod._median_u8(image, params.denoise_ksize)
    ref = obs_mod._median_u8(plate, params.denoise_ksize)
    gain, test = obs_mod._BACKENDS[backend]
    return test(img, ref, gain(img, ref, params), params).astype(bool)


def near_threshold_pair(seed: int, shape: tuple[int, int] = (96, 128)) -> tuple[np.ndarray, np.ndarray]:
    """Frame and plate (H, W, 3) uint8 whose pixels sit on or next to the thresholds.

    Differences with a colour distance of exactly 25 (e.g. (15, 20, 0)),
    frames at 0.55 and 1.3 times the plate (the shadow range's ends), and
    random colours for the rest.
    """
    rng = np.random.default_rng(seed)
    plate = rng.integers(0, 256, (*shape, 3)).astype(np.int64)
    offsets = np.array([[15, 20, 0], [0, 0, 25], [9, 12, 20], [-15, 0, -20], [14, 20, 0],
                        [16, 20, 0], [0, 0, 0], [-25, 0, 0]])
    image = plate + offsets[rng.integers(0, len(offsets), shape)]
    scale = rng.choice([0.55, 1.3, 0.549, 1.301, 0.7], shape)[..., None]
    scaled = rng.random(shape) < 0.4
    image[scaled] = np.rint(plate * scale)[scaled]
    other = rng.random(shape) < 0.2
    image[other] = rng.integers(0, 256, (np.count_nonzero(other), 3))
    return np.clip(image, 0, 255).astype(np.uint8), np.clip(plate, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize(
    "params",
    [
        ForegroundParams(),
        ForegroundParams(gain_compensation=False, denoise_ksize=0),
        ForegroundParams(color_threshold=12.5, chroma_floor=4.0, chroma_ratio=0.25, shadow_min=0.3,
                         highlight_max=1.8, denoise_ksize=5),
    ],
    ids=["default", "raw-no-gain", "other-thresholds"],
)
def test_numba_and_numpy_backends_give_identical_masks(seed: int, params: ForegroundParams) -> None:
    scenes = [scene(seed)[:2], scene(seed, gain=1.45, person_bgr=(30.0, 40.0, 120.0))[:2],
              scene(seed, gain=0.7, person_scale=0.25)[:2], near_threshold_pair(seed)]
    for image, plate in scenes:
        raw_numba, raw_numpy = _raw(image, plate, params, "numba"), _raw(image, plate, params, "numpy")
        np.testing.assert_array_equal(raw_numba, raw_numpy)  # bit-identical arithmetic: no pixel differs
        np.testing.assert_array_equal(
            foreground_mask(image, plate, params), foreground_mask(image, plate, params, backend="numpy")
        )
    assert 0 < np.count_nonzero(raw_numba) < raw_numba.size  # the threshold scene is mixed


@pytest.mark.parametrize("shape", [(240, 320), (7, 9), (13, 4), (1, 1)])
def test_subsample_gain_by_counting_equals_numpy_medians(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(shape[0])
    for trial in range(4):
        plate = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
        image = np.clip(plate * rng.uniform(0.6, 1.6) + rng.normal(0, 8, plate.shape), 0, 255).astype(np.uint8)
        if trial == 1:
            plate[..., 2] = 5  # no usable plate value in channel 2: gain 1
        if trial == 2:
            image = rng.integers(0, 256, image.shape, dtype=np.uint8)  # few pixels pass the second test
        gain = foreground_kernels.subsample_gain(image, plate, GAIN_STRIDE, 25.0)
        assert gain.dtype == np.float32
        np.testing.assert_array_equal(gain, obs_mod._gain_numpy(image, plate, ForegroundParams()))
        if trial == 1:
            assert gain[2] == 1.0


def test_ratio_table_ranks_every_ratio_of_bytes() -> None:
    rank, value = foreground_kernels.ratio_table()
    b, i = 40, 50
    assert value[rank[256 * b + i]] == np.float32(i) / np.float32(b)
    assert rank[256 * 20 + 10] == rank[256 * 40 + 20]  # equal ratios share a rank
    assert np.all(np.diff(value) > 0)


def _clean_mask_whole_image(mask: np.ndarray, cleanup: MaskCleanup) -> np.ndarray:
    """Reference for clean_mask: every step on the whole image, no crop."""
    m = mask.astype(np.uint8)
    if cleanup.open_size > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cleanup.open_size,) * 2))
    if cleanup.close_size > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cleanup.close_size,) * 2))
    out = keep_largest_components(m > 0, cleanup.max_components, cleanup.min_component_ratio)
    return fill_holes(out, cleanup.max_hole_ratio)


@pytest.mark.parametrize("seed", range(6))
def test_clean_mask_on_the_bounding_box_equals_whole_image(seed: int) -> None:
    rng = np.random.default_rng(seed)
    mask = np.zeros((120, 160), bool)
    for _ in range(rng.integers(3, 30)):  # equal-sized blobs: ties in area at the cut
        y, x = rng.integers(0, 116), rng.integers(0, 156)
        if rng.random() < 0.5:
            mask[y : y + 2, x : x + 2] = True
        else:
            mask[y, x : x + 4] = True
    y, x = rng.integers(0, 80), rng.integers(0, 120)
    mask[y : y + 40, x : x + 30] = True        # a body with holes of several sizes
    mask[y + 5, x + 5] = False
    mask[y + 10 : y + 14, x + 10 : x + 14] = False
    mask[y + 20 : y + 30, x + 8 : x + 22] = False
    for cleanup in (MaskCleanup(), MaskCleanup(open_size=0, close_size=0, max_components=3),
                    MaskCleanup(open_size=0, close_size=0, max_components=5, max_hole_ratio=None)):
        np.testing.assert_array_equal(clean_mask(mask, cleanup), _clean_mask_whole_image(mask, cleanup))
        np.testing.assert_array_equal(clean_mask(mask.astype(np.uint8), cleanup), clean_mask(mask, cleanup))
    assert not clean_mask(np.zeros((8, 8), bool)).any()
    assert clean_mask(np.ones((8, 8), bool)).all()


def test_foreground_backend_is_validated() -> None:
    with pytest.raises(ValueError, match="backend"):
        foreground_mask(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4, 3), np.uint8), backend="cuda")


def test_keep_largest_components_exact() -> None:
    mask = np.zeros((20, 30), bool)
    mask[1:9, 1:9] = True     # 64 px
    mask[12:16, 1:6] = True   # 20 px
    mask[12:14, 20:23] = True  # 6 px
    mask[0, 29] = True        # 1 px
    largest = np.zeros_like(mask)
    largest[1:9, 1:9] = True
    np.testing.assert_array_equal(keep_largest_components(mask, 1), largest)
    two = keep_largest_components(mask, 3, min_component_ratio=0.2)  # drops 6 px and 1 px
    assert np.count_nonzero(two) == 84 and not two[12, 20] and not two[0, 29]
    assert not keep_largest_components(np.zeros((5, 5), bool), 2).any()


def test_fill_holes_small_big_and_open() -> None:
    mask = np.zeros((40, 40), bool)
    mask[5:35, 5:35] = True          # 900 px square
    mask[10, 10] = False             # 1 px hole
    mask[15:25, 15:25] = False       # 100 px hole
    mask[30:40, 20] = False          # a slit open to the border: not a hole
    filled = fill_holes(mask)
    assert filled[10, 10] and filled[20, 20] and not filled[35:40, 20].any()
    assert not filled[30:35, 20].any()
    small = fill_holes(mask, max_hole_ratio=0.05)  # 5 % of ~790 px: only the 1 px hole
    assert small[10, 10] and not small[20, 20]
    assert fill_holes(np.ones((3, 3), bool)).all() and not fill_holes(np.zeros((3, 3), bool)).any()


def test_mog_learns_background_and_excludes_shadows() -> None:
    rng = np.random.default_rng(4)
    plate = textured_plate(rng)
    mog = MogForeground()
    truth = np.zeros((H, W), bool)
    for f in range(40):
        image = plate.copy()
        if f >= 30:  # a square walks in with a shadow beside it
            x = 60 + 8 * (f - 30)
            truth = np.zeros((H, W), bool)
            truth[80:160, x : x + 40] = True
            image[truth] = PERSON_BGR
            image[160:180, x + 40 : x + 90] *= 0.7
        image += rng.normal(0.0, 3.0, image.shape)
        mask = mog.apply(np.clip(image, 0, 255).astype(np.uint8))
    assert mask_iou(mask, truth) >= 0.9
    assert not mask[165:178, x + 45 : x + 85].any()
    assert mog.background_image().shape == (H, W, 3)
    knn = MogForeground(MogParams(method="knn"))
    assert knn.apply(plate.astype(np.uint8)).shape == (H, W)


# ---------------------------------------------------------------- edge and region maps


def reference_edge_map(mask: np.ndarray, ksize: int, sigma: float) -> np.ndarray:
    """Slow, obvious version: 4-neighbour label changes, explicit 2-D convolution."""
    padded = np.pad(mask, 1, mode="edge")
    centre = padded[1:-1, 1:-1]
    boundary = (
        (padded[:-2, 1:-1] != centre) | (padded[2:, 1:-1] != centre)
        | (padded[1:-1, :-2] != centre) | (padded[1:-1, 2:] != centre)
    ).astype(np.float64)
    k = cv2.getGaussianKernel(ksize, sigma, cv2.CV_64F).ravel()
    blurred = ndimage.convolve(boundary, np.outer(k, k), mode="nearest")
    on_edge = k[ksize // 2] + (k[ksize // 2 + 1] if ksize > 1 else 0.0)
    return np.clip(blurred / on_edge, 0.0, 1.0)


def half_plane(shape: tuple[int, int] = (40, 60), column: int = 30) -> np.ndarray:
    mask = np.zeros(shape, bool)
    mask[:, :column] = True
    return mask


def test_edge_map_is_one_on_a_straight_edge_and_decays() -> None:
    edges = edge_map(half_plane())
    assert edges.dtype == np.float32 and edges.shape == (40, 60)
    row = edges[20]
    # Boundary pixels 29 (inside) and 30 (outside) are exactly 1.
    assert row[29] == pytest.approx(1.0, abs=1e-6) and row[30] == pytest.approx(1.0, abs=1e-6)
    outside = row[30:36]
    inside = row[24:30][::-1]
    np.testing.assert_allclose(outside, inside, atol=1e-6)  # symmetric about the outline
    assert np.all(np.diff(outside[:4]) < 0)  # decays with distance ...
    np.testing.assert_allclose(outside[:3], [1.0, 0.5, 0.1], atol=1e-6)  # (6+4, 4+1, 1) / 10
    assert np.all(row[:27] == 0.0) and np.all(row[33:] == 0.0)  # ... to exactly 0 beyond 2 px
    assert edges.min() >= 0.0 and edges.max() <= 1.0


@pytest.mark.parametrize(("ksize", "sigma"), [(5, 0.0), (3, 0.0), (7, 2.0), (9, 1.5), (1, 0.0)])
def test_edge_map_matches_reference(ksize: int, sigma: float) -> None:
    rng = np.random.default_rng(ksize)
    mask = np.zeros((50, 70), np.uint8)
    for _ in range(4):
        centre = (int(rng.integers(0, 70)), int(rng.integers(0, 50)))
        cv2.circle(mask, centre, int(rng.integers(3, 15)), 1, -1)
    mask[5:20, 40:44] = 1  # a thin part: its two outlines overlap and clip at 1
    mask = mask.astype(bool)
    edges = edge_map(mask, ksize, sigma)
    np.testing.assert_allclose(edges, reference_edge_map(mask, ksize, sigma), atol=1e-5)
    straight = edge_map(half_plane(), ksize, sigma)
    assert straight[20, 29] == pytest.approx(1.0, abs=1e-5)


def _edge_map_whole_image(mask: np.ndarray, ksize: int, sigma: float) -> np.ndarray:
    """edge_map's three steps with OpenCV on the whole (H, W) image, no box."""
    boundary = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_GRADIENT, _CROSS_3).astype(np.float32)
    blurred = cv2.GaussianBlur(boundary, (ksize, ksize), sigma, borderType=cv2.BORDER_REPLICATE)
    return np.clip(blurred / edge_normaliser(ksize, sigma), 0.0, 1.0)


_CROSS_3 = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


@pytest.mark.parametrize(("ksize", "sigma"), [(5, 0.0), (3, 0.0), (7, 0.0), (7, 2.0)])
def test_edge_map_on_the_box_equals_whole_image(ksize: int, sigma: float) -> None:
    rng = np.random.default_rng(ksize + int(10 * sigma))
    masks = np.zeros((8, 60, 90), np.uint8)
    for v in range(6):  # discs anywhere, also cut by the image border
        for _ in range(int(rng.integers(1, 4))):
            centre = (int(rng.integers(-5, 95)), int(rng.integers(-5, 65)))
            cv2.circle(masks[v], centre, int(rng.integers(1, 25)), 1, -1)
    masks[7] = 1  # view 6 empty, view 7 full: no outline
    masks = masks.astype(bool)
    edges = edge_map(masks, ksize, sigma)
    for v in range(8):
        whole = _edge_map_whole_image(masks[v], ksize, sigma)
        if sigma == 0.0:  # dyadic weights: bit for bit
            np.testing.assert_array_equal(edges[v], whole)
        else:
            np.testing.assert_allclose(edges[v], whole, rtol=0, atol=1e-6)
    assert not edges[6].any() and not edges[7].any()


def test_edge_map_orientation_and_far_field() -> None:
    yy, xx = np.mgrid[:80, :80]
    for degrees, expected in [(20.0, 1.0), (45.0, 0.94)]:
        t = np.deg2rad(degrees)
        mask = (xx - 40) * np.cos(t) + (yy - 40) * np.sin(t) < 0
        edges = edge_map(mask)
        assert edges[20:60, 20:60].max() == pytest.approx(expected, abs=0.01)
        distance = np.abs((xx - 40) * np.cos(t) + (yy - 40) * np.sin(t))
        assert np.all(edges[distance > 5] == 0.0)


def test_edge_map_without_outline_is_zero() -> None:
    for mask in (np.zeros((30, 40), bool), np.ones((30, 40), bool)):
        edges = edge_map(mask)
        assert edges.dtype == np.float32 and np.all(np.isfinite(edges)) and not edges.any()
    assert edge_map(np.zeros((0, 30, 40), bool)).shape == (0, 30, 40)


def test_edge_map_of_views_equals_each_view_and_raw_value() -> None:
    rng = np.random.default_rng(5)
    masks = np.zeros((6, 30, 40), bool)
    for v in range(6):
        top, left = rng.integers(2, 15, size=2)
        masks[v, top : top + 12, left : left + 20] = True
    stacked = edge_map(masks)
    assert stacked.shape == (6, 30, 40)
    for v in range(6):
        np.testing.assert_array_equal(stacked[v], edge_map(masks[v]))
    raw = edge_map(half_plane(), normalise=False)
    assert raw[20, 29] == pytest.approx(edge_normaliser(5), abs=1e-6)
    # OpenCV's 5-tap kernel is [1, 4, 6, 4, 1] / 16: a boundary pixel gets (6 + 4) / 16.
    assert edge_normaliser(5) == pytest.approx(10 / 16)
    assert edge_normaliser(3) == pytest.approx(3 / 4)
    with pytest.raises(ValueError, match="ksize"):
        edge_map(masks, ksize=4)


def test_region_map() -> None:
    mask = half_plane()
    regions = region_map(mask)
    assert regions.dtype == np.float32
    np.testing.assert_array_equal(regions, mask.astype(np.float32))
    soft = region_map(np.stack([mask, ~mask]), blur_ksize=5)
    assert soft.shape == (2, 40, 60) and soft.min() >= 0.0 and soft.max() <= 1.0
    assert soft[0, 20, 29] == pytest.approx(11 / 16) and soft[0, 20, 30] == pytest.approx(5 / 16)
    np.testing.assert_allclose(soft[0] + soft[1], 1.0, atol=1e-6)
    assert soft[0, 20, 10] == 1.0 and soft[0, 20, 50] == 0.0


def test_observe_frame() -> None:
    masks = np.stack([half_plane(), np.zeros((40, 60), bool)])
    obs = observe_frame(masks)
    assert isinstance(obs, Observation) and obs.n_views == 2 and obs.image_size == (60, 40)
    assert obs.masks.dtype == bool
    assert obs.edges.dtype == np.float32 and obs.regions.dtype == np.float32
    np.testing.assert_array_equal(obs.edges, edge_map(masks, ObserveParams().edge_ksize))  # the pipeline's 13
    np.testing.assert_array_equal(obs.regions, masks.astype(np.float32))
    with pytest.raises(ValueError, match=r"\(V, H, W\)"):
        observe_frame(half_plane())


def test_image_edges_inside_the_silhouette_join_the_gradient_map() -> None:
    """An edge of the image deep inside the silhouette (an arm in front of the torso) raises the map along it;
    one within INNER_ERODE pixels of the outline or outside the person changes nothing."""
    mask = np.zeros((H, W), bool)
    mask[40:200, 60:260] = True
    gray = np.full((H, W), 60, np.uint8)
    gray[:, 160:] = 200  # a step inside the person
    gray[:, :63] = 200  # one 3 px inside the outline, and beyond it outside
    gray[:, :20] = 60
    plain = observe_frame(mask[None])
    seen = observe_frame(mask[None], edges_in_image=[image_edges(gray)])
    assert seen.edges[0, 120, 158:162].max() > 0.4  # the step's line, 1 px wide (the outline's is 2)
    np.testing.assert_array_equal(seen.edges[:, :, :150], plain.edges[:, :, :150])  # near the outline, outside
    np.testing.assert_array_equal(seen.edges[:, :, 170:], plain.edges[:, :, 170:])
    assert (seen.edges >= plain.edges).all()
    np.testing.assert_array_equal(observe_frame(mask[None], edges_in_image=[None]).edges, plain.edges)
    with pytest.raises(ValueError, match="one entry per view"):
        observe_frame(mask[None], edges_in_image=[])
    # foreground dropped far from the body: the maps made again keep the image's edges
    other = mask.copy()
    other[10:30, 290:310] = True
    region = np.zeros((1, H, W), bool)
    region[0, 100:120, 100:120] = True
    kept = keep_near(observe_frame(other[None], edges_in_image=[image_edges(gray)]), region)
    np.testing.assert_array_equal(kept.masks[0], mask)
    np.testing.assert_array_equal(kept.edges, seen.edges)


@pytest.mark.parametrize("blur", [0, 3])
def test_remask_makes_the_maps_of_the_new_masks_in_place(blur) -> None:
    """Views given new foreground in place have the maps a new observation of those masks has, bit for bit."""
    rng = np.random.default_rng(5)
    masks = ndimage.binary_dilation(rng.random((3, H, W)) > 0.997, np.ones((1, 9, 9), bool))  # blobs
    gray = (rng.random((3, H, W)) * 255).astype(np.uint8)
    inner = [image_edges(g) for g in gray[:2]] + [None]  # the third view's image not decoded
    new = masks.copy()
    new[0, :, : W // 2] = False  # lose foreground
    new[2, 100:140, 150:200] = True  # gain some
    mixed = [list(m[:2]) + [m[2, :200, :300]] for m in (masks, new)]  # the third camera smaller
    for before, after in ((masks, new), mixed):
        obs = observe_frame(before, region_blur=blur, edges_in_image=inner)
        edges, regions = obs.padded_maps()
        assert remask(obs, {0: after[0], 2: after[2]}, region_blur=blur) is obs
        want = observe_frame(after, region_blur=blur, edges_in_image=inner)
        for got, expected in zip((obs.masks, *obs.padded_maps()), (want.masks, *want.padded_maps())):
            np.testing.assert_array_equal(got, expected)
        assert obs.padded_maps()[0] is edges and obs.padded_maps()[1] is regions  # the same arrays


def test_views_of_different_sizes_keep_their_own_maps() -> None:
    """Each view's maps are those of its own image, in the corner of arrays of the largest size."""
    wide = half_plane()  # (40, 60)
    small = np.ones((30, 45), bool)  # foreground up to its image's border: no outline there
    small[:, :10] = False
    obs = observe_frame([wide, small], region_blur=3)
    assert obs.masks.shape == (2, 40, 60) and obs.sizes.tolist() == [[60, 40], [45, 30]]
    assert obs.image_size == (60, 40)
    for v, own in enumerate((wide, small)):
        alone = observe_frame(own[None], region_blur=3)
        h, w = own.shape
        np.testing.assert_array_equal(obs.view_mask(v), own)
        np.testing.assert_array_equal(obs.edges[v, :h, :w], alone.edges[0])
        np.testing.assert_array_equal(obs.regions[v, :h, :w], alone.regions[0])
        for array in (obs.masks, obs.edges, obs.regions):  # nothing beyond the view's own image
            assert not array[v, h:].any() and not array[v, :, w:].any()
    same = observe_frame([wide, wide])  # a list of one size: as the stacked array
    assert same.sizes.tolist() == [[60, 40], [60, 40]]
    np.testing.assert_array_equal(same.edges, observe_frame(np.stack([wide, wide])).edges)


def test_observation_maps_lie_inside_zero_borders_without_a_copy() -> None:
    masks = np.stack([half_plane(), np.ones((40, 60), bool)])  # the second touches the image border
    built = observe_frame(masks, region_blur=3)
    given = Observation(masks=built.masks, edges=built.edges.copy(), regions=built.regions.copy())
    for obs in (built, given):
        for padded, interior in zip(obs.padded_maps(), (obs.edges, obs.regions)):
            assert padded.shape == (2, 42, 62) and padded.dtype == np.float32 and padded.flags.c_contiguous
            np.testing.assert_array_equal(padded[:, 1:-1, 1:-1], interior)
            interior_zeroed = padded.copy()
            interior_zeroed[:, 1:-1, 1:-1] = 0
            assert not interior_zeroed.any()  # the border is zero
    assert all(np.shares_memory(p, m) for p, m in zip(built.padded_maps(), (built.edges, built.regions)))
    assert given.padded_maps() is given.padded_maps()  # made once


def test_mask_iou() -> None:
    a = np.zeros((4, 5), bool)
    b = np.zeros((4, 5), bool)
    a[:2] = True    # 10 px
    b[1:3] = True   # 10 px, 5 shared
    assert mask_iou(a, b) == pytest.approx(5 / 15)
    assert mask_iou(a, a) == 1.0 and mask_iou(a, ~a) == 0.0
    assert mask_iou(np.zeros((3, 3), bool), np.zeros((3, 3), bool)) == 1.0
    with pytest.raises(ValueError, match="shape"):
        mask_iou(a, b.T)


# ---------------------------------------------------------------- streaming over a sequence


def write_scene_sequence(
    root: Path, n_frames: int, with_masks: bool, with_plates: bool
) -> np.ndarray:
    """Two views of the synthetic scene; returns the true masks (F, V, H, W)."""
    rig = default_rig(2, (W, H))
    truths = np.zeros((n_frames, 2, H, W), bool)
    with SequenceWriter(root, rig, "scene", fps=30.0) as out:
        plates = []
        for f in range(n_frames):
            images = []
            for v in range(2):
                image, plate, truth, _ = scene(10 * v + 3, gain=1.0 + 0.02 * f)
                images.append(image)
                truths[f, v] = truth
                if f == 0:
                    plates.append(plate)
            out.write_frame(f, np.stack(images), truths[f] if with_masks else None)
        if with_plates:
            out.write_background(np.stack(plates))
    return truths


def test_iter_observations_uses_masks_when_present(tmp_path: Path) -> None:
    truths = write_scene_sequence(tmp_path / "seq", 3, with_masks=True, with_plates=True)
    seq = open_sequence(tmp_path / "seq")
    assert mask_source(seq, "C1") == "masks"
    items = list(iter_observations(seq, ObserveParams(), start=1))
    assert [f for f, _ in items] == [1, 2]
    for f, obs in items:
        np.testing.assert_array_equal(obs.masks, truths[f])
        np.testing.assert_array_equal(obs.edges, edge_map(truths[f], ObserveParams().edge_ksize))
    for (f, obs), (_, inner) in zip(items, iter_observations(seq, ObserveParams(inner_edges=True), start=1)):
        grays = [cv2.cvtColor(cv2.imread(str(seq.cameras[c].images[f])), cv2.COLOR_BGR2GRAY) for c in seq.camera_names]
        np.testing.assert_array_equal(inner.edges, observe_frame(truths[f], edges_in_image=map(image_edges, grays))
                                      .edges)
        assert (inner.edges >= obs.edges).all()


def test_iter_observations_subtracts_plates_else_runs_mog(tmp_path: Path) -> None:
    truths = write_scene_sequence(tmp_path / "seq", 3, with_masks=False, with_plates=True)
    seq = open_sequence(tmp_path / "seq")
    assert mask_source(seq, "C2") == "background"
    items = list(iter_observations(seq, cameras=["C2", "C1"]))
    assert len(items) == 3
    for f, obs in items:
        assert obs.masks.shape == (2, H, W)
        assert mask_iou(obs.masks[0], truths[f, 1]) >= 0.95
        assert mask_iou(obs.masks[1], truths[f, 0]) >= 0.95
    for cam in ("C1", "C2"):
        (tmp_path / "seq" / "background" / f"{cam}.png").unlink()
    seq = open_sequence(tmp_path / "seq")
    assert mask_source(seq, "C1") == "mog"
    items = list(iter_observations(seq, stop=2))
    assert [f for f, _ in items] == [0, 1] and items[0][1].edges.shape == (2, H, W)


def test_prefetch_keeps_order_and_raises_producer_errors():
    from markerless.observe import prefetch

    assert list(prefetch(iter(range(50)), depth=3)) == list(range(50))

    def broken():
        yield 1
        raise ValueError("bad frame")

    got = []
    with pytest.raises(ValueError, match="bad frame"):
        for item in prefetch(broken()):
            got.append(item)
    assert got == [1]

    closed = []

    def endless():
        try:
            i = 0
            while True:
                yield i
                i += 1
        finally:
            closed.append(True)

    stream = prefetch(endless())
    assert next(stream) == 0
    stream.close()  # the consumer stops early: the producer stops and closes its source
    assert closed == [True]
