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
from markerless.io.joints_csv import read_joints_csv, write_joints_csv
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


def test_a_start_past_the_end_is_an_error_and_an_empty_run_is_named(seq, tmp_path):
    """Issue 25, item 3: `--start` past the end names the field and the length; a run that tracked nothing
    (its first frame unreadable) is refused by `export` naming track.npz, and `report` does not claim that
    the sequence it was given is missing."""
    result = _run("track", seq, "--out", tmp_path / "o", *SMALL[:4], "--start", "200")
    assert result.exit_code == 2
    assert f"error: {seq}, field 'start': start = 200 is past the end: the sequence has 3 frames (0 to 2)" \
        in _words(result)
    assert not (tmp_path / "o" / "track.npz").exists()

    broken = tmp_path / "broken"
    shutil.copytree(seq, broken)
    (broken / "masks" / "C1" / "000002.png").write_bytes(b"not a PNG")
    frames, truth = read_joints_csv(broken / "groundtruth.csv")
    write_joints_csv(broken / "init_joints.csv", truth[frames == 2], [2])  # the first pose of frame 2 is given
    out = tmp_path / "empty"
    result = _run("track", broken, "--out", out, *SMALL[:4], "--start", "2")
    assert result.exit_code == 0 and "tracked 0 of 1 frames (a frame could not be read" in _words(result)
    result = _run("export", out, "--bvh", tmp_path / "x.bvh")
    assert result.exit_code == 2
    assert f"error: {out / 'track.npz'}, field 'frames': the run holds no frame" in _words(result)
    result = _run("report", out, broken)
    assert result.exit_code == 0, result.output
    page = (out / "report.html").read_text()
    assert "No overlay: the run holds no frame." in page and "was not found" not in page


def test_tracking_into_a_folder_that_holds_a_run(seq, tmp_path):
    """Issue 25, item 9: a second run into OUT is refused without --overwrite; --overwrite removes the earlier
    run's files (RUN_FILES: metrics.json and overlay/ too) and nothing else; --resume still continues."""
    from markerless.io.run import RUN_FILES
    from markerless.track import CHECKPOINT, track_sequence

    assert CHECKPOINT in RUN_FILES
    out = tmp_path / "o"
    assert _run("track", seq, "--out", out, *SMALL).exit_code == 0
    first = (out / "joints3d.csv").read_bytes()
    (out / "metrics.json").write_text("{}")
    (out / "overlay").mkdir()
    (out / "overlay" / "C1.mp4").write_bytes(b"old")
    (out / "notes.txt").write_text("mine")
    result = _run("track", seq, "--out", out, *SMALL, "--seed", "1")
    assert result.exit_code == 2
    assert (f"error: {out}, field '--out': already holds a run (joints3d.csv, angles.csv, track.npz, motion.bvh, "
            "run.toml, first_pose.csv, joint_spread.csv, metrics.json, overlay); pass --overwrite to replace it, or --resume to continue an "
            "interrupted one") in _words(result)
    assert (out / "joints3d.csv").read_bytes() == first and (out / "metrics.json").exists()
    result = _run("track", seq, "--out", out, *SMALL, "--resume")
    assert result.exit_code == 2 and "holds a finished run, with no checkpoint to resume from" in _words(result)
    result = _run("track", seq, "--out", out, *SMALL, "--overwrite")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["angles.csv", "first_pose.csv", "joint_spread.csv", "joints3d.csv",
                                                     "motion.bvh", "notes.txt", "run.toml", "track.npz"]
    assert (out / "joints3d.csv").read_bytes() == first

    # --resume: a run killed after its first frame's checkpoint continues to the same outputs
    class Stop(Exception):
        pass

    def interrupt(f, *_):
        if f == 0:
            raise Stop

    config = TrackConfig(coarse=20, fine=20, stop=2, checkpoint_every=1)
    killed = tmp_path / "killed"
    with pytest.raises(Stop):
        track_sequence(seq, killed, config, progress=interrupt)
    (killed / "report.html").write_text("of an earlier state")
    result = _run("track", seq, "--out", killed, *SMALL, "--checkpoint-every", "1", "--resume")
    assert result.exit_code == 0, result.output
    assert not (killed / "report.html").exists() and not (killed / CHECKPOINT).exists()
    reference = tmp_path / "reference"
    assert _run("track", seq, "--out", reference, *SMALL, "--checkpoint-every", "1").exit_code == 0
    assert (killed / "joints3d.csv").read_bytes() == (reference / "joints3d.csv").read_bytes()


def test_demo_writes_into_the_user_cache_not_the_current_folder(tmp_path, monkeypatch):
    """Issue 25, item 10: without --out the demo's folder is demo/ in the user cache folder (platformdirs)."""
    import sys

    from markerless.cli import demo_folder

    if sys.platform.startswith("linux"):
        monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
        assert demo_folder() == tmp_path / "cache" / "markerless" / "demo"
    assert Path.cwd() not in demo_folder().parents
    result = CliRunner().invoke(app, ["demo", "--help"], env={"COLUMNS": "250"})
    assert "~/.cache/markerless/demo on Linux" in _words(result)
    assert "markerless-demo/" in (REPO / ".gitignore").read_text().splitlines()  # the old default


def test_track_reads_an_easymocap_calibration(seq, tmp_path):
    """Issue 25, item 16: a sequence folder with intri.yml + extri.yml and no calibration.toml tracks, and
    `batch` finds it."""
    from markerless.batch.manifest import find_sequences
    from markerless.io.calibration import load_calibration
    from test_sequence import _write_easymocap

    easy = tmp_path / "easymocap"
    shutil.copytree(seq, easy)
    _write_easymocap(load_calibration(easy / "calibration.toml"), easy, sizes=False)
    (easy / "calibration.toml").unlink()
    result = _run("track", easy, "--out", tmp_path / "o", *SMALL)
    assert result.exit_code == 0, result.output
    assert "tracked 2 of 2 frames" in _words(result)
    assert find_sequences(easy) == [easy.resolve()]
