"""Suite-wide test settings.

Each test session compiles into a kernel cache of its own (unless CIRCSIM_CACHE_DIR is set
already): what a test computes must not depend on the libraries and sparse plans earlier
runs left in ~/.cache/circsim. A plan cache there once hid a bug that an empty one showed.

The suite runs on every core (pytest-xdist, `-n auto` in pyproject.toml). A test marked
`realtime` (pacing, lateness: it needs the machine to itself) runs while no other test
does: every test holds a shared lock, a realtime test an exclusive one, with a gate in
front so that a waiting realtime test is not starved by the other workers' next tests.

Under CI (the `CI` environment variable, set by the CI runner) hypothesis runs
derandomized: the same examples on every run, so a submission's verdict does not depend on
which random cases one run happened to draw. Locally it explores new examples as usual and
remembers failures in .hypothesis/.
"""

# first: circsim.cli sets the BLAS thread count to 1 before numpy loads (its comment says
# why); under xdist on two loaded cores OpenBLAS's threads made one test take > 15 min
import circsim.cli  # noqa: F401, I001

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

if not os.environ.get("CIRCSIM_CACHE_DIR"):
    _cache = tempfile.mkdtemp(prefix="circsim-test-kernels-")
    os.environ["CIRCSIM_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, True)

# Set in the controlling process before the workers start, so all of them share it.
if not os.environ.get("CIRCSIM_TEST_LOCKS"):
    _locks = tempfile.mkdtemp(prefix="circsim-test-locks-")
    os.environ["CIRCSIM_TEST_LOCKS"] = _locks
    atexit.register(shutil.rmtree, _locks, True)


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "realtime: needs the machine to itself (pacing, lateness); under "
        "pytest-xdist it runs while no other test runs",
    )


@pytest.fixture(autouse=True)
def _exclusive_when_realtime(request):
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no parallel workers to fear
        yield
        return
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield
        return
    root = Path(os.environ["CIRCSIM_TEST_LOCKS"])
    realtime = request.node.get_closest_marker("realtime") is not None
    with open(root / "gate", "a") as gate, open(root / "run", "a") as run:
        if realtime:
            fcntl.flock(gate, fcntl.LOCK_EX)  # no new test starts ...
            fcntl.flock(run, fcntl.LOCK_EX)  # ... and the running ones have finished
        else:
            fcntl.flock(gate, fcntl.LOCK_SH)
            fcntl.flock(run, fcntl.LOCK_SH)
            fcntl.flock(gate, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(run, fcntl.LOCK_UN)
            if realtime:
                fcntl.flock(gate, fcntl.LOCK_UN)
