"""Likelihoods: how well a batch of states explains one frame's observation.

Two likelihoods share one interface: ``lik(states (N, D), obs) ->
LikelihoodResult(total (N,), parts (N, K))`` of log-likelihoods, so the filters
never care which is used.

:class:`EdgeRegionLikelihood` is the paper's eq. (3) (Dong & DeSouza, §2.1.2,
after Deutscher et al. [16]):

    log p(Z | X) = −½ ( Σ_m (1 − g_m)² / (σ_g² M_g) + Σ_n (1 − r_n)² / (σ_r² N_r) )

with g_m the edge-proximity map at the M_g edge samples on the projected
contour of the body and r_n the foreground at the N_r region samples inside it
(:mod:`markerless.outline`). Several views multiply likelihoods: their
log-likelihoods are summed. Splitting the two sums by body part gives the
per-part terms λ_k of eq. (7); M_g and N_r stay the whole body's counts, so the
parts add up to the whole-body value exactly.

:class:`SilhouetteLikelihood` adds what the paper's section 4 asks for: a
penalty for *mismatch*. Eq. (3) already penalises model region samples that
fall on background; it does not see observed foreground that no part covers,
which is what lets a monocular tracker fit a limb into the torso. A fixed set
of Q foreground pixels per view is drawn from the mask each frame; a pixel is
covered when it lies inside some part's projected outline. The fraction u of
uncovered pixels adds −½ u / σ_m² per view, charged to the part nearest to each
uncovered pixel (so per-part terms still add up).

Both may also read a user's 2D keypoint detections, where a run asks for them
(``markerless track --keypoints``; :mod:`markerless.observe.keypoints` puts one
person's 15 joints per view into the observation). The keypoint term
(:func:`keypoint_terms`) scores each state's projected joints against them,
weighted by the detector's confidence, with a robust (Cauchy) penalty, so that a
wrong or swapped detection costs the logarithm of its distance, not its square:

    log p_k(Z | X) = −½ w Σ_v (1/J) Σ_j c_vj log(1 + ‖π_v(X_j) − z_vj‖² / σ_k²)

beside eq. (3): log-likelihoods add, as for independent evidence. Each joint's
penalty is charged to the part that moves it (the one it ends, or the parent of
the one it starts), so the hierarchical filter's per-part terms see it.

Both hold the head upright with a prior (:func:`upright_terms`, ``sigma_upright``):
−½ (θ / σ)², θ the head's tilt from the world's vertical, added to the head
part's λ_k. It is not evidence from the image; a round head's outline pins its
tilt poorly, and people carry the head upright in space.

Map values are read by bilinear interpolation; samples outside the image count
as background (0).

References
----------
- Y. Dong, G. N. DeSouza, "A New Hierarchical Particle Filtering for Markerless
  Human Motion Capture", 2009, eq. (3).
- J. Deutscher, A. Blake, I. Reid, "Articulated body motion capture by annealed
  particle filtering", CVPR 2000.
- T. Pozzo, A. Berthoz, L. Lefort, "Head stabilization during various locomotor
  tasks in humans", Experimental Brain Research 82, 1990.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from markerless.body import BodyModel, joint_positions, segment_endpoints
from markerless.body.kernels import part_poses_fast
from markerless.cameras import Rig
from markerless.observe import KeypointFrame, Observation
from markerless.outline import ProjectedParts, SampleLayout, project_parts
from markerless.schema import COUNT, NON_NEGATIVE, POSITIVE, check_fields, setting
from markerless.scoring import LikelihoodResult
from markerless.threads import by_blocks


@dataclass(frozen=True)
class LikelihoodSettings:
    """Constants of the likelihoods.

    sigma_g, sigma_r: σ_g and σ_r of eq. (3). n_edge, n_region: samples per part
    (n_edge on each contour line). sigma_m: σ of the mismatch term, n_coverage:
    foreground pixels Q drawn per view for it. chunk: particles per block (memory).
    sigma_k (px), keypoint_weight: σ_k and w of the keypoint term, read only where
    the observation holds keypoints. sigma_upright (rad): σ of the prior that holds
    the head upright in the world (:func:`upright_terms`; 0: none).
    """

    sigma_g: float = setting(0.3, rule=POSITIVE)
    sigma_r: float = setting(0.3, rule=POSITIVE)
    n_edge: int = setting(8, rule=COUNT)
    n_region: int = setting(12, rule=COUNT)
    sigma_m: float = setting(0.3, rule=POSITIVE)
    n_coverage: int = setting(800, rule=COUNT)
    chunk: int = setting(2048, rule=COUNT)
    sigma_k: float = setting(10.0, rule=POSITIVE)
    keypoint_weight: float = setting(30.0, rule=POSITIVE)
    sigma_upright: float = setting(0.4, rule=NON_NEGATIVE)

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def layout(self) -> SampleLayout:
        return SampleLayout.regular(self.n_edge, self.n_region)


def bilinear(maps: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of per-view maps at sample points.

    Parameters
    ----------
    maps: (V, H, W) values (e.g. edge or region maps).
    points: (V, ..., 2) pixel coordinates (u, v), origin at the top-left pixel's centre.

    Returns
    -------
    (V, ...) interpolated values; 0 (background) outside the image and for
    non-finite points.
    """
    V, H, W = maps.shape
    padded = np.zeros((V, H + 2, W + 2), dtype=np.float64)  # a zero border: outside = background
    padded[:, 1:-1, 1:-1] = maps
    pts = points.reshape(V, -1, 2)
    u = np.nan_to_num(pts[..., 0], nan=-2.0, posinf=-2.0, neginf=-2.0)
    v = np.nan_to_num(pts[..., 1], nan=-2.0, posinf=-2.0, neginf=-2.0)
    # Shift into the padded map and clamp to its zero border.
    u = np.clip(u + 1.0, 0.0, W + 1.0)
    v = np.clip(v + 1.0, 0.0, H + 1.0)
    u0 = np.minimum(np.floor(u).astype(np.intp), W)
    v0 = np.minimum(np.floor(v).astype(np.intp), H)
    fu, fv = u - u0, v - v0
    flat = padded.reshape(V, -1)
    base = v0 * (W + 2) + u0
    take = lambda idx: np.take_along_axis(flat, idx, axis=1)  # noqa: E731
    out = (take(base) * (1 - fu) + take(base + 1) * fu) * (1 - fv) + (
        take(base + W + 2) * (1 - fu) + take(base + W + 3) * fu
    ) * fv
    return out.reshape(points.shape[:-1])


def edge_region_terms(proj: ProjectedParts, obs: Observation, settings: LikelihoodSettings) -> np.ndarray:
    """Per-part log-likelihood of eq. (3), summed over views.

    proj: outline samples of N states in V views; obs: the frame's maps.
    Returns (N, K): −½ (Σ_{m∈k} (1 − g_m)² / (σ_g² M_g) + Σ_{n∈k} (1 − r_n)² / (σ_r² N_r)),
    with M_g, N_r the whole body's sample counts in one view.
    """
    K = proj.edge.shape[2]
    g = bilinear(obs.edges, proj.edge)  # (V, N, K, 2Pe)
    r = bilinear(obs.regions, proj.region)  # (V, N, K, Pr)
    M_g = K * proj.edge.shape[3]
    N_r = K * proj.region.shape[3]
    edge = ((1.0 - g) ** 2).sum(axis=-1) / (settings.sigma_g**2 * M_g)
    region = ((1.0 - r) ** 2).sum(axis=-1) / (settings.sigma_r**2 * N_r)
    return -0.5 * (edge + region).sum(axis=0)  # eq. (3), log, views summed


def coverage_terms(proj: ProjectedParts, pixels: np.ndarray, settings: LikelihoodSettings) -> np.ndarray:
    """Mismatch penalty for observed foreground that no part covers.

    proj: outline geometry of N states in V views; pixels: (V, Q, 2) foreground
    pixels (NaN rows for views with fewer foreground pixels).
    Returns (N, K): −½ u / σ_m² per view, summed over views, with the uncovered
    fraction u charged to the part nearest to each uncovered pixel.
    """
    a, b = proj.axis_start, proj.axis_end  # (V, N, K, 2)
    Pe = proj.edge.shape[-2] // 2
    # Half width of each part's outline at both ends, from its first and last edge samples.
    w0 = 0.5 * np.linalg.norm(proj.edge[..., 0, :] - proj.edge[..., Pe, :], axis=-1)
    w1 = 0.5 * np.linalg.norm(proj.edge[..., Pe - 1, :] - proj.edge[..., 2 * Pe - 1, :], axis=-1)
    ab = b - a
    length2 = np.maximum((ab**2).sum(-1), 1e-9)
    q = pixels[:, None, None, :, :]  # (V, 1, 1, Q, 2)
    s = np.clip((((q - a[..., None, :]) * ab[..., None, :]).sum(-1)) / length2[..., None], 0.0, 1.0)
    closest = a[..., None, :] + s[..., None] * ab[..., None, :]
    dist = np.linalg.norm(q - closest, axis=-1)  # (V, N, K, Q)
    width = (1 - s) * w0[..., None] + s * w1[..., None]
    behind = proj.depth[..., None] <= 0
    ratio = np.where(behind, np.inf, dist / np.maximum(width, 1e-6))  # < 1: inside part k
    valid = np.isfinite(pixels[..., 0])  # (V, Q)
    covered = (ratio < 1.0).any(axis=2)  # (V, N, Q)
    nearest = np.argmin(ratio, axis=2)  # (V, N, Q)
    uncovered = (~covered) & valid[:, None, :]
    n_valid = np.maximum(valid.sum(axis=1), 1)[:, None, None]  # (V, 1, 1)
    K = a.shape[2]
    charge = (nearest[..., None] == np.arange(K)) & uncovered[..., None]  # (V, N, Q, K)
    frac = charge.sum(axis=2) / n_valid  # (V, N, K)
    return -0.5 * frac.sum(axis=0) / settings.sigma_m**2


def keypoint_charges(model: BodyModel) -> np.ndarray:
    """(J,) int: the part each evaluation joint's keypoint penalty is charged to.

    A joint at the tip of part k moves with k's rotations; one at k's start (a
    shoulder, a hip) moves with k's parent, which is charged (the root part
    charges itself).
    """
    parts = np.asarray(model.joint_parts, dtype=np.intp)
    parents = np.asarray(model.parents, dtype=np.intp)[parts]
    return np.where(np.asarray(model.joint_at_tip) | (parents < 0), parts, np.maximum(parents, 0))


def keypoint_terms(model: BodyModel, rig: Rig, states: np.ndarray, keypoints: KeypointFrame,
                   settings: LikelihoodSettings) -> np.ndarray:
    """Per-part log-likelihood of the keypoint term (module docstring), summed over views.

    states (N, D); keypoints: one person's detections per view, ``uv (V, J, 2)``
    px (NaN: missing) and ``conf (V, J)`` (0: missing). Returns (N, K).
    A joint behind a camera is as far as can be: its penalty is that of a miss
    by 10⁴ σ_k.
    """
    joints = joint_positions(model, states)  # (N, J, 3)
    proj = rig.project(joints)  # (V, N, J, 2)
    d2 = ((proj - keypoints.uv[:, None]) ** 2).sum(axis=-1) / settings.sigma_k**2  # (V, N, J)
    d2 = np.where(rig.depth(joints) > 0, d2, 1e8)
    rho = keypoints.conf[:, None] * np.log1p(np.nan_to_num(d2, nan=0.0))  # missing: conf 0
    per_joint = rho.sum(axis=0) / rho.shape[-1]  # (N, J), views summed, joints averaged
    charge = np.eye(model.K)[keypoint_charges(model)]  # (J, K) one-hot
    return -0.5 * settings.keypoint_weight * (per_joint @ charge)


def head_part(model: BodyModel) -> int:
    """The index of the model's part named "head", or −1 where it has none."""
    return model.part_names.index("head") if "head" in model.part_names else -1


def upright_terms(model: BodyModel, states: np.ndarray, sigma: float) -> np.ndarray:
    """(N, K): −½ (θ / σ)², θ the angle of the head's axis (neck to the top of the head) from the
    world's vertical, charged to the head part; zeros where the model has no head.

    People hold the head upright in space while they walk, run or hop (Pozzo, Berthoz &
    Lefort 1990); the silhouettes alone pin its tilt poorly, as a head's outline is
    round. states (N, D). The numba kernel adds the same inside
    (:func:`markerless.kernels.likelihood_parts`).
    """
    out = np.zeros((len(states), model.K))
    k = head_part(model)
    if k < 0:
        return out
    R = part_poses_fast(model, states)[0][:, k]  # (N, 3, 3)
    up = R[:, 2] @ np.asarray(model.parts[k].axis, float)  # (N,) the world z of the head's axis
    out[:, k] = -0.5 * (np.arccos(np.clip(up, -1.0, 1.0)) / sigma) ** 2
    return out


def foreground_samples(masks: np.ndarray, n: int) -> np.ndarray:
    """Up to n foreground pixels per view, evenly spaced in raster order.

    masks (V, H, W) bool -> (V, n, 2) pixel coordinates (u, v), NaN rows where a view
    has fewer than n foreground pixels. Deterministic: no random numbers involved.
    """
    out = np.full((masks.shape[0], n, 2), np.nan)
    W = masks.shape[2]
    for v, mask in enumerate(masks):  # V ~ 4 views
        flat = np.flatnonzero(mask)  # raster order; ~15x faster than a 2-D np.nonzero
        if len(flat):
            pick = np.unique(np.linspace(0, len(flat) - 1, min(n, len(flat))).round().astype(np.intp))
            vs, us = np.divmod(flat[pick], W)
            out[v, : len(pick), 0] = us
            out[v, : len(pick), 1] = vs
    return out


BACKENDS = ("numba", "numpy", "cuda")
"""Where a likelihood runs: the fused CPU kernels (:mod:`markerless.kernels`), the
numpy reference path they are tested against, or an NVIDIA GPU
(:mod:`markerless.cuda_kernels`, the CPU kernels' own code compiled for CUDA)."""


class EdgeRegionLikelihood:
    """The paper's eq. (3) over all views, with per-part terms (eq. 7).

    Call as ``lik(states (N, D), obs) -> LikelihoodResult``.
    """

    coverage = False

    def __init__(self, model: BodyModel, rig: Rig, settings: LikelihoodSettings = LikelihoodSettings(),
                 backend: str = "numba") -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
        self.model, self.rig, self.settings, self.backend = model, rig, settings, backend
        self.layout = settings.layout
        self._frame: tuple | None = None  # (observation, padded maps, coverage pixels and counts)
        if backend != "numpy":
            from markerless import kernels
            from markerless.body.kernels import model_arrays

            parents, offsets, _, dof_kind, dof_axis, dof_part = model_arrays(model)
            self._model_arrays = (parents, offsets, dof_kind, dof_axis, dof_part, *kernels.shape_arrays(model))
            self._rig_arrays = kernels.rig_arrays(rig)
            self._samples = kernels.sample_layout(self.layout.edge_s, self.layout.region_s, self.layout.region_q)
            head = head_part(model) if settings.sigma_upright > 0 else -1  # -1: the kernel adds no prior
            axis = model.parts[head].axis if head >= 0 else (0.0, 0.0, 1.0)
            self._upright_arrays = (head, np.asarray(axis, dtype=np.float64), settings.sigma_upright or 1.0)
        if backend == "cuda":
            from markerless import cuda_kernels

            self._gpu = cuda_kernels.LikelihoodKernel(self._model_arrays, self._rig_arrays, self._samples,
                                                      len(self.layout.edge_s))

    def _terms(self, states: np.ndarray, obs: Observation) -> np.ndarray:
        if self.backend == "numpy":
            proj = project_parts(self.model, states, self.rig, self.layout)
            terms = edge_region_terms(proj, obs, self.settings)
            if self.coverage:
                terms += coverage_terms(proj, foreground_samples(obs.masks, self.settings.n_coverage), self.settings)
            return terms + self._upright(states)
        from markerless import kernels

        s = self.settings
        if self._frame is None or self._frame[0] is not obs:  # once per observation, not per call
            pixels = foreground_samples(obs.masks, s.n_coverage) if self.coverage else np.zeros((len(self.rig), 0, 2))
            n_pixels = np.isfinite(pixels[..., 0]).sum(axis=1).astype(np.int64)  # valid rows come first
            pixels = np.nan_to_num(pixels)
            self._frame = (obs, *obs.padded_maps(), np.ascontiguousarray(pixels[..., 0]),
                           np.ascontiguousarray(pixels[..., 1]), n_pixels)
            if self.backend == "cuda":
                self._gpu.set_frame(*self._frame[1:])
        states = np.ascontiguousarray(states, dtype=np.float64)
        if self.backend == "cuda":
            return self._gpu(states, s.sigma_g, s.sigma_r, s.sigma_m, self.coverage) + self._upright(states)
        _, edges, regions, pixels_u, pixels_v, n_pixels = self._frame
        return by_blocks(
            kernels.likelihood_parts, states, *self._model_arrays, *self._rig_arrays, *self._samples,
            len(self.layout.edge_s), edges, regions, s.sigma_g, s.sigma_r, pixels_u, pixels_v, n_pixels, s.sigma_m,
            self.coverage, *self._upright_arrays,
        )

    def _upright(self, states: np.ndarray) -> np.ndarray | float:
        """The head's upright prior (N, K) where the settings ask for it (the numba kernel adds its own)."""
        return upright_terms(self.model, states, self.settings.sigma_upright) if self.settings.sigma_upright > 0 else 0.0

    def __call__(self, states: np.ndarray, obs: Observation) -> LikelihoodResult:
        states = np.atleast_2d(np.asarray(states, float))
        step = self.settings.chunk
        parts = np.concatenate([self._terms(states[i : i + step], obs) for i in range(0, len(states), step)])
        if obs.keypoints is not None:
            parts += keypoint_terms(self.model, self.rig, states, obs.keypoints, self.settings)
        return LikelihoodResult(total=parts.sum(axis=1), parts=parts)


class SilhouetteLikelihood(EdgeRegionLikelihood):
    """Eq. (3) plus the mismatch penalty for uncovered foreground (paper §4)."""

    coverage = True


def foreground_hits(rig: Rig, masks: np.ndarray, points: np.ndarray) -> np.ndarray:
    """In how many views each 3D point projects onto the foreground.

    rig: V cameras; masks (V, H, W) bool; points (..., 3) world mm -> (...) int in [0, V].
    A point behind a camera or outside its image is not on its foreground.
    """
    V, H, W = masks.shape
    uv = np.rint(rig.project(points))  # (V, ..., 2)
    front = rig.depth(points) > 0  # (V, ...)
    u = np.where(front, uv[..., 0], -1)
    v = np.where(front, uv[..., 1], -1)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    views = np.arange(V).reshape((V,) + (1,) * (u.ndim - 1))
    hit = inside & masks[views, np.where(inside, v, 0).astype(np.intp), np.where(inside, u, 0).astype(np.intp)]
    return hit.sum(axis=0)


@dataclass(frozen=True)
class FrameScore:
    """One frame's likelihood as the filters take it: ``score(states (N, D)) -> LikelihoodResult``.

    It is also a :class:`~markerless.scoring.SilhouetteProbe` (:meth:`segment_hits`), so
    that a filter can test proposals against the silhouettes before it spends likelihood
    evaluations on them (the hierarchical filter's limb exploration).
    """

    likelihood: EdgeRegionLikelihood
    obs: Observation

    def __call__(self, states: np.ndarray) -> LikelihoodResult:
        return self.likelihood(states, self.obs)

    @property
    def n_views(self) -> int:
        return int(self.obs.masks.shape[0])

    def foreground_hits(self, points: np.ndarray) -> np.ndarray:
        """points (..., 3) world mm -> (...) int: in how many views each is on the foreground."""
        return foreground_hits(self.likelihood.rig, self.obs.masks, points)

    def segment_hits(self, states: np.ndarray, parts: np.ndarray) -> np.ndarray:
        """states (N, D), parts (N, P) int -> (N, P, 3) int: in how many views the start,
        middle and end of the segment of part ``parts[n, p]`` in state n are on the foreground."""
        model = self.likelihood.model
        start, end = segment_endpoints(model, *part_poses_fast(model, states))  # (N, K, 3) each
        which = np.asarray(parts, dtype=np.int64)[..., None]  # (N, P, 1)
        s0, s1 = np.take_along_axis(start, which, axis=1), np.take_along_axis(end, which, axis=1)  # (N, P, 3)
        return self.foreground_hits(np.stack([s0, 0.5 * (s0 + s1), s1], axis=2))  # points (N, P, 3, 3)


LIKELIHOODS = {"edge-region": EdgeRegionLikelihood, "silhouette": SilhouetteLikelihood}
"""Likelihoods by the name used in settings and on the command line."""


class DeviceWarning(RuntimeWarning):
    """The device asked for cannot be used; the work runs on the CPU instead."""


DEVICES = ("cpu", "cuda")
"""Where ``track`` and ``evaluate`` compute the likelihood (setting ``device``)."""


def gpu_available() -> bool:
    """Whether numba finds a CUDA GPU to run the likelihood on (False if ``numba.cuda`` is missing)."""
    try:
        from markerless import cuda_kernels
    except ImportError:
        return False
    return cuda_kernels.available()


def compile_kernels() -> float:
    """Compile, or load from numba's cache, the kernels a run calls: seconds taken.

    They are called once on a small frame (the default body, one view of the default rig): the
    likelihood, the joints, the part poses and the thread governor's probe, with the
    argument types a run passes. A fresh install compiles them on its first run
    (7–8 s on the development machine, docs/performance.md); called first, that
    time is spent here, apart from tracking. Later, loading them takes a fraction of
    a second.
    """
    import time

    from markerless.body import load_preset
    from markerless.cameras import default_rig
    from markerless.observe import observe_frame
    from markerless.outline import render_silhouettes
    from markerless.threads import ThreadGovernor

    t0 = time.perf_counter()
    model = load_preset("default")
    x = model.rest_state()[None]
    x[0, model.dof_index("root_tz")] = 950.0
    rig = default_rig(1)
    obs = observe_frame(render_silhouettes(model, x[0], rig))
    SilhouetteLikelihood(model, rig)(x, obs)
    joint_positions(model, x)
    part_poses_fast(model, x)
    ThreadGovernor()
    return time.perf_counter() - t0


def make_likelihood(name: str, model: BodyModel, rig: Rig, settings: LikelihoodSettings = LikelihoodSettings(),
                    device: str = "cpu") -> EdgeRegionLikelihood:
    """The likelihood ``name`` (a key of :data:`LIKELIHOODS`) on ``device`` ("cpu" or "cuda").

    With "cuda" and no usable GPU it warns (:class:`DeviceWarning`) and runs on the CPU;
    ``.backend`` says where it runs ("numba" or "cuda").
    """
    if device not in DEVICES:
        raise ValueError(f"device must be one of {list(DEVICES)}, got {device!r}")
    backend = "numba"
    if device == "cuda":
        if gpu_available():
            backend = "cuda"
        else:
            warnings.warn("device 'cuda': numba finds no CUDA GPU (install markerless[cuda] on a machine with an "
                          "NVIDIA driver); the likelihood runs on the CPU", DeviceWarning, stacklevel=2)
    return LIKELIHOODS[name](model, rig, settings, backend=backend)
