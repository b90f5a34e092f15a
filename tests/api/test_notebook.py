"""Result in Python and notebooks (issue 18): a stepped result's DataFrame holds every run in
the long format the CSV writer uses (and agrees with it), `run=k` picks one; `to_xarray` puts
runs on a dimension with the stepped parameters as coordinates; `repr` is one line and
`_repr_html_` a table; `circsim.Result` is exported, `python -m circsim` runs the CLI and
`help(circsim.simulate)` documents its arguments."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import circsim
from circsim.results.readers import read

STEPPED = """RC stepped
V1 in 0 PULSE(0 1 0 1u 1u 1 2)
R1 in out {RVAL}
C1 out 0 1u
.PARAM RVAL=1k
.STEP PARAM RVAL LIST 1k 2k 4k
.TRAN 10u 3m
.END
"""

INTERP = STEPPED.replace(".END", ".OPTIONS INTERP\n.END")


@pytest.fixture(scope="module")
def stepped():
    return circsim.simulate(STEPPED)


def test_dataframe_of_a_stepped_result_holds_every_run(stepped, tmp_path):
    pytest.importorskip("pandas", reason="pandas (optional) is not installed")
    df = stepped.to_dataframe()
    assert list(df.columns[:3]) == ["run", "rval", "time"]
    assert sorted(set(df["run"])) == [1, 2, 3]
    assert len(df) == sum(len(r.time) for r in stepped.runs)
    for i, r in enumerate(stepped.runs, start=1):
        part = df[df["run"] == i]
        np.testing.assert_array_equal(part["V(out)"].to_numpy(), r["V(out)"])
        assert set(part["rval"]) == {r.params["rval"]}
    # the same table the CSV writer writes
    stepped.to_csv(tmp_path / "s.csv")
    back = read(tmp_path / "s.csv")
    np.testing.assert_array_equal(back.runs[2]["V(out)"], df[df["run"] == 3]["V(out)"])


def test_dataframe_of_one_run(stepped):
    pytest.importorskip("pandas", reason="pandas (optional) is not installed")
    one = stepped.to_dataframe(run=1)
    assert list(one.columns[:1]) == ["time"] and "run" not in one.columns
    np.testing.assert_array_equal(one["V(out)"].to_numpy(), stepped.runs[1]["V(out)"])
    with pytest.raises(IndexError, match="runs 0..2"):
        stepped.run(3)


def test_xarray_runs_share_a_dimension():
    pytest.importorskip("xarray", reason="xarray (optional) is not installed")
    r = circsim.simulate(INTERP)
    ds = r.to_xarray()
    assert ds["V(out)"].dims == ("run", "time")
    np.testing.assert_array_equal(ds["rval"].values, [1e3, 2e3, 4e3])
    np.testing.assert_array_equal(ds["V(out)"].sel(run=2).values, r.runs[2]["V(out)"])


def test_xarray_of_different_time_points_is_not_interpolated_unasked(stepped):
    pytest.importorskip("xarray", reason="xarray (optional) is not installed")
    ds = stepped.to_xarray()
    assert ds["V(out)"].dims == ("run", "point")
    n = len(stepped.runs[0].time)
    np.testing.assert_array_equal(ds["time"].values[0, :n], stepped.runs[0].time)
    grid = np.linspace(0, 3e-3, 31)
    on_grid = stepped.to_xarray(grid=grid)
    expect = np.interp(grid, stepped.runs[1].time, stepped.runs[1]["V(out)"])
    np.testing.assert_allclose(on_grid["V(out)"].sel(run=1).values, expect, rtol=0, atol=0)


def test_repr_is_one_line_and_html_a_table(stepped):
    text = repr(stepped)
    assert "\n" not in text and "3 runs" in text and "signals" in text
    html = stepped._repr_html_()
    assert html.startswith("<table>") and html.count("<tr>") == len(stepped.signals) + 1
    assert "V(out)" in html


def test_exports_and_module_entry_point():
    assert circsim.Result.__name__ == "Result" and "Result" in circsim.__all__
    doc = circsim.simulate.__doc__
    for arg in ("source", "sinks", "outputs", "progress", "params", "Returns", "Raises"):
        assert arg in doc, arg
    out = subprocess.run(
        [sys.executable, "-m", "circsim", "--version"], capture_output=True, text=True
    )
    assert out.returncode == 0 and circsim.__version__ in out.stdout + out.stderr


def test_public_api_is_typed_and_ships_py_typed():
    # PEP 561: the marker in the package and in its package data (so a wheel carries it)
    import inspect
    import tomllib
    from importlib.resources import files
    from pathlib import Path

    assert files("circsim").joinpath("py.typed").is_file()
    pyproject = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())
    assert "py.typed" in pyproject["tool"]["setuptools"]["package-data"]["circsim"]
    assert ">>>" in circsim.simulate.__doc__  # help(circsim.simulate) has an example
    untyped = []
    public = [getattr(circsim, n) for n in circsim.__all__]
    functions = [f for f in public if inspect.isfunction(f)]
    functions += [
        f
        for name, f in inspect.getmembers(circsim.Result, inspect.isfunction)
        if not name.startswith("_")
    ]
    for f in functions:
        sig = inspect.signature(f)
        for name, p in sig.parameters.items():
            if name != "self" and p.annotation is inspect.Parameter.empty:
                untyped.append(f"{f.__qualname__}({name})")
        if sig.return_annotation is inspect.Signature.empty:
            untyped.append(f"{f.__qualname__} -> ?")
    assert not untyped, untyped
