"""The whole suite: BLAS pinned to one thread (the method runs on one core; on two shared cores a
threaded BLAS only oversubscribes them: the FITC restart test took 94 s threaded, 3.5 s pinned)."""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported; child processes inherit it

from threadpoolctl import threadpool_limits  # noqa: E402

threadpool_limits(1)  # in case numpy was imported before this file (a plugin)


def pytest_collection_modifyitems(items):
    """A flight on a simulator is slow: `pytest -m "not slow"` leaves out every sitl and ardupilot test."""
    import pytest

    for item in items:
        if item.get_closest_marker("sitl") or item.get_closest_marker("ardupilot"):
            item.add_marker(pytest.mark.slow)
