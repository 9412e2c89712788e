"""Track the unseen family (docs/unseen.md) and print its Markdown section.

    .venv/bin/python benchmarks/eval_unseen.py                          # every sequence, 3 filters, seeds 0 1 2
    .venv/bin/python benchmarks/eval_unseen.py --filters hpf --seeds 0  # the hierarchical filter alone
    .venv/bin/python benchmarks/eval_unseen.py --only u_walk_a u_boxing --out section.md
    .venv/bin/python benchmarks/eval_unseen.py --quick                  # smoke test

Sequences come from ``benchmarks/make_unseen.py`` (rendered if missing or stale).
Per sequence and seed, the hierarchical filter runs with ``TrackConfig``'s
defaults on the four headline views; Condensation (N = E) and the annealed
particle filter (N = E / layers) run at its measured evaluations per frame E
(mean over the seeds), exactly as ``benchmarks/reproduce_paper.py`` matches them
on the test set (:func:`reproduce_paper.matched_configs`). ``--all-views``
adds the same on every camera of each rig. Runs are tracked and cached by
reproduce_paper's :class:`~reproduce_paper.Runner` in the same run cache
(``$MARKERLESS_CACHE/runs``), keyed by the sequence's recipe hash, the
configuration and the tracking code, so a second invocation only reads them.

The section holds: the sequences; the 3D error per sequence and filter with
its winner; the family's mean and its walking mean; the error per joint; the
frame-0 error from the true ``init_joints.csv`` and the fitted model's residuals
there (its capacity); the foreground masks' IoU against the exact masks
(:func:`mask_iou_table`); and issue 21's targets for this family.
``reproduce_paper.py`` appends the same section to ``docs/results.md``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from scipy.stats import spearmanr

from _common import truth_errors, use_mocap_dir
from make_sequences import cache_root, code_hash
from make_unseen import RECIPES, Family, UnseenRecipe, ensure_family, load_family, recipe_record
from markerless.config import TrackConfig
from markerless.errors import InputError
from markerless.io.joints_csv import read_joints_csv
from markerless.io.sequence import open_sequence
from markerless.joints import JOINT_NAMES
from markerless.metrics import Spread, spread
from markerless.observe import ObserveParams, iter_observations, mask_iou
from reproduce_paper import REPO, Runner, compare, matched_configs, md_table, provenance, seed_spread, true_pose_overlap
from unseen.sequence import TRUTH

EXPERIMENT = "unseen"
FILTERS = ("hpf", "condensation", "apf")
TARGETS = {"mean_mm": 45.0, "walking_mm": 35.0, "joint_mm": 80.0, "ahead": 0.8, "frame0_mm": 10.0, "evaluations": 850,
           "spearman": 0.5}
"""Issue 21's "done when" for this family: 4 views, at most 850 evaluations per frame, seeds 0-2; and issue 23's
for the joint spread."""


def labels(filters: tuple[str, ...]) -> dict[str, str]:
    """Table label of each filter name."""
    names = {"hpf": "HPF", "condensation": "Condensation", "apf": f"APF {TrackConfig().layers} layers"}
    return {f: names[f] for f in filters}


def view_sets(recipe: UnseenRecipe, all_views: bool) -> list[tuple[str, tuple[str, ...]]]:
    """(tag, camera names): the headline views, and every camera when ``all_views``."""
    sets = [("4 views", recipe.headline)]
    every = tuple(f"C{i + 1}" for i in range(recipe.spec.rig.cameras))
    if all_views and len(every) > len(recipe.headline):
        sets.append(("all views", every))
    return sets


def run_family(runner: Runner, seeds: list[int], filters: tuple[str, ...], all_views: bool) -> None:
    """The hierarchical runs of every sequence (all seeds), then the other filters at its evaluations."""
    names = labels(filters)
    for name, (recipe, _) in runner.sequences.items():
        for tag, views in view_sets(recipe, all_views):
            base = TrackConfig(views=views)
            refs = [runner.run(EXPERIMENT, "HPF", name, replace(base, seed=s), tag) for s in seeds]
            others = [f for f in filters if f != "hpf"]
            if not others:
                continue
            E = float(np.mean([r.metrics["evaluations_per_frame"] for r in refs]))
            U = float(np.mean([r.result["n_unique_coarse"] for r in refs]))
            matched = matched_configs(base, E, U)
            for f in others:
                for s in seeds:
                    runner.run(EXPERIMENT, names[f], name, replace(matched[names[f]], seed=s), tag)


# --------------------------------------------------------------------------- masks


def sequence_mask_iou(folder: Path, cameras: tuple[str, ...], params: ObserveParams) -> dict[str, float]:
    """Mean IoU over frames of the foreground the tracker computes (plates, or MOG2 without them) against
    the exact masks in ``truth/masks``, per camera: {camera: IoU}."""
    sequence = open_sequence(folder)
    iou = {c: [] for c in cameras}
    for f, obs in iter_observations(sequence, params, cameras):
        for v, cam in enumerate(cameras):
            truth = cv2.imread(str(folder / TRUTH / "masks" / cam / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
            if truth is None:
                raise InputError("missing exact mask", path=folder / TRUTH / "masks" / cam, frame=f)
            iou[cam].append(mask_iou(obs.masks[v], truth > 0))
    return {c: float(np.mean(v)) for c, v in iou.items()}


def mask_iou_table(sequences: dict[str, tuple[UnseenRecipe, Path]], hashes: dict[str, str],
                   cache: Path | None = None) -> dict[str, dict]:
    """Per sequence, on its headline views: ``iou`` — :func:`sequence_mask_iou` per camera — and
    ``true_pose`` — the (precision, recall) of the tracker's model at the true pose against the
    foreground the tracker computes (:func:`reproduce_paper.true_pose_overlap`: its ceiling). Cached
    beside the runs, keyed by the sequence's recipe hash and the tracking code."""
    cache = cache_root() / "unseen_iou" if cache is None else cache
    cache.mkdir(parents=True, exist_ok=True)
    params = TrackConfig().observe_params
    out = {}
    for name, (recipe, folder) in sequences.items():
        key = json.dumps(["iou, true pose", hashes[name], code_hash(), repr(params)])
        key = hashlib.sha256(key.encode()).hexdigest()[:20]
        path = cache / f"{key}.json"
        if path.is_file():
            out[name] = json.loads(path.read_text())
        else:
            precision, recall = true_pose_overlap(folder, list(recipe.headline))
            out[name] = {"iou": sequence_mask_iou(folder, recipe.headline, params),
                         "true_pose": [float(precision.mean()), float(recall.mean())]}
            path.write_text(json.dumps(out[name]) + "\n")
    return out


# --------------------------------------------------------------------------- the section


class UnseenReport:
    """The Markdown section of the unseen family, from the runner's records."""

    def __init__(self, runner: Runner, seeds: list[int], filters: tuple[str, ...], iou: dict[str, dict[str, float]],
                 quick: bool) -> None:
        self.r, self.seeds, self.iou, self.quick = runner, seeds, iou, quick
        self.labels = list(labels(filters).values())
        self.names = list(runner.sequences)
        self.tags = sorted({r.tag for r in runner.records}, key=lambda t: t != "4 views")

    def records(self, label: str, tag: str = "4 views") -> list:
        return self.r.select(experiment=EXPERIMENT, label=label, tag=tag)

    def cell(self, label: str, names: list[str], metric="mpjpe_mm", tag: str = "4 views") -> Spread:
        return seed_spread(self.records(label, tag), metric, names, self.seeds)

    def walking(self) -> list[str]:
        return [n for n in self.names if self.r.sequences[n][0].action.split(" (")[0] == "walk"]

    def sequences_table(self) -> str:
        rows = []
        for name, (rec, folder) in self.r.sequences.items():
            info = json.loads((folder / "recipe.json").read_text())["render"]
            m = rec.spec.motion
            hfov = [info["hfov_deg"][c] for c in info["headline"]]
            dist = list(info["camera_distance_mm"].values())
            height = list(info["camera_height_mm"].values())
            rows.append([name, rec.action, f"{rec.clip} ({rec.source_set})", "yes" if m.mirror else "no",
                         f"{m.start}-{m.start + m.frames - 1}", str(info["frames"]), str(len(info["cameras"])),
                         "×".join(map(str, info["image_size"])), f"{min(hfov):.0f}-{max(hfov):.0f}",
                         f"{min(dist) / 1000:.1f}-{max(dist) / 1000:.1f}", f"{min(height) / 1000:.1f}-{max(height) / 1000:.1f}",
                         str(rec.spec.seed)])
        return md_table(["sequence", "action", "clip (its set)", "mirrored", "frames of the clip (60 fps)", "frames",
                         "cameras", "image", "headline field of view °", "camera distance m", "camera height m",
                         "render seed"], rows)

    def error_table(self, tag: str) -> str:
        """Per sequence and filter: 3D error, bold lowest, the winner and HPF against the best other."""
        rows = []
        for name in self.names:
            cells = [self.cell(l, [name], tag=tag) for l in self.labels]
            means = np.array([c.mean for c in cells])
            best = int(np.nanargmin(means)) if np.isfinite(means).any() else -1
            row = [name, self.r.sequences[name][0].action, str(self.frames([name], tag))]
            row += [f"**{c.format(1)}**" if j == best else c.format(1) for j, c in enumerate(cells)]
            others = [(c, l) for c, l in zip(cells[1:], self.labels[1:]) if c.n]
            verdict = "n/a"
            if cells[0].n and others:
                c, l = min(others, key=lambda x: x[0].mean)
                verdict = f"{compare(cells[0], c, True)} ({l})"
            rows.append(row + [self.labels[best] if best >= 0 else "n/a", verdict])
        pooled = [self.cell(l, self.names, tag=tag) for l in self.labels]
        walk = [self.cell(l, self.walking(), tag=tag) for l in self.labels]
        evals = [self.cell(l, self.names, "evaluations_per_frame", tag) for l in self.labels]
        means = np.array([c.mean for c in pooled])
        best = int(np.nanargmin(means)) if np.isfinite(means).any() else -1
        rows.append(["**family**", "all", str(self.frames(self.names, tag))]
                    + [f"**{c.format(1)}**" if j == best else c.format(1) for j, c in enumerate(pooled)] + ["", ""])
        rows.append(["walking", ", ".join(self.walking()), str(self.frames(self.walking(), tag))]
                    + [c.format(1) for c in walk] + ["", ""])
        rows.append(["evaluations / frame", "", ""] + [f"{e.mean:.0f}" if e.n else "n/a" for e in evals] + ["", ""])
        header = ["sequence", "action", "frames"] + [f"{l} mm" for l in self.labels] + ["lowest", "HPF against the best other"]
        return md_table(header, rows)

    def frames(self, names: list[str], tag: str = "4 views") -> int:
        recs = {r.sequence: r.metrics["frames"] for r in self.records("HPF", tag)}
        return sum(recs.get(n, 0) for n in names)

    def joint_table(self) -> str:
        rows = []
        for j in JOINT_NAMES:
            rows.append([j] + [self.cell(l, self.names, lambda r, j=j: r.metrics["per_joint_mm"][j]).format(1)
                               for l in self.labels])
        return md_table(["joint"] + [f"{l} mm" for l in self.labels], rows)

    def frame0(self) -> tuple[str, Spread]:
        """Per sequence, the HPF's frame-0 error and the fit residuals; and over the family (per seed, mean over
        the sequences; then mean ± std over seeds)."""
        rows = []
        for name in self.names:
            recs = [r for r in self.records("HPF") if r.sequence == name and r.seed in self.seeds]
            first = spread([r.metrics["per_frame_mm"][0] for r in recs])
            residual = self.residuals(recs[0]) if recs else None
            rows.append([name, first.format(1)] + (["n/a"] * 4 if residual is None else
                        [f"{residual.mean():.1f}", f"{residual[0]:.1f}", f"{residual[1]:.1f}",
                         f"{JOINT_NAMES[int(residual.argmax())]} {residual.max():.1f}"]))
        per_seed = []
        for s in self.seeds:
            firsts = [r.metrics["per_frame_mm"][0] for r in self.records("HPF") if r.seed == s and r.sequence in self.names]
            if len(firsts) == len(self.names):
                per_seed.append(float(np.mean(firsts)))
        return md_table(["sequence", "HPF frame-0 3D error mm (mean ± std over seeds)", "model fit residual mm (mean)",
                         "pelvis", "neck", "largest"], rows), spread(per_seed)

    @staticmethod
    def residuals(record) -> np.ndarray | None:
        path = record.folder / "track.npz"
        if not path.is_file():
            return None
        with np.load(path, allow_pickle=False) as npz:
            return np.asarray(npz["init_residuals_mm"], float)

    def iou_table(self) -> str:
        rows = []
        for name in self.names:
            if name not in self.iou:
                continue
            per, (precision, recall) = self.iou[name]["iou"], self.iou[name]["true_pose"]
            worst = min(per, key=per.get)
            source = "plates" if open_sequence(self.r.sequences[name][1]).has_background(worst) else "MOG2"
            hpf = [r for r in self.records("HPF") if r.sequence == name]
            rows.append([name, source, f"{np.mean(list(per.values())):.3f}", f"{worst} {per[worst]:.3f}",
                         f"{precision:.3f} / {recall:.3f}",
                         spread([r.metrics["precision"] for r in hpf]).format(3) + " / "
                         + spread([r.metrics["recall"] for r in hpf]).format(3)])
        return md_table(["sequence", "foreground from", "mask IoU, headline views (mean over frames)", "worst view",
                         "the tracker's model at the true pose: precision / recall", "HPF: precision / recall"], rows)

    def spread_table(self) -> tuple[str, float]:
        """Per sequence (its seeds pooled), the Spearman rank correlation between the hierarchical filter's joint
        spread (``track.npz`` ``joint_spread_mm``, F × J) and its true joint errors; and over every run pooled."""
        pairs = {}
        for r in self.records("HPF"):
            if r.sequence in self.names and r.seed in self.seeds:
                with np.load(r.folder / "track.npz", allow_pickle=False) as npz:
                    spread_mm = np.asarray(npz["joint_spread_mm"], float)
                frames, joints = read_joints_csv(r.folder / "joints3d.csv")
                error = truth_errors(self.r.sequences[r.sequence][1], frames, joints)
                pairs.setdefault(r.sequence, []).append((spread_mm.ravel(), error.ravel()))
        rows = []
        for name in self.names:
            if name in pairs:
                s, e = (np.concatenate(x) for x in zip(*pairs[name]))
                rows.append([name, f"{spearmanr(s, e).statistic:.2f}", f"{s.mean():.1f}", f"{e.mean():.1f}"])
        every = [p for name in pairs for p in pairs[name]]
        s, e = (np.concatenate(x) for x in zip(*every)) if every else (np.zeros(0), np.zeros(0))
        pooled = float(spearmanr(s, e).statistic) if s.size > 1 else float("nan")
        rows.append(["**family**", f"**{pooled:.3f}**", f"{s.mean():.1f}" if s.size else "n/a",
                     f"{e.mean():.1f}" if e.size else "n/a"])
        return md_table(["sequence", "Spearman, spread against error", "mean spread mm", "mean error mm"], rows), pooled

    def targets(self, frame0: Spread, spearman: float) -> str:
        hpf = "HPF"
        mean, walk = self.cell(hpf, self.names), self.cell(hpf, self.walking())
        joints = {j: self.cell(hpf, self.names, lambda r, j=j: r.metrics["per_joint_mm"][j]).mean for j in JOINT_NAMES}
        worst = max(joints, key=joints.get) if joints else None
        others = [l for l in self.labels if l != hpf]
        ahead = [all(self.cell(hpf, [n]).mean < self.cell(l, [n]).mean for l in others) for n in self.names]
        ahead_mean = all(mean.mean < self.cell(l, self.names).mean for l in others)
        rows = [
            [f"3D error, all actions ≤ {TARGETS['mean_mm']:g} mm", mean.format(1), _met(mean.mean <= TARGETS["mean_mm"])],
            [f"3D error, walking ≤ {TARGETS['walking_mm']:g} mm", walk.format(1), _met(walk.mean <= TARGETS["walking_mm"])],
            [f"no joint's mean above {TARGETS['joint_mm']:g} mm", f"worst: {worst} {joints[worst]:.1f} mm" if worst else "n/a",
             _met(worst is not None and joints[worst] <= TARGETS["joint_mm"])],
        ]
        if others:
            share = float(np.mean(ahead)) if ahead else float("nan")
            rows.append([f"HPF ahead of {' and '.join(others)} on ≥ {TARGETS['ahead']:.0%} of the sequences, and in the mean",
                         f"{sum(ahead)} of {len(ahead)} ({share:.0%}); in the mean: {'yes' if ahead_mean else 'no'}",
                         _met(share >= TARGETS["ahead"] and ahead_mean)])
        rows.append([f"frame-0 error from the true init_joints.csv ≤ {TARGETS['frame0_mm']:g} mm", f"{frame0.mean:.1f} mm",
                     _met(frame0.mean <= TARGETS["frame0_mm"])])
        evals = self.cell(hpf, self.names, "evaluations_per_frame")  # lost-track searches included
        rows.append([f"at most {TARGETS['evaluations']} evaluations per frame (lost-track searches included)",
                     f"{evals.mean:.0f}", _met(evals.mean <= TARGETS["evaluations"])])
        rows.append([f"joint spread against the true error: Spearman ≥ {TARGETS['spearman']:g} (issue 23)",
                     f"{spearman:.3f}", _met(spearman >= TARGETS["spearman"])])
        return md_table(["target (issue 21; the last, issue 23)", "measured (HPF, 4 views)", "met"], rows)

    def markdown(self, command: str, outputs: tuple[Path, ...] = ()) -> str:
        """The section; ``outputs``: files this run writes, not counted as uncommitted changes."""
        L = ["## The unseen family: bodies, cameras and motions no setting has seen\n"]
        if self.quick:
            L.append("> **QUICK MODE (smoke test).** The first frames of two sequences: far too few for any conclusion.\n")
        inside = tuple(p for p in outputs if p.resolve().is_relative_to(REPO))  # git cannot exclude paths outside
        L.append(provenance(command, inside) + ".\n")
        L.append("A second synthetic family, kept apart from tuning (docs/unseen.md, `benchmarks/unseen.toml`, rendered by "
                 "`benchmarks/make_unseen.py`): CMU clips of both sets **mirrored left-right** in windows of their own, at "
                 "new headings; a body of round cones, ellipsoids and boxes posed by the whole BVH skeleton (a torso that "
                 "bends with the spine, hands, feet, hair, random proportions and clothes); ray-cast in a room of its own "
                 "with a drifting light, soft shadows, flicker, noise and JPEG; rigs of 4-8 cameras with their own "
                 "heights, distances, focal lengths and lens distortion. The tracker gets images and background plates, "
                 "never masks, and starts from the true joints of frame 0. Every filter setting is `TrackConfig`'s "
                 "default; Condensation and the APF run at the hierarchical filter's measured evaluations per frame. "
                 f"Seeds {', '.join(map(str, self.seeds))}; each cell is the mean ± sample std over the seeds of the "
                 "frame-weighted mean 3D error (mm, 15 joints).\n")
        L.append(self.sequences_table() + "\n")
        L.append("Actions are those of the clips in `recipes.toml`; the \"walks\" come from CMU 131_01, the "
                 "database's \"Michael Jackson styled\" start-walk-stop (crouches, arms raised to the head), the "
                 "\"walking\" rows below pool them.\n")
        for tag in self.tags:
            L.append(f"### 3D error per sequence, {tag}\n")
            L.append(self.error_table(tag) + "\n")
        L.append("### 3D error per joint, 4 views (all sequences)\n")
        L.append(self.joint_table() + "\n")
        L.append("### Frame 0: from the true joints\n")
        L.append("The hierarchical filter's 3D error at frame 0, where `init_joints.csv` holds the true joints, and the "
                 "residuals of the tracker's model fitted to them (`track.npz`'s `init_residuals_mm`: what the model can "
                 "reach at all). A run reports that fitted pose at the frame the file gives "
                 "(`TrackConfig.start_as_given`, docs/algorithms.md), so the two agree.\n")
        table, frame0 = self.frame0()
        L.append(table + "\n")
        L.append("### Foreground masks\n")
        L.append("The masks the tracker computes from the images (background subtraction against the plates, "
                 "`markerless.observe`) against the exact masks of the render (`truth/masks`); and the silhouette "
                 "precision and recall against those masks of the tracker's model *at the true pose* (fitted to "
                 "`init_joints.csv` as `markerless track` fits it, posed by least squares on each frame's true "
                 "joints: the ceiling of those columns for this model) beside the hierarchical filter's.\n")
        L.append(self.iou_table() + "\n")
        L.append("### The joint spread against the true error\n")
        L.append("The hierarchical filter's per-joint spread (`track.npz` `joint_spread_mm`, `joint_spread.csv`: how far "
                 "the states the likelihood could not tell apart move each joint, markerless.confidence) against its "
                 "true error, ranked over every frame and joint: Spearman's ρ, each sequence's seeds pooled, then every "
                 "run pooled.\n")
        table, spearman = self.spread_table()
        L.append(table + "\n")
        L.append("### Targets\n")
        L.append(self.targets(frame0, spearman) + "\n")
        return "\n".join(L)


def _met(ok: bool) -> str:
    return "yes" if ok else "no"


def experiment_plan(family: Family, quick: bool) -> dict:
    plan = dict(family.raw.get("experiments", {}))
    if quick:
        plan["seeds"] = family.raw.get("quick", {}).get("seeds", [0])
    return plan


def evaluate(family: Family, quick: bool = False, names: list[str] | None = None, seeds: list[int] | None = None,
             filters: tuple[str, ...] | None = None, all_views: bool | None = None, fresh: bool = False,
             command: str = "python benchmarks/eval_unseen.py", outputs: tuple[Path, ...] = (), log=print) -> str:
    """Render (if needed), track and score the family; -> its Markdown section (``outputs``: see
    :func:`reproduce_paper.provenance`)."""
    plan = experiment_plan(family, quick)
    seeds = list(seeds or plan.get("seeds", [0, 1, 2]))
    filters = tuple(filters or plan.get("filters", FILTERS))
    bad = [f for f in filters if f not in FILTERS]
    if bad or "hpf" not in filters:
        raise InputError(f"filters must include hpf and be among {FILTERS}, got {list(filters)}", field="filters")
    all_views = plan.get("all_views", False) if all_views is None else all_views
    log("unseen family: sequences")
    sequences = ensure_family(family, quick, names, log=lambda m: log("  " + m))
    hashes = {n: recipe_record(r)["hash"] for n, (r, _) in sequences.items()}
    root = cache_root() / "runs"
    root.mkdir(parents=True, exist_ok=True)
    runner = Runner(sequences, hashes, root, fresh=fresh, log=log)
    log("unseen family: tracking")
    run_family(runner, seeds, filters, all_views)
    log("unseen family: foreground masks against the exact masks")
    iou = mask_iou_table(sequences, hashes)
    return UnseenReport(runner, seeds, filters, iou, quick).markdown(command, outputs)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke test: the first frames of the [quick] sequences")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="only these sequences")
    parser.add_argument("--seeds", type=int, nargs="+", help="seeds (default: [experiments] of unseen.toml)")
    parser.add_argument("--filters", nargs="+", choices=FILTERS, help="filters (hpf always; default: all three)")
    parser.add_argument("--all-views", action="store_true", default=None, help="also track with every camera")
    parser.add_argument("--fresh", action="store_true", help="ignore the records of earlier runs")
    parser.add_argument("--recipes", type=Path, default=RECIPES)
    parser.add_argument("--out", type=Path, help="also write the section to this file")
    parser.add_argument("--mocap-dir", type=Path, default=None,
                        help="folder of the CMU BVH clips (default: $MARKERLESS_MOCAP_DIR, else ../shared/data/mocap/cmu)")
    args = parser.parse_args(argv)
    use_mocap_dir(args.mocap_dir)
    t0 = time.perf_counter()
    command = "python benchmarks/eval_unseen.py" + ("" if argv is None and len(sys.argv) == 1 else
                                                    " " + shlex.join(sys.argv[1:] if argv is None else argv))
    try:
        text = evaluate(load_family(args.recipes), args.quick, args.only, args.seeds,
                        tuple(args.filters) if args.filters else None, args.all_views, args.fresh, command,
                        (args.out,) if args.out else (), log=lambda m: print(m, file=sys.stderr))
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    print(f"done in {(time.perf_counter() - t0) / 60:.1f} min", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
