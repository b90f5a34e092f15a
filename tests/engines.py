"""Run a test directory under both engines: the Python reference and the compiled kernel.

A conftest imports `both_engines` so that every test of its directory runs twice, with
CIRCSIM_ENGINE=python and with CIRCSIM_ENGINE=auto (the compiled kernel wherever it handles
the circuit, the Python engine elsewhere; tests/fast checks which one ran). Module-scoped,
so hypothesis tests can use it.
"""

import os

import pytest


@pytest.fixture(params=["python", "auto"], scope="module", autouse=True)
def both_engines(request):
    old = os.environ.get("CIRCSIM_ENGINE")
    os.environ["CIRCSIM_ENGINE"] = request.param
    yield request.param
    if old is None:
        os.environ.pop("CIRCSIM_ENGINE", None)
    else:
        os.environ["CIRCSIM_ENGINE"] = old
