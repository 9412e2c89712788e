"""Plates learnt from the video (observe.background), and the foreground kept near the body (keep_near)."""

from __future__ import annotations

import numpy as np
import pytest

from markerless.body import load_preset
from markerless.cameras import default_rig
from markerless.observe import (
    BackgroundParams,
    keep_near,
    keep_touching,
    learn_plate,
    observe_frame,
    sample_frames,
    temporal_median,
)
from markerless.outline import model_regions, region_radii, render_silhouettes

H, W = 60, 80


def test_sample_frames_spread_over_the_recording() -> None:
    assert sample_frames(100, 5).tolist() == [0, 25, 50, 74, 99]
    assert sample_frames(3, 25).tolist() == [0, 1, 2]  # a short recording: every frame
    assert sample_frames(1, 25).tolist() == [0]
    with pytest.raises(ValueError):
        sample_frames(0, 5)


def _reference_median(images: np.ndarray, exclude: np.ndarray) -> np.ndarray:
    """One pixel and channel at a time: the median of the counted samples (rounded up at .5)."""
    K, h, w, C = images.shape
    out = np.zeros((h, w, C), np.uint8)
    for y in range(h):
        for x in range(w):
            keep = ~exclude[:, y, x]
            for c in range(C):
                values = images[keep, y, x, c] if keep.any() else images[:, y, x, c]
                out[y, x, c] = int(np.floor(np.median(values.astype(float)) + 0.5))
    return out


@pytest.mark.parametrize("K", [1, 4, 7])
def test_temporal_median_equals_the_reference(K: int) -> None:
    rng = np.random.default_rng(K)
    images = rng.integers(0, 256, (K, 9, 11, 3), dtype=np.uint8)
    plate, counts = temporal_median(images, rows=4)
    np.testing.assert_array_equal(plate, _reference_median(images, np.zeros((K, 9, 11), bool)))
    assert (counts == K).all()
    if K % 2:
        np.testing.assert_array_equal(plate, np.median(images, axis=0).astype(np.uint8))
    exclude = rng.random((K, 9, 11)) < 0.4
    exclude[:, 0, 0] = True  # a pixel left out of every sample: the median of all of them
    plate, counts = temporal_median(images, exclude, rows=4)
    np.testing.assert_array_equal(plate, _reference_median(images, exclude))
    np.testing.assert_array_equal(counts, (~exclude).sum(axis=0))


def _room(rng: np.random.Generator) -> np.ndarray:
    """A textured empty scene, (H, W, 3) uint8."""
    yy, xx = np.mgrid[0:H, 0:W]
    base = 90 + 60 * np.sin(xx / 7.0)[..., None] * np.array([1.0, 0.6, 0.3]) + 20 * np.cos(yy / 5.0)[..., None]
    return np.clip(base + rng.normal(0, 2, (H, W, 3)), 0, 255).astype(np.uint8)


def _frames(room: np.ndarray, boxes: list[tuple[int, int]], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Frames of ``room`` with a dark 'person' box at each (x, y) of ``boxes``: images (K, H, W, 3), masks (K, H, W)."""
    images, masks = [], []
    for x, y in boxes:
        mask = np.zeros((H, W), bool)
        mask[y:y + 20, x:x + 10] = True
        image = room.astype(float) + rng.normal(0, 2, room.shape)
        image[mask] = (30, 160, 40)
        images.append(np.clip(image, 0, 255).astype(np.uint8))
        masks.append(mask)
    return np.stack(images), np.stack(masks)


def _off(plate: np.ndarray, room: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of the plate more than 25 grey levels from the empty room."""
    return np.abs(plate.astype(int) - room.astype(int)).max(axis=-1) > 25


def test_a_moving_person_leaves_the_median_and_a_standing_one_needs_excluding() -> None:
    rng = np.random.default_rng(0)
    room = _room(rng)
    walking = [(5 + 6 * k, 20) for k in range(11)]  # covers each pixel in at most 2 of 11 frames
    images, masks = _frames(room, walking, rng)
    learnt = learn_plate(images, np.arange(11))
    assert learnt.reliable and not _off(learnt.plate, room).any()
    assert np.median(learnt.changed) == pytest.approx(masks.mean(axis=(1, 2)).mean(), abs=0.02)
    standing = [(30, 20)] * 7 + [(5, 20), (55, 20), (65, 20), (15, 20)]  # still in 7 of 11 frames, then away
    images, masks = _frames(room, standing, rng)
    plain = learn_plate(images, np.arange(11))
    assert _off(plain.plate, room)[masks[0]].mean() > 0.9  # the median keeps the person where they stood
    grown = np.stack([np.pad(m, 2)[:-4, 2:-2] | m for m in masks])  # each frame's person, a little larger
    refined = learn_plate(images, np.arange(11), exclude=grown)
    assert not _off(refined.plate, room).any()


def test_a_pixel_the_person_covers_in_every_frame_is_inpainted() -> None:
    rng = np.random.default_rng(1)
    room = np.full((H, W, 3), 120, np.uint8)  # a plain wall: inpainting restores it
    images, masks = _frames(room, [(30 + k % 2, 20) for k in range(9)], rng)
    learnt = learn_plate(images, np.arange(9), exclude=masks)
    assert not _off(learnt.plate, room).any()


def test_a_scene_that_is_not_static_or_too_short_is_not_trusted() -> None:
    rng = np.random.default_rng(2)
    room = _room(rng)
    images, _ = _frames(room, [(5 + 6 * k, 20) for k in range(9)], rng)
    assert learn_plate(images, np.arange(9)).reliable
    blocks = np.kron(rng.integers(0, 256, (H // 4, 2 * W // 4, 3)), np.ones((4, 4, 1))).astype(np.uint8)
    panning = np.stack([blocks[:, 5 * k:5 * k + W] for k in range(9)])  # the camera turns 5 px a frame
    assert not learn_plate(panning, np.arange(9)).reliable
    assert not learn_plate(images[:4], np.arange(4)).reliable  # fewer than min_samples frames
    assert learn_plate(images[:4], np.arange(4), BackgroundParams(min_samples=3)).reliable
    with pytest.raises(ValueError):
        BackgroundParams(n_samples=0)


def test_keep_touching_keeps_whole_components_near_the_region() -> None:
    mask = np.zeros((H, W), bool)
    mask[10:30, 10:20] = True  # the person
    mask[40:50, 60:75] = True  # someone else
    region = np.zeros((H, W), bool)
    region[28:32, 5:15] = True  # touches the person's lower edge only
    np.testing.assert_array_equal(keep_touching(mask, region), mask & (np.arange(W) < 30))
    assert keep_touching(mask, np.zeros((H, W), bool)) is mask  # nothing near: nothing to go by
    assert keep_touching(mask, np.ones((H, W), bool)) is mask  # every component near: unchanged
    empty = np.zeros((H, W), bool)
    assert keep_touching(empty, region) is empty


def test_keep_touching_a_grown_region_is_keep_touching_its_dilation() -> None:
    """The radius grows the region only around components that miss it, with the same result."""
    import cv2

    from markerless.observe import grow

    rng = np.random.default_rng(1)
    for _ in range(300):
        h, w = rng.integers(20, 120, 2)
        specks = rng.random((h, w)) < rng.uniform(0.001, 0.05)
        mask = cv2.dilate(specks.view(np.uint8), np.ones((int(rng.integers(1, 4)),) * 2, np.uint8)) > 0
        region = np.zeros((h, w), bool)
        y, x = rng.integers(0, h), rng.integers(0, w)
        region[y:y + rng.integers(1, 30), x:x + rng.integers(1, 30)] = True
        radius = int(rng.integers(0, 25))
        grown, near = keep_touching(mask, grow(region, radius)), keep_touching(mask, region, radius)
        np.testing.assert_array_equal(near, grown)
        assert (near is mask) == (grown is mask)
    dot = np.zeros((H, W), bool)
    dot[30, 40] = True  # one pixel grows into the disc itself
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7)) > 0
    np.testing.assert_array_equal(grow(dot, 3)[27:34, 37:44], disc)
    assert grow(dot, 3).sum() == disc.sum() and grow(dot, 0) is dot


def test_keep_near_drops_a_second_person_and_remakes_the_maps() -> None:
    model, rig = load_preset("default"), default_rig(2)
    state = model.rest_state()
    state[model.dof_index("root_tz")] = 950.0
    person = render_silhouettes(model, state, rig)
    other = person.copy()
    other[0, 20:120, 20:60] = True  # a second person far from the body in view 0
    regions = model_regions(model, state, rig, 0.1)
    assert (regions >= person).all() and regions.sum() > person.sum()
    kept = keep_near(observe_frame(other), regions)
    np.testing.assert_array_equal(kept.masks, person)
    np.testing.assert_array_equal(kept.edges, observe_frame(person).edges)
    radii = region_radii(person, 0.1)
    np.testing.assert_array_equal(keep_near(observe_frame(other), person, radii=radii).masks, person)
    same = observe_frame(person)
    assert keep_near(same, regions) is same and keep_near(same, person, radii=radii) is same
    before = observe_frame(other)
    inside = keep_near(before, person, radii=radii, in_place=True)  # the stream's own, changed where it loses
    assert inside is before
    for got, expected in zip((inside.masks, *inside.padded_maps()), (kept.masks, *kept.padded_maps())):
        np.testing.assert_array_equal(got, expected)


def test_a_camera_whose_plate_cannot_be_learnt_falls_back_on_mog_with_a_warning(tmp_path) -> None:
    from markerless.io.sequence import SequenceWarning, SequenceWriter, open_sequence
    from markerless.scene import learn_plates
    from markerless.track import TrackConfig

    rig = default_rig(1, (W, H))
    rng = np.random.default_rng(3)
    with SequenceWriter(tmp_path / "seq", rig, "short") as out:
        images, _ = _frames(_room(rng), [(10, 20), (40, 20), (60, 20)], rng)
        for f, image in enumerate(images):
            out.write_frame(f, image[None])
    seq = open_sequence(tmp_path / "seq")
    model = load_preset("default")
    with pytest.warns(SequenceWarning, match="only 3 frames"):
        plates = learn_plates(seq, ["C1"], TrackConfig(), model, model.rest_state(), np.ones(model.D), tmp_path / "o")
    assert plates == {} and 'source = "mog"' in (tmp_path / "o" / "learnt_plates" / "plates.toml").read_text()
