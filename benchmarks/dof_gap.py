"""Does the likelihood tell a limb's true angles from the tracked ones? The estimate with some angles set to the truth's.

    python benchmarks/dof_gap.py RUN SEQ --dofs neck_flex neck_tilt --part head --joint head
    python benchmarks/dof_gap.py RUN SEQ --dofs l_elbow_flex --part l_larm --joint l_wrist --every 10

For a finished run (a ``markerless track`` folder) and its sequence (with ``groundtruth.csv``),
every ``--every``-th frame scores three states with the run's own likelihood against the frame's
whole foreground: the estimate; the estimate with the named degrees of freedom set to those of
the body at the true joints (``body.fit.fit_pose`` with the run's subject, warm-started at the
estimate, as ``search_gap.py`` poses it); and that body itself. Prints a Markdown row per frame:
the named angles of the estimate and of the truth, the three states' total and ``--part``
log-likelihoods, and ``--joint``'s error in each. Where the estimate scores as high as the same
state with the true angles, the likelihood cannot tell them apart (docs/tuning.md, "Compass
variants, and what the silhouettes cannot tell").
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from _common import machine
from markerless.body import joint_positions
from markerless.body.fit import fit_pose
from markerless.joints import JOINT_NAMES
from search_gap import run_against_truth


def dof_gap(out: Path, seq_path: Path, dofs: list[str], part: str, joint: str, every: int) -> list[str]:
    """The table's rows: per scored frame, the angles, the three states' log-likelihoods and the joint's errors."""
    run, likelihood, truth, frames = run_against_truth(out, seq_path)
    model = run.model
    unknown = [d for d in dofs if d not in model.dof_names] + ([part] if part not in model.part_names else []) + (
        [joint] if joint not in JOINT_NAMES else [])
    if unknown:
        raise SystemExit(f"unknown degrees of freedom, part or joint {unknown}: the model has {list(model.dof_names)}, "
                         f"parts {list(model.part_names)}, joints {list(JOINT_NAMES)}")
    index, k, j = [model.dof_names.index(d) for d in dofs], model.part_names.index(part), JOINT_NAMES.index(joint)
    rows = []
    for i, (f, obs) in enumerate(frames):
        if i % every:
            continue
        at_truth = fit_pose(model, truth[i], run.states[i])
        swapped = run.states[i].copy()
        swapped[index] = at_truth[index]
        states = np.stack([run.states[i], swapped, at_truth])  # (3, D)
        scored = likelihood(states, obs)
        error = np.linalg.norm(joint_positions(model, states)[:, j] - truth[i, j], axis=-1)  # (3,)
        rows.append(f"| {f} | {', '.join(f'{a:.2f}' for a in run.states[i, index])} | "
                    f"{', '.join(f'{a:.2f}' for a in at_truth[index])} | "
                    + " | ".join(f"{v:.2f}" for v in scored.total) + " | "
                    + " | ".join(f"{v:.2f}" for v in scored.parts[:, k]) + " | "
                    + " | ".join(f"{e:.0f}" for e in error) + " |")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run folder")
    parser.add_argument("seq", type=Path, help="its sequence folder")
    parser.add_argument("--dofs", nargs="+", required=True, help="the degrees of freedom set to the truth's")
    parser.add_argument("--part", required=True, help="the part whose log-likelihood is shown")
    parser.add_argument("--joint", required=True, help="the joint whose error is shown")
    parser.add_argument("--every", type=int, default=10, help="score every N-th frame")
    args = parser.parse_args(argv)
    rows = dof_gap(args.run, args.seq, args.dofs, args.part, args.joint, max(1, args.every))
    print(machine())
    print()
    print(f"| frame | estimate's {', '.join(args.dofs)} | the truth's | total: estimate | with the true angles | "
          f"the truth | {args.part}: estimate | with the true angles | the truth | {args.joint} mm: estimate | "
          "with the true angles | the truth |")
    print("|---" * 12 + "|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
