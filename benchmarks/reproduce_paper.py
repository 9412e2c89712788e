"""Reproduce Dong & DeSouza's experiments on real motion, and go beyond them.

One command (re)generates ``docs/results.md`` and the figures
``docs/figures/{figure4_likelihood,figure5_frames,error_vs_evaluations}.png``::

    .venv/bin/python benchmarks/reproduce_paper.py            # full: all sequences, seeds 0 1 2 (hours)
    .venv/bin/python benchmarks/reproduce_paper.py --quick    # smoke test: < 10 min on 2 cores

What runs (sequences, budgets and seeds come from ``benchmarks/recipes.toml``;
every other filter setting is :class:`markerless.config.TrackConfig`'s default,
read when the script runs):

1. **Sequences.** :mod:`make_sequences` renders the CMU clips once (4 views,
   noise, noisy masks, a body shape that differs from the tracker's), into a
   cache outside git; 1-view runs use camera C1 of the same render.
2. **The paper** (monocular, eq. (3) likelihood, eq. (8) aggregation):
   Table 1 — precision/recall of the coarse estimate X̂_c against the final
   estimate for (N, M) = (50, 200), (300, 200), (300, 500); Table 2 — the
   hierarchical filter against Condensation with 600, 1000, 1500 particles;
   Figure 4 — the per-frame log-likelihood of the estimate; Figure 5 — frames
   with the coarse and the fine estimate and the 3D model.
3. **Beyond the paper.** The 3D error of Condensation, the annealed particle
   filter and the hierarchical filter (both aggregation rules, both
   likelihoods) at *equal likelihood evaluations per frame*, 1 and 4 views, per
   sequence; and the 3D error against evaluations per frame for each filter.
   Budgets are matched to what the hierarchical filter *measured*: its mean
   evaluations per frame E on that sequence (mean over seeds) set
   Condensation's N = E and the APF's N = E / L.
4. **The unseen family** (``benchmarks/eval_unseen.py``, docs/unseen.md): another
   body, renderer and rigs, mirrored motion; the same filters at equal
   evaluations, in a section of its own (``--no-unseen`` leaves it out, and 5 with it).
5. **Starting from the images** (issue 22, ``benchmarks/first_pose.py``): on the
   unseen family, the first pose found without ``init_joints.csv`` and a track
   started from it against the track given the true one; two of its sequences
   without plates or with a second person in view (``benchmarks/real_footage.py``);
   the family given synthetic 2D keypoints, with and without the keypoint term
   (``benchmarks/keypoint_term.py``); and **the real recording** (issue 23,
   ``benchmarks/real.py``) from its ``init_joints.csv`` and without it, where
   ``../shared/data/real/pose2sim-static`` is present. Not in ``--quick``.

Each run (one sequence, one configuration, one seed) is tracked by
:func:`markerless.track.track_sequence`, scored by
:func:`markerless.evaluate.evaluate_run` and recorded in
``<cache>/runs/<key>/result.json``; the key hashes the configuration, the
sequence's recipe and the source of the tracking code, so an interrupted run of
this script resumes where it stopped and a code change re-tracks everything.
``--fresh`` ignores the records. Tables give mean ± sample standard deviation
over seeds of the frame-weighted mean over the sequences of a set
(:func:`markerless.metrics.pooled`, :func:`markerless.metrics.spread`).

Plots are drawn with OpenCV (no matplotlib dependency).

References
----------
- Y. Dong, G. N. DeSouza, "A new hierarchical particle filtering for markerless
  human motion capture", 2009 (Tables 1-2, Figs. 4-5; ``shared/paper/``).
- M. Isard, A. Blake, "CONDENSATION -- conditional density propagation for
  visual tracking", IJCV 29(1), 1998.
- J. Deutscher, A. Blake, I. Reid, "Articulated body motion capture by annealed
  particle filtering", CVPR 2000.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from datetime import date
from functools import cache
from pathlib import Path

import cv2
import numpy as np

from _common import chosen_sequences, machine, use_mocap_dir
from make_sequences import (RECIPES, Recipes, cache_root, code_hash, ensure_sequences, load_recipes,
                            recipe_record)
from markerless.body import load_preset
from markerless.body.fit import fit_poses
from markerless.config import TrackConfig
from markerless.evaluate import evaluate_run, load_track
from markerless.filters.hpf import aggregation_depths
from markerless.io.joints_csv import read_joints_csv
from markerless.io.run import subject_from_arrays
from markerless.io.sequence import open_sequence
from markerless.metrics import Spread, depth_split, pooled, silhouette_overlap, spread
from markerless.observe import ObserveParams, iter_observations
from markerless.outline import OUTLINE_LAYOUT, outline_polygons, project_parts, render_silhouettes
from markerless.track import initial_subject, track_sequence
from markerless.viz import BONES, PALETTE

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "results.md"
FIGURES = REPO / "docs" / "figures"
PAPER_TABLE1 = {  # (coarse, fine): (precision coarse, precision coarse+fine, recall coarse, recall coarse+fine), %
    (50, 200): (62.3, 73.8, 74.1, 87.6), (300, 200): (67.1, 74.9, 79.8, 89.3), (300, 500): (67.2, 76.3, 80.2, 91.3)}
PAPER_TABLE2 = {  # Condensation particles: (precision, recall), %  (the paper's Table 2, HumanEva-I Combo_2)
    600: (72.1, 76.3), 1000: (73.2, 78.5), 1500: (76.1, 79.1)}


# =========================================================================== runs


def config_dict(config: TrackConfig) -> dict:
    """The configuration as JSON-ready data (tuples as lists)."""
    return {f.name: (list(v) if isinstance(v := getattr(config, f.name), tuple) else v) for f in fields(config)}


def views_label(config: TrackConfig) -> str:
    return "4 views" if not config.views else ("1 view" if len(config.views) == 1 else f"{len(config.views)} views")


@dataclass(frozen=True)
class Record:
    """One finished run: which experiment and filter variant, and what ``result.json`` holds."""

    experiment: str
    label: str
    sequence: str
    config: TrackConfig
    result: dict
    tag: str = ""  # e.g. the reference budget "300+500" a matched run belongs to

    @property
    def metrics(self) -> dict:
        return self.result["metrics"]

    @property
    def seed(self) -> int:
        return self.config.seed

    @property
    def views(self) -> str:
        return views_label(self.config)

    @property
    def folder(self) -> Path:
        return Path(self.result["folder"])


class Runner:
    """Tracks and scores runs, reusing the records of earlier invocations.

    sequences: {name: (recipe, folder)}; hashes: {name: the hash of the sequence's
    recipe}, part of every run's key; root: the run cache; fresh: ignore records.
    """

    def __init__(self, sequences: dict[str, tuple[object, Path]], hashes: dict[str, str], root: Path,
                 fresh: bool = False, log=print) -> None:
        self.sequences = sequences
        self.hashes = dict(hashes)
        self.root, self.fresh, self.log = root, fresh, log
        self.code = code_hash()
        self.records: list[Record] = []
        self.tracked = 0
        self.reused = 0

    def key(self, sequence: str, config: TrackConfig) -> str:
        doc = {"sequence": self.hashes[sequence], "code": self.code, "config": config_dict(config)}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:20]

    def run(self, experiment: str, label: str, sequence: str, config: TrackConfig, tag: str = "") -> Record:
        """Track ``sequence`` with ``config`` (or load the earlier record) and keep the record."""
        folder = self.root / self.key(sequence, config)
        path = folder / "result.json"
        result = None
        if path.is_file() and not self.fresh:
            try:
                result = json.loads(path.read_text())
                self.reused += 1
            except json.JSONDecodeError:
                result = None
        if result is None:
            if folder.exists():
                shutil.rmtree(folder)  # an interrupted run: start it again
            seq = self.sequences[sequence][1]
            t0 = time.perf_counter()
            track_sequence(seq, folder, config)
            metrics = evaluate_run(folder, seq)
            track = load_track(folder)
            unique = track.get("diag_n_unique_coarse")
            result = {
                "sequence": sequence, "config": config_dict(config), "metrics": metrics.to_dict(),
                "n_unique_coarse": None if unique is None else float(np.mean(unique)),
                "wall_s": time.perf_counter() - t0, "folder": str(folder),
            }
            tmp = path.with_name("result.tmp.json")
            tmp.write_text(json.dumps(result, indent=1) + "\n")
            tmp.replace(path)  # the record appears only once the run is complete
            self.tracked += 1
            m = metrics
            self.log(f"  {experiment:6s} {label:22s} {views_label(config):7s} {config.likelihood:11s} "
                     f"{sequence:12s} seed {config.seed}: {m.mpjpe_mm:6.1f} mm, P {m.precision:.3f} R {m.recall:.3f}, "
                     f"{m.evaluations_per_frame:5.0f} eval/frame, {result['wall_s']:5.1f} s")
        record = Record(experiment, label, sequence, config, result, tag)
        self.records.append(record)
        return record

    def select(self, **where) -> list[Record]:
        """Records whose attributes equal ``where`` (experiment, label, sequence, seed, views, config fields)."""
        out = []
        for r in self.records:
            if all((getattr(r, k) if hasattr(r, k) else getattr(r.config, k)) == v for k, v in where.items()):
                out.append(r)
        return out


# =========================================================================== experiments


def tree_passes() -> int:
    """Fine-particle batches the "tree" aggregation scores (1 + the default model's tree depth)."""
    return 1 + int(aggregation_depths(load_preset("default")).max())


def limb_search_text(config) -> str:
    """How results.md names the limb search of a TrackConfig."""
    if not config.limb_search:
        return "no limb search"
    return (f"limb search {config.limb_search:g} of the fine particles on {', '.join(config.search_limbs)} "
            f"with at least {config.search_min_views} views")


PAPER_RULES = {"aggregation": "paper", "explore": 0.0, "limb_search": 0.0, "descent_rounds": 0,
               "coarse_descent_rounds": 0, "feedback": False, "fine_rounds": 1, "fine_scale": 1.0, "A": 0.2,
               "inner_edges": False}
"""The hierarchical filter's Algorithm 1 as written: eq. (8) aggregation, no exploration, no limb search, no
compass search, no feedback, one fine round with D = diag(δ), A = 0.2, the mask's outline alone in the
gradient map (the noise scale and N, M stay TrackConfig's)."""


def other_hpf(base: TrackConfig) -> tuple[str, dict]:
    """The hierarchical variant compared with the reference ``base``: (label, settings).

    The paper's rules when the reference is TrackConfig's default (greedy
    aggregation, exploration, feedback); the tree aggregation when the reference
    already follows the paper.
    """
    if base.aggregation == "paper":
        return "HPF tree", {"aggregation": "tree"}
    return "HPF paper", PAPER_RULES


def matched_configs(base: TrackConfig, evaluations: float, n_unique: float) -> dict[str, TrackConfig]:
    """Configurations whose evaluations per frame match a hierarchical run's measured ``evaluations``.

    base: the reference (hierarchical) configuration; n_unique: its mean
    distinct coarse states per frame. -> {filter label: config}: Condensation
    N = E, APF N = E / L, and the other hierarchical variant (:func:`other_hpf`)
    with fine M = (E − U − 1) / passes (its cost is U + passes·M + 1).
    """
    E = evaluations
    label, rules = other_hpf(base)
    passes = tree_passes() if rules["aggregation"] == "tree" else 1
    return {
        "Condensation": replace(base, filter="condensation", particles=max(1, round(E))),
        f"APF {base.layers} layers": replace(base, filter="apf", particles=max(1, round(E / base.layers))),
        label: replace(base, **rules, fine=max(1, round((E - n_unique - 1) / passes))),
    }


def run_matched(runner: Runner, experiment: str, sequence: str, base: TrackConfig, seeds: list[int],
                reference_label: str) -> None:
    """The reference hierarchical runs (all seeds), then the filters matched to their evaluations."""
    tag = f"{base.coarse}+{base.fine}"
    refs = [runner.run(experiment, reference_label, sequence, replace(base, seed=s), tag) for s in seeds]
    E = float(np.mean([r.metrics["evaluations_per_frame"] for r in refs]))
    U = float(np.mean([r.result["n_unique_coarse"] for r in refs]))
    for label, cfg in matched_configs(base, E, U).items():
        for s in seeds:
            runner.run(experiment, label, sequence, replace(cfg, seed=s), tag)


def run_all(runner: Runner, plan: dict, names: list[str], test: list[str], seeds: list[int]) -> None:
    """Every run of the three experiments (order: paper, equal evaluations, curve)."""
    paper = plan["paper"]
    mono = {**PAPER_RULES, "views": (paper["view"],), "likelihood": paper["likelihood"],
            "aggregation": paper["aggregation"]}
    runner.log("Tables 1-2, Figures 4-5 (the paper's setting)")
    for name in names:
        for s in seeds:
            for c, f in paper["hpf"]:
                runner.run("paper", f"HPF {c}+{f}", name, TrackConfig(filter="hpf", coarse=c, fine=f, seed=s, **mono))
            for n in paper["condensation"]:
                runner.run("paper", f"Condensation {n}", name, TrackConfig(filter="condensation", particles=n, seed=s,
                                                                           views=mono["views"], likelihood=mono["likelihood"]))
    default = TrackConfig()
    runner.log("Equal evaluations per frame")
    for views in plan["equal"]["views"]:
        for lik in plan["equal"]["likelihoods"]:
            for name in names:
                run_matched(runner, "equal", name, TrackConfig(views=tuple(views), likelihood=lik), seeds,
                            f"HPF {default.aggregation}")
    runner.log("3D error against evaluations per frame (test sequences)")
    for views in plan["curve"]["views"]:
        for c, f in plan["curve"]["hpf"]:
            for name in test:
                run_matched(runner, "curve", name, TrackConfig(views=tuple(views), coarse=c, fine=f), seeds,
                            f"HPF {default.aggregation}")


# =========================================================================== statistics


def seed_spread(records: list[Record], metric: str | Callable[[Record], float | None], sequences: list[str],
                seeds: list[int]) -> Spread:
    """Per seed, the frame-weighted mean of ``metric`` (a metrics.json key, or a function of a record)
    over ``sequences``; then mean ± std over seeds."""
    value = metric if callable(metric) else (lambda r: r.metrics.get(metric))
    values = []
    for s in seeds:
        rs = [r for r in records if r.seed == s and r.sequence in sequences]
        per_run = [value(r) for r in rs]
        if len(rs) != len(sequences) or any(v is None for v in per_run):
            continue
        values.append(pooled(per_run, [r.metrics["frames"] for r in rs]))
    return spread(values)


@cache
def depth_errors(run: str, sequence: str, camera: str) -> tuple[float, float]:
    """Mean depth and lateral 3D error (mm) of the run folder ``run`` against the truth of
    the sequence folder ``sequence``, along and across ``camera``'s line of sight (metrics.depth_split)."""
    _, estimate = read_joints_csv(Path(run) / "joints3d.csv")
    _, truth = read_joints_csv(Path(sequence) / "groundtruth.csv")
    centre = open_sequence(sequence).rig.subset([camera])[0].center
    depth, lateral = depth_split(estimate, truth[: len(estimate)], centre)
    return float(depth.mean()), float(lateral.mean())


def true_pose_overlap(folder: Path, views: list[str], radius_factor: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Silhouette precision and recall of the tracker's model *at the true pose*, per frame.

    The subject is fitted as ``markerless track`` fits it (from ``init_joints.csv``), posed by
    least squares on each frame's ground-truth joints (:func:`fit_poses`), rendered and compared
    with the observed masks as ``markerless evaluate`` does: what the precision and recall
    columns would read for a perfect tracker. views: camera names ([] = all); radius_factor
    (K,): a run's fitted radii (``track.npz`` ``shape_radius_factor``), None: the subject fit's.
    -> (F,), (F,) means over views.
    """
    sequence = open_sequence(folder)
    views = views or list(sequence.camera_names)
    rig = sequence.rig.subset(views)
    model, _, _ = initial_subject(load_preset("default"), sequence.read_init_joints()[1])
    if radius_factor is not None:
        model = model.with_sizes(radius_scale=np.asarray(radius_factor, dtype=np.float64))
    frames, truth = read_joints_csv(sequence.groundtruth_path)
    states = dict(zip(frames.tolist(), fit_poses(model, truth)))
    precision, recall = [], []
    for f, obs in iter_observations(sequence, ObserveParams(), views):
        p, r = silhouette_overlap(render_silhouettes(model, states[f], rig), obs.masks)
        precision.append(p.mean())
        recall.append(r.mean())
    return np.array(precision), np.array(recall)


def compare(a: Spread, b: Spread, lower_is_better: bool) -> str:
    """"better", "worse" or "tied" for a against b; tied when |a − b| <= sqrt(std_a² + std_b²)."""
    if a.n == 0 or b.n == 0:
        return "not measured"
    diff = a.mean - b.mean
    if abs(diff) <= math.hypot(a.std, b.std):
        return "tied"
    return "better" if (diff < 0) == lower_is_better else "worse"


def against(verdict: str) -> str:
    """The words before the other filter's name: "better than", "worse than", "tied with"."""
    return {"better": "better than", "worse": "worse than", "tied": "tied with"}.get(verdict, verdict + " against")


# =========================================================================== plots (OpenCV)

COLOURS = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148), (75, 86, 140),
           (194, 119, 227), (127, 127, 127)]
"""Line colours, BGR (the Tableau 10 palette)."""
FONT = cv2.FONT_HERSHEY_SIMPLEX


def nice_ticks(lo: float, hi: float, n: int = 6) -> np.ndarray:
    """About n round tick values (1, 2 or 5 × 10^k steps) covering [lo, hi]."""
    if not hi > lo:
        hi = lo + 1.0
    raw = (hi - lo) / max(n - 1, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    return np.arange(math.ceil(lo / step) * step, hi + 0.5 * step, step)


def log_ticks(lo: float, hi: float) -> np.ndarray:
    """1, 2, 5 × 10^k values within [lo, hi]."""
    ticks = [m * 10.0**k for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1) for m in (1, 2, 5)]
    return np.array([t for t in ticks if lo <= t <= hi])


def tick_text(v: float) -> str:
    return f"{v:,.0f}" if abs(v) >= 10 or v == int(v) else f"{v:g}"


def plot_panel(series: list[dict], title: str, xlabel: str, ylabel: str, size: tuple[int, int] = (760, 500),
               logx: bool = False, markers: bool = True) -> np.ndarray:
    """A line plot as a BGR image (H, W, 3) uint8.

    series: dicts with ``label``, ``x`` (n,), ``y`` (n,), optional ``yerr`` (n,)
    (drawn as error bars) and ``colour`` (BGR).
    """
    W, H = size
    img = np.full((H, W, 3), 255, np.uint8)
    left, right, top, bottom = 78, 16, 34, 56
    xs, ys = [np.zeros(0)], [np.zeros(0)]
    for s in series:
        y = np.asarray(s["y"], float)
        e = np.nan_to_num(np.broadcast_to(np.asarray(s.get("yerr", 0.0), float), y.shape))
        xs.append(np.asarray(s["x"], float))
        ys += [y - e, y + e]
    xs, ys = np.concatenate(xs), np.concatenate(ys)
    xs, ys = xs[np.isfinite(xs)], ys[np.isfinite(ys)]
    if xs.size == 0 or ys.size == 0:
        xs, ys = np.array([1.0, 10.0]), np.array([0.0, 1.0])
    if logx:
        x0, x1 = math.log10(xs.min() / 1.25), math.log10(xs.max() * 1.25)
    else:
        x0, x1 = float(xs.min()), float(xs.max())
        x1 = x1 if x1 > x0 else x0 + 1
    pad = 0.06 * max(float(ys.max() - ys.min()), 1e-9)
    y0, y1 = float(ys.min()) - pad, float(ys.max()) + pad

    def px(x, y):
        xv = np.log10(np.maximum(x, 1e-300)) if logx else np.asarray(x, float)
        u = left + (xv - x0) / (x1 - x0) * (W - left - right)
        v = top + (y1 - np.asarray(y, float)) / (y1 - y0) * (H - top - bottom)
        return np.stack([u, v], -1)

    grey, dark = (225, 225, 225), (40, 40, 40)
    xt = log_ticks(10**x0, 10**x1) if logx else nice_ticks(x0, x1)
    for t in xt:
        u = int(round(px(t, y0)[0]))
        cv2.line(img, (u, top), (u, H - bottom), grey, 1)
        label = tick_text(t)
        (tw, th), _ = cv2.getTextSize(label, FONT, 0.42, 1)
        cv2.putText(img, label, (u - tw // 2, H - bottom + 18), FONT, 0.42, dark, 1, cv2.LINE_AA)
    for t in nice_ticks(y0, y1):
        if not y0 <= t <= y1:
            continue
        v = int(round(px(10**x0 if logx else x0, t)[1]))
        cv2.line(img, (left, v), (W - right, v), grey, 1)
        label = tick_text(t)
        (tw, th), _ = cv2.getTextSize(label, FONT, 0.42, 1)
        cv2.putText(img, label, (left - tw - 6, v + th // 2), FONT, 0.42, dark, 1, cv2.LINE_AA)
    cv2.rectangle(img, (left, top), (W - right, H - bottom), dark, 1)
    (tw, _), _ = cv2.getTextSize(title, FONT, 0.55, 1)
    cv2.putText(img, title, ((W - tw) // 2, 22), FONT, 0.55, dark, 1, cv2.LINE_AA)
    (tw, _), _ = cv2.getTextSize(xlabel, FONT, 0.48, 1)
    cv2.putText(img, xlabel, (left + (W - left - right - tw) // 2, H - 14), FONT, 0.48, dark, 1, cv2.LINE_AA)
    (tw, th), _ = cv2.getTextSize(ylabel, FONT, 0.48, 1)
    strip = np.full((th + 10, tw + 4, 3), 255, np.uint8)
    cv2.putText(strip, ylabel, (2, th + 2), FONT, 0.48, dark, 1, cv2.LINE_AA)
    strip = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
    y_at = max(0, top + (H - top - bottom - strip.shape[0]) // 2)
    img[y_at:y_at + strip.shape[0], 4:4 + strip.shape[1]] = strip[: H - y_at]
    for i, s in enumerate(series):
        colour = s.get("colour", COLOURS[i % len(COLOURS)])
        x, y = np.asarray(s["x"], float), np.asarray(s["y"], float)
        ok = np.isfinite(x) & np.isfinite(y)
        pts = px(x[ok], y[ok])
        sub = img[top:H - bottom, left:W - right]  # draw inside the axes only
        shifted = np.round((pts - [left, top]) * 16).astype(np.int32)
        if len(shifted) > 1:
            cv2.polylines(sub, [shifted], False, colour, 2, cv2.LINE_AA, 4)
        if "yerr" in s:
            e = np.asarray(s["yerr"], float)[ok]
            lo, hi = px(x[ok], y[ok] - e), px(x[ok], y[ok] + e)
            for a, b in zip(lo, hi):
                a, b = np.round(a - [left, top]).astype(int), np.round(b - [left, top]).astype(int)
                cv2.line(sub, tuple(a), tuple(b), colour, 1, cv2.LINE_AA)
                for end in (a, b):
                    cv2.line(sub, (end[0] - 4, end[1]), (end[0] + 4, end[1]), colour, 1, cv2.LINE_AA)
        if markers:
            for p in shifted:
                cv2.circle(sub, (int(p[0]), int(p[1])), 4 * 16, colour, -1, cv2.LINE_AA, 4)
    # legend, top right inside the axes
    rows = [(s["label"], s.get("colour", COLOURS[i % len(COLOURS)])) for i, s in enumerate(series)]
    if rows:
        widths = [cv2.getTextSize(t, FONT, 0.42, 1)[0][0] for t, _ in rows]
        bw, bh = max(widths) + 40, 18 * len(rows) + 8
        x_at, y_at = W - right - bw - 8, top + 8
        cv2.rectangle(img, (x_at, y_at), (x_at + bw, y_at + bh), (255, 255, 255), -1)
        cv2.rectangle(img, (x_at, y_at), (x_at + bw, y_at + bh), grey, 1)
        for j, (text, colour) in enumerate(rows):
            yy = y_at + 16 + 18 * j
            cv2.line(img, (x_at + 6, yy - 4), (x_at + 28, yy - 4), colour, 2, cv2.LINE_AA)
            cv2.putText(img, text, (x_at + 34, yy), FONT, 0.42, dark, 1, cv2.LINE_AA)
    return img


def hstack(images: list[np.ndarray], gap: int = 8) -> np.ndarray:
    H = max(i.shape[0] for i in images)
    pad = [np.pad(i, ((0, H - i.shape[0]), (0, 0), (0, 0)), constant_values=255) for i in images]
    sep = np.full((H, gap, 3), 255, np.uint8)
    out = [pad[0]]
    for p in pad[1:]:
        out += [sep, p]
    return np.concatenate(out, axis=1)


# =========================================================================== figure 5


def crop_box(points: np.ndarray, image_size: tuple[int, int], aspect: float, margin: float = 0.25) -> tuple[float, float, float]:
    """Square-pixel crop (x0, y0, scale) around ``points (P, 2)`` with width/height ``aspect``."""
    W, H = image_size
    pts = points[np.isfinite(points).all(-1)]
    (u0, v0), (u1, v1) = pts.min(0), pts.max(0)
    h = (v1 - v0) * (1 + 2 * margin)
    w = max((u1 - u0) * (1 + 2 * margin), h * aspect)
    h = w / aspect
    return (u0 + u1) / 2 - w / 2, (v0 + v1) / 2 - h / 2, h


def tile_from_image(image: np.ndarray, box: tuple[float, float, float], tile: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Crop and resize ``image`` to ``tile (W, H)``; -> (tile image, 2×3 affine pixel map)."""
    x0, y0, h = box
    s = tile[1] / h
    A = np.array([[s, 0, -x0 * s], [0, s, -y0 * s]])
    return cv2.warpAffine(image, A, tile, flags=cv2.INTER_AREA, borderValue=(255, 255, 255)), A


def draw_outline(tile: np.ndarray, polygons: np.ndarray, A: np.ndarray, colour) -> None:
    """Draw part outlines (K, P, 2) mapped by the affine A (2×3) into ``tile`` in place."""
    mapped = polygons @ A[:, :2].T + A[:, 2]
    ok = np.isfinite(mapped).all(axis=(1, 2))
    cv2.polylines(tile, list(np.round(mapped[ok] * 16).astype(np.int32)), True, colour, 2, cv2.LINE_AA, 4)


def side_view(joints: np.ndarray, truth: np.ndarray, R_cam: np.ndarray, tile: tuple[int, int],
              mm_per_px: float) -> np.ndarray:
    """Orthographic skeletons seen from the side of camera C1 (its depth axis runs left-right).

    joints, truth (J, 3) mm; R_cam (3, 3) the camera's world-to-camera rotation.
    """
    W, H = tile
    img = np.full((H, W, 3), 255, np.uint8)
    depth = R_cam[2].copy()
    depth[2] = 0.0
    depth /= max(np.linalg.norm(depth), 1e-9)  # the camera's horizontal viewing direction
    centre = truth[0]

    def to_px(X):
        u = W / 2 + (X - centre) @ depth / mm_per_px
        v = H - 18 - X[..., 2] / mm_per_px
        return np.stack([u, v], -1)

    cv2.line(img, (0, H - 18), (W, H - 18), (200, 200, 200), 1)
    for pts, colour, width in ((to_px(truth), PALETTE.bgr("truth"), 2), (to_px(joints), PALETTE.bgr("estimate"), 2)):
        segs = np.round(pts[np.array(BONES)] * 16).astype(np.int32)
        cv2.polylines(img, list(segs), False, colour, width, cv2.LINE_AA, 4)
    cv2.putText(img, "C1 ->", (6, H - 4), FONT, 0.38, (120, 120, 120), 1, cv2.LINE_AA)
    return img


def figure5(record: Record, sequence_path: Path, n_frames: int, path: Path) -> list[int]:
    """Coarse estimate, fine estimate and side-view skeleton for ``n_frames`` frames; -> the frames shown."""
    track = load_track(record.folder)
    model = subject_from_arrays(track, record.config.body)
    seq = open_sequence(sequence_path)
    rig = seq.rig.subset(["C1"])
    frames = track["frames"]
    pick = np.unique(np.linspace(0, len(frames) - 1, n_frames + 2).round().astype(int)[1:-1])
    gt_frames, gt = read_joints_csv(seq.groundtruth_path)
    gt_index = {int(f): i for i, f in enumerate(gt_frames)}
    tile = (200, 290)
    rows: list[list[np.ndarray]] = [[], [], []]
    for i in pick:
        f = int(frames[i])
        image = seq.read_frame("C1", f)
        states = np.stack([track["diag_coarse_estimate"][i], track["states"][i]])
        polys = outline_polygons(project_parts(model, states, rig, OUTLINE_LAYOUT))[0]  # (2, K, P, 2)
        truth = gt[gt_index[f]]
        box = crop_box(np.concatenate([rig.project(truth)[0], polys.reshape(-1, 2)]), seq.image_size("C1"),
                       tile[0] / tile[1])
        for r, colour in ((0, PALETTE.bgr("outline")), (1, PALETTE.bgr("estimate"))):
            t, A = tile_from_image(image, box, tile)
            draw_outline(t, polys[r], A, colour)
            rows[r].append(t)
        rows[2].append(side_view(track["joints3d"][i], truth, rig[0].R, tile, mm_per_px=2300.0 / tile[1]))
        for r in range(3):
            (tw, th), _ = cv2.getTextSize(f"frame {f}", FONT, 0.45, 1)
            cv2.rectangle(rows[r][-1], (0, 0), (tw + 10, th + 10), (40, 40, 40), -1)
            cv2.putText(rows[r][-1], f"frame {f}", (5, th + 5), FONT, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    names = ["coarse X_c (eq. 4)", "coarse + fine X (eq. 8)", "3D, side view"]
    label_w = 28
    out_rows = []
    for r, row in enumerate(rows):
        text = np.full((label_w, tile[1], 3), 255, np.uint8)  # the row's name, then rotated
        cv2.putText(text, names[r], (6, 19), FONT, 0.5, (30, 30, 30), 1, cv2.LINE_AA)
        strip = cv2.rotate(text, cv2.ROTATE_90_COUNTERCLOCKWISE)
        out_rows.append(hstack([strip] + row, gap=4))
    img = np.concatenate([np.concatenate([r, np.full((4, r.shape[1], 3), 255, np.uint8)]) for r in out_rows])
    legend = np.full((26, img.shape[1], 3), 255, np.uint8)
    x = 8
    for word, colour in (("coarse outline", "outline"), ("final outline / estimate", "estimate"), ("ground truth", "truth")):
        cv2.line(legend, (x, 13), (x + 22, 13), PALETTE.bgr(colour), 3, cv2.LINE_AA)
        cv2.putText(legend, word, (x + 28, 18), FONT, 0.45, (30, 30, 30), 1, cv2.LINE_AA)
        x += 40 + cv2.getTextSize(word, FONT, 0.45, 1)[0][0]
    img = np.concatenate([img, legend])
    cv2.imwrite(str(path), img)
    return [int(frames[i]) for i in pick]


# =========================================================================== the document


def md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def pct(s: Spread) -> str:
    return s.format(1, 100.0)


def git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def provenance(command: str, outputs: tuple[Path, ...] = ()) -> str:
    """The command, commit, machine and date; the commit is "with uncommitted changes" if
    tracked files other than this run's own ``outputs`` differ from it."""
    commit = git("rev-parse", "--short", "HEAD")
    dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".",
                *(f":(exclude){p.resolve()}" for p in outputs))
    return (f"Command: `{command}` · commit `{commit}`{' (with uncommitted changes)' if dirty else ''} · "
            f"machine: {machine()} · date {date.today().isoformat()}")


class Report:
    """Builds docs/results.md and the figures from the runner's records."""

    def __init__(self, runner: Runner, plan: dict, seeds: list[int], quick: bool, command: str,
                 figures: Path, doc: Path) -> None:
        self.r, self.plan, self.seeds, self.quick = runner, plan, seeds, quick
        self.command, self.figures, self.doc = command, figures, doc
        self.names = list(runner.sequences)
        self.sets = {s: [n for n, (rec, _) in runner.sequences.items() if rec.set == s] for s in ("test", "tuning")}
        self.findings: list[str] = []
        self._true_pose: dict[tuple[str, tuple[str, ...]], tuple[float, float]] = {}

    # ------------------------------------------------------------------ helpers
    def frames(self, names: list[str]) -> int:
        return sum(self.r.select(experiment="paper", sequence=n, seed=self.seeds[0])[0].metrics["frames"]
                   for n in names)

    def scope(self, set_name: str, views: str = "") -> str:
        names = self.sets[set_name]
        return (f"{set_name} set: {len(names)} sequence{'s' if len(names) != 1 else ''}, {self.frames(names)} frames{views}, "
                f"seeds {', '.join(map(str, self.seeds))} (n = {len(self.seeds)}); mean ± std over seeds")

    def cell(self, metric: str | Callable[[Record], float | None], names: list[str], **where) -> Spread:
        return seed_spread(self.r.select(**where), metric, names, self.seeds)

    def true_pose(self, set_name: str, views: tuple[str, ...]) -> tuple[float, float]:
        """(precision, recall) of the model at the true pose over the set's frames (:func:`true_pose_overlap`)."""
        key = (set_name, views)
        if key not in self._true_pose:
            per_sequence = [true_pose_overlap(self.r.sequences[n][1], list(views)) for n in self.sets[set_name]]
            self._true_pose[key] = tuple(float(np.concatenate(a).mean()) for a in zip(*per_sequence))
        return self._true_pose[key]

    def true_pose_text(self, set_name: str) -> str:
        (p1, r1), (p4, r4) = self.true_pose(set_name, (self.plan["paper"]["view"],)), self.true_pose(set_name, ())
        return (f"For scale: the tracker's model *at the true pose* (the subject fitted as `markerless track` fits it, "
                f"posed on each frame's ground-truth joints by least squares) reaches precision {100 * p1:.1f} % and "
                f"recall {100 * r1:.1f} % in camera {self.plan['paper']['view']} ({100 * p4:.1f} % and {100 * r4:.1f} % "
                "over 4 views) on these frames: no tracker with this body model can score much above that. Recall is "
                "bounded by what the model does not draw or draws only roughly (hands, feet, neck, the pelvis below "
                "the hips, hair, clothes wider than the cones) and by the masks' noise, which matters most at the outline of thin "
                "limbs a few pixels wide.\n")

    # ------------------------------------------------------------------ paper
    def table1(self, set_name: str) -> str:
        names, p = self.sets[set_name], self.plan["paper"]
        rows = []
        for c, f in p["hpf"]:
            w = dict(experiment="paper", label=f"HPF {c}+{f}")
            ref = PAPER_TABLE1.get((c, f))
            rows.append([f"{c}", f"{f}", pct(self.cell("coarse_precision", names, **w)), pct(self.cell("precision", names, **w)),
                         pct(self.cell("coarse_recall", names, **w)), pct(self.cell("recall", names, **w)),
                         self.cell("mpjpe_mm", names, **w).format(0),
                         "n/a" if ref is None else f"{ref[0]} / {ref[1]}", "n/a" if ref is None else f"{ref[2]} / {ref[3]}"])
        return md_table(["coarse N", "fine M", "precision coarse %", "precision coarse+fine %", "recall coarse %",
                         "recall coarse+fine %", "3D error mm", "paper precision c / c+f", "paper recall c / c+f"], rows)

    def table2(self, set_name: str) -> str:
        names, p = self.sets[set_name], self.plan["paper"]
        rows = []
        for (c, f), n in zip(p["hpf"], p["condensation"]):
            h = dict(experiment="paper", label=f"HPF {c}+{f}")
            k = dict(experiment="paper", label=f"Condensation {n}")
            ref = PAPER_TABLE2.get(n)
            rows.append([f"{c} + {f}", f"{n}",
                         pct(self.cell("precision", names, **h)), pct(self.cell("precision", names, **k)),
                         pct(self.cell("recall", names, **h)), pct(self.cell("recall", names, **k)),
                         self.cell("mpjpe_mm", names, **h).format(0), self.cell("mpjpe_mm", names, **k).format(0),
                         f"{self.cell('evaluations_per_frame', names, **h).mean:.0f} / "
                         f"{self.cell('evaluations_per_frame', names, **k).mean:.0f}",
                         "n/a" if ref is None else f"{ref[0]} / {ref[1]}"])
        return md_table(["HPF N + M", "Condensation N", "precision HPF %", "precision Cond. %", "recall HPF %",
                         "recall Cond. %", "3D error HPF mm", "3D error Cond. mm", "evaluations/frame HPF / Cond.",
                         "paper Cond. precision / recall"], rows)

    def paper_findings(self) -> None:
        names, p = self.sets["test"], self.plan["paper"]
        for (c, f), n in zip(p["hpf"], p["condensation"]):
            h = dict(experiment="paper", label=f"HPF {c}+{f}")
            k = dict(experiment="paper", label=f"Condensation {n}")
            verdicts = []
            for metric, name, lower in (("precision", "precision", False), ("recall", "recall", False),
                                        ("mpjpe_mm", "3D error", True)):
                a, b = self.cell(metric, names, **h), self.cell(metric, names, **k)
                verdicts.append(f"{name} {compare(a, b, lower)} ({a.format(3 if metric != 'mpjpe_mm' else 0)} vs "
                                f"{b.format(3 if metric != 'mpjpe_mm' else 0)})")
            self.findings.append(f"Table 2, HPF {c}+{f} against Condensation {n} (test set, 1 view): " + "; ".join(verdicts) + ".")
        for c, f in p["hpf"]:
            w = dict(experiment="paper", label=f"HPF {c}+{f}")
            a, b = self.cell("coarse_recall", names, **w), self.cell("recall", names, **w)
            a2, b2 = self.cell("coarse_precision", names, **w), self.cell("precision", names, **w)
            self.findings.append(f"Table 1, HPF {c}+{f}: the fine level changes precision {a2.mean:.3f} → {b2.mean:.3f} and "
                                 f"recall {a.mean:.3f} → {b.mean:.3f} (the paper: precision and recall both rise by 7-14 points).")
        p1, r1 = self.true_pose("test", (p["view"],))
        self.findings.append(f"Tables 1-2, the model at the true pose (test set, camera {p['view']}): precision {p1:.3f}, recall "
                             f"{r1:.3f}, the ceiling of those columns for this body model and these masks.")

    def figure4(self) -> tuple[str, str]:
        p = self.plan["paper"]
        name = p["figure4_sequence"] if p["figure4_sequence"] in self.names else self.sets["test"][0]
        series = []
        labels = [f"HPF {c}+{f}" for c, f in p["hpf"]] + [f"Condensation {max(p['condensation'])}"]
        for i, label in enumerate(labels):
            rec = self.r.select(experiment="paper", label=label, sequence=name, seed=self.seeds[0])[0]
            ll = np.asarray(rec.metrics["per_frame_log_likelihood"], float)
            series.append(dict(label=label.replace("Condensation", "Cond."), x=np.arange(len(ll)), y=ll,
                               colour=COLOURS[i]))
        img = plot_panel(series, f"Log-likelihood of the estimate, {name}, camera C1, seed {self.seeds[0]}",
                         "frame", "log-likelihood (eq. 3)", size=(900, 460), markers=False)
        cv2.imwrite(str(self.figures / "figure4_likelihood.png"), img)
        names = self.sets["test"]
        rows = []
        best = f"Condensation {max(p['condensation'])}"
        cond = self.cell("estimate_log_likelihood", names, experiment="paper", label=best)
        verdicts = []
        for label in labels:
            s = self.cell("estimate_log_likelihood", names, experiment="paper", label=label)
            rows.append([label, s.format(2), "—" if label == best else compare(s, cond, lower_is_better=False)])
            if label != best:
                verdicts.append(f"{label} {s.format(2)} ({compare(s, cond, False)})")
        self.findings.append(f"Figure 4, mean log-likelihood of the estimate on the test set against {best} "
                             f"({cond.format(2)}): " + ", ".join(verdicts) + ". The paper found the hierarchical "
                             "filter higher even with 50 + 200 particles.")
        return name, md_table(["filter", "mean log-likelihood of the estimate (test set)", f"vs {best}"], rows)

    # ------------------------------------------------------------------ beyond
    def equal_labels(self) -> list[str]:
        default = TrackConfig()
        return ["Condensation", f"APF {default.layers} layers", f"HPF {default.aggregation}", other_hpf(default)[0]]

    def equal_table(self, set_name: str) -> str:
        names = self.sets[set_name]
        rows = []
        ref = f"HPF {TrackConfig().aggregation}"
        for lik in self.plan["equal"]["likelihoods"]:
            for label in self.equal_labels():
                row = [label + (" (reference)" if label == ref else ""), lik]
                for views in self.plan["equal"]["views"]:
                    vl = views_label(TrackConfig(views=tuple(views)))
                    w = dict(experiment="equal", label=label, likelihood=lik, views=vl)
                    row += [self.cell("mpjpe_mm", names, **w).format(1),
                            f"{self.cell('evaluations_per_frame', names, **w).mean:.0f}",
                            f"{1e3 * self.cell('seconds_per_frame', names, **w).mean:.0f}"]
                rows.append(row)
        header = ["filter", "likelihood"]
        for views in self.plan["equal"]["views"]:
            vl = views_label(TrackConfig(views=tuple(views)))
            header += [f"{vl}: 3D error mm", f"{vl}: evaluations/frame", f"{vl}: ms/frame"]
        return md_table(header, rows)

    def per_sequence_table(self, views: list[str], lik: str) -> str:
        vl = views_label(TrackConfig(views=tuple(views)))
        labels = self.equal_labels()
        rows = []
        for set_name in ("test", "tuning"):
            for name in self.sets[set_name]:
                rec = self.r.sequences[name][0]
                row = [name, rec.action, set_name, str(self.frames([name]))]
                cells = [self.cell("mpjpe_mm", [name], experiment="equal", label=l, likelihood=lik, views=vl) for l in labels]
                means = np.array([c.mean for c in cells])
                best = int(np.nanargmin(means)) if np.isfinite(means).any() else -1
                row += [f"**{c.format(1)}**" if j == best else c.format(1) for j, c in enumerate(cells)]
                rows.append(row)
        return md_table(["sequence", "action", "set", "frames"] + [f"{l} mm" for l in labels], rows)

    def depth_cells(self, label: str, lik: str, camera: str) -> tuple[Spread, Spread, Spread]:
        """3D error, its depth and its lateral part (mm) of one filter in one view, test set, equal evaluations."""
        names = self.sets["test"]
        recs = self.r.select(experiment="equal", label=label, likelihood=lik, views=views_label(TrackConfig(views=(camera,))))
        split = lambda i: lambda r: depth_errors(str(r.folder), str(self.r.sequences[r.sequence][1]), camera)[i]
        return (seed_spread(recs, "mpjpe_mm", names, self.seeds), seed_spread(recs, split(0), names, self.seeds),
                seed_spread(recs, split(1), names, self.seeds))

    def depth_table(self, camera: str) -> str:
        rows = []
        for lik in self.plan["equal"]["likelihoods"]:
            for label in self.equal_labels():
                total, depth, lateral = self.depth_cells(label, lik, camera)
                px = self.cell(lambda r: r.metrics["mpjpe_2d_px"][camera], self.sets["test"], experiment="equal",
                               label=label, likelihood=lik, views=views_label(TrackConfig(views=(camera,))))
                rows.append([label, lik, total.format(1), depth.format(1), lateral.format(1), px.format(1)])
        return md_table(["filter", "likelihood", "3D error mm", f"along {camera}'s line of sight mm",
                         "across it mm", f"2D error in {camera} px"], rows)

    def depth_findings(self, camera: str) -> None:
        lik = TrackConfig().likelihood
        cells = {l: self.depth_cells(l, lik, camera) for l in self.equal_labels()}
        parts = [f"{l}: {d.mean:.0f} mm along, {a.mean:.0f} mm across" for l, (_, d, a) in cells.items()]
        self.findings.append(f"1 view ({camera}), {lik} likelihood (test set), the mean 3D error split along and across "
                             f"the camera's line of sight: " + "; ".join(parts) + ".")

    def equal_findings(self) -> None:
        names = self.sets["test"]
        labels = self.equal_labels()
        for views in self.plan["equal"]["views"]:
            vl = views_label(TrackConfig(views=tuple(views)))
            for lik in self.plan["equal"]["likelihoods"]:
                cells = {l: self.cell("mpjpe_mm", names, experiment="equal", label=l, likelihood=lik, views=vl) for l in labels}
                order = sorted(cells, key=lambda l: cells[l].mean)
                hpfs = [l for l in labels if l.startswith("HPF")]
                best_hpf = min(hpfs, key=lambda l: cells[l].mean)
                vs = "; ".join(f"{against(compare(cells[best_hpf], cells[l], True))} {l} ({cells[l].format(1)} mm)"
                               for l in labels if not l.startswith("HPF"))
                self.findings.append(
                    f"Equal evaluations, {vl}, {lik} likelihood (test set): by 3D error, lowest first, {', '.join(order)}; "
                    f"the best hierarchical variant ({best_hpf}, {cells[best_hpf].format(1)} mm) is {vs}.")

    def curve_findings(self) -> None:
        names = self.sets["test"]
        for views in self.plan["curve"]["views"]:
            vl = views_label(TrackConfig(views=tuple(views)))
            parts = []
            for c, f in self.plan["curve"]["hpf"]:
                cells = {l: seed_spread(self.r.select(experiment="curve", label=l, views=vl, tag=f"{c}+{f}"),
                                        "mpjpe_mm", names, self.seeds) for l in self.equal_labels()}
                best_hpf = min((l for l in cells if l.startswith("HPF")), key=lambda l: cells[l].mean)
                parts.append(f"at the {c}+{f} budget {best_hpf} is {against(compare(cells[best_hpf], cells['Condensation'], True))} "
                             f"Condensation ({cells[best_hpf].format(1)} vs {cells['Condensation'].format(1)} mm)")
            self.findings.append(f"Error against evaluations, {vl} (test set): " + "; ".join(parts) + ".")

    def worst_joints(self, names: list[str], n: int = 3, **where) -> str:
        """The n joints with the largest mean error (frame-weighted over the runs of ``names``), as text."""
        records = [r for r in self.r.select(**where) if r.sequence in names and r.seed in self.seeds]
        weights = np.array([r.metrics["frames"] for r in records], dtype=float)
        joints = records[0].metrics["per_joint_mm"]
        mean = {j: float(np.average([r.metrics["per_joint_mm"][j] for r in records], weights=weights)) for j in joints}
        return ", ".join(f"{j} {mean[j]:.0f}" for j in sorted(mean, key=mean.get, reverse=True)[:n]) + " mm"

    def targets(self) -> str:
        """Issue 5's targets, and issue 21's for one view: the measured value, met or not, and what limits it
        (from the runs)."""
        test, p = self.sets["test"], self.plan["paper"]
        walking = [n for n in test if self.r.sequences[n][0].action.split(" (")[0] == "walk"]
        default = TrackConfig()
        ref = dict(experiment="equal", label=f"HPF {default.aggregation}", likelihood=default.likelihood,
                   views=views_label(TrackConfig()))
        c, f = p["hpf"][-1]
        mono = dict(experiment="paper", label=f"HPF {c}+{f}")
        p_true, r_true = self.true_pose("test", (p["view"],))
        rows = []
        for what, names, limit in ((f"4 views, walking ({', '.join(walking)}): 3D error ≤ 40 mm", walking, 40.0),
                                   ("4 views, all actions of the test set: 3D error ≤ 60 mm", test, 60.0)):
            cell = self.cell("mpjpe_mm", names, **ref)
            rows.append([what, f"{cell.format(1)} mm", "yes" if cell.mean <= limit else "no",
                         "largest per-joint errors: " + self.worst_joints(names, **ref) + ". A forearm moves the "
                         "likelihood little: at the true pose an arm with its wrist 120 mm away or more scores within "
                         "1 log unit of the true arm in 60 % of 131_01's frames (docs/tuning.md, \"The limb search\")"])
        prec, coarse = self.cell("precision", test, **mono), self.cell("coarse_precision", test, **mono)
        rows.append([f"1 view ({p['view']}), Table 2's HPF {c} + {f}: precision ≥ 0.85", prec.format(3),
                     "yes" if prec.mean >= 0.85 else "no",
                     f"the coarse estimate alone has {coarse.mean:.3f} (Table 1): the fine level's part-by-part "
                     "choice of eq. (8) lowers it, as the per-part terms are not independent (docs/algorithms.md); "
                     f"the model at the true pose has {p_true:.3f}"])
        rec = self.cell("recall", test, **mono)
        rows.append([f"1 view ({p['view']}), Table 2's HPF {c} + {f}: recall ≥ 0.90", rec.format(3),
                     "yes" if rec.mean >= 0.90 else "no",
                     f"the model at the true pose reaches {r_true:.3f}: "
                     + ("the target is above what this body model can cover of these masks" if r_true < 0.90
                        else "the search, not the model, falls short")])
        both = prec.mean >= 0.85 and rec.mean >= 0.80
        rows.append([f"1 view ({p['view']}), Table 2's HPF {c} + {f}: recall ≥ 0.80 at precision ≥ 0.85 (issue 21)",
                     f"{rec.format(3)} at {prec.format(3)}", "yes" if both else "no",
                     f"the model at the true pose: recall {r_true:.3f} at precision {p_true:.3f}"
                     + (", below the target: a ceiling of this body model on these masks" if r_true < 0.80 else "")])
        return md_table(["target", "measured", "met", "what limits it"], rows)

    def curve(self) -> str:
        names = self.sets["test"]
        panels, rows = [], []
        default = TrackConfig()
        for views in self.plan["curve"]["views"]:
            vl = views_label(TrackConfig(views=tuple(views)))
            series = []
            for i, label in enumerate(self.equal_labels()):
                xs, ys, es = [], [], []
                for c, f in self.plan["curve"]["hpf"]:
                    recs = self.r.select(experiment="curve", label=label, views=vl, tag=f"{c}+{f}")
                    if not recs:
                        continue
                    e = seed_spread(recs, "evaluations_per_frame", names, self.seeds)
                    m = seed_spread(recs, "mpjpe_mm", names, self.seeds)
                    xs.append(e.mean), ys.append(m.mean), es.append(m.std)
                    rows.append([vl, label, f"{c}+{f}", f"{e.mean:.0f}", m.format(1)])
                order = np.argsort(xs)
                series.append(dict(label=label, x=np.array(xs)[order], y=np.array(ys)[order],
                                   yerr=np.array(es)[order], colour=COLOURS[i]))
            panels.append(plot_panel(series, f"Test set, {vl}, {default.likelihood} likelihood",
                                     "likelihood evaluations per frame (log scale)", "3D error, mm (mean +- std over seeds)",
                                     size=(620, 460), logx=True))
        cv2.imwrite(str(self.figures / "error_vs_evaluations.png"), hstack(panels))
        return md_table(["views", "filter", "matched to HPF budget N+M", "evaluations/frame", "3D error mm"], rows)

    # ------------------------------------------------------------------ all
    def write(self, wall_s: float) -> None:
        self.figures.mkdir(parents=True, exist_ok=True)
        p = self.plan["paper"]
        test, tune = self.sets["test"], self.sets["tuning"]
        default = TrackConfig()
        seq_rows = []
        for n, (rec, path) in self.r.sequences.items():
            info = json.loads((path / "recipe.json").read_text())
            seq_rows.append([n, rec.clip, rec.action, rec.set, str(info["frames"]), f"{rec.segment[0]} of {rec.segment[1]}",
                             f"{rec.rig_radius:.0f}", str(rec.seed)])
        fig4_name, fig4_table = self.figure4()
        fig5_rec = self.r.select(experiment="paper", label=f"HPF {p['hpf'][-1][0]}+{p['hpf'][-1][1]}", sequence=fig4_name,
                                 seed=self.seeds[0])[0]
        shown = figure5(fig5_rec, self.r.sequences[fig4_name][1], int(p["figure5_frames"]), self.figures / "figure5_frames.png")
        curve_table = self.curve()
        self.paper_findings()
        self.equal_findings()
        self.curve_findings()
        tracked_s = sum(r.result["wall_s"] for r in {r.result["folder"]: r for r in self.r.records}.values())
        L = []
        add = L.append
        add("# Results: the hierarchical particle filter on real motion\n")
        add("<!-- Generated by benchmarks/reproduce_paper.py; do not edit by hand: rerun the command. -->\n")
        if self.quick:
            add("> **QUICK MODE (smoke test).** Only the first frames of a few sequences, "
                f"{len(self.seeds)} seeds and fewer budgets: these numbers are far too few to support any "
                "conclusion. Run `benchmarks/reproduce_paper.py` without `--quick` for the real tables.\n")
        add(provenance(self.command, (self.doc, self.figures)) + ".\n")
        n_distinct = len({r.result["folder"] for r in self.r.records})
        add(f"Wall time of this invocation: {wall_s / 60:.1f} min ({n_distinct} distinct runs, {self.r.tracked} of them "
            f"tracked now, the others read from the run cache; their tracking + scoring time: {tracked_s / 60:.1f} min).\n")
        add("## Setup\n")
        add("Every number below comes from synthetic renders of **real CMU motion** (`benchmarks/recipes.toml`, "
            "rendered by `benchmarks/make_sequences.py`): 60 fps, 4 cameras of `default_rig` (640×480), sensor noise, "
            "brightness drift, shadows, noisy foreground masks, and a rendered body whose radii and hand/foot/head sizes "
            "differ by up to ±15 % from the tracker's fitted model (DESIGN.md §7: no inverse crime). Ground truth is the "
            "motion's own 15 joints. The tracker starts from the true joints of the first frame. 1-view runs use camera "
            "C1 of the same render.\n")
        add("**Test set** (reported): " + ", ".join(test) + ". **Tuning set** (δ was learned on these clips by "
            "`benchmarks/learn_delta.py`; constants may be tuned on them): " + ", ".join(tune) + ". Tables report the "
            "test set; the tuning set is reported apart, for reference only.\n")
        add(md_table(["sequence", "clip", "action", "set", "frames", "segment", "rig radius mm", "render seed"], seq_rows) + "\n")
        add(f"Filter settings are `TrackConfig`'s defaults at the time of the run (A = {default.A}, noise_scale = "
            f"{default.noise_scale}, fine_scale = {default.fine_scale}, fine_rounds = {default.fine_rounds}, fine_shrink = "
            f"{default.fine_shrink}, explore = {default.explore:g}{' (first fine round)' if default.explore_first else ''}, "
            f"{limb_search_text(default)}, grid_scale = {default.grid_scale}, delta_scale = "
            f"{default.delta_scale}, σ_g = {default.sigma_g}, σ_r = {default.sigma_r}, σ_m = {default.sigma_m}, "
            f"gradient map {default.edge_ksize}×{default.edge_ksize} (the paper's: 5×5), "
            f"default aggregation {default.aggregation!r}, default likelihood {default.likelihood!r}), except where a "
            "table names budgets. Each cell: per seed, the mean over all frames of the set's sequences; then mean ± "
            "sample standard deviation over the seeds. Precision = |M∩S|/|M|, recall = |M∩S|/|S| of the rendered "
            "estimate M against the observed (noisy) foreground S, averaged over frames (and views). 3D error: mean "
            "Euclidean distance over the 15 joints (mm).\n")
        add("## The paper's experiments\n")
        add(f"Monocular (camera {p['view']}), the paper's eq. (3) likelihood (`{p['likelihood']}`) and aggregation rule "
            f"(`{p['aggregation']}`, eq. 8), one fine round with D = diag(δ), A = 0.2, no exploration and no feedback: "
            f"Algorithm 1 as written (the noise scale is "
            f"`TrackConfig`'s, {default.noise_scale:g} · δ). The paper's numbers (HumanEva-I Combo_2, 330 frames, real video) are given "
            "for orientation only: data, masks and model differ, so only the trends can be compared.\n")
        add("### Table 1: coarse estimate against coarse + fine\n")
        add(f"{self.scope('test', ', camera C1')}.\n")
        add(self.table1("test") + "\n")
        add(self.true_pose_text("test"))
        if tune:
            add(f"Tuning set ({self.scope('tuning', ', camera C1')}):\n")
            add(self.table1("tuning") + "\n")
        add("### Table 2: hierarchical filter against Condensation\n")
        add(f"{self.scope('test', ', camera C1')}. Evaluations per frame are measured (the hierarchical filter scores "
            "each distinct quantised coarse state once, then M fine particles and its estimate).\n")
        add(self.table2("test") + "\n")
        if tune:
            add(f"Tuning set ({self.scope('tuning', ', camera C1')}):\n")
            add(self.table2("tuning") + "\n")
        add("### Figure 4: log-likelihood of the estimate\n")
        add("![Figure 4](figures/figure4_likelihood.png)\n")
        add(f"Per-frame log-likelihood (eq. 3, camera C1) of each filter's *estimate*, rescored by "
            f"`markerless evaluate` for every filter alike, on {fig4_name}, seed {self.seeds[0]}. Mean over the test "
            f"set ({self.scope('test')}):\n")
        add(fig4_table + "\n")
        add("### Figure 5: estimates on a few frames\n")
        add("![Figure 5](figures/figure5_frames.png)\n")
        add(f"{fig4_name}, camera C1, HPF {p['hpf'][-1][0]}+{p['hpf'][-1][1]}, seed {self.seeds[0]}, frames "
            f"{', '.join(map(str, shown))}. Rows: the coarse estimate X̂_c's outline; the final estimate's outline; the "
            "estimated (orange) and true (magenta) skeletons seen orthographically from the side of C1, which shows "
            "the depth errors a single view cannot see.\n")
        add("## Beyond the paper: equal likelihood evaluations per frame\n")
        add(f"The reference is the hierarchical filter at `TrackConfig`'s default budget ({default.coarse} + "
            f"{default.fine}, aggregation `{default.aggregation}`, {default.fine_rounds} fine rounds from D = "
            f"{default.fine_scale:g} · diag(δ), A = {default.A:g}, exploration {default.explore:g}{' in the first round' if default.explore_first else ''}, "
            f"{limb_search_text(default)}, feedback "
            f"{'on' if default.feedback else 'off'}). For each sequence, views and likelihood, its measured "
            "evaluations per frame E (mean over seeds) set Condensation's N = E, the APF's N = E / "
            f"{default.layers} per layer ({default.layers} layers) and, for `{other_hpf(default)[0]}` (the paper's "
            "Algorithm 1 as written: eq. 8, one fine round, D = diag(δ), A = 0.2, no exploration, no limb search, no feedback), "
            "M = (E − U − 1) / "
            "passes (U: distinct coarse states per frame; the tree rule scores the fine set once per tree depth). "
            "ms/frame is the filter's own time per frame as each run recorded it, on the machine named above but not "
            "always idle (the records were made over several sessions, at times beside other jobs): a rough guide; "
            f"docs/performance.md has idle timings. {self.scope('test')}.\n")
        add(self.equal_table("test") + "\n")
        if tune:
            add(f"Tuning set ({self.scope('tuning')}):\n")
            add(self.equal_table("tuning") + "\n")
        add("### Per sequence\n")
        for views in self.plan["equal"]["views"]:
            vl = views_label(TrackConfig(views=tuple(views)))
            add(f"3D error (mm), {vl}, `{default.likelihood}` likelihood, equal evaluations; bold: lowest mean. "
                f"Seeds {', '.join(map(str, self.seeds))}.\n")
            add(self.per_sequence_table(views, default.likelihood) + "\n")
        for camera in [TrackConfig(views=tuple(v)).views[0] for v in self.plan["equal"]["views"] if len(v) == 1]:
            add(f"### One view: what {camera} cannot see\n")
            add(f"The 3D error of the equal-evaluation runs in camera {camera} alone, split per joint and frame into its "
                f"component along the line of sight from {camera} to the true joint (depth, which moves the joint "
                "along its own ray and so hardly changes the image) and the component across it (which the image "
                f"shows); the 2D error is the projected joints' distance in {camera}. {self.scope('test')}.\n")
            add(self.depth_table(camera) + "\n")
            add("Reading: where the depth column carries most of the error while the 2D error stays at a few "
                "pixels, the estimate fits the image and is lost in depth. Nothing in eq. (3) measures depth "
                "directly: a body that slides along the rays and a limb folded towards or away from the camera "
                "project to nearly the same silhouette, so the likelihood is flat along those directions and no "
                "filter here holds the true depth over hundreds of frames. An estimate that is one particle (the "
                "hierarchical filter's X̂) may wander along the flat directions more than a weighted mean "
                "(Condensation's); the two depth columns show by how much. The paper's Tables 1-2 measure "
                "silhouette overlap only, which cannot see this.\n")
            self.depth_findings(camera)
        add("### 3D error against likelihood evaluations per frame\n")
        add("![3D error against evaluations](figures/error_vs_evaluations.png)\n")
        add(f"Hierarchical budgets N + M = {', '.join(f'{c}+{f}' for c, f in self.plan['curve']['hpf'])} (aggregation "
            f"`{default.aggregation}`, `{default.likelihood}` likelihood); the other filters matched to each budget's "
            f"measured evaluations as above. {self.scope('test')}; error bars: std over seeds.\n")
        add(curve_table + "\n")
        add("## Targets (issues 5 and 21)\n")
        add(f"The hierarchical filter at `TrackConfig`'s defaults for the 3D targets (the reference of the equal-evaluation "
            f"tables, `{default.likelihood}` likelihood), and Table 2's monocular setting for precision and recall "
            f"({self.scope('test')}).\n")
        add(self.targets() + "\n")
        add("## Findings\n")
        add("Generated from the tables above. A difference counts only if it exceeds the combined seed spread "
            "(√(std_a² + std_b²)); otherwise the two are reported as tied. Test set only.\n")
        add("\n".join(f"- {x}" for x in self.findings) + "\n")
        self.doc.write_text("\n".join(L))


# =========================================================================== main


def experiment_plan(recipes: Recipes, quick: bool) -> dict:
    """The [experiments] tables, with the [quick.<name>] overrides in quick mode."""
    raw = recipes.raw
    plan = {k: dict(v) for k, v in raw["experiments"].items() if isinstance(v, dict)}
    if quick:
        for k, v in raw.get("quick", {}).items():
            if isinstance(v, dict) and k in plan:
                plan[k].update(v)
    default = TrackConfig().likelihood
    plan["equal"]["likelihoods"] = [default if x == "default" else x for x in plan["equal"]["likelihoods"]]
    return plan


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke test: first frames of a few sequences, 2 seeds")
    parser.add_argument("--seeds", type=int, nargs="+", help="seeds (default: recipes.toml)")
    parser.add_argument("--fresh", action="store_true", help="ignore the records of earlier runs")
    parser.add_argument("--recipes", type=Path, default=RECIPES)
    parser.add_argument("--doc", type=Path, default=DOC, help="the Markdown file to write (default docs/results.md)")
    parser.add_argument("--figures", type=Path, default=FIGURES, help="folder of the PNG figures (default docs/figures)")
    parser.add_argument("--no-unseen", dest="unseen", action="store_false",
                        help="leave out the unseen family's section (benchmarks/eval_unseen.py)")
    parser.add_argument("--mocap-dir", type=Path, default=None,
                        help="folder of the CMU BVH clips (default: $MARKERLESS_MOCAP_DIR, else ../shared/data/mocap/cmu)")
    args = parser.parse_args(argv)
    use_mocap_dir(args.mocap_dir)
    t0 = time.perf_counter()
    command = "python benchmarks/reproduce_paper.py" + ("" if argv is None and len(sys.argv) == 1 else
                                                        " " + shlex.join(sys.argv[1:] if argv is None else argv))
    recipes = load_recipes(args.recipes)
    plan = experiment_plan(recipes, args.quick)
    seeds = args.seeds or (recipes.raw["quick"]["seeds"] if args.quick else plan_seeds(recipes))
    print(f"sequences ({'quick' if args.quick else 'full'}):")
    sequences = ensure_sequences(recipes, args.quick, log=lambda m: print("  " + m))
    root = cache_root() / "runs"
    root.mkdir(parents=True, exist_ok=True)
    runner = Runner(sequences, {n: recipe_record(r, recipes.render)["hash"] for n, (r, _) in sequences.items()}, root,
                    fresh=args.fresh)
    names = list(sequences)
    test = [n for n, (r, _) in sequences.items() if r.set == "test"]
    run_all(runner, plan, names, test, seeds)
    report = Report(runner, plan, seeds, args.quick, command, args.figures, args.doc)
    report.write(time.perf_counter() - t0)
    if args.unseen:  # its own section after the test set's, from the same run cache (docs/unseen.md)
        from eval_unseen import evaluate
        from make_unseen import load_family
        section = evaluate(load_family(), args.quick, seeds=seeds, fresh=args.fresh, command=command,
                           outputs=(args.doc, args.figures), log=lambda m: print("  " + m))
        if not args.quick:  # issues 22 and 23: from the images alone, on the same family and the real recording
            section += "\n" + start_section(seeds)
        with args.doc.open("a") as fh:
            fh.write("\n" + section + "\n")
    print(f"wrote {args.doc} and figures in {args.figures} in {(time.perf_counter() - t0) / 60:.1f} min")
    for line in report.findings:
        print("  - " + line)
    return 0


def start_section(seeds: list[int]) -> str:
    """Issue 22's and 23's runs from the images alone: the unseen family's first poses and the tracks from them
    (``first_pose.py --family``), two of its sequences without plates or with a second person
    (``real_footage.py``), the family with synthetic keypoints (``keypoint_term.py``), and the real recording
    with and without its ``init_joints.csv``."""
    from first_pose import first_pose_runs, markdown
    from keypoint_term import keypoint_table
    from make_unseen import ensure_family, load_family
    from real import find_real_dir, real_table
    from real_footage import footage_runs, markdown as footage_markdown

    frames, listed, family = 60, " ".join(map(str, seeds)), load_family()
    names = [r.name for r in family.sequences]
    L = ["## Starting from the images alone (issues 22 and 23)\n",
         f"Without `init_joints.csv`, on the unseen family's sequences above, 4 views C1-C4, seeds "
         f"{', '.join(map(str, seeds))} (`python benchmarks/first_pose.py --family --seeds {listed}`): the first pose "
         "that `markerless init` finds at frame 0 (its mean joint error against the truth; `agreement` and "
         f"`ambiguous` are what it reports), then the first {frames} frames tracked twice, from the true "
         "`init_joints.csv` and without it, as `markerless track` runs them; the error of each over the last 20 of "
         "those frames. Issue 22's targets: the first pose within 50 mm on at least 90 % of the sequences, and the "
         "run without an init file within 10 mm of the run given the true one.\n",
         markdown(first_pose_runs(names, cache_root() / "unseen", seeds, frames), frames)]
    pairs = (("u_turn_noplates", "u_turn"), ("u_catch_distractor", "u_catch"))
    footage = [n for pair in pairs for n in pair]
    ensure_family(family, names=footage, variants=True)  # the variants: make_unseen.py --variants
    records = footage_runs(footage, seeds)
    L += ["### Without plates, and a second person in view\n",
          f"`python benchmarks/real_footage.py {' '.join(footage)} --seeds {listed}`: `u_turn_noplates` is `u_turn` "
          "drawn without background plates and with the person in view from the first frame (the tracker learns "
          "plates from the video, docs/algorithms.md, \"Foreground\"); `u_catch_distractor` is `u_catch` with a "
          "second person walking farther off, whom two of its cameras see (docs/unseen.md). Mask IoU: the "
          "foreground as the tracker used it (only the components near the body) against the exact masks. Issue "
          "23's target: within 15 mm of the run with plates.\n",
          footage_markdown(records, footage, seeds)]
    for variant, base in pairs:
        error = {n: np.mean([np.mean(r["error_mm"]) for r in records if r["sequence"] == n]) for n in (variant, base)}
        L.append(f"- `{variant}` against `{base}`: {error[variant] - error[base]:+.1f} mm.")
    L.append("")
    text, table = keypoint_table(chosen_sequences(False, False, True, []), [{}, {"keypoints": True}], seeds)
    wrists = table[:, :, 1].mean(axis=0)  # (2,): silhouettes only, with the keypoint term
    L += ["### Keypoints from a detector\n",
          "Each sequence of the family given synthetic detections of its true joints in `keypoints/<cam>/` "
          "(OpenPose BODY_25: no head top; 5 px of noise, 10 % dropouts, 5 % left/right swaps per pair and view, "
          "`markerless.synth.keypoints`), tracked from its `init_joints.csv` on C1-C4 with the silhouettes alone "
          "and with the keypoint term beside them (`--keypoints`; `python benchmarks/keypoint_term.py --family "
          f"--seeds {listed} --settings '{{}}' '{{\"keypoints\": true}}'`). Cells: mean 3D error / the two wrists' "
          "mean error, mm, the mean over the seeds. Issue 23's target: with the term, the wrists' error at most half "
          "of the silhouette-only run's.\n",
          text, f"- The wrists with the keypoint term: {wrists[1] / wrists[0]:.2f} of the silhouette-only run's "
          f"({wrists[1]:.1f} against {wrists[0]:.1f} mm). These detections are the true joint centres with "
          "Gaussian noise; a real detector's err together from frame to frame and sit on the body's outline, which "
          "nothing here measures, so `--keypoints` stays opt-in.\n"]
    real = find_real_dir()
    if real is None:
        return "\n".join(L + ["The real recording (`../shared/data/real/pose2sim-static`) is absent here.\n"])
    L += ["### The real recording\n",
          f"`{real.name}` (a man standing still in a T-pose, 4 cameras, 11 frames; no ground truth): the distance of "
          "the tracked joints to the hand-annotated peer `peer_manual.csv`, which its maker puts at 2-4 cm "
          f"(`python benchmarks/real.py --seeds {listed}`, and with `--no-init`, then also `--facing=-x`). Issue "
          "23's target: without `init_joints.csv`, frame 0 within 60 mm of the peer.\n",
          "From `init_joints.csv`:\n", real_table(real, seeds),
          "Without it, the first pose found from the images:\n", real_table(real, seeds, no_init=True),
          "Without it, told which way he faces (`--facing=-x`, his README's; the run asks for it, as he does not "
          "walk):\n", real_table(real, seeds, no_init=True, facing="-x")]
    return "\n".join(L)


def plan_seeds(recipes: Recipes) -> list[int]:
    return list(recipes.raw["experiments"].get("seeds", [0, 1, 2]))


if __name__ == "__main__":
    sys.exit(main())
