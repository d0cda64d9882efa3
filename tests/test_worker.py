"""solver.worker: one call in a second process, with the serial call as the fallback."""

import os
import sys

import pytest

from solver import worker

PARENT = os.getpid()

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forks a worker (Linux)")


def _pid_and_square(x):
    return os.getpid(), x * x


def _fails(x):
    raise ValueError(f"bad value {x} in the worker")


def _dies_in_the_worker(x):
    if os.getpid() != PARENT:
        os._exit(3)
    return "computed here"


def test_the_call_runs_in_another_process():
    job = worker.start(_pid_and_square, 7)
    assert job is not None
    pid, value = worker.finish(job)
    assert value == 49 and pid != PARENT


def test_an_error_in_the_worker_reaches_the_caller():
    with pytest.raises(ValueError, match="bad value 3 in the worker"):
        worker.finish(worker.start(_fails, 3))


def test_a_dead_worker_is_replaced_by_the_call_here():
    assert worker.finish(worker.start(_dies_in_the_worker, 0)) == "computed here"


def test_close_tolerates_no_job_and_ends_a_running_one():
    worker.close(None)
    job = worker.start(_pid_and_square, 2)
    worker.close(job)
    assert job.done()
