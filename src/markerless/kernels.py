"""Fused numba kernels of the likelihoods: projection, map lookups and the mismatch term.

These compute exactly what the numpy reference path computes
(:mod:`markerless.outline`, :mod:`markerless.likelihood`) — the tests compare
the two to 1e-9 — but one particle at a time, with no temporary arrays: a
particle's part poses (the forward kinematics of :mod:`markerless.body.kernels`),
every projected sample point and every map lookup live in registers and small
buffers. The kernel is serial and releases the GIL: the caller runs it on blocks of
particles in threads (:func:`markerless.threads.by_blocks`). Particles are
independent, so the result does not depend on the number of threads.

The body model and cameras are passed as plain arrays
(:func:`markerless.body.kernels.model_arrays`, :func:`shape_arrays`,
:func:`rig_arrays`), so the kernels know nothing of the Python classes.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from markerless.body.kernels import FASTMATH, SERIAL as _SERIAL, _fk_one
from markerless.body.model import BodyModel
from markerless.cameras import Rig

_BATCH = dict(cache=True, fastmath=FASTMATH, nogil=True)
"""numba options of a kernel over a batch of particles: serial, the GIL released (module docstring)."""

# The kernels run with fastmath (markerless.body.kernels.FASTMATH), which lets LLVM
# contract multiply-adds and use fast reciprocals (never reassociate: see there).
# It also assumes that no value is NaN or infinite, so the kernels never make one:
# a point at depth 0 maps to a pixel outside the image instead of to infinity, the
# coverage pixels come with a count instead of NaN padding, and "no part" is BIG.
BIG = 1e30
"""Stands for "infinitely far" inside the kernels."""

BLOCK = 32
"""Particles whose part poses :func:`likelihood_parts` computes before it goes through the views.
Each particle's terms are still summed over the views in order, so the result does not depend on it."""


def shape_arrays(model: BodyModel) -> tuple[np.ndarray, ...]:
    """The body model's cones as kernel arguments: (shape_starts, shape_segments, shape_radii, depth_ratios)."""
    return tuple(np.ascontiguousarray(a, dtype=np.float64)
                 for a in (model.shape_starts, model.shape_segments, model.shape_radii, model.depth_ratios))


def rig_arrays(rig: Rig) -> tuple[np.ndarray, ...]:
    """The cameras as kernel arguments: (R (V,3,3), t (V,3), K (V,3,3), dist (V,5))."""
    return tuple(np.ascontiguousarray(a, dtype=np.float64) for a in (rig.R, rig.t, rig.K, rig.dist))


@nb.njit(**_SERIAL)
def _pixel_of(x, y, z, fx, skew, cx, fy, cy, k1, k2, p1, p2, k3):
    """Camera point -> pixel (u, v) with OpenCV's distortion; see cameras.camera_to_pixels.

    The camera comes as its numbers (K's five, the five distortion coefficients)
    and there are no branches, so that a loop over points vectorises; with all
    coefficients zero the distortion leaves (xn, yn) exactly as they are. A point
    at depth 0 (which projects to infinity) goes to (-2, -2), outside the image,
    which is where the numpy path's bilinear lookup sends it too.
    """
    front = z != 0.0
    inv_z = 1.0 / (z if front else 1.0)
    xn, yn = x * inv_z, y * inv_z
    r2 = xn * xn + yn * yn
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    two_xy = 2.0 * xn * yn
    xd = xn * radial + p1 * two_xy + p2 * (r2 + 2.0 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2.0 * yn * yn) + p2 * two_xy
    u, w = fx * xd + skew * yd + cx, fy * yd + cy
    return (u if front else -2.0), (w if front else -2.0)


@nb.njit(**_SERIAL)
def _pixel(x, y, z, K, dist, v):
    """Camera point -> pixel (u, v) in view v; see :func:`_pixel_of`."""
    return _pixel_of(x, y, z, K[v, 0, 0], K[v, 0, 1], K[v, 0, 2], K[v, 1, 1], K[v, 1, 2],
                     dist[v, 0], dist[v, 1], dist[v, 2], dist[v, 3], dist[v, 4])


@nb.njit(**_SERIAL)
def _project(sx, sy, sz, n, K, dist, v, su, sw):
    """Points (sx, sy, sz)[:n] in camera v's coordinates -> pixels (su, sw)[:n].

    The camera's numbers are read once, before the loop: read inside it they
    could alias the outputs, and LLVM would not vectorise the loop.
    """
    fx, skew, cx, fy, cy = K[v, 0, 0], K[v, 0, 1], K[v, 0, 2], K[v, 1, 1], K[v, 1, 2]
    k1, k2, p1, p2, k3 = dist[v, 0], dist[v, 1], dist[v, 2], dist[v, 3], dist[v, 4]
    for i in range(n):
        su[i], sw[i] = _pixel_of(sx[i], sy[i], sz[i], fx, skew, cx, fy, cy, k1, k2, p1, p2, k3)


@nb.njit(**_SERIAL)
def _bilinear(padded, view, u, v):
    """Bilinear lookup in a map with a one-pixel zero border; see likelihood.bilinear.

    padded (V, H + 2, W + 2): the map of each view inside a border of zeros
    (``observe.Observation.padded_maps``), so that every clamped lookup is in bounds.
    Views of different image sizes share the largest H and W; beyond a view's own
    image its map holds zeros, so a sample there reads 0, as outside its own border,
    and H and W need not be the view's own.
    """
    H, W = padded.shape[1] - 2, padded.shape[2] - 2
    u = min(max(u + 1.0, 0.0), W + 1.0)
    v = min(max(v + 1.0, 0.0), H + 1.0)
    u0 = min(int(u), W)  # u, v >= 0 here, so int() is floor()
    v0 = min(int(v), H)
    fu, fv = u - u0, v - v0
    return ((padded[view, v0, u0] * (1 - fu) + padded[view, v0, u0 + 1] * fu) * (1 - fv)
            + (padded[view, v0 + 1, u0] * (1 - fu) + padded[view, v0 + 1, u0 + 1] * fu) * fv)


@nb.njit(**_SERIAL)
def _axis_distance2(a0, a1, b0, b1, inv_len2, w0, w1, qu, qv):
    """Squared pixel distance from (qu, qv) to a projected axis, and the squared half-width there.

    The axis runs from (a0, a1) to (a0 + b0, a1 + b1), with 1 / |b|² = ``inv_len2``
    and half-widths w0, w1 at its ends.
    """
    s = ((qu - a0) * b0 + (qv - a1) * b1) * inv_len2
    s = min(max(s, 0.0), 1.0)
    du = qu - (a0 + s * b0)
    dv = qv - (a1 + s * b1)
    width = max((1 - s) * w0 + s * w1, 1e-6)
    return du * du + dv * dv, width * width


@nb.njit(**_SERIAL)
def _charge_uncovered(geo, K, pu, pv, n_q, charge, near_d2, near_w2, near_k, out_n):
    """Add ``charge`` to ``out_n[k]`` (K,) for each coverage pixel (pu[q], pv[q]), q < n_q,
    that no part covers, k being the part nearest to it by distance / half-width.

    Part by part over all pixels, without branches: LLVM vectorises the loop
    over pixels, as each part's geometry is read before it (read inside, it
    could alias the scratch arrays). ``near_d2``, ``near_w2``, ``near_k`` (≥ n_q)
    are scratch holding each pixel's nearest part so far and its squared
    distance and half-width. Ratios are compared squared and cross-multiplied
    (d²/w² < d²'/w²' as d² · w²' < d²' · w²), so the loop has no sqrt or
    division. The nearest part is the first of least ratio, as numpy's argmin
    picks it; a pixel is covered when that ratio is below 1. Parts behind the
    camera are never the nearest. Each pixel's three values are read before the
    comparison and written back whole, and ``near_k`` holds the part's index as a
    float: written one by one under the comparison, they had become masked stores,
    which are slow on AMD's cores.
    """
    for q in range(n_q):
        near_d2[q] = BIG
        near_w2[q] = 1.0
        near_k[q] = 0.0
    for k in range(K):
        if geo[k, 6] <= 0:
            continue
        a0, a1, b0, b1, inv_len2, w0, w1 = geo[k, 0], geo[k, 1], geo[k, 7], geo[k, 8], geo[k, 9], geo[k, 4], geo[k, 5]
        part = float(k)
        for q in range(n_q):
            d2, w2 = _axis_distance2(a0, a1, b0, b1, inv_len2, w0, w1, pu[q], pv[q])
            d2_near, w2_near, k_near = near_d2[q], near_w2[q], near_k[q]
            nearer = d2 * w2_near < d2_near * w2
            near_d2[q] = d2 if nearer else d2_near
            near_w2[q] = w2 if nearer else w2_near
            near_k[q] = part if nearer else k_near
    for q in range(n_q):
        if near_d2[q] >= near_w2[q]:
            out_n[int(near_k[q])] += charge


@nb.njit(**_SERIAL)
def _cone_starts(Rg, tg, starts, K, c0):
    """Where each part's cone begins, world: c0[k] = t_k + R_k · starts[k] (K, 3)."""
    for k in range(K):
        for j in range(3):
            c0[k, j] = tg[k, j] + Rg[k, j, 0] * starts[k, 0] + Rg[k, j, 1] * starts[k, 1] + Rg[k, j, 2] * starts[k, 2]


@nb.njit(**_SERIAL)
def _view_terms(v, Rg, c0, segments, radii, depth_ratios, Rv, tv, Kv, dist, sample_s, sample_q, Pe,
                edges, regions, sigma_g, sigma_r, pixels_u, pixels_v, n_pixels, sigma_m, with_coverage,
                geo, ends, points, near_d2, near_w2, near_k, out_n):
    """Add one particle's per-part terms in view v to ``out_n (K,)``: eq. (3), and the coverage term.

    ``Rg (K, 3, 3)`` and ``c0 (K, 3)`` are the particle's part rotations and cone
    starts; ``sample_s``, ``sample_q (S,)`` every sample of a part as (s, q): the point
    at s along the axis, q · radius across it (edge points 2p and 2p + 1 on either
    side, then the region points); the rest of the arrays are scratch. The CPU
    kernel and the GPU kernel (:mod:`markerless.cuda_kernels`) both run this code.
    (Some scratch comes packed, ``ends (2, 3)`` and ``points (5, S)``, to keep the
    helper under 30 arguments, which CPython would pass as ``*args``.)
    """
    cs, ce = ends[0], ends[1]
    sx, sy, sz, su, sw = points[0], points[1], points[2], points[3], points[4]
    K = Rg.shape[0]
    S = sample_s.shape[0]
    Mg = K * 2 * Pe
    Nr = K * (S - 2 * Pe)
    for k in range(K):
        # axis ends in camera coordinates
        for i in range(3):
            cs[i] = tv[v, i]
            ce[i] = tv[v, i]
            for j in range(3):
                cs[i] += Rv[v, i, j] * c0[k, j]
                ce[i] += Rv[v, i, j] * (c0[k, j] + Rg[k, j, 0] * segments[k, 0] + Rg[k, j, 1] * segments[k, 1] + Rg[k, j, 2] * segments[k, 2])
        ax, ay, az = ce[0] - cs[0], ce[1] - cs[1], ce[2] - cs[2]
        mx, my, mz = 0.5 * (cs[0] + ce[0]), 0.5 * (cs[1] + ce[1]), 0.5 * (cs[2] + ce[2])
        ex, ey, ez = ay * mz - az * my, az * mx - ax * mz, ax * my - ay * mx  # e = axis × ray
        norm = max(math.sqrt(ex * ex + ey * ey + ez * ez), 1e-9)
        ex, ey, ez = ex / norm, ey / norm, ez / norm
        # cross-section radius along e: part axes y (lateral) and x (depth) in camera coordinates
        e_y = 0.0
        e_x = 0.0
        for i in range(3):
            col_y = Rv[v, i, 0] * Rg[k, 0, 1] + Rv[v, i, 1] * Rg[k, 1, 1] + Rv[v, i, 2] * Rg[k, 2, 1]
            col_x = Rv[v, i, 0] * Rg[k, 0, 0] + Rv[v, i, 1] * Rg[k, 1, 0] + Rv[v, i, 2] * Rg[k, 2, 0]
            e_i = ex if i == 0 else (ey if i == 1 else ez)
            e_y += e_i * col_y
            e_x += e_i * col_x
        scale = math.sqrt(e_y * e_y + (depth_ratios[k] * e_x) ** 2)
        r0, r1 = radii[k, 0], radii[k, 1]
        # every sample point in camera coordinates, then all projected in one
        # vectorised loop, then the map lookups
        for i in range(S):
            t = sample_s[i]
            c = sample_q[i] * ((1 - t) * r0 + t * r1) * scale
            sx[i] = cs[0] + t * ax + c * ex
            sy[i] = cs[1] + t * ay + c * ey
            sz[i] = cs[2] + t * az + c * ez
        _project(sx, sy, sz, S, Kv, dist, v, su, sw)
        edge_sum = 0.0
        for i in range(2 * Pe):
            edge_sum += (1.0 - _bilinear(edges, v, su[i], sw[i])) ** 2
        region_sum = 0.0
        for i in range(2 * Pe, S):
            region_sum += (1.0 - _bilinear(regions, v, su[i], sw[i])) ** 2
        if with_coverage:  # half widths at both ends, from the first and last edge pairs
            geo[k, 4] = 0.5 * math.sqrt((su[1] - su[0]) ** 2 + (sw[1] - sw[0]) ** 2)
            last = 2 * (Pe - 1)
            geo[k, 5] = 0.5 * math.sqrt((su[last + 1] - su[last]) ** 2 + (sw[last + 1] - sw[last]) ** 2)
        out_n[k] += -0.5 * (edge_sum / (sigma_g * sigma_g * Mg) + region_sum / (sigma_r * sigma_r * Nr))  # eq. (3), λ_k of eq. (7)
        if with_coverage:
            geo[k, 0], geo[k, 1] = _pixel(cs[0], cs[1], cs[2], Kv, dist, v)
            geo[k, 2], geo[k, 3] = _pixel(ce[0], ce[1], ce[2], Kv, dist, v)
            geo[k, 6] = mz
            geo[k, 7], geo[k, 8] = geo[k, 2] - geo[k, 0], geo[k, 3] - geo[k, 1]
            geo[k, 9] = 1.0 / max(geo[k, 7] * geo[k, 7] + geo[k, 8] * geo[k, 8], 1e-9)
    if with_coverage:
        _charge_uncovered(geo, K, pixels_u[v], pixels_v[v], n_pixels[v],
                          -0.5 / (max(n_pixels[v], 1) * sigma_m * sigma_m), near_d2, near_w2, near_k, out_n)


def sample_layout(edge_s: np.ndarray, region_s: np.ndarray, region_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every sample of a part as (s, q), ``(S,)`` each, S = 2 Pe + Pr: the edge points
    2p and 2p + 1 at ``edge_s[p]`` on either side (q = ±1), then the region points."""
    sample_s = np.concatenate([np.repeat(edge_s, 2), region_s]).astype(np.float64)
    sample_q = np.concatenate([np.tile([1.0, -1.0], len(edge_s)), region_q]).astype(np.float64)
    return sample_s, sample_q


@nb.njit(**_BATCH)
def likelihood_parts(states, parents, offsets, dof_kind, dof_axis, dof_part, starts, segments, radii, depth_ratios,
                     Rv, tv, Kv, dist, sample_s, sample_q, Pe, edges, regions, sigma_g, sigma_r,
                     pixels_u, pixels_v, n_pixels, sigma_m, with_coverage, upright_part, upright_axis, sigma_upright):
    """Per-part log-likelihood (N, K) of eq. (3), plus the coverage term when ``with_coverage``
    and the head's upright prior when ``upright_part`` ≥ 0.

    ``parents`` .. ``dof_part`` are the model's kinematics (:func:`markerless.body.kernels.model_arrays`,
    less its segments); ``starts``, ``segments``, ``radii`` and ``depth_ratios`` the parts' cones
    (:func:`shape_arrays`);
    ``sample_s``, ``sample_q`` (S,) a part's samples (:func:`sample_layout`), the first
    ``2 Pe`` of them on its contour; ``edges`` and ``regions`` are the maps with a zero
    border (``observe.Observation.padded_maps``); ``pixels_u``, ``pixels_v`` (V, Q) the coverage pixels'
    coordinates, of which the first ``n_pixels[v]`` are used in view v; ``upright_part``
    the head's part (−1: no prior), ``upright_axis (3,)`` its axis in its own frame.

    See :func:`markerless.likelihood.edge_region_terms`,
    :func:`markerless.likelihood.coverage_terms` and :func:`markerless.likelihood.upright_terms`
    for the definitions.
    """
    N = states.shape[0]
    K = parents.shape[0]
    V = Rv.shape[0]
    S = sample_s.shape[0]
    out = np.zeros((N, K))
    # scratch, allocated once: a block of particles' part poses, then one particle in one view at a time
    Rg = np.empty((BLOCK, K, 3, 3))
    c0 = np.empty((BLOCK, K, 3))  # where each part's cone begins, world
    tg = np.empty((K, 3))
    geo = np.zeros((K, 10))  # per part, in one view: a(2), b(2), w0, w1, depth, b - a (2), 1/|b - a|²
    ends = np.empty((2, 3))  # a part's axis ends, camera
    points = np.empty((5, S))  # one part's sample points (x, y, z) and their pixels (u, v)
    near_d2 = np.empty(pixels_u.shape[1])  # scratch of _charge_uncovered, per coverage pixel
    near_w2 = np.empty(pixels_u.shape[1])
    near_k = np.empty(pixels_u.shape[1])
    for first in range(0, N, BLOCK):
        n_block = min(BLOCK, N - first)
        for b in range(n_block):
            _fk_one(states[first + b], parents, offsets, dof_kind, dof_axis, dof_part, Rg[b], tg)
            _cone_starts(Rg[b], tg, starts, K, c0[b])
        for v in range(V):  # the block view by view, so that one view's maps stay in the cache
            for b in range(n_block):
                _view_terms(v, Rg[b], c0[b], segments, radii, depth_ratios, Rv, tv, Kv, dist, sample_s, sample_q, Pe,
                            edges, regions, sigma_g, sigma_r, pixels_u, pixels_v, n_pixels, sigma_m, with_coverage,
                            geo, ends, points, near_d2, near_w2, near_k, out[first + b])
        if upright_part >= 0:  # after the views, as likelihood.upright_terms is added to them
            k = upright_part
            for b in range(n_block):
                up = Rg[b, k, 2, 0] * upright_axis[0] + Rg[b, k, 2, 1] * upright_axis[1] + Rg[b, k, 2, 2] * upright_axis[2]
                out[first + b, k] += -0.5 * (math.acos(min(max(up, -1.0), 1.0)) / sigma_upright) ** 2
    return out
