"""Camera rigs unlike the project's: uneven, at many heights, with real lens distortion.

``markerless.cameras.default_rig`` puts 4 identical distortion-free cameras
evenly on a 3.5 m circle at 1.6 m. :func:`random_rig` draws a rig per sequence
from a :class:`RigSpec`:

- V = 3 to 8 cameras; the first four ("headline", named C1-C4) stand roughly
  a quarter turn apart around the person (each azimuth jittered, so the
  spacing is not even), the others anywhere at least 15° from any camera;
- each at its own distance (e.g. 3-6 m) and height (e.g. 1.0-2.6 m), aimed
  at a point near the motion's centre with a small roll;
- its own focal length (a horizontal field of view drawn from a range), its
  principal point off-centre by up to 2 %, fy = fx (1 ± 0.3 %);
- lens distortion (k1, k2, p1, p2) drawn from small ranges, k3 = 0, checked to
  be one-to-one over the whole image (:func:`distortion_ok`; else drawn again).

One image size per rig. The headline cameras must see the whole person in every
frame: their focal length is shortened (the field widened) until the bounds of
every solid of every frame project inside the image with a margin, and
:func:`check_full_view` fails loudly with the camera and frame if that cannot be
done within the widest field allowed. Extra cameras keep their drawn focal
length and may lose the person at times, as real extra views do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from markerless.cameras import Camera, Rig, look_at
from markerless.errors import InputError

HEADLINE = 4
"""The first cameras of every rig, spread around the person and in full view of it."""


@dataclass(frozen=True)
class RigSpec:
    """How a rig is drawn (ranges are (low, high)); see :func:`random_rig`."""

    cameras: int = 6
    size: tuple[int, int] = (720, 540)
    distance_mm: tuple[float, float] = (3000.0, 6000.0)
    height_mm: tuple[float, float] = (1000.0, 2600.0)
    hfov_deg: tuple[float, float] = (50.0, 75.0)
    max_hfov_deg: float = 95.0
    k1: tuple[float, float] = (-0.18, 0.08)
    k2: tuple[float, float] = (-0.03, 0.06)
    tangential: float = 0.0015
    jitter_deg: float = 25.0
    margin_px: float = 6.0
    clearance_mm: float = 1200.0

    def __post_init__(self) -> None:
        if not 3 <= self.cameras <= 8:
            raise InputError(f"a rig has 3 to 8 cameras, got {self.cameras}", field="rig.cameras")
        for name in ("distance_mm", "height_mm", "hfov_deg", "k1", "k2"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise InputError(f"range must be [low, high], got {[lo, hi]}", field=f"rig.{name}")


def _distort(r: np.ndarray, k1: float, k2: float) -> np.ndarray:
    return r * (1 + k1 * r ** 2 + k2 * r ** 4)


def distortion_ok(camera: Camera, reach: float = 1.15) -> bool:
    """Whether the radial distortion is one-to-one over the image, with room to spare.

    ``r_d(r) = r (1 + k1 r² + k2 r⁴)`` must keep growing until it passes ``reach`` ×
    the radius of the farthest image corner (normalised coordinates): beyond a turning
    point the polynomial folds points back (cameras.py, "Points behind a camera"), and
    pixels past the largest r_d it reaches have no ray at all.
    """
    W, H = camera.size
    fx, fy = camera.focal
    cx, cy = camera.K[0, 2], camera.K[1, 2]
    corner = max(math.hypot(x, y) for x in (-cx / fx, (W - 1 - cx) / fx) for y in (-cy / fy, (H - 1 - cy) / fy))
    r = np.linspace(0, 4 * corner, 2000)
    rd = _distort(r, *camera.dist[:2])
    rising = np.diff(rd) > 0
    top = rd[: int(np.argmin(rising)) + 1].max() if not rising.all() else rd[-1]
    return bool(top >= reach * corner)


def full_view(rig: Rig, points: np.ndarray, margin_px: float) -> np.ndarray:
    """Per view and frame, whether all points (F, Q, 3) project inside the image with the margin: (V, F) bool."""
    uv = rig.project(points)                                      # (V, F, Q, 2)
    size = rig.sizes[:, None, None, :]
    inside = (uv >= margin_px).all(-1) & (uv <= size - 1 - margin_px).all(-1) & (rig.depth(points) > 100.0)
    return inside.all(-1)


def check_full_view(rig: Rig, points: np.ndarray, margin_px: float, where: str = "") -> None:
    """Raise an InputError naming the first headline camera and frame where the person leaves the image."""
    ok = full_view(rig.subset(rig.names[:HEADLINE]), points, margin_px)
    if not ok.all():
        v, f = np.argwhere(~ok)[0]
        raise InputError(f"the person leaves the image of headline camera {rig.names[v]} ({(~ok[v]).sum()} frames)",
                         path=where or None, camera=rig.names[v], frame=int(f))


def _roll(R: np.ndarray, deg: float) -> np.ndarray:
    a = math.radians(deg)
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    return Rz @ R


def _azimuths(spec: RigSpec, rng: np.random.Generator) -> np.ndarray:
    start = rng.uniform(0, 360)
    az = [start + 90.0 * i + rng.uniform(-spec.jitter_deg, spec.jitter_deg) for i in range(min(HEADLINE, spec.cameras))]
    while len(az) < spec.cameras:
        cand = rng.uniform(0, 360)
        gap = np.abs((np.array(az) - cand + 180) % 360 - 180)
        if gap.min() >= 15.0:
            az.append(cand)
    return np.radians(np.array(az))


def _fit_focal(f: float, aspect: float, cx: float, cy: float, size: tuple[int, int], Xc: np.ndarray,
               margin: float) -> float:
    """The largest focal length <= f at which camera points Xc (Q, 3) project inside the image (no distortion)."""
    W, H = size
    x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
    limits = [f]
    for ratio, c, hi, scale in ((x, cx, W - 1, 1.0), (y, cy, H - 1, aspect)):
        if ratio.max() > 0:
            limits.append((hi - margin - c) / (scale * ratio.max()))
        if ratio.min() < 0:
            limits.append((c - margin) / (scale * -ratio.min()))
    return min(limits)


def random_rig(spec: RigSpec, points: np.ndarray, rng: np.random.Generator, where: str = "") -> Rig:
    """A rig around a motion whose person lies within ``points`` (F, Q, 3) mm (the solids' bounds per frame).

    Raises
    ------
    InputError
        A camera closer than ``clearance_mm`` to the path, a distortion that folds,
        or a headline camera that cannot keep the person in view within ``max_hfov_deg``.
    """
    flat = points.reshape(-1, 3)
    lo, hi = flat.min(0), flat.max(0)
    centre = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0])
    W, H = spec.size
    cameras = []
    for i, az in enumerate(_azimuths(spec, rng)):  # V cameras, once per sequence
        name = f"C{i + 1}"
        distance = rng.uniform(*spec.distance_mm)
        eye = centre + np.array([distance * math.cos(az), distance * math.sin(az), 0.0])
        eye[2] = rng.uniform(*spec.height_mm)
        reach = np.hypot(*(flat[:, :2] - eye[:2]).T).min()
        if reach < spec.clearance_mm:
            raise InputError(f"the camera stands {reach:.0f} mm from the person's path (< {spec.clearance_mm:.0f})",
                             path=where or None, camera=name, field="rig.distance_mm")
        target = centre + np.array([*rng.uniform(-150, 150, 2), rng.uniform(800, 1050)])
        R, _ = look_at(eye, target)
        R = _roll(R, rng.uniform(-3.0, 3.0))
        t = -R @ eye
        hfov = math.radians(rng.uniform(*spec.hfov_deg))
        f = 0.5 * W / math.tan(0.5 * hfov)
        aspect = 1.0 + rng.uniform(-0.003, 0.003)
        cx, cy = (W - 1) / 2 + rng.uniform(-0.02, 0.02) * W, (H - 1) / 2 + rng.uniform(-0.02, 0.02) * H
        headline = i < HEADLINE
        if headline:
            f = 0.97 * _fit_focal(f, aspect, cx, cy, spec.size, flat @ R.T + t, spec.margin_px)
        for _ in range(40):  # shorten the focal length until the distorted view holds the person
            K = np.array([[f, 0.0, cx], [0.0, f * aspect, cy], [0.0, 0.0, 1.0]])
            for _ in range(50):  # a lens the model describes one-to-one over this image
                dist = np.array([rng.uniform(*spec.k1), rng.uniform(*spec.k2),
                                 *rng.uniform(-spec.tangential, spec.tangential, 2), 0.0])
                cam = Camera.from_rotation(name, spec.size, K, dist, R, t)
                if distortion_ok(cam):
                    break
            else:
                raise InputError("no distortion in the k1, k2 ranges is one-to-one over this image", path=where or None,
                                 camera=name, field="rig.k1")
            if not headline or full_view(Rig((cam,)), points, spec.margin_px).all():
                break
            f *= 0.96
        if 2 * math.degrees(math.atan(0.5 * W / f)) > spec.max_hfov_deg:
            raise InputError(f"keeping the person in view needs a field of view over {spec.max_hfov_deg:g}°",
                             path=where or None, camera=name, field="rig.hfov_deg")
        cameras.append(cam)
    rig = Rig(tuple(cameras))
    check_full_view(rig, points, spec.margin_px, where)
    return rig
