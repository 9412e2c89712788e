"""Render the "unseen" evaluation family of ``benchmarks/unseen.toml`` (docs/unseen.md).

Each ``[[sequence]]`` is a CMU clip, mirrored left-right, cut to a window, placed
anew and rendered by :func:`unseen.sequence.render_sequence` — another body,
another renderer, another rig for every sequence — into a sequence folder that
``markerless track`` reads like a user's recording::

    .venv/bin/python benchmarks/make_unseen.py              # the family (8 sequences)
    .venv/bin/python benchmarks/make_unseen.py --quick      # the first frames of a few
    .venv/bin/python benchmarks/make_unseen.py --variants   # also the [[variant]]s (no plates, a distractor)
    .venv/bin/python benchmarks/make_unseen.py --list       # what, where, up to date?

Folders go to ``$MARKERLESS_CACHE/unseen/<name>`` (default cache
``~/.cache/markerless``), outside git, as ``benchmarks/make_sequences.py`` does
for the project's own sequences: a folder holds ``recipe.json`` — the sequence's
table, the family and rig settings, the clip files' SHA-256, the renderer's
source hash (``benchmarks/unseen/*.py``) and their joint hash — written only
after rendering finished; a folder whose hash differs, or that has none (an
interrupted render), is rendered again from scratch. The same recipe gives the
same files bit for bit.

Nothing here may be used to choose a tracker setting: tune on the tuning set of
``benchmarks/recipes.toml`` (``benchmarks/tune.py``), or on the tuning family that
``--recipes benchmarks/unseen_tuning.toml --root "$MARKERLESS_CACHE/unseen_tuning"``
renders with this renderer (``tune.py --renderer other``), and report here.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import markerless
from _common import use_mocap_dir
from make_sequences import cache_root, clip_path, file_sha256, is_current
from markerless.errors import InputError
from unseen.rigs import RigSpec
from unseen.sequence import MotionSpec, SequenceSpec, render_sequence

RECIPES = Path(__file__).resolve().with_name("unseen.toml")
SOURCE = Path(__file__).resolve().with_name("unseen")
RECIPE_FILE = "recipe.json"
SETS = ("test", "tuning")
_KEYS = {"name", "clip", "source_set", "action", "mirror", "start", "frames", "heading_deg", "offset_mm", "seed", "rig",
         "plates", "distractor"}
_RIG_KEYS = {f.name for f in fields(RigSpec)}


@dataclass(frozen=True)
class UnseenRecipe:
    """One sequence of the family: its labels, the table it came from and the render spec.

    quick: the window cut to its first frames (``--quick``).
    """

    name: str
    clip: str
    source_set: str
    action: str
    table: dict
    spec: SequenceSpec
    quick: bool = False

    @property
    def folder_name(self) -> str:
        return f"{self.name}-first{self.spec.motion.frames}" if self.quick else self.name

    def cut(self, frames: int) -> UnseenRecipe:
        """The same sequence, only its first ``frames`` frames (rendered into a folder of its own)."""
        motion = replace(self.spec.motion, frames=min(frames, self.spec.motion.frames))
        return replace(self, quick=True, spec=replace(self.spec, motion=motion))

    @property
    def headline(self) -> tuple[str, ...]:
        """The headline camera names (the first four of the rig)."""
        return tuple(f"C{i + 1}" for i in range(min(4, self.spec.rig.cameras)))


@dataclass(frozen=True)
class Family:
    """The parsed recipe file: the family's sequences, the variants and the raw tables."""

    sequences: tuple[UnseenRecipe, ...]
    variants: tuple[UnseenRecipe, ...]
    raw: dict

    def selection(self, quick: bool = False, names: list[str] | None = None,
                  variants: bool = False) -> tuple[UnseenRecipe, ...]:
        """The sequences of a run: the family (and the variants), or the ``[quick]`` ones cut short; only ``names``."""
        if quick:
            q = self.raw.get("quick", {})
            chosen = [self._by_name(n).cut(int(q.get("frames", 30))) for n in q.get("sequences", [])]
            return tuple(r for r in chosen if not names or r.name in names)
        if names:
            return tuple(self._by_name(n) for n in names)
        return self.sequences + (self.variants if variants else ())

    def _by_name(self, name: str) -> UnseenRecipe:
        for r in self.sequences + self.variants:
            if r.name == name:
                return r
        raise InputError(f"no sequence or variant named {name!r}", path=RECIPES, field="sequence")


def _pair(value, what: str, path: Path) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"must be [low, high], got {value!r}", path=path, field=what) from None
    return lo, hi


def _rig_spec(defaults: dict, overrides: dict, path: Path, where: str) -> RigSpec:
    table = {**defaults, **overrides}
    unknown = set(table) - _RIG_KEYS
    if unknown:
        raise InputError(f"unknown rig keys {sorted(unknown)}; known: {sorted(_RIG_KEYS)}", path=path, field=where)
    kwargs = {}
    for f in fields(RigSpec):
        if f.name not in table:
            continue
        v = table[f.name]
        if f.name == "cameras":
            kwargs[f.name] = int(v)
        elif f.name == "size":
            kwargs[f.name] = tuple(int(x) for x in v)
        elif isinstance(f.default, tuple):
            kwargs[f.name] = _pair(v, f"{where}.{f.name}", path)
        else:
            kwargs[f.name] = float(v)
    return RigSpec(**kwargs)


def _recipe(t: dict, family: dict, rig: dict, path: Path, kind: str, i: int) -> UnseenRecipe:
    where = f"{kind}.{t.get('name', i + 1)}"
    unknown = set(t) - _KEYS
    if unknown:
        raise InputError(f"unknown keys {sorted(unknown)}; known: {sorted(_KEYS)}", path=path, field=where)
    try:
        name, clip, source_set = str(t["name"]), str(t["clip"]), str(t["source_set"])
        motion = MotionSpec(clip=clip_path(clip), start=int(t["start"]), frames=int(t["frames"]),
                            mirror=bool(t.get("mirror", True)), heading_deg=float(t.get("heading_deg", 0.0)),
                            offset_mm=_pair(t.get("offset_mm", (0.0, 0.0)), f"{where}.offset_mm", path))
        distractor = None
        if t.get("distractor", False):
            distractor = MotionSpec(clip=clip_path(str(family.get("distractor_clip", "131_01"))),
                                    start=int(family.get("distractor_start", 0)), frames=motion.frames)
        spec = SequenceSpec(name=name, motion=motion, seed=int(t["seed"]), rig=_rig_spec(rig, t.get("rig", {}), path, where),
                            fps=float(family.get("fps", 60.0)), jpeg_quality=int(family.get("jpeg_quality", 88)),
                            plates=bool(t.get("plates", True)), distractor=distractor)
    except KeyError as exc:
        raise InputError(f"missing key {exc}", path=path, field=where) from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"bad value: {exc}", path=path, field=where) from None
    if source_set not in SETS:
        raise InputError(f"source_set must be one of {SETS}, got {source_set!r}", path=path, field=f"{where}.source_set")
    if not 1 <= spec.jpeg_quality <= 100:
        raise InputError(f"jpeg_quality must be 1-100, got {spec.jpeg_quality}", path=path, field="family.jpeg_quality")
    return UnseenRecipe(name=name, clip=clip, source_set=source_set, action=str(t.get("action", "")), table=dict(t),
                        spec=spec)


def load_family(path: str | Path = RECIPES) -> Family:
    """Parse and check the recipe file.

    Raises
    ------
    InputError
        Unreadable TOML, a missing, unknown or malformed key (named), a duplicate name,
        a clip that is not in the mocap folder.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"cannot read the recipes: {exc}", path=path) from None
    family, rig = doc.get("family", {}), doc.get("rig", {})
    lists = {kind: tuple(_recipe(t, family, rig, path, kind, i) for i, t in enumerate(doc.get(kind, [])))
             for kind in ("sequence", "variant")}
    names = [r.name for r in lists["sequence"] + lists["variant"]]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise InputError(f"duplicate sequence names {dupes}", path=path, field="sequence.name")
    if not lists["sequence"]:
        raise InputError("no [[sequence]] tables", path=path, field="sequence")
    return Family(lists["sequence"], lists["variant"], doc)


def source_hash() -> str:
    """SHA-256 (16 hex digits) of the renderer's source, ``benchmarks/unseen/*.py``."""
    h = hashlib.sha256()
    for p in sorted(SOURCE.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def recipe_record(recipe: UnseenRecipe) -> dict:
    """Everything that determines the rendered folder, as JSON-ready data, with its hash."""
    spec = recipe.spec
    clips = {str(spec.motion.clip.stem): file_sha256(spec.motion.clip)}
    if spec.distractor is not None:
        clips[spec.distractor.clip.stem] = file_sha256(spec.distractor.clip)
    spec_data = asdict(spec)
    for motion in (spec_data["motion"], spec_data["distractor"]):
        if motion is not None:
            motion["clip"] = Path(motion["clip"]).stem  # the file's hash below, not where it lies
    record = {
        "recipe": recipe.table,
        "spec": spec_data,
        "clip_sha256": clips,
        "renderer_source": source_hash(),
    }
    record["hash"] = hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()[:16]
    return record


def ensure_sequence(recipe: UnseenRecipe, root: Path, log=print) -> Path:
    """Render the sequence into ``root/<folder_name>`` unless an up-to-date render is there."""
    folder = root / recipe.folder_name
    record = recipe_record(recipe)
    if is_current(folder, record):
        return folder
    if folder.exists():
        shutil.rmtree(folder)  # stale or half-written: start clean
    t0 = time.perf_counter()
    record["render"] = render_sequence(recipe.spec, folder, log)
    record["markerless_version"] = markerless.__version__
    (folder / RECIPE_FILE).write_text(json.dumps(record, indent=2) + "\n")
    r = record["render"]
    log(f"rendered {recipe.folder_name}: {r['frames']} frames, {len(r['cameras'])} cameras "
        f"{r['image_size'][0]}x{r['image_size'][1]} in {time.perf_counter() - t0:.0f} s")
    return folder


def _ensure_one(job: tuple[UnseenRecipe, Path]) -> Path:
    return ensure_sequence(*job)


def ensure_family(family: Family, quick: bool = False, names: list[str] | None = None, variants: bool = False,
                  root: Path | None = None, jobs: int = 1, log=print) -> dict[str, tuple[UnseenRecipe, Path]]:
    """Render what is missing or stale; {name: (recipe, folder)} in recipe order."""
    root = cache_root() / "unseen" if root is None else Path(root)
    root.mkdir(parents=True, exist_ok=True)
    chosen = family.selection(quick, names, variants)
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as pool:
            folders = list(pool.map(_ensure_one, [(r, root) for r in chosen]))
    else:
        folders = [ensure_sequence(r, root, log) for r in chosen]
    return {r.name: (r, f) for r, f in zip(chosen, folders)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the first frames of the [quick] sequences")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="only these sequences (or variants)")
    parser.add_argument("--variants", action="store_true", help="also the [[variant]] sequences")
    parser.add_argument("--recipes", type=Path, default=RECIPES, help="recipe file (default: benchmarks/unseen.toml)")
    parser.add_argument("--root", type=Path, default=None, help="where to render (default: $MARKERLESS_CACHE/unseen)")
    parser.add_argument("--jobs", type=int, default=1, help="sequences rendered at once (processes)")
    parser.add_argument("--list", action="store_true", help="list the sequences and whether they are up to date")
    parser.add_argument("--mocap-dir", type=Path, default=None,
                        help="folder of the CMU BVH clips (default: $MARKERLESS_MOCAP_DIR, else ../shared/data/mocap/cmu)")
    args = parser.parse_args(argv)
    use_mocap_dir(args.mocap_dir)
    try:
        family = load_family(args.recipes)
        root = cache_root() / "unseen" if args.root is None else args.root
        if args.list:
            for r in family.selection(args.quick, args.only, args.variants):
                state = "up to date" if is_current(root / r.folder_name, recipe_record(r)) else "to render"
                print(f"{r.folder_name:22s} {r.clip:7s} {r.source_set:7s} {r.action:28s} {state}  {root / r.folder_name}")
            return 0
        done = ensure_family(family, args.quick, args.only, args.variants, root, args.jobs)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{len(done)} sequences under {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
