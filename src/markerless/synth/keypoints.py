"""Synthetic 2D keypoints: what a detector would report for known joints.

A 2D keypoint detector is wrong in three ways, and :func:`detect` imitates each,
so that triangulation (:mod:`markerless.triangulate`) and keypoint likelihoods can
be measured against joints whose truth is known::

    >>> rng = np.random.default_rng(0)
    >>> uv, conf = detect(default_rig(4), joints, rng)        # doctest: +SKIP
    >>> uv.shape, conf.shape                                   # (V, J, 2) px, (V, J)
    ((4, 15, 2), (4, 15))

1. **Noise.** Every detection is the joint's exact projection (distortion
   included) plus Gaussian noise of ``noise`` pixels per axis.
2. **Dropouts.** Each detection is missing (NaN, confidence 0) with
   probability ``dropout``, independently.
3. **Left/right swaps.** In each view, each of the six left/right pairs
   (shoulders, elbows, wrists, hips, knees, ankles) has its two labels
   exchanged with probability ``swap`` — positions and confidences together,
   so a swapped pair looks as confident as a right one, as it does in a real
   detector's output.

Confidences of the detections kept are uniform in ``[0.5, 1)`` and independent
of the noise. Every draw comes from the ``Generator`` passed in, in a fixed
order, so one seed gives the same detections bit for bit.

:func:`write_keypoints` writes such detections of a whole sequence as the
OpenPose JSON files a detector would leave in ``SEQ/keypoints/<cam>/``.
"""

from __future__ import annotations

from collections.abc import Sequence as SequenceOf
from pathlib import Path

import numpy as np

from markerless.cameras import Rig
from markerless.io.keypoints import BODY_25, KeypointLayout, joints_to_layout, write_openpose_json
from markerless.triangulate import LR_PAIRS

__all__ = ["detect", "write_keypoints"]


def detect(rig: Rig, joints: np.ndarray, rng: np.random.Generator, *, noise: float = 5.0,
           dropout: float = 0.10, swap: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Corrupted detections of known joints in every view.

    Parameters
    ----------
    rig:
        V cameras.
    joints : (J, 3) float
        The 15 joints, world mm.
    rng:
        The source of every random draw.
    noise:
        Standard deviation of the pixel noise, per axis.
    dropout:
        Probability that a detection is missing.
    swap:
        Probability that a view's left/right pair has its labels exchanged.

    Returns
    -------
    uv : (V, J, 2) float64
        Pixels; NaN where missing.
    conf : (V, J) float64
        Confidences in [0.5, 1); 0 where missing.
    """
    joints = np.asarray(joints, dtype=np.float64)
    V, J = len(rig), len(joints)
    uv = rig.project(joints) + rng.normal(0.0, noise, (V, J, 2))
    conf = rng.uniform(0.5, 1.0, (V, J))
    conf[rng.random((V, J)) < dropout] = 0.0
    exchanged = rng.random((V, len(LR_PAIRS))) < swap  # (V, 6)
    for v, g in np.argwhere(exchanged):  # a few per frame
        pair = LR_PAIRS[g]
        uv[v, pair], conf[v, pair] = uv[v, pair[::-1]], conf[v, pair[::-1]]
    uv[conf == 0] = np.nan
    return uv, conf


def write_keypoints(root: str | Path, rig: Rig, cameras: SequenceOf[str], frames: SequenceOf[int],
                    joints: np.ndarray, rng: np.random.Generator, layout: KeypointLayout = BODY_25,
                    **corruption: float) -> None:
    """Detections of known joints (:func:`detect`) written as ``root/keypoints/<cam>/`` OpenPose files.

    rig: the V cameras named ``cameras``; frames (F,) and joints (F, J, 3) world mm;
    ``corruption``: :func:`detect`'s ``noise``, ``dropout`` and ``swap``. One file per
    camera and frame, ``<cam>_<frame:012d>_keypoints.json``, one person each, in
    ``layout`` (BODY_25 has no head top: the head is missing, as from OpenPose).
    """
    folders = [Path(root) / "keypoints" / name for name in cameras]
    for folder in folders:
        folder.mkdir(parents=True, exist_ok=True)
    for f, frame_joints in zip(frames, joints):
        uv, conf = detect(rig, frame_joints, rng, **corruption)  # (V, J, 2), (V, J)
        points, confidence = joints_to_layout(layout, uv, conf)
        for v, folder in enumerate(folders):
            write_openpose_json(folder / f"{folder.name}_{int(f):012d}_keypoints.json", points[v][None],
                                confidence[v][None])
