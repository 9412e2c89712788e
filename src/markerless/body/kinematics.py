"""Batched forward kinematics of the body model.

The global pose of part k is the chain of rigid transforms from the root

    G_k = G_parent(k) · T(offset_k) · M_k,1 · M_k,2 · ...

where ``T(offset_k)`` moves to the part's proximal joint in its parent's frame
and each ``M`` is one degree of freedom of the part, applied in the listed
order (intrinsic): a translation along its axis, or a rotation about its axis
by Rodrigues' formula ``R = I + sin θ [a]x + (1 − cos θ) [a]x²``.

Parts are visited in tree order (``parents[k] < k``), each step vectorised
over the batch of N states, as in smplx's ``batch_rigid_transform``.

References
----------
- O. Rodrigues (1840); R. M. Murray, Z. Li, S. S. Sastry, "A Mathematical
  Introduction to Robotic Manipulation", 1994, ch. 2.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from markerless.body.model import BodyModel


def skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrix [a]x of a (..., 3) vector -> (..., 3, 3)."""
    z = np.zeros(a.shape[:-1])
    return np.stack(
        [
            np.stack([z, -a[..., 2], a[..., 1]], -1),
            np.stack([a[..., 2], z, -a[..., 0]], -1),
            np.stack([-a[..., 1], a[..., 0], z], -1),
        ],
        -2,
    )


def axis_angle_matrices(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about one unit ``axis`` (3,) by ``angle`` (N,) -> (N, 3, 3)."""
    k = skew(np.asarray(axis, float))
    # Rodrigues: R = I + sin(θ) [a]x + (1 - cos(θ)) [a]x²
    out = np.multiply.outer(np.sin(angle), k)
    out += np.multiply.outer(1.0 - np.cos(angle), k @ k)
    out += np.eye(3)
    return out


def part_poses(model: BodyModel, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global pose of every part.

    Parameters
    ----------
    model: the body model.
    states: (N, D) states (radians / mm).

    Returns
    -------
    R: (N, K, 3, 3) rotation of each part's frame in the world.
    t: (N, K, 3) position of each part's proximal joint in the world, mm.
    """
    states = np.asarray(states, dtype=float)
    N = states.shape[0]
    R = np.empty((N, model.K, 3, 3))
    t = np.empty((N, model.K, 3))
    offsets = model.offsets
    d = 0
    for k, part in enumerate(model.parts):
        p = model.parents[k]
        if p < 0:
            Rk = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
            tk = np.broadcast_to(offsets[k], (N, 3)).copy()
        else:
            Rk = R[:, p].copy()
            tk = t[:, p] + Rk @ offsets[k]
        for dof in part.dofs:
            value = states[:, d]
            if dof.kind == "translation":
                tk += Rk @ np.asarray(dof.axis) * value[:, None]
            else:
                Rk = Rk @ axis_angle_matrices(np.asarray(dof.axis), value)
            d += 1
        R[:, k] = Rk
        t[:, k] = tk
    return R, t


def segment_endpoints(model: BodyModel, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions of each part's proximal and distal end.

    R (N, K, 3, 3), t (N, K, 3) from :func:`part_poses` -> (start (N, K, 3), end (N, K, 3)).
    """
    end = t + np.einsum("nkij,kj->nki", R, model.segments)
    return t, end


def joint_positions(model: BodyModel, states: np.ndarray, backend: str = "numba") -> np.ndarray:
    """The 15 evaluation joints of each state. states (N, D) -> joints (N, J, 3) in mm.

    ``backend="numba"`` runs the fused kernel :func:`markerless.body.kernels.joint_positions_fast`
    (about 10× faster); ``"numpy"`` this module's reference path, which the tests
    compare it with.
    """
    if backend == "numba":
        from markerless.body.kernels import joint_positions_fast

        return joint_positions_fast(model, states)
    if backend != "numpy":
        raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
    R, t = part_poses(model, states)
    start, end = segment_endpoints(model, R, t)
    parts = np.asarray(model.joint_parts)
    tip = np.asarray(model.joint_at_tip)
    return np.where(tip[None, :, None], end[:, parts], start[:, parts])


def batched_jacobian(fun, x: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Forward-difference Jacobian ``(R, D)`` of ``fun: states (N, D) -> (N, R)`` at ``x (D,)``, steps
    ``step (D,)``: the D perturbed states evaluated in one batch with ``x``."""
    X = np.vstack([x, x + np.diag(step)])
    F = fun(X)
    return ((F[1:] - F[0]) / step[:, None]).T


def standing_height(model: BodyModel) -> float:
    """Standing height of the rest pose, mm (pelvis-to-ankle plus pelvis-to-head-top)."""
    j = joint_positions(model, model.rest_state()[None])[0]
    return float(j[:, 2].max() - j[:, 2].min())
