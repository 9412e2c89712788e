"""Synthetic sequences: a person posed by a motion, rendered into a sequence folder.

:func:`synthesize` turns a motion — the 15 joints of every frame, from a CMU
clip or the project's own gait — into a complete sequence folder (DESIGN.md §4)
that the tracker reads like a real recording::

    joints, fps = load_motion_joints("131_01.bvh", fps=60)       # (F, 15, 3) mm
    synthesize(joints, fps, "SEQ", default_rig(4), SynthSettings(seed=1), name="131_01")

What happens, frame by frame (nothing but the F×D states is held for all frames):

1. **Subject.** :func:`~markerless.body.fit.fit_subject` fits the body model's
   sizes to frame 0; every frame's state is then fitted to the motion's joints
   with the sizes fixed, warm-started from the previous frame (as
   :func:`~markerless.body.fit.fit_poses` does).
2. **Shape.** The rendered person is *not* the fitted model: every radius and
   the size of the hands, feet, head and hips are scaled by independent uniform
   factors in ``1 ± shape_variation`` (:func:`~markerless.synth.render.random_shape`),
   and the mesh has hands, feet and a round head that the tracker's cones lack
   (DESIGN.md §7, "no inverse crime"). Segment lengths are kept: they are what
   the joints determine.
3. **Images.** The person is drawn over a textured empty room
   (:func:`~markerless.synth.render.make_backgrounds`) with a soft shadow on the
   floor, then the whole image gets a slow global gain drift and Gaussian sensor
   noise. The plates in ``background/`` are the room at gain 1 with their own
   noise, as a real empty-scene shot would be.
4. **Masks.** ``"exact"`` writes the rendered silhouettes, ``"noisy"`` corrupts
   them per frame and view (a random erosion or dilation, a few holes, a few
   spurious blobs: what background subtraction delivers), ``"none"`` writes no
   masks, so the tracker must subtract the background itself.
5. **Files.** images, background plates (unless ``plates`` is off) and masks through
   :class:`~markerless.io.sequence.SequenceWriter`; ``init_joints.csv`` (frame 0)
   and ``groundtruth.csv`` are the *motion's own* joints, never the fitted
   model's; ``groundtruth_states.npz`` holds the fitted states, the fitting
   residuals and the rendering's shape factors, for diagnosis; ``synth.toml``
   the settings that made the sequence.

Every random draw comes from one ``numpy.random.Generator``, so the same seed
gives the same files bit for bit.

References
----------
- L. Sigal, A. O. Balan, M. J. Black, "HumanEva: synchronized video and motion
  capture dataset and baseline algorithm for evaluation of articulated human
  motion", IJCV 87, 2010 (the multi-view sequence layout imitated here).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

import markerless
from markerless.body import BodyModel, joint_positions, load_preset
from markerless.body.fit import fit_pose, fit_subject
from markerless.cameras import Rig
from markerless.errors import InputError
from markerless.io.joints_csv import JointsCsvWriter
from markerless.io.sequence import SequenceWriter
from markerless.io.toml_text import toml_float, toml_value
from markerless.joints import JOINT_INDEX, JOINT_NAMES
from markerless.synth.render import (
    EXTRA_SHAPES,
    MATERIALS,
    make_backgrounds,
    random_appearance,
    random_shape,
    render_views,
)

__all__ = [
    "MASK_MODES",
    "SynthSettings",
    "brightness_gains",
    "shadow_maps",
    "finish_images",
    "corrupt_mask",
    "centre_motion",
    "synthesize",
]

MASK_MODES: tuple[str, ...] = ("exact", "noisy", "none")

STATES_FILE = "groundtruth_states.npz"
SETTINGS_FILE = "synth.toml"


@dataclass(frozen=True)
class SynthSettings:
    """How a synthetic sequence is degraded and varied.

    Attributes
    ----------
    image_noise:
        Standard deviation of the Gaussian sensor noise, grey levels (0-255).
    brightness_drift:
        Amplitude of the slow global gain change: the gain stays within
        ``1 ± brightness_drift`` (see :func:`brightness_gains`).
    shadows:
        Draw a soft dark blob on the floor under the person (images only; the
        masks never contain it).
    masks:
        ``"exact"``, ``"noisy"`` or ``"none"``: which foreground masks to write.
    mask_noise:
        Strength of the corruption of ``"noisy"`` masks (1 = the default amount;
        see :func:`corrupt_mask`).
    shape_variation:
        Half-width of the uniform scale factors on the rendered shapes.
    seed:
        Seed of the random generator when :func:`synthesize` is given none.
    image_format:
        ``"jpg"`` (default: JPEG quality 95, like a camera's compressed stream,
        about 10× smaller than PNG for noisy images) or ``"png"`` (lossless).
    body:
        The body-model preset the person is drawn from (fitted to the motion, then
        given shapes of its own). The default, ``"spine"``, bends and twists its
        torso with the motion, as people do; a rigid-torso person (``"default"``)
        would favour a rigid-torso tracker.
    plates:
        Write the empty-scene plates to ``background/`` (default True). False
        writes none, as a recording without an empty shot (the person is in view
        from the first frame); the images are the same as with plates.
    """

    image_noise: float = 3.0
    brightness_drift: float = 0.05
    shadows: bool = True
    masks: str = "noisy"
    mask_noise: float = 1.0
    shape_variation: float = 0.15
    seed: int = 0
    image_format: str = "jpg"
    body: str = "spine"
    plates: bool = True

    def __post_init__(self) -> None:
        if self.image_format not in ("jpg", "png"):
            raise InputError(f"must be 'jpg' or 'png', got {self.image_format!r}", field="image_format")
        if self.masks not in MASK_MODES:
            raise InputError(f"must be one of {', '.join(MASK_MODES)}, got {self.masks!r}", field="masks")
        for name, lo, hi in (("image_noise", 0.0, 100.0), ("brightness_drift", 0.0, 0.5),
                             ("mask_noise", 0.0, 10.0), ("shape_variation", 0.0, 0.5)):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and lo <= value <= hi):
                raise InputError(f"must be a number in [{lo}, {hi}], got {value!r}", field=name)
        if not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"must be a non-negative integer, got {self.seed!r}", field="seed")


# --------------------------------------------------------------------------- image effects


def brightness_gains(n_frames: int, fps: float, drift: float, rng: np.random.Generator) -> np.ndarray:
    """A slow global gain per frame: ``g(t) = 1 + drift (0.6 sin(ω1 t + φ1) + 0.4 sin(ω2 t + φ2))``.

    Periods are drawn from 3-8 s and 1-3 s, phases uniformly, so ``|g − 1| <= drift``.

    Returns
    -------
    (F,) float
    """
    periods = np.array([rng.uniform(3.0, 8.0), rng.uniform(1.0, 3.0)])
    phases = rng.uniform(0.0, 2 * np.pi, 2)
    t = np.arange(n_frames)[:, None] / fps
    return 1.0 + drift * (np.sin(2 * np.pi * t / periods + phases) @ np.array([0.6, 0.4]))


_SHADOW_BLOBS = (("pelvis", 320.0, 0.55), ("l_ankle", 140.0, 0.8), ("r_ankle", 140.0, 0.8))
"""(joint, radius mm, darkness at floor level) of the floor blobs under the person."""

_SHADOW_FALLOFF_MM = (1400.0, 250.0, 250.0)
"""Height above the floor over which each blob's darkness falls by a factor e."""


def shadow_maps(rig: Rig, joints: np.ndarray, blur_px: float = 6.0) -> np.ndarray:
    """Darkness of a soft contact shadow on the floor, per view.

    Discs on the floor (z = 0) under the pelvis and the ankles, each darker the
    nearer its joint is to the floor, projected into every view and blurred.

    Parameters
    ----------
    rig:
        The V cameras (one image size).
    joints : (J, 3) float
        The person's 15 joints, mm.
    blur_px:
        Standard deviation of the Gaussian blur, pixels.

    Returns
    -------
    (V, H, W) float32
        Darkness in [0, 1): multiply the image by ``1 − darkness``.
    """
    W, H = (int(v) for v in rig.sizes[0])
    phi = np.linspace(0.0, 2 * np.pi, 32, endpoint=False)
    circle = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], -1)  # (32, 3)
    centres = np.array([[*joints[JOINT_INDEX[name]][:2], 1.0] for name, _, _ in _SHADOW_BLOBS])
    radii = np.array([r for _, r, _ in _SHADOW_BLOBS])
    heights = np.array([max(0.0, joints[JOINT_INDEX[name]][2]) for name, _, _ in _SHADOW_BLOBS])
    darkness = np.array([d for _, _, d in _SHADOW_BLOBS]) * np.exp(-heights / np.array(_SHADOW_FALLOFF_MM))
    outline = centres[:, None] + radii[:, None, None] * circle  # (B, 32, 3)
    uv = rig.project(outline)  # (V, B, 32, 2)
    in_front = (rig.depth(outline) > 0).all(-1)  # (V, B)
    order = np.argsort(darkness)  # darker blobs drawn last: max of overlapping blobs
    maps = np.zeros((len(rig), H, W), np.float32)
    for v in range(len(rig)):
        for b in order:
            if in_front[v, b]:
                pts = np.round(np.clip(uv[v, b], -4 * W, 5 * W) * 16).astype(np.int32)
                cv2.fillPoly(maps[v], [pts], float(darkness[b]), lineType=cv2.LINE_AA, shift=4)
        maps[v] = cv2.GaussianBlur(maps[v], (0, 0), blur_px)
    return maps


def finish_images(images: np.ndarray, gain: float, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Global gain, then Gaussian sensor noise, rounded and clipped to 8 bits.

    images (V, H, W, 3) uint8 or float -> (V, H, W, 3) uint8.
    """
    out = np.asarray(images, np.float32) * np.float32(gain)
    if sigma > 0:
        noise = rng.standard_normal(out.shape, dtype=np.float32)
        noise *= np.float32(sigma)
        out += noise
    np.rint(out, out=out)
    np.clip(out, 0, 255, out=out)
    return out.astype(np.uint8)


def corrupt_mask(mask: np.ndarray, rng: np.random.Generator, strength: float = 1.0) -> np.ndarray:
    """A foreground mask as an imperfect segmentation would give it.

    With ``s = strength``: a random erosion or dilation by up to ``round(2 s)``
    pixels, ``Poisson(1.5 s)`` holes of radius 1.5-5 s px inside the person, and
    ``Poisson(2 s)`` spurious elliptical blobs of 2-8 s px anywhere in the image.

    Parameters
    ----------
    mask : (H, W) bool
        The exact silhouette.
    rng:
        The random generator.
    strength:
        Scales every effect; 0 returns the mask unchanged.

    Returns
    -------
    (H, W) bool
    """
    out = np.asarray(mask, np.uint8).copy()
    if strength <= 0:
        return out.astype(bool)
    H, W = out.shape
    reach = int(round(2 * strength))
    r = int(rng.integers(-reach, reach + 1)) if reach > 0 else 0
    if r != 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * abs(r) + 1, 2 * abs(r) + 1))
        out = cv2.dilate(out, kernel) if r > 0 else cv2.erode(out, kernel)
    inside = np.flatnonzero(out)
    n_holes = int(rng.poisson(1.5 * strength)) if inside.size else 0
    for i in rng.choice(inside, n_holes) if n_holes else ():
        radius = int(round(rng.uniform(1.5, 5.0) * strength))
        cv2.circle(out, (int(i % W), int(i // W)), radius, 0, -1)
    for _ in range(int(rng.poisson(2.0 * strength))):
        centre = (int(rng.integers(W)), int(rng.integers(H)))
        axes = tuple(int(round(a)) for a in rng.uniform(2.0, 8.0, 2) * strength)
        cv2.ellipse(out, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    return out.astype(bool)


# --------------------------------------------------------------------------- the sequence


def centre_motion(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shift a motion horizontally so that its pelvis path is centred on the world origin.

    Motion-capture clips start wherever the subject stood in the lab; the default
    rig sees a person fully only within about 1.5 m of its centre. The shift is
    the negated middle of the bounding box of the pelvis's (x, y) path; heights
    are kept (the floor stays at z = 0).

    Parameters
    ----------
    joints : (F, J, 3) float
        The motion, mm.

    Returns
    -------
    joints : (F, J, 3) float
        The shifted motion.
    offset : (3,) float
        What was added to every joint, mm (its z is 0).
    """
    joints = np.asarray(joints, float)
    pelvis = joints[:, JOINT_INDEX["pelvis"], :2]  # (F, 2)
    offset = np.zeros(3)
    offset[:2] = -0.5 * (pelvis.min(0) + pelvis.max(0))
    return joints + offset, offset



def _write_settings(path: Path, settings: SynthSettings, n_frames: int, fps: float, name: str) -> None:
    lines = [
        "# How this synthetic sequence was made (markerless.synth.sequence.synthesize).",
        "[synth]",
        f"name = {toml_value(name)}",
        f"frames = {n_frames}",
        f"fps = {toml_float(fps)}",
        f"markerless_version = {toml_value(markerless.__version__)}",
        "",
        "[settings]",
        *(f"{key} = {toml_value(value)}" for key, value in asdict(settings).items()),
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")


def _check_motion(joints: np.ndarray, fps: float) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (len(JOINT_NAMES), 3) or len(joints) == 0:
        raise InputError(f"expected joints of shape (F, 15, 3) with F >= 1, got {joints.shape}", field="joints")
    if not np.isfinite(joints).all():
        f = int(np.argwhere(~np.isfinite(joints))[0, 0])
        raise InputError("joints are not finite", frame=f, field="joints")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"must be positive, got {fps!r}", field="fps")
    return joints


def synthesize(
    joints: np.ndarray,
    fps: float,
    out_dir: str | Path,
    rig: Rig,
    settings: SynthSettings = SynthSettings(),
    name: str = "synth",
    rng: np.random.Generator | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    model: BodyModel | None = None,
    overwrite: bool = False,
) -> Path:
    """Render a motion into a sequence folder.

    Parameters
    ----------
    joints : (F, J, 3) float
        The motion: the J = 15 evaluation joints of every frame, mm, z up.
    fps:
        Its frame rate (Hz), written to ``sequence.toml``.
    out_dir:
        The sequence folder to create.
    rig:
        The V cameras (one image size), e.g. :func:`markerless.cameras.default_rig`.
    settings:
        Noise, masks and shape variation.
    name:
        The sequence's name in ``sequence.toml``.
    rng:
        The random generator; default ``numpy.random.default_rng(settings.seed)``.
    progress:
        Called as ``progress(frames_done, F)`` after every frame.
    model:
        The body model whose sizes are fitted to the subject (default: the preset
        ``settings.body``); its
        shape-only parts (the feet) are left out, as the person has its own
        (:meth:`~markerless.body.model.BodyModel.articulated`).
    overwrite:
        Replace the frames of an existing sequence in ``out_dir``.

    Returns
    -------
    Path
        ``out_dir``.

    Raises
    ------
    InputError
        Joints of the wrong shape or not finite, a bad fps.
    FileExistsError
        ``out_dir`` already holds a sequence and ``overwrite`` is False.
    """
    joints = _check_motion(joints, fps)
    rng = np.random.default_rng(settings.seed) if rng is None else rng
    out_dir = Path(out_dir)
    n_frames = len(joints)

    # The writer first: it refuses an existing sequence before any long work.
    with SequenceWriter(out_dir, rig, name, fps, overwrite=overwrite,
                        image_format=settings.image_format) as writer, \
            JointsCsvWriter(writer.groundtruth_path) as groundtruth:
        person = (load_preset(settings.body) if model is None else model).articulated()  # it gets feet of its own
        subject = fit_subject(person, joints[0])
        shape = random_shape(subject.model, rng, settings.shape_variation)
        appearance = random_appearance(rng)
        plates = make_backgrounds(rig, rng)
        gains = brightness_gains(n_frames, fps, settings.brightness_drift, rng)
        states = np.empty((n_frames, subject.model.D))
        residuals = np.empty((n_frames, len(JOINT_NAMES)))
        x = subject.state
        shot = finish_images(plates, 1.0, settings.image_noise, rng)  # drawn either way: the same images follow
        if settings.plates:
            writer.write_background(shot)
        writer.write_init_joints(joints[0], frame=0)
        for f in range(n_frames):
            x = fit_pose(subject.model, joints[f], x)
            states[f] = x
            residuals[f] = np.linalg.norm(joint_positions(subject.model, x[None])[0] - joints[f], axis=-1)
            scene = plates
            if settings.shadows:
                shaded = plates * (1.0 - shadow_maps(rig, joints[f]))[..., None]
                scene = np.rint(shaded).astype(np.uint8)
            images, masks = render_views(subject.model, x, rig, scene, appearance, shape)
            images = finish_images(images, gains[f], settings.image_noise, rng)
            if settings.masks == "noisy":
                masks = np.stack([corrupt_mask(m, rng, settings.mask_noise) for m in masks])
            writer.write_frame(f, images, None if settings.masks == "none" else masks)
            groundtruth.write(f, joints[f])
            if progress is not None:
                progress(f + 1, n_frames)

    model_out = subject.model
    np.savez(
        out_dir / STATES_FILE,
        states=states,
        dof_names=np.array(model_out.dof_names),
        joint_names=np.array(JOINT_NAMES),
        residuals_mm=residuals,
        part_names=np.array(model_out.part_names),
        lengths=np.array([p.length for p in model_out.parts]),
        offsets=model_out.offsets,
        radii=model_out.radii,
        radius_scale=shape.radius_scale,
        extra_names=np.array(EXTRA_SHAPES),
        extra_scale=shape.extra_scale,
        materials=np.array(MATERIALS),
        colours_bgr=appearance.colours,
        gains=gains,
        fps=np.float64(fps),
        seed=np.int64(settings.seed),
    )
    _write_settings(out_dir / SETTINGS_FILE, settings, n_frames, fps, name)
    return out_dir
