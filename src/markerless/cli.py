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

import warnings
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from enum import Enum
from pathlib import Path
from typing import NoReturn

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from markerless.errors import InputError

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
    """Print each :class:`~markerless.io.sequence.SequenceWarning` (and
    :class:`~markerless.likelihood.DeviceWarning`) as one ``warning:`` line on stderr.

    A sequence that can be used but not all of it (a damaged frame ends the
    run early, a folder not in ``calibration.toml`` is ignored), or a device
    that is not there, warns instead of failing; inside this block each such
    warning is printed once, as ``warning: <message>``, instead of Python's
    two-line warning with the source file and line. Yields the list of
    messages printed so far. Other warnings are shown as usual.
    """
    from markerless.io.sequence import SequenceWarning
    from markerless.likelihood import DeviceWarning

    one_line = (SequenceWarning, DeviceWarning)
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


def _check_output(out: Path, overwrite: bool) -> None:
    """Refuse to mix new frames into an existing sequence folder unless told to."""
    if not overwrite and any((out / d).exists() for d in ("images", "masks", "background")):
        raise InputError("already holds a sequence; pass --overwrite to replace it", path=out, field="--out")


def _positive(value: float, option: str) -> float:
    if not value > 0:
        raise InputError(f"must be positive, got {value!r}", field=option)
    return value


# --------------------------------------------------------------------------- commands


@app.callback()
def main() -> None:
    """Model-based markerless 3D human motion capture by particle filtering."""


class MaskMode(str, Enum):
    exact = "exact"
    noisy = "noisy"
    none = "none"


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
    cameras: int = typer.Option(4, "--cameras", min=1, help="Number of cameras on the default circle rig."),
    frames: int | None = typer.Option(None, "--frames", min=1, help="Render only the first N frames."),
    seed: int = typer.Option(0, "--seed", min=0, help="Random seed (shape, clothes, scene, noise)."),
    masks: MaskMode = typer.Option(MaskMode.noisy, "--masks", help="Foreground masks to write."),
    fps: float = typer.Option(60.0, "--fps", help="Frame rate of the sequence (BVH motion is resampled)."),
    centre: bool = typer.Option(True, "--center/--no-center",
                                help="Shift a BVH motion horizontally so its path is centred in the rig."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the frames of an existing sequence."),
) -> None:
    """Render a synthetic multi-view sequence of a person performing a motion."""
    from markerless.cameras import default_rig
    from markerless.synth.sequence import SynthSettings, synthesize

    with user_errors():
        _positive(fps, "--fps")
        _check_output(out, overwrite)
        joints, fps, name = _load_motion(motion, fps, frames, centre)
        _warn_if_out_of_view(joints)
        rig = default_rig(cameras)
        settings = SynthSettings(masks=masks.value, seed=seed)
        with frame_progress() as progress:
            task = progress.add_task(f"synth {name}", total=len(joints))
            synthesize(joints, fps, out, rig, settings, name=name, rng=np.random.default_rng(seed),
                       progress=lambda done, total: progress.update(task, completed=done),
                       overwrite=overwrite)
    console.print(f"wrote [bold]{escape(str(out))}[/]: {len(joints)} frames × {len(rig)} cameras "
                  f"({', '.join(rig.names)}), {fps:g} fps, masks {masks.value}", highlight=False)


class FilterName(str, Enum):
    hpf = "hpf"
    condensation = "condensation"
    apf = "apf"


class LikelihoodName(str, Enum):
    edge_region = "edge-region"
    silhouette = "silhouette"


class Device(str, Enum):
    cpu = "cpu"
    cuda = "cuda"


class Aggregation(str, Enum):
    paper = "paper"
    tree = "tree"
    greedy = "greedy"


def _comma_list(text: str | None) -> tuple[str, ...]:
    return () if not text else tuple(v.strip() for v in text.split(",") if v.strip())


def _run_track(seq: Path, out: Path, config, label: str, resume: bool = False,
               collectors=()) -> tuple[int, int | None]:
    """Track with a progress bar showing frames, fps and the current log-likelihood.

    Returns (frames tracked, frames the run was asked for; None if no frame was reached).
    """
    from markerless.track import track_sequence

    asked: list[int] = []

    with Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("frames"),
        TextColumn("{task.fields[fps]:>6.1f} fps  log L {task.fields[ll]:>8.3f}"), TimeElapsedColumn(),
        TimeRemainingColumn(), console=err_console,
    ) as progress:
        task = progress.add_task(label, total=None, fps=0.0, ll=0.0)

        def report(f: int, n_frames: int, fps: float, ll: float) -> None:
            asked[:] = [n_frames - config.start]
            progress.update(task, total=n_frames - config.start, advance=1, fps=fps, ll=ll)

        result = track_sequence(seq, out, config, progress=report, resume=resume, collectors=collectors)
    return len(result.frames), asked[0] if asked else None


@app.command()
def track(
    seq: Path = typer.Argument(..., help="Sequence folder (DESIGN.md §4).", file_okay=False),
    out: Path = typer.Option(..., "--out", help="Output folder.", file_okay=False),
    filter: FilterName = typer.Option(FilterName.hpf, "--filter", help="Tracking filter."),
    coarse: int = typer.Option(300, "--coarse", min=1, help="Hierarchical filter: coarse particles N."),
    fine: int = typer.Option(500, "--fine", min=1, help="Hierarchical filter: fine particles M."),
    particles: int = typer.Option(1000, "--particles", min=1, help="Condensation: particles; APF: particles per layer."),
    layers: int = typer.Option(5, "--layers", min=1, help="Annealed particle filter: layers L."),
    views: str | None = typer.Option(None, "--views", help="Cameras to use, e.g. C1,C2 (default: all)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Random seed; the same seed reproduces the run bit for bit."),
    likelihood: LikelihoodName = typer.Option(LikelihoodName.silhouette, "--likelihood",
                                              help="edge-region: the paper's eq. (3); silhouette: eq. (3) + mismatch."),
    aggregation: Aggregation = typer.Option(Aggregation.greedy, "--aggregation",
                                            help="Hierarchical filter: paper (eq. 8), tree (parents first) or "
                                                 "greedy (parents first, kept only if the whole body scores higher)."),
    explore: float = typer.Option(0.4, "--explore", min=0.0, max=1.0,
                                  help="Hierarchical filter: fraction of fine particles with one rotation redrawn "
                                       "within its limits (paper: 0)."),
    explore_first: bool = typer.Option(True, "--explore-first/--explore-every-round",
                                       help="Hierarchical filter: only the first fine round explores."),
    explore_limbs: str = typer.Option("", "--explore-limbs",
                                      help="Hierarchical filter: parts whose whole subtree half the exploring "
                                           "particles redraw, checked on the silhouettes, e.g. l_uarm,r_uarm "
                                           "(default: none)."),
    search_limbs: str = typer.Option("l_uarm,r_uarm,l_thigh,r_thigh", "--search-limbs",
                                     help="Hierarchical filter: parts whose subtrees the limb search redraws "
                                          "after the first fine round, with 3 views or more (\"\": none)."),
    limb_search: float = typer.Option(0.4, "--limb-search", min=0.0, max=1.0,
                                      help="Hierarchical filter: fraction of the fine particles spent on the "
                                           "limb search (paper: 0)."),
    search_margin: float = typer.Option(0.5, "--search-margin", min=0.0,
                                        help="Hierarchical filter: log-likelihood a limb-search draw must gain "
                                             "to replace the estimate."),
    feedback: bool = typer.Option(True, "--feedback/--no-feedback",
                                  help="Hierarchical filter: the estimate joins the next frame's coarse set "
                                       "(paper: no)."),
    noise_scale: float = typer.Option(2.0, "--noise-scale", help="B = scale · diag(δ) in eq. (2); 1 is the paper's."),
    fine_scale: float = typer.Option(1.5, "--fine-scale", help="D = scale · diag(δ) in eq. (5) (paper: 1)."),
    fine_rounds: int = typer.Option(3, "--fine-rounds", min=1,
                                    help="Hierarchical filter: split M over this many rounds, each around the last "
                                         "round's estimate with D shrunk by --fine-shrink (paper: 1)."),
    fine_shrink: float = typer.Option(0.6, "--fine-shrink", help="Hierarchical filter: D's factor per fine round."),
    velocity_gain: float = typer.Option(0.0, "--velocity-gain", help="A in eq. (2) (paper: 0.2)."),
    start: int = typer.Option(0, "--start", min=0, help="First frame."),
    stop: int | None = typer.Option(None, "--stop", min=1, help="Stop before this frame."),
    config: Path | None = typer.Option(None, "--config", dir_okay=False,
                                       help="Repeat a run: the run.toml of an earlier output (other options are ignored)."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run in OUT from its last checkpoint."),
    checkpoint_every: int = typer.Option(25, "--checkpoint-every", min=1, help="Frames between checkpoints."),
    delta: Path | None = typer.Option(None, "--delta", dir_okay=False,
                                      help="δ learned from your own motion (`markerless learn-delta`); default: shipped."),
    rerun: Path | None = typer.Option(None, "--rerun", dir_okay=False,
                                      help="Also log the run to this Rerun recording (.rrd; needs markerless[rerun])."),
    device: Device = typer.Option(Device.cpu, "--device",
                                  help="Where the likelihood runs; cuda needs an NVIDIA GPU and markerless[cuda] "
                                       "(without a GPU it warns and runs on the CPU)."),
) -> None:
    """Track a person through a sequence; writes joints3d.csv, angles.csv, track.npz, motion.bvh, run.toml."""
    from markerless.track import TrackConfig

    with user_errors(), sequence_warnings() as notes:
        if config is not None:
            cfg, _ = TrackConfig.from_toml(config)
        else:
            cfg = TrackConfig(filter=filter.value, coarse=coarse, fine=fine, particles=particles, layers=layers,
                              views=_comma_list(views), seed=seed, likelihood=likelihood.value,
                              aggregation=aggregation.value, explore=explore, explore_first=explore_first, feedback=feedback,
                              explore_limbs=_comma_list(explore_limbs), search_limbs=_comma_list(search_limbs),
                              limb_search=limb_search if search_limbs else 0.0, search_margin=search_margin,
                              start=start, stop=stop,
                              checkpoint_every=checkpoint_every, noise_scale=noise_scale, fine_scale=fine_scale,
                              fine_rounds=fine_rounds, fine_shrink=fine_shrink,
                              A=velocity_gain, delta_file="" if delta is None else str(delta.resolve()),
                              device=device.value)
        with ExitStack() as stack:
            collectors = []
            if rerun is not None:
                from markerless.io.sequence import open_sequence
                from markerless.rerun_log import RerunCollector

                collectors.append(stack.enter_context(RerunCollector(rerun, images=open_sequence(seq))))
            tracked, asked = _run_track(seq, out, cfg, f"track {cfg.filter}", resume=resume, collectors=collectors)
    frames = f"{tracked} of {asked} frames" if asked is not None else f"{tracked} frames"
    early = " (a frame could not be read: see the warning above)" if notes and tracked != asked else ""
    console.print(f"tracked {frames}{early}; wrote [bold]{escape(str(out))}[/]: joints3d.csv, angles.csv, "
                  "track.npz, motion.bvh, run.toml", highlight=False)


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


class LengthUnit(str, Enum):
    mm = "mm"
    cm = "cm"
    m = "m"


@app.command()
def export(
    out: Path = typer.Argument(..., help="Output folder of `markerless track`.", file_okay=False),
    bvh: Path | None = typer.Option(None, "--bvh", dir_okay=False, help="BVH file to write (Blender, MotionBuilder)."),
    trc: Path | None = typer.Option(None, "--trc", dir_okay=False, help="TRC marker file to write (OpenSim)."),
    c3d: Path | None = typer.Option(None, "--c3d", dir_okay=False, help="C3D file to write (biomechanics tools)."),
    units: LengthUnit = typer.Option(LengthUnit.cm, "--units", help="BVH length unit."),
    y_up: bool = typer.Option(False, "--y-up", help="BVH with +y up (Blender's importer default)."),
    fps: float | None = typer.Option(None, "--fps", help="Frame rate (default: the tracked sequence's)."),
) -> None:
    """Export a run's motion as BVH (skeleton + rotations), TRC and C3D (the 15 joints)."""
    from markerless.export import export_run

    with user_errors():
        if bvh is None and trc is None and c3d is None:
            raise InputError("name at least one file: --bvh, --trc or --c3d", field="--bvh")
        result = export_run(out, bvh=bvh, trc=trc, c3d=c3d, units=units.value, y_up=y_up, fps=fps)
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


def _synth_cached(out: Path, motion: Path | None, frames: int, cameras: int, seed: int) -> Path:
    """Render the demo sequence unless ``out`` already holds the same one."""
    import tomllib

    from markerless.cameras import default_rig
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
    stamp.write_text("".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in recipe.items()))
    return out


@app.command()
def demo(
    out: Path = typer.Option(Path("markerless-demo"), "--out", help="Folder for the sequence and the results.",
                             file_okay=False),
    motion: Path | None = typer.Option(None, "--motion", dir_okay=False,
                                       help="A BVH clip (e.g. CMU 131_01.bvh); default: the built-in walk."),
    frames: int = typer.Option(150, "--frames", min=2, help="Frames to render and track (60 fps)."),
    cameras: int = typer.Option(4, "--cameras", min=1, help="Cameras of the default rig."),
    seed: int = typer.Option(0, "--seed", min=0, help="Random seed of the rendering and of the tracker."),
) -> None:
    """The whole job in one command: render a sequence, track it (hierarchical filter), evaluate, export, report."""
    import time

    from markerless.evaluate import evaluate_run
    from markerless.track import TrackConfig

    t0 = time.perf_counter()
    with user_errors():
        seq = _synth_cached(out / "sequence", motion, frames, cameras, seed)
        results = out / "results"
        config = TrackConfig(seed=seed)
        _run_track(seq, results, config, "track hpf 300+500")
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


@app.command()
def batch(
    sources: list[str] = typer.Argument(..., help="Sequence folders, folders of them, globs, or one manifest .toml."),
    out: Path | None = typer.Option(None, "--out", help="Output root (default: the manifest's).", file_okay=False),
    set_: list[str] = typer.Option([], "--set", help="A setting for every job, e.g. --set coarse=300."),
    sweep: list[str] = typer.Option([], "--sweep", help="A sweep, e.g. --sweep seed=0,1,2 (Cartesian product)."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="An existing Dask scheduler, tcp:// or tls://."),
    workers: int | None = typer.Option(None, "--workers", min=1, help="Local workers (default: one per core)."),
    dashboard: bool = typer.Option(False, "--dashboard", help="Serve the Dask dashboard on 127.0.0.1."),
    tls_ca_file: Path | None = typer.Option(None, "--tls-ca-file", dir_okay=False, help="TLS: CA certificate."),
    tls_cert: Path | None = typer.Option(None, "--tls-cert", dir_okay=False, help="TLS: client certificate."),
    tls_key: Path | None = typer.Option(None, "--tls-key", dir_okay=False, help="TLS: client key."),
) -> None:
    """Track many sequences (and settings sweeps) on Dask; finished runs are skipped, so a re-run resumes."""
    from markerless.batch import batch_command

    with user_errors():
        results = batch_command(sources, out, scheduler=scheduler, workers=workers, settings=set_, sweep=sweep,
                                dashboard=dashboard, tls_ca_file=tls_ca_file, tls_client_cert=tls_cert,
                                tls_client_key=tls_key, console=console, err_console=err_console)
    if not all(r.ok for r in results):
        raise typer.Exit(code=1)


class ImportMode(str, Enum):
    copy = "copy"
    link = "link"
    extract = "extract"


@app.command("import-humaneva")
def import_humaneva_command(
    src: Path = typer.Argument(..., help="A HumanEva-style or PARSEC bodytrack folder (.cal files, videos or "
                                         "image folders, masks).", file_okay=False),
    out: Path = typer.Option(..., "--out", help="The sequence folder to write.", file_okay=False),
    trial: str | None = typer.Option(None, "--trial", help="Trial name, e.g. Walking_1 (default: the only one)."),
    cameras: str | None = typer.Option(None, "--cameras", help="Cameras to import, e.g. C1,C2 (default: all)."),
    fps: float = typer.Option(60.0, "--fps", help="Frame rate of the recording."),
    frames: int | None = typer.Option(None, "--frames", min=1, help="Import only the first N frames."),
    mode: ImportMode = typer.Option(ImportMode.copy, "--mode", help="copy or link videos, or extract frames."),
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
                        mode=mode.value, name=name, init_joints=init_joints, groundtruth=groundtruth,
                        groundtruth_start=groundtruth_start, overwrite=overwrite)
    console.print(f"wrote [bold]{escape(str(out))}[/]", highlight=False)


@app.command("learn-delta")
def learn_delta_command(
    motions: list[Path] = typer.Argument(..., help="BVH clips of the kind of motion you will track.", dir_okay=False),
    out: Path = typer.Option(..., "--out", help="δ file to write (TOML), for `markerless track --delta`.", dir_okay=False),
    fps: float = typer.Option(60.0, "--fps", help="The frame rate you will track at (the clips are resampled)."),
) -> None:
    """Learn the quantisation steps δ (paper §2.1.1) from motion: the spread of frame-to-frame changes."""
    from markerless.body import load_preset
    from markerless.dynamics import format_delta, learn_delta_from_motions
    from markerless.mocap import load_motion_joints

    with user_errors():
        _positive(fps, "--fps")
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
