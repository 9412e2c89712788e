"""Issue 22 on the unseen family: the first pose found from the images, and a track started from it.

    python benchmarks/first_pose.py --family              # every sequence of benchmarks/unseen.toml, seed 0
    python benchmarks/first_pose.py u_walk_a u_boxing --seeds 0 1 --frames 60
    python benchmarks/first_pose.py 16_27 02_03 111_37 --root "$MARKERLESS_CACHE/sequences" --frames 0  # tuning set

Per sequence (a folder of ``$MARKERLESS_CACHE/unseen``, rendered by ``make_unseen.py``,
or of ``--root``, e.g. the tuning set that ``make_sequences.py`` renders) and seed, on its four headline views C1-C4 with ``TrackConfig``'s defaults:

1. ``found_first_pose`` at frame 0, as ``markerless init`` runs it: its mean joint
   error against ``groundtruth.csv`` at frame 0, its silhouette agreement and whether
   it called the heading ambiguous;
2. the first ``--frames`` frames tracked twice, as ``markerless track`` would: from the
   true ``init_joints.csv``, and without it (a copy of the folder, linked, with no
   ``init_joints.csv``), so that the run finds its own first pose; the mean 3D error of
   each over the last 20 of those frames (``--frames 0``: the first pose alone).

Issue 22's targets: the first pose within 50 mm on at least 90 % of the sequences, and
the run without an init file within 10 mm of the run given the true one. Runs are cached
in ``$MARKERLESS_CACHE/first_pose/<code hash>/`` (reused when complete); two at a time,
one numba thread each.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported: one run per core

import numpy as np  # noqa: E402

from _common import add_sequence_arguments, rendered_names, spawned_pool, truth_errors, without_init  # noqa: E402
from make_sequences import cache_root, code_hash  # noqa: E402

HEADLINE = ("C1", "C2", "C3", "C4")
TAIL = 20
"""Frames at the end of each tracked window whose error is compared."""


def run_one(job: tuple[str, int, str, int]) -> dict:
    """The first pose and the two tracks of one (sequence, seed), as JSON data."""
    from markerless.io.sequence import open_sequence
    from markerless.track import TrackConfig, found_first_pose, track_sequence

    folder, seed, out, n_frames = Path(job[0]), job[1], Path(job[2]), job[3]
    done = out / "result.json"
    if done.is_file():
        return json.loads(done.read_text())
    config = TrackConfig(seed=seed, views=HEADLINE, stop=n_frames or None)
    pose, _, _ = found_first_pose(open_sequence(folder), HEADLINE, config)
    init_error = float(truth_errors(folder, [0], pose.joints[None]).mean())

    def tail_error(run) -> float:
        return float(truth_errors(folder, run.frames, run.joints3d)[-TAIL:].mean())

    record = {"sequence": folder.name, "seed": seed, "init_error_mm": init_error,
              "agreement": float(pose.confidence), "ambiguous": bool(pose.ambiguous), "body": pose.proportions,
              "given_mm": float("nan"), "found_mm": float("nan")}
    if n_frames:
        record["given_mm"] = tail_error(track_sequence(folder, out / "given", config, overwrite=True))
        with tempfile.TemporaryDirectory(prefix="markerless-first-pose-") as tmp:
            record["found_mm"] = tail_error(track_sequence(without_init(folder, Path(tmp) / folder.name),
                                                           out / "found", config, overwrite=True))
    out.mkdir(parents=True, exist_ok=True)
    done.write_text(json.dumps(record))
    return record


def first_pose_runs(names: list[str], root: Path, seeds: list[int], frames: int, jobs: int = 2) -> list[dict]:
    """:func:`run_one` for every (sequence, seed), two at a time in fresh processes, from the cache where done."""
    runs = cache_root() / "first_pose" / code_hash()
    tag = hashlib.sha1(str(root.resolve()).encode()).hexdigest()[:8]  # runs of another root are others
    job_list = [(str(root / n), s, str(runs / f"{n}_{s}_{frames}_{tag}"), frames) for n in names for s in seeds]
    with spawned_pool(jobs) as pool:
        return list(pool.map(run_one, job_list))


def markdown(records: list[dict], frames: int) -> str:
    """The per-run table and issue 22's two figures, in Markdown."""
    lines = [f"| sequence | seed | first pose, mean joint error mm | body | agreement | ambiguous | "
             f"tracked from the true init, last {TAIL} frames mm | from the found pose mm | difference mm |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in records:
        lines.append(f"| {r['sequence']} | {r['seed']} | {r['init_error_mm']:.1f} | {r['body']} | "
                     f"{r['agreement']:.2f} | {'yes' if r['ambiguous'] else 'no'} | {r['given_mm']:.1f} | "
                     f"{r['found_mm']:.1f} | {r['found_mm'] - r['given_mm']:+.1f} |")
    init = np.array([r["init_error_mm"] for r in records])
    diff = np.array([r["found_mm"] - r["given_mm"] for r in records])
    lines += ["", f"- First pose within 50 mm: {np.mean(init <= 50):.0%} of {len(records)} (target 90 %); "
                  f"median {np.median(init):.1f} mm."]
    if frames:
        found = np.array([r["found_mm"] for r in records])
        lines.append(f"- Track from the found pose within 10 mm of the track from the true init: "
                     f"{np.mean(diff <= 10):.0%} (mean difference {diff.mean():+.1f} mm); "
                     f"from the found pose, mean {found.mean():.1f} mm over the last {TAIL} frames.")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_sequence_arguments(parser)
    parser.add_argument("--frames", type=int, default=60, help="frames tracked from each start (default 60)")
    args = parser.parse_args(argv)
    root = args.root or cache_root() / "unseen"
    names = rendered_names(args.sequences, args.family, root)
    if not names:
        return 2
    records = first_pose_runs(names, root, args.seeds, args.frames, args.jobs)
    print(f"runs: {cache_root() / 'first_pose' / code_hash()}; 4 views {', '.join(HEADLINE)}, TrackConfig defaults, "
          f"frames 0-{args.frames - 1}\n")
    print(markdown(records, args.frames), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
