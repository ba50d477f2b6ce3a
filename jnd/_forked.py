"""The lanes of an ahead-of-time compiled loop (:mod:`jnd._aot`) shared out among forked processes.

Code compiled by ``numba.pycc`` holds the GIL and starts no threads, so the two cores of this project's
machine are used by forking: a forked worker sees the parent's arrays as they are (copy-on-write, nothing
copied as it only reads them), and the loop's outputs and its ``taken`` flags (:func:`jnd._numba.lane_walk`)
live in shared anonymous memory (:func:`shared_empty`), so that every worker's writes are the parent's
results.  The parent runs lane 0 itself and workers ``1 .. n-1`` run theirs; every item is computed on
its own with the same arithmetic whoever takes it, so the results equal a serial run's bit for bit.

A worker that fails (an exception, a signal) does not set its ``done`` flag; the parent then computes
everything again on its own (the same results, or the same exception raised where it can be read).  A
worker that cannot be forked (a process limit) has its lanes run by the parent.  Workers die on Ctrl-C and
SIGTERM where the parent would stop (:func:`_worker_signals`) and with the parent (Linux's parent-death
signal); a parent interrupted otherwise kills and reaps them before it returns.
Forking costs 1-4 ms per worker (page tables of a 150-600 MiB process, measured).  Where there is no
``os.fork`` (not Linux or macOS) the lanes run one after the other.
"""

from __future__ import annotations

import mmap
import os
import signal
import sys

import numpy as np


def worker_count() -> int:
    """Processes (or numba threads) a parallel loop uses: numba's thread count when numba is loaded (so that
    ``numba.set_num_threads`` applies to both), else ``NUMBA_NUM_THREADS`` or the CPUs this process may run
    on, as numba's own default (``os.sched_getaffinity``: a container's or ``taskset``'s share)."""
    numba = sys.modules.get("numba")
    if numba is not None and hasattr(numba, "get_num_threads"):
        return int(numba.get_num_threads())
    env = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    if hasattr(os, "sched_getaffinity"):
        return max(len(os.sched_getaffinity(0)), 1)
    return max(os.cpu_count() or 1, 1)


def lane_count(n_workers: int) -> int:
    """Lanes of :func:`jnd._numba.lane_walk` for ``n_workers`` threads or processes: two per pair of workers (a
    lone last worker gets a pair to itself)."""
    return 2 * ((int(n_workers) + 1) // 2)


def shared_empty(n: int, dtype) -> np.ndarray:
    """A (n,) array in anonymous shared memory (zero-filled), written by forked workers and read by the parent.
    (Copy what a caller keeps: a process the caller forks later would share it too.)"""
    dtype = np.dtype(dtype)
    buffer = mmap.mmap(-1, max(n * dtype.itemsize, 1))
    return np.frombuffer(buffer, dtype=dtype, count=n)


_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _worker_signals() -> None:
    """In a worker: die at once on Ctrl-C where the parent has Python's own handler (it stops), and on SIGTERM
    unless the parent ignores it (jndlab's handler stops too); otherwise ignore them (the parent decides, and
    kills the workers if it stops).  And die with the parent (Linux: PR_SET_PDEATHSIG)."""
    interrupt = signal.getsignal(signal.SIGINT)
    stops = interrupt is signal.default_int_handler or interrupt == signal.SIG_DFL
    signal.signal(signal.SIGINT, signal.SIG_DFL if stops else signal.SIG_IGN)
    if signal.getsignal(signal.SIGTERM) != signal.SIG_IGN:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass


def run_lanes(fn, n_workers: int, args: tuple, *, reset=None) -> None:
    """``fn(w, n_workers, *args)`` for every worker ``w`` in ``range(n_workers)``: ``w = 0`` in this process,
    the others in forked ones, all at once; returns when every one is done.

    A worker that cannot be forked (no ``os.fork``, a process limit, no memory) has its lanes run here after
    this process's own; one that does not report success (an exception, a signal, its status reaped by someone
    else) makes this process compute everything again on its own, after ``reset()`` (optional: it clears the
    ``taken`` flags).  Interrupted (Ctrl-C, an exception), this process kills and reaps its workers first.
    """
    if n_workers <= 1 or not hasattr(os, "fork"):
        fn(0, 1, *args)
        return
    done = shared_empty(n_workers, np.bool_)
    parent = os.getpid()
    pids = {}
    finished = False
    try:
        for w in range(1, n_workers):
            blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)  # no interrupt between fork and record
            try:
                pid = os.fork()
            except OSError:
                signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
                break  # its lanes, and the rest's, run here below
            if pid == 0:  # the worker: its lanes, then out without running the parent's exit handlers
                status = 1
                try:
                    _worker_signals()
                    signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
                    if os.getppid() == parent:
                        fn(w, n_workers, *args)
                        done[w] = True
                        status = 0
                finally:
                    os._exit(status)
            pids[w] = pid
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        fn(0, n_workers, *args)
        done[0] = True
        for w in range(1, n_workers):
            if w not in pids:  # never forked: its lanes here
                fn(w, n_workers, *args)
                done[w] = True
        for w, pid in list(pids.items()):
            try:
                os.waitpid(pid, 0)
            except ChildProcessError:  # reaped already (SIGCHLD ignored): the flag says how it ended
                pass
            del pids[w]
        finished = True
    finally:
        if not finished:
            for pid in pids.values():
                try:
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                except (ProcessLookupError, ChildProcessError):
                    pass
    if not done.all():
        if reset is not None:
            reset()
        fn(0, 1, *args)
