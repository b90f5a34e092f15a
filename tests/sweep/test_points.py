"""Grid and sample point sets: counts, values, order, bounds, determinism for a seed, the
stratification that defines a Latin hypercube and a base-2 Sobol net, and the CLI's parsing
of NAME=START:STOP:N and NAME=LO:HI (SPICE numbers) with clean errors."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from circsim.commands import sweep as cmd
from circsim.errors import UsageError
from circsim.sweep import grid_points, linspace_axis, plan, sample_points


def test_grid_is_the_cartesian_product_first_axis_slowest():
    axes = cmd.parse_grid(["R=1k:2.2k:3", "c=1u:2u:2"])
    assert axes == {"R": [1000.0, 1600.0, 2200.0], "c": [1e-6, 2e-6]}
    pts = grid_points(axes)
    assert len(pts) == 6
    assert [p["R"] for p in pts] == [1000.0, 1000.0, 1600.0, 1600.0, 2200.0, 2200.0]
    assert [p["c"] for p in pts] == [1e-6, 2e-6] * 3
    assert len({(p["R"], p["c"]) for p in pts}) == 6


def test_grid_axis_endpoints_and_single_point():
    assert linspace_axis(-1.0, 1.0, 5) == [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert linspace_axis(3.0, 7.0, 1) == [3.0]
    assert cmd.parse_grid(["X=10m:30m:3"])["X"] == pytest.approx([0.01, 0.02, 0.03])


@pytest.mark.parametrize("method", ["sobol", "lhs"])
def test_sample_count_bounds_and_determinism(method):
    bounds = {"EMAX": (1.0, 3.0), "R": (0.5, 1.5), "HR": (60.0, 100.0)}
    a = sample_points(bounds, 64, method, seed=7)
    b = sample_points(bounds, 64, method, seed=7)
    c = sample_points(bounds, 64, method, seed=8)
    assert len(a) == 64 and a == b and a != c
    arr = np.array([[p[k] for k in bounds] for p in a])
    lo = np.array([v[0] for v in bounds.values()])
    hi = np.array([v[1] for v in bounds.values()])
    assert np.all(arr >= lo) and np.all(arr <= hi)
    assert len({tuple(r) for r in arr}) == 64


@pytest.mark.parametrize("method", ["sobol", "lhs"])
def test_sample_is_stratified_in_every_dimension(method):
    # A Latin hypercube has exactly one point in each of the n slices of each axis; so does
    # each 1-D projection of a (scrambled) Sobol net of 2^m points.
    n = 32
    bounds = {"A": (0.0, 1.0), "B": (-2.0, 2.0)}
    pts = sample_points(bounds, n, method, seed=3)
    for k, (lo, hi) in bounds.items():
        u = (np.array([p[k] for p in pts]) - lo) / (hi - lo)
        cells = np.floor(u * n).astype(int)
        assert sorted(cells) == list(range(n)), k


def test_run_ids_are_the_plan_order():
    runs = plan(sample_points({"A": (0.0, 1.0)}, 5, "lhs", 1))
    assert [r.run for r in runs] == [1, 2, 3, 4, 5]
    again = plan(sample_points({"A": (0.0, 1.0)}, 5, "lhs", 1))
    assert runs == again


def _args(**kw):
    base = dict(grid=[], sample=[], n=None, method=None, seed=None)
    return argparse.Namespace(**{**base, **kw})


def test_points_from_cli_arguments_with_default_seed():
    pts = cmd.points(_args(sample=["A=0:1", "B=1k:2k"], n=8))
    assert pts == sample_points({"A": (0.0, 1.0), "B": (1000.0, 2000.0)}, 8, "sobol", 0)
    assert len(cmd.points(_args(grid=["A=0:1:4"]))) == 4


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(grid=["R=1:2"]), "NAME=START:STOP:N"),
        (dict(grid=["R=1:2:x"]), "whole number"),
        (dict(grid=["R=1:2:0"]), "at least 1 point"),
        (dict(grid=["R=a:2:3"]), "not a number"),
        (dict(grid=["1R=1:2:3"]), "NAME="),
        (dict(grid=["R=1:2:2", "r=1:2:2"]), "given twice"),
        (dict(grid=["R=1:2:2"], sample=["C=1:2"], n=4), "either --grid"),
        (dict(), "either --grid"),
        (dict(grid=["R=1:2:2"], n=4), "--n applies to --sample"),
        (dict(sample=["R=1:2"]), "needs --n"),
        (dict(sample=["R=1"], n=4), "NAME=LO:HI"),
        (dict(sample=["R=2:1"], n=4), "LO must be below HI"),
        (dict(sample=["R=1:2"], n=0), "at least 1"),
        (dict(sample=["R=1:2"], n=4, seed=-1), "--seed must be 0 or more"),
    ],
)
def test_bad_point_specs_are_usage_errors(kw, message):
    with pytest.raises(UsageError, match=message):
        cmd.points(_args(**kw))
