"""Shared bits of the sweep tests: a tiny RC netlist with a closed form, and table reading."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CARDIO = REPO / "netlists" / "cardiovascular.cir"

# V(out) charges from 0 V towards VIN with time constant R*C: 1 - exp(-t/RC) at t = 5 ms.
RC = """tiny RC charging from 0 V
.PARAM R=1k C=1u VIN=1
V1 in 0 {VIN}
R1 in out {R}
C1 out 0 {C} IC=0
.TRAN 10u 5m UIC
.END
"""
TSTOP = 5e-3


def rc_netlist(tmp_path: Path) -> Path:
    path = tmp_path / "rc.cir"
    path.write_text(RC)
    return path


def read_table(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def without_wall_time(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


def assert_same_table(got: list[dict[str, str]], want: list[dict[str, str]]) -> None:
    """The same rows apart from wall time: every text field equal, every metric equal to
    1e-9 relative. Not bitwise: a run that finds the sparse plans an earlier run left in
    the kernel cache may pivot in another order, which changes the last digits (a pool
    worker starts from the plans the serial run saved; docs/design.md)."""
    got, want = without_wall_time(got), without_wall_time(want)
    assert [list(r) for r in got] == [list(r) for r in want]
    for g, w in zip(got, want, strict=True):
        for k, v in w.items():
            try:
                number = float(v)
            except ValueError:
                assert g[k] == v, (w.get("run"), k)
                continue
            if k in ("run", "steps") or not v:
                assert g[k] == v, (w.get("run"), k)
            else:
                assert float(g[k]) == pytest.approx(number, rel=1e-9, abs=1e-12), (w["run"], k)
