"""The HTML report (markerless.report): content, escaping, and a real headless browser.

The browser tests drive the system's Chromium with Playwright (the Python
package, launched with ``executable_path``; no browser download). They skip,
saying why, when Playwright or Chromium is missing: install them with
``pip install -e ".[test]"`` and ``scripts/install-system-deps.sh``.

``MARKERLESS_UPDATE_FIGURES=1 pytest tests/test_report.py`` also rewrites
``docs/figures/report.png``: a screenshot of the report of the run folder named
by ``MARKERLESS_FIGURE_RUN``, or of a larger fake run.
"""

from __future__ import annotations

import base64
import html
import json
import os
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from markerless.report import script_json, write_report
from test_viz import FPS, make_run, mp4_video_track

EVIL = "<script>alert(1)</script>"
EVIL_SETTING = 'note = "<img src=x onerror=alert(2)>"\n'
FIGURE = Path(__file__).resolve().parents[1] / "docs" / "figures" / "report.png"


def _data(page_text: str) -> dict:
    m = re.search(r'<script type="application/json" id="run-data">(.*?)</script>', page_text, re.S)
    assert m, "no data element"
    return json.loads(m.group(1))


@pytest.fixture(scope="module")
def evil_report(tmp_path_factory) -> Path:
    """A report of a run whose sequence, a camera and a setting carry markup."""
    root = tmp_path_factory.mktemp("report")
    out, seq = make_run(root, name=EVIL, cameras=("C1", "C2&<b>", "C3", "C4"), n_frames=8,
                        extra_settings=EVIL_SETTING)
    return write_report(out, seq, video_width=320)


# --------------------------------------------------------------------------- without a browser


@pytest.mark.parametrize("value", [
    "</script><script>alert(1)</script>", "<!-- x", "a & b > c", "line\u2028sep\u2029", {"k": ["<", 1.5, None]},
])
def test_script_json_round_trips_and_has_no_markup(value):
    text = script_json(value)
    assert not set(text) & {"<", ">", "&", "\u2028", "\u2029"}
    assert json.loads(text) == value


def test_script_json_refuses_nan():
    with pytest.raises(ValueError):
        script_json([float("nan")])


def test_user_strings_appear_only_escaped(evil_report):
    text = evil_report.read_text(encoding="utf-8")
    assert EVIL not in text and "<img src=x" not in text and "C2&<b>" not in text
    assert html.escape(EVIL) in text
    assert "&lt;img src=x onerror=alert(2)&gt;" in text
    assert "C2&amp;&lt;b&gt;" in text
    assert len(re.findall(r"<script\b", text)) == 2  # the data element and the page's own script
    data = _data(text)
    assert data["frames"] == list(range(8))


def test_report_is_self_contained(evil_report):
    text = evil_report.read_text(encoding="utf-8")
    assert "Content-Security-Policy" in text and "default-src 'none'" in text
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", text)
    assert not re.search(r"@import|url\(", text)
    data = _data(text)
    assert data["overlay"]["src"].startswith("data:video/mp4;base64,")
    assert np.array(data["joints3d"]).shape == (8, 15, 3)
    assert np.array(data["truth3d"]).shape == (8, 15, 3)
    assert len(data["error_mm"]) == 8 and data["per_joint_mm"]["pelvis"] > 0


def test_report_shows_the_metrics_and_settings(evil_report):
    text = evil_report.read_text(encoding="utf-8")
    metrics = json.loads((evil_report.parent / "metrics.json").read_text())
    assert f"{metrics['mpjpe_mm']:.1f} mm" in text
    assert "0.800" in text and "0.700" in text  # precision, recall
    assert "config.coarse" in text and ">300<" in text
    for name in ("pelvis", "r_ankle"):
        assert f"<th>{name}</th><td>{metrics['per_joint_mm'][name]:.1f} mm</td>" in text


def test_empty_settings_say_what_they_mean(tmp_path):
    """An empty list is "none" (explore_limbs, search_limbs), except views, where it is every camera."""
    out, seq = make_run(tmp_path, n_frames=2, extra_settings='explore_limbs = []\nsearch_limbs = ["l_uarm", "r_uarm"]\n'
                                                             'delta_file = ""\n')
    run_toml = out / "run.toml"
    run_toml.write_text(re.sub(r"^views = .*$", "views = []", run_toml.read_text(), flags=re.M), encoding="utf-8")
    text = write_report(out, seq, video_width=160).read_text(encoding="utf-8")
    assert "<th>config.explore_limbs</th><td>(none)</td>" in text
    assert "<th>config.search_limbs</th><td>l_uarm, r_uarm</td>" in text
    assert "<th>config.views</th><td>(all cameras)</td>" in text
    assert "<th>config.delta_file</th><td>(the shipped δ)</td>" in text
    assert "(all)" not in text


def test_report_plays_every_frame_as_h264(evil_report, tmp_path):
    """The overlay is one H.264 video of all 8 frames at the sequence's rate, not a few stills."""
    data = _data(evil_report.read_text(encoding="utf-8"))
    overlay = data["overlay"]
    assert overlay["frames"] == data["frames"] == list(range(8)) and overlay["fps"] == FPS
    path = tmp_path / "embedded.mp4"
    path.write_bytes(base64.b64decode(overlay["src"].split(",", 1)[1]))
    track = mp4_video_track(path)
    assert track["codec"] == "avc1" and track["avcC"] and track["faststart"] and track["size"] == (320, 240)
    cap = cv2.VideoCapture(str(path))
    n, fps = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), cap.get(cv2.CAP_PROP_FPS)
    cap.release()
    assert n == 8 and fps == FPS


def test_report_without_sequence_or_metrics(tmp_path):
    out, seq = make_run(tmp_path, n_frames=4, metrics=False)
    shutil.rmtree(seq)
    text = write_report(out).read_text(encoding="utf-8")
    data = _data(text)
    assert data["overlay"] is None and data["truth3d"] is None and data["error_mm"] is None
    assert "No overlay" in text and "markerless evaluate" in text
    assert ">4<" in text  # frames, from track.npz


def test_report_names_the_first_pose_and_the_frames_where_the_track_was_lost(tmp_path):
    """Issue 22: a run that found its first pose from the images and lost its person at frames 2 and 3
    says so in the summary and lists those frames, recovered or not, under Confidence."""
    out, seq = make_run(tmp_path, n_frames=5, metrics=False)
    with np.load(out / "track.npz") as npz:
        arrays = dict(npz)
    np.savez(out / "track.npz", **arrays, init_source=np.array("search"), init_confidence=np.array(0.81),
             init_ambiguous=np.array(True), off_silhouettes=np.array([0.0, 0.0, 0.6, 0.2, 0.0]),
             lost=np.array([False, False, True, True, False]), recovered=np.array([False, False, False, True, False]))
    text = write_report(out, seq, video_width=160).read_text(encoding="utf-8")
    assert "found from the images, silhouette agreement 0.81; the heading is ambiguous" in text
    assert "<th>Frames lost / recovered</th><td>2 / 1</td>" in text
    assert "Frames where the track was lost" in text
    assert "<tr><td>2</td><td>60%</td><td>no</td></tr><tr><td>3</td><td>20%</td><td>yes</td></tr>" in text


def test_report_of_a_run_that_lost_nothing_has_no_lost_table(evil_report):
    assert "Frames where the track was lost" not in evil_report.read_text(encoding="utf-8")


def test_report_computes_the_error_from_ground_truth_without_metrics(tmp_path):
    out, seq = make_run(tmp_path, n_frames=4, metrics=False)
    data = _data(write_report(out, seq, video_width=160).read_text(encoding="utf-8"))
    est = np.array(data["joints3d"])
    truth = np.array(data["truth3d"])
    np.testing.assert_allclose(data["error_mm"], np.linalg.norm(est - truth, axis=-1).mean(-1), atol=0.1)


# --------------------------------------------------------------------------- in a real browser


def _chromium() -> str | None:
    for name in (os.environ.get("MARKERLESS_CHROMIUM"), "chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name) if name else None
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="playwright is not installed (pip install -e '.[test]')")
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium found: run scripts/install-system-deps.sh (apt-get install chromium)")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe)
        yield b
        b.close()


class Page:
    """A page opened from a file with the network cut off, recording errors and requests."""

    def __init__(self, browser, path: Path, viewport=(1280, 900)):
        self.context = browser.new_context(offline=True, viewport={"width": viewport[0], "height": viewport[1]})
        self.errors, self.requests, self.dialogs = [], [], []
        self.context.route("**/*", self._route)
        self.page = self.context.new_page()
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))
        self.page.on("dialog", lambda d: (self.dialogs.append(d.message), d.dismiss()))
        self.page.goto(path.resolve().as_uri())
        self.page.wait_for_load_state("load")

    def _route(self, route):
        url = route.request.url
        if url.startswith("file:"):
            route.continue_()
        else:
            self.requests.append(url)
            route.abort()

    def spread(self, canvas_id: str) -> float:
        """Standard deviation of a canvas's pixel luminance (0 for a blank canvas)."""
        return self.page.evaluate("""(id) => {
            const c = document.getElementById(id), d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
            let s = 0, s2 = 0, n = d.length / 4;
            for (let i = 0; i < d.length; i += 4) { const v = 0.299*d[i] + 0.587*d[i+1] + 0.114*d[i+2]; s += v; s2 += v*v; }
            return Math.sqrt(Math.max(0, s2/n - (s/n)**2));
        }""", canvas_id)

    def snapshot(self, canvas_id: str) -> None:
        """Keep a copy of a canvas's pixels in the page, for :meth:`changed`."""
        self.page.evaluate("""(id) => { const c = document.getElementById(id);
            (window.__snap = window.__snap || {})[id] = c.getContext("2d").getImageData(0, 0, c.width, c.height).data; }""",
                           canvas_id)

    def changed(self, canvas_id: str) -> float:
        """Fraction of pixel channels that differ from the last :meth:`snapshot`."""
        return self.page.evaluate("""(id) => { const c = document.getElementById(id), old = window.__snap[id];
            const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
            if (d.length !== old.length) return 1;
            let n = 0; for (let i = 0; i < d.length; i++) n += d[i] !== old[i];
            return n / d.length; }""", canvas_id)

    def close(self):
        self.context.close()


def test_report_in_headless_chromium(browser, evil_report):
    p = Page(browser, evil_report)
    try:
        page = p.page
        assert p.errors == [] and p.requests == [] and p.dialogs == []
        # the markup in the names is shown as text, not run
        assert page.text_content("#sequence-name") == EVIL
        assert page.text_content("#title") == f"markerless report — {EVIL}"
        assert page.evaluate("document.scripts.length") == 2
        # plots and the 3D view are drawn
        for canvas in ("plot-error", "plot-ll", "plot-time", "skeleton"):
            assert p.spread(canvas) > 5, canvas
        # dragging rotates the 3D view
        p.snapshot("skeleton")
        yaw = page.evaluate("window.markerlessReport.viewer.state.yaw")
        page.locator("#skeleton").scroll_into_view_if_needed()
        box = page.locator("#skeleton").bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        page.mouse.move(cx, cy)
        page.mouse.down()
        page.mouse.move(cx + 150, cy + 40, steps=6)
        page.mouse.up()
        assert page.evaluate("window.markerlessReport.viewer.state.yaw") == pytest.approx(yaw + 1.5, abs=0.05)
        assert p.changed("skeleton") > 0.01
        p.snapshot("skeleton")
        # the frame slider moves the skeleton and the plots' cursor
        page.evaluate("""() => { const s = document.getElementById("skeleton-slider");
                                 s.value = "5"; s.dispatchEvent(new Event("input")); }""")
        assert page.text_content("#skeleton-label") == "frame 5"
        assert p.changed("skeleton") > 0.001
        # the overlay video: the browser decodes it (H.264), the slider seeks, Play plays
        page.wait_for_function("() => document.getElementById('overlay-video').readyState >= 2", timeout=10000)
        video = "document.getElementById('overlay-video')"
        assert page.evaluate(f"{video}.error") is None
        assert page.evaluate(f"[{video}.videoWidth, {video}.videoHeight]") == [320, 240]
        assert page.evaluate(f"{video}.duration") == pytest.approx(8 / FPS, abs=0.02)
        assert page.text_content("#overlay-label") == "frame 0 (1/8)"
        page.evaluate("""() => { const s = document.getElementById("overlay-slider");
                                 s.value = "2"; s.dispatchEvent(new Event("input")); }""")
        assert page.text_content("#overlay-label") == "frame 2 (3/8)"
        page.wait_for_function("() => !document.getElementById('overlay-video').seeking", timeout=3000)
        assert page.text_content("#overlay-label") == "frame 2 (3/8)"  # and still, once the seek is done
        button = "document.getElementById('overlay-play').textContent"
        page.click("#overlay-play")
        page.wait_for_function(f"() => {button} === 'Pause' && !{video}.paused", timeout=3000)
        played = f"""(() => {{ const r = {video}.played; let s = 0;
                         for (let i = 0; i < r.length; i++) s += r.end(i) - r.start(i); return s; }})()"""
        page.wait_for_function(f"() => {played} > 0.05", timeout=5000)  # it plays (and loops: 8 frames)
        page.click("#overlay-play")
        page.wait_for_function(f"() => {button} === 'Play' && {video}.paused", timeout=3000)
        assert page.is_hidden("#overlay-error")
        # clicking a plot selects a frame in the 3D view
        page.locator("#plot-ll").scroll_into_view_if_needed()
        box = page.locator("#plot-ll").bounding_box()
        page.mouse.click(box["x"] + box["width"] - 12, box["y"] + box["height"] / 2)
        assert page.text_content("#skeleton-label") == "frame 7"
        assert p.errors == [] and p.requests == [] and p.dialogs == []
    finally:
        p.close()


def test_report_without_overlay_loads_cleanly(browser, tmp_path):
    out, seq = make_run(tmp_path, n_frames=1, metrics=False)
    shutil.rmtree(seq)
    p = Page(browser, write_report(out))
    try:
        assert p.errors == [] and p.requests == []
        assert p.spread("skeleton") > 5 and p.spread("plot-ll") > 1
    finally:
        p.close()


@pytest.mark.skipif(os.environ.get("MARKERLESS_UPDATE_FIGURES") != "1",
                    reason="set MARKERLESS_UPDATE_FIGURES=1 to rewrite docs/figures/report.png")
def test_update_report_figure(browser, tmp_path, monkeypatch):
    """Screenshot of a report: of the run folder MARKERLESS_FIGURE_RUN if set, else of a fake run."""
    real = os.environ.get("MARKERLESS_FIGURE_RUN")
    if real:
        path = write_report(Path(real))
    else:
        monkeypatch.chdir(tmp_path)  # relative paths: the page shows "out" and "seq", not /tmp/...
        out, seq = make_run(Path("."), n_frames=60, size=(640, 480))
        path = write_report(out, seq)
    p = Page(browser, path, viewport=(1400, 1000))
    try:
        assert p.errors == []
        p.page.evaluate("""() => {  // the same frame in the overlay and the 3D view
            const r = window.markerlessReport, o = r.data.overlay;
            if (!o) return;
            const i = Math.min(12, o.frames.length - 1), s = document.getElementById("overlay-slider");
            s.value = String(i); s.dispatchEvent(new Event("input"));
            r.viewer.showFrameNumber(o.frames[i]); }""")
        p.page.wait_for_function("() => !document.getElementById('overlay-video').seeking")
        FIGURE.parent.mkdir(parents=True, exist_ok=True)
        p.page.screenshot(path=str(FIGURE), full_page=True)
    finally:
        p.close()
