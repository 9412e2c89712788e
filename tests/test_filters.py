"""Tests of the tracking filters on toy likelihoods (no images, no cameras).

The toy score is a Gaussian log-likelihood around a target state whose body
part k's term depends only on part k's degrees of freedom ("independent
parts"), so the paper's bottom-up aggregation has an exact answer.  A second
toy ("chain") makes a part's term depend on the sum of the angles along its
kinematic chain, like an image would, to exercise the tree aggregation.
"""

from __future__ import annotations


import numpy as np
import pytest

from markerless.body import load_preset
from markerless.body.model import parse_preset
from markerless.dynamics import quantise
from markerless.errors import InputError
from markerless.filters import (
    FILTERS,
    APFSettings,
    CondensationSettings,
    HierarchicalParticleFilter,
    HPFSettings,
    LikelihoodResult,
)
from markerless.filters.annealing import survival_rate
from markerless.body import joint_positions, part_poses
from markerless.body.kinematics import segment_endpoints
from markerless.filters.hpf import (HELD_JOINTS, HeldMoves, aggregate_paper, aggregation_depths, compass_search,
                                    limb_masks, part_depths)
from markerless.joints import JOINT_NAMES


# ------------------------------------------------------------------ toy worlds
def _dof(name, kind, axis, lo, hi):
    return {"name": name, "kind": kind, "axis": axis, "limits": [lo, hi]}


def toy_model():
    """4 parts, 7 DOF: root (tx, tz, yaw) -> arm (1) -> hand (1); root -> leg (2)."""
    inf = float("inf")
    parts = [
        {"name": "root", "parent": "", "axis": [0, 0, 1], "length": 500.0, "radius": [100.0, 100.0],
         "dofs": [_dof("tx", "translation", [1, 0, 0], -inf, inf), _dof("tz", "translation", [0, 0, 1], 0.0, 2000.0),
                  _dof("yaw", "rotation", [0, 0, 1], -inf, inf)]},
        {"name": "arm", "parent": "root", "offset": "tip", "axis": [0, 0, -1], "length": 300.0, "radius": [40.0, 30.0],
         "dofs": [_dof("arm_flex", "rotation", [0, 1, 0], -1.0, 3.0)]},
        {"name": "hand", "parent": "arm", "offset": "tip", "axis": [0, 0, -1], "length": 100.0, "radius": [30.0, 20.0],
         "dofs": [_dof("hand_flex", "rotation", [0, 1, 0], 0.0, 2.5)]},
        {"name": "leg", "parent": "root", "axis": [0, 0, -1], "length": 800.0, "radius": [60.0, 40.0],
         "dofs": [_dof("leg_flex", "rotation", [0, 1, 0], -0.5, 2.0), _dof("leg_abd", "rotation", [1, 0, 0], -0.5, 1.0)]},
    ]
    joints = {name: ["root", "origin"] for name in JOINT_NAMES}
    return parse_preset({"model": {"name": "toy"}, "parts": parts, "joints": joints})


TOY = toy_model()
TOY_DELTA = np.array([10.0, 10.0, 0.05, 0.05, 0.05, 0.05, 0.05])
DEFAULT = load_preset("default")


def independent_score(model, target, sigma):
    """score(states (N, D)) with part k's term = −½ Σ_{d ∈ k} ((x_d − t_d)/σ_d)²."""
    pod = np.asarray(model.part_of_dof)

    def score(X):
        z = -0.5 * ((X - target) / sigma) ** 2  # (N, D)
        parts = np.zeros((len(X), model.K))
        np.add.at(parts.T, pod, z.T)  # sum each part's DOFs
        return LikelihoodResult(total=parts.sum(1), parts=parts)

    return score


def chain_score(model, target, sigma):
    """Part k's term depends on the sum of its own and its ancestors' angles (not the root's)."""
    pod, parents = np.asarray(model.part_of_dof), np.asarray(model.parents)
    rot = np.asarray(model.is_rotation)
    # chain[k, d] = 1 when DOF d (a non-root rotation) belongs to part k or an ancestor of k.
    chain = np.zeros((model.K, model.D))
    for k in range(model.K):
        a = k
        while a > 0:  # stop at the root (part 0)
            chain[k, (pod == a) & rot] = 1.0
            a = parents[a]

    def score(X):
        z = -0.5 * ((X - target) / sigma) ** 2
        parts = np.zeros((len(X), model.K))
        np.add.at(parts.T, pod, np.where(pod == 0, z, 0.0).T)  # the root: its own DOFs
        phi = (X - target) @ chain.T  # (N, K) summed chain angles, relative to the target's
        parts[:, 1:] += -0.5 * (phi[:, 1:] / sigma[rot].mean()) ** 2
        return LikelihoodResult(total=parts.sum(1), parts=parts)

    return score


class Recorder:
    """Wraps a score function and records the states of every call."""

    def __init__(self, score):
        self.score, self.calls = score, []

    def __call__(self, X):
        self.calls.append(np.array(X, copy=True))
        return self.score(X)


def run(flt, targets, make_score, sigma):
    out = [flt.step(make_score(flt.model, t, sigma)) for t in targets]
    return out


def moving_targets(model, x0, delta, n, speed=0.3):
    v = speed * delta * np.where(np.arange(model.D) % 2 == 0, 1.0, -1.0)
    return [model.clip(x0 + (t + 1) * v) for t in range(n)]


def default_x0():
    x = DEFAULT.rest_state()
    for name, value in (("root_tz", 950.0), ("l_knee_flex", 0.3), ("r_knee_flex", 0.3),
                        ("l_elbow_flex", 0.4), ("r_elbow_flex", 0.4), ("l_shoulder_abd", 0.3)):
        x[DEFAULT.dof_index(name)] = value
    return x


def toy_x0():
    return np.array([0.0, 1000.0, 0.0, 1.0, 1.0, 0.5, 0.2])


def make(kind, model, delta, **settings):
    cls, settings_cls = FILTERS[kind]
    return cls(model, delta, settings_cls(**settings))


SMALL = {
    "hpf": {"n_coarse": 60, "n_fine": 80},
    "hpf-tree": {"n_coarse": 60, "n_fine": 80, "aggregation": "tree"},
    "condensation": {"n_particles": 150},
    "apf": {"n_particles": 60, "n_layers": 3},
}


def build(name, model=TOY, delta=TOY_DELTA):
    kind = name.split("-")[0]
    return make(kind, model, delta, **SMALL[name])


# -------------------------------------------------------------- interface types
def test_likelihood_result_checks_shapes_and_converts_to_float64():
    r = LikelihoodResult(total=[1, 2], parts=[[1, 0], [1, 1]])
    assert r.total.dtype == np.float64 and r.parts.shape == (2, 2)
    with pytest.raises(ValueError):
        LikelihoodResult(total=np.zeros(3), parts=np.zeros((2, 4)))
    with pytest.raises(ValueError):
        LikelihoodResult(total=np.zeros((3, 1)), parts=np.zeros((3, 4)))


@pytest.mark.parametrize(
    "settings_cls, kwargs, field",
    [
        (HPFSettings, {"n_coarse": 0}, "n_coarse"),
        (HPFSettings, {"aggregation": "sideways"}, "aggregation"),
        (HPFSettings, {"resampling": "lottery"}, "resampling"),
        (HPFSettings, {"fine_scale": -1.0}, "fine_scale"),
        (CondensationSettings, {"estimator": "median"}, "estimator"),
        (CondensationSettings, {"n_particles": 2.5}, "n_particles"),
        (CondensationSettings, {"score_estimate": 1}, "score_estimate"),
        (APFSettings, {"survival_rate": 1.0}, "survival_rate"),
        (APFSettings, {"n_layers": 0}, "n_layers"),
    ],
)
def test_settings_are_validated(settings_cls, kwargs, field):
    with pytest.raises(InputError) as err:
        settings_cls(**kwargs)
    assert err.value.field == field


def test_paper_defaults():
    assert (HPFSettings().n_coarse, HPFSettings().n_fine, HPFSettings().A) == (300, 500, 0.2)
    assert HPFSettings().resampling == "multinomial" and HPFSettings().aggregation == "paper"
    assert (APFSettings().n_particles, APFSettings().n_layers, APFSettings().survival_rate) == (200, 5, 0.5)
    assert CondensationSettings().estimator == "mean"


def test_filter_checks_delta_state_and_score():
    with pytest.raises(InputError, match="delta"):
        HierarchicalParticleFilter(TOY, np.ones(3))
    flt = build("hpf")
    with pytest.raises(RuntimeError, match="initialise"):
        flt.step(independent_score(TOY, toy_x0(), TOY_DELTA))
    with pytest.raises(InputError):
        flt.initialise(np.zeros(2), np.random.default_rng(0))
    with pytest.raises(TypeError):
        flt.initialise(toy_x0(), np.random.RandomState(0))
    flt.initialise(toy_x0(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="expected"):
        flt.step(lambda X: LikelihoodResult(np.zeros(len(X)), np.zeros((len(X), 2))))
    with pytest.raises(TypeError):
        flt.step(lambda X: np.zeros(len(X)))


def test_default_delta_is_loaded_when_none():
    flt = HierarchicalParticleFilter(DEFAULT)
    assert flt.delta.shape == (DEFAULT.D,) and np.all(flt.delta > 0)


# ------------------------------------------------------------- hierarchical
def test_part_depths():
    np.testing.assert_array_equal(part_depths(TOY.parents), [0, 1, 2, 1])
    np.testing.assert_array_equal(part_depths(DEFAULT.parents), [0, 1, 1, 2, 1, 2, 1, 2, 1, 2, 3, 3])
    np.testing.assert_array_equal(aggregation_depths(DEFAULT), [0, 1, 1, 2, 1, 2, 1, 2, 1, 2, -1, -1])  # feet: no DOF


def test_paper_aggregation_picks_each_parts_best_particle():
    rng = np.random.default_rng(0)
    y = rng.normal(size=(50, TOY.D))
    lam = rng.normal(size=(50, TOY.K))
    est, chosen = aggregate_paper(y, lam, np.asarray(TOY.part_of_dof))
    for k in range(TOY.K):  # reference: one part at a time
        o = int(np.argmax(lam[:, k]))
        assert chosen[k] == o
        dofs = np.flatnonzero(np.asarray(TOY.part_of_dof) == k)
        np.testing.assert_array_equal(est[dofs], y[o, dofs])


def test_hpf_scores_each_distinct_coarse_state_once():
    flt = make("hpf", TOY, TOY_DELTA, n_coarse=200, n_fine=30, grid_scale=4.0)  # big cells: many repeats
    flt.initialise(toy_x0(), np.random.default_rng(1))
    sigma = 3 * TOY_DELTA
    for t, target in enumerate(moving_targets(TOY, toy_x0(), TOY_DELTA, 4)):
        rec = Recorder(independent_score(TOY, target, sigma))
        res = flt.step(rec)
        coarse_rows = rec.calls[0]
        n_unique = int(res.diagnostics["n_unique_coarse"])
        assert len(coarse_rows) == n_unique == len(np.unique(coarse_rows, axis=0))
        assert n_unique < flt.N  # repeats exist and were merged
        s = res.diagnostics["coarse_particles"]
        np.testing.assert_array_equal(quantise(s, flt.grid_step, TOY.lower, TOY.upper), s)  # on the grid
        assert {tuple(r) for r in s} == {tuple(r) for r in coarse_rows}
        # Identical coarse states share one weight: the weight is a function of the row.
        lw = res.diagnostics["coarse_log_weights"]
        _, inv = np.unique(s, axis=0, return_inverse=True)
        for u in range(n_unique):
            assert np.ptp(lw[inv.ravel() == u]) == 0.0
        # Sub-optimal estimate: the coarse particle of largest weight (eq. 4).
        np.testing.assert_array_equal(res.diagnostics["coarse_estimate"], s[np.argmax(lw)])
        assert res.diagnostics["coarse_log_likelihood"] == lw.max()
        # Calls: distinct coarse states, M fine particles, the estimate.
        assert [len(c) for c in rec.calls] == [n_unique, flt.M, 1]
        assert res.n_evaluations == n_unique + flt.M + 1


def test_hpf_paper_aggregation_is_exact_for_independent_parts():
    flt = make("hpf", TOY, TOY_DELTA, n_coarse=50, n_fine=100)
    flt.initialise(toy_x0(), np.random.default_rng(2))
    target = toy_x0() + 0.5 * TOY_DELTA
    score = independent_score(TOY, target, 2 * TOY_DELTA)
    res = flt.step(score)
    y = res.diagnostics["fine_particles"]
    lam = score(y).parts
    pod = np.asarray(TOY.part_of_dof)
    for k in range(TOY.K):
        dofs = pod == k
        np.testing.assert_array_equal(res.estimate[dofs], y[np.argmax(lam[:, k]), dofs])
    # Each part of the estimate is as good as the best fine particle for that part,
    # so the estimate beats every fine particle (exact for independent parts).
    est_parts = score(res.estimate[None]).parts[0]
    np.testing.assert_allclose(est_parts, lam.max(axis=0))
    assert res.log_likelihood == pytest.approx(score(res.estimate[None]).total[0])
    assert res.log_likelihood >= score(y).total.max()


def test_hpf_fine_particles_surround_the_coarse_estimate():
    flt = make("hpf", DEFAULT, load_default_delta(), n_coarse=40, n_fine=4000)
    flt.initialise(default_x0(), np.random.default_rng(3))
    res = flt.step(independent_score(DEFAULT, default_x0(), 2 * flt.delta))
    y, x_c = res.diagnostics["fine_particles"], res.diagnostics["coarse_estimate"]
    free = (x_c > DEFAULT.lower + 4 * flt.delta) & (x_c < DEFAULT.upper - 4 * flt.delta)
    z = (y - x_c)[:, free] / flt.delta[free]  # eq. (5): standard normal where no limit clips
    assert np.all(np.abs(z.mean(0)) < 5 / np.sqrt(len(y)))
    assert np.all(np.abs(z.std(0) - 1) < 0.06)


def test_fine_rounds_split_m_and_narrow_around_the_last_estimate():
    R, M, shrink, scale = 3, 3001, 0.6, 1.5
    flt = make("hpf", DEFAULT, load_default_delta(), n_coarse=40, n_fine=M, fine_rounds=R, fine_shrink=shrink,
               fine_scale=scale, aggregation="greedy")
    assert flt._round_sizes() == [1001, 1000, 1000]
    flt.initialise(default_x0(), np.random.default_rng(4))
    rec = Recorder(independent_score(DEFAULT, default_x0(), 2 * flt.delta))
    res = flt.step(rec)
    y = res.diagnostics["fine_particles"]  # the last round's: its row 0 is the previous round's estimate
    assert len(y) == 1000
    assert rec.score(y[:1]).total[0] <= res.log_likelihood  # the rounds never lose their best candidate
    free = (y[0] > DEFAULT.lower + 4 * flt.delta) & (y[0] < DEFAULT.upper - 4 * flt.delta)
    z = (y[1:] - y[0])[:, free] / (scale * shrink ** (R - 1) * flt.delta[free])  # eq. (5) with D shrunk twice
    assert np.all(np.abs(z.std(0) - 1) < 0.08)
    extra = int(res.diagnostics["n_evaluations_tree"])  # greedy's own evaluations, over all rounds
    assert res.n_evaluations == int(res.diagnostics["n_unique_coarse"]) + M + extra == sum(len(c) for c in rec.calls)
    assert extra <= R * (10 + int(aggregation_depths(DEFAULT).max()) + 1)  # parts with DOFs + depths per round


def load_default_delta():
    from markerless.dynamics import load_delta

    return load_delta(DEFAULT)


def test_tree_aggregation_counts_and_structure():
    flt = make("hpf", TOY, TOY_DELTA, n_coarse=40, n_fine=50, aggregation="tree")
    flt.initialise(toy_x0(), np.random.default_rng(4))
    rec = Recorder(chain_score(TOY, toy_x0() + TOY_DELTA, 2 * TOY_DELTA))
    res = flt.step(rec)
    U, M = int(res.diagnostics["n_unique_coarse"]), flt.M
    assert [len(c) for c in rec.calls] == [U, M, M, M, 1]  # depths 1 and 2 add M each
    assert res.n_evaluations == U + 3 * M + 1 and int(res.diagnostics["n_evaluations_tree"]) == 2 * M
    y, depth_of_dof = rec.calls[1], flt.depth_of_dof
    for d, Y in ((1, rec.calls[2]), (2, rec.calls[3])):
        fixed = depth_of_dof < d  # chosen DOFs, the same in every row ...
        np.testing.assert_array_equal(Y[:, fixed], np.broadcast_to(res.estimate[fixed], (M, fixed.sum())))
        np.testing.assert_array_equal(Y[:, ~fixed], y[:, ~fixed])  # ... candidates' own DOFs elsewhere
    np.testing.assert_array_equal(rec.calls[4][0], res.estimate)


def test_tree_equals_paper_for_independent_parts():
    targets = moving_targets(TOY, toy_x0(), TOY_DELTA, 5)
    est = {}
    for agg in ("paper", "tree"):
        flt = make("hpf", TOY, TOY_DELTA, n_coarse=40, n_fine=60, aggregation=agg)
        flt.initialise(toy_x0(), np.random.default_rng(5))
        est[agg] = np.array([r.estimate for r in run(flt, targets, independent_score, 2 * TOY_DELTA)])
    np.testing.assert_array_equal(est["paper"], est["tree"])


def test_tree_beats_paper_when_children_depend_on_parents():
    sigma = 2 * TOY_DELTA
    gain = []
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        ll = {}
        for agg in ("paper", "tree"):
            flt = make("hpf", TOY, TOY_DELTA, n_coarse=30, n_fine=60, aggregation=agg)
            flt.initialise(toy_x0(), np.random.default_rng(seed))
            score = chain_score(TOY, toy_x0() + 0.5 * TOY_DELTA * rng.normal(size=TOY.D), sigma)
            ll[agg] = np.mean([flt.step(score).log_likelihood for _ in range(5)])
        gain.append(ll["tree"] - ll["paper"])
    assert np.mean(gain) > 0


def test_greedy_aggregation_never_scores_below_its_start_and_reports_its_own_likelihood():
    for seed in range(3):
        flt = make("hpf", TOY, TOY_DELTA, n_coarse=40, n_fine=50, aggregation="greedy")
        flt.initialise(toy_x0(), np.random.default_rng(seed))
        rec = Recorder(chain_score(TOY, toy_x0() + 3 * TOY_DELTA, 2 * TOY_DELTA))
        res = flt.step(rec)
        coarse_ll = float(res.diagnostics["coarse_log_likelihood"])
        best_fine = float(res.diagnostics["fine_log_likelihood"].max())
        assert res.log_likelihood >= max(coarse_ll, best_fine)
        assert res.log_likelihood == pytest.approx(float(rec.score(res.estimate[None]).total[0]), abs=1e-12)
        U, M, K, depths = int(res.diagnostics["n_unique_coarse"]), flt.M, TOY.K, 3
        assert U + M < res.n_evaluations <= U + M + K + depths
        assert res.n_evaluations == sum(len(c) for c in rec.calls)
        chosen = res.diagnostics["chosen"]
        y = res.diagnostics["fine_particles"]
        for k in np.flatnonzero(chosen >= 0):  # a part that took a fine particle's DOFs has exactly them
            dofs = np.asarray(TOY.part_of_dof) == k
            np.testing.assert_array_equal(res.estimate[dofs], y[chosen[k], dofs])


def test_compass_search_climbs_one_degree_of_freedom_at_a_time_and_counts_its_evaluations():
    # coupled degrees of freedom (a ridge along x1 = −x2) around the target
    target, lower, upper = np.array([3.0, -2.0, 0.5]), np.full(3, -10.0), np.full(3, 10.0)
    calls = []

    def score(X):
        calls.append(len(X))
        d = X - target
        return -0.5 * (d[:, 0] ** 2 + 2.0 * (d[:, 1] + d[:, 2]) ** 2 + d[:, 2] ** 2)

    x0 = np.zeros(3)
    l0 = float(score(x0[None])[0])
    calls.clear()
    x, lx, n = compass_search(score, x0, l0, np.ones(3), lower, upper, rounds=40)
    assert n == sum(calls) and all(c in (1, 6) for c in calls)  # 2D per round, and 1 for the moves together
    assert lx == pytest.approx(float(score(x[None])[0]), abs=1e-12) and lx > l0
    np.testing.assert_allclose(x, target, atol=0.05)
    # at a maximum nothing improves: the steps only halve and the state stays
    x2, _, _ = compass_search(score, target.copy(), float(score(target[None])[0]), np.ones(3), lower, upper, 3)
    np.testing.assert_array_equal(x2, target)
    # clipped to the limits
    x3, _, _ = compass_search(score, x0, l0, np.ones(3), lower, np.array([1.0, 10.0, 10.0]), rounds=40)
    assert x3[0] == pytest.approx(1.0)


def test_held_root_moves_keep_the_ends_of_the_chains_in_place():
    """A root step that holds the limbs: the head, wrists and ankles stay; the torso moves as with the plain step."""
    for name in ("default", "spine"):
        model = load_preset(name)
        x = model.rest_state()
        x[model.dof_index("root_tz")] = 950.0
        for dof in ("l_elbow_flex", "r_elbow_flex", "l_knee_flex", "r_knee_flex"):
            x[model.dof_index(dof)] = 0.5
        step = np.where(model.is_rotation, 0.02, 10.0)  # (D,)
        moves = HeldMoves.of(model)
        rows = moves(x, step)  # (D, D)
        root = moves.root
        assert root.tolist() == [model.dof_index(n) for n in model.dof_names if n.startswith("root_")]
        others = np.setdiff1d(np.arange(model.D), root)
        np.testing.assert_array_equal(rows[others], np.diag(step)[others])  # the other rows: their own steps
        np.testing.assert_array_equal(np.diag(rows), step)
        trunk = np.setdiff1d(others, moves.limbs)  # a spine moves only by its own steps
        assert (rows[np.ix_(root, trunk)] == 0).all() and (len(trunk) == 0) == (name == "default")
        limb_ends = [JOINT_NAMES.index(n) for n in HELD_JOINTS if n != "head"]
        head, torso = JOINT_NAMES.index("head"), [JOINT_NAMES.index(n) for n in ("pelvis", "neck")]
        at = joint_positions(model, x[None])[0]
        for d in root:
            held = np.linalg.norm(joint_positions(model, (x + rows[d])[None])[0] - at, axis=1)  # (J,) mm
            plain = np.linalg.norm(joint_positions(model, (x + np.diag(step)[d])[None])[0] - at, axis=1)
            assert held[limb_ends].max() < 0.2 * plain[limb_ends].max()  # bent elbows and knees take it up
            assert held[head] <= plain[head] + 1e-6  # a neck cannot lengthen: the head follows a lift
            np.testing.assert_allclose(held[torso], plain[torso], atol=1e-6)  # the torso moves alike


def test_compass_search_along_given_moves():
    """With moves, step d is row d of moves(x, step): diagonal rows are the plain search."""
    target = np.array([1.0, -2.0, 0.5])
    score = lambda X: -np.sum((X - target) ** 2, axis=1)  # noqa: E731
    x0, lower, upper = np.zeros(3), np.full(3, -10.0), np.full(3, 10.0)
    plain = compass_search(score, x0, float(score(x0[None])[0]), np.ones(3), lower, upper, rounds=5)
    diag = compass_search(score, x0, float(score(x0[None])[0]), np.ones(3), lower, upper, rounds=5,
                          moves=lambda x, step: np.diag(step))
    np.testing.assert_array_equal(plain[0], diag[0])
    assert plain[1:] == diag[1:]
    turned = lambda x, step: np.array([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 0.0, 1.0]]) * step[:, None]  # noqa: E731
    x, lx, _ = compass_search(score, x0, float(score(x0[None])[0]), np.ones(3), lower, upper, 40, moves=turned)
    np.testing.assert_allclose(x, target, atol=0.05)


def test_hpf_compass_search_never_lowers_the_estimate_and_is_counted():
    for seed in range(3):
        runs = {}
        for rounds in (0, 3):
            flt = make("hpf", TOY, TOY_DELTA, n_coarse=40, n_fine=50, aggregation="greedy", descent_rounds=rounds)
            flt.initialise(toy_x0(), np.random.default_rng(seed))
            rec = Recorder(chain_score(TOY, toy_x0() + 3 * TOY_DELTA, 2 * TOY_DELTA))
            runs[rounds] = res = flt.step(rec)
            assert res.n_evaluations == sum(len(c) for c in rec.calls)
            assert res.log_likelihood == pytest.approx(float(rec.score(res.estimate[None]).total[0]), abs=1e-12)
        before, after = runs[0], runs[3]
        gain = float(after.diagnostics["descent_gain"])
        assert gain >= 0 and float(before.diagnostics["descent_gain"]) == 0
        assert after.log_likelihood == pytest.approx(before.log_likelihood + gain, abs=1e-12)  # the same draws first
        assert before.n_evaluations < after.n_evaluations <= before.n_evaluations + 3 * (2 * TOY.D + 1)


def test_hpf_compass_search_on_the_coarse_estimate_raises_it_and_is_counted():
    for seed in range(3):
        runs = {}
        for rounds in (0, 2):
            flt = make("hpf", TOY, TOY_DELTA, n_coarse=40, n_fine=50, aggregation="greedy",
                       coarse_descent_rounds=rounds)
            flt.initialise(toy_x0(), np.random.default_rng(seed))
            rec = Recorder(chain_score(TOY, toy_x0() + 3 * TOY_DELTA, 2 * TOY_DELTA))
            runs[rounds] = res = flt.step(rec)
            assert res.n_evaluations == sum(len(c) for c in rec.calls)
            x_c = res.diagnostics["coarse_estimate"]
            assert float(res.diagnostics["coarse_log_likelihood"]) == pytest.approx(
                float(rec.score(x_c[None]).total[0]), abs=1e-12)
        before, after = runs[0], runs[2]
        np.testing.assert_array_equal(before.diagnostics["coarse_scored"], after.diagnostics["coarse_scored"])
        assert after.diagnostics["coarse_log_likelihood"] >= before.diagnostics["coarse_log_likelihood"]
        assert before.n_evaluations < after.n_evaluations


def test_greedy_equals_paper_for_independent_parts():
    # Independent parts: each part's eq. (8) swap raises the total by its own gain, so all are kept.
    flt = {agg: make("hpf", TOY, TOY_DELTA, n_coarse=40, n_fine=60, aggregation=agg) for agg in ("paper", "greedy")}
    target = toy_x0() + 2 * TOY_DELTA
    for agg, f in flt.items():
        f.initialise(toy_x0(), np.random.default_rng(5))
    res = {agg: f.step(independent_score(TOY, target, 2 * TOY_DELTA)) for agg, f in flt.items()}
    y = res["paper"].diagnostics["fine_particles"]
    np.testing.assert_array_equal(y, res["greedy"].diagnostics["fine_particles"])
    assert res["greedy"].log_likelihood >= res["paper"].log_likelihood - 1e-12


def test_explore_redraws_one_rotation_within_its_limits():
    flt = make("hpf", TOY, TOY_DELTA, n_coarse=30, n_fine=100, explore=0.3)
    x0 = toy_x0()
    flt.initialise(x0, np.random.default_rng(2))
    res = flt.step(independent_score(TOY, x0, 2 * TOY_DELTA))
    y, x_c = res.diagnostics["fine_particles"], res.diagnostics["coarse_estimate"]
    far = np.abs(y - x_c) / TOY_DELTA > 6  # (M, D): beyond any eq. (5) draw
    assert far[:70].sum() == 0  # the first (1 - explore)·M rows are eq. (5)'s
    assert (far[70:].sum(axis=1) <= 1).all() and far[70:].sum() > 10  # the others: one DOF each, often far
    assert not far[:, ~np.asarray(TOY.is_rotation)].any()  # translations are never redrawn
    assert ((y >= TOY.lower) & (y <= TOY.upper)).all()
    yaw = TOY.dof_index("yaw")  # unbounded: within ±π of its value
    assert (np.abs(y[:, yaw] - x_c[yaw]) <= np.pi + 6 * TOY_DELTA[yaw]).all()


def test_explore_first_leaves_the_later_rounds_to_eq_5():
    far_in_last_round = {}
    for first in (False, True):
        flt = make("hpf", TOY, TOY_DELTA, n_coarse=30, n_fine=300, explore=0.4, explore_first=first, fine_rounds=3,
                   aggregation="greedy")
        flt.initialise(toy_x0(), np.random.default_rng(2))
        rec = Recorder(independent_score(TOY, toy_x0(), 2 * TOY_DELTA))
        res = flt.step(rec)
        y = res.diagnostics["fine_particles"]  # the last round's, around the second round's estimate y[0]
        far_in_last_round[first] = int((np.abs(y - y[0]) / TOY_DELTA > 6).any(axis=1).sum())
        first_round = rec.calls[1]  # after the coarse level's call
        assert (np.abs(first_round - res.diagnostics["coarse_estimate"]) / TOY_DELTA > 6).any(axis=1).sum() > 10
    assert far_in_last_round[True] == 0 and far_in_last_round[False] > 10


def test_explore_finds_a_limb_far_outside_the_fine_spread():
    # The arm jumps by 1.5 rad (30 δ) and its term is flat beyond 3 σ (no slope to climb, as for a limb
    # whose image no longer overlaps its outline): eq. (5) alone stays, exploration + greedy + feedback find it.
    x0 = toy_x0()
    target = x0.copy()
    target[TOY.dof_index("arm_flex")] += 1.5
    base = independent_score(TOY, target, 2 * TOY_DELTA)

    def flat_far(X):
        parts = np.maximum(base(X).parts, -4.5)  # -½ z², floored at z = 3
        return LikelihoodResult(total=parts.sum(1), parts=parts)

    final = {}
    for explore in (0.0, 0.4):
        flt = make("hpf", TOY, TOY_DELTA, n_coarse=40, n_fine=100, explore=explore, aggregation="greedy",
                   feedback=True)
        flt.initialise(x0, np.random.default_rng(8))
        for _ in range(10):
            res = flt.step(flat_far)
        final[explore] = abs(res.estimate[TOY.dof_index("arm_flex")] - target[TOY.dof_index("arm_flex")])
    assert final[0.0] > 0.5 and final[0.4] < 0.1


def test_limb_masks_are_the_named_subtrees():
    parts, dofs = limb_masks(DEFAULT, ("l_uarm", "r_thigh"))
    names = np.array(DEFAULT.part_names)
    assert set(names[parts[0]]) == {"l_uarm", "l_larm"}
    assert set(names[parts[1]]) == {"r_thigh", "r_shin", "r_foot"}  # the foot rides on the shin, with no DOF
    dof_names = np.array(DEFAULT.dof_names)
    assert set(dof_names[dofs[0]]) == {"l_shoulder_flex", "l_shoulder_abd", "l_shoulder_rot", "l_elbow_flex"}
    with pytest.raises(InputError, match="unknown parts") as err:
        limb_masks(DEFAULT, ("l_arm",))
    assert err.value.field == "explore_limbs"


def _arms_out_frame():
    """Both arms held out sideways, seen by 3 cameras; the same pose with both arms folded down."""
    from markerless.cameras import default_rig
    from markerless.likelihood import FrameScore, SilhouetteLikelihood
    from markerless.observe import observe_frame
    from markerless.outline import render_silhouettes

    truth = default_x0()
    for name, value in (("l_shoulder_abd", 1.4), ("r_shoulder_abd", 1.2), ("r_elbow_flex", 0.2)):
        truth[DEFAULT.dof_index(name)] = value
    rig = default_rig(3)
    score = FrameScore(SilhouetteLikelihood(DEFAULT, rig), observe_frame(render_silhouettes(DEFAULT, truth, rig)))
    folded = truth.copy()
    for side in ("l", "r"):
        folded[DEFAULT.dof_index(f"{side}_shoulder_abd")] = 0.0
        folded[DEFAULT.dof_index(f"{side}_elbow_flex")] = 2.6
    return truth, folded, score


def test_explore_limbs_redraws_whole_arms_onto_the_silhouettes():
    _, folded, score = _arms_out_frame()
    flt = make("hpf", DEFAULT, load_default_delta(), explore=0.4, explore_limbs=("l_uarm", "r_uarm"))
    rng = np.random.default_rng(3)
    y = np.repeat(folded[None], 40, axis=0)
    flt._explore_limbs(y, score, rng)
    _, arm_dofs = limb_masks(DEFAULT, ("l_uarm", "r_uarm"))
    changed = y != folded  # (40, D)
    assert not changed[:, ~arm_dofs.any(axis=0)].any()  # nothing but the arms moves
    assert all(changed[i][arm_dofs[0]].all() or changed[i][arm_dofs[1]].all() for i in range(40))  # a whole arm
    assert ((y >= DEFAULT.lower) & (y <= DEFAULT.upper)).all()
    R, t = part_poses(DEFAULT, y)
    start, end = segment_endpoints(DEFAULT, R, t)  # (40, K, 3)
    right = changed[:, arm_dofs[1]].any(axis=1)  # (40,) the row redrew the right arm
    arm = np.where(right[:, None], [DEFAULT.part_names.index(p) for p in ("r_uarm", "r_larm")],
                   [DEFAULT.part_names.index(p) for p in ("l_uarm", "l_larm")])  # (40, 2)
    ends = np.stack([start, end], axis=2)[np.arange(40)[:, None], arm]  # (40, 2 parts, 2 ends, 3)
    hits = score.foreground_hits(ends)  # (40, 2, 2): views in which each end lies on the foreground
    redraw = arm_dofs[right.astype(int)]  # (40, D): the same arm, drawn once, unchecked
    unchecked = np.where(redraw, rng.uniform(np.where(redraw, DEFAULT.lower, 0), np.where(redraw, DEFAULT.upper, 0)), y)
    R, t = part_poses(DEFAULT, unchecked)
    start, end = segment_endpoints(DEFAULT, R, t)
    unchecked_hits = score.foreground_hits(np.stack([start, end], axis=2)[np.arange(40)[:, None], arm])
    assert right.any() and not right.all()
    assert hits.mean() > unchecked_hits.mean() + 0.5  # the checked draws lie on the silhouettes far more often
    with pytest.raises(TypeError, match="segment_hits"):
        flt._explore_limbs(y, score.__call__, rng)


def _wrist_errors(states, truth):
    """(N, 2) distance of the left and right wrists of states (N, D) from the truth's, mm."""
    wrists = [JOINT_NAMES.index("l_wrist"), JOINT_NAMES.index("r_wrist")]
    j, t = joint_positions(DEFAULT, states)[:, wrists], joint_positions(DEFAULT, truth[None])[:, wrists]
    return np.linalg.norm(j - t, axis=-1)


def test_limb_search_finds_lost_arms_and_moves_nothing_else():
    truth, folded, score = _arms_out_frame()
    flt = make("hpf", DEFAULT, load_default_delta(), aggregation="greedy", search_limbs=("l_uarm", "r_uarm"),
               limb_search=0.4)
    assert flt.settings.search_draws == 100 and flt.settings.n_search == 200  # 0.4 · 500 over 2 limbs
    l_folded = float(score(folded[None]).total[0])
    x, lx = flt._search_limbs(score, folded, l_folded, np.random.default_rng(2), [])
    _, arm_dofs = limb_masks(DEFAULT, ("l_uarm", "r_uarm"))
    assert not (x != folded)[~arm_dofs.any(axis=0)].any()  # only the arms' rotations move
    assert (x != folded)[arm_dofs[0]].all() and (x != folded)[arm_dofs[1]].all()  # both arms were replaced
    assert lx == float(score(x[None]).total[0]) > l_folded + 1.0  # its log-likelihood, and far better
    assert (_wrist_errors(x[None], truth) < _wrist_errors(folded[None], truth)).all()  # both wrists nearer
    assert ((x >= DEFAULT.lower) & (x <= DEFAULT.upper)).all()
    held, _ = flt._search_limbs(score, truth, float(score(truth[None]).total[0]), np.random.default_rng(2), [])
    assert np.array_equal(held, truth)  # no draw beats the true arms: the estimate is kept
    strict = make("hpf", DEFAULT, load_default_delta(), aggregation="greedy", search_limbs=("l_uarm", "r_uarm"),
                  limb_search=0.4, search_margin=lx - l_folded + 1.0)
    kept, _ = strict._search_limbs(score, folded, l_folded, np.random.default_rng(2), [])
    assert np.array_equal(kept, folded)  # the same draws, none of them a margin better: kept


def test_limb_search_step_keeps_the_budget_and_recovers_folded_arms():
    truth, folded, score = _arms_out_frame()
    delta = load_default_delta()
    results = {}
    for share in (0.0, 0.4):
        flt = make("hpf", DEFAULT, delta, n_coarse=60, n_fine=200, aggregation="greedy", fine_rounds=3,
                   search_limbs=("l_uarm", "r_uarm"), limb_search=share)
        flt.initialise(folded, np.random.default_rng(4))
        rec = Recorder(score)
        res = flt.step(rec)
        assert res.n_evaluations == sum(len(c) for c in rec.calls)
        fine = sum(len(c) for c in rec.calls[1:]) - int(res.diagnostics["n_evaluations_tree"])
        assert fine == 200  # the limb search's 2 × 40 draws come out of M
        results[share] = res
    assert float(results[0.0].diagnostics["limb_search_gain"]) == 0.0
    assert float(results[0.4].diagnostics["limb_search_gain"]) > 1.0
    assert results[0.4].log_likelihood > results[0.0].log_likelihood + 1.0
    assert (_wrist_errors(results[0.4].estimate[None], truth) < _wrist_errors(results[0.0].estimate[None], truth)).all()


def test_limb_search_settings_are_checked():
    with pytest.raises(InputError) as err:
        HPFSettings(limb_search=0.4)
    assert err.value.field == "search_limbs"
    with pytest.raises(InputError) as err:
        HPFSettings(n_fine=10, fine_rounds=8, search_limbs=("l_uarm", "r_uarm"), limb_search=0.4)
    assert err.value.field == "fine_rounds" and "limb search" in str(err.value)
    with pytest.raises(InputError) as err:
        make("hpf", DEFAULT, load_default_delta(), search_limbs=("l_arm",), limb_search=0.4)
    assert err.value.field == "search_limbs"
    assert HPFSettings(n_fine=5, search_limbs=("l_uarm", "r_uarm", "l_thigh"), limb_search=0.4).n_search == 0


# ------------------------------------------------------------------ tracking
@pytest.mark.parametrize("name", ["hpf", "hpf-tree", "condensation", "apf"])
def test_filters_track_a_slowly_moving_target_on_the_default_model(name):
    delta = load_default_delta()
    kind = name.split("-")[0]
    settings = {"hpf": {}, "hpf-tree": {"aggregation": "tree"}, "condensation": {"n_particles": 800},
                "apf": {"n_particles": 200, "n_layers": 4}}[name]
    flt = make(kind, DEFAULT, delta, **settings)
    x0 = default_x0()
    flt.initialise(x0, np.random.default_rng(6))
    targets = moving_targets(DEFAULT, x0, delta, 40)
    results = run(flt, targets, independent_score, 2 * delta)
    err = np.array([np.abs(r.estimate - t) / delta for r, t in zip(results, targets)])  # (F, D) in δ
    drift = np.abs(targets[-1] - x0) / delta
    assert drift.max() > 10  # the target really moved ...
    assert err[-10:].mean() < 1.0  # ... and the estimate followed within a δ
    assert np.all(np.isfinite(err))


def test_condensation_estimators_and_counts():
    for estimator in ("mean", "max"):
        flt = make("condensation", TOY, TOY_DELTA, n_particles=100, estimator=estimator, score_estimate=True)
        flt.initialise(toy_x0(), np.random.default_rng(7))
        rec = Recorder(independent_score(TOY, toy_x0() + TOY_DELTA, 2 * TOY_DELTA))
        res = flt.step(rec)
        s, lw = res.diagnostics["particles"], res.diagnostics["log_weights"]
        if estimator == "mean":
            W = np.exp(lw - lw.max())
            np.testing.assert_allclose(res.estimate, (W / W.sum()) @ s)
        else:
            np.testing.assert_array_equal(res.estimate, s[np.argmax(lw)])
        assert [len(c) for c in rec.calls] == [100, 1] and res.n_evaluations == 101
        assert res.log_likelihood == rec.score(res.estimate[None]).total[0]


def test_condensation_without_score_estimate_reports_the_best_particle():
    flt = make("condensation", TOY, TOY_DELTA, n_particles=100)
    flt.initialise(toy_x0(), np.random.default_rng(8))
    res = flt.step(independent_score(TOY, toy_x0(), TOY_DELTA))
    assert res.n_evaluations == 100
    assert res.log_likelihood == res.diagnostics["log_weights"].max()


# ---------------------------------------------------------------------- APF
def test_apf_beta_achieves_the_survival_rate_in_every_layer():
    flt = make("apf", DEFAULT, load_default_delta(), n_particles=200, n_layers=5, survival_rate=0.5, beta_max=1e6)
    flt.initialise(default_x0(), np.random.default_rng(9))
    for target in moving_targets(DEFAULT, default_x0(), flt.delta, 3):
        rec = Recorder(independent_score(DEFAULT, target, 2 * flt.delta))
        res = flt.step(rec)
        assert [len(c) for c in rec.calls] == [200] * 5 and res.n_evaluations == 1000
        betas = res.diagnostics["betas"]
        assert np.all(betas > 0)
        np.testing.assert_allclose(res.diagnostics["survival_rates"], 0.5, atol=1e-8)
        for m, X in enumerate(rec.calls):  # recomputed from the states each layer scored
            assert survival_rate(rec.score(X).total, betas[m]) == pytest.approx(0.5, abs=1e-8)
        # The diffusion shrinks by sqrt(α) per layer (P_m = α P_{m-1}).
        std = res.diagnostics["noise_std"]
        np.testing.assert_allclose(std[1:] / std[:-1], np.sqrt(0.5))
        np.testing.assert_allclose(std[0], flt.delta)


def test_apf_layers_narrow_onto_the_peak():
    flt = make("apf", DEFAULT, load_default_delta(), n_particles=200, n_layers=5)
    flt.initialise(default_x0(), np.random.default_rng(10))
    res = flt.step(independent_score(DEFAULT, default_x0() + 2 * flt.delta, flt.delta))
    best = res.diagnostics["layer_best_log_likelihood"]
    assert best[-1] > best[0]


# ------------------------------------------------------- reproducibility
@pytest.mark.parametrize("name", list(SMALL))
def test_same_seed_gives_bit_identical_estimates(name):
    targets = moving_targets(TOY, toy_x0(), TOY_DELTA, 6)
    runs = []
    for _ in range(2):
        flt = build(name)
        flt.initialise(toy_x0(), np.random.default_rng(11))
        runs.append(np.array([r.estimate for r in run(flt, targets, independent_score, 2 * TOY_DELTA)]))
    np.testing.assert_array_equal(runs[0], runs[1])
    other = build(name)
    other.initialise(toy_x0(), np.random.default_rng(12))
    assert not np.array_equal(runs[0], [r.estimate for r in run(other, targets, independent_score, 2 * TOY_DELTA)])


@pytest.mark.parametrize("name", list(SMALL))
def test_checkpoint_and_resume_continue_bit_for_bit(name, tmp_path):
    targets = moving_targets(TOY, toy_x0(), TOY_DELTA, 8)
    score_of = lambda t: independent_score(TOY, t, 2 * TOY_DELTA)  # noqa: E731
    rng = np.random.default_rng(13)
    flt = build(name)
    flt.initialise(toy_x0(), rng)
    for t in targets[:4]:
        flt.step(score_of(t))
    np.savez(tmp_path / "ckpt.npz", **flt.get_state())
    rng_state = rng.bit_generator.state
    straight = [flt.step(score_of(t)) for t in targets[4:]]

    resumed_rng = np.random.default_rng()
    resumed_rng.bit_generator.state = rng_state
    again = build(name)
    with np.load(tmp_path / "ckpt.npz") as saved:
        again.set_state(dict(saved), resumed_rng)
    resumed = [again.step(score_of(t)) for t in targets[4:]]
    for a, b in zip(straight, resumed):
        np.testing.assert_array_equal(a.estimate, b.estimate)
        assert a.log_likelihood == b.log_likelihood and a.n_evaluations == b.n_evaluations
        assert a.diagnostics.keys() == b.diagnostics.keys()
        for k in a.diagnostics:
            np.testing.assert_array_equal(a.diagnostics[k], b.diagnostics[k])


def test_get_state_returns_copies_and_set_state_checks_shapes():
    flt = build("hpf")
    flt.initialise(toy_x0(), np.random.default_rng(14))
    flt.step(independent_score(TOY, toy_x0(), TOY_DELTA))
    state = flt.get_state()
    assert set(state) == {"particles", "log_weights", "x_hat", "x_hat_prev"}
    before = flt.get_state()["particles"].copy()
    state["particles"][:] = 0.0
    np.testing.assert_array_equal(flt.get_state()["particles"], before)
    bad = dict(state, log_weights=np.zeros(3))
    with pytest.raises(InputError) as err:
        flt.set_state(bad)
    assert err.value.field == "log_weights"
    with pytest.raises(InputError) as err:
        flt.set_state({k: v for k, v in state.items() if k != "x_hat"})
    assert err.value.field == "x_hat"
    with pytest.raises(InputError, match="generator"):
        build("hpf").set_state(state)


@pytest.mark.parametrize("name", list(SMALL))
def test_filters_survive_nan_and_impossible_scores(name):
    flt = build(name)
    flt.initialise(toy_x0(), np.random.default_rng(15))
    base = independent_score(TOY, toy_x0(), TOY_DELTA)

    def flaky(X):
        r = base(X)
        total, parts = r.total.copy(), r.parts.copy()
        total[::3], parts[::3] = np.nan, np.nan
        total[1::3] = -np.inf
        return LikelihoodResult(total, parts)

    for _ in range(3):
        res = flt.step(flaky)
        assert np.all(np.isfinite(res.estimate))
