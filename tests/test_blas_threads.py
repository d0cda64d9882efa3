"""solver.blas_threads: one BLAS thread inside the block for numpy's and scipy's BLAS (the
dual's), and the counts restored after it."""

import pytest

from solver.blas_threads import single_blas_thread


def test_one_blas_thread_inside_and_restored_after():
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401

    def counts():  # numpy's and scipy's BLAS, the ones the dual's products and factors use
        return {i["filepath"]: i["num_threads"] for i in threadpoolctl.threadpool_info()
                if i["user_api"] == "blas" and ("numpy" in i["filepath"] or "scipy" in i["filepath"])}

    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):  # (test workers run with one)
        before = counts()
        assert before and set(before.values()) == {2}
        for _ in range(2):  # the controller is made once and reused
            with single_blas_thread():
                assert set(counts().values()) == {1}
            assert counts() == before
