"""Worker processes for work split by the caller (the simulated panel of :func:`experiments.session.simulate_panel`)."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from multiprocessing.connection import wait

#: Seconds an interrupted worker gets to unwind (so that its session can record the interruption) before it is terminated.
WORKER_GRACE_S = 5.0


def _process_main(target, job, conn) -> None:
    """A worker process of :func:`run_in_processes`: ``(True, result)`` or ``(False, exception)`` to the parent."""
    try:
        reply = (True, target(job))
    except BaseException as exc:  # KeyboardInterrupt too: the parent decides
        reply = (False, exc)
    try:
        conn.send(reply)
    except Exception as exc:  # an unpicklable result or exception: say so rather than die silently
        conn.send((False, RuntimeError(f"{type(exc).__name__}: {exc} (sending {type(reply[1]).__name__})")))
    conn.close()


def run_in_processes(target, jobs: list) -> list:
    """``[target(job) for job in jobs]``, each job in its own spawned process; results in job order.

    Leaving early, by a worker's error (raised here) or an interrupt of the caller (Ctrl-C, or
    SIGTERM through the CLI), sends SIGINT to every worker still running, terminates any still
    running ``WORKER_GRACE_S`` later, and joins them all: nothing outlives the caller.  A worker that
    exits without a result (killed, out of memory) is an error, not a wait.  Plain processes with one
    pipe each, because ``ProcessPoolExecutor`` lets a running worker finish its whole share and
    ``multiprocessing.Pool`` waits for ever for the task of a worker that was killed.

    "spawn": a forked child would inherit the parent's EGL/GL state, which Mesa does not support (a
    spawned worker imports the parent's ``__main__`` module: run from a script or module, not stdin).
    """
    ctx = multiprocessing.get_context("spawn")
    procs, conns = [], []
    done = False
    try:
        for job in jobs:
            receive, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_process_main, args=(target, job, send), daemon=True)
            procs.append(proc)  # before start(): an interrupt inside it still reaches the cleanup below
            conns.append(receive)
            proc.start()
            send.close()  # the child holds the only writing end: a dead child reads as EOF
        results: list = [None] * len(jobs)
        pending = set(range(len(jobs)))
        while pending:
            ready = set(wait([conns[k] for k in pending] + [procs[k].sentinel for k in pending]))
            for k in sorted(pending):
                if conns[k] not in ready and procs[k].sentinel not in ready:
                    continue
                try:
                    ok, value = conns[k].recv()
                except EOFError:
                    procs[k].join()
                    raise RuntimeError(f"simulation worker {k + 1} of {len(jobs)} stopped without a result "
                                       f"(exit code {procs[k].exitcode})") from None
                if not ok:
                    raise value
                results[k] = value
                pending.discard(k)
        done = True
        return results
    finally:
        started = [proc for proc in procs if proc.pid is not None]
        if not done:
            # Interrupt the workers still running as Ctrl-C does (so that their sessions can record it;
            # both ends resume); terminate any that has not stopped after WORKER_GRACE_S.
            alive = [proc for proc in started if proc.is_alive()]
            for proc in alive:
                try:
                    os.kill(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + WORKER_GRACE_S
            for proc in alive:
                proc.join(max(0.0, deadline - time.monotonic()))
            for proc in started:
                if proc.is_alive():
                    proc.terminate()
        for proc in started:
            proc.join()
        for conn in conns:
            conn.close()
