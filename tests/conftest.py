"""The firmware path (interpreted or compiled: simhost/firmware_path.py) is chosen before any
test module imports firmware, as in every host. Also the Dask processes' fixtures
(tests/dask_processes.py) that tests/test_cluster.py and tests/test_train_parallel.py share."""

import pytest

import simhost  # noqa: F401
from tests.dask_processes import DaskProcesses, old_numpy_env


@pytest.fixture
def processes(tmp_path):
    """A fresh `dask scheduler` without workers; the test starts (and may kill) its own."""
    c = DaskProcesses(tmp_path)
    yield c
    c.close()


@pytest.fixture(scope="session")
def old_worker(tmp_path_factory):
    """A `dask scheduler` with one worker, "old", whose environment reports numpy 0.0.1: started
    once for every test that needs a worker to be refused (it runs no task, so it stays as it was)."""
    tmp = tmp_path_factory.mktemp("old-worker")
    c = DaskProcesses(tmp)
    try:
        c.worker("old", old_numpy_env(tmp))
        c.wait_for(1)
        yield c
    finally:
        c.close()
