"""What the tests know and the package does not: where the developer keeps the real motion clips.

The package reads CMU BVH clips only from a folder it is told
(``MARKERLESS_MOCAP_DIR``; :func:`markerless.mocap.mocap_dir`). The tests know
the developer layout, ``shared/data/mocap/cmu`` beside the checkout (or beside
a folder that holds it, as for a git worktree), and name it when nothing else
does. A test that needs the clips takes the ``cmu_dir`` fixture, which skips
with one message, :data:`MOCAP_MISSING`, where there are none.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

MOCAP_MISSING = ("no CMU BVH clips: set MARKERLESS_MOCAP_DIR or put them in ../shared/data/mocap/cmu "
                 "(docs/motion-data.md)")
"""The one skip message of the tests that need real motion clips."""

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
    if folder is None or not any(folder.glob("*.bvh")):
        pytest.skip(MOCAP_MISSING)
    return folder
