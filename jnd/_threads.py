"""Independent numpy computations of one set-up at once, one thread each.

numpy releases the GIL inside its loops over large arrays (arithmetic, fancy indexing, sorting), so two
array pipelines that share no output run side by side on two cores; the Python between their calls is
what they still take turns on (measured on a 775,730-vertex mesh: the Profiler's pair normals, pair
frequencies and vertex frames, 0.84-1.20 s one after the other, 0.61-0.89 s at once).  Each computation
does the same arithmetic on the same arrays as it would alone, so its results are the same bit for bit.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from ._forked import worker_count


def concurrently(*calls: Callable[[], object]) -> list:
    """``[call() for call in calls]``, the calls running at once in threads (one after the other where this
    process may use one CPU, :func:`jnd._forked.worker_count`).  The first exception raised, in the order of
    ``calls``, is raised here once every call has ended."""
    if len(calls) <= 1 or worker_count() <= 1:
        return [call() for call in calls]
    results: list = [None] * len(calls)
    errors: list = [None] * len(calls)

    def run(i: int) -> None:
        try:
            results[i] = calls[i]()
        except BaseException as exc:  # re-raised in the caller's thread below
            errors[i] = exc

    threads = [threading.Thread(target=run, args=(i,), daemon=True) for i in range(1, len(calls))]
    for t in threads:
        t.start()
    run(0)
    for t in threads:
        t.join()
    for exc in errors:
        if exc is not None:
            raise exc
    return results
