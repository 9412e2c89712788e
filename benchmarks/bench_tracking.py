"""Tracking speed: filter time per frame, and end-to-end frames per second.

    python benchmarks/bench_tracking.py [--frames 60] [--record] [--profile]
    python benchmarks/bench_tracking.py --only "hpf 200+450 (default" --busy [--threads 1]

Renders (once, into a temporary folder) a 4-camera 640×480 sequence of the built-in
walk with masks, then

1. times ``step`` of each filter alone on the sequence's observations
   (hierarchical 200 + 450 with the default settings, 300 + 500 with the paper's rules
   and with the tree aggregation, Condensation 800 and 1800, APF 5 × 160), median and spread
   over frames;
2. times ``markerless track`` end to end (read masks, edge maps, filter,
   writing results) on the same folder;
3. with ``--profile``, prints where one hierarchical-filter frame spends its time.

``--busy`` runs one CPU-bound process (a Python busy loop) beside all of it, as on a
user's machine that is doing something else (issue 24: the target is 60 % of the idle
frames/s); ``--threads N`` sets numba's thread count (default: numba's, one per core);
``--only TEXT`` times only the filters whose name contains TEXT; the filter loop chooses its
thread count as ``track`` does (:class:`markerless.threads.ThreadGovernor`) unless
``--fixed-threads``.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import append_rows, machine
from markerless.body.fit import fit_subject
from markerless.body import load_preset
from markerless.cameras import default_rig
from markerless.config import make_filter
from markerless.dynamics import load_delta
from markerless.io.joints_csv import read_joints_csv
from markerless.io.sequence import open_sequence
from markerless.likelihood import LIKELIHOODS, FrameScore
from markerless.mocap import motion_joints
from markerless.observe import ObserveParams, iter_observations
from markerless.synth.gait import gait_motion
from markerless.synth.sequence import SynthSettings, synthesize
from markerless.threads import ThreadGovernor
from markerless.track import TrackConfig, track_sequence

PAPER = dict(coarse=300, fine=500, aggregation="paper", explore=0.0, limb_search=0.0, descent_rounds=0,
             coarse_descent_rounds=0, feedback=False, fine_rounds=1, fine_scale=1.0, A=0.2,
             inner_edges=False)  # Algorithm 1, with the paper's N and M
FILTERS = {
    "hpf 200+450 (default: greedy, 3 fine rounds, compass search, feedback)": TrackConfig(),
    "hpf 200+450 default, edge-region": TrackConfig(likelihood="edge-region"),
    "hpf 200+450 default, no limb search": TrackConfig(limb_search=0.0),
    "hpf 300+500 paper": TrackConfig(**PAPER),
    "hpf 300+500 paper, edge-region": TrackConfig(likelihood="edge-region", **PAPER),
    "hpf 300+500 tree": TrackConfig(**{**PAPER, "aggregation": "tree"}),
    "condensation 800": TrackConfig(filter="condensation", particles=800),
    "condensation 1800": TrackConfig(filter="condensation", particles=1800),
    "apf 5x160": TrackConfig(filter="apf", particles=160, layers=5),
}


def filter_times(seq_path: Path, config: TrackConfig, govern: bool = True) -> tuple[list[float], float]:
    """Seconds per ``step`` over the sequence, and evaluations per frame; numba's threads chosen as
    ``track`` chooses them (:class:`markerless.threads.ThreadGovernor`) unless not ``govern``."""
    seq = open_sequence(seq_path)
    _, init = read_joints_csv(seq.init_joints_path)
    fit = fit_subject(load_preset(), init[0])
    lik = LIKELIHOODS[config.likelihood](fit.model, seq.rig, config.likelihood_settings)
    flt = make_filter(config, fit.model, load_delta(fit.model), n_views=len(seq.rig))
    flt.initialise(fit.state, np.random.default_rng(0))
    times, evals = [], []
    governor = ThreadGovernor(every=25 if govern else 0)
    for i, (_, obs) in enumerate(iter_observations(seq, ObserveParams())):
        governor.update(i)
        t0 = time.perf_counter()
        step = flt.step(FrameScore(lik, obs))
        times.append(time.perf_counter() - t0)
        evals.append(step.n_evaluations)
    return times[1:], float(np.mean(evals))  # the first frame includes the kernels' compilation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--record", action="store_true", help="append the tables to docs/performance.md")
    parser.add_argument("--profile", action="store_true", help="profile one hierarchical-filter run")
    parser.add_argument("--busy", action="store_true", help="one CPU-bound process runs beside the timings")
    parser.add_argument("--threads", type=int, default=None, help="numba threads (default: numba's)")
    parser.add_argument("--fixed-threads", action="store_true",
                        help="the filter loop keeps its thread count (no ThreadGovernor; `track` still has one)")
    parser.add_argument("--only", default="", help="only the filters whose name contains this")
    args = parser.parse_args()
    if args.threads is not None:
        import numba

        numba.set_num_threads(args.threads)
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.busy else None
    try:
        run(args)
    finally:
        if busy is not None:
            busy.kill()


def run(args: argparse.Namespace) -> None:
    """The timings of the module docstring."""
    import numba

    with tempfile.TemporaryDirectory() as tmp:
        seq = Path(tmp) / "walk"
        joints = motion_joints(gait_motion(n_frames=args.frames, fps=60.0))
        synthesize(joints, 60.0, seq, default_rig(4), SynthSettings(masks="exact", seed=0), name="walk",
                   rng=np.random.default_rng(0))
        rows = []
        for name, config in FILTERS.items():
            if args.only not in name:
                continue
            times, evals = filter_times(seq, config, govern=not args.fixed_threads)
            med = statistics.median(times)
            rows.append([name, f"{evals:.0f}", f"{med * 1e3:.0f}", f"{(max(times) - min(times)) * 1e3:.0f}",
                         f"{1 / med:.1f}"])
        header = ["filter (4 views, 640×480)", "evaluations/frame", "median ms/frame", "spread ms", "frames/s"]
        track_sequence(seq, Path(tmp) / "warm", TrackConfig(stop=2))  # kernels compiled and cached
        t0 = time.perf_counter()
        track_sequence(seq, Path(tmp) / "out", TrackConfig())
        e2e = args.frames / (time.perf_counter() - t0)
        print(f"{machine()}; numba threads {numba.get_num_threads()}{'; one busy process beside' if args.busy else ''}")
        for r in [header] + rows:
            print("  ".join(f"{c:>18}" for c in r))
        print(f"end to end (markerless track, the defaults, masks given, {args.frames} frames, incl. start-up): {e2e:.1f} frames/s")
        if args.record:
            append_rows("Filters, one frame", header, rows,
                        f"Command: `python benchmarks/bench_tracking.py {shlex.join(sys.argv[1:])}`"
                        f"{', one CPU-bound process beside it' if args.busy else ''}; numba threads "
                        f"{numba.get_num_threads()}. End to end (`markerless track`, the defaults, masks given, "
                        f"{args.frames} frames, incl. start-up): {e2e:.1f} frames/s.")
        if args.profile:
            prof = cProfile.Profile()
            prof.enable()
            filter_times(seq, TrackConfig())
            prof.disable()
            pstats.Stats(prof).sort_stats("cumulative").print_stats(18)


if __name__ == "__main__":
    main()
