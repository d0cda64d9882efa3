"""The test session's setup and shared fixtures (the plain helpers are in ``helpers.py``)."""

import atexit
import os
import shutil
import tempfile

import pytest

# Blender as a module keeps preferences, extension repositories and the wheels of enabled
# extensions under the user's config folder; give the test session its own, before any
# test imports bpy, so tests never write into (or load packages from) the real one.
_BLENDER_USER = tempfile.mkdtemp(prefix="lcd-tests-blender-user-")
os.environ["BLENDER_USER_RESOURCES"] = _BLENDER_USER
atexit.register(shutil.rmtree, _BLENDER_USER, ignore_errors=True)

# Under pytest-xdist (make test) every core runs a test process: one BLAS thread each, set
# before numpy loads, instead of two per process contending for the same two cores.
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from helpers import disk_mesh, require_data  # noqa: E402  (after the environment is set)


@pytest.fixture
def data_dir():
    """../shared/data, or skip."""
    return require_data()


@pytest.fixture
def small_disk():
    """A 4-ring planar hexagonal disk (61 vertices, 96 faces): (V, F)."""
    return disk_mesh(4)
