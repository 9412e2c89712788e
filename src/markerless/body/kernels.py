"""Fused numba kernels of forward kinematics: part poses and joints of a batch of states.

They compute exactly what the numpy reference path of :mod:`markerless.body.kinematics`
computes (the tests compare the two to 1e-9), one state at a time, with each state's
part poses in small buffers. They are serial and release the GIL; the wrappers run them
on blocks of states in threads (:func:`markerless.threads.by_blocks`). States are
independent, so the result does not depend on the number of threads.

The body model comes as plain arrays (:func:`model_arrays`), so the kernels know
nothing of the Python classes, and :func:`_fk_one` (one state's part poses) is
called by every kernel that needs them: the likelihood's
(:mod:`markerless.kernels`) and, compiled for CUDA, the GPU's
(:mod:`markerless.cuda_kernels`).

Shapes use N states, D degrees of freedom, K body parts and J joints.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba as nb
import numpy as np

from markerless.threads import by_blocks

if TYPE_CHECKING:
    from markerless.body.model import BodyModel

# fastmath lets LLVM contract multiply-adds, use reciprocals and fast library
# functions. It also assumes that no value is NaN or infinite: states must be
# finite (the filters' are: they are clipped to the joint limits). It leaves out
# 'reassoc': with it, a kernel loaded from numba's cache and the same kernel just
# compiled differ in the last bit (seen on the likelihood), so a run resumed in a
# new process would not repeat the run it continues; without it they agree bit
# for bit, for 8% of the likelihood's speed (benchmarks/bench_likelihood.py).
FASTMATH = {"nnan", "ninf", "nsz", "arcp", "afn", "contract"}
BATCH = dict(cache=True, fastmath=FASTMATH, nogil=True)
"""numba options of a kernel over a batch of states: serial, the GIL released, so that
:func:`markerless.threads.by_blocks` runs it on blocks of rows at once. Not numba's
``parallel=True``: compiling its parallel regions cost seconds of the first run (issue 24)."""
SERIAL = dict(cache=True, fastmath=FASTMATH)
"""numba options of a helper that a kernel calls. Not ``inline="always"``: numba's own inlining
doubled the first run's compilation (32 s against 15 s for a 5-frame track) for the same speed
and bit for bit the same results; LLVM inlines the helpers anyway."""


def model_arrays(model: BodyModel) -> tuple[np.ndarray, ...]:
    """The body model's kinematics as kernel arguments: (parents, offsets, segments, dof_kind,
    dof_axis, dof_part)."""
    return (
        np.ascontiguousarray(model.parents, dtype=np.int64),
        np.ascontiguousarray(model.offsets, dtype=np.float64),
        np.ascontiguousarray(model.segments, dtype=np.float64),
        np.ascontiguousarray(model.is_rotation, dtype=np.int64),
        np.ascontiguousarray(model.dof_axes, dtype=np.float64),
        np.ascontiguousarray(model.part_of_dof, dtype=np.int64),
    )


@nb.njit(**SERIAL)
def _fk_one(state, parents, offsets, dof_kind, dof_axis, dof_part, Rg, tg):
    """Part poses of one state into Rg (K,3,3), tg (K,3): G_k = G_parent · T(offset) · M_1 · M_2 ...

    Each DOF right-multiplies the part's rotation; row i of R·M depends only on
    row i of R, so the product is done in place, row by row, without buffers.
    """
    K = parents.shape[0]
    D = state.shape[0]
    d = 0
    for k in range(K):
        p = parents[k]
        for i in range(3):
            if p < 0:
                for j in range(3):
                    Rg[k, i, j] = 1.0 if i == j else 0.0
                tg[k, i] = offsets[k, i]
            else:
                for j in range(3):
                    Rg[k, i, j] = Rg[p, i, j]
                tg[k, i] = tg[p, i] + Rg[p, i, 0] * offsets[k, 0] + Rg[p, i, 1] * offsets[k, 1] + Rg[p, i, 2] * offsets[k, 2]
        while d < D and dof_part[d] == k:
            ax, ay, az = dof_axis[d, 0], dof_axis[d, 1], dof_axis[d, 2]
            v = state[d]
            if dof_kind[d] == 0:  # translation along the axis, in the part's current frame
                for i in range(3):
                    tg[k, i] += (Rg[k, i, 0] * ax + Rg[k, i, 1] * ay + Rg[k, i, 2] * az) * v
            else:  # Rodrigues: M = I + sin θ [a]x + (1 − cos θ) [a]x²
                s, c1 = math.sin(v), 1.0 - math.cos(v)
                M00 = 1.0 + c1 * (-ay * ay - az * az)
                M11 = 1.0 + c1 * (-ax * ax - az * az)
                M22 = 1.0 + c1 * (-ax * ax - ay * ay)
                M01 = -s * az + c1 * ax * ay
                M02 = s * ay + c1 * ax * az
                M10 = s * az + c1 * ax * ay
                M12 = -s * ax + c1 * ay * az
                M20 = -s * ay + c1 * ax * az
                M21 = s * ax + c1 * ay * az
                for i in range(3):
                    r0, r1, r2 = Rg[k, i, 0], Rg[k, i, 1], Rg[k, i, 2]
                    Rg[k, i, 0] = r0 * M00 + r1 * M10 + r2 * M20
                    Rg[k, i, 1] = r0 * M01 + r1 * M11 + r2 * M21
                    Rg[k, i, 2] = r0 * M02 + r1 * M12 + r2 * M22
            d += 1


@nb.njit(**BATCH)
def part_poses(states, parents, offsets, dof_kind, dof_axis, dof_part):
    """states (N, D) -> R (N, K, 3, 3), t (N, K, 3); see :func:`markerless.body.part_poses`."""
    N = states.shape[0]
    K = parents.shape[0]
    R = np.empty((N, K, 3, 3))
    t = np.empty((N, K, 3))
    for n in range(N):
        _fk_one(states[n], parents, offsets, dof_kind, dof_axis, dof_part, R[n], t[n])
    return R, t


@nb.njit(**BATCH)
def joint_positions(states, parents, offsets, segments, dof_kind, dof_axis, dof_part, joint_parts, joint_at_tip):
    """states (N, D) -> the evaluation joints (N, J, 3); see :func:`markerless.body.joint_positions`."""
    N = states.shape[0]
    K = parents.shape[0]
    J = joint_parts.shape[0]
    out = np.empty((N, J, 3))
    Rg = np.empty((K, 3, 3))  # one state's part poses, overwritten by each
    tg = np.empty((K, 3))
    for n in range(N):
        _fk_one(states[n], parents, offsets, dof_kind, dof_axis, dof_part, Rg, tg)
        for j in range(J):
            k = joint_parts[j]
            for i in range(3):
                out[n, j, i] = tg[k, i]
                if joint_at_tip[j]:
                    out[n, j, i] += Rg[k, i, 0] * segments[k, 0] + Rg[k, i, 1] * segments[k, 1] + Rg[k, i, 2] * segments[k, 2]
    return out


def joint_positions_fast(model: BodyModel, states: np.ndarray) -> np.ndarray:
    """The numba twin of :func:`markerless.body.joint_positions`. states (N, D) -> (N, J, 3) mm."""
    parents, offsets, segments, dof_kind, dof_axis, dof_part = model_arrays(model)
    return by_blocks(
        joint_positions, np.ascontiguousarray(states, dtype=np.float64), parents, offsets, segments, dof_kind,
        dof_axis, dof_part,
        np.asarray(model.joint_parts, dtype=np.int64), np.asarray(model.joint_at_tip, dtype=np.bool_),
    )


def part_poses_fast(model: BodyModel, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The numba twin of :func:`markerless.body.part_poses`. states (N, D) -> R (N, K, 3, 3), t (N, K, 3)."""
    parents, offsets, _, dof_kind, dof_axis, dof_part = model_arrays(model)
    return by_blocks(part_poses, np.ascontiguousarray(states, dtype=np.float64), parents, offsets, dof_kind,
                     dof_axis, dof_part)
