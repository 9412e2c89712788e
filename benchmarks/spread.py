"""Does the per-joint spread (markerless.confidence) say where the track is wrong? Spearman against the error.

Two uses, both on sequences with ground truth:

    # design, on the TUNING set: track with a collector that keeps each frame's scored states,
    # then score variants of the measure (markerless.confidence: the whole body's weights over
    # every state it scored, the measure before 2026-12-24; per-part weights over the
    # hierarchical filter's coarse set at several β; the larger of the two; that plus c times
    # the joints' distance off the silhouettes, its mean or its largest over the views; eq. 4
    # blended with its mean over the frames around, eq. 5, at several λ and K), all from the
    # same runs
    python benchmarks/spread.py design SEQ [SEQ ...] [--frames 100] [--seeds 0]

    # report, on finished runs (e.g. the unseen family's): the spread written in track.npz
    python benchmarks/spread.py report RUN:SEQ [RUN:SEQ ...]

Each prints the Spearman rank correlation between the spread s_fj and the true error
|X̂_fj − X_fj| over all frames f and joints j of all the runs pooled, and per run; and the
mean spread and error per joint.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from _common import truth_errors

from markerless.body import joint_positions
from markerless.confidence import (PART_BETA, SILHOUETTE_WEIGHT, SPREAD_BETA, joint_spread, mean_off_silhouette,
                                   off_silhouette, smooth_spread)
from markerless.filters import HierarchicalParticleFilter
from markerless.io.joints_csv import read_joints_csv
from markerless.joints import JOINT_NAMES
from markerless.track import TrackConfig, track_sequence

BETAS = (1.0, 2.0, 3.0, 5.0, 8.0, 12.0)
WEIGHTS = (0.5, 1.0, 2.0, 4.0)
BLENDS = ((0.5, 5), (0.5, 10), (0.5, 15), (0.3, 10), (0.7, 10), (1.0, 10))
"""(λ, K) of eq. (5), over a run's eq. (4) spreads."""
EQ4 = f"eq. 3 + {SILHOUETTE_WEIGHT:g} × the mean over views off the silhouettes (eq. 4)"


def _errors(out: Path, seq: Path) -> np.ndarray:
    """(F, J) mm: the run's joint errors against the sequence's ground truth, frame by frame."""
    return truth_errors(seq, *read_joints_csv(out / "joints3d.csv"))


def _variants(step, model, rig, masks) -> dict[str, np.ndarray]:
    """(J,) spreads of one step of the hierarchical filter, by each variant of the measure; masks (V, H, W)."""
    centre = joint_positions(model, step.estimate[None])[0]
    states, ll = HierarchicalParticleFilter.scored(step)
    part_states, parts = HierarchicalParticleFilter.scored_parts(step)
    every, coarse = joint_positions(model, states), joint_positions(model, part_states)  # (S, J, 3), (N, J, 3)
    per_joint = parts[:, list(model.joint_parts)]  # (N, J)
    body = joint_spread(every, ll, centre, SPREAD_BETA)
    rows = {f"whole body, every state scored, β={SPREAD_BETA:g} (before 2026-12-24)": body}
    for b in BETAS:
        rows[f"per part, coarse set, β={b:g}"] = part = joint_spread(coarse, per_joint, centre, b)
        rows[f"the larger of the two, β={b:g} (eq. 3)"] = np.fmax(body, part)
    states3 = rows[f"the larger of the two, β={PART_BETA:g} (eq. 3)"]
    off = off_silhouette(rig, masks, centre)  # (V, J) mm, NaN where a view sees no one
    mean, largest = mean_off_silhouette(off), np.nan_to_num(off).max(axis=0)
    for c in WEIGHTS:
        rows[f"eq. 3 + {c:g} × the mean over views off the silhouettes (eq. 4)"] = states3 + c * mean
        rows[f"eq. 3 + {c:g} × the largest over views off the silhouettes"] = states3 + c * largest
    return rows


def design(seqs: list[Path], frames: int, seeds: list[int], out_root: Path) -> int:
    variants: dict[str, list[np.ndarray]] = {}
    errors = []
    for seq in seqs:
        for seed in seeds:
            rows: dict[str, list] = {}

            def keep(f, obs, step, model, rig, rows=rows):
                for name, value in _variants(step, model, rig, obs.masks).items():
                    rows.setdefault(name, []).append(value)

            out = out_root / f"{seq.name}_{seed}"
            track_sequence(seq, out, TrackConfig(seed=seed, stop=frames, views=("C1", "C2", "C3", "C4")),
                           collectors=[keep], overwrite=True)
            errors.append(_errors(out, seq))
            for weight, frames_around in BLENDS:  # eq. 5 needs the whole run
                rows[f"eq. 4 blended with its mean over ±{frames_around} frames, λ={weight:g} (eq. 5)"] = \
                    smooth_spread(np.array(rows[EQ4]), weight, frames_around)
            for name, values in rows.items():
                variants.setdefault(name, []).append(np.array(values))
            print(f"tracked {seq.name} seed {seed}: {len(errors[-1])} frames, 3D error {errors[-1].mean():.1f} mm",
                  flush=True)
    error = np.concatenate(errors).ravel()
    print("\n| measure | Spearman (all runs pooled) | per run |\n|---|---|---|")
    for name, values in variants.items():
        pooled = spearmanr(np.concatenate(values).ravel(), error).statistic
        per = ", ".join(f"{spearmanr(v.ravel(), e.ravel()).statistic:.2f}" for v, e in zip(values, errors))
        print(f"| {name} | {pooled:.3f} | {per} |")
    return 0


def report(pairs: list[tuple[Path, Path]]) -> int:
    spreads, errors, names = [], [], []
    for out, seq in pairs:
        with np.load(out / "track.npz", allow_pickle=False) as npz:
            spreads.append(npz["joint_spread_mm"])
        errors.append(_errors(out, seq))
        names.append(out.name)
    s, e = np.concatenate(spreads), np.concatenate(errors)
    print(f"Spearman over {s.size} (frame, joint) pairs of {len(pairs)} runs: "
          f"{spearmanr(s.ravel(), e.ravel()).statistic:.3f}")
    print("\n| run | frames | Spearman | mean spread mm | mean error mm |\n|---|---|---|---|---|")
    for name, sp, er in zip(names, spreads, errors):
        print(f"| {name} | {len(sp)} | {spearmanr(sp.ravel(), er.ravel()).statistic:.2f} | {sp.mean():.1f} | "
              f"{er.mean():.1f} |")
    print("\n| joint | mean spread mm | mean error mm | Spearman over frames |\n|---|---|---|---|")
    for j, joint in enumerate(JOINT_NAMES):
        print(f"| {joint} | {s[:, j].mean():.1f} | {e[:, j].mean():.1f} | "
              f"{spearmanr(s[:, j], e[:, j]).statistic:.2f} |")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    d = sub.add_parser("design", help="variants of the measure on freshly tracked sequences (the tuning set)")
    d.add_argument("seqs", nargs="+", type=Path)
    d.add_argument("--frames", type=int, default=100)
    d.add_argument("--seeds", type=int, nargs="+", default=[0])
    d.add_argument("--out", type=Path, default=Path("/tmp/markerless-spread"))
    r = sub.add_parser("report", help="the spread of finished runs, RUN:SEQ pairs")
    r.add_argument("pairs", nargs="+")
    args = parser.parse_args(argv)
    if args.mode == "design":
        return design(args.seqs, args.frames, args.seeds, args.out)
    return report([tuple(Path(p) for p in pair.split(":", 1)) for pair in args.pairs])


if __name__ == "__main__":
    sys.exit(main())
