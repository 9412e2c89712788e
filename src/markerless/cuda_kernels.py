"""The likelihood and forward kinematics on an NVIDIA GPU (``numba.cuda``).

The GPU runs the CPU kernels' own code: the device functions below are the
Python source of the serial helpers of :mod:`markerless.body.kernels` (``_fk_one``)
and :mod:`markerless.kernels` (``_view_terms`` and what it calls; numba keeps it
as ``dispatcher.py_func``),
compiled a second time, for CUDA, with each helper's calls bound to the CUDA
twins. So the two targets cannot drift apart; the tests compare them to 1e-9
(on a GPU, or on numba's CUDA simulator without one).

One thread per particle-view: thread ``i`` computes particle ``i // V``'s part
poses and its terms in view ``i % V`` into row ``(i % V, i // V)`` of a
``(V, N, K)`` array, which is summed over the views in a fixed order, so a run
is reproducible bit for bit on one GPU. The CPU kernel sums the views in the
same order, but its floating-point operations are not the GPU's (fused
multiply-adds, ``sin``, ``cos``), so results agree to ~1e-12, not bit for bit.
Per-thread scratch (part poses, sample points, the coverage pixels' nearest
parts) is one device array per kind, allocated once per batch size.

Install the CUDA toolkit's libraries with ``pip install "markerless[cuda]"``
(NVIDIA's ``numba-cuda``); :func:`available` says whether a GPU can be used.
"""

from __future__ import annotations

import math
import types

import numpy as np
from numba import cuda

from markerless import kernels
from markerless.body import kernels as fk_kernels

__all__ = ["LikelihoodKernel", "available", "joint_positions"]

THREADS = 128
"""Threads per block."""


def available() -> bool:
    """Whether numba finds a usable CUDA GPU (False on the CUDA simulator: it is not one)."""
    try:
        return bool(cuda.is_available()) and not _simulated()
    except Exception:  # a broken driver or toolkit install: no GPU to use  # noqa: BLE001
        return False


def _simulated() -> bool:
    from numba import config

    return bool(config.ENABLE_CUDASIM)


def _device_twins(*helpers) -> dict[str, object]:
    """CUDA device functions compiled from these numba helpers, callees first, by name.

    Each twin is the helper's Python code with its globals swapped for a namespace
    in which the helpers it calls are their CUDA twins.
    """
    namespace: dict[str, object] = {"math": math, "BIG": kernels.BIG}
    for helper in helpers:
        py = helper.py_func
        namespace[py.__name__] = cuda.jit(device=True)(types.FunctionType(py.__code__, namespace, py.__name__,
                                                                          py.__defaults__))
    return namespace


_DEV = _device_twins(fk_kernels._fk_one, *(getattr(kernels, name) for name in (
    "_cone_starts", "_pixel_of", "_pixel", "_project", "_bilinear", "_axis_distance2", "_charge_uncovered",
    "_view_terms")))
_fk_one, _cone_starts, _view_terms = _DEV["_fk_one"], _DEV["_cone_starts"], _DEV["_view_terms"]


@cuda.jit
def _likelihood_kernel(states, parents, offsets, dof_kind, dof_axis, dof_part, starts, segments, radii, depth_ratios,
                       Rv, tv, Kv, dist, sample_s, sample_q, Pe, edges, regions, sigma_g, sigma_r,
                       pixels_u, pixels_v, n_pixels, sigma_m, with_coverage,
                       Rg, tg, c0, geo, ends, points, near_d2, near_w2, near_k, out):
    """Thread i: particle i // V in view i % V into ``out (V, N, K)``; the rest after ``with_coverage`` is scratch,
    one row per thread. See :func:`markerless.kernels.likelihood_parts` for the arguments."""
    i = cuda.grid(1)
    V = Rv.shape[0]
    if i >= states.shape[0] * V:
        return
    n, v = i // V, i % V
    K = parents.shape[0]
    _fk_one(states[n], parents, offsets, dof_kind, dof_axis, dof_part, Rg[i], tg[i])
    _cone_starts(Rg[i], tg[i], starts, K, c0[i])
    row = out[v, n]
    for k in range(K):
        row[k] = 0.0
    for k in range(K):
        for j in range(10):
            geo[i, k, j] = 0.0
    _view_terms(v, Rg[i], c0[i], segments, radii, depth_ratios, Rv, tv, Kv, dist, sample_s, sample_q, Pe,
                edges, regions, sigma_g, sigma_r, pixels_u, pixels_v, n_pixels, sigma_m, with_coverage,
                geo[i], ends[i], points[i], near_d2[i], near_w2[i], near_k[i], row)


@cuda.jit
def _joints_kernel(states, parents, offsets, segments, dof_kind, dof_axis, dof_part, joint_parts, joint_at_tip,
                   Rg, tg, out):
    """Thread n: the evaluation joints of particle n into ``out (N, J, 3)``; see markerless.body.kernels.joint_positions."""
    n = cuda.grid(1)
    if n >= states.shape[0]:
        return
    _fk_one(states[n], parents, offsets, dof_kind, dof_axis, dof_part, Rg[n], tg[n])
    for j in range(joint_parts.shape[0]):
        k = joint_parts[j]
        for i in range(3):
            out[n, j, i] = tg[n, k, i]
            if joint_at_tip[j]:
                out[n, j, i] += (Rg[n, k, i, 0] * segments[k, 0] + Rg[n, k, i, 1] * segments[k, 1]
                                 + Rg[n, k, i, 2] * segments[k, 2])


def _blocks(n_threads: int) -> int:
    return max(1, (n_threads + THREADS - 1) // THREADS)


class LikelihoodKernel:
    """:func:`markerless.kernels.likelihood_parts` on the GPU, the model, cameras and frame kept there.

    Parameters
    ----------
    model_arrays:
        (parents, offsets, dof_kind, dof_axis, dof_part, starts, segments, radii, depth_ratios),
        from :func:`markerless.body.kernels.model_arrays` and :func:`kernels.shape_arrays`.
    rig_arrays:
        (R (V,3,3), t (V,3), K (V,3,3), dist (V,5)), from :func:`kernels.rig_arrays`.
    samples:
        (sample_s (S,), sample_q (S,)), from :func:`kernels.sample_layout`.
    n_edge:
        Pe, the samples on each contour line.
    """

    def __init__(self, model_arrays: tuple[np.ndarray, ...], rig_arrays: tuple[np.ndarray, ...],
                 samples: tuple[np.ndarray, np.ndarray], n_edge: int) -> None:
        self._const = tuple(cuda.to_device(a) for a in (*model_arrays, *rig_arrays, *samples))
        self.K = len(model_arrays[0])
        self.V = len(rig_arrays[0])
        self.S = len(samples[0])
        self.Pe = int(n_edge)
        self._frame: tuple | None = None
        self._scratch: tuple | None = None

    def set_frame(self, edges: np.ndarray, regions: np.ndarray, pixels_u: np.ndarray, pixels_v: np.ndarray,
                  n_pixels: np.ndarray) -> None:
        """Upload one frame: padded maps ``(V, H + 2, W + 2)`` float32, coverage pixels ``(V, Q)``, counts ``(V,)``."""
        self._frame = tuple(cuda.to_device(np.ascontiguousarray(a)) for a in (edges, regions, pixels_u, pixels_v,
                                                                               n_pixels))

    def _scratch_for(self, n_threads: int, Q: int) -> tuple:
        if self._scratch is None or self._scratch[0].shape[0] < n_threads or self._scratch[-1].shape[1] != max(Q, 1):
            K, S = self.K, self.S
            self._scratch = (cuda.device_array((n_threads, K, 3, 3)), cuda.device_array((n_threads, K, 3)),
                             cuda.device_array((n_threads, K, 3)), cuda.device_array((n_threads, K, 10)),
                             cuda.device_array((n_threads, 2, 3)), cuda.device_array((n_threads, 5, S)),
                             cuda.device_array((n_threads, max(Q, 1))), cuda.device_array((n_threads, max(Q, 1))),
                             cuda.device_array((n_threads, max(Q, 1))))
        return self._scratch

    def __call__(self, states: np.ndarray, sigma_g: float, sigma_r: float, sigma_m: float,
                 with_coverage: bool) -> np.ndarray:
        """Per-part log-likelihoods ``(N, K)`` of ``states (N, D)`` in the frame of :meth:`set_frame`."""
        if self._frame is None:
            raise RuntimeError("set_frame() first")
        edges, regions, pixels_u, pixels_v, n_pixels = self._frame
        N = len(states)
        n_threads = N * self.V
        out = cuda.device_array((self.V, N, self.K))
        parents, offsets, dof_kind, dof_axis, dof_part, starts, segments, radii, depth_ratios, Rv, tv, Kv, dist, \
            sample_s, sample_q = self._const
        _likelihood_kernel[_blocks(n_threads), THREADS](
            cuda.to_device(states), parents, offsets, dof_kind, dof_axis, dof_part, starts, segments, radii,
            depth_ratios, Rv, tv, Kv, dist, sample_s, sample_q, self.Pe, edges, regions, float(sigma_g),
            float(sigma_r), pixels_u, pixels_v, n_pixels, float(sigma_m), bool(with_coverage),
            *self._scratch_for(n_threads, pixels_u.shape[1]), out)
        per_view = out.copy_to_host()  # (V, N, K)
        total = per_view[0].copy()
        for v in range(1, self.V):  # the views in order, as the CPU kernel adds them
            total += per_view[v]
        return total


def joint_positions(model, states: np.ndarray) -> np.ndarray:
    """The GPU twin of :func:`markerless.body.joint_positions`: states (N, D) -> joints (N, J, 3) mm."""
    parents, offsets, segments, dof_kind, dof_axis, dof_part = fk_kernels.model_arrays(model)
    states = np.ascontiguousarray(states, dtype=np.float64)
    N, K = len(states), len(parents)
    out = cuda.device_array((N, len(model.joint_parts), 3))
    _joints_kernel[_blocks(N), THREADS](
        cuda.to_device(states), *(cuda.to_device(a) for a in (parents, offsets, segments, dof_kind, dof_axis,
                                                              dof_part)),
        cuda.to_device(np.asarray(model.joint_parts, dtype=np.int64)),
        cuda.to_device(np.asarray(model.joint_at_tip, dtype=np.bool_)),
        cuda.device_array((N, K, 3, 3)), cuda.device_array((N, K, 3)), out)
    return out.copy_to_host()
