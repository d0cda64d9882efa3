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


_NUMPY_BLAS_THREADS = """
import os, sys
from solver.entry import one_blas_thread_by_default
one_blas_thread_by_default(os.environ)
import numpy, threadpoolctl
print(sorted({i["num_threads"] for i in threadpoolctl.threadpool_info()
              if i["user_api"] == "blas" and "numpy" in i["filepath"]}))
"""


@pytest.mark.parametrize("preset, expected", [(None, "[1]"), ("2", "[2]")])
def test_the_command_starts_numpy_with_one_blas_thread_unless_the_user_chose(preset, expected):
    pytest.importorskip("threadpoolctl")
    import os
    import subprocess
    import sys
    from pathlib import Path

    from solver.entry import BLAS_THREAD_VARIABLES

    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    out = subprocess.run([sys.executable, "-c", _NUMPY_BLAS_THREADS], env=env, check=True,
                         capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == expected
