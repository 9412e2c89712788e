"""A tracking run as one self-contained HTML page: ``OUT/report.html``.

The report is a single file that opens in any browser with no network and no
server: the styles and scripts are inline, the run's numbers are an inline
JSON document, and the overlay video is an MP4 ``data:`` URI. A
Content-Security-Policy ``<meta>`` forbids every fetch except ``data:`` images
and media, so the page cannot reach out even by mistake. It shows, top to bottom:

1. **Summary** — the metrics of ``metrics.json`` (3D error, silhouette
   precision and recall, likelihood, evaluations and seconds per frame); when
   there is no ``metrics.json`` yet, what ``track.npz`` and the ground truth
   give, and a hint to run ``markerless evaluate``.
2. **Overlay** — every frame of the overlay mosaic as one H.264 video
   (:func:`markerless.viz.write_overlays`' mosaic, :func:`markerless.viz.write_mosaic`)
   at the sequence's frame rate, with play/pause, a frame slider and the frame
   number; a browser that cannot play H.264 says so and points to the videos.
3. **3D skeleton** — the 15 estimated joints (orange) and the ground truth
   (magenta) drawn on a ``<canvas>`` with a floor grid; drag to rotate, wheel
   to zoom, perspective or orthographic projection, a frame slider, and the
   subject followed or the whole capture volume shown.
4. **Per frame** — line plots of the 3D error, the log-likelihood and the
   filter's time per frame (plain canvas drawing, no plotting library);
   clicking a plot moves the 3D view to that frame.
5. **Confidence** — without ground truth: the per-joint spread of the states the
   filter scored (``track.npz``'s ``joint_spread_mm``, :mod:`markerless.confidence`)
   per frame, its mean and largest over the joints as line plots, and tables of the
   least trusted joints and frames, and the frames where the track was lost and
   whether the search found the person again (:mod:`markerless.recovery`).
6. **Per joint** and **settings** — the per-joint error, the 2D error per
   camera, and every setting of ``run.toml``.

Untrusted text. Sequence and camera names, paths and settings come from the
user's files. Every such string is written into the HTML through
:func:`html.escape`, and the JSON document is made inert inside its
``<script type="application/json">`` element by writing ``<``, ``>``, ``&``,
U+2028 and U+2029 as ``\\uXXXX`` escapes (:func:`script_json`); the page's
script only ever puts data into the page with ``textContent``, never as markup.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from markerless import __version__
from markerless.io.sequence import Sequence
from markerless.joints import JOINT_NAMES
from markerless.io.run import TrackedRun, ground_truth, load_run, run_sequence
from markerless.viz import BONES, PALETTE, write_mosaic

__all__ = ["confidence_tables", "report_data", "render_report", "script_json", "write_report"]


# --------------------------------------------------------------------------- safe embedding


_SCRIPT_TABLE = str.maketrans({"<": "\\u003c", ">": "\\u003e", "&": "\\u0026",
                                "\u2028": "\\u2028", "\u2029": "\\u2029"})


def script_json(value: Any) -> str:
    """JSON text that is safe inside a ``<script>`` element.

    ``<``, ``>`` and ``&`` (and the JavaScript line separators U+2028, U+2029)
    are written as ``\\uXXXX`` escapes, which JSON reads back as the same
    characters, so no string can close the element or open a comment.
    Non-finite floats are an error (JSON has no NaN); pass None instead.
    """
    text = json.dumps(value, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
    return text.translate(_SCRIPT_TABLE)


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _finite_list(values: np.ndarray, digits: int) -> list:
    """Array -> nested list of rounded floats, None where not finite (JSON has no NaN)."""
    a = np.round(np.asarray(values, float), digits)
    obj = a.astype(object)
    obj[~np.isfinite(a)] = None
    return obj.tolist()


def _number(value: Any) -> float | None:
    """A finite float, or None (null, NaN, text)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


# --------------------------------------------------------------------------- data


def report_data(
    run: TrackedRun,
    seq: Sequence | None,
    *,
    video_width: int = 720,
    max_frames_3d: int = 3000,
) -> dict:
    """Everything the page's script draws, as plain JSON-ready values.

    Returns a dict with ``frames (F,)``, per-frame ``error_mm``,
    ``log_likelihood``, ``seconds``, ``evaluations`` (None where unknown), the
    ``per_joint_mm`` (joint -> mean error, or None), the per-frame
    ``spread_mean_mm`` and ``spread_max_mm`` over the joints and the
    ``spread_per_joint_mm`` (joint -> mean spread; all None for a run without
    ``joint_spread_mm``), the
    3D viewer's ``joints3d`` and ``truth3d`` (F3, J, 3) mm on every
    ⌈F / max_frames_3d⌉-th frame (``frames3d``), ``bones``, ``joint_names``,
    ``fps``, ``colours`` and ``overlay``: None without the sequence, else
    ``{"frames": [f, ...], "fps": rate, "src": data URI}``, the H.264 mosaic
    ``video_width`` pixels wide whose i-th video frame is frame ``frames[i]``.
    """
    F = run.n_frames
    truth = None if seq is None else ground_truth(seq, run.frames)
    error = None
    per_frame = (run.metrics or {}).get("per_frame_mm")
    if isinstance(per_frame, list) and len(per_frame) == F:
        error = np.array([np.nan if _number(v) is None else v for v in per_frame], float)
    elif truth is not None:
        error = np.linalg.norm(run.joints3d - truth, axis=-1).mean(axis=-1)
    per_joint = (run.metrics or {}).get("per_joint_mm")
    if isinstance(per_joint, dict):
        per_joint = {str(k): _number(v) for k, v in per_joint.items()}
    elif truth is not None and np.isfinite(truth).all(axis=(1, 2)).any():
        e = np.linalg.norm(run.joints3d - truth, axis=-1)  # (F, J), NaN rows without truth
        per_joint = dict(zip(JOINT_NAMES, _finite_list(np.nanmean(e[np.isfinite(e).all(1)], axis=0), 2)))
    else:
        per_joint = None
    step = max(1, math.ceil(F / max_frames_3d))
    overlay = None if seq is None else _overlay_video(run, seq, video_width, truth)
    spread = run.joint_spread  # (F, J) mm, or None
    return {
        "spread_mean_mm": None if spread is None else _finite_list(_nan_reduce(np.nanmean, spread), 2),
        "spread_max_mm": None if spread is None else _finite_list(_nan_reduce(np.nanmax, spread), 2),
        "spread_per_joint_mm": None if spread is None else dict(
            zip(JOINT_NAMES, _finite_list(_nan_reduce(np.nanmean, spread.T), 2))),
        "frames": run.frames.tolist(),
        "error_mm": None if error is None else _finite_list(error, 2),
        "per_joint_mm": per_joint,
        "log_likelihood": _finite_list(run.log_likelihood, 3),
        "seconds": _finite_list(run.seconds, 5),
        "evaluations": _finite_list(run.n_evaluations, 0),
        "frames3d": run.frames[::step].tolist(),
        "joints3d": _finite_list(run.joints3d[::step], 1),
        "truth3d": None if truth is None else _finite_list(truth[::step], 1),
        "bones": [list(b) for b in BONES],
        "joint_names": list(JOINT_NAMES),
        "fps": None if seq is None else float(seq.fps),
        "colours": {k: PALETTE.hex(k) for k in ("outline", "estimate", "truth")},
        "overlay": overlay,
    }


def _nan_reduce(reduce, a: np.ndarray) -> np.ndarray:
    """``reduce(a, axis=1)`` of an (n, m) array, NaN for a row without a finite value (and no warning)."""
    out = np.full(len(a), np.nan)
    ok = np.isfinite(a).any(axis=1)
    out[ok] = reduce(a[ok], axis=1)
    return out


def confidence_tables(run: TrackedRun, n_frames: int = 10) -> tuple[list[list[str]], list[list[str]]]:
    """The least trusted joints and frames of a run, by its joint spread (empty without one).

    Returns
    -------
    joints:
        Rows ``[joint, mean spread, largest spread, frame of the largest]``, the J joints
        by mean spread, largest first.
    frames:
        Rows ``[frame, mean spread, worst joint, its spread]``, the ``n_frames`` frames
        of largest mean spread.
    """
    spread = run.joint_spread
    if spread is None or not np.isfinite(spread).any():
        return [], []
    filled = np.where(np.isfinite(spread), spread, -np.inf)  # (F, J)
    mean_j = _nan_reduce(np.nanmean, spread.T)  # (J,)
    joints = [[JOINT_NAMES[j], f"{mean_j[j]:.0f} mm", f"{filled[:, j].max():.0f} mm",
               str(int(run.frames[int(np.argmax(filled[:, j]))]))]
              for j in np.argsort(-np.nan_to_num(mean_j, nan=-np.inf), kind="stable")]
    mean_f = _nan_reduce(np.nanmean, spread)  # (F,)
    order = np.argsort(-np.nan_to_num(mean_f, nan=-np.inf), kind="stable")[:n_frames]
    frames = [[str(int(run.frames[i])), f"{mean_f[i]:.0f} mm", JOINT_NAMES[int(np.argmax(filled[i]))],
               f"{filled[i].max():.0f} mm"] for i in order if np.isfinite(mean_f[i])]
    return joints, frames


def lost_rows(run: TrackedRun) -> list[list[str]]:
    """Rows ``[frame, joints off the silhouettes, recovered]`` of the frames the run counted as lost.

    From ``track.npz``'s ``lost``, ``recovered`` and ``off_silhouettes`` (:mod:`markerless.recovery`);
    empty for a run that lost nothing or was tracked before they were recorded.
    """
    lost = run.arrays.get("lost")
    if lost is None or len(lost) != run.n_frames:
        return []
    recovered = run.arrays.get("recovered", np.zeros_like(lost))
    off = run.arrays.get("off_silhouettes", np.full(len(lost), np.nan))
    return [[str(int(run.frames[i])), f"{off[i]:.0%}", "yes" if recovered[i] else "no"]
            for i in np.flatnonzero(lost)]


def _first_pose_row(run: TrackedRun) -> tuple[str, str] | None:
    """The summary row of where the run's first pose came from (None for a run tracked before it was recorded)."""
    source = run.arrays.get("init_source")
    if source is None:
        return None
    source = str(source)
    said = {"file": "init_joints.csv", "keypoints": "2D keypoints, triangulated", "search": "found from the images"}
    text = said.get(source, source)
    if source != "file" and "init_confidence" in run.arrays:
        text += f", silhouette agreement {float(run.arrays['init_confidence']):.2f}"
    if bool(run.arrays.get("init_ambiguous", False)):
        text += "; the heading is ambiguous"
    return ("First pose", text)


def _grid(head: list[str], rows: list[list[str]]) -> str:
    """A table of several columns, every cell escaped."""
    out = ['<table class="grid"><thead><tr>', *(f"<th>{_esc(h)}</th>" for h in head), "</tr></thead><tbody>"]
    out += ["<tr>" + "".join(f"<td>{_esc(c)}</td>" for c in row) + "</tr>" for row in rows]
    out.append("</tbody></table>")
    return "".join(out)


def _overlay_video(run: TrackedRun, seq: Sequence, width: int, truth: np.ndarray | None) -> dict | None:
    """The mosaic of every frame as an H.264 ``data:`` URI with its frame numbers and rate (None: no frame)."""
    with tempfile.TemporaryDirectory(prefix="markerless-report-") as tmp:
        path = Path(tmp) / "mosaic.mp4"
        frames = write_mosaic(path, run, seq, width=width, truth=truth)
        if not frames:
            return None
        src = "data:video/mp4;base64," + base64.b64encode(path.read_bytes()).decode("ascii")
    return {"frames": frames, "fps": float(seq.fps), "src": src}


def _summary_rows(run: TrackedRun, data: dict) -> list[tuple[str, str]]:
    """(label, value) rows of the summary table, from metrics.json or what the run itself gives."""
    m = run.metrics or {}

    def mean(a: np.ndarray) -> float | None:
        return float(np.nanmean(a)) if np.isfinite(a).any() else None

    def fmt(value: Any, spec: str, unit: str = "") -> str:
        v = _number(value)
        return "n/a" if v is None else f"{v:{spec}}{unit}"

    err = m.get("mpjpe_mm")
    if err is None and data["error_mm"] is not None:
        finite = [v for v in data["error_mm"] if v is not None]
        err = float(np.mean(finite)) if finite else None
    spf = m.get("seconds_per_frame", mean(run.seconds))
    return [
        ("Frames", str(m.get("frames", run.n_frames))),
        ("3D error (MPJPE)", fmt(err, ".1f", " mm")),
        ("Silhouette precision", fmt(m.get("precision"), ".3f")),
        ("Silhouette recall", fmt(m.get("recall"), ".3f")),
        ("Mean log-likelihood", fmt(m.get("log_likelihood", mean(run.log_likelihood)), ".2f")),
        ("Likelihood evaluations / frame", fmt(m.get("evaluations_per_frame", mean(run.n_evaluations)), ".0f")),
        ("Filter time / frame", fmt(spf, ".4f", " s")),
        ("Frames / second", fmt(None if not _number(spf) else 1.0 / spf, ".2f")),
        *([first] if (first := _first_pose_row(run)) else []),
        *([("Frames lost / recovered", f"{int(np.sum(run.arrays['lost']))} / "
            f"{int(np.sum(run.arrays.get('recovered', 0)))}")] if "lost" in run.arrays else []),
    ]


def _table(rows: list[tuple[str, str]], head: tuple[str, str] | None = None, cls: str = "kv") -> str:
    out = [f'<table class="{cls}">']
    if head:
        out.append(f"<thead><tr><th>{_esc(head[0])}</th><th>{_esc(head[1])}</th></tr></thead>")
    out.append("<tbody>")
    out += [f"<tr><th>{_esc(k)}</th><td>{_esc(v)}</td></tr>" for k, v in rows]
    out.append("</tbody></table>")
    return "".join(out)


_EMPTY_MEANS: dict[str, str] = {
    "config.views": "(all cameras)",
    "config.delta_file": "(the shipped δ)",
}
"""What an empty list or string means for the settings where it is not "none" (TrackConfig's docstring)."""


def _setting_text(key: str, value: Any) -> str:
    """A run.toml value as the settings table shows it; an empty list or string says what it means."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple, str)) and len(value) == 0:
        return _EMPTY_MEANS.get(key, "(none)")
    if isinstance(value, (list, tuple)):
        return ", ".join(_setting_text(key, v) for v in value)
    if isinstance(value, dict):
        return json.dumps(value, ensure_ascii=False, default=str)
    return str(value)


def _settings_rows(settings: dict) -> list[tuple[str, str]]:
    rows = []
    for table, values in settings.items():
        if isinstance(values, dict):
            rows += [(f"{table}.{k}", _setting_text(f"{table}.{k}", v)) for k, v in values.items()]
        else:
            rows.append((str(table), _setting_text(str(table), values)))
    return rows


def _per_joint_rows(data: dict) -> list[tuple[str, str]]:
    per_joint = data["per_joint_mm"] or {}
    return [(k, "n/a" if v is None else f"{v:.1f} mm") for k, v in per_joint.items()]


def render_report(run: TrackedRun, data: dict, title: str, sequence_label: str) -> str:
    """The report page as HTML text (every user string escaped, data as inert JSON)."""
    config = run.config
    subtitle = " · ".join(
        _esc(x) for x in [
            f"filter {config['filter']}" if "filter" in config else None,
            f"{run.n_frames} frames",
            f"views {', '.join(run.views)}" if run.views else None,
            f"run {run.root}",
        ] if x
    )
    two_d = (run.metrics or {}).get("mpjpe_2d_px")
    cam_rows = ([(str(k), "n/a" if _number(v) is None else f"{v:.2f} px") for k, v in two_d.items()]
                if isinstance(two_d, dict) else [])
    joint_rows = _per_joint_rows(data)
    hint = "" if run.metrics else (
        '<p class="note">No <code>metrics.json</code> in this run folder yet: run '
        "<code>markerless evaluate OUT SEQ</code> for the silhouette precision and recall.</p>")
    overlay = (
        '<div class="player"><video id="overlay-video" muted loop playsinline preload="auto"></video></div>'
        '<p id="overlay-error" class="note" hidden>This browser cannot play the overlay video (H.264 in MP4): '
        "open <code>OUT/overlay/mosaic.mp4</code>, written by <code>markerless report OUT SEQ --videos</code>, "
        "in a video player.</p>"
        '<div class="controls"><button id="overlay-play" type="button">Play</button>'
        '<input id="overlay-slider" type="range" min="0" value="0" step="1">'
        '<span id="overlay-label" class="label"></span></div>'
        if data["overlay"] else
        '<p class="note">No overlay: the sequence folder was not found. Pass it to '
        "<code>markerless report OUT SEQ</code>.</p>" if data["fps"] is None else  # fps: None without the sequence
        '<p class="note">No overlay: the run holds no frame.</p>' if not run.n_frames else
        '<p class="note">No overlay: no frame of the run could be read from the sequence.</p>')
    c = data["colours"]
    legend = (f'<span class="key" style="--c:{c["estimate"]}">estimate</span>'
              + (f'<span class="key" style="--c:{c["truth"]}">ground truth</span>' if data["truth3d"] else ""))
    least_joints, least_frames = confidence_tables(run)
    confidence = (
        '<p class="note">How far the states the filter scored, weighted by their likelihood (the whole body\'s, '
        "and that of the part carrying the joint), move each joint "
        "from the estimate, plus twice its distance off the silhouettes, each frame averaged with the 10 frames "
        "either side (<code>joint_spread.csv</code>): large "
        "where the silhouettes cannot tell where a joint is, or show it is elsewhere. It ranks joints and frames "
        "by how much to trust them; it is not an error bar.</p>"
        '<h3>Mean joint spread (mm)</h3><canvas id="plot-spread" class="plot" width="720" height="180"></canvas>'
        '<h3>Largest joint spread (mm)</h3><canvas id="plot-spread-max" class="plot" width="720" height="180">'
        "</canvas><h3>Least trusted joints</h3>"
        + _grid(["joint", "mean spread", "largest", "at frame"], least_joints)
        + "<h3>Least trusted frames</h3>" + _grid(["frame", "mean spread", "worst joint", "its spread"], least_frames)
        if least_joints else '<p class="note">No joint spread in this run (tracked before it was recorded).</p>')
    lost = lost_rows(run)
    if lost:
        confidence += (
            "<h3>Frames where the track was lost</h3>"
            '<p class="note">The likelihood fell far below its level, or the joints left the silhouettes '
            "(<code>track.npz</code> <code>lost</code>); the search for the person ran again there, and its pose "
            "replaced the estimate where it scored higher (<code>recovered</code>).</p>"
            + _grid(["frame", "joints off the silhouettes", "recovered"], lost))
    values = {
        "@TITLE@": _esc(title),
        "@CONFIDENCE@": confidence,
        "@SUBTITLE@": subtitle,
        "@SEQUENCE@": _esc(sequence_label),
        "@SUMMARY@": _table(_summary_rows(run, data)) + hint,
        "@OVERLAY@": overlay,
        "@LEGEND@": legend,
        "@JOINTS@": _table(joint_rows, ("joint", "3D error"), "grid") if joint_rows else
                    '<p class="note">No ground truth for this run.</p>',
        "@CAMERAS@": _table(cam_rows, ("camera", "2D error"), "grid") if cam_rows else "",
        "@SETTINGS@": _table(_settings_rows(run.settings)) if run.settings else
                      '<p class="note">No run.toml in this run folder.</p>',
        "@VERSION@": _esc(__version__),
        "@CSS@": _CSS,
        "@SCRIPT@": _SCRIPT,
        "@DATA@": script_json(data),
    }
    # one pass: text put in is never scanned again, so a name like "@DATA@" stays text
    return _SLOT.sub(lambda m: values[m.group(0)], _TEMPLATE)


def write_report(
    out_dir: str | Path,
    seq_dir: str | Path | None = None,
    *,
    video_width: int = 720,
) -> Path:
    """Write ``OUT/report.html`` for the run in ``out_dir``.

    Parameters
    ----------
    out_dir:
        The run folder (``track.npz``; ``run.toml`` and ``metrics.json`` when present).
    seq_dir:
        The sequence folder, for the overlay frames and the ground truth
        (default: the one ``run.toml`` names; without it the report has no
        overlay and no ground truth).
    video_width:
        Width in pixels of the overlay video embedded in the page (every frame of
        the run, H.264, at the sequence's frame rate).

    Returns
    -------
    Path
        ``OUT/report.html``.
    """
    out_dir = Path(out_dir)
    run = load_run(out_dir)
    seq = run_sequence(run, seq_dir)
    data = report_data(run, seq, video_width=video_width)
    if seq is not None:
        label = seq.name
    elif run.sequence_path is not None:
        label = run.sequence_path.name
    else:
        label = out_dir.resolve().name
    path = out_dir / "report.html"
    text = render_report(run, data, f"markerless report — {label}", label)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path


# --------------------------------------------------------------------------- page

_SLOT = re.compile(r"@[A-Z]+@")

_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; img-src data:; media-src data:; style-src 'unsafe-inline'; script-src 'unsafe-inline'">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>@TITLE@</title>
<style>@CSS@</style>
</head>
<body>
<header>
<h1 id="title">@TITLE@</h1>
<p class="sub">@SUBTITLE@</p>
</header>
<main>
<section id="summary"><h2>Summary</h2>
<p>Sequence <strong id="sequence-name">@SEQUENCE@</strong></p>
@SUMMARY@</section>
<section id="overlay"><h2>Overlay</h2>
<p class="note">Model outline (blue), estimated joints (orange) and ground truth (magenta) over every camera.</p>
@OVERLAY@</section>
<section id="viewer"><h2>3D skeleton</h2>
<p class="note">Drag to rotate, scroll to zoom. @LEGEND@</p>
<canvas id="skeleton" width="720" height="480" tabindex="0"></canvas>
<div class="controls">
<button id="skeleton-play" type="button">Play</button>
<input id="skeleton-slider" type="range" min="0" value="0" step="1">
<span id="skeleton-label" class="label"></span>
<label><input id="skeleton-persp" type="checkbox" checked> perspective</label>
<label><input id="skeleton-follow" type="checkbox" checked> follow subject</label>
</div></section>
<section id="plots"><h2>Per frame</h2>
<p class="note">Click a plot to show that frame in the 3D view.</p>
<h3>3D error (mm)</h3><canvas id="plot-error" class="plot" width="720" height="180"></canvas>
<h3>Log-likelihood</h3><canvas id="plot-ll" class="plot" width="720" height="180"></canvas>
<h3>Filter time per frame (s)</h3><canvas id="plot-time" class="plot" width="720" height="180"></canvas>
</section>
<section id="confidence"><h2>Confidence</h2>@CONFIDENCE@</section>
<section id="joints"><h2>Per joint</h2>@JOINTS@@CAMERAS@</section>
<section id="settings"><h2>Settings (run.toml)</h2>@SETTINGS@</section>
</main>
<footer>Written by markerless @VERSION@.</footer>
<script type="application/json" id="run-data">@DATA@</script>
<script>@SCRIPT@</script>
</body>
</html>
"""

_CSS = """
:root { --fg:#1d2330; --muted:#5b6475; --bg:#f6f7f9; --card:#fff; --line:#dde1e8; }
* { box-sizing: border-box; }
body { margin:0; font:15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "Liberation Sans", sans-serif;
       color:var(--fg); background:var(--bg); }
header { padding:18px 28px 10px; background:#1d2330; color:#fff; }
header h1 { margin:0; font-size:22px; font-weight:600; word-break:break-all; }
header .sub { margin:4px 0 0; color:#b9c1d0; font-size:13px; word-break:break-all; }
main { display:grid; grid-template-columns:repeat(auto-fit, minmax(440px, 1fr)); gap:16px; padding:16px 28px; }
section { background:var(--card); border:1px solid var(--line); border-radius:8px; padding:12px 16px; min-width:0; }
section#plots, section#overlay { grid-column:span 1; }
h2 { margin:0 0 8px; font-size:17px; }
h3 { margin:10px 0 2px; font-size:13px; color:var(--muted); font-weight:600; }
table { border-collapse:collapse; width:100%; font-size:13.5px; }
th, td { text-align:left; padding:3px 8px; border-bottom:1px solid var(--line); vertical-align:top; }
td { font-variant-numeric:tabular-nums; word-break:break-all; }
table.kv th { width:45%; font-weight:500; color:var(--muted); }
table.grid { width:auto; display:inline-table; margin-right:18px; vertical-align:top; }
.note { color:var(--muted); font-size:13px; margin:4px 0 8px; }
canvas { display:block; width:100%; background:#fbfcfd; border:1px solid var(--line); border-radius:4px; }
canvas#skeleton { aspect-ratio:3/2; height:auto; cursor:grab; background:#11151c; }
canvas.plot { height:160px; cursor:crosshair; }
.player video { display:block; width:100%; border-radius:4px; background:#11151c; min-height:120px; }
.controls { display:flex; align-items:center; gap:10px; margin:8px 0 4px; flex-wrap:wrap; font-size:13px; }
.controls input[type=range] { flex:1; min-width:120px; }
.controls button { min-width:64px; }
.label { font-variant-numeric:tabular-nums; color:var(--muted); min-width:84px; }
.key::before { content:""; display:inline-block; width:10px; height:10px; border-radius:50%;
               background:var(--c); margin:0 4px 0 10px; }
footer { padding:4px 28px 20px; color:var(--muted); font-size:12px; }
code { background:#eef0f4; padding:0 3px; border-radius:3px; }
"""

_SCRIPT = r"""
"use strict";
const DATA = JSON.parse(document.getElementById("run-data").textContent);
const $ = (id) => document.getElementById(id);

/* ---------- canvas helpers ---------- */
function fitCanvas(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
  const h = Math.max(1, Math.round(canvas.clientHeight * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { ctx, w: w / dpr, h: h / dpr };
}
function niceStep(span, n) {
  const raw = span / Math.max(1, n), mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const r = raw / mag;
  return (r < 1.5 ? 1 : r < 3 ? 2 : r < 7 ? 5 : 10) * mag;
}
function fmt(v) {
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(1);
  return String(Math.round(v * 1e4) / 1e4);
}

/* ---------- line plots ---------- */
const plots = [];
function linePlot(canvas, xs, ys, colour, empty) {
  const plot = { canvas, xs, ys, colour, cursor: null };
  plot.draw = function () {
    const { ctx, w, h } = fitCanvas(canvas);
    ctx.clearRect(0, 0, w, h);
    const L = 56, R = 10, T = 8, B = 22;
    const finite = ys ? ys.filter((v) => v !== null && Number.isFinite(v)) : [];
    ctx.font = "11px sans-serif"; ctx.fillStyle = "#5b6475";
    if (!finite.length || !xs.length) {
      ctx.textAlign = "center"; ctx.fillText(empty || "no data", w / 2, h / 2); return;
    }
    let y0 = Math.min(...finite), y1 = Math.max(...finite);
    if (y0 === y1) { y0 -= 1; y1 += 1; }
    const pad = 0.06 * (y1 - y0); y0 -= pad; y1 += pad;
    const x0 = xs[0], x1 = xs.length > 1 ? xs[xs.length - 1] : xs[0] + 1;
    const X = (x) => L + (x - x0) / (x1 - x0) * (w - L - R);
    const Y = (y) => T + (1 - (y - y0) / (y1 - y0)) * (h - T - B);
    plot.X = X; plot.L = L; plot.R = R;
    ctx.strokeStyle = "#e3e6ec"; ctx.lineWidth = 1; ctx.textAlign = "right"; ctx.textBaseline = "middle";
    const sy = niceStep(y1 - y0, 4);
    for (let v = Math.ceil(y0 / sy) * sy; v <= y1; v += sy) {
      ctx.beginPath(); ctx.moveTo(L, Y(v)); ctx.lineTo(w - R, Y(v)); ctx.stroke();
      ctx.fillText(fmt(v), L - 6, Y(v));
    }
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    const sx = Math.max(1, niceStep(x1 - x0, 8));
    for (let v = Math.ceil(x0 / sx) * sx; v <= x1; v += sx) {
      ctx.beginPath(); ctx.moveTo(X(v), T); ctx.lineTo(X(v), h - B); ctx.stroke();
      ctx.fillText(String(Math.round(v)), X(v), h - B + 4);
    }
    ctx.strokeStyle = "#9aa3b2"; ctx.strokeRect(L, T, w - L - R, h - T - B);
    ctx.strokeStyle = colour; ctx.lineWidth = 1.6; ctx.beginPath();
    let pen = false;
    for (let i = 0; i < xs.length; i++) {
      const v = ys[i];
      if (v === null || !Number.isFinite(v)) { pen = false; continue; }
      if (pen) ctx.lineTo(X(xs[i]), Y(v)); else ctx.moveTo(X(xs[i]), Y(v));
      pen = true;
    }
    ctx.stroke();
    if (xs.length === 1 || finite.length < 2) {
      ctx.fillStyle = colour;
      xs.forEach((x, i) => { if (ys[i] !== null) { ctx.beginPath(); ctx.arc(X(x), Y(ys[i]), 3, 0, 7); ctx.fill(); } });
    }
    if (plot.cursor !== null) {
      ctx.strokeStyle = "rgba(29,35,48,0.55)"; ctx.lineWidth = 1; ctx.setLineDash([4, 3]);
      ctx.beginPath(); ctx.moveTo(X(plot.cursor), T); ctx.lineTo(X(plot.cursor), h - B); ctx.stroke();
      ctx.setLineDash([]);
    }
  };
  canvas.addEventListener("click", (ev) => {
    if (!plot.X || xs.length < 2) return;
    const r = canvas.getBoundingClientRect();
    const x = xs[0] + (ev.clientX - r.left - plot.L) / (r.width - plot.L - plot.R) * (xs[xs.length - 1] - xs[0]);
    viewer.showFrameNumber(x);
  });
  plots.push(plot);
  return plot;
}

/* ---------- overlay video ---------- */
function overlayPlayer() {
  const info = DATA.overlay;
  if (!info) return;
  const video = $("overlay-video"), slider = $("overlay-slider"), label = $("overlay-label"), button = $("overlay-play");
  const n = info.frames.length, fps = info.fps;
  slider.max = String(n - 1);
  // video frame i is shown from time i / fps to (i + 1) / fps
  function update(t) {
    const i = Math.min(n - 1, Math.max(0, Math.floor((t === undefined ? video.currentTime : t) * fps + 1e-3)));
    slider.value = String(i);
    label.textContent = "frame " + info.frames[i] + " (" + (i + 1) + "/" + n + ")";
  }
  // while playing: the label follows the frame on screen (its media time) where the browser says which it is
  const perFrame = "requestVideoFrameCallback" in video;
  function onFrame(now, meta) { update(meta.mediaTime); if (!video.paused) video.requestVideoFrameCallback(onFrame); }
  function tick() { update(); if (!video.paused) requestAnimationFrame(tick); }
  video.addEventListener("play", () => {
    button.textContent = "Pause";
    if (perFrame) video.requestVideoFrameCallback(onFrame); else requestAnimationFrame(tick);
  });
  video.addEventListener("pause", () => { button.textContent = "Play"; update(); });
  video.addEventListener("seeked", () => update());
  video.addEventListener("error", () => { $("overlay-error").hidden = false; button.disabled = slider.disabled = true; });
  button.addEventListener("click", () => {
    if (video.paused) video.play().catch(() => {}); else video.pause();
  });
  slider.addEventListener("input", () => {
    video.pause();
    video.currentTime = (Number(slider.value) + 0.5) / fps;
    update();
  });
  video.src = info.src;
  update(0);
}

/* ---------- 3D skeleton viewer ---------- */
const viewer = (function () {
  const canvas = $("skeleton"), slider = $("skeleton-slider"), label = $("skeleton-label");
  const button = $("skeleton-play"), persp = $("skeleton-persp"), follow = $("skeleton-follow");
  const J = DATA.joints3d, T = DATA.truth3d, frames = DATA.frames3d, bones = DATA.bones;
  const state = { yaw: -0.6, pitch: 0.25, zoom: 1, frame: 0, timer: null };
  slider.max = String(Math.max(0, frames.length - 1));
  // scene extent: all estimated (and true) joints of all frames
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  for (const set of [J, T]) {
    if (!set) continue;
    for (const pose of set) for (const p of pose) {
      if (p === null || p[0] === null) continue;
      for (let a = 0; a < 3; a++) { lo[a] = Math.min(lo[a], p[a]); hi[a] = Math.max(hi[a], p[a]); }
    }
  }
  const sceneCentre = [0, 1, 2].map((a) => Number.isFinite(lo[a]) ? 0.5 * (lo[a] + hi[a]) : 0);
  const sceneSize = Math.max(2000, ...[0, 1, 2].map((a) => Number.isFinite(lo[a]) ? hi[a] - lo[a] : 0));
  function centre() {
    if (!follow.checked) return [sceneCentre[0], sceneCentre[1], sceneCentre[2], sceneSize];
    const p = J.length ? J[state.frame][0] : null;  // pelvis
    if (!p || p[0] === null) return [sceneCentre[0], sceneCentre[1], sceneCentre[2], sceneSize];
    return [p[0], p[1], 900, 2200];
  }
  function project(p, c, w, h) {
    // world z-up: rotate about z by yaw, then tilt by pitch; view x right, y up, d towards the viewer
    const x = p[0] - c[0], y = p[1] - c[1], z = p[2] - c[2];
    const cy = Math.cos(state.yaw), sy = Math.sin(state.yaw), cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
    const u = cy * x + sy * y, d0 = -sy * x + cy * y;
    const v = cp * z - sp * d0, d = sp * z + cp * d0;
    const s = state.zoom * 0.9 * Math.min(w, h) / c[3];
    const k = persp.checked ? 2.5 * c[3] / (2.5 * c[3] + d) : 1;
    return [w / 2 + s * k * u, h / 2 - s * k * v, d];
  }
  function drawPose(ctx, pose, c, w, h, colour, width, radius) {
    if (!pose) return;
    const q = pose.map((p) => (p && p[0] !== null) ? project(p, c, w, h) : null);
    ctx.strokeStyle = colour; ctx.fillStyle = colour; ctx.lineWidth = width; ctx.lineCap = "round";
    for (const [a, b] of bones) {
      if (!q[a] || !q[b]) continue;
      ctx.beginPath(); ctx.moveTo(q[a][0], q[a][1]); ctx.lineTo(q[b][0], q[b][1]); ctx.stroke();
    }
    for (const p of q) if (p) { ctx.beginPath(); ctx.arc(p[0], p[1], radius, 0, 2 * Math.PI); ctx.fill(); }
  }
  function draw() {
    const { ctx, w, h } = fitCanvas(canvas);
    ctx.fillStyle = "#11151c"; ctx.fillRect(0, 0, w, h);
    const c = centre();
    // floor grid at z = 0, 500 mm cells around the centre
    const g = 500, n = Math.ceil(c[3] / g), gx = Math.round(c[0] / g) * g, gy = Math.round(c[1] / g) * g;
    ctx.lineWidth = 1; ctx.strokeStyle = "#2c3442";
    for (let i = -n; i <= n; i++) {
      for (const [p0, p1] of [[[gx + i * g, gy - n * g, 0], [gx + i * g, gy + n * g, 0]],
                              [[gx - n * g, gy + i * g, 0], [gx + n * g, gy + i * g, 0]]]) {
        const a = project(p0, c, w, h), b = project(p1, c, w, h);
        ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
      }
    }
    // world axes at the grid origin: x red, y green, z blue
    const o = [gx, gy, 0];
    [[[gx + 300, gy, 0], "#d0504a"], [[gx, gy + 300, 0], "#5cb85c"], [[gx, gy, 300], "#4a90d9"]].forEach(([p, col]) => {
      const a = project(o, c, w, h), b = project(p, c, w, h);
      ctx.strokeStyle = col; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
    });
    // pelvis path on the floor
    ctx.strokeStyle = "rgba(255,150,20,0.35)"; ctx.lineWidth = 1.5; ctx.beginPath();
    let pen = false;
    for (const pose of J) {
      const p = pose[0];
      if (!p || p[0] === null) { pen = false; continue; }
      const q = project([p[0], p[1], 0], c, w, h);
      if (pen) ctx.lineTo(q[0], q[1]); else ctx.moveTo(q[0], q[1]);
      pen = true;
    }
    ctx.stroke();
    if (J.length) {
      if (T) drawPose(ctx, T[state.frame], c, w, h, DATA.colours.truth, 2, 3);
      drawPose(ctx, J[state.frame], c, w, h, DATA.colours.estimate, 3, 3.5);
    } else {
      ctx.fillStyle = "#b9c1d0"; ctx.font = "13px sans-serif"; ctx.fillText("no frames", 12, 22);
    }
  }
  function show(k) {
    if (!frames.length) { draw(); return; }
    state.frame = Math.max(0, Math.min(frames.length - 1, k));
    slider.value = String(state.frame);
    const f = frames[state.frame];
    label.textContent = "frame " + f;
    for (const p of plots) { p.cursor = f; p.draw(); }
    draw();
  }
  function setPlaying(on) {
    if (state.timer !== null) { clearInterval(state.timer); state.timer = null; }
    if (on) {
      const stride = frames.length > 1 ? Math.max(1, frames[1] - frames[0]) : 1;
      const dt = Math.max(16, 1000 * stride / (DATA.fps || 30));
      state.timer = setInterval(() => show((state.frame + 1) % Math.max(1, frames.length)), dt);
    }
    button.textContent = on ? "Pause" : "Play";
  }
  // drag to rotate (pointer events cover mouse, pen and touch)
  let drag = null;
  canvas.addEventListener("pointerdown", (ev) => {
    drag = { x: ev.clientX, y: ev.clientY, yaw: state.yaw, pitch: state.pitch };
    canvas.setPointerCapture(ev.pointerId); canvas.style.cursor = "grabbing";
  });
  canvas.addEventListener("pointermove", (ev) => {
    if (!drag) return;
    state.yaw = drag.yaw + 0.01 * (ev.clientX - drag.x);
    state.pitch = Math.max(-1.5, Math.min(1.5, drag.pitch + 0.01 * (ev.clientY - drag.y)));
    draw();
  });
  const release = () => { drag = null; canvas.style.cursor = "grab"; };
  canvas.addEventListener("pointerup", release);
  canvas.addEventListener("pointercancel", release);
  canvas.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    state.zoom = Math.max(0.2, Math.min(8, state.zoom * Math.exp(-0.001 * ev.deltaY)));
    draw();
  }, { passive: false });
  slider.addEventListener("input", () => { setPlaying(false); show(Number(slider.value)); });
  button.addEventListener("click", () => setPlaying(state.timer === null));
  persp.addEventListener("change", draw);
  follow.addEventListener("change", draw);
  return {
    show, draw, state,
    showFrameNumber(f) {  // nearest frame of the viewer to frame number f
      let best = 0;
      for (let i = 0; i < frames.length; i++) if (Math.abs(frames[i] - f) < Math.abs(frames[best] - f)) best = i;
      setPlaying(false); show(best);
    },
  };
})();

linePlot($("plot-error"), DATA.frames, DATA.error_mm, DATA.colours.truth, "no ground truth");
linePlot($("plot-ll"), DATA.frames, DATA.log_likelihood, "#3b7dd8");
linePlot($("plot-time"), DATA.frames, DATA.seconds, "#2f9e6a");
if ($("plot-spread")) {
  linePlot($("plot-spread"), DATA.frames, DATA.spread_mean_mm, "#b5651d");
  linePlot($("plot-spread-max"), DATA.frames, DATA.spread_max_mm, "#8a3c0f");
}
overlayPlayer();
viewer.show(0);
window.addEventListener("resize", () => { for (const p of plots) p.draw(); viewer.draw(); });
window.markerlessReport = { viewer, plots, data: DATA };  // for tests and the console
"""
