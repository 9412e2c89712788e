"""Fitting the body model to 3D joints: subject sizes and poses.

:func:`fit_subject` finds, from the 15 joints of one frame (``init_joints.csv``),
the subject's segment lengths and joint offsets together with the pose, by bounded
non-linear least squares (``scipy.optimize.least_squares``, trust-region
reflective, joint limits as bounds). Left and right parts share their sizes
(``mirror`` in the preset). Radii are scaled with the body's size.

:func:`fit_subject_frames` takes the sizes from several frames, as the median of
each frame's fit: the first pose triangulated from 2D keypoints is noisy, and a
run's next frames are at hand.

:func:`fit_pose` / :func:`fit_poses` fit only the pose, sizes fixed, frame after
frame with a warm start; they map a motion's joints onto the model's states.

Both minimise Σ_j ||FK(x)_j − y_j||² plus a small ridge on the rotations that the
joints do not determine (e.g. the twist of a straight arm), so that those stay
near zero instead of drifting.

Missing joints. A joint given as NaN (all three coordinates) is left out of the
sum: 2D keypoints triangulated from a detector may lack one (BODY_25 and COCO
have no top of the head; a joint seen by fewer than two cameras cannot be
triangulated). What the remaining joints do not determine keeps its starting
value: a missing head leaves the neck-to-head length at the preset's and the
head's rotations near zero (the ridge); a missing wrist leaves the forearm's
length at the preset's. The pelvis or both hips must be present (they place the
body), and both hips or both shoulders (they turn it). Joints that are present
count exactly as before: with every joint given, the results are bit for bit
those of a fit that knows nothing of missing joints. Infinite coordinates, or a
joint with only some coordinates NaN, are errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from markerless.body.kinematics import batched_jacobian, joint_positions
from markerless.body.model import BodyModel
from markerless.errors import InputError
from markerless.joints import JOINT_INDEX

OFFSET_REACH = 120.0
"""How far (mm) a subject fit may move a joint offset (shoulders, hips) from the preset's."""

RIDGE = 20.0
"""Weight (mm per radian) pulling rotations towards zero; small next to joint errors."""


@dataclass(frozen=True)
class FitResult:
    """A fitted model and state, and the joint residuals left over."""

    model: BodyModel
    state: np.ndarray  # (D,)
    residuals: np.ndarray  # (J,) distance per joint, mm; NaN for a missing joint

    @property
    def mean_residual(self) -> float:
        """Mean over the joints given."""
        return float(np.nanmean(self.residuals))


def initial_state(model: BodyModel, joints: np.ndarray) -> np.ndarray:
    """A starting state from 15 joints (J, 3): root at the pelvis, facing as the hips say.

    A missing (NaN) pelvis is taken as the midpoint of the hips; missing hips
    turn the body as the shoulders do.
    """
    x = model.rest_state()
    pelvis = joints[JOINT_INDEX["pelvis"]]
    if np.isnan(pelvis).any():
        pelvis = 0.5 * (joints[JOINT_INDEX["l_hip"]] + joints[JOINT_INDEX["r_hip"]])
    left = joints[JOINT_INDEX["l_hip"]] - joints[JOINT_INDEX["r_hip"]]
    if np.isnan(left).any():
        left = joints[JOINT_INDEX["l_shoulder"]] - joints[JOINT_INDEX["r_shoulder"]]
    # The body's +y (left) axis turned by the yaw ψ is (-sin ψ, cos ψ, 0).
    yaw = np.arctan2(-left[0], left[1])
    for name, value in (("root_tx", pelvis[0]), ("root_ty", pelvis[1]), ("root_tz", pelvis[2]), ("root_yaw", yaw)):
        x[model.dof_index(name)] = value
    return model.clip(x)


def _check_joints(joints: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate joints (..., J, 3); returns them with NaN rows zeroed, and weights (..., J, 1).

    The weights are 1 for a present joint and 0 for a missing (all-NaN) one.
    """
    from markerless.joints import JOINT_NAMES

    joints = np.asarray(joints, dtype=float)
    if joints.shape[-2:] != (15, 3):
        raise InputError(f"expected 15 joints × 3 coordinates, got shape {joints.shape}", field=what)
    missing = np.isnan(joints).all(axis=-1)
    bad = ~np.isfinite(joints).all(axis=-1) & ~missing
    if bad.any():
        names = sorted({JOINT_NAMES[j] for j in np.argwhere(bad)[:, -1]})
        raise InputError(f"joints {names} are not finite (a missing joint is NaN in all "
                         f"three coordinates)", field=what)
    hips = missing[..., [JOINT_INDEX["l_hip"], JOINT_INDEX["r_hip"]]].any(axis=-1)
    shoulders = missing[..., [JOINT_INDEX["l_shoulder"], JOINT_INDEX["r_shoulder"]]].any(axis=-1)
    if (missing[..., JOINT_INDEX["pelvis"]] & hips).any():
        raise InputError("the pelvis and a hip are missing: nothing places the body", field=what)
    if (hips & shoulders).any():
        raise InputError("a hip and a shoulder are missing: nothing turns the body", field=what)
    if missing.any():
        joints = np.where(missing[..., None], 0.0, joints)
    return joints, (~missing)[..., None].astype(float)


def _pose_residuals(model: BodyModel, states: np.ndarray, joints: np.ndarray, rot: np.ndarray,
                    weights: np.ndarray) -> np.ndarray:
    """Residual vectors of a batch of states (N, D) against joints (J, 3) -> (N, 3J + R).

    ``weights (J, 1)``: 1 for a present joint, 0 for a missing one (a product
    by 1.0 is exact, so present joints' residuals are unchanged).
    """
    diff = ((joint_positions(model, states) - joints) * weights).reshape(len(states), -1)
    return np.concatenate([diff, states[:, rot] * RIDGE], axis=1)


def fit_pose(model: BodyModel, joints: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
    """The state whose joints best match ``joints`` (J, 3), sizes fixed -> (D,)."""
    given = np.asarray(joints, dtype=float)
    joints, weights = _check_joints(given, "joints")
    x0 = initial_state(model, given) if x0 is None else model.clip(np.asarray(x0, float))
    rot = np.flatnonzero(model.is_rotation)
    rot = rot[np.isfinite(model.lower[rot]) & np.isfinite(model.upper[rot])]
    step = np.where(model.is_rotation, 1e-6, 1e-4)

    def fun(X):
        return _pose_residuals(model, X, joints, rot, weights)

    lo, hi = model.lower, model.upper
    x0 = np.clip(x0, lo + 1e-9 * (hi > lo), hi - 1e-9 * (hi > lo))
    res = least_squares(
        lambda x: fun(x[None])[0],
        x0,
        jac=lambda x: batched_jacobian(fun, x, step),
        bounds=(lo, hi),
        method="trf",
        x_scale=np.where(model.is_rotation, 1.0, 100.0),
        max_nfev=200,
    )
    return model.clip(res.x)


def fit_poses(model: BodyModel, joints: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
    """Fit every frame of a motion, warm-starting from the previous frame.

    joints (F, J, 3) -> states (F, D). The yaw is unwrapped through the warm start,
    so a person walking in circles keeps turning without a jump. Missing (NaN)
    joints are left out, frame by frame.
    """
    joints = np.asarray(joints, dtype=float)
    _check_joints(joints, "joints")
    states = np.empty((len(joints), model.D))
    x = x0
    for f in range(len(joints)):
        x = fit_pose(model, joints[f], x)
        states[f] = x
    return states


# --- subject sizes ------------------------------------------------------------


def _observed_tips(model: BodyModel) -> set[int]:
    """Parts whose distal end an evaluation joint pins: a joint at the tip, or at the origin
    of a child attached there (the elbow, at the forearm's origin, is the upper arm's tip)."""
    at_origin = {k for k, tip in zip(model.joint_parts, model.joint_at_tip) if not tip}
    observed = {k for k, tip in zip(model.joint_parts, model.joint_at_tip) if tip}
    observed |= {p.parent for k, p in enumerate(model.parts) if p.offset is None and k in at_origin}
    return observed


def length_groups(model: BodyModel) -> np.ndarray:
    """``(K,)`` int: the part whose length each part's length follows (itself if none).

    Parts joined tip to tip with no evaluation joint between them (the spine model's
    pelvis, abdomen and chest) cannot be told apart by the 15 joints: only their sum
    is seen. Such a chain is scaled as one, each part keeping its share of the
    preset's length; the group is named by its first part.
    """
    observed = _observed_tips(model)
    group = np.arange(model.K)
    for k, part in enumerate(model.parts):
        if part.offset is None and part.parent not in observed and part.parent >= 0:
            group[k] = group[part.parent]
    return group


def _size_layout(model: BodyModel) -> tuple[list[tuple[int, str, int]], np.ndarray]:
    """Which sizes are free: (part, "length" | "offset", component) and their defaults.

    A length is free where a joint pins the part's tip or a chain of unpinned parts
    leads to one (:func:`length_groups`: one free length per chain, its first part's).
    """
    group = length_groups(model)
    used_tips = {k for k, tip in zip(model.joint_parts, model.joint_at_tip) if tip}
    used_tips |= {p.parent for p in model.parts if p.offset is None}
    used_tips = {int(group[k]) for k in used_tips}
    layout, values = [], []
    for k, part in enumerate(model.parts):
        if part.mirror >= 0:
            continue
        if k in used_tips:
            layout.append((k, "length", 0))
            values.append(part.length)
        if part.offset is not None and part.parent >= 0:
            for c in range(3):
                layout.append((k, "offset", c))
                values.append(part.offset[c])
    return layout, np.asarray(values)


def _apply_sizes(model: BodyModel, layout, sizes: np.ndarray, radius_scale: float = 1.0) -> BodyModel:
    preset = np.array([p.length for p in model.parts])
    lengths = preset.copy()
    offsets = model.offsets.copy()
    for (k, what, c), v in zip(layout, sizes):
        if what == "length":
            lengths[k] = v
        else:
            offsets[k, c] = v
    group = length_groups(model)
    lengths = np.where(group == np.arange(model.K), lengths, preset * lengths[group] / preset[group])
    for k, part in enumerate(model.parts):
        if part.mirror >= 0:
            lengths[k] = lengths[part.mirror]
            offsets[k] = offsets[part.mirror] * (1.0, -1.0, 1.0)
    return model.with_sizes(lengths=lengths, offsets=offsets, radius_scale=radius_scale)


def fit_subject(model: BodyModel, joints: np.ndarray) -> FitResult:
    """Fit the subject's sizes and pose to the 15 joints (J, 3) of one frame.

    Segment lengths and the offsets of the shoulders and hips are free (left and
    right shared); the pose is bounded by the joint limits. The radii are scaled
    by the ratio of the fitted to the preset's limb lengths.

    Missing joints (NaN) are left out (module docstring); their residuals are NaN.

    Returns a :class:`FitResult` with the subject's model, the state and the
    per-joint residuals in mm.
    """
    given = np.asarray(joints, dtype=float)
    joints, weights = _check_joints(given, "init_joints")
    layout, s0 = _size_layout(model)
    x0 = initial_state(model, given)
    D = model.D
    rot = np.flatnonzero(model.is_rotation & np.isfinite(model.lower) & np.isfinite(model.upper))

    def residual(z):
        m = _apply_sizes(model, layout, z[D:])
        return _pose_residuals(m, z[None, :D], joints, rot, weights)[0]

    lengths_free = np.array([what == "length" for _, what, _ in layout])
    # Lengths within half and one and a half times the preset's; offsets within
    # OFFSET_REACH mm of it or half its size, whichever is more (joint definitions
    # differ between sources: CMU's pelvis sits 100 mm above the hip centres, a
    # HumanEva-style one between them).
    reach = np.maximum(0.5 * np.abs(s0), OFFSET_REACH)
    lo = np.concatenate([model.lower, np.where(lengths_free, np.maximum(0.35 * s0, 20.0), s0 - reach)])
    hi = np.concatenate([model.upper, np.where(lengths_free, 1.5 * s0, s0 + reach)])
    z0 = np.clip(np.concatenate([x0, s0]), lo + 1e-6, hi - 1e-6)
    # Sizes that no given joint depends on (the head's length without the head)
    # keep their preset values: nothing would hold them, and the solver would
    # push them to a bound.
    free = np.ones(len(z0), dtype=bool)
    free[D:] = _sizes_seen(model, layout, z0[D:], x0, weights[:, 0] > 0)
    x_scale = np.concatenate([np.where(model.is_rotation, 1.0, 100.0), np.full(len(s0), 100.0)])

    def free_residual(zf):
        z = z0.copy()
        z[free] = zf
        return residual(z)

    best = None
    # A few starts for the arms and legs (bent or straight) guard against local minima.
    for start in _starts(model, z0, D):
        res = least_squares(free_residual, np.clip(start, lo + 1e-6, hi - 1e-6)[free],
                            bounds=(lo[free], hi[free]), x_scale=x_scale[free], max_nfev=400)
        if best is None or res.cost < best.cost:
            best = res
    z = z0.copy()
    z[free] = best.x
    preset_len = sum(model.parts[k].length for k, what, _ in layout if what == "length")
    fitted_len = sum(v for (k, what, _), v in zip(layout, z[D:]) if what == "length")
    subject = _apply_sizes(model, layout, z[D:], radius_scale=fitted_len / preset_len)
    state = subject.clip(z[:D])
    err = np.linalg.norm(joint_positions(subject, state[None])[0] - given, axis=-1)
    return FitResult(model=subject, state=state, residuals=err)


def fit_subject_frames(model: BodyModel, joints: np.ndarray) -> FitResult:
    """Fit the subject's sizes to several frames of joints (F, J, 3), and its pose to the first.

    Each frame is fitted alone (:func:`fit_subject`); a size is the median of its
    values over the frames whose joints it moves, so that the noise of one frame's
    joints (2D keypoints, triangulated) and a frame of wrong detections move it
    little; a frame that :func:`fit_subject` refuses (a hip and a shoulder missing)
    is left out. The pose is then fitted to frame 0's joints with those sizes
    (:func:`fit_pose`), and the residuals are frame 0's. One frame is
    :func:`fit_subject`'s result, bit for bit.
    """
    joints = np.asarray(joints, dtype=float)
    if joints.ndim != 3:
        raise InputError(f"expected frames × 15 joints × 3 coordinates, got shape {joints.shape}", field="joints")
    first = fit_subject(model, joints[0])
    if len(joints) == 1:
        return first
    layout, s0 = _size_layout(model)
    rows = []  # (frames, S): each frame's sizes, NaN where its joints leave a size free
    for f, frame in enumerate(joints):
        try:
            fit = first if f == 0 else fit_subject(model, frame)
        except InputError:
            continue
        seen = _sizes_seen(model, layout, s0, initial_state(model, frame), ~np.isnan(frame).all(axis=-1))
        sizes = np.array([fit.model.parts[k].length if what == "length" else fit.model.offsets[k, c]
                          for k, what, c in layout])
        rows.append(np.where(seen, sizes, np.nan))
    rows = np.array(rows)
    seen_once = ~np.isnan(rows).all(axis=0)
    sizes = s0.copy()
    sizes[seen_once] = np.nanmedian(rows[:, seen_once], axis=0)
    preset_len = sum(model.parts[k].length for k, what, _ in layout if what == "length")
    fitted_len = sum(v for (k, what, _), v in zip(layout, sizes) if what == "length")
    subject = _apply_sizes(model, layout, sizes, radius_scale=fitted_len / preset_len)
    state = fit_pose(subject, joints[0], first.state)
    err = np.linalg.norm(joint_positions(subject, state[None])[0] - joints[0], axis=-1)
    return FitResult(model=subject, state=state, residuals=err)


def _sizes_seen(model: BodyModel, layout, sizes: np.ndarray, state: np.ndarray,
                present: np.ndarray) -> np.ndarray:
    """(S,) bool: which free sizes move at least one present joint (present: (J,) bool)."""
    if present.all():
        return np.ones(len(sizes), dtype=bool)
    base = joint_positions(_apply_sizes(model, layout, sizes), state[None])[0]
    seen = np.empty(len(sizes), dtype=bool)
    for i in range(len(sizes)):  # a dozen sizes
        moved = joint_positions(_apply_sizes(model, layout, sizes + 10.0 * (np.arange(len(sizes)) == i)),
                                state[None])[0]
        seen[i] = (np.abs(moved - base)[present] > 1e-9).any()
    return seen


def _starts(model: BodyModel, z0: np.ndarray, D: int) -> list[np.ndarray]:
    starts = [z0]
    bent = z0.copy()
    for name in model.dof_names:
        if name.endswith(("elbow_flex", "knee_flex")):
            bent[model.dof_index(name)] = 0.5
    starts.append(bent)
    return starts
