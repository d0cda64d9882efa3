"""solver.worker: one call in a second process, with the serial call as the fallback."""

import os
import sys
import time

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


def _pids_and_squares(n, fail_at=None):
    for x in range(n):
        if x == fail_at:
            raise ValueError(f"bad value {x} in the worker")
        yield os.getpid(), x * x


def _dies_after_two(n):
    for x in range(n):
        if x == 2 and os.getpid() != PARENT:
            os._exit(3)
        yield os.getpid(), x * x


def _big_items(n, marker=None):
    import numpy as np

    for x in range(n):
        yield np.full((200_000, 3), float(x))  # 4.8 MB each: far more than a pipe holds
    if marker is not None:
        open(marker, "w").close()  # every item made


def test_a_generator_runs_in_another_process_and_its_items_come_in_order():
    got = list(worker.results(worker.start_iter(_pids_and_squares, 5)))
    assert [v for _, v in got] == [0, 1, 4, 9, 16] and all(pid != PARENT for pid, _ in got)


def test_a_generator_in_the_worker_does_not_wait_for_its_caller(tmp_path):
    # the worker makes every item while the caller reads none (a thread of its own sends them)
    marker = tmp_path / "made"
    job = worker.start_iter(_big_items, 4, str(marker))
    for _ in range(600):
        if marker.exists():
            break
        time.sleep(0.05)
    assert marker.exists() and not job.done()  # all made, the first still being sent
    assert [float(a[0, 0]) for a in worker.results(job)] == [0.0, 1.0, 2.0, 3.0]
    assert job.done()


def test_an_error_in_the_generator_reaches_the_caller_after_its_items():
    got = []
    with pytest.raises(ValueError, match="bad value 3 in the worker"):
        for item in worker.results(worker.start_iter(_pids_and_squares, 5, 3)):
            got.append(item[1])
    assert got == [0, 1, 4]


def test_a_dead_generator_worker_is_replaced_by_the_rest_made_here():
    got = list(worker.results(worker.start_iter(_dies_after_two, 5)))
    assert [v for _, v in got] == [0, 1, 4, 9, 16]
    assert got[2][0] == PARENT  # made here (the items the worker made may have died with it)


def test_results_abandoned_end_the_worker():
    job = worker.start_iter(_big_items, 50)
    items = worker.results(job)
    next(items)
    items.close()
    assert job.done()
    with pytest.raises(ValueError, match="no job"):
        next(worker.results(None))
