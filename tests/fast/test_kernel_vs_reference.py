"""The compiled kernel against the independent reference integrator, by waveform.

circsim has one engine. Every device family and method it compiles (decks.CASES) and the
shipped netlists run on the kernel at RELTOL 1e-6 and are compared with the reference
integrator of tests/reference (step doubling on every unknown, its own step and event
rules, the devices' Python loads) at RTOL 1e-7, as the curves a user sees: normalised RMS
and largest difference on the union of the two grids (reference.integrator.errors). Not
step for step, so the kernel's step control may change freely; each bound is about five
times what was measured (2026-12-18) and says what limits it. The kernel's two LUs (dense,
and the static-pivot sparse LU from 14 unknowns) are compared with each other at Newton's
tolerance. A circuit the kernel cannot run fails loudly.
"""

import functools
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from decks import CASES, NETLISTS, ladder
from reference.integrator import errors, run_reference

import circsim
from circsim.api import load, run_circuit
from circsim.errors import NotSupportedError
from circsim.native import build

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(
    build.compiler() is None, reason="no C compiler: the compiled kernel cannot be built"
)

TIGHT = 1e-6  # the kernel's RELTOL here
REF_RTOL = 1e-7

# (largest normalised RMS, largest normalised difference) per case, measured ×~5
BOUNDS = {
    "sources": (2e-4, 5e-3),  # 4.0e-5, 1.2e-3: V(f), L3's voltage, after the EXP corners
    "shockley": (2.5e-3, 4e-2),  # 4.9e-4, 8.5e-3: the zener has no charge, TMAX limits it
    "behavioural": (1e-3, 1e-2),  # 2.1e-4, 1.9e-3: V(b), the kinks of limit() and if()
    "valves": (5e-5, 5e-4),  # 6.4e-6, 5.1e-5
    "switches": (2e-4, 2e-3),  # 3.6e-5, 3.5e-4: the smooth switches' V(d)
    "gear_tstart": (2e-3, 1e-2),  # 3.9e-4, 1.8e-3: Gear-2 has 4x trapezoidal's error
    "capmode_ngspice": (5e-5, 1e-4),  # 6.8e-6, 1.6e-5
    "euler": (2.5e-3, 3.5e-3),  # 4.7e-4, 6.9e-4: backward Euler is first order
    "dynamic_table": (3e-4, 1e-2),  # 6.7e-5, 2.1e-3: V(b) where the table's points cross
}
assert set(BOUNDS) == set(CASES)


def _tight(text: str) -> str:
    return re.sub(r"(?im)^\.TRAN", f".OPTIONS RELTOL={TIGHT}\n.TRAN", text, count=1)


def _assert_matches(ref, res, bounds, signals=None):
    nrms_max, worst_max = bounds
    for name in signals or ref.signals:
        nrms, worst = errors(ref, name, res.time, res[name])
        assert nrms <= nrms_max and worst <= worst_max, (name, nrms, worst)


@functools.cache
def _reference(key: str):
    """The reference run of a case or a shipped netlist (one beat: 1 s), once a session."""
    if key in CASES:
        return run_reference(CASES[key], None, REF_RTOL)
    (path,) = [p for p in NETLISTS if p.stem == key]
    return run_reference(str(path), None, REF_RTOL, TSTOP=1.0)


def _run_netlist(path: Path, threshold: int, tight: bool, **params):
    """A shipped netlist with `.OPTIONS SPARSE_THRESHOLD` set (100000: the dense LU, 1:
    the sparse one), at RELTOL 1e-6 when `tight` (a copy beside it keeps its .INCLUDEs)."""
    source = path
    if tight:
        source = path.parent / f".tight-{path.stem}-{os.getpid()}.cir"
        source.write_text(_tight(path.read_text()))
    try:
        circuit = load(source, {k.lower(): v for k, v in params.items()})
    finally:
        if tight:
            source.unlink()
    circuit.options["sparse_threshold"] = threshold
    return run_circuit(circuit)


@pytest.mark.parametrize("case", sorted(CASES))
def test_devices_match_the_reference(case):
    res = circsim.simulate(_tight(CASES[case]))
    assert res.stats["engine"] == "c"
    ref = _reference(case)
    # a source node's own jump (PWL r=) is drawn between different points: the filtered
    # nodes behind it are judged instead
    jumps = {"sources": {"V(h)", "I(v5)"}}.get(case, set())
    _assert_matches(ref, res, BOUNDS[case], [s for s in ref.signals if s not in jumps])


# The reference does not integrate these: the LVAD pump's node between two inductors
# (x_pump.n6) is fixed only to rounding that grows as 1/h at the small steps around a valve
# event, and Smith 2004's septum volume is an implicit unknown whose equation the full and
# the two half steps solve on different roots near t = 0.172 s; haemorrhage's reflex makes
# the reference's steps cost ~55 ms each (22 s of CPU for its first 0.1 s, measured
# 2026-12-18; why is not yet known). tests/cardio holds them to independent reproductions;
# here their two LUs are held to each other. arterial_tree's T lines are the kernel's only
# (the reference refuses them: test_reference_refuses_a_t_line); tests/cardio holds the
# tree to its closed forms.
NOT_REFERENCED = {"lvad", "lvad_ramp", "smith2004", "hemorrhage", "arterial_tree"}
REFERENCED = [p for p in NETLISTS if p.stem not in NOT_REFERENCED]


def _known_bug(reason: str, raises=circsim.errors.SimulationError, strict: bool = True):
    """An xfail for a known kernel defect: strict unless said, so a fix makes it fail."""
    return pytest.mark.xfail(reason=reason, raises=raises, strict=strict)


# Kernel defects at RELTOL 1e-6 found when main's new netlists joined this comparison
# (2026-12-18); the default RELTOL runs them, and tests/cardio holds them to their
# reproductions. Strict: a fix makes these fail until the mark goes.
TIGHT_BUGS = {
    ("seed_model", "dense"): _known_bug(
        "seed_model's V(vol) is 2.4e-4 of its range off the reference in RMS (bound "
        "2e-4; max 1.1e-3 within its 3e-3): the kernel's truncation error, not the "
        "reference's (the reference at RTOL 1e-7, 5e-8, 3e-8 agrees with itself to "
        "2e-6; the kernel at RELTOL 3e-7 is 1.1e-4 off, and tighter it fails Newton "
        "at the aortic closure, t=0.325 s; measured 2026-12-18)",
        raises=AssertionError,
    ),
    # the row-scaled static order still computes the ventricle's 0 V sense current
    # (x_lv.v_po) through rows of 3e13..2e15 (C/h and the elastance's coupling at a
    # 2e-14 s step) that the dense LU avoids: 3.6e-6 mL/s of rounding in a 3.6e-6 current
    ("seed_model", "sparse"): _known_bug(
        "kernel bug: seed_model's sparse LU at RELTOL 1e-6: Newton fails at t=0.325 s "
        "(I(x_lv.v_po) is rounding at h=1.8e-14 s)"
    ),
}
LIBRARY_CASES = [
    pytest.param(p, t, id=f"{p.stem}-{lu}", marks=TIGHT_BUGS.get((p.stem, lu), ()))
    for p in REFERENCED
    for t, lu in ((100000, "dense"), (1, "sparse"))
]


@pytest.mark.parametrize(("path", "threshold"), LIBRARY_CASES)
def test_library_netlists_match_the_reference(path, threshold):
    """One beat of every shipped netlist on each LU. Measured worst (2026-12-18): RMS
    4.0e-5 of the range (aortic stenosis, I(x_art.l_s)), largest 5.0e-4."""
    res = _run_netlist(path, threshold, True, TSTOP=1.0)
    _assert_matches(_reference(path.stem), res, (2e-4, 3e-3))


def test_reference_refuses_a_t_line():
    """The reference integrator keeps no record of delayed waves: a T line fails loudly."""
    with pytest.raises(circsim.errors.NotSupportedError, match="not supported yet"):
        run_reference(str(ROOT / "netlists" / "arterial_tree.cir"), TSTOP=0.1)


# Where the two LUs' runs take different steps, they differ by the step control's error
# rather than Newton's: smith2004 takes 3199 steps on the dense LU and 3186 on the sparse
# one since both pivot on row-scaled candidates (4.3e-6 in I(v_th)), and each is 1.109e-4
# of the range (I(v_ao)) from a RELTOL 1e-7 run, as before (measured 2026-12-18).
AGREE_NRMS = {"smith2004": 2e-5}


@pytest.mark.parametrize("path", NETLISTS, ids=lambda p: p.stem)
def test_library_netlists_agree_on_both_lus(path):
    """The dense LU (partial pivoting on row-scaled candidates) and the sparse one (static
    pivots) round differently, so at default tolerances the two runs agree to Newton's
    tolerance, not to rounding: whether an iterate is accepted at once can differ from step
    to step, and behavioural IFs near their switch (the LVAD pump's suction term) take
    such differences along. Until 2026-12-18 seed_model failed here: a shut valve's current
    carried ~1e-9 of rounding through the sparse LU, which ABSTOL=1e-12 rejected."""
    dense = _run_netlist(path, 100000, False, TSTOP=3)
    sparse = _run_netlist(path, 1, False, TSTOP=3)
    assert dense.stats["unknowns"] == sparse.stats["unknowns"]
    for name in dense.signals:
        a = dense.signals[name]
        b = np.interp(dense.time, sparse.time, sparse.signals[name])
        scale = max(np.ptp(a), np.abs(a).max(), 1e-30)
        nrms = np.sqrt(np.mean((a - b) ** 2)) / scale
        bound = AGREE_NRMS.get(path.stem, 1e-6)
        assert nrms <= bound and np.abs(a - b).max() / scale <= 1e-4, (name, nrms)
    iters = dense.stats["newton_iterations"]
    assert sparse.stats["newton_iterations"] == pytest.approx(iters, rel=0.2)


def test_sparse_ladder_matches_the_dense_lu_and_a_small_one_the_reference():
    """The 60-segment RLC ladder (181 unknowns) on the sparse LU against the dense LU (the
    reference integrator takes minutes on it); a 6-segment one (19 unknowns, sparse by
    default) against the reference."""
    text = ladder(60)
    dense = load(text)
    dense.options["sparse_threshold"] = 100000
    a = run_circuit(dense)
    b = circsim.simulate(text)
    assert b.stats["unknowns"] > 120 and b.stats.get("sparse_plans_made", 0) >= 1
    for name in a.signals:
        y = np.interp(a.time, b.time, b.signals[name])
        scale = max(np.ptp(a.signals[name]), 1e-30)
        assert np.abs(y - a.signals[name]).max() / scale <= 1e-6, name
    small = ladder(6).replace(".TRAN 0.1m 60m", ".TRAN 0.1m 30m")
    ref = run_reference(small, None, REF_RTOL)
    # measured 3.2e-4, 1.4e-3 (V(n1) near t = 5 ms): the kernel's truncation error at
    # RELTOL 1e-6, which falls to 7.6e-5, 3.1e-4 at RELTOL 1e-7 (2026-12-18)
    _assert_matches(ref, circsim.simulate(_tight(small)), (1e-3, 5e-3))


def test_sparse_nonlinear_network_matches_the_dense_lu():
    """Diodes and a behavioural source in a sparse system: Newton on the sparse LU."""
    text = ladder(50).replace(
        ".TRAN",
        "D1 n25 d1 DM\nRd d1 0 20\nB1 0 n40 I={1m*tanh(V(n10))}\n.MODEL DM D(IS=1n N=1.5)\n.TRAN",
    )
    dense = load(text)
    dense.options["sparse_threshold"] = 100000
    a = run_circuit(dense)
    b = circsim.simulate(text)
    for name in a.signals:
        y = np.interp(a.time, b.time, b.signals[name])
        scale = max(np.ptp(a.signals[name]), 1e-30)
        assert np.abs(y - a.signals[name]).max() / scale <= 1e-5, name


def test_unsupported_device_fails_loudly(monkeypatch):
    """Every device and built-in has C today; one that has not (a code generator that
    raises KernelUnsupported) is "not supported yet", under every ENGINE= value."""
    from circsim.errors import KernelUnsupported
    from circsim.fast import codegen

    def refuse(self, d):
        raise KernelUnsupported("a device of a kind to come")

    monkeypatch.setattr(codegen.Source, "_equations", refuse)
    text = CASES["capmode_ngspice"]  # a C(t): a per-step equation device
    for engine in ("", " ENGINE=C", " ENGINE=AUTO"):
        deck = text.replace(".OPTIONS CAPMODE=NGSPICE", ".OPTIONS CAPMODE=NGSPICE" + engine)
        with pytest.raises(NotSupportedError, match="not supported yet: .*kind to come"):
            circsim.simulate(deck)


def test_no_kernel_is_an_error_not_a_fallback(monkeypatch):
    """Without a C compiler (and without ziglang) a run says so; nothing runs instead."""
    monkeypatch.setattr(build, "compiler", lambda: None)
    monkeypatch.setattr(build, "_loaded", {})
    with pytest.raises(circsim.errors.SimulationError, match="kernel cannot be built.*compiler"):
        circsim.simulate(CASES["euler"])


def test_stepped_variants_in_parallel_match_serial(monkeypatch):
    text = (ROOT / "benchmarks" / "cases" / "lv_closed_loop.cir").read_text()
    # the dense LU: its pivots do not depend on the sparse plans each worker finds
    text = text.replace(
        ".TRAN 1m {TSTOP} 0 UIC",
        ".OPTIONS SPARSE_THRESHOLD=100000\n.TRAN 1m 0.8 0 UIC\n.STEP PARAM V0 5 12 1",
    )
    monkeypatch.setenv("CIRCSIM_WORKERS", "2")
    par = circsim.simulate(text)
    monkeypatch.setenv("CIRCSIM_WORKERS", "1")
    ser = circsim.simulate(text)
    assert par.stats["workers"] == 2 and ser.stats["workers"] == 1
    assert len(par.runs) == len(ser.runs) == 8
    for a, b in zip(ser.runs, par.runs, strict=True):
        assert a.params == b.params
        assert a.stats["steps"] == b.stats["steps"]
        for name in a.signals:
            np.testing.assert_allclose(b.signals[name], a.signals[name], rtol=1e-12, atol=1e-12)


def test_engine_option_and_its_errors(monkeypatch, capfd):
    """ENGINE= and CIRCSIM_ENGINE from when there were two engines: AUTO and C are the
    kernel, PYTHON says the Python engine was removed and the kernel runs, anything else is
    an error naming the card."""
    monkeypatch.delenv("CIRCSIM_ENGINE", raising=False)
    text = CASES["euler"]
    base = circsim.simulate(text)
    for value in ("C", "AUTO", "PYTHON"):
        r = circsim.simulate(text.replace(".OPTIONS METHOD=EULER", f".OPTIONS ENGINE={value}"))
        assert r.stats["engine"] == "c" and r.stats["steps"] > 0
    forced = text.replace(".OPTIONS METHOD=EULER", ".OPTIONS METHOD=EULER ENGINE=PYTHON")
    assert circsim.simulate(forced).stats["steps"] == base.stats["steps"]
    said = [w.format() for w in circsim.check(forced).warnings]
    assert any("engine=python: the python engine was removed" in w.lower() for w in said), said
    bad = text.replace(".OPTIONS METHOD=EULER", ".OPTIONS ENGINE=FORTRAN")
    # a bad value of an option circsim uses is an error naming the card (issue 17)
    with pytest.raises(circsim.errors.ElaborationError, match="(?i)ENGINE=FORTRAN: expected AUTO"):
        circsim.simulate(bad)
    monkeypatch.setenv("CIRCSIM_ENGINE", "fortran")
    with pytest.raises(circsim.errors.SimulationError, match="CIRCSIM_ENGINE=fortran"):
        circsim.simulate(text)
    monkeypatch.setenv("CIRCSIM_ENGINE", "python")
    capfd.readouterr()
    r = circsim.simulate(text)
    assert r.stats["steps"] == base.stats["steps"]
    assert "the Python engine was removed; the compiled kernel runs" in capfd.readouterr().err


def test_kept_sparse_plans_serve_other_values_and_spare_scipy(tmp_path, monkeypatch):
    """A plan kept from a run of the same pattern with other values is refused where it
    does not suit (sparse.c) and made anew: the results are still the dense LU's. A
    repeated run takes its plans from the cache and never imports scipy."""
    monkeypatch.setenv("CIRCSIM_CACHE_DIR", str(tmp_path))
    first = ladder(60)
    other = first.replace(" 0.5\n", " 400\n").replace(" 1m\n", " 2u\n").replace(" 10u\n", " 3n\n")
    assert other != first
    circsim.simulate(first)  # keeps its plans
    res = circsim.simulate(other)
    dense = load(other)
    dense.options["sparse_threshold"] = 100000
    ref = run_circuit(dense)
    for name in ref.signals:
        y = np.interp(ref.time, res.time, res.signals[name])
        scale = max(np.ptp(ref.signals[name]), np.abs(ref.signals[name]).max(), 1e-30)
        assert np.abs(y - ref.signals[name]).max() / scale <= 1e-6, name
    path = tmp_path / "ladder.cir"
    path.write_text(first)
    probe = (
        "import sys, circsim; r = circsim.simulate(sys.argv[1]); "
        "print(r.stats['engine'], any(m.startswith('scipy') for m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe, str(path)],
        env=dict(os.environ),
        capture_output=True,
        text=True,
    )
    assert out.stdout.split() == ["c", "False"], out.stderr


@pytest.mark.parametrize(
    ("element", "message"),
    [
        # NaN once V(a) = 0.5 + sin(2π·100·t) < 0, from t = 7/12 of a period: the step is
        # cut until it fails there
        ("B1 0 b I={1m*sqrt(V(a))}", "Newton failed at t=0.005833"),
        ("B1 0 b I={1m*exp(1e4*V(a))}", "b1: its Jacobian entry (updated each Newton"),
    ],
)
def test_failures_say_where_and_why(element, message):
    head = "failing source\nV1 a 0 SIN(0.5 1 100)\nR1 a 0 1k\n"
    text = f"{head}{element}\nR2 b 0 1k\n.TRAN 10u 20m\n.END\n"
    with pytest.raises(circsim.errors.SimulationError, match=re.escape(message)):
        circsim.simulate(text)


DRIVEN = """driven
Vin a 0 {src}
R1 a b 1k
C1 b 0 1u
D1 b c DM
R2 c 0 2k
.MODEL DM D(IS=1e-12)
.TRAN 10u 30m
.END
"""


def test_rig_inputs_and_poll_are_breakpoints():
    """A source driven from outside, its value changed by a poll at given times (the rig's
    measured inputs): each change is a breakpoint at the accepted step where the poll saw
    it, from which the new value holds. The oracle: the reference on the same circuit with
    the source a PWL that jumps at those instants."""
    from circsim.api import compile_circuit
    from circsim.fast.transient import make_transient
    from circsim.results.sinks import RecordingSink

    circuit = load(DRIVEN.format(src="0"))
    system = compile_circuit(circuit)
    changes = [(0.004, 2.0), (0.011, None), (0.017, -1.5), (0.0231, 3.0)]
    state = {"value": 1.0, "next": 0}
    seen = []
    (src,) = [d for d in system.source_devices if d.name == "vin"]
    src.external = lambda: state["value"]

    def poll(t):
        k = state["next"]
        if k < len(changes) and t >= changes[k][0]:
            state["value"] = changes[k][1]  # None: the netlist's own value (0) again
            state["next"] = k + 1
            seen.append(t)
            return True
        return False

    rec = RecordingSink()
    stats = make_transient(system, circuit.tran, [rec], None, poll=poll).run()
    assert stats.engine == "c" and len(seen) == len(changes)
    assert stats.cause_counts()["breakpoint"] >= len(changes)
    values = [1.0] + [0.0 if v is None else v for _, v in changes]
    points = [f"0 {values[0]!r}"]
    for t, v0, v1 in zip(seen, values[:-1], values[1:], strict=True):
        points.append(f"{t!r} {v0!r} {t!r} {v1!r}")
    pwl = "PWL(" + " ".join(points) + ")"
    ref = run_reference(DRIVEN.format(src=pwl), None, REF_RTOL)
    data = rec.data()
    got = {n.lower(): data[:, j + 1] for j, n in enumerate(rec.names)}
    for name in ("V(b)", "V(c)"):
        nrms, worst = errors(ref, name, data[:, 0], got[name.lower()])
        # the diode has no charge: TMAX (10 µs) limits the kernel's peaks (see "shockley")
        assert nrms <= 1e-3 and worst <= 1e-2, (name, nrms, worst)
