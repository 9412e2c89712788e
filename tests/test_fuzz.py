"""Fuzzing the parsers: any input parses or raises the project's own error, quickly.

Each reader of user files gets valid files mutated at the token level (a token
deleted, duplicated, replaced by a nasty one, two swapped, the file cut short),
random bytes, random text and — for the readers that take a parsed TOML
document — random changes to the document's tree. A parser passes when every
input either parses or raises :class:`~markerless.errors.MarkerlessError`;
anything else (an ``IndexError``, a ``TypeError``, a numpy warning turned
error, a hang past :data:`HANG_S`) is a bug in that parser.

The examples are derandomised (the same ones on every run, so CI is
reproducible); ``MARKERLESS_FUZZ_EXAMPLES=5000 MARKERLESS_FUZZ_RANDOM=1`` fuzzes
harder and differently each time.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import os
import re
import signal
import sys
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from decimal import Decimal
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from markerless.body.model import load_preset, parse_preset
from markerless.cameras import default_rig
from markerless.errors import MarkerlessError
from markerless.io.bvh import parse_bvh, read_bvh
from markerless.io.calibration import format_calibration, load_calibration, parse_calibration
from markerless.io.humaneva import format_cal, parse_cal, read_cal
from markerless.io.joints_csv import read_joints_csv, write_joints_csv
from markerless.io.keypoints import read_openpose_json

EXAMPLES = int(os.environ.get("MARKERLESS_FUZZ_EXAMPLES", "100"))
HANG_S = 5.0
"""An input that takes longer than this to parse counts as a hang."""

FUZZ = settings(
    max_examples=EXAMPLES, deadline=None, database=None,
    derandomize=not os.environ.get("MARKERLESS_FUZZ_RANDOM"),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


# --------------------------------------------------------------------------- strategies


NASTY = [
    "", " ", "\n", "\r\n", "\t", "0", "-0", "1", "-1", "2", "3", "1e308", "1e999", "-1e999", "1e-320",
    "nan", "NaN", "inf", "-inf", "Infinity", "1_000", "0x10", "1,5", ".", "-", "+", "e5", "[", "]", "[[",
    "]]", "{", "}", "=", ",", '"', "'", '"""', "#", "\\", "\x00", "\ufeff", "é", "😀", "true", "false",
    "ROOT", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "MOTION", "HIERARCHY", "Frames:", "Frame Time:",
    "Xrotation", "Xposition", "frame", "pelvis_x", "[cam_0]", "[metadata]", "name", "size", "matrix",
    "[[parts]]", "tip", "9" * 40, "1" * 400,
]
_SPLIT = re.compile(r"(\s+|,|=|\[|\]|\{|\}|:|\")")

tokens = st.one_of(
    st.sampled_from(NASTY),
    st.from_regex(r"-?\d{1,4}(\.\d{0,3})?([eE]-?\d{1,3})?", fullmatch=True),
    st.text(max_size=6),
)


@st.composite
def mutated(draw: st.DrawFn, base: str) -> str:
    """``base`` after 1-4 token-level edits (delete, duplicate, replace, insert, swap, cut)."""
    parts = [p for p in _SPLIT.split(base) if p]
    for _ in range(draw(st.integers(1, 4))):
        if not parts:
            break
        op = draw(st.sampled_from(["delete", "duplicate", "replace", "replace", "insert", "swap", "cut"]))
        i = draw(st.integers(0, len(parts) - 1))
        if op == "delete":
            del parts[i]
        elif op == "duplicate":
            parts.insert(i, parts[i])
        elif op == "replace":
            parts[i] = draw(tokens)
        elif op == "insert":
            parts.insert(i, draw(tokens))
        elif op == "swap":
            j = draw(st.integers(0, len(parts) - 1))
            parts[i], parts[j] = parts[j], parts[i]
        else:
            parts = parts[:i]
    return "".join(parts)


@st.composite
def flipped_bytes(draw: st.DrawFn, base: bytes) -> bytes:
    """``base`` with a few bytes overwritten by random ones."""
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 6))):
        if data:
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    return bytes(data)


def text_inputs(base: str) -> st.SearchStrategy[str]:
    return st.one_of(mutated(base), mutated(base), mutated(base), st.text(max_size=200))


def byte_inputs(base: str) -> st.SearchStrategy[bytes]:
    encoded = base.encode()
    return st.one_of(mutated(base).map(str.encode), mutated(base).map(str.encode), flipped_bytes(encoded),
                     st.binary(max_size=200))


toml_leaves = st.one_of(
    st.integers(-10**20, 10**20), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.text(max_size=8), st.sampled_from(["tip", "origin", "rotation", "translation", "torso", "C1", "mm", "m"]),
    st.dates(), st.datetimes(), st.decimals(allow_nan=False, allow_infinity=False, places=3),
)
toml_values = st.recursive(toml_leaves, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
    st.text(max_size=6), inner, max_size=4), max_leaves=12)


def _paths(node, prefix=()) -> Iterator[tuple]:
    yield prefix
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in items:
        yield from _paths(child, (*prefix, key))


@st.composite
def mutated_doc(draw: st.DrawFn, doc: dict) -> dict:
    """A deep copy of a parsed TOML ``doc`` with 1-3 nodes replaced by random values or removed."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        if draw(st.booleans()):
            parent[path[-1]] = draw(toml_values)
        else:
            del parent[path[-1]]
    return doc


# --------------------------------------------------------------------------- the property


@contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise TimeoutError (not a project error: the test fails) if the block runs too long."""
    def on_alarm(signum, frame):
        raise TimeoutError(f"no answer after {seconds} s: a hang")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def parses_or_input_error(parse: Callable[[], object]) -> None:
    """The property: ``parse()`` returns, or raises a MarkerlessError, within HANG_S."""
    with time_limit(HANG_S), np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
        try:
            parse()
        except MarkerlessError:
            pass


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


# --------------------------------------------------------------------------- valid bases


BVH = """\
HIERARCHY
ROOT Hips
{
  OFFSET 0.0 0.0 0.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftUpLeg
  {
    OFFSET 3.5 0.0 0.0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0.0 -17.0 0.0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0083333
0.0 35.0 0.0 0.0 0.0 0.0 10.0 -5.0 2.5
0.1 35.2 0.0 1.0 0.5 0.0 11.0 -4.0 2.0
"""


def _joints_csv(scratch: Path) -> str:
    path = scratch / "base.csv"
    write_joints_csv(path, np.arange(2 * 15 * 3, dtype=float).reshape(2, 15, 3) * 10.5, [0, 1])
    return path.read_text()


CALIBRATION = format_calibration(default_rig(2, size=(64, 48)))
PRESET_TEXT = resources.files("markerless.presets").joinpath("default.toml").read_text()
PRESET = tomllib.loads(PRESET_TEXT)
CAL = format_cal(default_rig(2)[1], rodrigues=True)
KEYPOINTS = json.dumps({"version": 1.3, "people": [
    {"person_id": [-1], "pose_keypoints_2d": [v for b in range(17) for v in (10.5 * b, 3.25 * b, 0.5)]},
    {"person_id": [-1], "pose_keypoints_2d": [0] * 51},
]})


def test_the_bases_are_valid(scratch: Path) -> None:
    """The mutated files start from inputs that parse."""
    assert parse_bvh(BVH).values.shape == (2, 9)
    (scratch / "ok.csv").write_text(_joints_csv(scratch))
    assert read_joints_csv(scratch / "ok.csv")[1].shape == (2, 15, 3)
    assert len(parse_calibration(tomllib.loads(CALIBRATION, parse_float=Decimal))) == 2
    assert parse_preset(PRESET).D == 25
    assert parse_cal(CAL, "C2", (640, 480)).name == "C2"
    (scratch / "ok_0.json").write_text(KEYPOINTS)
    assert read_openpose_json(scratch / "ok_0.json").points.shape == (2, 17, 2)


# --------------------------------------------------------------------------- BVH


@FUZZ
@given(text=text_inputs(BVH))
def test_parse_bvh(text: str) -> None:
    parses_or_input_error(lambda: parse_bvh(text, "fuzz.bvh"))


@FUZZ
@given(data=byte_inputs(BVH))
def test_read_bvh_bytes(scratch: Path, data: bytes) -> None:
    path = scratch / "fuzz.bvh"
    path.write_bytes(data)
    parses_or_input_error(lambda: read_bvh(path))


# --------------------------------------------------------------------------- joint CSV


@FUZZ
@given(data=st.data())
def test_read_joints_csv(scratch: Path, data: st.DataObject) -> None:
    base = _joints_csv(scratch)
    path = scratch / "fuzz.csv"
    path.write_bytes(data.draw(byte_inputs(base)))
    parses_or_input_error(lambda: read_joints_csv(path))


# --------------------------------------------------------------------------- OpenPose JSON


@FUZZ
@given(data=byte_inputs(KEYPOINTS))
def test_read_openpose_json_bytes(scratch: Path, data: bytes) -> None:
    path = scratch / "fuzz_000000000001_keypoints.json"
    path.write_bytes(data)
    parses_or_input_error(lambda: read_openpose_json(path))


@FUZZ
@given(doc=mutated_doc(json.loads(KEYPOINTS)))
def test_read_openpose_json_document(scratch: Path, doc: dict) -> None:
    path = scratch / "fuzz_000000000002_keypoints.json"
    path.write_text(json.dumps(doc, default=str))
    parses_or_input_error(lambda: read_openpose_json(path))
    parses_or_input_error(lambda: read_openpose_json(path, "HALPE_26"))


# --------------------------------------------------------------------------- calibration.toml


@FUZZ
@given(data=byte_inputs(CALIBRATION))
def test_load_calibration(scratch: Path, data: bytes) -> None:
    path = scratch / "calibration.toml"
    path.write_bytes(data)
    parses_or_input_error(lambda: load_calibration(path))


@FUZZ
@given(doc=mutated_doc(tomllib.loads(CALIBRATION, parse_float=Decimal)))
def test_parse_calibration_document(doc: dict) -> None:
    parses_or_input_error(lambda: parse_calibration(doc, "fuzz.toml"))


# --------------------------------------------------------------------------- body-model presets


@FUZZ
@given(doc=mutated_doc(PRESET))
def test_parse_preset_document(doc: dict) -> None:
    parses_or_input_error(lambda: parse_preset(doc, "fuzz.toml"))


@FUZZ
@given(text=text_inputs(PRESET_TEXT))
def test_load_preset_file(scratch: Path, text: str) -> None:
    path = scratch / "preset.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    parses_or_input_error(lambda: load_preset(path))


# --------------------------------------------------------------------------- .cal


@FUZZ
@given(text=text_inputs(CAL))
def test_parse_cal(text: str) -> None:
    parses_or_input_error(lambda: parse_cal(text, "C2", (640, 480), "fuzz.cal"))


@FUZZ
@given(data=byte_inputs(CAL))
def test_read_cal_bytes(scratch: Path, data: bytes) -> None:
    path = scratch / "fuzz.cal"
    path.write_bytes(data)
    parses_or_input_error(lambda: read_cal(path, (640, 480)))


@FUZZ
@given(values=st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=22, max_size=22))
def test_parse_cal_numbers(values: list[float]) -> None:
    """22 arbitrary finite numbers: a camera, or an InputError (never a numpy or OpenCV error)."""
    parses_or_input_error(lambda: parse_cal(" ".join(map(repr, values)), "C1", (640, 480)))


# --------------------------------------------------------------------------- PARSEC bodytrack's text files


BODYTRACK_TEXT = ("60 50 1 0.9\n" * 10 + "500 100 430 420 0 100 430 420 0 180 290 260 0 180 290 260 0 250\n")
"""BodyShapeParameters.txt (58 numbers); its first 31 are also read as an InitialPose.txt."""


@FUZZ
@given(data=byte_inputs(BODYTRACK_TEXT))
def test_read_bodytrack_files(scratch: Path, data: bytes) -> None:
    from markerless.io.bodytrack import read_body_shape, read_pose

    path = scratch / "fuzz.txt"
    path.write_bytes(data)
    parses_or_input_error(lambda: (read_body_shape(path), read_pose(path)))


@pytest.fixture(scope="module")
def blender_script():
    """scripts/blender_import.py as a module (it needs Blender only in its main)."""
    spec = importlib.util.spec_from_file_location("blender_import", Path(__file__).parents[1] / "scripts"
                                                  / "blender_import.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        del sys.modules[spec.name]


@FUZZ
@given(text=text_inputs(BVH))
def test_blender_script_header(blender_script, text: str) -> None:
    """The script's BVH header reader: a header, or a ValueError naming the line."""
    with time_limit(HANG_S), np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
        try:
            blender_script.parse_header(text)
        except ValueError as exc:
            assert str(exc).startswith(("line ", "no ")), exc


# --------------------------------------------------------------------------- run.toml and batch manifests


RUN_TOML = """\
[run]
version = "0.1.0"
sequence = "/data/seq"

[config]
filter = "hpf"
coarse = 300
fine = 500
views = ["C1", "C2"]
seed = 0
delta_scale = 1.0
"""

MANIFEST = """\
[batch]
out = "runs"

[settings]
fine = 200
views = ["C1"]

[sweep]
coarse = [50, 300]
seed = [0, 1, 2]

[dask]
workers = 2
dashboard = false
"""


@FUZZ
@given(text=text_inputs(RUN_TOML))
def test_track_config_from_toml(scratch: Path, text: str) -> None:
    from markerless.track import TrackConfig

    path = scratch / "run.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    parses_or_input_error(lambda: TrackConfig.from_toml(path))


@FUZZ
@given(doc=mutated_doc(tomllib.loads(MANIFEST)))
def test_parse_manifest_document(scratch: Path, doc: dict) -> None:
    from markerless.batch import parse_manifest

    parses_or_input_error(lambda: parse_manifest(doc, scratch / "batch.toml"))


def test_time_limit_catches_a_hang() -> None:
    """The hang guard itself works (a parser that never returns fails the property)."""
    import time

    with pytest.raises(TimeoutError):
        with time_limit(0.2):
            time.sleep(2)
    assert math.isfinite(HANG_S)


# --------------------------------------------------------------------------- crashers found by fuzzing


def _preset(edit: Callable[[dict], None]) -> Callable[[], object]:
    doc = copy.deepcopy(PRESET)
    edit(doc)
    return lambda: parse_preset(doc, "preset.toml")


def _file(path_name: str, data: str | bytes, reader: Callable[[Path], object]) -> Callable[[Path], object]:
    def run(folder: Path) -> object:
        path = folder / path_name
        path.write_bytes(data if isinstance(data, bytes) else data.encode())
        return reader(path)
    return run


def _run_toml(data: str | bytes) -> Callable[[Path], object]:
    from markerless.track import TrackConfig

    return _file("run.toml", data, TrackConfig.from_toml)


_RUN = "[run]\nversion = \"0.1.0\"\n[config]\ncoarse = 300\n"
_HUGE = "1" + "0" * 400
_HUGER = "1" * 5000  # beyond Python's 4300-digit limit for int(str): tomllib raises ValueError

FOUND_CRASHERS = {  # input -> (the parse, the words its InputError must hold; once a crash, now refused)
    # body/model.py, parse_preset
    "preset parts[1] = 1 (AttributeError)": (
        _preset(lambda d: d["parts"].__setitem__(1, 1)), "field 'parts[1]': expected a table"),
    "preset parts[1].parent = ['torso'] (TypeError)": (
        _preset(lambda d: d["parts"][1].__setitem__("parent", ["torso"])), "field 'parts[1].parent': expected a string"),
    "preset parts[2].mirror = ['x'] (TypeError)": (
        _preset(lambda d: d["parts"][2].__setitem__("mirror", ["x"])), "field 'parts[2].mirror': expected a string"),
    "preset parts[1].dofs = 5 (TypeError)": (
        _preset(lambda d: d["parts"][1].__setitem__("dofs", 5)), "field 'parts[1].dofs': expected a list of tables"),
    "preset parts[1].dofs = [5] (TypeError)": (
        _preset(lambda d: d["parts"][1].__setitem__("dofs", [5])), "field 'parts[1].dofs[0]': expected a table"),
    "preset joints = [] (AttributeError)": (
        _preset(lambda d: d.__setitem__("joints", [])), "field 'joints': expected a table"),
    "preset joints.head = [['torso'], 'tip'] (TypeError)": (
        _preset(lambda d: d["joints"].__setitem__("head", [["torso"], "tip"])), "field 'joints.head'"),
    "preset model = [] (AttributeError)": (
        _preset(lambda d: d.__setitem__("model", [])), "field 'model': expected a table"),
    "preset model.name = 5 (accepted as '5')": (
        _preset(lambda d: d["model"].__setitem__("name", 5)), "field 'model.name': expected a string"),
    "preset parts[1].axis = [0, 0, 0] (NaN axis, FloatingPointError)": (
        _preset(lambda d: d["parts"][1].__setitem__("axis", [0.0, 0.0, 0.0])),
        "field 'parts[1].axis': axis must not be zero"),
    "preset dof axis with a 401-digit integer (OverflowError)": (
        _preset(lambda d: d["parts"][0]["dofs"][1].__setitem__("axis", [0.0, 1.0, 10**400])),
        "field 'parts[0].dofs[1].axis': number too large for a float"),
    "preset dof limits with a 401-digit integer (OverflowError)": (
        _preset(lambda d: d["parts"][0]["dofs"][1].__setitem__("limits", [0, 10**400])),
        "field 'parts[0].dofs[1].limits': number too large for a float"),
    "preset file with a 5000-digit integer (ValueError)": (
        _file("preset.toml", PRESET_TEXT.replace("length = 520.0", f"length = {_HUGER}"), load_preset),
        "preset.toml: not valid TOML: Exceeds the limit"),
    "preset file not UTF-8 (UnicodeDecodeError)": (
        _file("preset.toml", b"\xff\xfe[model]\n", load_preset), "preset.toml: not UTF-8 text"),
    # track.py, TrackConfig.from_toml
    "run.toml [[run]] (AttributeError)": (
        _run_toml(_RUN.replace("[run]", "[[run]]")), "run.toml, field 'run': expected a [run] table"),
    "run.toml [[config]] (TypeError)": (
        _run_toml(_RUN.replace("[config]", "[[config]]")), "run.toml, field 'config': expected a [config] table"),
    "run.toml config = 5 (TypeError)": (
        _run_toml("config = 5\n"), "run.toml, field 'config': expected a [config] table, got 5"),
    "run.toml views = 5 (TypeError)": (
        _run_toml(_RUN + "views = 5\n"), "run.toml, field 'config.views': must be a list of camera names, got 5"),
    "run.toml [run] sequence = 5 (TypeError)": (
        _run_toml(_RUN.replace('version = "0.1.0"', "sequence = 5")), "run.toml, field 'run.sequence'"),
    "run.toml not UTF-8 (UnicodeDecodeError)": (_run_toml(b"\xff\xfe[run]\n"), "run.toml: not UTF-8 text"),
    "run.toml with a 5000-digit integer (ValueError)": (
        _run_toml(_RUN.replace("300", _HUGER)), "run.toml: not valid TOML: Exceeds the limit"),
    "run.toml seed with a 401-digit integer": (
        _run_toml(_RUN + f"seed = -{_HUGE}\n"), "run.toml, field 'config.seed': must be at least 0"),
    "run.toml A with a 401-digit integer (OverflowError)": (
        _run_toml(_RUN + f"A = {_HUGE}\n"), "run.toml, field 'config.A': must be a finite number"),
    # cameras.py, load_calibration
    "calibration.toml huge integer translation (OverflowError)": (
        _file("calibration.toml", CALIBRATION.replace("\ntranslation = [", f"\ntranslation = [{_HUGE}, 0.0, 0.0] #", 1),
              load_calibration), "field 'cam_0.translation': number too large for a float"),
    "calibration.toml huge integer in metres (OverflowError)": (
        _file("calibration.toml", CALIBRATION.replace('units = "mm"', 'units = "m"').replace(
            "\ntranslation = [", f"\ntranslation = [{'9' * 308}, 0.0, 0.0] #", 1), load_calibration),
        "field 'cam_0.translation': numbers must be finite"),
    "calibration.toml 1e999999 m (decimal.Overflow)": (
        _file("calibration.toml", re.sub(r"\ntranslation = \[[^,]+,", "\ntranslation = [1e999999,",
                                         CALIBRATION.replace('units = "mm"', 'units = "m"'), count=1), load_calibration),
        "field 'cam_0.translation': numbers must be finite"),
    "calibration.toml huge integer matrix (OverflowError)": (
        _file("calibration.toml", re.sub(r"matrix = \[\[[^,]+,", f"matrix = [[{_HUGE},", CALIBRATION, count=1),
              load_calibration), "field 'cam_0.matrix': number too large for a float"),
    "calibration.toml huge integer size (OverflowError)": (
        _file("calibration.toml", CALIBRATION.replace("size = [64, 48]", f"size = [{_HUGE}, 48]", 1), load_calibration),
        "field 'cam_0.size': width and height must be positive and at most 1048576 pixels"),
    "calibration.toml with a 5000-digit integer (ValueError)": (
        _file("calibration.toml", CALIBRATION.replace("size = [64, 48]", f"size = [{_HUGER}, 48]", 1), load_calibration),
        "calibration.toml: not valid TOML: Exceeds the limit"),
}


@pytest.mark.parametrize("case", list(FOUND_CRASHERS))
def test_found_crashers_are_refused(case: str, tmp_path: Path) -> None:
    """Each input that once crashed a parser now raises an InputError naming the file and field."""
    from markerless.errors import InputError

    run, words = FOUND_CRASHERS[case]
    with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"), \
            pytest.raises(InputError) as caught:
        run(tmp_path) if run.__code__.co_argcount else run()
    assert words in str(caught.value)
    assert str(caught.value).startswith(("preset.toml", str(tmp_path)))


NONSENSE_PRESETS = {  # once accepted silently
    "length = inf": (lambda d: d["parts"][1].__setitem__("length", math.inf), "parts[1].length"),
    "radius = [60, nan]": (lambda d: d["parts"][1].__setitem__("radius", [60.0, math.nan]), "parts[1].radius"),
    "depth_ratio = inf": (lambda d: d["parts"][1].__setitem__("depth_ratio", math.inf), "parts[1].depth_ratio"),
    "dof name = 5": (lambda d: d["parts"][1]["dofs"][0].__setitem__("name", 5), "parts[1].dofs[0].name"),
}


@pytest.mark.parametrize("case", list(NONSENSE_PRESETS))
def test_nonsense_preset_values_are_refused(case: str) -> None:
    from markerless.errors import InputError

    edit, field = NONSENSE_PRESETS[case]
    with pytest.raises(InputError, match=re.escape(f"preset.toml, field '{field}'")):
        _preset(edit)()


NONSENSE_RUN_TOML = {  # run.toml line -> (field, words); once accepted, or refused with a Python message
    "coarse = 1.5": ("coarse", "must be an integer, got 1.5"),
    "coarse = 'many'": ("coarse", "must be an integer, got 'many'"),
    "coarse = true": ("coarse", "must be an integer, got True"),
    "seed = \"x\"": ("seed", "must be an integer, got 'x'"),
    "seed = -1": ("seed", "must be at least 0, got -1"),
    "stop = -3": ("stop", "must be greater than start = 0"),
    "stop = 0": ("stop", "must be greater than start = 0"),
    "start = -1": ("start", "must be at least 0"),
    "noise_scale = nan": ("noise_scale", "must be a finite number, got nan"),
    "sigma_g = 0": ("sigma_g", "must be positive"),
    "feedback = 1": ("feedback", "must be true or false, got 1"),
    "body = 5": ("body", "must be a string, got 5"),
    "views = [\"C1\", 2]": ("views", "must be a list of camera names"),
}


@pytest.mark.parametrize("line", list(NONSENSE_RUN_TOML))
def test_nonsense_run_toml_values_are_refused(line: str, tmp_path: Path) -> None:
    from markerless.errors import InputError

    field, words = NONSENSE_RUN_TOML[line]
    text = _RUN.replace("coarse = 300\n", "") + line + "\n"
    with pytest.raises(InputError) as caught:
        _run_toml(text)(tmp_path)
    assert str(caught.value).startswith(f"{tmp_path / 'run.toml'}, field 'config.{field}': ")
    assert words in str(caught.value)


def test_run_toml_settings_are_normalised(tmp_path: Path) -> None:
    """An integer for a float setting becomes a float, views a tuple; the config round-trips through to_toml."""
    from markerless.track import TrackConfig

    config, seq = _run_toml(_RUN + "A = 1\nviews = [\"C1\", \"C2\"]\n")(tmp_path)
    assert type(config.A) is float and config.A == 1.0 and config.views == ("C1", "C2") and seq is None
    again, _ = _file("again.toml", config.to_toml(Path("/seq")), TrackConfig.from_toml)(tmp_path)
    assert again == config and hash(again) == hash(config)


# --------------------------------------------------------------------------- no pickles


def test_no_pickles_in_the_package() -> None:
    """Every np.load passes allow_pickle=False, and nothing loads pickles (docs/robustness.md)."""
    src = Path(__file__).resolve().parents[1] / "src" / "markerless"
    loads, offenders = 0, []
    for path in sorted(src.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        for match in re.finditer(r"\b(?:np|numpy)\.load\(", text):
            loads += 1
            call = text[match.start(): text.find(")", match.start()) + 1]
            if "allow_pickle=False" not in call:
                offenders.append(f"{path.name}: {call}")
        for bad in ("allow_pickle=True", "pickle.load", "import pickle", "marshal.load"):
            if bad in text:
                offenders.append(f"{path.name}: {bad}")
    assert loads >= 3 and offenders == []


# --------------------------------------------------------------------------- bad input through the command line


@pytest.fixture(scope="module")
def tiny_sequence(tmp_path_factory) -> Path:
    """2 cameras (64x48), 3 frames, exact masks, PNG images."""
    from markerless.mocap import motion_joints
    from markerless.synth.gait import gait_motion
    from markerless.synth.sequence import SynthSettings, synthesize

    out = tmp_path_factory.mktemp("cli") / "base"
    synthesize(motion_joints(gait_motion(n_frames=3, fps=60.0)), 60.0, out, default_rig(2, size=(64, 48)),
               SynthSettings(masks="exact", seed=0, image_format="png"), name="tiny")
    return out


def _sub(path: Path, pattern: str, new: str) -> None:
    text, n = re.subn(pattern, new, path.read_text(), count=1)
    assert n == 1, (path, pattern)
    path.write_text(text)


def _to_truncated_video(seq: Path) -> None:
    import cv2
    import shutil

    (seq / "video").mkdir()
    for cam in ("C1", "C2"):
        writer = cv2.VideoWriter(str(seq / "video" / f"{cam}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 60.0, (64, 48))
        for f in range(3):
            writer.write(cv2.imread(str(seq / "images" / cam / f"{f:06d}.png")))
        writer.release()
        shutil.rmtree(seq / "images" / cam)
    data = (seq / "video" / "C1.avi").read_bytes()
    (seq / "video" / "C1.avi").write_bytes(data[: len(data) * 3 // 5])


def _to_metres_without_units(seq: Path) -> None:
    from markerless.io.calibration import format_calibration, load_calibration

    text = format_calibration(load_calibration(seq / "calibration.toml"), units="m")
    (seq / "calibration.toml").write_text(text.replace('[metadata]\nunits = "m"\n', ""))


BAD_SEQUENCES = {  # what is broken -> (edit, extra options, words the one-line error must hold)
    "calibration.toml missing": (lambda s: (s / "calibration.toml").unlink(), [], "missing calibration.toml"),
    "calibration.toml not TOML": (lambda s: (s / "calibration.toml").write_text("[cam_0\n"), [], "not valid TOML"),
    "calibration field missing": (lambda s: _sub(s / "calibration.toml", r"\ndistortions =", "\ndistortion ="), [],
                                  "camera 'C1', field 'cam_0.distortions': missing field"),
    "calibration NaN": (lambda s: _sub(s / "calibration.toml", r"translation = \[[^,]+,", "translation = [nan,"), [],
                        "field 'cam_0.translation': numbers must be finite"),
    "calibration in metres without units": (_to_metres_without_units, [], "calibration.toml, field "
                                            "'metadata.units': the cameras lie within 7 mm of each other (C1 to C2); "
                                            'a rig that sees a whole person spans metres: looks like metres: add '
                                            '[metadata] units = "m"'),
    "calibration of another resolution": (
        lambda s: _sub(s / "calibration.toml", r"matrix = \[\[([^,]+), 0.0, [^\]]+\]", r"matrix = [[\1, 0.0, 95.5]"),
        [], "camera 'C1', field 'cam_0.matrix': the principal point (95.5, 23.5) lies outside the 64x48 image; "
            "was the camera calibrated at another resolution (about 192x48)?"),
    "camera without images": (lambda s: (s / "images" / "C2").rename(s / "images" / "cam2"), [],
                              "camera 'C2': no video/C2.mp4"),
    "wrong image size": (lambda s: __import__("cv2").imwrite(str(s / "images" / "C1" / "000000.png"),
                                                              np.zeros((50, 64, 3), np.uint8)), [],
                         "frame 0: image is 64x50 pixels, but calibration.toml says 64x48"),
    "different frame counts": (lambda s: ((s / "images" / "C2" / "000002.png").unlink(),
                                          (s / "masks" / "C2" / "000002.png").unlink()), [],
                               "cameras have different frame counts (C1: 3, C2: 2)"),
    "truncated video": (_to_truncated_video, [], "video/C1.avi, camera 'C1': cannot open the video"),
    "init_joints NaN": (lambda s: _sub(s / "init_joints.csv", r"\n0,[^,]+,", "\n0,nan,"), [],
                        "init_joints.csv, frame 0, field 'pelvis_x': line 2: value 'nan' is not finite"),
    "init_joints missing a joint": (lambda s: (s / "init_joints.csv").write_text("\n".join(
        ",".join(c for i, c in enumerate(line.split(",")) if not 4 <= i <= 6)
        for line in (s / "init_joints.csv").read_text().splitlines()) + "\n"), [], "header has no column 'neck_x'"),
    "unknown --views camera": (None, ["--views", "C1,C9"], "unknown cameras ['C9']; the sequence has ['C1', 'C2']"),
    "keypoints of an unknown camera": (lambda s: (s / "keypoints" / "cam01_json").mkdir(parents=True), [],
                                       "keypoint folders ['cam01_json'] name no camera"),
    "two keypoint files of one frame": (
        lambda s: ((s / "keypoints" / "C1").mkdir(parents=True),
                   (s / "keypoints" / "C1" / "C1_000000000001_keypoints.json").write_text('{"people": []}'),
                   (s / "keypoints" / "C1" / "C1_1.json").write_text('{"people": []}')), [],
        "camera 'C1', frame 1: frame 1 has two files"),
    "--keypoints without keypoint files": (None, ["--keypoints"], "seq/keypoints, field 'keypoints': --keypoints: "
                                           "none of the cameras ['C1', 'C2'] has a keypoints/<cam>/ folder"),
    "run.toml coarse not an integer": (
        lambda s: (s / "run.toml").write_text(_RUN.replace("coarse = 300", "coarse = 'many'")),
        ["--config", "{seq}/run.toml"], "run.toml, field 'config.coarse': must be an integer, got 'many'"),
}


@pytest.mark.parametrize("case", list(BAD_SEQUENCES))
def test_track_refuses_bad_input_in_one_line(case: str, tiny_sequence: Path, tmp_path: Path) -> None:
    """`markerless track` on a broken sequence: exit code 2 and one line naming file/camera/frame/field."""
    import shutil

    from typer.testing import CliRunner

    from markerless.cli import app

    edit, options, words = BAD_SEQUENCES[case]
    seq = tmp_path / "seq"
    shutil.copytree(tiny_sequence, seq)
    if edit is not None:
        edit(seq)
    options = [o.format(seq=seq) for o in options]
    result = CliRunner().invoke(app, ["track", str(seq), "--out", str(tmp_path / "out"), "--coarse", "5",
                                      "--fine", "5", *options])
    output = " ".join(result.output.split())
    assert result.exit_code == 2, output
    assert "error: " in output and words in output and "Traceback" not in output


def test_track_reports_a_damaged_frame_in_one_line(tiny_sequence: Path, tmp_path: Path) -> None:
    """A mask that cannot be decoded at frame 1: one `warning:` line, 1 of 3 frames kept, exit code 0."""
    import shutil

    from typer.testing import CliRunner

    from markerless.cli import app

    seq = tmp_path / "seq"
    shutil.copytree(tiny_sequence, seq)
    (seq / "masks" / "C1" / "000001.png").write_bytes(b"\x89PNG\r\n\x1a\n damaged")
    result = CliRunner().invoke(app, ["track", str(seq), "--out", str(tmp_path / "out"), "--coarse", "5",
                                      "--fine", "5"])
    assert result.exit_code == 0, result.output
    warning_lines = [line for line in result.stderr.splitlines() if "warning" in line.lower()]
    assert len(warning_lines) == 1, result.stderr
    assert " ".join(warning_lines[0].split()).startswith("warning: camera 'C1': cannot read frame 1 of 3 from ")
    assert "SequenceWarning" not in result.output and "warnings.warn" not in result.output
    assert "tracked 1 of 3 frames (a frame could not be read" in " ".join(result.stdout.split())
    assert len((tmp_path / "out" / "joints3d.csv").read_text().splitlines()) == 2  # header + frame 0


def test_track_names_a_damaged_image_beside_its_mask_and_records_it(tiny_sequence: Path, tmp_path: Path) -> None:
    """Issue 25, item 8: an image that cannot be decoded, where masks are given, is one `warning:` line naming the
    file and frame; the frame is tracked from its mask and marked in track.npz's ``damaged_images (F, V)``."""
    import shutil

    from typer.testing import CliRunner

    from markerless.cli import app

    seq = tmp_path / "seq"
    shutil.copytree(tiny_sequence, seq)
    (seq / "images" / "C2" / "000001.png").write_bytes(b"\x89PNG\r\n\x1a\n damaged")
    result = CliRunner().invoke(app, ["track", str(seq), "--out", str(tmp_path / "out"), "--coarse", "5",
                                      "--fine", "5"])
    assert result.exit_code == 0, result.output
    warning_lines = [" ".join(line.split()) for line in result.stderr.splitlines() if "warning" in line.lower()]
    assert warning_lines == [f"warning: {seq / 'images' / 'C2' / '000001.png'}, camera 'C2', frame 1: cannot read "
                             "this image (truncated or damaged file); its mask is used, so the frame is kept"]
    assert "tracked 3 of 3 frames;" in " ".join(result.stdout.split())
    with np.load(tmp_path / "out" / "track.npz") as npz:
        assert list(npz["views"]) == ["C1", "C2"]
        np.testing.assert_array_equal(npz["damaged_images"], [[False, False], [False, True], [False, False]])
