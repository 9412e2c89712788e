"""The thread count of the numba kernels follows the machine's load (issue 24, item 3)."""

from __future__ import annotations

import numba as nb
import pytest

from markerless import threads
from markerless.threads import ThreadGovernor, available_cores


@pytest.mark.skipif(available_cores() < 2, reason="one core: nothing to choose")
def test_one_thread_while_a_core_is_taken_and_all_when_free(monkeypatch):
    start = nb.get_num_threads()
    with ThreadGovernor(every=2) as governor:
        monkeypatch.setattr(threads, "region_seconds", lambda n: 10 * threads.CONTENDED_S)
        assert governor.update(0) == 1
        monkeypatch.setattr(threads, "region_seconds", lambda n: 0.0)
        assert governor.update(1) == 1  # chosen again only every second frame
        assert governor.update(2) == governor.cores == available_cores()
        monkeypatch.setattr(threads, "region_seconds", lambda n: 10 * threads.CONTENDED_S)
        governor.update(4)
    assert nb.get_num_threads() == start


def test_an_empty_region_is_timed_and_leaves_the_count_as_it_was():
    start = nb.get_num_threads()
    assert threads.region_seconds(1) > 0
    assert nb.get_num_threads() == start
