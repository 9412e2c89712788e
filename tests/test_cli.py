"""The command line: options generated from the settings, their errors, help and `track --config` (issue 25)."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from markerless.cameras import default_rig
from markerless.cli import app
from markerless.config import TrackConfig
from markerless.io.calibration import format_calibration
from markerless.mocap import motion_joints
from markerless.schema import settings_of
from markerless.synth.gait import gait_motion
from markerless.synth.sequence import SynthSettings, synthesize

REPO = Path(__file__).resolve().parents[1]
SMALL = ["--coarse", "20", "--fine", "20", "--stop", "2"]


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "walk"
    synthesize(motion_joints(gait_motion(n_frames=3, fps=60.0)), 60.0, out, default_rig(2, size=(64, 48)),
               SynthSettings(masks="exact", seed=0, image_format="png"), name="walk")
    return out


def _run(*args: str):
    return CliRunner().invoke(app, [str(a) for a in args])


def _words(result) -> str:
    return " ".join(result.output.replace("│", " ").split())


def test_a_bad_choice_is_refused_in_the_checkers_words(seq, tmp_path):
    """Issue 25, item 1: no "Value error," (pydantic's wording) in the message."""
    result = _run("track", seq, "--out", tmp_path / "o", "--filter", "kalman")
    assert result.exit_code == 2
    assert "Invalid value for '--filter': must be one of hpf, condensation, apf; got 'kalman'" in _words(result)
    assert "Value error" not in result.output
    for option, value, words in (("--coarse", "0", "must be at least 1, got 0"),
                                 ("--explore", "1.5", "must be a fraction in [0, 1], got 1.5"),
                                 ("--seed", "x", "must be an integer, got 'x'")):
        result = _run("track", seq, "--out", tmp_path / "o", option, value)
        assert result.exit_code == 2 and f"Invalid value for '{option}': {words}" in _words(result), result.output
    result = _run("synth", "--out", tmp_path / "s", "--masks", "most")
    assert result.exit_code == 2 and "must be one of exact, noisy, none; got 'most'" in _words(result)


@pytest.mark.parametrize("options, words", [
    (["--views", "C9"], "unknown cameras ['C9']"),
    (["--explore-limbs", "l_wing"], "unknown parts ['l_wing']"),
    (["--stop", "0"], "field 'stop': must be greater than start = 0"),
])
def test_no_progress_bar_before_a_bad_input_error(seq, tmp_path, options, words):
    """Issue 25, item 2: the one-line error stands alone, with no empty "0/? frames" bar above it."""
    result = _run("track", seq, "--out", tmp_path / "o", *SMALL, *options)
    assert result.exit_code == 2 and words in _words(result)
    assert result.stderr.strip().startswith("error:") and "frames" not in result.stderr and "fps" not in result.stderr


def test_help_keeps_the_extras_names_and_cites_the_repositorys_docs():
    """Issue 25, items 4 and 5: Rich markup does not eat "[rerun]"; no "DESIGN.md", which is not in the repository."""
    result = CliRunner().invoke(app, ["track", "--help"], env={"COLUMNS": "250"})
    assert result.exit_code == 0
    assert "markerless[rerun]" in result.output and "markerless[cuda]" in result.output
    assert "DESIGN.md" not in result.output and "docs/conventions.md" in result.output
    header = [line for line in format_calibration(default_rig(1)).splitlines() if line.startswith("#")]
    assert "DESIGN.md" not in "".join(header) and "docs/conventions.md" in header[0]
    assert (REPO / "docs" / "conventions.md").is_file()


def test_track_config_repeats_a_run_without_seq(seq, tmp_path):
    """Issue 25, item 6: `markerless track --config run.toml --out OUT2` finds the sequence in run.toml."""
    first, again = tmp_path / "first", tmp_path / "again"
    assert _run("track", seq, "--out", first, *SMALL).exit_code == 0
    assert "`markerless track --config run.toml` repeats it" in (first / "run.toml").read_text()
    result = _run("track", "--out", again, "--config", first / "run.toml")
    assert result.exit_code == 0, result.output
    assert (again / "joints3d.csv").read_bytes() == (first / "joints3d.csv").read_bytes()
    copy = tmp_path / "copy"
    shutil.copytree(seq, copy)
    result = _run("track", copy, "--out", tmp_path / "explicit", "--config", first / "run.toml")
    assert result.exit_code == 0, result.output
    named = tomllib.loads((tmp_path / "explicit" / "run.toml").read_text())["run"]["sequence"]
    assert named == str(copy.resolve())  # an explicit SEQ wins
    result = _run("track", "--out", tmp_path / "none")
    assert result.exit_code == 2 and "name the sequence folder SEQ" in _words(result)


def test_every_option_defaults_to_the_settings_default():
    """The options are generated from TrackConfig: same names, defaults and help."""
    from markerless.cli import track

    settings = settings_of(TrackConfig)
    options = {}
    for name, param in __import__("inspect").signature(track).parameters.items():
        if name in settings:
            options[name] = param.default
    assert set(options) == {n for n, s in settings.items() if s.cli and s.cli != "--delta"}
    for name, info in options.items():
        s = settings[name]
        value = info.default if s.kind == "bool" else (None if info.default is None else s.parse(info.default))
        assert value == getattr(TrackConfig(), name), name
        assert info.param_decls[0] == s.cli.split("/")[0] or s.kind == "bool"


def test_set_reaches_the_settings_without_an_option(seq, tmp_path):
    result = _run("track", seq, "--out", tmp_path / "o", *SMALL, "--set", "edge_ksize=5", "--set", "n_edge=4")
    assert result.exit_code == 0, result.output
    config, _ = TrackConfig.from_toml(tmp_path / "o" / "run.toml")
    assert (config.edge_ksize, config.n_edge, config.coarse) == (5, 4, 20)
    result = _run("track", seq, "--out", tmp_path / "p", "--set", "coarse=5")
    assert result.exit_code == 2 and "coarse has an option of its own: use --coarse" in _words(result)
    result = _run("track", seq, "--out", tmp_path / "p", "--set", "edge_ksize=4")
    assert result.exit_code == 2 and "field '--set edge_ksize': must be an odd positive integer, got 4" in _words(result)
    assert np.isfinite(np.loadtxt(tmp_path / "o" / "joints3d.csv", delimiter=",", skiprows=1)).all()
