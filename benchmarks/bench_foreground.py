"""Background subtraction against exact masks on synthetic sequences (mask IoU), and its speed.

    python benchmarks/bench_foreground.py [--frames 30] [--seeds 0 1 2]
    python benchmarks/bench_foreground.py --timing [--calls 40] [--record]

Renders the built-in walk with exact masks and the default image noise, brightness
drift and shadows, then compares the masks of background subtraction against the plates
(``observe.PlateForeground``, frames in order, as tracking runs it) with the exact masks,
per frame and camera.

``--timing`` instead times one 640×480 view, step by step, for both backends (numba
kernels and the numpy reference), the calls of the two interleaved so that they see the
same machine load, then ``PlateForeground`` over 120 frames in order for several
search-window margins (``ForegroundParams.window_margin``), then the whole image side of
tracking from video (decoding four looping mp4s, background subtraction, edge and region
maps: ``observe.iter_observations`` over the sequence of ``bench_memory.py``); ``--record``
appends the table to docs/performance.md.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from _common import append_rows, machine
from markerless import foreground_kernels as fk
from markerless import observe as ob
from markerless.cameras import default_rig
from markerless.io.sequence import open_sequence
from markerless.mocap import motion_joints
from markerless.observe import ForegroundParams, foreground_mask, mask_iou
from markerless.synth.gait import gait_motion
from markerless.synth.sequence import SynthSettings, synthesize


def _numpy_steps(image, plate, p: ForegroundParams) -> dict:
    """The numpy reference path of foreground_mask, one step at a time: {step: callable}."""
    state: dict = {}
    grid = (slice(None, None, ob.GAIN_STRIDE),) * 2

    def denoise():
        state["img"] = ob._median_u8(image, p.denoise_ksize).astype(np.float32)
        state["plate"] = ob._median_u8(plate, p.denoise_ksize).astype(np.float32)

    def gain():
        img_s, plate_s = state["img"][grid], state["plate"][grid]
        g = ob.estimate_gain(img_s, plate_s)
        fg, sh = ob._classify(img_s, plate_s * g.astype(np.float32), p)
        state["gain"] = ob.estimate_gain(img_s, plate_s, valid=~(fg | sh)).astype(np.float32)

    def test():
        state["raw"] = ob._classify(state["img"], state["plate"] * state["gain"], p)[0]

    def cleanup_whole_image():  # clean_mask as it was: components and holes on the whole image
        m = state["raw"].astype(np.uint8)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, ob._ellipse(p.cleanup.open_size))
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, ob._ellipse(p.cleanup.close_size))
        kept = ob.keep_largest_components(m > 0, p.cleanup.max_components, p.cleanup.min_component_ratio)
        ob.fill_holes(kept, p.cleanup.max_hole_ratio)

    def total():  # foreground_mask as it was before the numba path
        for step in (denoise, gain, test, cleanup_whole_image):
            step()

    return {"median filter ×2": denoise, "gain (two medians, subsample test)": gain,
            "per-pixel test": test, "cleanup": cleanup_whole_image, "total": total}


def _numba_steps(image, plate, p: ForegroundParams) -> dict:
    """The numba path of foreground_mask, one step at a time: {step: callable}."""
    state: dict = {}
    f32 = np.float32

    def denoise():
        state["img"], state["plate"] = ob._median_u8(image, p.denoise_ksize), ob._median_u8(plate, p.denoise_ksize)

    def gain():
        state["gain"] = fk.subsample_gain(state["img"], state["plate"], ob.GAIN_STRIDE, p.color_threshold)

    def test():
        state["raw"] = fk.foreground_u8(state["img"], state["plate"], state["gain"], f32(p.color_threshold),
                                        f32(p.chroma_floor), f32(p.chroma_ratio), f32(p.shadow_min),
                                        f32(p.highlight_max))

    return {"median filter ×2": denoise, "gain (two medians, subsample test)": gain, "per-pixel test": test,
            "cleanup": lambda: ob.clean_mask(state["raw"], p.cleanup),
            "total": lambda: foreground_mask(image, plate, p, backend="numba")}


def image_side_rate(frames: int = 120, repeats: int = 3) -> list[float]:
    """Frames per second of ``iter_observations`` over 4 looping mp4 videos with plates (no filter)."""
    from bench_memory import make_video_sequence

    rates = []
    with tempfile.TemporaryDirectory() as tmp:
        seq = open_sequence(make_video_sequence(Path(tmp), frames))
        for _ in range(repeats):
            t0 = time.perf_counter()
            n = sum(1 for _ in ob.iter_observations(seq, ob.ObserveParams()))
            rates.append(n / (time.perf_counter() - t0))
    return rates


def window_timing(frames: int = 120, margins: tuple[int, ...] = (0, 16, 32, 64)) -> list[str]:
    """ms per view of ``PlateForeground`` over the walk's frames in order, for each search-window margin.

    Also counts the pixels whose mask differs from the whole-image search (margin 0).
    """
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "walk"
        synthesize(motion_joints(gait_motion(n_frames=frames, fps=60.0)), 60.0, path, default_rig(4),
                   SynthSettings(masks="none", seed=0), name="walk", rng=np.random.default_rng(0))
        seq = open_sequence(path)
        images = [[seq.read_frame(cam, f) for f in range(frames)] for cam in seq.camera_names]
        plates = [seq.read_background(cam) for cam in seq.camera_names]
    lines, reference = [], None
    for margin in margins:
        masks, elapsed = [], 0.0
        for plate, views in zip(plates, images):
            subtractor = ob.PlateForeground(plate, ForegroundParams(window_margin=margin))
            subtractor.apply(views[0])  # compiles / warms up; the search starts again below
            subtractor = ob.PlateForeground(plate, ForegroundParams(window_margin=margin))
            t0 = time.perf_counter()
            masks += [subtractor.apply(image) for image in views]
            elapsed += time.perf_counter() - t0
        reference = masks if reference is None else reference
        differ = sum(int(np.count_nonzero(a != b)) for a, b in zip(masks, reference))
        lines.append(f"window margin {margin:3d} px: {1e3 * elapsed / len(masks):.2f} ms per view "
                     f"({len(masks)} views in order), {differ} pixels differ from the whole-image search")
    return lines


def _edge_maps_whole_stack(masks: np.ndarray, ksize: int) -> np.ndarray:
    """observe.edge_map as it was: the (V, H, W) stack transposed to (H, W, V), filtered whole."""
    channels = np.ascontiguousarray(np.moveaxis(masks.astype(np.uint8), 0, -1))
    boundary = cv2.morphologyEx(channels, cv2.MORPH_GRADIENT, ob._CROSS).astype(np.float32)
    blurred = cv2.GaussianBlur(boundary, (ksize, ksize), 0.0, borderType=cv2.BORDER_REPLICATE)
    edges = np.clip(np.moveaxis(blurred, -1, 0) / ob.edge_normaliser(ksize, 0.0), 0.0, 1.0)
    return np.ascontiguousarray(edges, dtype=np.float32)


def timing(calls: int, record: bool) -> None:
    """Median and interquartile range of each step over ``calls`` calls, 640×480 views."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "walk"
        joints = motion_joints(gait_motion(n_frames=5, fps=60.0))
        synthesize(joints, 60.0, path, default_rig(4), SynthSettings(masks="none", seed=0), name="walk",
                   rng=np.random.default_rng(0))
        seq = open_sequence(path)
        pairs = [(seq.read_frame(cam, f), seq.read_background(cam)) for cam in seq.camera_names for f in range(5)]
    p = ForegroundParams()
    times: dict[tuple[str, str], list[float]] = {}
    for i in range(calls + 1):  # call 0 compiles / warms up and is not counted
        image, plate = pairs[i % len(pairs)]
        for backend, steps in (("numpy", _numpy_steps(image, plate, p)), ("numba", _numba_steps(image, plate, p))):
            for step, fn in steps.items():
                t0 = time.perf_counter()
                fn()
                if i > 0:
                    times.setdefault((step, backend), []).append(1e3 * (time.perf_counter() - t0))
    frames = [np.stack([foreground_mask(*pairs[5 * c + f], p) for c in range(4)]) for f in range(5)]
    k = ob.ObserveParams().edge_ksize  # the tracker's gradient map
    maps = {"numpy": lambda m: (_edge_maps_whole_stack(m, k), ob.region_map(m)),
            "numba": lambda m: (ob.edge_map(m, k), ob.region_map(m))}
    for i in range(calls + 1):
        for backend, fn in maps.items():
            t0 = time.perf_counter()
            fn(frames[i % 5])
            if i > 0:
                times.setdefault(("edge and region maps, 4 views", backend), []).append(
                    1e3 * (time.perf_counter() - t0))
    rows = []
    for step in [*_numba_steps(*pairs[0], p), "edge and region maps, 4 views"]:
        row = [step]
        for backend in ("numpy", "numba"):
            t = np.array(times[(step, backend)])
            row.append(f"{np.median(t):.2f} ({np.percentile(t, 25):.2f}–{np.percentile(t, 75):.2f})")
        rows.append(row)
    header = ["step (one 640×480 view)", "numpy reference, ms", "numba, ms"]
    print(machine())
    print(f"median (interquartile range) over {calls} calls")
    for r in [header] + rows:
        print(" | ".join(f"{c:38s}" if j == 0 else f"{c:22s}" for j, c in enumerate(r)))
    for line in window_timing():
        print(line)
    rates = image_side_rate()
    side = (f"Image side from video (4 mp4s, 640×480: decode, subtraction, edge and region maps; no filter): "
            f"{', '.join(f'{r:.1f}' for r in rates)} frames/s.")
    print(side)
    if record:
        append_rows("Background subtraction, one view", header, rows,
                    note=f"Command: `python benchmarks/bench_foreground.py --timing --calls {calls} --record`. "
                         "Median (interquartile range) over the calls. The numpy column is foreground_mask as "
                         "it was (numpy reference, cleanup on the whole image), the numba column as it is "
                         "(kernels, cleanup on the bounding box); the last row, the maps of one frame's four "
                         "masks as they were (whole stack) and as they are (each mask's box). " + side)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--timing", action="store_true", help="time one view, step by step, both backends")
    parser.add_argument("--calls", type=int, default=40)
    parser.add_argument("--record", action="store_true", help="append the timing table to docs/performance.md")
    args = parser.parse_args()
    if args.timing:
        timing(args.calls, args.record)
        return
    ious = []
    for seed in args.seeds:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "walk"
            joints = motion_joints(gait_motion(n_frames=args.frames, fps=60.0))
            synthesize(joints, 60.0, path, default_rig(4), SynthSettings(masks="exact", seed=seed), name="walk",
                       rng=np.random.default_rng(seed))
            seq = open_sequence(path)
            subtractors = {cam: ob.PlateForeground(seq.read_background(cam)) for cam in seq.camera_names}
            for (f, images), (_, masks) in zip(seq.iter_frames(), seq.iter_masks()):  # in order, as tracking
                for cam, image, mask in zip(seq.camera_names, images, masks):
                    ious.append(mask_iou(subtractors[cam].apply(image), mask))
    ious = np.array(ious)
    print(machine())
    print(f"{len(ious)} masks ({args.frames} frames × 4 cameras × seeds {args.seeds}): "
          f"IoU mean {ious.mean():.3f}, median {np.median(ious):.3f}, 5th percentile {np.percentile(ious, 5):.3f}, "
          f"min {ious.min():.3f}")


if __name__ == "__main__":
    main()
