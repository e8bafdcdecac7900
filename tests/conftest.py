"""The whole suite: BLAS pinned to one thread (the method runs on one core; on two shared cores a
threaded BLAS only oversubscribes them: the FITC restart test took 94 s threaded, 3.5 s pinned)."""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported; child processes inherit it

from threadpoolctl import threadpool_limits  # noqa: E402

threadpool_limits(1)  # in case numpy was imported before this file (a plugin)


# the files whose tests are spread over the workers one by one (each worker that takes one of them
# builds the file's module fixtures for itself): independent flights, more than a worker's share
SPREAD_FILES = {"tests/sitl/test_companion.py", "tests/ardupilot/test_rectangle.py"}


def pytest_collection_modifyitems(config, items):
    """A flight on a simulator is slow: `pytest -m "not slow"` leaves out every sitl and ardupilot test.
    With pytest-xdist (`-n 2 --dist loadgroup`, pyproject's addopts) a file's tests run on one worker,
    so that its module fixtures (a collection, a trained model) are built once, except SPREAD_FILES."""
    import pytest

    root = config.rootpath
    for item in items:
        if item.get_closest_marker("sitl") or item.get_closest_marker("ardupilot"):
            item.add_marker(pytest.mark.slow)
        path = item.path.relative_to(root).as_posix()
        if path not in SPREAD_FILES:
            item.add_marker(pytest.mark.xdist_group(path))
