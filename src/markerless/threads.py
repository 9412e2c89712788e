"""How many threads the numba kernels use, and how a batch is split among them.

The likelihood and kinematics kernels are serial and release the GIL;
:func:`by_blocks` runs one on contiguous blocks of a batch at once, one block per
thread of numba's count, in Python threads. (numba's own parallel regions would
split the batch the same way, but compiling them cost seconds of the first run.)

A thread that lands on a core another program keeps busy is descheduled and the
batch waits for it: on the 2-core development machine an empty numba parallel
region goes from 5 µs to several ms beside one CPU-bound process (issue 24). One
thread then does better, on the core that is free. :class:`ThreadGovernor`
chooses between the two while a run goes: every ``every`` frames it times an
empty parallel region with all the cores (:func:`region_seconds`, the median of
a few), a probe of whether the cores are free, and keeps them only if the region
is quick (under :data:`CONTENDED_S`); else one thread. The kernels compute each
particle on its own, so the thread count never changes a result.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

import numba as nb
import numpy as np

__all__ = ["CONTENDED_S", "MIN_ROWS", "ThreadGovernor", "available_cores", "by_blocks", "region_seconds"]

CONTENDED_S = 1e-3
"""An empty parallel region slower than this (seconds) means a core is taken by another program."""


MIN_ROWS = 16
""":func:`by_blocks` gives each thread at least this many rows (fewer: one thread does them all)."""

_POOL: ThreadPoolExecutor | None = None


def _forget_pool() -> None:
    global _POOL
    _POOL = None  # a forked child has none of its parent's threads: it starts its own pool


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def by_blocks(kernel, rows: np.ndarray, *args):
    """``kernel(rows (n, ...), *args) -> (n, ...)`` or a tuple of such arrays, on contiguous blocks of
    ``rows``, one per numba thread.

    For the serial kernels that release the GIL (``nogil``) and compute each row on its
    own, such as the likelihood's (:func:`markerless.kernels.likelihood_parts`): the blocks
    run at once in Python threads, the first in the calling thread, and are joined in
    order, so the result is the same, bit for bit, for any number of threads. As many
    threads as numba's count (:class:`ThreadGovernor` sets it), at most one per
    :data:`MIN_ROWS` rows. numba's own parallel regions (``prange``) would do the same, but
    compiling one costs seconds on the first run (issue 24: 3.6 s of the likelihood's 12 s).
    """
    global _POOL
    threads = min(nb.get_num_threads(), max(1, len(rows) // MIN_ROWS))
    if threads == 1:
        return kernel(rows, *args)
    if _POOL is None:
        _POOL = ThreadPoolExecutor(nb.config.NUMBA_NUM_THREADS - 1, thread_name_prefix="markerless-kernel")
    edges = np.linspace(0, len(rows), threads + 1).round().astype(np.intp)
    rest = [_POOL.submit(kernel, rows[a:b], *args) for a, b in zip(edges[1:-1], edges[2:])]
    blocks = [kernel(rows[: edges[1]], *args), *(f.result() for f in rest)]
    if isinstance(blocks[0], tuple):  # several arrays, each (n, ...)
        return tuple(np.concatenate(parts) for parts in zip(*blocks))
    return np.concatenate(blocks)


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity), at most numba's thread pool."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, nb.config.NUMBA_NUM_THREADS))


@nb.njit(parallel=True, cache=True)
def _empty_region(out: np.ndarray) -> None:
    for i in nb.prange(out.shape[0]):
        out[i] = i


def region_seconds(threads: int, repeats: int = 5) -> float:
    """The median time of an empty parallel region over ``threads`` threads, seconds."""
    previous = nb.get_num_threads()
    nb.set_num_threads(threads)
    out = np.empty(threads * 4)
    times = []
    try:
        for _ in range(repeats):
            t0 = time.perf_counter()
            _empty_region(out)
            times.append(time.perf_counter() - t0)
    finally:
        nb.set_num_threads(previous)
    return float(np.median(times))


class ThreadGovernor:
    """Sets numba's thread count for the frames ahead: ``governor.update(frame_index)`` once per frame.

    A context manager: on leaving, the count is what it was when the governor was made::

        with ThreadGovernor() as threads:
            for i, frame in enumerate(frames):
                threads.update(i)
                ...
    """

    def __init__(self, every: int = 25, fixed: int = 0) -> None:
        """every: frames between choices (0: never); fixed: a thread count to keep instead (0: choose)."""
        self.every, self.cores = every, available_cores()
        self._entered = nb.get_num_threads()
        if fixed:
            self.every = 0
            nb.set_num_threads(min(fixed, nb.config.NUMBA_NUM_THREADS))
        else:
            _empty_region(np.empty(1))  # compiled (or loaded) before the first timing

    def __enter__(self) -> ThreadGovernor:
        return self

    def __exit__(self, *exc: object) -> None:
        nb.set_num_threads(self._entered)

    def update(self, index: int) -> int:
        """The thread count from now on, chosen again every ``every``-th call (index 0 included;
        ``every`` 0: never, the count stays)."""
        if self.cores > 1 and self.every and index % self.every == 0:
            quick = region_seconds(self.cores) < CONTENDED_S
            nb.set_num_threads(self.cores if quick else 1)
        return nb.get_num_threads()
