"""The ``markerless`` command line (DESIGN.md §5).

One function per command; each parses its options, calls the library and
reports with :mod:`rich`. Bad input — a missing file, a malformed BVH, an
impossible option — ends the command with a one-line message naming the file,
camera, frame or field (from :class:`~markerless.errors.InputError`) and exit
code 2, without a traceback; see :func:`user_errors`.

::

    markerless synth --out SEQ                       # the built-in walking motion
    markerless synth --motion 131_01.bvh --out SEQ --cameras 4 --frames 120 --seed 1
"""

from __future__ import annotations

import functools
import inspect
import warnings
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, NoReturn, Optional

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from markerless.config import TrackConfig, parse_assignments
from markerless.errors import InputError, InputWarning
from markerless.io.humaneva import MODES as IMPORT_MODES
from markerless.io.units import UNIT_MM
from markerless.schema import ANY, CAMERA_NAMES, COUNT, NON_NEGATIVE, POSITIVE, Rule, choices, parse_value, settings_of
from markerless.synth.sequence import MASK_MODES

app = typer.Typer(
    name="markerless",
    help="Model-based markerless 3D human motion capture by particle filtering.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)

console = Console()
"""Where results go (stdout)."""

err_console = Console(stderr=True)
"""Where progress and errors go (stderr)."""

EXIT_BAD_INPUT = 2
"""Exit code for bad input (as for a bad command-line option)."""


# --------------------------------------------------------------------------- helpers


def fail(message: str) -> NoReturn:
    """Print ``error: message`` on one line to stderr and exit with code 2."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", soft_wrap=True, highlight=False)
    raise typer.Exit(code=EXIT_BAD_INPUT)


@contextmanager
def user_errors() -> Iterator[None]:
    """Turn bad-input exceptions into :func:`fail`: one line, exit code 2, no traceback.

    Catches :class:`~markerless.errors.InputError` (its message names the file,
    camera, frame and field) and :class:`FileExistsError` (an output that
    would be overwritten). Anything else is a bug and keeps its traceback.
    """
    try:
        yield
    except (InputError, FileExistsError) as exc:
        fail(str(exc))
    except ModuleNotFoundError as exc:  # an optional extra that is not installed
        fail(f"{exc} (install the extra it belongs to, e.g. pip install 'markerless[batch]')")


@contextmanager
def sequence_warnings() -> Iterator[list[str]]:
    """Print each :class:`~markerless.errors.InputWarning` (and
    :class:`~markerless.likelihood.DeviceWarning`) as one ``warning:`` line on stderr.

    A sequence that can be used but not all of it (a damaged frame ends the
    run early, a folder not in ``calibration.toml`` is ignored), a calibration
    that looks unusual, or a device that is not there, warns instead of failing;
    inside this block each such
    warning is printed once, as ``warning: <message>``, instead of Python's
    two-line warning with the source file and line. Yields the list of
    messages printed so far. Other warnings are shown as usual.
    """
    from markerless.likelihood import DeviceWarning

    one_line = (InputWarning, DeviceWarning)
    notes: list[str] = []
    with warnings.catch_warnings():
        for category in one_line:
            warnings.simplefilter("always", category)  # our own de-duplication below, by message
        show_others = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None) -> None:
            if not issubclass(category, one_line):
                show_others(message, category, filename, lineno, file, line)
            elif str(message) not in notes:
                notes.append(str(message))
                err_console.print(f"[yellow]warning:[/] {escape(str(message))}", soft_wrap=True, highlight=False)

        warnings.showwarning = show  # restored by catch_warnings
        yield notes


def frame_progress() -> Progress:
    """A rich progress bar for a loop over frames (on stderr)."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("frames"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err_console,
    )


def _metavar(kind: str, rule: Rule) -> str:
    if rule.choices:
        return "|".join(rule.choices)
    return {"int": "INT", "int | None": "INT", "float": "NUMBER", "str": "TEXT", "tuple[str, ...]": "NAMES"}[kind]


def option(default: Any, *names: str, help: str, kind: str, rule: Rule = ANY, **kwargs: Any) -> Any:
    """A command-line option whose text the settings' one checker reads (:func:`markerless.schema.parse_value`).

    A bad value ends the command as for any bad option, with the checker's words
    ("Invalid value for '--coarse': must be at least 1, got 0"); the rule is
    named in the help, and the help is shown as written (Rich markup escaped,
    so that ``markerless[rerun]`` keeps its brackets).
    """
    def parse(text: str) -> Any:
        try:
            return parse_value(kind, rule, str(text))
        except InputError as exc:
            raise typer.BadParameter(exc.message) from None

    bounds = "" if rule.choices else rule.describe()
    text = None if default is None else (",".join(default) if isinstance(default, tuple) else str(default))
    return typer.Option(text, *names, help=escape(f"{help.rstrip('.')}; {bounds}." if bounds else help),
                        metavar=_metavar(kind, rule), parser=parse, **kwargs)


def with_settings(command: Callable[..., None]) -> Callable[..., None]:
    """``command`` with one option per :class:`~markerless.config.TrackConfig` setting that names one.

    The options are generated from the settings' declarations (option name,
    default, help, allowed values) and come after ``--out``; their values reach
    ``command`` as one dict, its parameter ``settings``. A setting whose option
    ``command`` declares itself (``--delta``, a path) is left to it.
    """
    signature = inspect.signature(command)
    own = {name for p in signature.parameters.values() for name in getattr(p.default, "param_decls", ()) or ()}
    generated = []
    for s in settings_of(TrackConfig).values():
        names = s.cli.split("/")
        if not s.cli or names[0] in own:
            continue
        if s.kind == "bool":
            default = typer.Option(s.default, s.cli, help=escape(s.help))
        else:
            default = option(s.default, names[0], help=s.help, kind=s.kind, rule=s.rule)
        generated.append(inspect.Parameter(s.name, inspect.Parameter.KEYWORD_ONLY, default=default,
                                           annotation=bool if s.kind == "bool" else Optional[str]))
    names = {p.name for p in generated}
    assert not names & set(signature.parameters), names & set(signature.parameters)  # a setting named like an option

    @functools.wraps(command)
    def wrapper(**kwargs: Any) -> None:
        command(**{k: v for k, v in kwargs.items() if k not in names}, settings={k: kwargs[k] for k in names})

    own_params = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in signature.parameters.values()
                  if p.name != "settings"]
    at = [p.name for p in own_params].index("out") + 1
    wrapper.__signature__ = signature.replace(parameters=own_params[:at] + generated + own_params[at:])
    wrapper.__annotations__ = {**{k: v for k, v in command.__annotations__.items() if k != "settings"},
                               **{p.name: p.annotation for p in generated}}
    return wrapper


def _check_output(out: Path, overwrite: bool) -> None:
    """Refuse to mix new frames into an existing sequence folder unless told to."""
    if not overwrite and any((out / d).exists() for d in ("images", "masks", "background")):
        raise InputError("already holds a sequence; pass --overwrite to replace it", path=out, field="--out")


# --------------------------------------------------------------------------- commands


@app.callback()
def main() -> None:
    """Model-based markerless 3D human motion capture by particle filtering."""


def _load_motion(motion: Path | None, fps: float, frames: int | None, centre: bool) -> tuple[np.ndarray, float, str]:
    """The motion's joints (F, 15, 3) mm, their frame rate and a sequence name.

    Without a file: the built-in walk (already around the rig's centre). A BVH
    motion is cut to ``frames`` and, if ``centre``, shifted to the rig's centre.
    """
    from markerless.mocap import load_motion_joints, motion_joints
    from markerless.synth.sequence import centre_motion

    if motion is None:
        from markerless.synth.gait import gait_motion

        return motion_joints(gait_motion(n_frames=frames or 240, fps=fps)), fps, "gait"
    if not motion.is_file():
        raise InputError("motion file not found", path=motion, field="--motion")
    joints, fps = load_motion_joints(motion, fps)
    joints = joints if frames is None else joints[:frames]
    if centre:
        joints, offset = centre_motion(joints)
        err_console.print(f"moved the motion by ({offset[0]:.0f}, {offset[1]:.0f}) mm to the rig's centre",
                          highlight=False)
    return joints, fps, motion.stem


def _warn_if_out_of_view(joints: np.ndarray, limit_mm: float = 1500.0) -> None:
    """Warn when the pelvis leaves the volume that every default camera sees fully."""
    from markerless.joints import JOINT_INDEX

    reach = float(np.linalg.norm(joints[:, JOINT_INDEX["pelvis"], :2], axis=-1).max())
    if reach > limit_mm:
        err_console.print(f"[yellow]warning:[/] the pelvis goes {reach:.0f} mm from the rig's centre; "
                          f"beyond {limit_mm:.0f} mm parts of the person may leave some views", highlight=False)


@app.command()
def synth(
    out: Path = typer.Option(..., "--out", help="Sequence folder to write.", file_okay=False),
    motion: Path | None = typer.Option(
        None, "--motion", help="BVH file of the motion (CMU naming); default: the built-in walking motion.",
        dir_okay=False),
    cameras: int = option(4, "--cameras", kind="int", rule=COUNT, help="Number of cameras on the default circle rig."),
    frames: int | None = option(None, "--frames", kind="int | None", rule=COUNT, help="Render only the first N frames."),
    seed: int = option(0, "--seed", kind="int", rule=NON_NEGATIVE, help="Random seed (shape, clothes, scene, noise)."),
    masks: str = option("noisy", "--masks", kind="str", rule=choices(MASK_MODES), help="Foreground masks to write."),
    plates: bool = typer.Option(True, "--plates/--no-plates",
                                help="Write empty-scene plates (--no-plates: a recording without an empty shot)."),
    fps: float = option(60.0, "--fps", kind="float", rule=POSITIVE,
                        help="Frame rate of the sequence (BVH motion is resampled)."),
    centre: bool = typer.Option(True, "--center/--no-center",
                                help="Shift a BVH motion horizontally so its path is centred in the rig."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the frames of an existing sequence."),
) -> None:
    """Render a synthetic multi-view sequence of a person performing a motion."""
    from markerless.cameras import default_rig
    from markerless.synth.sequence import SynthSettings, synthesize

    with user_errors():
        _check_output(out, overwrite)
        joints, fps, name = _load_motion(motion, fps, frames, centre)
        _warn_if_out_of_view(joints)
        rig = default_rig(cameras)
        settings = SynthSettings(masks=masks, seed=seed, plates=plates)
        with frame_progress() as progress:
            task = progress.add_task(f"synth {name}", total=len(joints))
            synthesize(joints, fps, out, rig, settings, name=name, rng=np.random.default_rng(seed),
                       progress=lambda done, total: progress.update(task, completed=done),
                       overwrite=overwrite)
    console.print(f"wrote [bold]{escape(str(out))}[/]: {len(joints)} frames × {len(rig)} cameras "
                  f"({', '.join(rig.names)}), {fps:g} fps, masks {masks}", highlight=False)


def _comma_list(text: str | None) -> tuple[str, ...]:
    return () if not text else tuple(v.strip() for v in text.split(",") if v.strip())


COMPILED_S = 3.0
"""Kernels loaded in more than this many seconds were compiled: the command says so."""


def _run_track(seq: Path, out: Path, config: TrackConfig, label: str, resume: bool = False,
               collectors=(), overwrite: bool = False) -> tuple[int, int | None]:
    """Track with a progress bar showing frames, fps and the current log-likelihood.

    The bar appears once the run is set up (the sequence opened and checked), so
    bad input ends the command before any bar is drawn. The kernels are compiled or
    loaded before it (:func:`markerless.likelihood.compile_kernels`), so that the
    first run after an install says how long it compiled and its first frame's
    time is tracking alone. Returns (frames tracked, frames the run was asked for;
    None if it never started).
    """
    from markerless.likelihood import compile_kernels
    from markerless.track import track_sequence

    with err_console.status("loading the numba kernels (compiled once after an install)"):
        seconds = compile_kernels()
    if seconds > COMPILED_S:
        err_console.print(f"compiled the numba kernels in {seconds:.0f} s (once after an install; later runs load "
                          "them from numba's cache)", highlight=False)
    progress = Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("frames"),
        TextColumn("{task.fields[fps]:>6.1f} fps  log L {task.fields[ll]:>8.3f}"), TimeElapsedColumn(),
        TimeRemainingColumn(), console=err_console,
    )
    task, asked = None, None

    def started(first: int, stop: int) -> None:
        nonlocal task, asked
        asked = stop - config.start
        progress.start()
        task = progress.add_task(label, total=max(asked, 0), completed=first - config.start, fps=0.0, ll=0.0)

    def report(f: int, n_frames: int, fps: float, ll: float) -> None:
        progress.update(task, advance=1, fps=fps, ll=ll)

    try:
        result = track_sequence(seq, out, config, progress=report, resume=resume, collectors=collectors,
                                started=started, overwrite=overwrite,
                                say=lambda text: err_console.print(text, markup=False))
    finally:
        if task is not None:
            progress.stop()
    return len(result.frames), asked


def _track_config(seq: Path | None, settings: dict[str, Any], assignments: list[str], config: Path | None,
                  delta: Path | None) -> tuple[Path, TrackConfig]:
    """The sequence and configuration of ``markerless track``: from ``--config``'s run.toml, or from the options."""
    if config is not None:
        cfg, named = TrackConfig.from_toml(config)
        if seq is None and named is None:
            raise InputError("names no sequence folder: give SEQ", path=config, field="run.sequence")
        return (named if seq is None else seq), cfg
    if seq is None:
        raise InputError("name the sequence folder SEQ, or repeat a run with --config OUT/run.toml", field="SEQ")
    own = settings_of(TrackConfig)
    extra = parse_assignments(assignments, sweep=False, option="--set")
    for key in extra:
        if own[key].cli:
            raise InputError(f"{key} has an option of its own: use {own[key].cli}", field=f"--set {key}")
    if delta is not None:
        extra["delta_file"] = str(delta.resolve())
    return seq, TrackConfig(**settings, **extra)


@app.command()
@with_settings
def track(
    seq: Path | None = typer.Argument(
        None, help="Sequence folder (docs/conventions.md); with --config, default: the one its run.toml names.",
        file_okay=False),
    out: Path = typer.Option(..., "--out", help="Output folder.", file_okay=False),
    settings: dict[str, Any] | None = None,
    set_: list[str] = typer.Option(
        [], "--set", metavar="KEY=VALUE",
        help="A setting without an option of its own, e.g. --set edge_ksize=5; one of "
             + ", ".join(name for name, s in settings_of(TrackConfig).items() if not s.cli) + "."),
    config: Path | None = typer.Option(None, "--config", dir_okay=False,
                                       help="Repeat a run: the run.toml of an earlier output (other options are "
                                            "ignored; SEQ defaults to the sequence it names)."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run in OUT from its last checkpoint."),
    overwrite: bool = typer.Option(False, "--overwrite",
                                   help="Replace a run already in OUT: its files (joints3d.csv ... metrics.json, "
                                        "report.html, overlay/) are removed first, others kept. Without it, a "
                                        "folder that holds a run is refused."),
    delta: Path | None = typer.Option(None, "--delta", dir_okay=False,
                                      help="δ learned from your own motion (`markerless learn-delta`); default: shipped."),
    rerun: Path | None = typer.Option(None, "--rerun", dir_okay=False,
                                      help=escape("Also log the run to this Rerun recording (.rrd; needs "
                                                  "markerless[rerun]).")),
) -> None:
    """Track a person through a sequence; writes joints3d.csv, angles.csv, track.npz, motion.bvh, run.toml."""
    with user_errors(), sequence_warnings() as notes:
        seq, cfg = _track_config(seq, settings or {}, set_, config, delta)
        with ExitStack() as stack:
            collectors = []
            if rerun is not None:
                from markerless.io.sequence import open_sequence
                from markerless.rerun_log import RerunCollector

                collectors.append(stack.enter_context(RerunCollector(rerun, images=open_sequence(seq))))
            tracked, asked = _run_track(seq, out, cfg, f"track {cfg.filter}", resume=resume, collectors=collectors,
                                        overwrite=overwrite)
    frames = f"{tracked} of {asked} frames" if asked is not None else f"{tracked} frames"
    early = " (a frame could not be read: see the warning above)" if notes and tracked != asked else ""
    console.print(f"tracked {frames}{early}; wrote [bold]{escape(str(out))}[/]: joints3d.csv, angles.csv, "
                  "track.npz, motion.bvh, run.toml", highlight=False)


@app.command("init")
def init_command(
    seq: Path = typer.Argument(..., help="Sequence folder (docs/conventions.md).", file_okay=False),
    frame: int = option(0, "--frame", kind="int", rule=NON_NEGATIVE, help="The frame whose pose is found."),
    out: Path | None = typer.Option(None, "--out", dir_okay=False,
                                    help="CSV to write (default: SEQ/init_joints.csv, if the sequence has none)."),
    views: str | None = option(None, "--views", kind="tuple[str, ...]", rule=CAMERA_NAMES,
                               help="Cameras to use, e.g. C1,C2 (default: all; at least 2)."),
    seed: int = option(0, "--seed", kind="int", rule=NON_NEGATIVE, help="Random seed of the search."),
    body: str = option("default", "--body", kind="str", help="The body model preset."),
    prior: list[Path] = typer.Option([], "--prior", dir_okay=False,
                                     help="A BVH clip whose poses join the search's prior (repeatable)."),
    facing: str = option("", "--facing", kind="str", help=settings_of(TrackConfig)["facing"].help),
    force: bool = typer.Option(False, "--force", help="Replace an existing output CSV."),
) -> None:
    """Find the person's pose at a frame from the images alone; writes init_joints.csv and an overlay to check it."""
    from markerless.first_pose import init_overlay, write_init
    from markerless.io.sequence import open_sequence
    from markerless.mocap import load_motion_joints
    from markerless.track import found_first_pose

    with user_errors(), sequence_warnings():
        sequence = open_sequence(seq)
        target = seq / "init_joints.csv" if out is None else out
        if target.exists() and not force:
            raise InputError("exists; pass --force to replace it, or --out for another file", path=target,
                             field="--out")
        if frame >= sequence.n_frames:
            raise InputError(f"the sequence has {sequence.n_frames} frames (0-{sequence.n_frames - 1})",
                             path=seq, field="--frame")
        names = views or sequence.camera_names
        unknown = [v for v in names if v not in sequence.camera_names]
        if unknown:
            raise InputError(f"unknown cameras {unknown}; the sequence has {list(sequence.camera_names)}",
                             path=seq / "calibration.toml", field="--views")
        motions = tuple(load_motion_joints(p, fps=sequence.fps)[0] for p in prior)
        config = TrackConfig(body=body, seed=seed, facing=facing, start=frame)
        pose, model, state = found_first_pose(sequence, tuple(names), config, motions)
        write_init(target, pose)
        overlay = target.with_name(target.stem + "_overlay.png")
        init_overlay(sequence, tuple(names), model, state, frame, overlay, f"agreement {pose.confidence:.2f}")
    doubt = (" [yellow]The heading may be wrong (a person who stands still looks alike from the front and the "
             "back, or the pose facing the other way scores almost as well): check the overlay; if it faces the "
             "wrong way, say which way with --facing.[/]" if pose.ambiguous else "")
    console.print(f"frame {frame}: silhouette agreement {pose.confidence:.2f} ({pose.proportions} proportions); "
                  f"wrote [bold]{escape(str(target))}[/] and [bold]{escape(str(overlay))}[/].{doubt}", highlight=False)


def _print_metrics(metrics) -> None:
    from rich.table import Table

    table = Table(title="metrics", show_header=True)
    table.add_column("metric")
    table.add_column("value", justify="right")
    mm = "n/a (no ground truth)" if metrics.mpjpe_mm is None else f"{metrics.mpjpe_mm:.1f} mm"
    for name, value in (("frames", str(metrics.frames)), ("mean 3D error", mm),
                        ("silhouette precision", f"{metrics.precision:.3f}"), ("silhouette recall", f"{metrics.recall:.3f}"),
                        ("log-likelihood", f"{metrics.log_likelihood:.3f}"),
                        ("likelihood evaluations / frame", f"{metrics.evaluations_per_frame:.0f}"),
                        ("filter time / frame", f"{metrics.seconds_per_frame * 1e3:.0f} ms")):
        table.add_row(name, value)
    console.print(table)
    if metrics.per_joint_mm:
        worst = sorted(metrics.per_joint_mm.items(), key=lambda kv: -kv[1])[:3]
        console.print("worst joints: " + ", ".join(f"{k} {v:.0f} mm" for k, v in worst), highlight=False)


@app.command()
def evaluate(
    out: Path = typer.Argument(..., help="Output folder of `markerless track`.", file_okay=False),
    seq: Path = typer.Argument(..., help="The sequence folder that was tracked.", file_okay=False),
) -> None:
    """Score a run against the sequence (3D error, silhouette precision/recall); writes OUT/metrics.json."""
    from markerless.evaluate import evaluate_run

    with user_errors():
        metrics = evaluate_run(out, seq)
    _print_metrics(metrics)
    console.print(f"wrote [bold]{escape(str(out / 'metrics.json'))}[/]", highlight=False)


@app.command()
def export(
    out: Path = typer.Argument(..., help="Output folder of `markerless track`.", file_okay=False),
    bvh: Path | None = typer.Option(None, "--bvh", dir_okay=False, help="BVH file to write (Blender, MotionBuilder)."),
    trc: Path | None = typer.Option(None, "--trc", dir_okay=False, help="TRC marker file to write (OpenSim)."),
    c3d: Path | None = typer.Option(None, "--c3d", dir_okay=False, help="C3D file to write (biomechanics tools)."),
    units: str = option("cm", "--units", kind="str", rule=choices(UNIT_MM), help="BVH length unit."),
    y_up: bool = typer.Option(False, "--y-up", help="BVH with +y up (Blender's importer default)."),
    fps: float | None = option(None, "--fps", kind="float", rule=POSITIVE,
                               help="Frame rate (default: the tracked sequence's)."),
) -> None:
    """Export a run's motion as BVH (skeleton + rotations), TRC and C3D (the 15 joints)."""
    from markerless.export import export_run

    with user_errors():
        if bvh is None and trc is None and c3d is None:
            raise InputError("name at least one file: --bvh, --trc or --c3d", field="--bvh")
        result = export_run(out, bvh=bvh, trc=trc, c3d=c3d, units=units, y_up=y_up, fps=fps)
    for fmt, path in result.written.items():
        console.print(f"wrote {fmt.upper()} [bold]{escape(str(path))}[/]: {result.n_frames} frames at {result.fps:g} fps",
                      highlight=False)


@app.command()
def smooth(
    out: Path = typer.Argument(..., help="Output folder of `markerless track` (left as it is).", file_okay=False),
    dest: Path = typer.Option(..., "--out", help="Folder for the smoothed run (same files as OUT).", file_okay=False),
    cutoff: float = typer.Option(4.0, "--cutoff", help="Low-pass cut-off, Hz (4: chosen on the tuning set)."),
    order: int = typer.Option(2, "--order", help="Butterworth order of each of the two passes."),
    fps: float | None = typer.Option(None, "--fps", help="Frame rate (default: the tracked sequence's)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace a run already in --out."),
) -> None:
    """Low-pass a run over time (zero-phase Butterworth on the states) into a new run folder."""
    from markerless.smooth import smooth_run

    with user_errors():
        result = smooth_run(out, dest, cutoff_hz=cutoff, order=order, fps=fps, overwrite=overwrite)
    console.print(f"wrote [bold]{escape(str(result.out))}[/]: {result.n_frames} frames low-passed at "
                  f"{result.cutoff_hz:g} Hz ({result.fps:g} fps, from the {result.fps_source})", highlight=False)


@app.command()
def refine(
    out: Path = typer.Argument(..., help="Output folder of `markerless track` (left as it is).", file_okay=False),
    dest: Path = typer.Option(..., "--out", help="Folder for the refined run (same files as OUT).", file_okay=False),
    sequence: Path | None = typer.Option(None, "--sequence", help="The run's sequence folder, if it has moved.",
                                         file_okay=False),
    passes: int = typer.Option(2, "--passes", help="Passes: backwards, then forwards, in turn (each costs the "
                                                   "filter's time again and gained about 1 mm on the tuning set)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace a run already in --out."),
) -> None:
    """Take a run's filter backwards (then forwards, in turn) over its frames, each frame the likelier estimate,
    into a new run folder (offline)."""
    from markerless.refine import refine_run

    with user_errors():
        result = refine_run(out, dest, sequence=sequence, passes=passes, overwrite=overwrite)
    console.print(f"wrote [bold]{escape(str(result.out))}[/]: {result.n_frames} frames, {result.passes} "
                  f"pass{'es' * (result.passes != 1)}, the forward run's estimate kept in {result.n_from_forward}",
                  highlight=False)


def _synth_cached(out: Path, motion: Path | None, frames: int, cameras: int, seed: int) -> Path:
    """Render the demo sequence unless ``out`` already holds the same one."""
    import tomllib

    from markerless.cameras import default_rig
    from markerless.io.toml_text import toml_value
    from markerless.synth.sequence import SynthSettings, synthesize

    recipe = {"motion": str(motion) if motion else "gait", "frames": frames, "cameras": cameras, "seed": seed}
    stamp = out / "demo_recipe.toml"
    if stamp.is_file() and tomllib.loads(stamp.read_text()) == recipe and (out / "sequence.toml").is_file():
        err_console.print(f"using the cached sequence in {out}", highlight=False)
        return out
    joints, fps, name = _load_motion(motion, 60.0, frames, centre=True)
    rig = default_rig(cameras)
    with frame_progress() as progress:
        task = progress.add_task(f"render {name}", total=len(joints))
        synthesize(joints, fps, out, rig, SynthSettings(seed=seed), name=name, rng=np.random.default_rng(seed),
                   progress=lambda done, total: progress.update(task, completed=done), overwrite=True)
    stamp.write_text("".join(f"{k} = {toml_value(v)}\n" for k, v in recipe.items()))
    return out


def demo_folder() -> Path:
    """Where ``markerless demo`` writes without ``--out``: ``demo/`` in the user's cache folder.

    ``platformdirs.user_cache_path("markerless")``: ``$XDG_CACHE_HOME/markerless`` (by
    default ``~/.cache/markerless``) on Linux, ``~/Library/Caches/markerless`` on macOS,
    ``%LOCALAPPDATA%\\markerless\\Cache`` on Windows. Never the current folder, so
    the demo leaves no files in a checkout.
    """
    from platformdirs import user_cache_path

    return user_cache_path("markerless", appauthor=False) / "demo"


@app.command()
def demo(
    out: Path | None = typer.Option(
        None, "--out", file_okay=False, show_default=False,
        help="Folder for the sequence and the results (default: demo/ in the user cache folder: "
             "~/.cache/markerless/demo on Linux, ~/Library/Caches/markerless/demo on macOS, "
             "%LOCALAPPDATA%\\markerless\\Cache\\demo on Windows)."),
    motion: Path | None = typer.Option(None, "--motion", dir_okay=False,
                                       help="A BVH clip (e.g. CMU 131_01.bvh); default: the built-in walk."),
    frames: int = option(150, "--frames", kind="int", rule=Rule(min=2), help="Frames to render and track (60 fps)."),
    cameras: int = option(4, "--cameras", kind="int", rule=COUNT, help="Cameras of the default rig."),
    seed: int = option(0, "--seed", kind="int", rule=NON_NEGATIVE, help="Random seed of the rendering and of the tracker."),
) -> None:
    """The whole job in one command: render a sequence, track it (hierarchical filter), evaluate, export, report."""
    import time

    from markerless.evaluate import evaluate_run
    from markerless.track import TrackConfig

    t0 = time.perf_counter()
    out = demo_folder() if out is None else out
    with user_errors():
        seq = _synth_cached(out / "sequence", motion, frames, cameras, seed)
        results = out / "results"
        config = TrackConfig(seed=seed)
        _run_track(seq, results, config, "track hpf 200+450", overwrite=True)
        metrics = evaluate_run(results, seq)
        extras = _visual_outputs(results, seq)
    _print_metrics(metrics)
    from markerless.io.run import load_run

    # the median: the first frame of a fresh install also compiles the numba kernels
    fps = 1.0 / max(float(np.median(load_run(results).seconds)), 1e-9)
    console.print(
        f"[bold]demo done in {time.perf_counter() - t0:.0f} s[/]: mean 3D error "
        f"{metrics.mpjpe_mm:.1f} mm over {metrics.frames} frames, filter {fps:.1f} frames/s; results in "
        f"{escape(str(results))} (joints3d.csv, angles.csv, motion.bvh, track.npz{extras})", highlight=False)


def _visual_outputs(results: Path, seq: Path) -> str:
    """Overlay videos and the HTML report; returns the names written, for the summary."""
    from markerless.report import write_report
    from markerless.viz import write_overlays

    with err_console.status("writing overlay videos and report.html"):
        write_overlays(results, seq)
        write_report(results, seq)
    return ", overlay/, report.html"


@app.command()
def report(
    out: Path = typer.Argument(..., help="Output folder of `markerless track`.", file_okay=False),
    seq: Path | None = typer.Argument(None, help="The sequence (default: the one named in OUT/run.toml).", file_okay=False),
    videos: bool = typer.Option(False, "--videos", help="Also write the overlay videos OUT/overlay/<cam>.mp4."),
) -> None:
    """Write OUT/report.html: settings, metrics, per-frame plots, overlay animation and a 3D viewer."""
    from markerless.report import write_report
    from markerless.viz import write_overlays

    with user_errors():
        if videos:
            write_overlays(out, seq)
        path = write_report(out, seq)
    console.print(f"wrote [bold]{escape(str(path))}[/]", highlight=False)


def summary_table(results):
    """A :class:`rich.table.Table` of batch results (:class:`markerless.batch.JobResult`), errors shortened."""
    from rich.table import Table

    table = Table(title="batch summary", show_header=True)
    for name, justify in (("sequence", "left"), ("settings", "left"), ("3D error mm", "right"),
                          ("precision", "right"), ("recall", "right"), ("ms / frame", "right"),
                          ("evals / frame", "right"), ("status", "left")):
        table.add_column(name, justify=justify)
    for r in results:
        m = r.metrics or {}

        def fmt(key: str, spec: str, scale: float = 1.0) -> str:
            value = m.get(key)
            return "" if value is None else format(float(value) * scale, spec)

        status = r.status if r.error is None else f"{r.status}: {_shorten(r.error, 70)}"
        style = None if r.ok else "red"
        table.add_row(r.sequence, r.label, fmt("mpjpe_mm", ".1f"), fmt("precision", ".3f"), fmt("recall", ".3f"),
                      fmt("seconds_per_frame", ".0f", 1e3), fmt("evaluations_per_frame", ".0f"), status,
                      style=style)
    return table


def _shorten(text: str, limit: int) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def batch_command(sources, out: Path | None = None, *, settings=(), sweep=(), scheduler: str | None = None,
                  workers: int | None = None, dashboard: bool = False, tls_ca_file: Path | None = None,
                  tls_client_cert: Path | None = None, tls_client_key: Path | None = None,
                  console: Console = console, err_console: Console = err_console):
    """Everything ``markerless batch`` does: plan (:func:`markerless.batch.plan_batch`), run the jobs on Dask
    with progress bars, write ``OUT/summary.csv`` and print it. Returns the :class:`~markerless.batch.JobResult` s.

    ``settings`` and ``sweep`` are ``--set``/``--sweep`` texts; ``scheduler`` .. ``tls_client_key`` override the
    manifest's ``[dask]`` table. Raises :class:`InputError` for bad sources, manifest or options, before any job runs.
    """
    from markerless.batch import DaskSettings, local_workers, open_client, plan_batch, run_batch, write_summary

    dask = DaskSettings(scheduler=scheduler, workers=workers, dashboard=dashboard, tls_ca_file=tls_ca_file,
                        tls_client_cert=tls_client_cert, tls_client_key=tls_client_key)
    plan = plan_batch(sources, out, settings=settings, sweep=sweep, dask=dask)
    jobs = plan.jobs
    where = plan.dask.scheduler or f"a local cluster of {local_workers(len(jobs), plan.dask.workers)} workers"
    err_console.print(f"{len(jobs)} jobs ({plan.n_sequences} sequences) on {where}", highlight=False)
    per_sequence: dict[str, int] = {}
    for job in jobs:
        per_sequence[job.name] = per_sequence.get(job.name, 0) + 1
    with open_client(plan.dask, len(jobs)) as client, Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("jobs"),
            TextColumn("{task.fields[failed]}"), TimeElapsedColumn(), console=err_console) as progress:
        overall = progress.add_task("all", total=len(jobs), failed="")
        tasks = {name: progress.add_task(f"  {name}", total=n, failed="") for name, n in per_sequence.items()}
        failures: dict[str, int] = {}

        def report(result) -> None:
            if not result.ok:
                failures[result.sequence] = failures.get(result.sequence, 0) + 1
                failures["all"] = failures.get("all", 0) + 1
            for task, key in ((tasks[result.sequence], result.sequence), (overall, "all")):
                n_failed = failures.get(key, 0)
                progress.update(task, advance=1, failed=f"[red]{n_failed} failed[/]" if n_failed else "")

        results = run_batch(jobs, client, on_result=report)
    plan.out.mkdir(parents=True, exist_ok=True)
    write_summary(plan.out / "summary.csv", results)
    console.print(summary_table(results))
    counts = {s: sum(r.status == s for r in results) for s in dict.fromkeys(r.status for r in results)}
    console.print(f"wrote {plan.out / 'summary.csv'}: " + ", ".join(f"{n} {s}" for s, n in counts.items()),
                  highlight=False, soft_wrap=True)
    return results


@app.command()
def batch(
    sources: list[str] = typer.Argument(..., help="Sequence folders, folders of them, globs, or one manifest .toml."),
    out: Path | None = typer.Option(None, "--out", help="Output root (default: the manifest's).", file_okay=False),
    set_: list[str] = typer.Option([], "--set", help="A setting for every job, e.g. --set coarse=300."),
    sweep: list[str] = typer.Option([], "--sweep", help="A sweep, e.g. --sweep seed=0,1,2 (Cartesian product)."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="An existing Dask scheduler, tcp:// or tls://."),
    workers: int | None = option(None, "--workers", kind="int | None", rule=COUNT,
                                 help="Local workers (default: one per core)."),
    dashboard: bool = typer.Option(False, "--dashboard", help="Serve the Dask dashboard on 127.0.0.1."),
    tls_ca_file: Path | None = typer.Option(None, "--tls-ca-file", dir_okay=False, help="TLS: CA certificate."),
    tls_cert: Path | None = typer.Option(None, "--tls-cert", dir_okay=False, help="TLS: client certificate."),
    tls_key: Path | None = typer.Option(None, "--tls-key", dir_okay=False, help="TLS: client key."),
) -> None:
    """Track many sequences (and settings sweeps) on Dask; finished runs are skipped, so a re-run resumes."""
    with user_errors():
        results = batch_command(sources, out, scheduler=scheduler, workers=workers, settings=set_, sweep=sweep,
                                dashboard=dashboard, tls_ca_file=tls_ca_file, tls_client_cert=tls_cert,
                                tls_client_key=tls_key)
    if not all(r.ok for r in results):
        raise typer.Exit(code=1)


@app.command("import-humaneva")
def import_humaneva_command(
    src: Path = typer.Argument(..., help="A HumanEva-style or PARSEC bodytrack folder (.cal files, videos or "
                                         "image folders, masks).", file_okay=False),
    out: Path = typer.Option(..., "--out", help="The sequence folder to write.", file_okay=False),
    trial: str | None = typer.Option(None, "--trial", help="Trial name, e.g. Walking_1 (default: the only one)."),
    cameras: str | None = typer.Option(None, "--cameras", help="Cameras to import, e.g. C1,C2 (default: all)."),
    fps: float = option(60.0, "--fps", kind="float", rule=POSITIVE, help="Frame rate of the recording."),
    frames: int | None = option(None, "--frames", kind="int | None", rule=COUNT, help="Import only the first N frames."),
    mode: str = option("copy", "--mode", kind="str", rule=choices(IMPORT_MODES),
                       help="copy or link videos, or extract frames."),
    name: str | None = typer.Option(None, "--name", help="Sequence name (default: the trial's)."),
    init_joints: Path | None = typer.Option(None, "--init-joints", dir_okay=False, help="init_joints.csv to include."),
    groundtruth: Path | None = typer.Option(None, "--groundtruth", dir_okay=False,
                                            help="groundtruth.csv to include, or HumanEva poses (.mat) to convert."),
    groundtruth_start: int | None = typer.Option(None, "--groundtruth-start",
                                                 help="Sequence frame of the .mat ground truth's first row."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing sequence folder."),
) -> None:
    """Convert HumanEva / PARSEC-style data (Spica .cal calibrations) into a sequence folder."""
    from markerless.io.humaneva import import_humaneva

    with user_errors():
        import_humaneva(src, out, trial=trial, cameras=_comma_list(cameras) or None, fps=fps, frames=frames,
                        mode=mode, name=name, init_joints=init_joints, groundtruth=groundtruth,
                        groundtruth_start=groundtruth_start, overwrite=overwrite)
    console.print(f"wrote [bold]{escape(str(out))}[/]", highlight=False)


@app.command("learn-delta")
def learn_delta_command(
    motions: list[Path] = typer.Argument(..., help="BVH clips of the kind of motion you will track.", dir_okay=False),
    out: Path = typer.Option(..., "--out", help="δ file to write (TOML), for `markerless track --delta`.", dir_okay=False),
    fps: float = option(60.0, "--fps", kind="float", rule=POSITIVE,
                        help="The frame rate you will track at (the clips are resampled)."),
) -> None:
    """Learn the quantisation steps δ (paper §2.1.1) from motion: the spread of frame-to-frame changes."""
    from markerless.body import load_preset
    from markerless.dynamics import format_delta, learn_delta_from_motions
    from markerless.mocap import load_motion_joints

    with user_errors():
        model = load_preset("default")
        clips = []
        for path in motions:
            if not path.is_file():
                raise InputError("motion file not found", path=path)
            clips.append(load_motion_joints(path, fps)[0])
        with err_console.status(f"fitting the body model to {sum(len(c) for c in clips)} frames"):
            delta = learn_delta_from_motions(model, clips)
        header = (f"δ of the {model.name!r} body model: the standard deviation of the frame-to-frame change of\n"
                  f"each degree of freedom at {fps:g} fps over {', '.join(p.name for p in motions)}.\n"
                  "Written by: markerless learn-delta " + " ".join(str(p) for p in motions))
        out.write_text(format_delta(model, delta, header))
    console.print(f"wrote [bold]{escape(str(out))}[/]; use it with `markerless track SEQ --out OUT --delta {escape(str(out))}`",
                  highlight=False)


if __name__ == "__main__":  # pragma: no cover
    app()
