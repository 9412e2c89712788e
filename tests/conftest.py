"""Fixtures shared by the test files: the real motion data, and one way to skip without it.

The repository holds no third-party data. Tests that need the CMU motion clips
(BVH) take them from :func:`markerless.mocap.mocap_dir` (``MARKERLESS_MOCAP_DIR``,
or ``shared/data/mocap/cmu`` beside the repository) through the fixtures
below, which skip the test with one message, :data:`MISSING_CMU`, naming what
was looked for::

    def test_walk(cmu_clip):
        joints, fps = load_motion_joints(cmu_clip("131_01"), fps=60.0)

    def test_every_clip(cmu_clips):
        for clip in cmu_clips: ...
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from markerless.mocap import mocap_dir

MISSING_CMU = ("CMU motion clips not found ({what}): set MARKERLESS_MOCAP_DIR or put them in "
               "../shared/data/mocap/cmu (see docs/motion-data.md)")
"""The skip message of every test that needs CMU clips; ``{what}`` names the folder or clip looked for."""


def _cmu_folder() -> Path:
    folder = mocap_dir()
    if folder is None:
        pytest.skip(MISSING_CMU.format(what="no folder of clips"))
    return folder


@pytest.fixture
def cmu_clip() -> Callable[[str], Path]:
    """``cmu_clip("131_01")`` is that clip's ``.bvh`` file; the test is skipped if it is not there."""
    def find(name: str) -> Path:
        path = _cmu_folder() / f"{name}.bvh"
        if not path.is_file():
            pytest.skip(MISSING_CMU.format(what=path.name))
        return path
    return find


@pytest.fixture
def cmu_clips() -> list[Path]:
    """Every ``.bvh`` clip of the folder, sorted; the test is skipped if there is none."""
    folder = _cmu_folder()
    clips = sorted(folder.glob("*.bvh"))
    if not clips:
        pytest.skip(MISSING_CMU.format(what=f"no .bvh file in {folder}"))
    return clips
