"""The thread count of the numba kernels follows the machine's load (issue 24, item 3)."""

from __future__ import annotations

import numba as nb
import numpy as np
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


def test_blocks_in_threads_give_what_one_call_gives():
    """by_blocks: the same rows, in order, bit for bit, for any thread count; tuples of arrays too."""
    from markerless.body import load_preset
    from markerless.body.kernels import joint_positions_fast, part_poses_fast
    from markerless.threads import MIN_ROWS, by_blocks

    model = load_preset("default")
    rng = np.random.default_rng(0)
    states = model.rest_state() + 0.3 * rng.standard_normal((5 * MIN_ROWS + 3, model.D))
    previous = nb.get_num_threads()
    try:
        nb.set_num_threads(1)
        joints1, (R1, t1) = joint_positions_fast(model, states), part_poses_fast(model, states)
        nb.set_num_threads(nb.config.NUMBA_NUM_THREADS)
        joints, (R, t) = joint_positions_fast(model, states), part_poses_fast(model, states)
    finally:
        nb.set_num_threads(previous)
    assert np.array_equal(joints, joints1) and np.array_equal(R, R1) and np.array_equal(t, t1)
    calls = []

    def kernel(rows, offset):
        calls.append(len(rows))
        return rows + offset, rows * 2

    rows = np.arange(3 * MIN_ROWS, dtype=float)[:, None]
    added, doubled = by_blocks(kernel, rows, 1.0)
    assert np.array_equal(added, rows + 1.0) and np.array_equal(doubled, rows * 2)
    assert sum(calls) == len(rows)


@pytest.mark.skipif(not hasattr(__import__("os"), "fork") or nb.config.NUMBA_NUM_THREADS < 2,
                    reason="needs fork and two threads")
def test_a_forked_child_splits_blocks_in_threads_of_its_own():
    import multiprocessing

    from markerless.threads import MIN_ROWS, by_blocks

    def kernel(rows):
        return rows * 2

    rows = np.arange(4 * MIN_ROWS, dtype=float)
    by_blocks(kernel, rows)  # the parent's pool exists

    def child(queue):
        queue.put(bool(np.array_equal(by_blocks(kernel, rows), rows * 2)))

    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=child, args=(queue,))
    proc.start()
    proc.join(timeout=30)
    if proc.is_alive():  # waiting for threads it does not have
        proc.kill()
    assert proc.exitcode == 0 and queue.get(timeout=5)
