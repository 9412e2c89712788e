"""What the tests know and the package does not: where the developer keeps the real motion clips.

The package reads CMU BVH clips only from a folder it is told
(``MARKERLESS_MOCAP_DIR``; :func:`markerless.mocap.mocap_dir`). The tests know
the developer layout, ``shared/data/mocap/cmu`` beside the checkout (or beside
a folder that holds it, as for a git worktree), and name it when nothing else
does. The repository holds no third-party data: a test that needs the clips
takes one of the fixtures below, which skip it with one message,
:data:`MOCAP_MISSING`, naming what was looked for::

    def test_walk(cmu_clip):
        joints, fps = load_motion_joints(cmu_clip("131_01"), fps=60.0)

    def test_every_clip(cmu_clips):
        for clip in cmu_clips: ...

The real 4-camera recording of ``shared/data/real/pose2sim-static`` (or the folder
``MARKERLESS_REAL_DIR`` names) is found the same way; :func:`real_static` skips a test
with :data:`REAL_MISSING` where it is absent.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

MOCAP_MISSING = ("no CMU BVH clips ({what}): set MARKERLESS_MOCAP_DIR or put them in ../shared/data/mocap/cmu "
                 "(docs/motion-data.md)")
"""The one skip message of the tests that need real motion clips; ``{what}`` names the folder or clip looked for."""

_DEVELOPER_LAYOUT = Path("shared", "data", "mocap", "cmu")

if not os.environ.get("MARKERLESS_MOCAP_DIR"):
    for _above in Path(__file__).resolve().parents[1].parents:
        if any((_above / _DEVELOPER_LAYOUT).glob("*.bvh")):
            os.environ["MARKERLESS_MOCAP_DIR"] = str(_above / _DEVELOPER_LAYOUT)
            break


@pytest.fixture
def cmu_dir() -> Path:
    """The folder of CMU BVH clips (``MARKERLESS_MOCAP_DIR``); skips the test where there is none."""
    from markerless.mocap import mocap_dir

    folder = mocap_dir()
    if folder is None:
        pytest.skip(MOCAP_MISSING.format(what="MARKERLESS_MOCAP_DIR not set"))
    return folder


@pytest.fixture
def cmu_clip(cmu_dir: Path) -> Callable[[str], Path]:
    """``cmu_clip("131_01")`` is that clip's ``.bvh`` file; the test is skipped if it is not there."""
    def find(name: str) -> Path:
        path = cmu_dir / f"{name}.bvh"
        if not path.is_file():
            pytest.skip(MOCAP_MISSING.format(what=f"no {path.name} in {cmu_dir}"))
        return path
    return find


@pytest.fixture
def cmu_clips(cmu_dir: Path) -> list[Path]:
    """Every ``.bvh`` clip of the folder, sorted; the test is skipped if there is none."""
    clips = sorted(cmu_dir.glob("*.bvh"))
    if not clips:
        pytest.skip(MOCAP_MISSING.format(what=f"no .bvh file in {cmu_dir}"))
    return clips


REAL_MISSING = ("no real recording ({what}): set MARKERLESS_REAL_DIR or put pose2sim-static in ../shared/data/real "
                "(shared/data/README.md)")
"""The one skip message of the tests that need the real recording."""

_REAL_LAYOUT = Path("shared", "data", "real", "pose2sim-static")


@pytest.fixture
def real_static() -> Path:
    """The real recording's sequence folder (a man standing still, 4 cameras, 11 frames); skips without it."""
    named = os.environ.get("MARKERLESS_REAL_DIR")
    candidates = [Path(named)] if named else [above / _REAL_LAYOUT for above in Path(__file__).resolve().parents[1].parents]
    for folder in candidates:
        if (folder / "calibration.toml").is_file():
            return folder
    pytest.skip(REAL_MISSING.format(what=named or f"no {_REAL_LAYOUT} beside the checkout"))
