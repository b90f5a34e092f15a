"""The example study in examples/ runs end to end (on a one-beat cut of the heart model) and
writes what it promises: CSV and raw files our reader reads back, and two PNG figures."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from api_helpers import heart_copy

from circsim.results.readers import read

pytest.importorskip("matplotlib", reason="matplotlib (the plot extra) is not installed")

ROOT = Path(__file__).resolve().parents[2]


def _load_example():
    spec = importlib.util.spec_from_file_location(
        "resistance_study", ROOT / "examples" / "resistance_study.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_resistance_study_runs(tmp_path, capsys):
    net = heart_copy(tmp_path, 0.8)
    files = _load_example().main(net, tmp_path / "out")
    for key in ("overview", "compare"):
        assert files[key].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    csv, raw = read(files["csv"]), read(files["raw"])
    np.testing.assert_allclose(raw["V(ao)"], csv["V(ao)"], rtol=1e-14)
    lines = capsys.readouterr().out.splitlines()
    base, high = (float(ln.split(", mean ")[1].split()[0]) for ln in lines[:2])
    assert high > base + 2  # a higher peripheral resistance raises the mean pressure
