"""Dong & DeSouza's two-level (coarse-to-fine) hierarchical particle filter.

The filter of the paper's Algorithm 1.  Each frame runs two levels.

**Coarse level** (§2.1): N particles (300) on a quantised state space.

1. ``ResampleState``: draw N particles by the previous coarse weights π(t−1)
   ("binary subdivision" = multinomial resampling), eq. (1).
2. ``PredictState``: move them with eq. (2),
   ``s(t+1) = s(t) + A (X̂(t) − X̂(t−1)) + B ω``, A = 0.2·I, B = diag(δ),
   clipped to the joint limits.
3. ``QuantizeStateSpace`` (§2.1.1): snap each to the centre of its cell of
   the grid of ``⌈(θ_H − θ_L)/δ⌉`` cells per dimension
   (:func:`markerless.dynamics.quantise`).  Particles in the same cell are the
   same state, and **each distinct state is scored once**.
4. ``CalcWeight``: π_j ∝ p(Z | s_j), the likelihood of eq. (3).
5. ``SubEstState``: the sub-optimal estimate X̂_c is the particle of largest
   weight, eq. (4).

**Fine level** (§2.2-2.3): M particles (500) around X̂_c.

6. ``GenRefinementParticle``: ``y_j = X̂_c + D ω``, D = diag(δ), eq. (5),
   clipped to the limits.
7. ``CalcBodyWeight``: per-part likelihoods ``λ_j = (λ_j1 .. λ_jK)``, eq. (7)
   (``LikelihoodResult.parts``).
8. ``EstState``: bottom-up aggregation, eqs. (6)-(8).  Two rules (setting
   ``aggregation``):

   ``"paper"`` — as written: each part k takes its degrees of freedom
   (``model.part_of_dof == k``) from the fine particle with the highest λ_k,
   ``o_k = argmax_j λ_jk``, all parts independently (eq. 8).
   ``"tree"`` — parts on a kinematic chain are not independent (a forearm's
   image moves with the upper arm), so the parts are chosen depth by depth
   down the tree (DESIGN.md §6): the root part as in the paper; then for
   depth d = 1, 2, .. build the M states "chosen degrees of freedom of depths
   < d, candidate j's for depths ≥ d", score them (M more evaluations per
   depth) and let each part of depth d take its degrees of freedom from its
   best candidate.  Children are thus judged attached to their chosen parents.
   ``"greedy"`` (not in the paper) — the per-part likelihoods of the
   silhouette likelihood are not independent (uncovered foreground is charged
   to the nearest part, so moving one part changes its neighbours' terms), and
   on CMU 131_01 the paper's aggregate scored below X̂_c itself in 65 % of the
   frames.  Starting from the better of X̂_c and the best whole fine particle,
   parents first, each part tries its eq. (8) choice o_k and keeps it only if
   the *whole body* scores higher: at most K + depths more evaluations, and
   the estimate never scores below its starting point.

Two further settings are not in the paper: ``explore`` redraws one rotation
of a fraction of the fine particles uniformly within its limits (the fine
level of eq. 5 only moves a few δ per frame, and δ learned on walking is far
below the speed of a fast arm; ``explore_first`` keeps it to the first of
several fine rounds; ``explore_limbs`` gives part of those rows a whole limb
instead, drawn until it lies on the silhouettes), and ``feedback`` puts X̂(t)
back into the coarse set, so that what the fine level found survives to the
next frame.
Two local searches are not in the paper either: the limb search (``limb_search``,
``search_limbs``: each limb redrawn on the estimate after the first fine round)
and a compass search on X̂_c and on the estimate (``coarse_descent_rounds``,
``descent_rounds``: :func:`compass_search`), whose steps of the root can hold the
head, wrists and ankles in place (``descent_hold``: :class:`HeldMoves`).
TrackConfig's defaults (``markerless track``) use the greedy aggregation,
``explore`` (in the first round), ``feedback``, the limb search and the compass
search with its held steps; ``explore_limbs`` is opt-in (docs/tuning.md).

The estimate X̂(t) is scored once more, so ``StepResult.log_likelihood`` is
its own; X̂(t) and X̂(t−1) drive the next frame's eq. (2).  The coarse
weights π(t) carry over to the next frame; the fine particles do not.

Cost per frame: ``n_unique`` (≤ N distinct coarse states) + M + 1
evaluations, plus ``M · (tree depth)`` with ``"tree"`` (the default model's
parts with degrees of freedom have depths 0-2: +1000); ``"greedy"`` replaces
the final 1 by at most (those parts) + depths (13 with the default model). The
limb search's draws come out of the M; each round of the compass search adds at
most 2D + 1 (TrackConfig's defaults: 200 + 450 and 3 rounds, about 836 in all).

References
----------
- Y. Dong and G. N. DeSouza, "A new hierarchical particle filtering for
  markerless human motion capture", IEEE Workshop on Computational
  Intelligence for Visual Intelligence (CIVI), 2009: Algorithm 1, eqs. (1)-(8)
  (``shared/paper/hierarchical-particle-filter-dong-desouza.md``).
- M. Isard and A. Blake, "CONDENSATION -- conditional density propagation
  for visual tracking", IJCV 29(1):5-28, 1998 (binary subdivision).
- J. Deutscher and I. Reid, "Articulated body motion capture by stochastic
  search", IJCV 61(2):185-205, 2005 (partitioned search over the tree; the
  paper's ref. [26]).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from markerless.body.kinematics import batched_jacobian, joint_positions
from markerless.dynamics import grid_shape, quantise
from markerless.errors import InputError
from markerless.filters.base import ParticleSetFilter, StepResult
from markerless.filters.resampling import RESAMPLERS
from markerless.filters.weights import as_log_weights, ess
from markerless.joints import JOINT_NAMES
from markerless.schema import COUNT, FRACTION, NON_NEGATIVE, PART_NAMES, POSITIVE, check_fields, choices, setting
from markerless.scoring import ScoreFn, SilhouetteProbe

if TYPE_CHECKING:
    from markerless.body.model import BodyModel

__all__ = [
    "AGGREGATIONS",
    "HELD_JOINTS",
    "HPFSettings",
    "HeldMoves",
    "HierarchicalParticleFilter",
    "aggregate_paper",
    "aggregation_depths",
    "compass_search",
    "part_depths",
    "unique_states",
]

AGGREGATIONS = ("paper", "tree", "greedy")


@dataclass(frozen=True)
class HPFSettings:
    """Settings of :class:`HierarchicalParticleFilter` (checked on construction, :mod:`markerless.schema`).

    Attributes
    ----------
    n_coarse:
        N, coarse particles (paper: 50 or 300).
    n_fine:
        M, fine particles (paper: 200 or 500).
    A:
        Velocity gain of eq. (2) (paper: 0.2).
    noise_scale:
        B = noise_scale · diag(δ) in eq. (2) (paper: 1).
    grid_scale:
        Quantisation step = grid_scale · δ (paper: 1).
    fine_scale:
        D = fine_scale · diag(δ) in eq. (5) (paper: 1).
    aggregation:
        "paper" (eq. 8 as written), "tree" (parents first) or "greedy"
        (parents first, a part's choice kept only if the whole body scores
        higher; not in the paper).
    resampling:
        Coarse resampling scheme (paper: "multinomial", binary subdivision).
    fine_rounds, fine_shrink:
        Not in the paper (default 1 round): split the M fine particles over
        R rounds; round r samples around the estimate of round r − 1 with
        D = fine_scale · fine_shrink^r · diag(δ) and keeps that estimate as a
        candidate, a coarse-to-fine search within the fine level.
    feedback:
        Not in the paper (default False): the fine estimate X̂(t) replaces the
        coarse particle of lowest weight, with its own likelihood as weight, so
        the next frame's coarse level resamples around the refined estimate
        instead of only around the coarse cloud.
    explore:
        Not in the paper (default 0): the fraction of the M fine particles in
        which one random rotation is redrawn uniformly within its limits
        (within ±π for an unbounded one), so that a limb lost by more than a
        few δ can be found again.
    explore_limbs, explore_limb_share, explore_tries:
        Not in the paper (default: no limbs): the parts (e.g. ``("l_uarm",
        "r_uarm")``) whose subtrees are redrawn whole in ``explore_limb_share``
        of the exploring rows instead of one rotation: each such row picks one
        of these limbs and draws all its rotations uniformly within their
        limits ``explore_tries`` times, keeping a draw whose first two segments
        lie on the foreground in every view (mask lookups only, no likelihood
        evaluations). A lost, folded arm needs several rotations to change at
        once to get out. Needs a score that is a
        :class:`~markerless.scoring.SilhouetteProbe` (:class:`markerless.likelihood.FrameScore` is).
    search_limbs, limb_search, search_margin:
        Not in the paper (default: no search): after the first fine round, the
        fraction ``limb_search`` of the M fine evaluations searches the limbs
        rooted at ``search_limbs`` (e.g. the upper arms and thighs), one after
        another. Each limb's rotations are drawn uniformly within their limits
        S = ⌊limb_search · M / L⌋ times on the current estimate, the rest of the
        body held; the best draw replaces the estimate if the whole body scores
        ``search_margin`` log units higher (a limb that jumps within a frame
        needs more evidence than one that stays). The remaining fine particles
        are split over the fine rounds, so a frame still costs N + M
        evaluations (plus the aggregation's).
    descent_rounds, descent_step:
        Not in the paper (default 0: none): a compass search on the estimate after
        the aggregation (:func:`compass_search`), ``descent_rounds`` rounds of 2D + 1
        evaluations at most, its steps starting at ``descent_step`` · δ. The fine
        level's Gaussian draws move every degree of freedom at once, so near the
        optimum most of them lose somewhere what they gain elsewhere; one degree
        of freedom at a time, the likelihood climbs (docs/tuning.md, "A compass
        search after the fine level").
    coarse_descent_rounds:
        Not in the paper (default 0: none): rounds of the same compass search on the
        coarse estimate X̂_c before the fine level samples around it (docs/tuning.md,
        "Compass variants, and what the silhouettes cannot tell").
    descent_hold:
        Not in the paper (default False): both compass searches step the root with
        the limbs' angles that hold the head, wrists and ankles in place
        (:class:`HeldMoves`; docs/tuning.md, "Root steps that hold the limbs").
    """

    n_coarse: int = setting(300, rule=COUNT)
    n_fine: int = setting(500, rule=COUNT)
    A: float = setting(0.2, rule=NON_NEGATIVE)
    noise_scale: float = setting(1.0, rule=POSITIVE)
    grid_scale: float = setting(1.0, rule=POSITIVE)
    fine_scale: float = setting(1.0, rule=POSITIVE)
    aggregation: str = setting("paper", rule=choices(AGGREGATIONS))
    resampling: str = setting("multinomial", rule=choices(RESAMPLERS))
    fine_rounds: int = setting(1, rule=COUNT)
    fine_shrink: float = setting(0.6, rule=POSITIVE)
    feedback: bool = setting(False)
    explore: float = setting(0.0, rule=FRACTION)
    explore_first: bool = setting(False)
    explore_limbs: tuple[str, ...] = setting((), rule=PART_NAMES)
    explore_limb_share: float = setting(0.5, rule=FRACTION)
    explore_tries: int = setting(16, rule=COUNT)
    search_limbs: tuple[str, ...] = setting((), rule=PART_NAMES)
    limb_search: float = setting(0.0, rule=FRACTION)
    search_margin: float = setting(0.5, rule=NON_NEGATIVE)
    descent_rounds: int = setting(0, rule=NON_NEGATIVE)
    descent_step: float = setting(1.0, rule=POSITIVE)
    coarse_descent_rounds: int = setting(0, rule=NON_NEGATIVE)
    descent_hold: bool = setting(False)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.limb_search > 0 and not self.search_limbs:
            raise InputError("limb_search needs the limbs to search (search_limbs)", field="search_limbs")
        left = self.n_fine - self.n_search
        if self.fine_rounds > left:
            raise InputError(f"at most {left} rounds (the n_fine = {self.n_fine} fine particles less the "
                             f"{self.n_search} of the limb search), got {self.fine_rounds}", field="fine_rounds")

    @property
    def search_draws(self) -> int:
        """S, the draws of each searched limb: ⌊limb_search · M / L⌋."""
        return int(self.limb_search * self.n_fine) // len(self.search_limbs) if self.search_limbs else 0

    @property
    def n_search(self) -> int:
        """The fine evaluations that the limb search takes from M: L · S."""
        return len(self.search_limbs) * self.search_draws


# ------------------------------------------------------------------ kernels
def unique_states(states: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The distinct rows of ``states (N, D)`` and where each row went.

    Returns
    -------
    unique:
        ``(U, D)`` distinct states (lexicographically sorted), U <= N.
    inverse:
        ``(N,)`` int64 with ``unique[inverse] == states``.
    """
    unique, inverse = np.unique(states, axis=0, return_inverse=True)
    return unique, inverse.reshape(-1).astype(np.int64, copy=False)


def aggregate_paper(y: NDArray[np.float64], parts: NDArray[np.float64], part_of_dof: NDArray[np.int64]):
    """Bottom-up aggregation of eq. (8): each part from its own best particle.

    Parameters
    ----------
    y:
        ``(M, D)`` fine particles.
    parts:
        ``(M, K)`` per-part log-likelihoods λ (NaN counts as -inf).
    part_of_dof:
        ``(D,)`` int, the part owning each degree of freedom.

    Returns
    -------
    estimate:
        ``(D,)`` with ``estimate[d] = y[o_k, d]``, ``k = part_of_dof[d]``.
    chosen:
        ``(K,)`` int64 ``o_k = argmax_j λ_jk`` (the first one on ties).
    """
    lam = as_log_weights(parts.T).T  # (M, K), NaN -> -inf so argmax ignores it
    chosen = np.argmax(lam, axis=0).astype(np.int64)  # (K,) o_k, eq. (8)
    estimate = y[chosen[part_of_dof], np.arange(y.shape[1])]  # (D,) p_{o_k, k} stacked, eq. (6)
    return estimate, chosen


def compass_search(score_batch, x: NDArray[np.float64], lx: float, step: NDArray[np.float64],
                   lower: NDArray[np.float64], upper: NDArray[np.float64], rounds: int,
                   tried: list | None = None, moves=None) -> tuple[NDArray[np.float64], float, int]:
    """A compass search (coordinate pattern search) that climbs the log-likelihood from ``x``.

    Not in the paper; the local layer of Gall et al.'s global-then-local
    optimisation. Each round scores the 2D states that move one degree of freedom d
    by ±step_d (one batch), then moves by every improving step at once if that
    scores higher still (one more evaluation), else by the best single step; where
    no step improves, all steps are halved (Kolda, Lewis & Torczon 2003, §3.1). The
    result never scores below ``lx``. With ``moves``, step d is row d of
    ``moves(x, step)`` instead of step_d along d alone (:class:`HeldMoves`).

    Parameters
    ----------
    score_batch:
        ``states (n, D) -> (n,)`` log-likelihoods.
    x, lx:
        ``(D,)`` the start and its log-likelihood.
    step:
        ``(D,)`` the first steps.
    lower, upper:
        ``(D,)`` the limits that every state is clipped to.
    rounds:
        How many rounds.
    tried:
        If given, each round's probes ``(2D, D)`` and their log-likelihoods ``(2D,)`` are appended.
    moves:
        ``(x (D,), step (D,)) -> (D, D)``, each round's D moves (default: ``np.diag(step)``).

    Returns
    -------
    The state ``(D,)``, its log-likelihood and the evaluations made.
    """
    D, n_eval = len(x), 0
    for _ in range(rounds):
        rows = np.diag(step) if moves is None else moves(x, step)  # (D, D) row d: step d
        cand = np.clip(np.concatenate([x + rows, x - rows]), lower, upper)  # (2D, D)
        total = score_batch(cand)
        n_eval += 2 * D
        if tried is not None:
            tried.append((cand, total))
        up, down = total[:D], total[D:]
        better = np.maximum(up, down) > lx  # (D,) the degrees of freedom with an improving step
        b = int(np.argmax(total))
        if not better.any():
            step = step / 2
            continue
        x_b, l_b = cand[b], float(total[b])
        if better.sum() > 1:  # every improving step together
            together = np.clip(x + (np.where(up >= down, 1.0, -1.0) * better) @ rows, lower, upper)
            l_t = float(score_batch(together[None])[0])
            n_eval += 1
            if l_t >= l_b:
                x_b, l_b = together, l_t
        x, lx = x_b, l_b
    return x.copy(), lx, n_eval


HELD_JOINTS = ("head", "l_wrist", "r_wrist", "l_ankle", "r_ankle")
"""The ends of the body's chains, which the compass search's root steps hold in place (``descent_hold``)."""


@dataclass(frozen=True)
class HeldMoves:
    """The compass search's moves, the root's steps holding the ends of the chains (``descent_hold``).

    Not in the paper. A step of the root alone moves every part with it, off its
    silhouette, so where the torso is wrong and the limbs lie on their silhouettes no
    step of one degree of freedom can mend the torso (docs/tuning.md, "The mismatch
    term and coupled limb moves"). Here each root degree of freedom d steps together
    with the limbs' angles that keep the head, wrists and ankles (:data:`HELD_JOINTS`)
    where they are, to first order:

        u_d = s_d (e_d − J_L⁺ J_d),

    with J ``(3E, D)`` the Jacobian of the E held joints' positions at x (forward
    differences of the kinematics), J_d its column d, J_L its columns of the limbs'
    degrees of freedom and ⁺ the pseudo-inverse (the least change of the limbs' angles).
    A limb's degrees of freedom are those of the parts that carry one held joint or
    none (head, arms, legs); the trunk's (the parts that carry several: the torso, a
    spine) move only by their own steps. The other rows are ``s_d e_d``, as without.

    Build with :meth:`of`; call as ``moves(x (D,), step (D,)) -> (D, D)``.
    """

    model: BodyModel
    root: NDArray[np.int64]  # (R,) the root part's degrees of freedom
    limbs: NDArray[np.int64]  # (L,) the limbs' degrees of freedom
    ends: NDArray[np.int64]  # (E,) the held joints
    h: NDArray[np.float64]  # (D,) the forward differences' steps: 1e-4 rad, 1e-2 mm

    @classmethod
    def of(cls, model: BodyModel) -> HeldMoves:
        ends = np.array([JOINT_NAMES.index(n) for n in HELD_JOINTS], dtype=np.int64)  # (E,)
        parents, part_of_dof = np.asarray(model.parents), np.asarray(model.part_of_dof)
        carried = np.zeros(model.K, dtype=np.int64)  # (K,) held joints carried by each part or below it
        for j in ends:
            k = model.joint_parts[j]
            while k >= 0:
                carried[k] += 1
                k = parents[k]
        root = int(np.flatnonzero(parents < 0)[0])
        return cls(model, np.flatnonzero(part_of_dof == root), np.flatnonzero(carried[part_of_dof] <= 1), ends,
                   np.where(model.is_rotation, 1e-4, 1e-2))

    def __call__(self, x: NDArray[np.float64], step: NDArray[np.float64]) -> NDArray[np.float64]:
        J = batched_jacobian(lambda X: joint_positions(self.model, X)[:, self.ends].reshape(len(X), -1),
                             x, self.h)  # (3E, D)
        hold = np.linalg.pinv(J[:, self.limbs], rcond=1e-3)  # (L, 3E) J_L⁺
        rows = np.diag(step)  # (D, D)
        # u_d = s_d (e_d − J_L⁺ J_d) for the root's d
        rows[np.ix_(self.root, self.limbs)] = -(hold @ (J[:, self.root] * step[self.root])).T
        return rows


def aggregation_depths(model: BodyModel) -> NDArray[np.int64]:
    """Depth in the tree of each part that owns degrees of freedom, -1 for one that owns none.

    ``(K,)``: the depths that the "tree" and "greedy" aggregations walk; a part
    without degrees of freedom (the default model's feet) has nothing to choose.
    """
    owns = np.bincount(np.asarray(model.part_of_dof, dtype=np.int64), minlength=model.K) > 0
    return np.where(owns, part_depths(model.parents), -1)


def limb_masks(model: BodyModel, heads: tuple[str, ...], field: str = "explore_limbs"
               ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The subtree of each named part: ``(L, K)`` its parts, ``(L, D)`` its rotations.

    Raises InputError (naming ``field``) for a name that is not one of the model's parts.
    """
    unknown = [h for h in heads if h not in model.part_names]
    if unknown:
        raise InputError(f"unknown parts {unknown}; the model has {list(model.part_names)}", field=field)
    parents = np.asarray(model.parents)
    parts = np.zeros((len(heads), model.K), dtype=bool)
    for i, head in enumerate(heads):  # a few limbs of ~10 parts, once per filter
        parts[i, model.part_names.index(head)] = True
        for k in range(model.K):  # parents come before their children
            parts[i, k] |= parents[k] >= 0 and parts[i, parents[k]]
    dofs = parts[:, model.part_of_dof] & np.asarray(model.is_rotation, bool)[None, :]
    return parts, dofs


def redraw_range(value: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Where exploration redraws a DOF uniformly: its limits, or ±π around ``value`` where unbounded.

    All three arrays broadcast together (e.g. ``(n, D)`` values against ``(D,)`` limits).
    """
    return (np.where(np.isfinite(lower), lower, value - np.pi), np.where(np.isfinite(upper), upper, value + np.pi))


def part_depths(parents: ArrayLike) -> NDArray[np.int64]:
    """Depth of each part in the kinematic tree, ``(K,)`` (roots 0).

    ``parents (K,)`` int with ``parents[k] < k`` and -1 for a root.
    """
    parents = np.asarray(parents, dtype=np.int64)
    depth = np.zeros(parents.size, dtype=np.int64)
    for k, p in enumerate(parents):  # K ~ 10 parts, not a hot loop
        depth[k] = 0 if p < 0 else depth[p] + 1
    return depth


# ------------------------------------------------------------------- filter
class HierarchicalParticleFilter(ParticleSetFilter):
    """The two-level hierarchical particle filter (paper, Algorithm 1).

    Parameters
    ----------
    model:
        Body model: its limits, ``part_of_dof`` (the aggregation groups of
        eq. 6) and ``parents`` (for the "tree" aggregation).
    delta:
        ``(D,)`` quantisation step δ, or ``None`` for the shipped default.
    settings:
        :class:`HPFSettings`.

    State (:meth:`get_state`)
    -------------------------
    ``particles (N, D)`` the quantised coarse particles (all at the given,
    unquantised pose before the first step), ``log_weights (N,)`` their log π,
    ``x_hat (D,)``, ``x_hat_prev (D,)``.

    Step diagnostics
    ----------------
    ``coarse_estimate (D,)`` X̂_c (after its compass search, if any); ``coarse_log_likelihood ()``;
    ``n_unique_coarse ()`` distinct coarse states scored; ``coarse_particles
    (N, D)`` and ``coarse_log_weights (N,)`` (after the feedback); ``coarse_ess ()``;
    ``coarse_scored (N, D)`` and ``coarse_scored_parts (N, K)``: the coarse set as it was
    scored, before the feedback, and its per-part log-likelihoods; ``fine_particles (M, D)``;
    ``fine_log_likelihood (M,)`` (totals; with several fine rounds, those of the last round,
    whose row 0 is the previous round's estimate); ``tried_particles (T, D)`` and
    ``tried_log_likelihood (T,)``: every fine round's particles, the limb search's draws and
    the compass searches' probes (T ≤ M + 2D · (descent_rounds + coarse_descent_rounds)), with
    their totals; ``chosen (K,)`` the fine candidate that gave each part its degrees of freedom
    (for "tree": in that part's depth pass; for "greedy": -1 where the part kept its starting
    value); ``n_evaluations_tree ()`` (the extra evaluations of "tree" or "greedy");
    ``limb_search_gain ()`` the log-likelihood the limb search added (0 without one);
    ``descent_gain ()`` the log-likelihood the compass search after the aggregation added (0
    without one).

    ``StepResult.log_likelihood`` is always the estimate's own (scored once).
    """

    name = "hpf"

    def __init__(self, model: BodyModel, delta: ArrayLike | None = None, settings: HPFSettings | None = None) -> None:
        super().__init__(model, delta)
        self.settings = HPFSettings() if settings is None else settings
        self.N = self.settings.n_coarse
        self.M = self.settings.n_fine
        self.part_of_dof = np.asarray(model.part_of_dof, dtype=np.int64)  # (D,)
        self.depth_of_part = aggregation_depths(model)  # (K,), -1 for a part without degrees of freedom
        self.depth_of_dof = self.depth_of_part[self.part_of_dof]  # (D,)
        self.grid_step = self.settings.grid_scale * self.delta  # (D,) quantisation step
        self.n_cells = grid_shape(self.lower, self.upper, self.grid_step)  # (D,) ⌈(θ_H − θ_L)/δ⌉
        self.limb_parts, self.limb_dofs = limb_masks(model, self.settings.explore_limbs)  # (L, K), (L, D)
        self.search_dofs = limb_masks(model, self.settings.search_limbs, "search_limbs")[1]  # (L', D)
        # each limb's first two parts (a one-part limb twice): where _explore_limbs looks
        self.limb_first_parts = np.array([np.resize(np.flatnonzero(p), 2) for p in self.limb_parts],
                                         dtype=np.int64).reshape(-1, 2)  # (L, 2)
        self.held_moves = HeldMoves.of(model) if self.settings.descent_hold else None  # the compass search's moves

    # ------------------------------------------------------------------ step
    def step(self, score: ScoreFn) -> StepResult:
        """One frame of Algorithm 1: coarse level, fine level, aggregation."""
        self._require_initialised()
        cfg, rng = self.settings, self.rng
        n_eval = 0

        # ---- coarse level -------------------------------------------------
        # ResampleState by π(t−1), eq. (1); PredictState, eq. (2): s + A (X̂(t) − X̂(t−1)) + B ω, B = diag(δ)
        s = self._select_and_predict(cfg.resampling, cfg.A, cfg.noise_scale * self.delta)
        s = quantise(s, self.grid_step, self.lower, self.upper)  # §2.1.1: snap to cell centres
        unique, inverse = unique_states(s)  # each distinct quantised state is scored once
        coarse = self._evaluate(score, unique)
        lw_unique = as_log_weights(coarse.total)  # CalcWeight, eq. (3)
        n_eval += len(unique)
        lw = lw_unique[inverse]  # (N,) log π_j(t+1)
        scored, scored_parts = s, coarse.parts[inverse]  # (N, D), (N, K): the coarse set as scored
        j = int(np.argmax(lw))  # eq. (4): j = argmax π_j
        x_c, lx_c = s[j].copy(), float(lw[j])  # SubEstState: X̂_c(t+1) = s_j(t+1)
        tried: list[tuple[NDArray, NDArray]] = []  # every fine round's, limb-search draw's and probe's (states, totals)
        if cfg.coarse_descent_rounds:  # the compass search on X̂_c (not in the paper)
            x_c, lx_c, extra = self._compass(score, x_c, lx_c, cfg.coarse_descent_rounds, tried)
            n_eval += extra

        # ---- fine level ---------------------------------------------------
        estimate, log_lik, n_tree, search_gain = x_c, None, 0, 0.0  # log_lik: None until the estimate is scored
        for r, m in enumerate(self._round_sizes()):
            omega = rng.standard_normal((m, self.D))  # (m, D)
            spread = cfg.fine_scale * cfg.fine_shrink**r * self.delta
            y = np.clip(estimate + omega * spread, self.lower, self.upper)  # eq. (5): X̂_c + D ω
            if cfg.explore > 0 and (r == 0 or not cfg.explore_first):
                n_wide = int(round(cfg.explore * m))
                n_limb = int(n_wide * cfg.explore_limb_share) if len(self.limb_parts) else 0
                self._explore(y[:m - n_limb], n_wide - n_limb, rng)  # rows [m − n_wide, m − n_limb)
                self._explore_limbs(y[m - n_limb:], score, rng)  # the last n_limb rows
            if r > 0:
                y[0] = estimate  # later rounds keep the current estimate as a candidate
            fine = self._evaluate(score, y)  # CalcBodyWeight: λ_j, eq. (7)
            n_eval += m
            tried.append((y, fine.total))
            if cfg.aggregation == "paper":
                estimate, chosen = aggregate_paper(y, fine.parts, self.part_of_dof)  # EstState, eqs. (6)-(8)
                log_lik = None
            elif cfg.aggregation == "greedy":
                estimate, log_lik, chosen, extra = self._aggregate_greedy(score, y, fine, x_c, lx_c)
                n_tree += extra
            else:
                estimate, chosen, extra = self._aggregate_tree(score, y, fine.parts)
                n_tree, log_lik = n_tree + extra, None
            if r == 0 and cfg.n_search:  # the limb search (not in the paper)
                if log_lik is None:
                    log_lik, n_eval = self._score_one(score, estimate), n_eval + 1
                estimate, searched = self._search_limbs(score, estimate, log_lik, rng, tried)
                n_eval += cfg.n_search
                search_gain, log_lik = searched - log_lik, searched
        n_eval += n_tree

        # ---- the estimate's own likelihood ------------------------------------
        if log_lik is None:
            log_lik, n_eval = self._score_one(score, estimate), n_eval + 1
        l_searched = log_lik  # the particles' best, before the compass search
        if cfg.descent_rounds:  # the compass search (not in the paper)
            estimate, log_lik, extra = self._compass(score, estimate, log_lik, cfg.descent_rounds, tried)
            n_eval += extra

        if cfg.feedback:  # the refined estimate joins the coarse set (not in the paper)
            worst = int(np.argmin(lw))
            s, lw = s.copy(), lw.copy()
            s[worst], lw[worst] = estimate, log_lik
        return self._finish_step(  # the coarse set and π(t) carry over; X̂(t), X̂(t−1) drive eq. (2)
            score, s, lw, estimate, log_lik, n_eval,
            score_estimate=False,  # already scored
            diagnostics={
                "coarse_estimate": x_c,
                "coarse_log_likelihood": np.asarray(lx_c),
                "n_unique_coarse": np.asarray(len(unique)),
                "coarse_particles": s.copy(),
                "coarse_log_weights": lw.copy(),
                "coarse_ess": np.asarray(ess(lw)),
                "coarse_scored": scored,
                "coarse_scored_parts": scored_parts,
                "fine_particles": y,
                "fine_log_likelihood": fine.total,
                "tried_particles": np.concatenate([t[0] for t in tried]),
                "tried_log_likelihood": np.concatenate([t[1] for t in tried]),
                "chosen": chosen,
                "n_evaluations_tree": np.asarray(n_tree),
                "limb_search_gain": np.asarray(search_gain),
                "descent_gain": np.asarray(log_lik - l_searched),
            },
        )

    @staticmethod
    def scored(step: StepResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The coarse set (N, D), every fine particle, limb-search draw and compass-search probe (T, D)
        and the estimate: ``(N + T + 1, D)``, with their log-likelihoods ``(N + T + 1,)``."""
        d = step.diagnostics
        states = np.concatenate([d["coarse_particles"], d["tried_particles"], step.estimate[None]])
        return states, np.concatenate([d["coarse_log_weights"], d["tried_log_likelihood"], [step.log_likelihood]])

    @staticmethod
    def scored_parts(step: StepResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The coarse set as it was scored, before the feedback: ``(N, D)`` and its per-part
        log-likelihoods ``(N, K)``."""
        return step.diagnostics["coarse_scored"], step.diagnostics["coarse_scored_parts"]

    def _explore(self, y: NDArray[np.float64], n_wide: int, rng: np.random.Generator) -> None:
        """Redraw one rotation of each of the last ``n_wide`` rows of ``y (m, D)``
        (in place): uniformly within its limits, or within ±π of its value if unbounded."""
        rotations = np.flatnonzero(self.model.is_rotation)  # (R,)
        dof = rotations[rng.integers(0, rotations.size, size=n_wide)]  # (n_wide,)
        rows = np.arange(len(y) - n_wide, len(y))
        y[rows, dof] = rng.uniform(*redraw_range(y[rows, dof], self.lower[dof], self.upper[dof]))

    def _explore_limbs(self, y: NDArray[np.float64], score: ScoreFn, rng: np.random.Generator) -> None:
        """Redraw a whole limb in each row of ``y (n, D)`` (in place), drawn until it lies on the silhouettes.

        Each row picks one of the ``explore_limbs``; its rotations are drawn
        uniformly within their limits (within ±π of their value if unbounded)
        ``explore_tries`` times (T), and the row takes a draw whose limb lies
        on the foreground in every view (start, middle and end of its first two
        segments), at random among those; failing that, the draw on the
        foreground most often. Only the masks are looked up, through the score's
        :class:`~markerless.scoring.SilhouetteProbe`: no likelihood evaluations.
        """
        n, T = len(y), self.settings.explore_tries
        if n == 0:
            return
        if not isinstance(score, SilhouetteProbe):
            raise TypeError("explore_limbs needs a score that answers segment_hits and n_views "
                            "(markerless.scoring.SilhouetteProbe, e.g. markerless.likelihood.FrameScore)")
        limb = rng.integers(0, len(self.limb_parts), size=n)  # (n,)
        cand = np.repeat(y, T, axis=0)  # (n·T, D)
        redraw = np.repeat(self.limb_dofs[limb], T, axis=0)  # (n·T, D)
        lo, hi = (np.where(redraw, b, 0.0) for b in redraw_range(cand, self.lower, self.upper))
        cand = np.where(redraw, rng.uniform(lo, hi), cand)
        parts = np.repeat(self.limb_first_parts[limb], T, axis=0)  # (n·T, 2) the limb's first two parts
        hits = score.segment_hits(cand, parts).reshape(n, T, -1)  # (n, T, 6) views with each point on the foreground
        consistent = (hits == score.n_views).all(axis=2)  # (n, T)
        pick = np.where(consistent.any(axis=1),
                        np.argmax(consistent * rng.random((n, T)), axis=1),  # one consistent draw, at random
                        np.argmax(hits.sum(axis=2), axis=1))
        y[:] = cand.reshape(n, T, self.D)[np.arange(n), pick]

    def _round_sizes(self) -> list[int]:
        """Fine particles per round: M (less the limb search's) split as evenly as possible over ``fine_rounds``."""
        R, M = self.settings.fine_rounds, self.M - self.settings.n_search
        return [M // R + (1 if r < M % R else 0) for r in range(R)]

    def _compass(self, score: ScoreFn, x: NDArray[np.float64], lx: float, rounds: int, tried: list
                 ) -> tuple[NDArray[np.float64], float, int]:
        """:func:`compass_search` from ``x (D,)`` (log-likelihood ``lx``), steps from ``descent_step`` · δ."""
        return compass_search(lambda X: as_log_weights(self._evaluate(score, X).total), x, lx,
                              self.settings.descent_step * self.delta, self.lower, self.upper, rounds, tried,
                              self.held_moves)

    def _score_one(self, score: ScoreFn, x: NDArray[np.float64]) -> float:
        """The log-likelihood of one state ``(D,)``."""
        return float(as_log_weights(self._evaluate(score, x[None]).total)[0])

    def _search_limbs(self, score: ScoreFn, x: NDArray[np.float64], lx: float, rng: np.random.Generator,
                      tried: list) -> tuple[NDArray[np.float64], float]:
        """The limb search: each of ``search_limbs`` in turn redrawn S times on ``x (D,)``.

        Each limb's rotations are drawn uniformly within their limits (within ±π
        of their value if unbounded), the rest of ``x`` held; the best of the S
        whole bodies replaces ``x`` when it scores ``search_margin`` above
        ``lx``, the log-likelihood of ``x``. A limb lost far from the estimate,
        which the fine level's few-δ moves of eq. (5) cannot reach, is found
        again on the body as it stands, and the later fine rounds refine it.

        Returns the estimate ``(D,)`` and its log-likelihood; each limb's draws and their
        log-likelihoods are appended to ``tried``.
        """
        S = self.settings.search_draws
        for dofs in self.search_dofs:  # (D,) bool: one limb's rotations
            cand = np.repeat(x[None], S, axis=0)  # (S, D)
            cand[:, dofs] = rng.uniform(*redraw_range(cand[:, dofs], self.lower[dofs], self.upper[dofs]))
            total = as_log_weights(self._evaluate(score, cand).total)  # (S,)
            tried.append((cand, total))
            b = int(np.argmax(total))
            if total[b] > lx + self.settings.search_margin:
                x, lx = cand[b], float(total[b])
        return x.copy(), lx

    def _aggregate_greedy(self, score: ScoreFn, y, fine, x_c, lx_c: float):
        """Parents first, a part's eq. (8) choice kept only if the whole body scores higher.

        Not in the paper.  Starts from the better of X̂_c and the best whole fine
        particle; for each depth of the tree, every part of that depth tries the
        degrees of freedom of its best fine particle o_k (eq. 8), scored as a
        whole body (one batch per depth), and the swaps that raise the total
        likelihood are kept (all of them if together they score higher still,
        else the best one).  The estimate never scores below its starting point.

        Parameters
        ----------
        y:
            ``(M, D)`` fine particles; ``fine`` their LikelihoodResult.
        x_c, lx_c:
            ``(D,)`` X̂_c and its log-likelihood.

        Returns
        -------
        estimate ``(D,)``, its log-likelihood, chosen ``(K,)`` (the fine
        particle each part took its degrees of freedom from, -1 where the part
        kept its starting value), and the evaluations made (≤ K + depths).
        """
        total = as_log_weights(fine.total)  # (M,)
        b = int(np.argmax(total))
        x, lx = (y[b], float(total[b])) if total[b] > lx_c else (x_c, lx_c)
        y_paper, best = aggregate_paper(y, fine.parts, self.part_of_dof)  # (D,), (K,) eq. (8)
        chosen = np.full(self.K, -1, dtype=np.int64)
        n_eval = 0
        for d in range(int(self.depth_of_part.max()) + 1):
            parts = np.flatnonzero(self.depth_of_part == d)  # (P_d,) parts of depth d
            swap = self.part_of_dof[None, :] == parts[:, None]  # (P_d, D) the DOFs each candidate takes
            cand = np.where(swap, y_paper, x)  # (P_d, D) x with one part from its o_k
            tot = as_log_weights(self._evaluate(score, cand).total)
            n_eval += len(parts)
            up = tot > lx  # (P_d,) swaps that help on their own
            i = int(np.argmax(tot))
            if not up[i]:
                continue
            x, lx, keep = cand[i], float(tot[i]), parts[i:i + 1]
            if up.sum() > 1:  # try all helpful swaps of this depth together
                both = np.where(np.isin(self.part_of_dof, parts[up]), y_paper, x)
                l_both = self._score_one(score, both)
                n_eval += 1
                if l_both > lx:
                    x, lx, keep = both, l_both, parts[up]
            chosen[keep] = best[keep]
        return x.copy(), lx, chosen, n_eval

    def _aggregate_tree(self, score: ScoreFn, y: NDArray[np.float64], parts: NDArray[np.float64]):
        """Aggregation along the tree, parents first (DESIGN.md §6).

        Parameters
        ----------
        score:
            The frame's likelihood.
        y:
            ``(M, D)`` fine particles.
        parts:
            ``(M, K)`` their per-part log-likelihoods (depth 0 is chosen from these).

        Returns
        -------
        estimate ``(D,)``, chosen ``(K,)`` candidate index per part, and the
        number of extra evaluations (M per depth beyond 0).
        """
        estimate, chosen = aggregate_paper(y, parts, self.part_of_dof)  # depth 0: the root part(s), eq. (8)
        n_extra = 0
        for d in range(1, int(self.depth_of_part.max()) + 1):
            # M states: the chosen DOFs of depths < d, candidate j's for depths >= d.
            Y = np.where(self.depth_of_dof < d, estimate, y)  # (M, D)
            lam = self._evaluate(score, Y).parts  # (M, K)
            n_extra += len(Y)
            est_d, chosen_d = aggregate_paper(Y, lam, self.part_of_dof)
            at_d = self.depth_of_part == d  # (K,)
            chosen[at_d] = chosen_d[at_d]
            estimate = np.where(self.depth_of_dof == d, est_d, estimate)  # fix depth d's parts
        return estimate, chosen, n_extra
