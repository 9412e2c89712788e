"""2D keypoints from a detector: OpenPose JSON files in, the 15 joints out.

Many users run a 2D keypoint detector (OpenPose, RTMPose/MMPose, AlphaPose) on
their videos before anything else, and Pose2Sim writes its detections in
OpenPose's format whichever detector it ran. A sequence folder may hold them
(DESIGN.md §4)::

    SEQ/keypoints/<cam>/cam01_000000000012_keypoints.json   # frame 12 of camera <cam>

one JSON file per frame and camera, the frame number being the **last number in
the file name** (OpenPose writes ``<video>_000000000012_keypoints.json``,
Pose2Sim ``<trial>_cam01.00012.json``). A frame with no file simply has no
detections. Each file is OpenPose's ``--write_json`` output::

    {"version": 1.3,
     "people": [{"pose_keypoints_2d": [x0, y0, c0, x1, y1, c1, ...], ...}, ...]}

one entry per detected person, ``x, y`` in pixels of the camera's image (origin
at the top-left pixel, as DESIGN.md §2; OpenPose's default ``--keypoint_scale
0``), ``c`` the detector's confidence; a keypoint the detector did not find is
written ``0, 0, 0``. Only ``pose_keypoints_2d`` is read; the face, hand and 3D
arrays are ignored.

Reading a file::

    >>> det = read_openpose_json("cam01_000000000012_keypoints.json")  # doctest: +SKIP
    >>> det.layout.name, det.points.shape, det.confidence.shape           # (Q, B, 2), (Q, B)
    ('BODY_25', (1, 25, 2), (1, 25))
    >>> uv, conf = det.joints()                                          # (Q, J, 2), (Q, J)

Q is the number of people in the image, B the number of keypoints of the
detector's layout. Missing keypoints are NaN in ``points`` and 0 in
``confidence``, always both.

Layouts
-------
The layout is told by the number of keypoints per person (25, 17, 26 or 18), or
given by name (a name is checked against the count). The keypoint orders are
those the detectors document:

- **BODY_25** (OpenPose's default): ``Nose, Neck, RShoulder, RElbow, RWrist,
  LShoulder, LElbow, LWrist, MidHip, RHip, RKnee, RAnkle, LHip, LKnee, LAnkle,
  REye, LEye, REar, LEar, LBigToe, LSmallToe, LHeel, RBigToe, RSmallToe, RHeel``
  (OpenPose ``doc/02_output.md``, ``POSE_BODY_25_BODY_PARTS``).
- **COCO_17** (MMPose/RTMPose COCO models, YOLO-pose, AlphaPose's COCO):
  ``nose, left_eye, right_eye, left_ear, right_ear, left_shoulder,
  right_shoulder, left_elbow, right_elbow, left_wrist, right_wrist, left_hip,
  right_hip, left_knee, right_knee, left_ankle, right_ankle`` (MMPose
  ``configs/_base_/datasets/coco.py``).
- **HALPE_26** (AlphaPose; Pose2Sim's default with RTMPose): the 17 COCO
  keypoints, then ``Head, Neck, Hip, LBigToe, RBigToe, LSmallToe, RSmallToe,
  LHeel, RHeel`` (Halpe-FullBody ``README.md``; MMPose
  ``configs/_base_/datasets/halpe26.py``).
- **COCO_18** (OpenPose's older COCO model): ``Nose, Neck, RShoulder, RElbow,
  RWrist, LShoulder, LElbow, LWrist, RHip, RKnee, RAnkle, LHip, LKnee, LAnkle,
  REye, LEye, REar, LEar`` (OpenPose ``doc/output.md``, ``POSE_COCO_BODY_PARTS``).

From a layout to the 15 joints
------------------------------
The 15 joints (DESIGN.md §3) are joint centres, except ``pelvis`` (the midpoint
of the two hip-joint centres), ``neck`` (the base of the neck) and ``head`` (the
*top* of the head). Each joint is read from the first rule of its row whose
keypoints were all detected; a midpoint's confidence is the lower of its two.

=============  ====================  ====================  ====================  ====================
joint          BODY_25               COCO_17               HALPE_26              COCO_18
=============  ====================  ====================  ====================  ====================
pelvis         mid(RHip, LHip),      mid(left_hip,         mid(LHip, RHip),      mid(RHip, LHip)
               else MidHip           right_hip)            else Hip
neck           Neck, else            mid(left_shoulder,    Neck, else            Neck, else
               mid(RShoulder,        right_shoulder)       mid(LShoulder,        mid(RShoulder,
               LShoulder)                                  RShoulder)            LShoulder)
head           missing               missing               Head                  missing
l_shoulder ..  LShoulder, LElbow,    left_shoulder, ...    LShoulder, ...        LShoulder, ...
r_ankle        ... RAnkle            right_ankle           RAnkle                RAnkle
=============  ====================  ====================  ====================  ====================

Reasons. The hips' midpoint *is* the pelvis of DESIGN.md §3, so it comes first
wherever both hips are seen; BODY_25's MidHip and Halpe's Hip stand in when one
hip is missing. The midpoint of two image points is the image of the 3D
midpoint up to perspective, a fraction of a pixel for points 20 cm apart seen
from 3 m. COCO_17 has no neck: the shoulders' midpoint is the standard
stand-in (OpenPose's own Neck is trained on it); it lies a few centimetres below
the base of the neck, which the body fit absorbs. Only Halpe marks the top of
the head (its ``Head``, above the nose, as the Halpe illustration shows);
eyes, ears and nose are *not* the top of the head and nothing is invented from
them: ``head`` stays missing (NaN, confidence 0), and
:func:`markerless.body.fit.fit_subject` leaves it out.

Detectors' hip keypoints sit near, not exactly on, the hip-joint centres (they
are annotated on the body's outline); expect the hips, and therefore the
pelvis, to be the least exact joints.

References
----------
- Z. Cao, G. Hidalgo, T. Simon, S.-E. Wei and Y. Sheikh, "OpenPose: realtime
  multi-person 2D pose estimation using part affinity fields", *IEEE TPAMI*
  43(1), 2021; output format: ``doc/02_output.md`` of
  https://github.com/CMU-Perceptual-Computing-Lab/openpose
- T.-Y. Lin et al., "Microsoft COCO: common objects in context", *ECCV* 2014
  (the 17 keypoints); MMPose, https://github.com/open-mmlab/mmpose
- H.-S. Fang et al., "AlphaPose: whole-body regional multi-person pose
  estimation and tracking in real-time", *IEEE TPAMI* 45(6), 2023; Halpe-FullBody,
  https://github.com/Fang-Haoshu/Halpe-FullBody
- D. Pagnon, M. Domalain and L. Reveret, "Pose2Sim: an open-source Python
  package for multiview markerless kinematics", *JOSS* 7(77), 2022.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from markerless.errors import InputError, show_value
from markerless.joints import JOINT_NAMES

__all__ = [
    "BODY_25",
    "COCO_17",
    "COCO_18",
    "Detections",
    "HALPE_26",
    "KeypointLayout",
    "LAYOUTS",
    "frame_number",
    "joints_to_layout",
    "keypoint_files",
    "layout_for",
    "layout_to_joints",
    "named_layout",
    "read_openpose_json",
    "write_openpose_json",
]


@dataclass(frozen=True, eq=False)
class KeypointLayout:
    """A detector's keypoint order and how it maps onto the 15 joints.

    Attributes
    ----------
    name:
        E.g. ``"BODY_25"``.
    keypoints:
        The B keypoint names, in file order.
    rules:
        Per joint J (``JOINT_NAMES`` order), the alternatives tried in turn:
        each a tuple of keypoint indices whose mean is the joint (one index: the
        keypoint itself; two: their midpoint). An empty tuple of alternatives:
        the layout cannot give that joint.
    """

    name: str
    keypoints: tuple[str, ...]
    rules: tuple[tuple[tuple[int, ...], ...], ...]

    @property
    def size(self) -> int:
        """B, the number of keypoints per person."""
        return len(self.keypoints)

    def __repr__(self) -> str:
        return f"KeypointLayout({self.name!r}, {self.size} keypoints)"


def _layout(name: str, keypoints: str, rules: Mapping[str, tuple[tuple[str, ...], ...] | str]
            ) -> KeypointLayout:
    """Build a layout from names; ``rules[joint]`` is a keypoint name or a tuple of alternatives."""
    names = tuple(keypoints.split())
    index = {n: b for b, n in enumerate(names)}
    table = []
    for joint in JOINT_NAMES:
        alternatives = rules.get(joint, ())
        if isinstance(alternatives, str):
            alternatives = ((alternatives,),)
        table.append(tuple(tuple(index[k] for k in alt) for alt in alternatives))
    return KeypointLayout(name, names, tuple(table))


def _limbs(style: str) -> dict[str, str]:
    """The twelve limb joints, which every layout names directly."""
    limbs = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")
    if style == "coco":  # left_shoulder, right_knee, ...
        return {f"{s[0]}_{limb}": f"{side}_{limb}" for s, side in (("l", "left"), ("r", "right"))
                for limb in limbs}
    return {f"{s.lower()}_{limb}": f"{s}{limb.capitalize()}" for s in "LR" for limb in limbs}


BODY_25 = _layout(
    "BODY_25",
    "Nose Neck RShoulder RElbow RWrist LShoulder LElbow LWrist MidHip RHip RKnee RAnkle "
    "LHip LKnee LAnkle REye LEye REar LEar LBigToe LSmallToe LHeel RBigToe RSmallToe RHeel",
    {"pelvis": (("RHip", "LHip"), ("MidHip",)),
     "neck": (("Neck",), ("RShoulder", "LShoulder")),
     **_limbs("openpose")},
)
"""OpenPose BODY_25 (25 keypoints)."""

COCO_17 = _layout(
    "COCO_17",
    "nose left_eye right_eye left_ear right_ear left_shoulder right_shoulder left_elbow "
    "right_elbow left_wrist right_wrist left_hip right_hip left_knee right_knee left_ankle "
    "right_ankle",
    {"pelvis": (("left_hip", "right_hip"),),
     "neck": (("left_shoulder", "right_shoulder"),),
     **_limbs("coco")},
)
"""COCO's 17 keypoints (MMPose/RTMPose, YOLO-pose, AlphaPose COCO)."""

HALPE_26 = _layout(
    "HALPE_26",
    "Nose LEye REye LEar REar LShoulder RShoulder LElbow RElbow LWrist RWrist LHip RHip "
    "LKnee RKnee LAnkle RAnkle Head Neck Hip LBigToe RBigToe LSmallToe RSmallToe LHeel RHeel",
    {"pelvis": (("LHip", "RHip"), ("Hip",)),
     "neck": (("Neck",), ("LShoulder", "RShoulder")),
     "head": "Head",
     **_limbs("openpose")},
)
"""Halpe's 26 body keypoints (AlphaPose, RTMPose via Pose2Sim)."""

COCO_18 = _layout(
    "COCO_18",
    "Nose Neck RShoulder RElbow RWrist LShoulder LElbow LWrist RHip RKnee RAnkle LHip LKnee "
    "LAnkle REye LEye REar LEar",
    {"pelvis": (("RHip", "LHip"),),
     "neck": (("Neck",), ("RShoulder", "LShoulder")),
     **_limbs("openpose")},
)
"""OpenPose's COCO model (18 keypoints)."""

LAYOUTS: dict[str, KeypointLayout] = {lay.name: lay for lay in (BODY_25, COCO_17, HALPE_26, COCO_18)}
"""The known layouts by name; :func:`layout_for` tells them apart by their sizes."""

_BY_SIZE = {lay.size: lay for lay in LAYOUTS.values()}


def named_layout(layout: str | KeypointLayout | None, *, path: Path | None = None
                 ) -> KeypointLayout | None:
    """A layout given by name (any case) or as itself; None stays None."""
    if layout is None or isinstance(layout, KeypointLayout):
        return layout
    if not isinstance(layout, str) or layout.upper() not in LAYOUTS:
        raise InputError(f"unknown keypoint layout {layout!r}; known: {sorted(LAYOUTS)}",
                         path=path, field="layout")
    return LAYOUTS[layout.upper()]


def layout_for(layout: str | KeypointLayout | None, size: int, *, path: Path | None = None,
               field: str | None = None) -> KeypointLayout:
    """The layout of ``size`` keypoints per person: the one named, or the one of that size.

    Raises
    ------
    InputError
        Unknown name, no layout of that size, or a named layout of another size.
    """
    named = named_layout(layout, path=path)
    if named is None:
        if size not in _BY_SIZE:
            raise InputError(
                f"{size} keypoints per person fits no known layout "
                f"({', '.join(f'{lay.name}: {lay.size}' for lay in LAYOUTS.values())})",
                path=path, field=field)
        return _BY_SIZE[size]
    if named.size != size:
        raise InputError(f"{size} keypoints per person, but layout {named.name} has "
                         f"{named.size}", path=path, field=field)
    return named


# --------------------------------------------------------------------------- mapping


def layout_to_joints(layout: KeypointLayout, points: np.ndarray, confidence: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The 15 joints from a layout's keypoints (table in the module docstring).

    Parameters
    ----------
    layout:
        The keypoints' layout.
    points : (..., B, 2) float
        Pixels; NaN where missing.
    confidence : (..., B) float
        0 where missing.

    Returns
    -------
    uv : (..., J, 2) float64
        The J = 15 joints in pixels; NaN where the layout lacks a joint or its
        keypoints were not detected.
    conf : (..., J) float64
        Their confidences (a midpoint's is the lower of its two); 0 where missing.
    """
    points = np.asarray(points, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    found = confidence > 0  # (..., B)
    uv = np.full(points.shape[:-2] + (len(JOINT_NAMES), 2), np.nan)
    conf = np.zeros(points.shape[:-2] + (len(JOINT_NAMES),))
    for j, alternatives in enumerate(layout.rules):  # 15 joints, each a handful of rules
        todo = np.ones(points.shape[:-2], dtype=bool)
        for sources in alternatives:
            use = todo & found[..., list(sources)].all(axis=-1)
            uv[use, j] = points[use][:, list(sources)].mean(axis=-2)
            conf[use, j] = confidence[use][:, list(sources)].min(axis=-1)
            todo &= ~use
    return uv, conf


def joints_to_layout(layout: KeypointLayout, uv: np.ndarray, conf: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """A layout's keypoints from the 15 joints: the inverse of :func:`layout_to_joints`.

    Every keypoint that some rule reads alone (e.g. BODY_25's ``MidHip`` for the
    pelvis, ``Neck`` for the neck) gets its joint; keypoints of no joint (nose,
    eyes, toes) are left missing. For making test files and for converting
    joints to a detector's format.

    Parameters
    ----------
    layout:
        The target layout.
    uv : (..., J, 2) float
        The 15 joints in pixels; NaN where missing.
    conf : (..., J) float
        Their confidences; 0 where missing.

    Returns
    -------
    points : (..., B, 2) float64
        NaN where missing.
    confidence : (..., B) float64
        0 where missing.
    """
    uv = np.asarray(uv, dtype=np.float64)
    conf = np.asarray(conf, dtype=np.float64)
    points = np.full(uv.shape[:-2] + (layout.size, 2), np.nan)
    confidence = np.zeros(uv.shape[:-2] + (layout.size,))
    for j, alternatives in enumerate(layout.rules):
        for sources in alternatives:
            if len(sources) == 1:
                points[..., sources[0], :] = uv[..., j, :]
                confidence[..., sources[0]] = conf[..., j]
    missing = ~(confidence > 0) | ~np.isfinite(points).all(axis=-1)
    points[missing] = np.nan
    confidence[missing] = 0.0
    return points, confidence


# --------------------------------------------------------------------------- one file


@dataclass(frozen=True, eq=False)
class Detections:
    """The people a detector found in one image.

    Attributes
    ----------
    layout:
        Their keypoints' layout; None for a file without people read without
        naming a layout (nothing tells it then).
    points : (Q, B, 2) float64
        Q people × B keypoints, pixels; NaN where missing.
    confidence : (Q, B) float64
        0 where missing (and only there).
    path:
        The file read, if any.
    """

    layout: KeypointLayout | None
    points: np.ndarray
    confidence: np.ndarray
    path: Path | None = None

    @property
    def n_people(self) -> int:
        """Q."""
        return len(self.points)

    def joints(self) -> tuple[np.ndarray, np.ndarray]:
        """The 15 joints of every person: ``uv (Q, J, 2)`` pixels and ``conf (Q, J)``."""
        if self.layout is None:  # Q = 0
            return np.zeros((0, len(JOINT_NAMES), 2)), np.zeros((0, len(JOINT_NAMES)))
        return layout_to_joints(self.layout, self.points, self.confidence)


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _parse_person(values: object, path: Path, where: str) -> np.ndarray:
    """One person's ``pose_keypoints_2d`` as a (B, 3) array, validated."""
    if not isinstance(values, list):
        raise InputError(f"expected a list of numbers, got {show_value(values)}",
                         path=path, field=where)
    if len(values) % 3:
        raise InputError(f"{len(values)} numbers is not a whole number of (x, y, c) triples",
                         path=path, field=where)
    for i, x in enumerate(values):
        if not _is_number(x):
            raise InputError(f"item {i} is {show_value(x)}, not a number", path=path, field=where)
    try:
        table = np.array(values, dtype=np.float64).reshape(-1, 3)  # (B, 3)
    except OverflowError:  # an integer beyond the float range
        raise InputError("a number is too large", path=path, field=where) from None
    c = table[:, 2]
    bad = ~np.isfinite(c) | (c < 0)
    if bad.any():
        b = int(np.flatnonzero(bad)[0])
        raise InputError(f"keypoint {b}: confidence {c[b]!r} is not a finite number >= 0",
                         path=path, field=where)
    bad = (c > 0) & ~np.isfinite(table[:, :2]).all(axis=1)
    if bad.any():
        b = int(np.flatnonzero(bad)[0])
        raise InputError(f"keypoint {b}: position {table[b, :2].tolist()} is not finite",
                         path=path, field=where)
    return table


def read_openpose_json(path: str | Path, layout: str | KeypointLayout | None = None
                       ) -> Detections:
    """Read one OpenPose JSON file (``{"people": [{"pose_keypoints_2d": [...]}, ...]}``).

    Parameters
    ----------
    path:
        The file.
    layout:
        A layout or its name (``"BODY_25"``, ``"COCO_17"``, ``"HALPE_26"``,
        ``"COCO_18"``); by default told by the number of keypoints per person.

    Returns
    -------
    Detections
        ``points (Q, B, 2)`` and ``confidence (Q, B)``; Q = 0 for an image
        without people (whose ``layout`` is then the one named, or None). A
        keypoint with confidence 0 is missing (NaN).

    Raises
    ------
    InputError
        Not JSON, no ``people`` list, a person without ``pose_keypoints_2d``,
        a non-number, a count that is not a multiple of 3 or fits no layout,
        people of different sizes, a negative or non-finite confidence, a
        non-finite position. The message names the file and the field.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the file ({exc})", path=path) from None
    except ValueError as exc:  # json.JSONDecodeError, a huge integer
        raise InputError(f"not valid JSON ({exc})", path=path) from None
    if not isinstance(doc, dict) or "people" not in doc:
        raise InputError('not an OpenPose keypoint file: no "people" list', path=path,
                         field="people")
    people = doc["people"]
    if not isinstance(people, list):
        raise InputError(f"expected a list, got {show_value(people)}", path=path, field="people")
    tables = []
    for q, person in enumerate(people):
        where = f"people[{q}].pose_keypoints_2d"
        if not isinstance(person, dict) or "pose_keypoints_2d" not in person:
            raise InputError("missing", path=path, field=where)
        table = _parse_person(person["pose_keypoints_2d"], path, where)
        if tables and len(table) != len(tables[0]):
            raise InputError(f"{len(table)} keypoints, but people[0] has {len(tables[0])}",
                             path=path, field=where)
        tables.append(table)
    if tables:
        lay = layout_for(layout, len(tables[0]), path=path, field="people[0].pose_keypoints_2d")
        table = np.stack(tables)  # (Q, B, 3)
    else:  # no one in this image: nothing tells the layout
        lay = named_layout(layout, path=path)
        table = np.zeros((0, 0 if lay is None else lay.size, 3))
    points = table[..., :2].copy()
    confidence = table[..., 2].copy()
    points[~(confidence > 0)] = np.nan
    return Detections(lay, points, confidence, path)


def write_openpose_json(path: str | Path, points: np.ndarray, confidence: np.ndarray) -> None:
    """Write one image's detections as an OpenPose JSON file (version 1.3).

    Parameters
    ----------
    path:
        The file to write.
    points : (Q, B, 2) float
        Q people × B keypoints (B of a known layout), pixels; NaN where missing.
    confidence : (Q, B) float
        0 where missing. A missing keypoint is written ``0, 0, 0``, as OpenPose does.

    Floats are written in full (``repr``), so :func:`read_openpose_json` gives
    back the same arrays bit for bit.
    """
    points = np.asarray(points, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    if points.ndim != 3 or points.shape[-1] != 2 or confidence.shape != points.shape[:2]:
        raise ValueError(f"expected points (Q, B, 2) and confidence (Q, B), got "
                         f"{points.shape} and {confidence.shape}")
    layout_for(None, points.shape[1])  # refuse a size no reader would recognise
    missing = ~(confidence > 0) | ~np.isfinite(points).all(axis=-1)
    table = np.concatenate([points, confidence[..., None]], axis=-1)  # (Q, B, 3)
    table[missing] = 0.0
    people = [{"person_id": [-1], "pose_keypoints_2d": person.reshape(-1).tolist(),
               "face_keypoints_2d": [], "hand_left_keypoints_2d": [],
               "hand_right_keypoints_2d": [], "pose_keypoints_3d": [], "face_keypoints_3d": [],
               "hand_left_keypoints_3d": [], "hand_right_keypoints_3d": []}
              for person in table]
    Path(path).write_text(json.dumps({"version": 1.3, "people": people}), encoding="utf-8")


# --------------------------------------------------------------------------- a folder of files

_NUMBER = re.compile(r"\d+")


def frame_number(path: str | Path) -> int:
    """The frame of a keypoint file: the last number in its name (before ``.json``).

    ``cam01_000000000012_keypoints.json`` -> 12, ``trial_cam01.00012.json`` -> 12.

    Raises
    ------
    InputError
        The name holds no number.
    """
    path = Path(path)
    numbers = _NUMBER.findall(path.name[: -len(path.suffix)] if path.suffix else path.name)
    if not numbers:
        raise InputError("the file name holds no frame number", path=path)
    return int(numbers[-1])


def keypoint_files(folder: str | Path, camera: str | None = None) -> dict[int, Path]:
    """Index a camera's keypoint folder: frame -> JSON file, in frame order.

    Frames without a file are absent. Files not ending in ``.json`` are ignored.

    Raises
    ------
    InputError
        The folder holds no JSON file, a JSON file's name holds no number, or
        two files give the same frame (both named).
    """
    folder = Path(folder)
    files: dict[int, Path] = {}
    for entry in sorted(folder.iterdir()):
        if entry.suffix.lower() != ".json" or not entry.is_file():
            continue
        f = frame_number(entry)
        if f in files:
            raise InputError(f"frame {f} has two files: {files[f].name} and {entry.name}",
                             path=folder, camera=camera, frame=f)
        files[f] = entry
    if not files:
        raise InputError("folder holds no keypoint files (*.json)", path=folder, camera=camera)
    return dict(sorted(files.items()))

