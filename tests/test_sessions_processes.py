"""experiments.workers.run_in_processes, the worker processes of a simulated panel: results in job order,
a worker's error raised in the caller, and a worker that dies without a result an error, not a wait
(``multiprocessing.Pool`` replaces such a worker and waits for ever for the task it lost)."""

from __future__ import annotations

import os
import time

import pytest

from experiments.workers import run_in_processes


def _square(x):
    return x * x


def _fail(x):
    raise ValueError(f"job {x} failed")


def _die_first(x):
    if x == 0:
        os._exit(3)  # as a killed or out-of-memory worker: no result, no exception
    time.sleep(0.2)
    return x


def _slow_first(x):
    time.sleep(0.3 * x)  # the first job given ends last
    return x * x


def test_results_come_back_in_job_order():
    assert run_in_processes(_square, [3, 1, 2]) == [9, 1, 4]
    # in submission order even when they finish in the opposite one (a review: trivial jobs end in the order they start)
    assert run_in_processes(_slow_first, [2, 1, 0]) == [4, 1, 0]


def test_a_worker_error_is_raised_in_the_caller():
    with pytest.raises(ValueError, match="job 2 failed"):
        run_in_processes(_fail, [2])


def test_a_worker_that_dies_is_an_error_not_a_wait():
    with pytest.raises(RuntimeError, match=r"simulation worker 1 of 2 stopped without a result \(exit code 3\)"):
        run_in_processes(_die_first, [0, 1])
