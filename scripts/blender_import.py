"""Import a BVH written by ``markerless export`` into Blender, with the scene's frames set from the file.

Blender's BVH importer (``bpy.ops.import_anim.bvh``) with *Update Scene
Duration* only ever moves the scene's end frame later ("only extend the scene,
never shorten it", ``io_anim_bvh/import_bvh.py``), so a 60-frame file in a new
scene still plays frames 1-250, and it puts the end one frame past the last.
This script imports the file with the axes and scale that the export used
(docs/export.md, "Importing into Blender"), then sets the scene to exactly the
file's frames and rate::

    blender --python scripts/blender_import.py -- motion.bvh
    blender --background --python scripts/blender_import.py -- motion.bvh --save motion.blend
    blender --python scripts/blender_import.py -- motion.bvh --units cm --up y --start 1

Everything after ``--`` is the script's: the BVH file, then

``--units mm|cm|m``
    the file's length unit (``markerless export --units``); default: read off
    the skeleton's height in its rest pose, which for a person is 1.2-2.2 m in
    only one of the three;
``--up y|z``
    the file's up axis (``--y-up`` or not); default: the axis along which the
    rest pose (every channel 0: upright, arms hanging) is tallest;
``--start N``
    the Blender frame of the file's first frame (default 1);
``--save FILE.blend``
    save the scene afterwards (for ``--background`` runs).

The scene ends at ``start + Frames - 1`` and its rate is ``1 / Frame Time``
(``render.fps`` the nearest integer, ``render.fps_base`` the exact ratio).
The script needs nothing beyond Blender's own Python: the BVH header is read
with the standard library (:func:`read_header`), and only :func:`main` touches
``bpy``.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

SCALE_TO_M = {"mm": 0.001, "cm": 0.01, "m": 1.0}
"""Blender's ``global_scale`` for each BVH length unit (Blender works in metres)."""

AXES = {"y": ("-Z", "Y"), "z": ("Y", "Z")}
"""The importer's (axis_forward, axis_up) for a y-up and a z-up file (docs/export.md)."""

HEIGHT_M = (1.2, 2.2)
"""The rest-pose heights, in metres, that :func:`guess_units` takes for a person."""


@dataclass(frozen=True)
class BvhHeader:
    """What the importer needs from a BVH file.

    Attributes
    ----------
    frames:
        ``Frames:`` of the MOTION section.
    frame_time:
        ``Frame Time:``, seconds.
    extent:
        (3,) size of the rest pose along the file's x, y and z (file units):
        the spread of every joint and End Site with all channels at 0.
    """

    frames: int
    frame_time: float
    extent: tuple[float, float, float]

    @property
    def up(self) -> str:
        """``"y"`` or ``"z"``: the axis along which the rest pose is tallest."""
        return "y" if self.extent[1] >= self.extent[2] else "z"

    @property
    def height(self) -> float:
        """The rest pose's extent along :attr:`up`, file units."""
        return self.extent[1] if self.up == "y" else self.extent[2]


def _number(token: str, what: str, line: int) -> float:
    try:
        value = float(token)
    except ValueError:
        raise ValueError(f"line {line}: {what}: {token!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"line {line}: {what}: {token!r} is not finite")
    return value


def parse_header(text: str) -> BvhHeader:
    """Read the HIERARCHY offsets and the MOTION header of a BVH file's text.

    Raises
    ------
    ValueError
        No HIERARCHY or MOTION section, an OFFSET without three numbers,
        unbalanced braces, or a missing or bad ``Frames:`` / ``Frame Time:``;
        the message names the line.
    """
    lines = text.splitlines()
    if not lines or lines[0].strip().upper() != "HIERARCHY":
        raise ValueError("line 1: a BVH file starts with HIERARCHY")
    stack: list[tuple[float, float, float]] = []  # the open joints' positions
    opened = False  # the next OFFSET belongs to a joint (or End Site) just opened
    points: list[tuple[float, float, float]] = []
    motion = None
    for n, raw in enumerate(lines[1:], start=2):
        words = raw.split()
        if not words:
            continue
        key = words[0].upper()
        if key in ("ROOT", "JOINT", "END"):
            opened = True
        elif key == "{":
            if not opened:
                raise ValueError(f"line {n}: '{{' without a joint before it")
        elif key == "OFFSET":
            if not opened or len(words) != 4:
                raise ValueError(f"line {n}: OFFSET needs three numbers after a ROOT, JOINT or End Site")
            offset = tuple(_number(w, "OFFSET", n) for w in words[1:])
            parent = stack[-1] if stack else (0.0, 0.0, 0.0)
            stack.append(tuple(p + o for p, o in zip(parent, offset)))
            points.append(stack[-1])
            opened = False
        elif key == "}":
            if not stack:
                raise ValueError(f"line {n}: '}}' closes nothing")
            stack.pop()
        elif key == "MOTION":
            if stack:
                raise ValueError(f"line {n}: MOTION before every joint is closed")
            motion = n
            break
    if motion is None or not points:
        raise ValueError("no MOTION section after the HIERARCHY" if points else "no joint in the HIERARCHY")
    frames = frame_time = None
    for n in (motion + 1, motion + 2):
        words = lines[n - 1].split() if n <= len(lines) else []
        label = " ".join(words[:-1]).lower()
        if label == "frames:" and frames is None:
            value = _number(words[-1], "Frames", n)
            if value != int(value) or value < 0:
                raise ValueError(f"line {n}: Frames: {words[-1]!r} is not a frame count")
            frames = int(value)
        elif label == "frame time:" and frame_time is None:
            frame_time = _number(words[-1], "Frame Time", n)
            if frame_time <= 0:
                raise ValueError(f"line {n}: Frame Time must be positive, got {words[-1]!r}")
        else:
            raise ValueError(f"line {n}: expected 'Frames: N' and 'Frame Time: T' after MOTION")
    lo = [min(p[a] for p in points) for a in range(3)]
    hi = [max(p[a] for p in points) for a in range(3)]
    return BvhHeader(frames, frame_time, tuple(h - low for h, low in zip(hi, lo)))


def read_header(path: str | Path) -> BvhHeader:
    """:func:`parse_header` of a file; errors name the file."""
    path = Path(path)
    try:
        return parse_header(path.read_text(encoding="utf-8", errors="replace"))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def guess_units(height: float) -> str:
    """The unit in which a person's rest pose of ``height`` file units is 1.2-2.2 m tall.

    Raises
    ------
    ValueError
        When no unit, or more than one, gives such a height (pass ``--units``).
    """
    fits = [u for u, s in SCALE_TO_M.items() if HEIGHT_M[0] <= height * s <= HEIGHT_M[1]]
    if len(fits) != 1:
        raise ValueError(f"a rest pose {height:g} units tall is not {HEIGHT_M[0]}-{HEIGHT_M[1]} m in exactly one of "
                         f"{list(SCALE_TO_M)}; give the unit with --units")
    return fits[0]


def import_options(header: BvhHeader, units: str | None = None, up: str | None = None, start: int = 1) -> dict:
    """Keyword arguments of ``bpy.ops.import_anim.bvh`` for this file (the path is the caller's)."""
    units = units or guess_units(header.height)
    forward, up_axis = AXES[up or header.up]
    return dict(axis_forward=forward, axis_up=up_axis, global_scale=SCALE_TO_M[units], frame_start=start,
                use_fps_scale=False, update_scene_fps=False, update_scene_duration=False, rotate_mode="NATIVE")


def scene_settings(header: BvhHeader, start: int = 1) -> dict:
    """``scene`` and ``scene.render`` values: the file's frames from ``start``, at its frame rate.

    ``fps`` is an integer in Blender, so ``fps_base`` carries the rest:
    ``fps / fps_base == 1 / frame_time`` (as Blender's importer sets them).
    """
    fps = max(1, round(1.0 / header.frame_time))
    return dict(frame_start=start, frame_end=start + max(header.frames, 1) - 1, fps=fps,
                fps_base=fps * header.frame_time)


def parse_args(argv: list[str]) -> argparse.Namespace:
    """The script's arguments: those after ``--`` in Blender's command line (all of ``argv`` without one)."""
    if "--" in argv:
        argv = argv[argv.index("--") + 1:]
    parser = argparse.ArgumentParser(prog="blender --python scripts/blender_import.py --",
                                     description="Import a markerless BVH with the scene's frames set from the file.")
    parser.add_argument("bvh", type=Path, help="the BVH file (markerless export --bvh)")
    parser.add_argument("--units", choices=sorted(SCALE_TO_M), help="its length unit (default: from its height)")
    parser.add_argument("--up", choices=sorted(AXES), help="its up axis (default: from its rest pose)")
    parser.add_argument("--start", type=int, default=1, help="Blender frame of its first frame (default 1)")
    parser.add_argument("--save", type=Path, help="save the .blend file here afterwards")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    """Import the file and set the scene (inside Blender)."""
    import bpy  # Blender's own module: only here, so that the rest runs in any Python

    args = parse_args(sys.argv if argv is None else argv)
    try:
        header = read_header(args.bvh)
        options = import_options(header, args.units, args.up, args.start)
    except (OSError, ValueError) as exc:
        sys.exit(f"blender_import: {exc}")
    bpy.ops.import_anim.bvh(filepath=str(args.bvh.resolve()), **options)
    scene = bpy.context.scene
    settings = scene_settings(header, args.start)
    scene.frame_start, scene.frame_end = settings["frame_start"], settings["frame_end"]
    scene.render.fps, scene.render.fps_base = settings["fps"], settings["fps_base"]
    scene.frame_set(settings["frame_start"])
    print(f"blender_import: {args.bvh.name}: frames {settings['frame_start']}-{settings['frame_end']} at "
          f"{1.0 / header.frame_time:g} fps, {options['axis_up']} up, scale {options['global_scale']:g}")
    if args.save:
        bpy.ops.wm.save_as_mainfile(filepath=str(args.save.resolve()))


if __name__ == "__main__":
    main()
