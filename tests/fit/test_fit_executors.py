"""A fit's Jacobian and a sensitivity study's runs on the sweep's executors: serially, on
local worker processes and on a Dask cluster they give the same result (to 1e-9: a worker
may pivot in another order; docs/design.md), so the work function and the Problem it is
sent with travel."""

from __future__ import annotations

import numpy as np
import pytest
from test_fit_closed_form import DIVIDER

import circsim

FREE = {"R1": (100, 10e3), "R2": (100, 10e3)}
TARGETS = {"vout": (2.5, 0.01), "iin": (-2.5e-3, 1e-5)}


@pytest.fixture
def divider(tmp_path):
    path = tmp_path / "divider.cir"
    path.write_text(DIVIDER)
    return path


def _same(a, b):
    assert list(a.parameters) == list(b.parameters)
    for k in a.parameters:
        assert a.parameters[k] == pytest.approx(b.parameters[k], rel=1e-9), k
    assert np.allclose(a.covariance, b.covariance, rtol=1e-6)


def test_fit_on_local_workers_and_dask(divider):
    serial = circsim.fit(divider, FREE, TARGETS)
    assert serial.parameters["r1"] == pytest.approx(3e3, rel=1e-6)
    _same(circsim.fit(divider, FREE, TARGETS, workers=2), serial)
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        pytest.skip("distributed is not installed (pip install 'circsim[dask]')")
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=":0",
    ) as cluster, Client(cluster) as client:  # fmt: skip
        _same(circsim.fit(divider, FREE, TARGETS, client=client), serial)


def test_sensitivity_on_local_workers(divider):
    args = (divider, {"R1": (500, 2e3), "R2": (1e3, 5e3)}, ["vout"])
    serial = circsim.sensitivity(*args, n=8)
    pooled = circsim.sensitivity(*args, n=8, workers=2)
    assert np.allclose(pooled.local, serial.local, rtol=1e-9)
    assert np.allclose(pooled.first_order, serial.first_order, rtol=1e-6, atol=1e-9)
