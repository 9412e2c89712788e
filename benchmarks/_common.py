"""Shared helpers of the benchmark scripts: where the motion clips are, machine description and timing.

The package reads CMU BVH clips only from the folder ``MARKERLESS_MOCAP_DIR``
names. The benchmarks know the developer layout, ``shared/data/mocap/cmu``
beside the checkout (or beside a folder that holds it): importing this module
names that folder when the variable is not set, and a script's ``--mocap-dir``
(:func:`use_mocap_dir`) names another.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

DOCS = Path(__file__).resolve().parents[1] / "docs"

MOCAP_MISSING = "no CMU BVH clips: set MARKERLESS_MOCAP_DIR or pass --mocap-dir (docs/motion-data.md)"
"""What a benchmark that needs real motion says where there is none."""

_DEVELOPER_LAYOUT = Path("shared", "data", "mocap", "cmu")

if not os.environ.get("MARKERLESS_MOCAP_DIR"):
    for _above in DOCS.parent.parents:
        if any((_above / _DEVELOPER_LAYOUT).glob("*.bvh")):
            os.environ["MARKERLESS_MOCAP_DIR"] = str(_above / _DEVELOPER_LAYOUT)
            break


def use_mocap_dir(folder: Path | None) -> None:
    """Name the CMU clip folder of this run (a script's ``--mocap-dir``; None keeps the variable's)."""
    if folder is not None:
        os.environ["MARKERLESS_MOCAP_DIR"] = str(folder)


def machine() -> str:
    """One line naming the CPU, the core count and the library versions."""
    import numba

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"numpy {np.__version__}, numba {numba.__version__}")


def timeit(fn, repeats: int = 7, warmup: int = 1) -> tuple[float, float]:
    """Median and spread (max − min) of ``fn()``'s wall time in seconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), max(times) - min(times)


def append_rows(title: str, header: list[str], rows: list[list[str]], note: str = "") -> None:
    """Append a dated table to docs/performance.md."""
    path = DOCS / "performance.md"
    lines = [f"\n### {title} — {date.today().isoformat()}\n", f"Machine: {machine()}.", ""]
    if note:
        lines += [note, ""]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "---|" * len(header))
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    with path.open("a") as fh:
        fh.write("\n".join(lines) + "\n")


def unseen_names(names: list[str], family: bool) -> list[str]:
    """``names``, then with ``family`` every ``[[sequence]]`` of benchmarks/unseen.toml not among them."""
    import tomllib

    names = list(names)
    if family:
        recipes = tomllib.loads((Path(__file__).with_name("unseen.toml")).read_text())
        names += [t["name"] for t in recipes["sequence"] if t["name"] not in names]
    return names


def add_sequence_arguments(parser) -> None:
    """The sequence options the unseen family's diagnosis scripts share: names, ``--root``, ``--family``,
    ``--seeds`` (default seed 0) and ``--jobs``."""
    parser.add_argument("sequences", nargs="*", help="folder names under --root")
    parser.add_argument("--root", type=Path, default=None, help="folder of the sequences (default: "
                        "$MARKERLESS_CACHE/unseen)")
    parser.add_argument("--family", action="store_true", help="every [[sequence]] of benchmarks/unseen.toml")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--jobs", type=int, default=2)


def rendered_names(names: list[str], family: bool, root: Path, marker: str = "groundtruth.csv") -> list[str]:
    """:func:`unseen_names`, each a folder of ``root`` holding ``marker``; empty after saying which are not
    rendered (or that none was named), for the script to exit with status 2."""
    names = unseen_names(names, family)
    missing = [n for n in names if not (root / n / marker).is_file()]
    if missing or not names:
        print(f"not rendered under {root}: {missing or 'no sequence named'} (benchmarks/make_unseen.py)",
              file=sys.stderr)
        return []
    return names


def chosen_sequences(tuning: bool, test: bool, family: bool,
                     only: list[str]) -> list[tuple[str, Path, tuple[str, ...]]]:
    """(name, folder, views) of the sequences a script's ``--tuning``, ``--test``, ``--family`` and names ask for,
    rendered where missing: a set of ``recipes.toml`` on views C1-C4, else the unseen family's sequences on their
    headline views. None asked for: the script exits with status 2, saying so."""
    if not (tuning or test or family or only):
        print("no sequences: name some, or pass --family, --tuning or --test", file=sys.stderr)
        raise SystemExit(2)
    if tuning or test:
        from make_sequences import RECIPES, ensure_sequences, load_recipes

        recipes = load_recipes(RECIPES)
        names = [s.name for s in recipes.sequences if s.set == ("tuning" if tuning else "test")]
        done = ensure_sequences(recipes, names=names, log=lambda m: print("  " + m, file=sys.stderr))
        return [(n, Path(folder), ("C1", "C2", "C3", "C4")) for n, (_, folder) in done.items()]
    from make_unseen import ensure_family, load_family

    done = ensure_family(load_family(), names=unseen_names(only, family),
                         log=lambda m: print("  " + m, file=sys.stderr))
    return [(n, Path(folder), recipe.headline) for n, (recipe, folder) in done.items()]


def spawned_pool(workers: int):
    """A ``ProcessPoolExecutor`` of ``workers`` processes, spawned rather than forked: the caller may already have
    started numba's threads (by rendering, or by tracking, as ``reproduce_paper.py`` does), which a fork cannot copy."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))


def linked_copy(folder: Path, into: Path, leave: tuple[str, ...] = ()) -> Path:
    """``folder`` as a folder of links in ``into``, less the entries named in ``leave``."""
    into.mkdir(parents=True, exist_ok=True)
    for entry in folder.iterdir():
        if entry.name not in leave and not (into / entry.name).exists():
            (into / entry.name).symlink_to(entry.resolve())
    return into


def without_init(folder: Path, into: Path) -> Path:
    """``folder`` as a folder of links in ``into``, less its ``init_joints.csv``: a user's recording."""
    return linked_copy(folder, into, leave=("init_joints.csv",))


def truth_errors(folder: Path, frames, joints: np.ndarray) -> np.ndarray:
    """(F, J) mm: ``joints`` (F, J, 3) of ``frames`` (F,) against ``folder/groundtruth.csv``, frame by frame."""
    from markerless.io.joints_csv import read_joints_csv

    gt_frames, truth = read_joints_csv(Path(folder) / "groundtruth.csv")
    index = {int(f): i for i, f in enumerate(gt_frames)}
    return np.linalg.norm(np.asarray(joints) - truth[[index[int(f)] for f in frames]], axis=-1)
