"""Render the fixed, seeded evaluation sequences of ``benchmarks/recipes.toml``.

Each ``[[sequence]]`` of the recipe file is a CMU clip (or one segment of it)
at 60 fps, centred on a 4-camera rig and rendered by
:func:`markerless.synth.sequence.synthesize` with the default
:class:`~markerless.synth.sequence.SynthSettings` (sensor noise, noisy masks,
a rendered shape that differs from the tracker's model: DESIGN.md §7)::

    .venv/bin/python benchmarks/make_sequences.py            # all sequences
    .venv/bin/python benchmarks/make_sequences.py --quick    # the first frames of a few
    .venv/bin/python benchmarks/make_sequences.py --list     # what, where, up to date?

Folders go to ``$MARKERLESS_CACHE/sequences/<name>`` (default cache:
``~/.cache/markerless``), outside git. A folder holds ``recipe.json`` — the
recipe, the render settings, the clip file's SHA-256 and their joint hash —
written only after rendering finished; a folder whose hash differs from the
current recipe's, or that has no ``recipe.json`` (an interrupted render), is
rendered again from scratch. Nothing else triggers a re-render.

Sequences are split into a **test** set (reported) and a **tuning** set (the
clips that δ was learned on — 16_27, 02_03, 111_37, see
``benchmarks/learn_delta.py`` — and on which constants may be tuned); the
tables of ``benchmarks/reproduce_paper.py`` report them apart.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys
import time
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import markerless
from _common import MOCAP_MISSING, use_mocap_dir
from markerless.cameras import default_rig
from markerless.errors import InputError
from markerless.joints import JOINT_INDEX
from markerless.mocap import load_motion_joints, mocap_dir
from markerless.synth.sequence import SynthSettings, centre_motion, synthesize

RECIPES = Path(__file__).resolve().with_name("recipes.toml")
RECIPE_FILE = "recipe.json"
SETS = ("test", "tuning")


@dataclass(frozen=True)
class SequenceRecipe:
    """One evaluation sequence (a ``[[sequence]]`` table of the recipe file).

    segment is (i, n): the i-th (1-based) of n equal consecutive parts of the
    clip. frames, when set, keeps only the first ``frames`` frames of it
    (``--quick``).
    """

    name: str
    clip: str
    set: str
    action: str
    segment: tuple[int, int]
    seed: int
    rig_radius: float
    frames: int | None = None

    @property
    def folder_name(self) -> str:
        return self.name if self.frames is None else f"{self.name}-first{self.frames}"


@dataclass(frozen=True)
class RenderSettings:
    """The ``[render]`` table: frame rate, cameras and image size of every sequence."""

    fps: float
    cameras: int
    size: tuple[int, int]


@dataclass(frozen=True)
class Recipes:
    """The whole recipe file, parsed: render settings, sequences and the raw tables."""

    render: RenderSettings
    sequences: tuple[SequenceRecipe, ...]
    raw: dict

    def by_name(self, name: str) -> SequenceRecipe:
        for s in self.sequences:
            if s.name == name:
                return s
        raise InputError(f"no sequence named {name!r}", path=RECIPES, field="sequence")

    def selection(self, quick: bool, names: list[str] | None = None) -> tuple[SequenceRecipe, ...]:
        """The sequences of a run: all of them, or the ``[quick]`` ones cut to their first frames."""
        if quick:
            q = self.raw.get("quick", {})
            frames = int(q.get("frames", 40))
            chosen = [self.by_name(n) for n in q.get("sequences", [])]
            chosen = [SequenceRecipe(**{**asdict(s), "frames": frames}) for s in chosen]
        else:
            chosen = list(self.sequences)
        if names:
            chosen = [s for s in chosen if s.name in names]
        return tuple(chosen)


def load_recipes(path: str | Path = RECIPES) -> Recipes:
    """Parse and check the recipe file.

    Raises
    ------
    InputError
        Unreadable TOML, a missing or malformed field (named), a duplicate name,
        an unknown set.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"cannot read recipes: {exc}", path=path) from None
    try:
        r = doc["render"]
        render = RenderSettings(fps=float(r["fps"]), cameras=int(r["cameras"]), size=tuple(int(v) for v in r["size"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"bad [render] table: {exc}", path=path, field="render") from None
    sequences, seen = [], set()
    for i, t in enumerate(doc.get("sequence", [])):
        try:
            s = SequenceRecipe(name=str(t["name"]), clip=str(t["clip"]), set=str(t["set"]), action=str(t["action"]),
                               segment=(int(t["segment"][0]), int(t["segment"][1])), seed=int(t["seed"]),
                               rig_radius=float(t.get("rig_radius", 3500.0)))
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InputError(f"bad [[sequence]] number {i + 1}: {exc}", path=path, field="sequence") from None
        if s.set not in SETS:
            raise InputError(f"set must be one of {SETS}, got {s.set!r}", path=path, field=f"sequence.{s.name}.set")
        if not 1 <= s.segment[0] <= s.segment[1]:
            raise InputError(f"segment must be [i, n] with 1 <= i <= n, got {list(s.segment)}", path=path,
                             field=f"sequence.{s.name}.segment")
        if s.name in seen:
            raise InputError(f"duplicate sequence name {s.name!r}", path=path, field="sequence.name")
        seen.add(s.name)
        sequences.append(s)
    if not sequences:
        raise InputError("no [[sequence]] tables", path=path, field="sequence")
    return Recipes(render=render, sequences=tuple(sequences), raw=doc)


def cache_root() -> Path:
    """``$MARKERLESS_CACHE`` or ``~/.cache/markerless``: sequences and runs live under it."""
    env = os.environ.get("MARKERLESS_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "markerless"


CODE_PATHS = ("track.py", "config.py", "scene.py", "confidence.py", "first_pose.py", "initialise.py", "shape.py",
              "recovery.py", "triangulate.py", "schema.py", "scoring.py", "filters",
              "likelihood.py", "kernels.py", "dynamics.py", "observe", "foreground_kernels.py", "outline.py", "body",
              "cameras.py", "evaluate.py", "metrics.py", "io", "data", "presets")
"""Package files whose source is hashed into every run's key (what tracking and scoring depend on)."""


def code_hash() -> str:
    """SHA-256 (16 hex digits) of the package sources in :data:`CODE_PATHS`: part of every run's key."""
    pkg = Path(markerless.__file__).parent
    h = hashlib.sha256()
    for rel in CODE_PATHS:
        path = pkg / rel
        files = sorted(p for p in path.rglob("*") if p.suffix in (".py", ".toml", ".npz")) if path.is_dir() else [path]
        for p in files:
            h.update(str(p.relative_to(pkg)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def clip_path(clip: str) -> Path:
    """The BVH file of a CMU clip in :func:`markerless.mocap.mocap_dir`."""
    folder = mocap_dir()
    if folder is None:
        raise InputError(MOCAP_MISSING, field="MARKERLESS_MOCAP_DIR")
    path = folder / f"{clip}.bvh"
    if not path.is_file():
        raise InputError("clip not found", path=path, field="clip")
    return path


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def recipe_record(recipe: SequenceRecipe, render: RenderSettings) -> dict:
    """Everything that determines the rendered folder, as JSON-ready data, with its hash."""
    record = {
        "recipe": asdict(recipe),
        "render": asdict(render),
        "synth_settings": asdict(SynthSettings(seed=recipe.seed)),
        "clip_sha256": file_sha256(clip_path(recipe.clip)),
    }
    record["hash"] = hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()[:16]
    return record


def segment_frames(n_frames: int, segment: tuple[int, int]) -> tuple[int, int]:
    """[start, stop) of the i-th of n equal consecutive parts of F frames (the last takes the rest)."""
    i, n = segment
    size = n_frames // n
    return (i - 1) * size, (n_frames if i == n else i * size)


def recipe_joints(recipe: SequenceRecipe, fps: float) -> np.ndarray:
    """The motion of a sequence: (F, 15, 3) mm, its segment, cut to ``frames``, centred on the rig."""
    joints, _ = load_motion_joints(clip_path(recipe.clip), fps=fps)
    start, stop = segment_frames(len(joints), recipe.segment)
    joints = joints[start:stop]
    if recipe.frames is not None:
        joints = joints[: recipe.frames]
    joints, _ = centre_motion(joints)
    return joints


def in_view_fraction(joints: np.ndarray, rig, margin_px: float = 4.0) -> np.ndarray:
    """Per view, the fraction of frames whose 15 joints all project inside the image.

    joints (F, J, 3) mm -> (V,) in [0, 1].
    """
    uv = rig.project(joints)  # (V, F, J, 2)
    size = rig.sizes[:, None, None, :]  # (V, 1, 1, 2)
    inside = (uv >= margin_px).all(-1) & (uv <= size - 1 - margin_px).all(-1) & (rig.depth(joints) > 0)
    return inside.all(-1).mean(-1)


def is_current(folder: Path, record: dict) -> bool:
    """Whether ``folder`` holds a finished render of exactly this recipe."""
    try:
        return json.loads((folder / RECIPE_FILE).read_text()).get("hash") == record["hash"]
    except (OSError, json.JSONDecodeError):
        return False


def ensure_sequence(recipe: SequenceRecipe, render: RenderSettings, root: Path, log=print) -> Path:
    """Render the sequence into ``root/<folder_name>`` unless an up-to-date render is there."""
    folder = root / recipe.folder_name
    record = recipe_record(recipe, render)
    if is_current(folder, record):
        return folder
    if folder.exists():
        shutil.rmtree(folder)  # stale or half-written: start clean
    joints = recipe_joints(recipe, render.fps)
    rig = default_rig(render.cameras, size=render.size, radius=recipe.rig_radius)
    seen = in_view_fraction(joints, rig)
    t0 = time.perf_counter()
    synthesize(joints, render.fps, folder, rig, SynthSettings(seed=recipe.seed), name=recipe.name,
               rng=np.random.default_rng(recipe.seed))
    record["frames"] = len(joints)
    record["in_view_fraction"] = dict(zip(rig.names, (float(v) for v in seen)))
    record["pelvis_reach_mm"] = float(np.linalg.norm(joints[:, JOINT_INDEX["pelvis"], :2], axis=-1).max())
    record["markerless_version"] = markerless.__version__
    (folder / RECIPE_FILE).write_text(json.dumps(record, indent=2) + "\n")
    log(f"rendered {recipe.folder_name}: {len(joints)} frames in {time.perf_counter() - t0:.0f} s; "
        f"all joints in view: " + ", ".join(f"{k} {v:.0%}" for k, v in record["in_view_fraction"].items()))
    return folder


def ensure_sequences(recipes: Recipes, quick: bool = False, names: list[str] | None = None,
                     root: Path | None = None, log=print) -> dict[str, tuple[SequenceRecipe, Path]]:
    """Render what is missing or stale; {name: (recipe, folder)} in recipe order."""
    root = cache_root() / "sequences" if root is None else Path(root)
    root.mkdir(parents=True, exist_ok=True)
    return {s.name: (s, ensure_sequence(s, recipes.render, root, log)) for s in recipes.selection(quick, names)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the first frames of the [quick] sequences")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="only these sequences")
    parser.add_argument("--recipes", type=Path, default=RECIPES, help="recipe file (default: benchmarks/recipes.toml)")
    parser.add_argument("--root", type=Path, default=None, help="where to render (default: $MARKERLESS_CACHE/sequences)")
    parser.add_argument("--list", action="store_true", help="list the sequences and whether they are up to date")
    parser.add_argument("--mocap-dir", type=Path, default=None,
                        help="folder of the CMU BVH clips (default: $MARKERLESS_MOCAP_DIR, else ../shared/data/mocap/cmu)")
    args = parser.parse_args(argv)
    use_mocap_dir(args.mocap_dir)
    try:
        recipes = load_recipes(args.recipes)
        root = cache_root() / "sequences" if args.root is None else args.root
        if args.list:
            for s in recipes.selection(args.quick, args.only):
                state = "up to date" if is_current(root / s.folder_name, recipe_record(s, recipes.render)) else "to render"
                print(f"{s.folder_name:24s} {s.set:7s} {s.action:18s} {state}  {root / s.folder_name}")
            return 0
        done = ensure_sequences(recipes, args.quick, args.only, root)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{len(done)} sequences under {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
