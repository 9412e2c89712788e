"""Forward-kinematics throughput (states per second), numpy reference and numba kernel.

    python benchmarks/bench_kinematics.py [--record]

Prints a table; ``--record`` also appends it to docs/performance.md.
"""

from __future__ import annotations

import argparse

import numpy as np

from _common import append_rows, machine, timeit
from markerless.body import joint_positions, load_preset
from markerless.body.kernels import joint_positions_fast


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", action="store_true", help="append the table to docs/performance.md")
    args = parser.parse_args()
    model = load_preset("default")
    rng = np.random.default_rng(0)
    rows = []
    for N in (1_000, 10_000, 100_000):
        states = model.clip(rng.normal(0, 0.5, (N, model.D)) * np.where(model.is_rotation, 1.0, 500.0))
        for name, fn in (("numpy", lambda m, s: joint_positions(m, s, backend="numpy")), ("numba", joint_positions_fast)):
            if name == "numpy" and N > 10_000:
                continue
            med, spread = timeit(lambda: fn(model, states))
            rows.append([name, f"{N:,}", f"{med * 1e3:.2f}", f"{spread * 1e3:.2f}", f"{N / med:,.0f}"])
    header = ["path", "N", "median ms", "spread ms", "states/s"]
    print(machine())
    for r in [header] + rows:
        print("  ".join(f"{c:>12}" for c in r))
    if args.record:
        append_rows("Forward kinematics (15 joints)", header, rows, "Command: `python benchmarks/bench_kinematics.py --record`.")


if __name__ == "__main__":
    main()
