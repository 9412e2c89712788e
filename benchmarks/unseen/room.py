"""The unseen family's room: a rectangular hall with textured floor, walls and furniture.

Not the project's room (``markerless.synth``: a 9 m box with tiles, posters and a
rug). This one is drawn per sequence by :func:`random_room`: a hall whose size
adapts to the rig (its walls stand at least 1.5 m behind the farthest camera),
a floor of wooden boards, large tiles or concrete, four walls each with its own
paint, brickwork or striped paper, a skirting board, windows and doors (flat
rectangles of their own colour), and cabinets and tables (boxes) along the walls,
all outside the cameras' circle so that nothing stands between a camera and the
person.

:func:`cast_room` intersects every pixel's ray with it once per camera (the
room does not move): the distance to the nearest surface, its albedo (BGR,
0-255 linear), its normal and whether it is floor. The renderer then lights it
anew every frame (the light drifts) and darkens the floor where the person's
shadow falls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .primitives import box_hits
from .textures import SolidNoise, bricks, hash01, planks, random_noise, smooth_square

WALL_STYLES = ("paint", "bricks", "stripes")
FLOOR_STYLES = ("boards", "tiles", "concrete")


@dataclass(frozen=True)
class Wall:
    """One wall: its style, base colour (3,) BGR, second colour (3,), pattern scale mm, and flat
    rectangles (u0, u1, z0, z1, colour (3,)) for windows, doors and pictures (u: along the wall)."""

    style: str
    colour: np.ndarray
    colour2: np.ndarray
    scale: float
    rects: tuple[tuple[float, float, float, float, np.ndarray], ...]


@dataclass(frozen=True)
class Furniture:
    """A box on the floor: centre (3,), half sizes (3,), colour (3,) BGR (axis-aligned)."""

    centre: np.ndarray
    half: np.ndarray
    colour: np.ndarray


@dataclass(frozen=True)
class Room:
    """The hall |x| <= half[0], |y| <= half[1], 0 <= z <= height (mm), its surfaces and furniture."""

    half: np.ndarray
    height: float
    floor_style: str
    floor_colour: np.ndarray
    floor_colour2: np.ndarray
    floor_scale: float
    floor_angle: float
    walls: tuple[Wall, ...]            # x = +half, y = +half, x = -half, y = -half
    ceiling: np.ndarray
    furniture: tuple[Furniture, ...]
    noise: SolidNoise


def _colour(rng: np.random.Generator, lo: float, hi: float, tint: float = 25.0) -> np.ndarray:
    return np.clip(rng.uniform(lo, hi) + rng.uniform(-tint, tint, 3), 5, 250)


def random_room(rng: np.random.Generator, clear_radius: float) -> Room:
    """A random hall whose furniture stays beyond ``clear_radius`` mm from the centre (the cameras' circle)."""
    half = np.array([rng.uniform(clear_radius + 1500, clear_radius + 3500) for _ in range(2)])
    height = float(rng.uniform(2900, 3800))
    walls = []
    for w in range(4):
        length = 2 * half[(w + 1) % 2]
        rects = []
        for _ in range(int(rng.integers(1, 4))):
            kind = rng.choice(["window", "door", "picture"])
            width = {"window": rng.uniform(900, 2000), "door": rng.uniform(850, 1100), "picture": rng.uniform(400, 1200)}[kind]
            u0 = rng.uniform(-0.5 * length + 200, 0.5 * length - 200 - width)
            z0, z1 = {"window": (rng.uniform(800, 1100), rng.uniform(2000, 2500)), "door": (0.0, rng.uniform(2000, 2200)),
                      "picture": (rng.uniform(1100, 1500), rng.uniform(1700, 2200))}[kind]
            col = {"window": np.clip(rng.uniform(215, 250) + rng.uniform(-6, 6, 3), 0, 255),
                   "door": _colour(rng, 50, 150, 30), "picture": rng.uniform(20, 235, 3)}[kind]
            rects.append((u0, u0 + width, z0, z1, col))
        walls.append(Wall(style=str(rng.choice(WALL_STYLES)), colour=_colour(rng, 120, 215), colour2=_colour(rng, 90, 200),
                          scale=float(rng.uniform(80, 220)), rects=tuple(rects)))
    furniture = []
    for _ in range(int(rng.integers(3, 8))):
        hx, hy, hz = rng.uniform(250, 900), rng.uniform(200, 450), rng.uniform(350, 1000)
        w = int(rng.integers(4))
        axis, sign = (0, 1) if w == 0 else (1, 1) if w == 1 else (0, -1) if w == 2 else (1, -1)
        centre = np.zeros(3)
        along = 1 - axis
        hs = (hx, hy) if axis == 1 else (hy, hx)
        centre[axis] = sign * (half[axis] - hs[axis] - rng.uniform(0, 300))
        centre[along] = rng.uniform(-half[along] + hs[along], half[along] - hs[along])
        centre[2] = hz
        if np.hypot(*centre[:2]) - np.hypot(*hs) < clear_radius:
            continue  # too close to the cameras
        furniture.append(Furniture(centre, np.array([hs[0], hs[1], hz]), _colour(rng, 40, 200, 40)))
    return Room(half=half, height=height, floor_style=str(rng.choice(FLOOR_STYLES)), floor_colour=_colour(rng, 70, 170),
                floor_colour2=_colour(rng, 60, 160), floor_scale=float(rng.uniform(110, 200)),
                floor_angle=float(rng.uniform(0, np.pi)), walls=tuple(walls), ceiling=_colour(rng, 200, 235, 8),
                furniture=tuple(furniture), noise=random_noise(rng, (60.0, 2500.0), n=10))


@dataclass
class RoomView:
    """The room seen by one camera, per pixel: t (H, W) distance along the unit ray, albedo (H, W, 3)
    float32 BGR, normal (H, W, 3), floor (H, W) bool, point (H, W, 3) the surface point, mm."""

    t: np.ndarray
    albedo: np.ndarray
    normal: np.ndarray
    floor: np.ndarray
    point: np.ndarray


def _floor_albedo(room: Room, x: np.ndarray, y: np.ndarray, tone: np.ndarray) -> np.ndarray:
    c, s = np.cos(room.floor_angle), np.sin(room.floor_angle)
    u, v = c * x + s * y, -s * x + c * y
    base, second = room.floor_colour, room.floor_colour2
    if room.floor_style == "boards":
        gap, value = planks(u, v, room.floor_scale, 6 * room.floor_scale + 900)
        grain = 0.06 * np.sin(u / 9.0 + 4 * np.sin(v / 23.0))
        colour = base * (0.8 + 0.35 * value + grain)[:, None]
        colour[gap] *= 0.45
    elif room.floor_style == "tiles":
        size = 4 * room.floor_scale
        check = (np.floor(u / size) + np.floor(v / size)) % 2
        colour = np.where(check[:, None] > 0, base, second) * (1 + 0.05 * (hash01(np.floor(u / size), np.floor(v / size)) - 0.5))[:, None]
        grout = (np.mod(u, size) < 6) | (np.mod(v, size) < 6)
        colour[grout] = 0.5 * (base + second) * 1.15
    else:
        colour = np.broadcast_to(base, (len(x), 3)) * 1.0
    return colour * tone[:, None]


def _wall_albedo(wall: Wall, u: np.ndarray, z: np.ndarray, tone: np.ndarray) -> np.ndarray:
    if wall.style == "bricks":
        mortar, value = bricks(u, z)
        colour = wall.colour * (0.82 + 0.3 * value)[:, None]
        colour[mortar] = wall.colour2 * 1.2
    elif wall.style == "stripes":
        s = smooth_square(u / wall.scale, duty=0.5, soft=0.04)
        colour = wall.colour * (1 - s)[:, None] + wall.colour2 * s[:, None]
    else:
        colour = np.broadcast_to(wall.colour, (len(u), 3)) * 1.0
    colour = colour * tone[:, None]
    for u0, u1, z0, z1, rect in wall.rects:
        inside = (u > u0) & (u < u1) & (z > z0) & (z < z1)
        frame = inside & ((u < u0 + 50) | (u > u1 - 50) | (z < z0 + 50) | (z > z1 - 50))
        colour[inside] = rect
        colour[frame] = 0.6 * rect
    colour[z < 120] = 0.55 * wall.colour2  # skirting board
    return colour


def cast_room(room: Room, C: np.ndarray, rays: np.ndarray) -> RoomView:
    """Intersect the rays (H, W, 3) from the camera centre C (3,) with the room: a :class:`RoomView`."""
    H, W = rays.shape[:2]
    d = rays.reshape(-1, 3)
    Lx, Ly = room.half
    with np.errstate(divide="ignore", invalid="ignore"):
        planes = np.stack([-C[2] / d[:, 2], (room.height - C[2]) / d[:, 2], (Lx - C[0]) / d[:, 0],
                           (Ly - C[1]) / d[:, 1], (-Lx - C[0]) / d[:, 0], (-Ly - C[1]) / d[:, 1]], axis=1)  # (P, 6)
    planes = np.where(planes > 1e-6, planes, np.inf)
    which = np.argmin(planes, axis=1)                                         # the room is convex
    t = planes[np.arange(len(d)), which]
    normals = np.array([[0, 0, 1], [0, 0, -1], [-1, 0, 0], [0, -1, 0], [1, 0, 0], [0, 1, 0]], float)
    normal = normals[which]
    surface = np.where(which == 0, 0, np.where(which == 1, 1, 2))              # floor, ceiling, wall
    wall_of = which - 2
    box_id = np.full(len(d), -1)
    for i, f in enumerate(room.furniture):
        tb, nb = box_hits(C, d, f.centre, np.eye(3), f.half)
        nearer = tb < t
        t = np.where(nearer, tb, t)
        normal[nearer] = nb[nearer]
        box_id[nearer] = i
    X = C + t[:, None] * d
    tone = 1.0 + 0.07 * room.noise(X)
    albedo = np.empty((len(d), 3))
    floor = (surface == 0) & (box_id < 0)
    albedo[floor] = _floor_albedo(room, X[floor, 0], X[floor, 1], tone[floor])
    ceiling = (surface == 1) & (box_id < 0)
    albedo[ceiling] = room.ceiling
    for w, wall in enumerate(room.walls):
        sel = (surface == 2) & (wall_of == w) & (box_id < 0)
        u = X[sel, 1] if w in (0, 2) else X[sel, 0]
        albedo[sel] = _wall_albedo(wall, u, X[sel, 2], tone[sel])
    for i, f in enumerate(room.furniture):
        sel = box_id == i
        grain = smooth_square((X[sel, 2] + X[sel, 0] * 0.1) / 350.0, duty=0.92, soft=0.02)  # shelves / drawers
        albedo[sel] = f.colour * (0.7 + 0.3 * grain)[:, None] * tone[sel, None]
    return RoomView(t.reshape(H, W), albedo.reshape(H, W, 3).astype(np.float32), normal.reshape(H, W, 3),
                    floor.reshape(H, W), X.reshape(H, W, 3))
