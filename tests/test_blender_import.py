"""scripts/blender_import.py without Blender: the BVH header it reads and the settings it gives Blender.

``bpy`` exists only inside Blender, so the script keeps it in ``main``; these
tests load the script as a module and check everything else on files written
by :func:`markerless.export.write_model_bvh`.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from markerless.body import load_preset
from markerless.export import write_model_bvh

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "blender_import.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("blender_import", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["blender_import"] = module  # dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        del sys.modules["blender_import"]
    assert "bpy" not in sys.modules  # loading it did not need Blender


def _export(path: Path, n_frames: int = 60, fps: float = 60.0, units: str = "cm", y_up: bool = True) -> Path:
    model = load_preset("default")
    states = np.tile(model.rest_state(), (n_frames, 1))
    states[:, model.dof_index("root_tx")] = np.linspace(0.0, 800.0, n_frames)
    states[:, model.dof_index("root_tz")] = 950.0
    states[:, model.dof_index("l_knee_flex")] = 0.4 * np.sin(np.linspace(0, 6, n_frames)) ** 2
    write_model_bvh(path, model, states, fps, units=units, y_up=y_up)
    return path


@pytest.mark.parametrize("units, y_up", [("cm", True), ("m", True), ("mm", False), ("cm", False)])
def test_header_gives_frames_rate_units_and_axes(script, tmp_path, units, y_up):
    header = script.read_header(_export(tmp_path / "walk.bvh", units=units, y_up=y_up))
    assert header.frames == 60 and header.frame_time == 1 / 60
    assert header.up == ("y" if y_up else "z")
    assert 1.4 < header.height * script.SCALE_TO_M[units] < 2.0  # the default body, standing
    options = script.import_options(header)
    assert options["global_scale"] == script.SCALE_TO_M[units]
    assert (options["axis_forward"], options["axis_up"]) == (("-Z", "Y") if y_up else ("Y", "Z"))  # docs/export.md
    assert options["rotate_mode"] == "NATIVE" and not options["update_scene_duration"]
    # The caller's choice wins over the guesses.
    forced = script.import_options(header, units="mm", up="z", start=11)
    assert forced["global_scale"] == 0.001 and forced["axis_up"] == "Z" and forced["frame_start"] == 11


def test_scene_spans_exactly_the_files_frames(script, tmp_path):
    """Frames 1-60 for 60 frames (Blender's importer leaves a new scene at 1-250)."""
    header = script.read_header(_export(tmp_path / "walk.bvh", n_frames=60, fps=60.0))
    assert script.scene_settings(header) == dict(frame_start=1, frame_end=60, fps=60, fps_base=1.0)
    later = script.scene_settings(header, start=101)
    assert (later["frame_start"], later["frame_end"]) == (101, 160)
    ntsc = script.scene_settings(script.read_header(_export(tmp_path / "ntsc.bvh", n_frames=5, fps=30000 / 1001)))
    assert ntsc["fps"] == 30 and ntsc["fps"] / ntsc["fps_base"] == pytest.approx(30000 / 1001, rel=1e-12)
    assert ntsc["frame_end"] == 5


def test_arguments_after_the_double_dash(script):
    argv = ["blender", "--background", "--python", "scripts/blender_import.py", "--", "walk.bvh", "--units", "m",
            "--start", "0", "--save", "walk.blend"]
    args = script.parse_args(argv)
    assert (args.bvh, args.units, args.up, args.start, args.save) == (Path("walk.bvh"), "m", None, 0, Path("walk.blend"))
    with pytest.raises(SystemExit):
        script.parse_args(["--", "walk.bvh", "--units", "inch"])


def test_units_that_do_not_fit_a_person_are_asked_for(script):
    assert [script.guess_units(h) for h in (1.75, 175.0, 1750.0)] == ["m", "cm", "mm"]
    with pytest.raises(ValueError, match="--units"):
        script.guess_units(40.0)  # 0.4 m, 4 m or 40 m: none is a person


@pytest.mark.parametrize("text, words", [
    ("MOTION\nFrames: 1\n", "starts with HIERARCHY"),
    ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n", "line 4: OFFSET needs three"),
    ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 x 0\n}\nMOTION\n", "line 4: OFFSET: 'x' is not a number"),
    ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\nMOTION\n", "line 5: MOTION before every joint is closed"),
    ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n}\n", "no MOTION section"),
    ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n}\nMOTION\nFrames: 2.5\nFrame Time: 0.1\n", "line 7: Frames: '2.5'"),
    ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n}\nMOTION\nFrames: 2\nFrame Time: 0\n", "line 8: Frame Time must be"),
    ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n}\nMOTION\nFrames: 2\n", "line 8: expected 'Frames: N'"),
])
def test_bad_headers_name_the_line(script, tmp_path, text, words):
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    with pytest.raises(ValueError) as info:
        script.read_header(path)
    assert str(info.value).startswith(f"{path}: ") and words in str(info.value)
