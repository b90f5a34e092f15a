"""Shared bits of the sweep tests: a tiny RC netlist with a closed form, and table reading."""

from __future__ import annotations

import csv
from pathlib import Path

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
