"""Ray casting a person in a room, lit by a drifting light and seen through imperfect cameras.

Not the project's renderer (``markerless.synth.render`` fills the projected
triangles of a mesh in painter's order). Here every pixel is a ray:

1. **Rays, once per camera** (:class:`View`): each pixel centre is undistorted
   with ``cv2.undistortPoints`` (iterated to convergence; the reprojection is
   checked to 1e-3 px), lifted to a unit world ray ``Rᵀ (x', y', 1)``, and cast
   into the room (:func:`.room.cast_room`).
2. **Z-buffer, per frame**: each solid of the person is intersected only with
   the rays of its projected bounding box (:func:`.primitives.raycast`); a
   pixel keeps the nearest solid in front of the room. The exact mask of a
   person is the set of pixels whose nearest surface is one of its solids —
   the union of its solids' silhouettes, less what the floor hides.
3. **Shading**: albedo from the solid's material and a texture laid in its own
   frame; Lambert light from a directional light ``l`` plus a hemispherical
   ambient term, a Blinn-Phong highlight::

       radiance = albedo · (ambient (0.75 + 0.25 n_z) + sun · I(t) · max(0, n·l) · visible) + spec

   ``visible`` is 1 except on the floor in the person's shadow: floor points
   near the shadow's footprint cast a ray towards the light
   (:func:`.primitives.occluded`), the binary shadow is blurred into a soft one.
4. **Lighting drift** (:class:`Lighting`): the light's azimuth and intensity
   oscillate slowly (periods of several seconds).
5. **Camera** (:class:`CameraLook`, :func:`finish`): white balance per
   camera, vignetting, a per-frame gain that flickers (mains light at 100 Hz
   sampled at the frame rate, plus exposure jitter), optical blur, shot and
   read noise, 8-bit quantisation; the files are then JPEG (``sequence.py``).

Each step is whole-array numpy over the pixels; the Python loops run over the
V views and the K solids only.

References
----------
- T. Whitted, "An improved illumination model for shaded display", CACM 23(6), 1980 (ray casting).
- J. F. Blinn, "Models of light reflection for computer synthesized pictures", SIGGRAPH 1977.
- S. W. Hasinoff et al., "Noise-optimal capture for high dynamic range photography", CVPR 2010
  (the affine shot + read noise model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from markerless.cameras import Camera
from markerless.errors import InputError

from .primitives import Hits, Primitives, bounding_boxes, box_corners, image_boxes, occluded, raycast
from .room import Room, RoomView, cast_room
from .textures import SolidNoise, random_noise, smooth_square

# --------------------------------------------------------------------------- materials

PATTERNS = ("plain", "stripes", "checks", "mottled")


@dataclass(frozen=True)
class Material:
    """A surface: colours (3,) BGR 0-255, a pattern laid in the solid's frame (period ``scale`` mm),
    noise of relative amplitude ``grain``, and a Blinn-Phong highlight (``specular``, ``shininess``)."""

    colour: np.ndarray
    colour2: np.ndarray
    pattern: str
    scale: float
    noise: SolidNoise
    grain: float
    specular: float
    shininess: float

    def albedo(self, local: np.ndarray) -> np.ndarray:
        """Albedo (P, 3) at points (P, 3) given in the solid's frame (mm)."""
        if self.pattern == "stripes":
            s = smooth_square(local[:, 1] / self.scale, 0.5, 0.1)
        elif self.pattern == "checks":
            s = 0.5 * (smooth_square(local[:, 0] / self.scale, 0.5, 0.1) + smooth_square(local[:, 1] / self.scale, 0.5, 0.1))
        elif self.pattern == "mottled":
            s = np.clip(0.5 + 0.6 * self.noise(local * 2.5), 0, 1)
        else:
            s = np.zeros(len(local))
        base = self.colour * (1 - s)[:, None] + self.colour2 * s[:, None]
        return base * (1 + self.grain * self.noise(local))[:, None]


_SKIN = np.array([[150, 175, 225], [110, 140, 200], [80, 110, 170], [55, 75, 120], [40, 55, 90]], float)  # BGR
_HAIR = np.array([[20, 25, 35], [30, 45, 75], [60, 110, 170], [110, 120, 130], [15, 15, 20]], float)
_TROUSERS = np.array([[120, 70, 40], [90, 140, 170], [40, 40, 45], [110, 110, 115], [60, 90, 70]], float)


def _pick(rng: np.random.Generator, table: np.ndarray, jitter: float) -> np.ndarray:
    return np.clip(table[rng.integers(len(table))] + rng.uniform(-jitter, jitter, 3), 5, 250)


def random_materials(rng: np.random.Generator) -> tuple[Material, ...]:
    """The six material slots of one person (bodies.BODY_MATERIALS order): skin, hair, shirt, sleeve, trousers, shoes."""
    def make(colour, colour2, pattern, scale, grain, specular, shininess, wavelengths=(25.0, 300.0)):
        return Material(np.asarray(colour, float), np.asarray(colour2, float), pattern, float(scale),
                        random_noise(rng, wavelengths), float(grain), float(specular), float(shininess))

    skin = make(_pick(rng, _SKIN, 12), _pick(rng, _SKIN, 12), "plain", 100, 0.04, 0.08, 12)
    hair = make(_pick(rng, _HAIR, 10), _pick(rng, _HAIR, 10), "plain", 100, 0.12, 0.15, 20, (8.0, 60.0))
    shirt_colour = rng.uniform(25, 235, 3)
    pattern = str(rng.choice(PATTERNS))
    shirt = make(shirt_colour, np.clip(shirt_colour * rng.uniform(0.3, 1.6, 3), 5, 250), pattern, rng.uniform(25, 90),
                 0.08, 0.03, 6)
    sleeve = skin if rng.uniform() < 0.35 else shirt  # short or long sleeves
    trousers = make(_pick(rng, _TROUSERS, 15), _pick(rng, _TROUSERS, 15), str(rng.choice(["plain", "mottled"])), 60,
                    0.1, 0.03, 6)
    shoe = rng.uniform(15, 60) if rng.uniform() < 0.7 else rng.uniform(190, 240)
    shoes = make(np.full(3, shoe) + rng.uniform(-8, 8, 3), np.full(3, shoe), "plain", 100, 0.05, 0.3, 30)
    return skin, hair, shirt, sleeve, trousers, shoes


# --------------------------------------------------------------------------- light and cameras


@dataclass(frozen=True)
class Lighting:
    """A directional light and an ambient term, both drifting slowly.

    A hall lit from above and through windows: most light is ambient, so a shadow
    keeps about 45-80 % of the lit floor's brightness (``ambient / (ambient + sun sin(elevation))``).
    azimuth(t) = azimuth0 + sway sin(2π t / sway_period + phase) (degrees); elevation fixed;
    intensity I(t) = 1 + drift sin(2π t / drift_period + phase2).
    """

    azimuth0: float
    elevation: float
    sway: float
    sway_period: float
    drift: float
    drift_period: float
    phase: float
    phase2: float
    ambient: float
    sun: float

    def direction(self, t: float) -> np.ndarray:
        """Unit vector (3,) towards the light at time t (s)."""
        az = math.radians(self.azimuth0 + self.sway * math.sin(2 * math.pi * t / self.sway_period + self.phase))
        el = math.radians(self.elevation)
        return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])

    def intensity(self, t: float) -> float:
        return 1.0 + self.drift * math.sin(2 * math.pi * t / self.drift_period + self.phase2)


def random_lighting(rng: np.random.Generator) -> Lighting:
    return Lighting(azimuth0=float(rng.uniform(0, 360)), elevation=float(rng.uniform(45, 72)),
                    sway=float(rng.uniform(3, 8)), sway_period=float(rng.uniform(5, 12)),
                    drift=float(rng.uniform(0.04, 0.1)), drift_period=float(rng.uniform(3, 9)),
                    phase=float(rng.uniform(0, 2 * np.pi)), phase2=float(rng.uniform(0, 2 * np.pi)),
                    ambient=float(rng.uniform(0.45, 0.7)), sun=float(rng.uniform(0.3, 0.55)))


@dataclass(frozen=True)
class CameraLook:
    """One camera's image pipeline: white balance (3,), vignetting strength, flicker amplitude and
    phase, exposure jitter (std), optical blur (px), read noise (DN) and shot-noise gain (DN per DN)."""

    white_balance: np.ndarray
    vignette: float
    flicker: float
    flicker_phase: float
    jitter: float
    blur_px: float
    read_noise: float
    shot_noise: float

    def gain(self, f: int, fps: float, rng: np.random.Generator) -> float:
        """The global gain of frame f: 100 Hz mains flicker sampled at ``fps``, times exposure jitter."""
        flicker = 1.0 + self.flicker * math.sin(2 * math.pi * 100.0 * f / fps + self.flicker_phase)
        return flicker * (1.0 + self.jitter * float(rng.standard_normal()))


def random_look(rng: np.random.Generator) -> CameraLook:
    return CameraLook(white_balance=rng.uniform(0.9, 1.1, 3), vignette=float(rng.uniform(0.08, 0.3)),
                      flicker=float(rng.uniform(0.01, 0.035)), flicker_phase=float(rng.uniform(0, 2 * np.pi)),
                      jitter=float(rng.uniform(0.002, 0.006)), blur_px=float(rng.uniform(0.5, 0.9)),
                      read_noise=float(rng.uniform(1.5, 3.0)), shot_noise=float(rng.uniform(0.1, 0.35)))


# --------------------------------------------------------------------------- one view


def pixel_rays(camera: Camera) -> np.ndarray:
    """Unit world ray (H, W, 3) through every pixel centre of ``camera``, distortion undone.

    Raises
    ------
    InputError
        If the undistortion does not reproject onto its pixels within 1e-3 px.
    """
    W, H = camera.size
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    pix = np.stack([u.ravel(), v.ravel()], -1)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    xy = cv2.undistortPoints(pix[:, None, :], camera.K, camera.dist, criteria=criteria).reshape(-1, 2)
    d_cam = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    d = d_cam @ camera.R                                            # rows: Rᵀ d_cam
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    back = camera.project(camera.center + 1000.0 * d)
    err = np.abs(back - pix).max()
    if not err < 1e-3:
        raise InputError(f"undistorted rays reproject {err:.3g} px off their pixels", camera=camera.name,
                         field="distortions")
    return d.reshape(H, W, 3)


class View:
    """One camera looking into the room: its rays, the room along them and a vignetting map."""

    def __init__(self, camera: Camera, room: Room, look: CameraLook) -> None:
        self.camera, self.look = camera, look
        self.rays = pixel_rays(camera)
        self.centre = camera.center
        self.room: RoomView = cast_room(room, self.centre, self.rays)
        W, H = camera.size
        cx, cy = camera.K[0, 2], camera.K[1, 2]
        u, v = np.meshgrid(np.arange(W) - cx, np.arange(H) - cy)
        r2 = (u ** 2 + v ** 2) / (cx ** 2 + cy ** 2)
        self.vignetting = (1.0 - look.vignette * r2).astype(np.float32)
        floor = np.flatnonzero(self.room.floor.ravel())
        self._floor_index = floor
        self._floor_xy = self.room.point.reshape(-1, 3)[floor, :2]

    def shadow(self, prims: Primitives, light: np.ndarray, blur_px: float = 2.5) -> np.ndarray:
        """Soft shadow of the solids on the floor, (H, W) float32 in [0, 1] (1: fully shadowed)."""
        W, H = self.camera.size
        out = np.zeros(H * W, np.float32)
        if len(prims) == 0:
            return out.reshape(H, W)
        corners = box_corners(*bounding_boxes(prims)).reshape(-1, 3)
        foot = corners[:, :2] - (corners[:, 2:] / light[2]) * light[:2]   # along −l onto z = 0
        lo, hi = np.minimum(foot.min(0), corners[:, :2].min(0)) - 50, np.maximum(foot.max(0), corners[:, :2].max(0)) + 50
        near = np.all((self._floor_xy >= lo) & (self._floor_xy <= hi), axis=1)
        idx = self._floor_index[near]
        if len(idx):
            points = self.room.point.reshape(-1, 3)[idx]
            out[idx] = occluded(prims, points, light).astype(np.float32)
        return cv2.GaussianBlur(out.reshape(H, W), (0, 0), blur_px)

    def render(self, prims: Primitives, materials: tuple[Material, ...], light: np.ndarray, intensity: float,
               ambient: float, sun: float) -> tuple[np.ndarray, Hits]:
        """Radiance (H, W, 3) float32 (BGR, 0-255 scale) of the room and the solids, and the z-buffer."""
        room = self.room
        hits = raycast(prims, self.centre, self.rays, image_boxes(prims, self.camera), t_max=room.t)
        visible = 1.0 - self.shadow(prims, light)
        lambert = np.clip(room.normal @ light, 0, None).astype(np.float32)
        hemi = (0.75 + 0.25 * room.normal[..., 2]).astype(np.float32)
        light_room = ambient * hemi + sun * intensity * lambert * visible
        radiance = room.albedo * light_room[..., None]
        person = np.flatnonzero(hits.index.ravel() >= 0)
        if len(person):
            k = hits.index.ravel()[person]
            n = hits.normal.reshape(-1, 3)[person]
            d = self.rays.reshape(-1, 3)[person]
            X = self.centre + hits.t.ravel()[person, None] * d
            albedo = np.empty((len(person), 3))
            spec = np.zeros(len(person))
            half = light - d
            half /= np.linalg.norm(half, axis=1, keepdims=True)
            for j in np.unique(k):  # the solids seen, each with its material and frame
                sel = k == j
                mat = materials[int(prims.material[j])]
                local = (X[sel] - prims.a[j]) @ prims.frame[j]
                albedo[sel] = mat.albedo(local)
                spec[sel] = mat.specular * np.clip(np.einsum("pi,pi->p", n[sel], half[sel]), 0, 1) ** mat.shininess
            diffuse = ambient * (0.75 + 0.25 * n[:, 2]) + sun * intensity * np.clip(n @ light, 0, None)
            shaded = albedo * diffuse[:, None] + 255.0 * sun * intensity * spec[:, None]
            radiance.reshape(-1, 3)[person] = shaded.astype(np.float32)
        return radiance, hits


def finish(radiance: np.ndarray, view: View, gain: float, rng: np.random.Generator) -> np.ndarray:
    """What the camera records: white balance, vignetting, gain, blur, shot + read noise, 8 bits.

    radiance (H, W, 3) float32 -> (H, W, 3) uint8 BGR.
    """
    look = view.look
    img = radiance * (look.white_balance.astype(np.float32) * np.float32(gain))
    img *= view.vignetting[..., None]
    img = cv2.GaussianBlur(img, (0, 0), look.blur_px)
    sigma = np.sqrt(look.read_noise ** 2 + look.shot_noise * np.clip(img, 0, None))
    img += sigma * rng.standard_normal(img.shape, dtype=np.float32)
    np.rint(img, out=img)
    np.clip(img, 0, 255, out=img)
    return img.astype(np.uint8)
