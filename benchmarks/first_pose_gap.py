"""Is the first-pose search short, or does one frame's likelihood prefer a wrong pose? (issue 22)

    python benchmarks/first_pose_gap.py --family --seeds 0 1 2
    python benchmarks/first_pose_gap.py 16_27 02_03 --root "$MARKERLESS_CACHE/sequences"

For each sequence (as ``first_pose.py`` finds them) and seed, at frame 0 and on its four headline
views, with ``TrackConfig``'s defaults:

1. the search's pose (``first_pose.find_first_poses``, the best-scoring body as it comes out of
   the search, before the run's choice over its first frames);
2. the *oracle*: the same sized body fitted to the true frame-0 joints (``body.fit.fit_poses``).
   Its error is the floor that body's proportions leave;
3. each of the two climbed by the run's own filter, :data:`STEPS` steps on that one frame, the
   likeliest estimate kept.

Prints their mean joint errors and log-likelihoods. Where the oracle's climb ends likelier than
the search's, the search stopped short of a better peak. Where it does not, the frame's
likelihood itself prefers the wrong pose, and no search of that frame can find the true one.
Two at a time, one numba thread each.
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: one run per core

import numpy as np  # noqa: E402

from _common import add_sequence_arguments, machine, rendered_names, truth_errors  # noqa: E402
from make_sequences import cache_root  # noqa: E402

HEADLINE = ("C1", "C2", "C3", "C4")
STEPS = 30
"""Filter steps on the one frame that climb each start."""


def gap_one(job: tuple[str, int]) -> dict:
    """The search's pose and the oracle of one (sequence, seed), each before and after the climb."""
    from markerless.body import joint_positions
    from markerless.body.fit import fit_poses
    from markerless.config import make_filter
    from markerless.first_pose import find_first_poses, search_seed
    from markerless.io.joints_csv import read_joints_csv
    from markerless.io.sequence import open_sequence
    from markerless.likelihood import FrameScore, make_likelihood
    from markerless.observe import iter_observations
    from markerless.track import TrackConfig, run_delta

    folder, seed = Path(job[0]), job[1]
    sequence, config = open_sequence(folder), TrackConfig(seed=seed, views=HEADLINE)
    pose, model, found = find_first_poses(sequence, 0, HEADLINE, config, search_seed(seed))[0]
    gt_frames, truth = read_joints_csv(folder / "groundtruth.csv")
    oracle = fit_poses(model, truth[np.searchsorted(gt_frames, [0])], x0=found)[0]
    _, obs = next(iter(iter_observations(sequence, config.observe_params, HEADLINE, 0, 1)))
    score = FrameScore(make_likelihood(config.likelihood, model, sequence.rig.subset(list(HEADLINE)),
                                       config.likelihood_settings, config.device), obs)

    def total(x: np.ndarray) -> float:
        return float(score(x[None]).total[0])

    def climbed(x: np.ndarray) -> np.ndarray:
        flt = make_filter(config, model, run_delta(model, config), n_views=len(HEADLINE))
        flt.initialise(x, np.random.default_rng([seed, 22]))
        best, best_ll = x, total(x)
        for _ in range(STEPS):
            y = flt.step(score).estimate
            y_ll = total(y)
            if y_ll > best_ll:
                best, best_ll = y, y_ll
        return best

    record = {"sequence": folder.name, "seed": seed, "body": pose.proportions}
    for name, x in (("found", found), ("oracle", oracle)):
        for tag, y in ((name, x), (f"{name}_climbed", climbed(x))):
            record[f"{tag}_mm"] = float(truth_errors(folder, [0], joint_positions(model, y[None])).mean())
            record[f"{tag}_ll"] = total(y)
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_sequence_arguments(parser)
    args = parser.parse_args(argv)
    root = args.root or cache_root() / "unseen"
    names = rendered_names(args.sequences, args.family, root)
    if not names:
        return 2
    with ProcessPoolExecutor(args.jobs) as pool:
        records = list(pool.map(gap_one, [(str(root / n), s) for n in names for s in args.seeds]))
    print(f"{machine()}; 4 views {', '.join(HEADLINE)}, frame 0, TrackConfig defaults, {STEPS} filter steps "
          f"climb each start\n")
    print("| sequence | seed | body | search's pose mm (log-lik.) | climbed | oracle mm (log-lik.) | climbed | "
          "likelier climb |")
    print("|---|---|---|---|---|---|---|---|")
    for r in records:
        winner = "oracle's" if r["oracle_climbed_ll"] > r["found_climbed_ll"] else "search's"
        cells = [f"{r[f'{t}_mm']:.1f} ({r[f'{t}_ll']:.1f})" for t in ("found", "found_climbed", "oracle",
                                                                        "oracle_climbed")]
        print(f"| {r['sequence']} | {r['seed']} | {r['body']} | {' | '.join(cells)} | {winner} |")
    short = np.mean([r["oracle_climbed_ll"] > r["found_climbed_ll"] for r in records])
    print(f"\nmedians, mm: search {np.median([r['found_mm'] for r in records]):.1f}, climbed "
          f"{np.median([r['found_climbed_mm'] for r in records]):.1f}; oracle "
          f"{np.median([r['oracle_mm'] for r in records]):.1f}, climbed "
          f"{np.median([r['oracle_climbed_mm'] for r in records]):.1f}. The oracle's climb is the likelier in "
          f"{short:.0%} of {len(records)} (the search is short there; elsewhere the frame prefers a wrong pose)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
