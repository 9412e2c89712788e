"""The layers of the package (docs/architecture.md), read from the source with ``ast``.

Every ``import`` of a ``markerless`` module counts: at the top of a module,
inside a function, and under ``if TYPE_CHECKING:``. An import names the module
it loads (``from markerless.body.model import BodyModel`` is an edge to
``markerless.body.model``; ``from markerless.body import BodyModel`` one to the
package ``markerless.body``, whose ``__init__`` re-exports it).
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "markerless"

LAYERS: dict[str, tuple[str, ...]] = {
    "foundation": ("markerless", "markerless.errors", "markerless.joints", "markerless.schema", "markerless.scoring",
                   "markerless.data", "markerless.presets", "markerless.threads"),
    "model": ("markerless.body", "markerless.cameras", "markerless.dynamics"),
    "formats": ("markerless.io",),
    "stages": ("markerless.observe", "markerless.foreground_kernels", "markerless.outline", "markerless.kernels",
               "markerless.cuda_kernels", "markerless.likelihood", "markerless.filters", "markerless.mocap",
               "markerless.synth", "markerless.metrics", "markerless.export", "markerless.viz", "markerless.report",
               "markerless.rerun_log", "markerless.triangulate", "markerless.confidence", "markerless.initialise",
               "markerless.shape", "markerless.recovery"),
    "runner": ("markerless.config", "markerless.scene", "markerless.first_pose", "markerless.track",
               "markerless.evaluate", "markerless.smooth", "markerless.refine", "markerless.batch"),
    "interface": ("markerless.cli",),
}
"""Each layer's modules (a name stands for the module and everything under it), from the bottom up.
A module may import its own layer and the layers below it, never one above."""


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(SRC.rglob("*.py"))}


def _resolve(name: str) -> str | None:
    """The module an imported dotted name loads (``markerless.a.b.Name`` -> ``markerless.a.b``)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


@cache
def imports(module: str) -> dict[str, int]:
    """The markerless modules ``module`` imports, each with the line of its first import."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    out: dict[str, int] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{module}:{node.lineno}: a relative import"
            # `from pkg import sub` loads the submodule; `from pkg import name`, the package
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in MODULES else node.module
                     for a in node.names]
        else:
            continue
        for name in names:
            target = _resolve(name) if name == "markerless" or name.startswith("markerless.") else None
            if target is not None and target != module:
                out.setdefault(target, node.lineno)
    return out


def third_party(module: str) -> set[str]:
    """The top-level names of the other packages ``module`` imports."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split(".")[0])
    return names - {"markerless", "__future__"}


def under(module: str, *prefixes: str) -> bool:
    """Whether ``module`` is one of ``prefixes`` or inside one of them."""
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def layer(module: str) -> int:
    """The rank of the module's layer in :data:`LAYERS` (0: the foundation)."""
    if module == "markerless":
        return 0
    for rank, prefixes in enumerate(LAYERS.values()):
        if under(module, *(p for p in prefixes if p != "markerless")):
            return rank
    raise AssertionError(f"{module} is in no layer: add it to LAYERS (and docs/architecture.md)")


def test_every_module_has_a_layer():
    for module in MODULES:
        layer(module)


def test_no_import_cycle():
    """Depth-first search over every import; a back edge is a cycle, reported with its files and lines."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> None:
        state[m], path[len(path):] = 1, [m]
        for t in imports(m):
            if state.get(t) == 1:
                cycle = path[path.index(t):] + [t]
                pytest.fail("import cycle: " + " -> ".join(
                    f"{a} (line {imports(a)[b]})" for a, b in zip(cycle, cycle[1:])) + f" -> {t}")
            if t not in state:
                visit(t)
        path.pop()
        state[m] = 2

    for module in MODULES:
        if module not in state:
            visit(module)


def test_no_module_imports_a_layer_above_its_own():
    names = list(LAYERS)
    wrong = [f"{m} ({names[layer(m)]}) imports {t} ({names[layer(t)]}), line {line}"
             for m in MODULES for t, line in imports(m).items() if layer(t) > layer(m)]
    assert wrong == []


def test_filters_see_only_states_scores_and_the_body_models_limits():
    """No camera, image, observation or likelihood code (and no file format) in a filter: only the
    scoring contract, the body model (its limits, and its kinematics for the compass search's held
    steps), the joints' names, the motion model and the filters' own kernels."""
    allowed = ("markerless.errors", "markerless.schema", "markerless.scoring", "markerless.body.model",
               "markerless.body.kinematics", "markerless.joints", "markerless.dynamics", "markerless.filters")
    wrong = [f"{m} imports {t}" for m in MODULES if under(m, "markerless.filters")
             for t in imports(m) if not under(t, *allowed)]
    assert wrong == []


def test_likelihoods_and_filters_meet_only_in_the_scoring_contract():
    wrong = [f"{m} imports {t}" for m in MODULES
             if under(m, "markerless.likelihood", "markerless.kernels", "markerless.cuda_kernels")
             for t in imports(m) if under(t, "markerless.filters")]
    assert wrong == []


def test_observation_knows_no_body_camera_likelihood_or_filter():
    allowed = ("markerless.errors", "markerless.joints", "markerless.schema", "markerless.observe",
               "markerless.foreground_kernels", "markerless.io")
    wrong = [f"{m} imports {t}" for m in MODULES if under(m, "markerless.observe")
             for t in imports(m) if not under(t, *allowed)]
    assert wrong == []


def test_file_formats_import_no_stage():
    """io/ reads and writes files: no filter, observation, likelihood or runner."""
    wrong = [f"{m} imports {t}" for m in MODULES if under(m, "markerless.io")
             for t in imports(m) if layer(t) >= layer("markerless.io") and not under(t, "markerless.io")]
    assert wrong == []


def test_the_foundation_stands_alone():
    """errors, joints, schema and scoring import no other module of the package but errors."""
    wrong = [f"{m} imports {t}" for m in LAYERS["foundation"] if m in MODULES
             for t in imports(m) if t != "markerless.errors"]
    assert wrong == []


def test_the_console_and_the_cluster_stay_at_the_edge():
    """typer and rich only in the command line, Dask only where batches meet the cluster."""
    wrong = [f"{m} imports {lib}" for m in MODULES for lib in third_party(m) & {"typer", "rich"}
             if m != "markerless.cli"]
    wrong += [f"{m} imports {lib}" for m in MODULES for lib in third_party(m) & {"dask", "distributed"}
              if m != "markerless.batch.cluster"]
    assert wrong == []


def test_the_checker_sees_real_imports():
    """The rules above read what they should: known edges are found, function-level and typing ones included."""
    assert "markerless.scoring" in imports("markerless.filters.hpf")
    assert "markerless.body.kernels" in imports("markerless.body.kinematics")  # inside joint_positions
    assert "markerless.body.model" in imports("markerless.filters.base")  # under TYPE_CHECKING
    assert "markerless.io.sequence" in imports("markerless.observe.stream")  # under TYPE_CHECKING
    assert "markerless.observe.foreground" in imports("markerless.observe")  # a package's re-exports
    assert layer("markerless.cli") > layer("markerless.track") > layer("markerless.filters.hpf") > layer(
        "markerless.io.trc") > layer("markerless.cameras") > layer("markerless.scoring")
