"""A frame's 2D keypoint detections as the likelihood reads them: one person's 15 joints per view.

A user's detector (OpenPose, RTMPose, ...) writes ``keypoints/<cam>/`` beside the
videos (:mod:`markerless.io.keypoints`). Where a run asks for them
(``markerless track --keypoints``), the keypoint term of the likelihood
(:func:`markerless.likelihood.keypoint_terms`) scores each state against them.
A file may hold several people, and a view may see someone else than the
person tracked, so each view keeps **one** person (:func:`choose_person`): the
one whose joints lie nearest the previous frame's estimate projected into that
view (median over the joints both have), and none when even that one is
farther than :data:`GATE` of the estimate's height in the image away: then it
is someone else, and the view gives no keypoints that frame.

Shapes: V views, Q people, J = 15 joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from markerless.joints import JOINT_NAMES

__all__ = ["GATE", "KeypointFrame", "choose_person", "frame_keypoints", "projected_keypoints"]

GATE = 0.5
"""A view's nearest person is dropped when farther than this fraction of the estimate's image height."""


@dataclass(frozen=True)
class KeypointFrame:
    """One person's detections in every view of a frame.

    uv: (V, J, 2) px, NaN where missing; conf: (V, J) the detector's confidence, 0 where missing.
    """

    uv: NDArray[np.float64]
    conf: NDArray[np.float64]


def choose_person(uv: NDArray[np.float64], conf: NDArray[np.float64], reference: NDArray[np.float64] | None
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The one person of a view the tracked body is: ``(uv (J, 2), conf (J,))``.

    uv (Q, J, 2), conf (Q, J): the view's people; reference (J, 2) px: the previous
    estimate projected into the view, or None (at the first frame): then the most
    confident person. No person (Q = 0) or none within :data:`GATE`: all missing.
    """
    J = uv.shape[1]
    none = np.full((J, 2), np.nan), np.zeros(J)
    if len(uv) == 0:
        return none
    if reference is None:
        q = int(np.argmax(conf.sum(axis=1)))
        return uv[q], conf[q]
    dist = np.linalg.norm(uv - reference[None], axis=-1)  # (Q, J)
    dist = np.where(conf > 0, dist, np.nan)
    seen = np.isfinite(dist).any(axis=1)
    if not seen.any():
        return none
    median = np.full(len(uv), np.inf)
    median[seen] = np.nanmedian(dist[seen], axis=1)
    q = int(np.argmin(median))
    height = np.ptp(reference[:, 1])
    if not median[q] <= GATE * height:
        return none
    return uv[q], conf[q]


def frame_keypoints(detections: list, reference: NDArray[np.float64] | None) -> KeypointFrame:
    """A frame's :class:`KeypointFrame` from each view's detections.

    detections: V entries, each :class:`markerless.io.keypoints.Detections` or None
    (no file for that frame); reference: (V, J, 2) px, the previous estimate
    projected, or None.
    """
    uv, conf = [], []
    for v, det in enumerate(detections):
        if det is None:
            people = np.zeros((0, len(JOINT_NAMES), 2)), np.zeros((0, len(JOINT_NAMES)))
        else:
            people = det.joints()
        u, c = choose_person(*people, None if reference is None else reference[v])
        uv.append(u)
        conf.append(c)
    return KeypointFrame(uv=np.array(uv), conf=np.array(conf))


def projected_keypoints(rig, joints: NDArray[np.float64]) -> KeypointFrame:
    """Known 3D joints as keypoints of every view: their projections, with confidence 1.

    rig: the views' :class:`~markerless.cameras.Rig`; joints (J, 3) world mm, NaN rows
    unknown (confidence 0). A joint behind a camera is missing in that view.
    """
    joints = np.asarray(joints, np.float64)
    uv = rig.project(joints[None])[:, 0]  # (V, J, 2)
    known = np.isfinite(uv).all(axis=-1) & (rig.depth(joints[None])[:, 0] > 0)  # (V, J)
    return KeypointFrame(uv=np.where(known[..., None], uv, np.nan), conf=known.astype(np.float64))
