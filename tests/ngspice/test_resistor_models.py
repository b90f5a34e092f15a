"""Resistor `.MODEL … R(RSH= DEFW= NARROW= SHORT= R=)` and the R line's L=/W= against
ngspice 39: each resistor hangs from its own 1 V source, so the operating-point current of
the source is 1/R as ngspice computes R. circsim reads the same deck (its elaboration turns
the model into the value, circsim.elaborate.elements)."""

from __future__ import annotations

import subprocess

import harness as h
import numpy as np
import pytest

from circsim.api import simulate
from circsim.elaborate import load
from circsim.results.readers import read

CARDS = [
    "rm L=10u W=2u",  # RSH·(L − 2·SHORT)/(W − 2·NARROW)
    "rm L=10u",  # W = DEFW (10 µm by default)
    "5k rm L=10u W=2u",  # a value wins over the geometry
    "rm2 l=20u w=1u",
    "rm2",  # L = 10 µm by default, W = DEFW
    "rm2 W=4u",
    "rm3",
    "rmr",  # no RSH: the model's R
    "rmr L=5u",
    "rmr 3k",
    "2k rm3 L=10u W=1u",
]
MODELS = """.model rm R(RSH=100 NARROW=0.5u SHORT=1u)
.model rm2 R(RSH=50 DEFW=2u)
.model rm3 R(RSH=100)
.model rmr R(R=123)
"""


def _deck() -> str:
    lines = ["resistor models"]
    for k, card in enumerate(CARDS):
        lines += [f"V{k} n{k} 0 1", f"R{k} n{k} 0 {card}"]
    return "\n".join(lines) + "\n" + MODELS


def test_resistor_models_match_ngspice(tmp_path) -> None:
    exe = h.require_ngspice()
    out = tmp_path / "op.raw"
    vecs = " ".join(f"i(v{k})" for k in range(len(CARDS)))
    cir = tmp_path / "r.cir"
    cir.write_text(_deck() + f".control\nop\nwrite {out} {vecs}\n.endc\n.end\n")
    proc = subprocess.run([exe, "-b", str(cir)], capture_output=True, text=True, timeout=60)
    assert out.exists(), proc.stdout + proc.stderr
    ref = read(out)
    ours = simulate(_deck() + ".op\n.end\n")
    rows = []
    for k, card in enumerate(CARDS):
        a = float(np.asarray(ref[f"I(v{k})"])[0])
        b = float(np.asarray(ours[f"I(v{k})"])[0])
        ok = b == pytest.approx(a, rel=1e-9)
        rows.append(
            f"R {card:<22} ngspice {-1 / a:<10.6g} circsim {-1 / b:<10.6g} {'' if ok else 'FAIL'}"
        )
    table = "\n".join(rows)
    print("\n" + table)
    assert "FAIL" not in table, table


def test_pspice_res_model_multiplies_and_gives_tc() -> None:
    c = load("t\nR1 a 0 RMOD 1k\nR2 a 0 RMOD 2k TC=0.5\n.model RMOD RES(R=1.5 TC1=0.01)\n")
    r1, r2 = c.elements
    assert (r1.value, r1.tc1) == (1500.0, 0.01)
    assert (r2.value, r2.tc1) == (3000.0, 0.5)  # the card's own TC wins


TEMP_DECK = """resistors at .TEMP 60
V0 n0 0 1
R0 n0 0 1k TC1=0.01 TC2=1e-4
V1 n1 0 1
R1 n1 0 2k TC=-2e-3
V2 n2 0 1
R2 n2 0 rt L=10u W=1u
V3 n3 0 1
R3 n3 0 500
.model rt R(RSH=100 TC1=3e-3)
.temp 60
"""


def test_resistor_temperature_coefficients_match_ngspice(tmp_path) -> None:
    exe = h.require_ngspice()
    out = tmp_path / "t.raw"
    vecs = " ".join(f"i(v{k})" for k in range(4))
    cir = tmp_path / "t.cir"
    cir.write_text(TEMP_DECK + f".control\nop\nwrite {out} {vecs}\n.endc\n.end\n")
    proc = subprocess.run([exe, "-b", str(cir)], capture_output=True, text=True, timeout=60)
    assert out.exists(), proc.stdout + proc.stderr
    ref = read(out)
    ours = simulate(TEMP_DECK + ".op\n.end\n")
    got = [float(np.asarray(ours[f"I(v{k})"])[0]) for k in range(4)]
    want = [float(np.asarray(ref[f"I(v{k})"])[0]) for k in range(4)]
    np.testing.assert_allclose(got, want, rtol=1e-9)
    # and the closed form: R(60) = R(27)·(1 + TC1·33 + TC2·33²)
    assert -1 / got[0] == pytest.approx(1e3 * (1 + 0.33 + 1e-4 * 33**2), rel=1e-12)
    assert -1 / got[3] == pytest.approx(500, rel=1e-12)
