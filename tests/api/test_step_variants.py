"""`.STEP` variants elaborated once (circsim.elaborate.variants) against each variant
elaborated on its own: the same Circuit, bit-identical waveforms, the same step counts; and
the cases that must take the full path say why in the stats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from circsim import api
from circsim.elaborate import elaborate, parse_source
from circsim.elaborate.variants import VariantPlan

ROOT = Path(__file__).resolve().parents[2]
LV = (ROOT / "benchmarks" / "cases" / "generated" / "lv_step200.cir").read_text()


def _lv(n: int, tstop: float) -> str:
    text = LV.replace(".STEP PARAM K 1 200 1", f".STEP PARAM K 1 {n} 1")
    return text.replace("TSTOP=2.4", f"TSTOP={tstop:g}")


RC = """stepped resistor
.PARAM RV=1k
V1 in 0 PULSE(0 1 0 1m 1m 5m 10m)
R1 in mid {RV}
R2 mid out 1k
C1 out 0 1u
.TRAN 0.1m 20m
.STEP PARAM RV LIST 1k 0.5k 2k
.END
"""

STRUCT = """a stepped value that changes the structure: A=0 folds the square away (linear B)
.PARAM A=1
V1 in 0 SIN(0 1 50)
R1 in a 1k
B1 b 0 V={A*V(a)*V(a) + V(a)}
R2 b 0 1k
C1 a 0 1u
.TRAN 0.1m 40m
.STEP PARAM A LIST 1 0 2
.END
"""

SOURCE = """stepped waveforms: the trees differ in their constants only (one kernel)
.PARAM A=1
V1 a 0 PULSE(0 {A} 1m 0.2m 0.3m 2m 5m)
I1 0 b PWL(0 0 1m {A*1m} 1m {-A*1m} 3m 0) r=1m
R1 a b 1k
C1 b 0 1u
.TRAN 0.1m 12m
.STEP PARAM A LIST 1 0.5 2
.END
"""

MODEL = """stepped model parameter: the full path
.PARAM ISX=1n
V1 in 0 SIN(0 1 50)
R1 in a 100
D1 a 0 DX
.MODEL DX D(IS={ISX} N=1.5)
.TRAN 0.1m 40m
.STEP PARAM ISX LIST 1n 10n 100n
.END
"""

TSTOP = """stepped stop time: the full path
.PARAM T1=10m
V1 in 0 PULSE(0 1 0 1m 1m 5m 10m)
R1 in out 1k
C1 out 0 1u
.TRAN 0.1m {T1}
.STEP PARAM T1 LIST 10m 20m
.END
"""

PARASITIC = """a stepped LTspice Rser= (one card, several elements)
.PARAM RS=1
V1 in 0 PULSE(0 1 0 1m 1m 5m 10m)
R1 in out 1k
C1 out 0 1u Rser={RS}
.TRAN 0.1m 20m
.STEP PARAM RS LIST 1 100
.END
"""

FUNC = """a stepped parameter reached through a .FUNC and a dependent .PARAM
.PARAM AMP=1 G={2*AMP}
.FUNC GAIN(x) {G*x}
V1 in 0 SIN(0 1 50)
R1 in a 1k
B1 b 0 V={GAIN(V(a))}
R2 b 0 1k
C1 a 0 1u
.TRAN 0.1m 40m
.STEP PARAM AMP LIST 0.5 1 3
.END
"""


def _separately(text: str) -> list:
    """Every variant elaborated and run on its own (today's reference path)."""
    deck = parse_source(text)
    circuit = elaborate(deck)
    out = []
    for v in api.step_variants(circuit):
        out.append(api.run_circuit(elaborate(deck, v)))
    return out


def _same(a, b) -> None:
    assert a.stats["steps"] == b.stats["steps"]
    assert a.stats.get("newton_iterations") == b.stats.get("newton_iterations")
    np.testing.assert_array_equal(a.time, b.time)
    assert list(a.signals) == list(b.signals)
    for name in a.signals:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@pytest.mark.parametrize("workers", ["1", "2"])
def test_lv_variants_bit_identical(monkeypatch, workers):
    monkeypatch.setenv("CIRCSIM_WORKERS", workers)
    text = _lv(6, 0.8)
    r = api.simulate(text)
    assert r.stats["variants_rebuilt"] == 6 and r.stats["variant_note"] == ""
    ref = _separately(text)
    assert len(r.runs) == len(ref) == 6
    for a, b in zip(r.runs, ref, strict=True):
        _same(a, b)
    # the variants differ (the stepped value reached the kernel)
    assert not np.array_equal(r.runs[0]["V(lv)"], r.runs[-1]["V(lv)"])


@pytest.mark.parametrize("text", [_lv(3, 0.2), RC, STRUCT, FUNC])
def test_rebuilt_circuit_is_the_full_elaboration(text):
    deck = parse_source(text)
    circuit = elaborate(deck)
    variants = api.step_variants(circuit)
    plan = VariantPlan(deck, {}, [s.name for s in circuit.steps], variants[0])
    assert plan.reason == ""
    assert plan.rebuilt  # something depends on the stepped value
    for v in variants:
        c, why = plan.circuit(v)
        assert why == ""
        full = elaborate(deck, v)
        assert c.elements == full.elements
        assert c.params == full.params
        assert c.analyses == full.analyses and c.ic == full.ic


def test_only_the_cards_the_parameter_reaches_are_rebuilt():
    deck = parse_source(FUNC)
    plan = VariantPlan(deck, {}, ["amp"], {"amp": 0.5})
    assert plan.rebuilt_names == ["b1"]
    assert plan.reached == {"amp", "g", "gain"}
    # a node named like the parameter only costs a re-build (names as written)
    plan = VariantPlan(parse_source(STRUCT), {}, ["a"], {"a": 1.0})
    assert plan.rebuilt_names == ["r1", "b1", "c1"]


@pytest.mark.parametrize("text", [RC, STRUCT, SOURCE])
def test_resistor_and_structure_change_run_correctly(text):
    r = api.simulate(text)
    ref = _separately(text)
    for a, b in zip(r.runs, ref, strict=True):
        _same(a, b)
    assert r.stats["variants_rebuilt"] == 3


@pytest.mark.parametrize(
    ("text", "why"),
    [
        (MODEL, "reaches .MODEL dx"),
        (TSTOP, "reaches .TRAN"),
        (PARASITIC, "reaches C1, which elaborates into several elements"),
    ],
)
def test_full_path_when_the_parameter_reaches_a_model_or_directive(text, why):
    r = api.simulate(text)
    assert why in r.stats["variant_note"]
    assert r.stats["variants_rebuilt"] == 0
    assert all(why in run.stats["variant_note"] for run in r.runs)
    for a, b in zip(r.runs, _separately(text), strict=True):
        _same(a, b)
    first, last = r.runs[0], r.runs[-1]  # the parameter did reach the run
    assert any(not np.array_equal(first[n], last[n]) for n in first.signals)


def test_a_failing_variant_reports_the_full_elaborations_error():
    bad = RC.replace("LIST 1k 0.5k 2k", "LIST 1k 0 2k")  # R=0 is refused
    with pytest.raises(Exception) as fast:
        api.simulate(bad)
    with pytest.raises(Exception) as full:
        elaborate(parse_source(bad), {"rv": 0.0})
    assert type(fast.value) is type(full.value)
    assert str(fast.value) == str(full.value)


def test_sweep_runs_share_one_plan_and_equal_simulate(tmp_path):
    path = tmp_path / "lv.cir"
    path.write_text(_lv(1, 0.3).replace(".STEP PARAM K 1 1 1\n", ""))
    api._PLANS.clear()
    for k in (3.0, 40.0, 7.5):
        a = api.simulate_variant(str(path), {"hr": 80.0}, {"K": k})
        assert a.stats["variant_note"] == ""
        _same(a, api.simulate(str(path), HR=80.0, K=k))
    assert len(api._PLANS) == 1
    # a value that reaches a directive (TSTOP: .TRAN): elaborated in full, said so
    a = api.simulate_variant(str(path), {}, {"tstop": 0.2})
    assert "reaches .TRAN" in a.stats["variant_note"]
    _same(a, api.simulate(str(path), TSTOP=0.2))


def test_stepped_waveforms_share_one_device_library():
    """The numbers of a PULSE and a PWL live in prm: every value gives the same C."""
    from circsim.fast import codegen
    from circsim.solve.system import System

    deck = SOURCE.replace(".STEP PARAM A LIST 1 0.5 2\n", "")
    texts = set()
    for a in (1.0, 0.5, 2.0, 3.7):
        system = System(api.load(deck, {"a": a}))
        texts.add(codegen.generate(system).device_source())
    assert len(texts) == 1
