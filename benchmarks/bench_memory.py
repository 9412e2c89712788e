"""Resident memory of a long tracking run from video files.

    python benchmarks/bench_memory.py [--frames 1500]

Renders 60 frames of the built-in walk (4 cameras, 640×480), writes one mp4 video per
camera that repeats them (forwards, then backwards, so the motion stays continuous) up to
``--frames``, drops the masks so that the tracker does background subtraction on decoded
video, tracks the whole thing with the default hierarchical filter, and prints the
resident set size (RSS) after 100 frames, half-way and at the end, the growth per frame over
the second half (the first frames include the allocator's warm-up) and its extrapolation to a
10-minute, 60 fps recording (36,000 frames).
"""

from __future__ import annotations

import argparse
import resource
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from _common import machine
from markerless.cameras import default_rig
from markerless.io.sequence import open_sequence
from markerless.mocap import motion_joints
from markerless.synth.gait import gait_motion
from markerless.synth.sequence import SynthSettings, synthesize
from markerless.track import TrackConfig, track_sequence


def rss_mb() -> float:
    """Resident set size of this process, MB (Linux /proc)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * 4096 / 2**20


def make_video_sequence(root: Path, frames: int) -> Path:
    """A sequence folder with one looping mp4 per camera and background plates, no masks."""
    clip = root / "clip"
    joints = motion_joints(gait_motion(n_frames=60, fps=60.0))
    synthesize(joints, 60.0, clip, default_rig(4), SynthSettings(masks="none", seed=0), name="long",
               rng=np.random.default_rng(0))
    seq = open_sequence(clip)
    loop = list(range(60)) + list(range(58, 0, -1))
    video_dir = clip / "video"
    video_dir.mkdir()
    for cam in seq.camera_names:
        images = [seq.read_frame(cam, f) for f in range(60)]
        writer = cv2.VideoWriter(str(video_dir / f"{cam}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 60.0, (640, 480))
        for i in range(frames):
            writer.write(images[loop[i % len(loop)]])
        writer.release()
    shutil.rmtree(clip / "images")
    (clip / "groundtruth.csv").unlink()
    toml = (clip / "sequence.toml").read_text()
    (clip / "sequence.toml").write_text("\n".join(l for l in toml.splitlines() if not l.startswith("frames")) + "\n")
    return clip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1500)
    args = parser.parse_args()
    if args.frames <= 200:
        parser.error("--frames must be more than 200 (RSS is read after frame 100, half-way and at the end)")
    with tempfile.TemporaryDirectory() as tmp:
        seq = make_video_sequence(Path(tmp), args.frames)
        marks: dict[int, float] = {}
        mid, last = args.frames // 2, args.frames - 1

        def progress(f, n, fps, ll):
            if f in (100, mid, last):
                marks[f] = rss_mb()

        t0 = time.perf_counter()
        track_sequence(seq, Path(tmp) / "out", TrackConfig(), progress=progress)
        seconds = time.perf_counter() - t0
    early, late = marks[100], marks[last]
    # Growth over the second half only: the first frames include the allocator's warm-up.
    growth = max(late - marks[mid], 0.0) / (last - mid)  # MB per frame; none if RSS fell
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux -> MB
    print(machine())
    print(f"{args.frames} frames from 4 mp4 videos with background subtraction, {args.frames / seconds:.1f} frames/s")
    print(f"RSS after 100 frames {early:.0f} MB, after {mid} {marks[mid]:.0f} MB, at the end {late:.0f} MB, peak "
          f"{peak:.0f} MB; growth over the second half {growth * 1024:.1f} kB per frame, extrapolated to 36,000 "
          f"frames: {late + growth * (36_000 - args.frames):.0f} MB")


if __name__ == "__main__":
    main()
