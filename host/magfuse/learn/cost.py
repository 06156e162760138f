"""What fitting a method costs: wall time and CPU time, the CPU of joblib's worker processes included.

    with measured() as cost:
        ...                      # fit and predict
    cost["seconds"], cost["cpu_seconds"]

CPU time is this process's and its children's (getrusage). joblib's workers (loky) live on between calls,
and a child's CPU is counted only once it has ended, so on leaving the block the reusable worker pool is
shut down: every worker that ran in the block has then been reaped and counted, and the next parallel call
starts fresh workers (about a second, part of what it costs). On 2 shared cores the wall time depends on
what else runs; the CPU time is the method's own work.
"""

from __future__ import annotations

import resource
import time
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["cpu_seconds", "measured"]


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its children that have ended."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _end_workers() -> None:
    from joblib.externals.loky import get_reusable_executor

    get_reusable_executor().shutdown(wait=True)


@contextmanager
def measured() -> Iterator[dict]:
    """A dict that, once the block has run, holds its "seconds" (wall) and "cpu_seconds"."""
    _end_workers()  # workers started before the block are not its cost
    cost: dict = {}
    t0, c0 = time.perf_counter(), cpu_seconds()
    try:
        yield cost
    finally:
        _end_workers()
        cost["seconds"], cost["cpu_seconds"] = time.perf_counter() - t0, cpu_seconds() - c0
