"""The lanes of an ahead-of-time compiled loop (:mod:`jnd._aot`) shared out among forked processes.

Code compiled by ``numba.pycc`` holds the GIL and starts no threads, so the two cores of this project's
machine are used by forking: a forked worker sees the parent's arrays as they are (copy-on-write, nothing
copied as it only reads them), and the loop's outputs and its ``taken`` flags (:func:`jnd._numba.lane_walk`)
live in shared anonymous memory (:func:`shared_empty`), so that every worker's writes are the parent's
results.  The parent runs lane 0 itself and workers ``1 .. n-1`` run theirs; every item is computed on
its own with the same arithmetic whoever takes it, so the results equal a serial run's bit for bit.

A worker that fails (an exception, a signal) exits with a non-zero status; the parent then computes
everything again on its own (the same results, or the same exception raised where it can be read).  On
Ctrl-C the workers die with the parent (they restore the default SIGINT action); a parent interrupted
otherwise kills them before it returns.  Forking costs 1-4 ms per worker (page tables of a 150-600 MiB
process, measured).  Where there is no ``os.fork`` (not Linux or macOS) the lanes run one after the other.
"""

from __future__ import annotations

import mmap
import os
import signal

import numpy as np


def worker_count() -> int:
    """Processes (or numba threads) a parallel loop uses: numba's thread count when numba is loaded (so that
    ``numba.set_num_threads`` applies to both), else ``NUMBA_NUM_THREADS`` or the number of CPUs, as numba's."""
    import sys

    numba = sys.modules.get("numba")
    if numba is not None and hasattr(numba, "get_num_threads"):
        return int(numba.get_num_threads())
    env = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return max(os.cpu_count() or 1, 1)


def shared_empty(n: int, dtype) -> np.ndarray:
    """A (n,) array in anonymous shared memory (zero-filled), written by forked workers and read by the parent."""
    dtype = np.dtype(dtype)
    buffer = mmap.mmap(-1, max(n * dtype.itemsize, 1))
    return np.frombuffer(buffer, dtype=dtype, count=n)


def run_lanes(fn, n_workers: int, args: tuple, *, reset=None) -> None:
    """``fn(w, n_workers, *args)`` for every worker ``w`` in ``range(n_workers)``: ``w = 0`` in this process,
    the others in forked ones, all at once; returns when every one is done.

    ``reset()`` (optional) is called before this process computes everything on its own after a worker
    failed (it clears the ``taken`` flags).
    """
    if n_workers <= 1 or not hasattr(os, "fork"):
        fn(0, 1, *args)
        return
    pids = []
    done = False
    try:
        for w in range(1, n_workers):
            pid = os.fork()
            if pid == 0:  # the worker: its lanes, then out without running the parent's exit handlers
                status = 1
                try:
                    signal.signal(signal.SIGINT, signal.SIG_DFL)
                    fn(w, n_workers, *args)
                    status = 0
                finally:
                    os._exit(status)
            pids.append(pid)
        fn(0, n_workers, *args)
        failed = False
        while pids:
            _, status = os.waitpid(pids[0], 0)
            pids.pop(0)
            failed |= status != 0
        done = True
    finally:
        if not done:
            for pid in pids:
                try:
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                except (ProcessLookupError, ChildProcessError):
                    pass
    if failed:
        if reset is not None:
            reset()
        fn(0, 1, *args)
