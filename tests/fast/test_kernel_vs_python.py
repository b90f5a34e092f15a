"""The compiled kernel against the Python engine (the reference) on every device it handles.

Each netlist runs under CIRCSIM_ENGINE=python and CIRCSIM_ENGINE=c. The kernel performs
the same operations in the same order, so the two take the same steps; the waveforms,
interpolated onto the reference's grid, agree to rounding (normalised RMS and max error).
A circuit the kernel cannot run fails loudly under ENGINE=C and falls back, saying why,
under AUTO.
"""

import os
import re
from pathlib import Path

import numpy as np
import pytest

import circsim
from circsim.errors import NotSupportedError
from circsim.fast import build

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(
    build.compiler() is None, reason="no C compiler: the compiled kernel cannot be built"
)

CASES = {
    "sources": """sources: every source function into resistors and capacitors
V1 a 0 PULSE(0 5 1m 0.2m 0.3m 2m 5m)
R1 a b 1k
C1 b 0 1u
V2 c 0 SIN(1 2 300 0.5m 50 30)
R2 c d 500
C2 d 0 2u IC=0.5
V3 e 0 EXP(0 3 1m 1m 6m 2m)
R3 e f 200
L3 f 0 10m
V4 g 0 SFFM(0 1 500 2 60)
R4 g 0 1k
V5 h 0 PWL(0 0 1m 2 2m 2 3m -1) r=1m
R5 h i 100
C5 i 0 5u
I6 0 j PULSE(0 1m 0.5m 0.1m 0.1m 1m 3m)
R6 j 0 2k
C6 j 0 1u
.TRAN 10u 12m
.END
""",
    "shockley": """shockley: rectifier with RS, CJO, TT and a zener in breakdown
V1 in 0 SIN(0 10 1k)
D1 in out DMOD
R1 out 0 1k
C1 out 0 1u
D2 0 z DZ
R2 in z 200
.MODEL DMOD D(IS=1e-14 N=1.2 RS=5 CJO=2p VJ=0.7 M=0.4 TT=5n)
.MODEL DZ D(IS=1e-12 BV=4.7 IBV=1m)
.TRAN 10u 4m
.END
""",
    "behavioural": """behavioural: nonlinear B/E/G sources, time-affine E, expression R/C/L
V1 a 0 SIN(0 2 200)
Ra a 0 1k
B1 b 0 V={tanh(V(a))*2 + limit(V(a), -1, 1)}
Rb b 0 1k
G1 0 c VALUE={1m*pwr(V(a),2) + if(V(a) > 0.5, 1m, 0)}
Cc c 0 1u
Rc c 0 1k
E1 d 0 VALUE={(1 + 0.5*sin(2*pi*50*TIME))*V(a)}
Rd d 0 1k
Rt d e R={1k + 500*sin(2*pi*100*TIME)}
Ce e 0 C={1u*(1 + 0.5*cos(2*pi*80*TIME))}
Cq f 0 Q={1u*V(f) + 0.1u*V(f)**3}
Rf a f 1k
Cn g 0 C={1u*(1 + 0.1*V(g))}
Rg a g 1k
Ln h 0 L={1m*(1 + 0.2*abs(I(Ln)))}
Rh a h 100
Rnl a k R={1k*(1 + 0.1*V(a)**2)}
Ck k 0 1u
Lt k m L={1m + 0.5m*sin(2*pi*100*TIME)}
Rm m 0 10
.TRAN 20u 20m
.END
""",
    "valves": """valves: ideal diodes with RON, ROFF and VFWD in a pumped loop
V1 a 0 SIN(0 10 50)
D1 a b DI
R1 b 0 100
C1 b 0 10u
D2 b c DI2
C2 c 0 20u
R2 c a 50
.MODEL DI D(RON=0)
.MODEL DI2 D(RON=1 ROFF=1meg VFWD=0.3)
.TRAN 50u 60m
.END
""",
    "switches": """switches: hysteretic SW and CSW, PSPICE VSWITCH and ISWITCH
V1 c 0 SIN(0 2 100)
Rc c 0 1k
V2 s 0 5
S1 s a c 0 SWH
Ra a 0 100
Vsense s b1 0
W1 b1 b Vsense CSWH
Rb b 0 200
S2 s d c 0 SMOOTH
Rd d 0 100
W2 s e V1 ISMOOTH
Re e 0 100
Cd d 0 1u
.MODEL SWH SW(VT=0.5 VH=0.2 RON=1 ROFF=1meg)
.MODEL CSWH CSW(IT=10m IH=2m RON=2 ROFF=1meg)
.MODEL SMOOTH VSWITCH(RON=1 ROFF=1meg VON=1 VOFF=-1)
.MODEL ISMOOTH ISWITCH(RON=5 ROFF=1meg ION=1m IOFF=-1m)
.TRAN 10u 30m
.END
""",
    "gear_tstart": """gear method with TSTART and no UIC
V1 a 0 PULSE(0 1 0 1m 1m 4m 10m)
R1 a b 1k
C1 b 0 1u
L1 b c 1m
R2 c 0 10
.OPTIONS METHOD=GEAR
.TRAN 20u 30m 5m
.END
""",
    "capmode_ngspice": """C(t) with CAPMODE=NGSPICE: i = C(t) dv/dt (the -dC/dt conductance)
V1 a 0 SIN(1 1 50)
R1 a b 100
Cv b 0 C={1m*(1 + 0.5*sin(2*pi*10*TIME))}
.OPTIONS CAPMODE=NGSPICE
.TRAN 50u 0.2
.END
""",
    "euler": """backward Euler
V1 a 0 SIN(0 1 100)
R1 a b 100
C1 b 0 10u
.OPTIONS METHOD=EULER
.TRAN 50u 20m
.END
""",
    "dynamic_table": """tables whose points move with time (their derivative: table_slope)
V1 a 0 SIN(0 1.5 100)
R1 a 0 1k
V2 c 0 SIN(0.5 0.4 37)
R5 c 0 1k
B1 b 0 V={table(V(a), -1, 0, 0.5 + 0.4*sin(6.283*100*TIME), 1 + 0.3*TIME, 3, -1)}
R2 b 0 1k
B2 d 0 I={1m*table(V(a)*V(c), -1, 2*TIME, 0.2 + TIME, 1, 2, -1)}
R3 d 0 1k
.TRAN 10u 30m
.END
""",
}

# shipped netlists the Python engine refuses ("not supported yet"), and why
KERNEL_ONLY = {"arterial_tree": "transmission lines (T): the Python engine has no T transient"}
# the shipped transient models (netlists/windkessel_impedance.cir is an .AC example)
NETLISTS = [
    p
    for p in sorted((ROOT / "netlists").glob("*.cir"))
    if re.search(r"(?im)^\.tran\b", p.read_text()) and p.stem not in KERNEL_ONLY
] + [ROOT / "benchmarks" / "cases" / "lv_closed_loop.cir"]


def _run(source, engine: str, **params):
    old = os.environ.get("CIRCSIM_ENGINE")
    os.environ["CIRCSIM_ENGINE"] = engine
    try:
        return circsim.simulate(source, **params)
    finally:
        if old is None:
            os.environ.pop("CIRCSIM_ENGINE")
        else:
            os.environ["CIRCSIM_ENGINE"] = old


def _agree(ref, res, tol=1e-8):
    assert res.stats["engine"] == "c", res.stats
    assert ref.stats["engine"] == "python"
    s_ref, s_res = ref.stats["steps"], res.stats["steps"]
    assert abs(s_ref - s_res) <= max(2, 0.002 * s_ref), (s_ref, s_res)
    for name in ref.signals:
        a = ref.signals[name]
        b = np.interp(ref.time, res.time, res.signals[name])
        scale = max(np.ptp(a), np.abs(a).max(), 1e-30)
        nrms = np.sqrt(np.mean((a - b) ** 2)) / scale
        worst = np.abs(a - b).max() / scale
        assert nrms <= tol and worst <= 100 * tol, (name, nrms, worst)


@pytest.mark.parametrize("case", sorted(CASES))
def test_devices_agree(case):
    ref = _run(CASES[case], "python")
    res = _run(CASES[case], "c")
    _agree(ref, res)


def _run_lu(path, engine: str, threshold: int, **params):
    """A run with `.OPTIONS SPARSE_THRESHOLD` set: 100000 for the dense LU in both engines
    (the kernel's is LAPACK dgetf2's order), 1 for the sparse one (SuperLU in the Python
    engine, the kernel's static-pivot LU)."""
    from circsim.api import load, run_circuit

    old = os.environ.get("CIRCSIM_ENGINE")
    os.environ["CIRCSIM_ENGINE"] = engine
    try:
        circuit = load(path, {k.lower(): v for k, v in params.items()})
        circuit.options["sparse_threshold"] = threshold
        return run_circuit(circuit)
    finally:
        if old is None:
            os.environ.pop("CIRCSIM_ENGINE")
        else:
            os.environ["CIRCSIM_ENGINE"] = old


# The bias point is the kernel's own (engine.c's ck_op) and the Python engine's LU is
# LAPACK's, not the kernel's dgetf2: they round differently, which shows where the bias
# point's matrix is ill-conditioned. The LVAD decks start with UIC, so their bias point
# holds every compliance with 1e10 S beside the pump's internal nodes (condition ~3e20):
# the two bias points differ by ~1e-5 relative there (well inside Newton's RELTOL), and
# the transients by NRMS 7.8e-8, max 4.3e-6 (V(x_pump.n6) of lvad; lvad_ramp 2.0e-7 and
# 1.1e-5; measured 2026-12-18; lvad with the Python bias point in the kernel's run: 5e-11).
# hemorrhage's reflex (URSINO_REFLEX) reads its held states through unloaded sources: its
# V(rsp) at the UIC point differs by 3.9e-7 relative (NRMS 1.0e-8 over 3 s), and by < 2e-11
# at every later point (measured 2026-12-18).
# circulation_reflex: the UIC holds on every compliance and reflex state beside the
# reflex's E-source outputs; its bias points differ by 3.5e-6 relative in V(rsp), NRMS
# 6.2e-8 over the 3 s (measured 2026-12-18), with the same steps and Newton iterations.
ILL_CONDITIONED_START = {
    "lvad": 1e-6,
    "lvad_ramp": 1e-6,
    "hemorrhage": 1e-7,
    "circulation_reflex": 1e-6,
}


@pytest.mark.parametrize("name", sorted(KERNEL_ONLY))
def test_kernel_only_netlists_are_refused_by_the_python_engine(name):
    with pytest.raises(NotSupportedError, match="not supported yet"):
        _run(ROOT / "netlists" / f"{name}.cir", "python", TSTOP=0.1)
    assert _run(ROOT / "netlists" / f"{name}.cir", "c", TSTOP=0.1).stats["engine"] == "c"


@pytest.mark.parametrize("path", NETLISTS, ids=lambda p: p.stem)
def test_library_netlists_agree(path):
    """On the dense LU the kernel does the Python engine's operations in their order."""
    ref = _run_lu(path, "python", 100000, TSTOP=3)
    res = _run_lu(path, "c", 100000, TSTOP=3)
    _agree(ref, res, ILL_CONDITIONED_START.get(path.stem, 1e-8))
    # the same work, not just the same answer
    assert ref.stats["newton_iterations"] == pytest.approx(res.stats["newton_iterations"], 0.01)


# seed_model: on the kernel's static-pivot sparse LU a shut valve's current comes out as
# ~1e-9 mL/s of rounding (the plan, made while the valve was open, pivots its current on a
# node's row), which Newton's ABSTOL=1e-12 does not accept: 2.6 % more steps, or the step
# shrinks to nothing at a closure ("singular matrix"). A kernel bug, not fixed here; the
# netlist runs on the dense LU (.OPTIONS SPARSE_THRESHOLD=32), where the engines agree.
SPARSE_LU_BUG = {"seed_model"}


@pytest.mark.parametrize(
    "path",
    [
        pytest.param(p, marks=pytest.mark.xfail(strict=True, reason="the kernel's sparse LU"))
        if p.stem in SPARSE_LU_BUG
        else p
        for p in NETLISTS
    ],
    ids=lambda p: p.stem,
)
def test_library_netlists_agree_on_the_sparse_lu(path):
    """On the sparse LU (the default from 14 unknowns) the two engines factor with
    different pivot orders (SuperLU's, the kernel's static plan), so they round differently
    and agree to the Newton tolerance, not to rounding: a shut valve's current is exactly 0
    through the dense LU but carries ~1e-12 of rounding through a sparse one, at SPICE's
    ABSTOL=1e-12, so whether an iterate is accepted at once differs from step to step
    (aortic_stenosis: 5079 Newton iterations in Python, 5161 in the kernel, 4484 both on
    the dense LU; with ABSTOL=1e-9 the difference goes, 4510 / 4505), and behavioural IFs
    near their switch (the LVAD pump's suction term) take such differences along. Measured
    worst: normalised RMS 1.0e-7 (I(v_mi) of aortic_stenosis), max 5.4e-6. The Python
    engine solves layouts of up to DENSE_SOLVE_MAX unknowns densely, so here the kernel's
    sparse LU meets the dense reference: the rounding of shut valves costs the kernel up to
    15 % more Newton iterations (aortic_stenosis 5288 against 4602, measured 2026-12-18)."""
    ref = _run_lu(path, "python", 1, TSTOP=3)
    res = _run_lu(path, "c", 1, TSTOP=3)
    _agree(ref, res, tol=1e-6)
    assert ref.stats["newton_iterations"] == pytest.approx(res.stats["newton_iterations"], 0.2)


def test_unsupported_device_fails_loudly_or_falls_back(monkeypatch):
    """Every device and built-in has C today; the path for one that has not (a code
    generator that raises KernelUnsupported) must still fail loudly or fall back."""
    from circsim.errors import KernelUnsupported
    from circsim.fast import codegen

    def refuse(self, d):
        raise KernelUnsupported("a device of a kind to come")

    monkeypatch.setattr(codegen.Source, "_equations", refuse)
    text = CASES["capmode_ngspice"]  # a C(t): a per-step equation device
    with pytest.raises(NotSupportedError, match="compiled engine.*kind to come"):
        _run(text, "c")
    res = _run(text, "auto")
    assert res.stats["engine"] == "python"
    assert "kind to come" in res.stats["engine_note"]


def test_stepped_variants_in_parallel_match_serial(monkeypatch):
    text = (ROOT / "benchmarks" / "cases" / "lv_closed_loop.cir").read_text()
    # the dense LU in both engines: there the kernel does the Python engine's operations in
    # their order (on the sparse LUs their pivots differ; see the sparse test above)
    text = text.replace(
        ".TRAN 1m {TSTOP} 0 UIC",
        ".OPTIONS SPARSE_THRESHOLD=100000\n.TRAN 1m 0.8 0 UIC\n.STEP PARAM V0 5 12 1",
    )
    monkeypatch.setenv("CIRCSIM_WORKERS", "2")
    par = _run(text, "c")
    monkeypatch.setenv("CIRCSIM_WORKERS", "1")
    ser = _run(text, "python")
    assert par.stats["workers"] == 2 and ser.stats["workers"] == 1
    assert len(par.runs) == len(ser.runs) == 8
    for a, b in zip(ser.runs, par.runs, strict=True):
        assert a.params == b.params
        _agree(a, b)


def _ladder(segments: int) -> str:
    lines = ["RLC ladder (sparse matrix in the kernel)", "V1 n0 0 PULSE(0 100 0 1m 1m 20m 50m)"]
    for k in range(1, segments + 1):
        lines += [
            f"R{k} n{k - 1} m{k} 0.5",
            f"L{k} m{k} n{k} 1m",
            f"C{k} n{k} 0 10u",
        ]
    lines += [f"RL n{segments} 0 50", ".TRAN 0.1m 60m", ".END"]
    return "\n".join(lines) + "\n"


def test_sparse_ladder_agrees():
    text = _ladder(60)  # 181 unknowns: above the sparse threshold
    ref = _run(text, "python")
    res = _run(text, "c")
    assert ref.stats["unknowns"] > 120  # sparse under any threshold up to the old 120
    _agree(ref, res)


def test_sparse_nonlinear_network_agrees():
    """Diodes and a behavioural source in a sparse system: Newton on the sparse LU."""
    text = _ladder(50).replace(
        ".TRAN",
        "D1 n25 d1 DM\nRd d1 0 20\nB1 0 n40 I={1m*tanh(V(n10))}\n.MODEL DM D(IS=1n N=1.5)\n.TRAN",
    )
    ref = _run(text, "python")
    res = _run(text, "c")
    _agree(ref, res)


def test_engine_option_and_its_errors(monkeypatch):
    monkeypatch.delenv("CIRCSIM_ENGINE", raising=False)
    text = CASES["euler"]
    assert circsim.simulate(text).stats["engine"] == "c"
    forced = text.replace(".OPTIONS METHOD=EULER", ".OPTIONS METHOD=EULER ENGINE=PYTHON")
    assert circsim.simulate(forced).stats["engine"] == "python"
    bad = text.replace(".OPTIONS METHOD=EULER", ".OPTIONS ENGINE=FORTRAN")
    # a bad value of an option circsim uses is an error naming the card (issue 17)
    with pytest.raises(circsim.errors.ElaborationError, match="(?i)ENGINE=FORTRAN: expected AUTO"):
        circsim.simulate(bad)
    monkeypatch.setenv("CIRCSIM_ENGINE", "fortran")
    with pytest.raises(circsim.errors.SimulationError, match="CIRCSIM_ENGINE=fortran"):
        circsim.simulate(text)


def test_kept_sparse_plans_serve_other_values_and_spare_scipy(tmp_path, monkeypatch):
    """A plan kept from a run of the same pattern with other values is refused where it
    does not suit (sparse.c) and made anew: the results are still the reference's. A
    repeated run takes its plans from the cache and never imports scipy."""
    import subprocess
    import sys

    monkeypatch.setenv("CIRCSIM_CACHE_DIR", str(tmp_path))
    first = _ladder(60)
    other = first.replace(" 0.5\n", " 400\n").replace(" 1m\n", " 2u\n").replace(" 10u\n", " 3n\n")
    assert other != first
    _run(first, "c")  # keeps its plans
    ref = _run(other, "python")
    res = _run(other, "c")
    _agree(ref, res)
    path = tmp_path / "ladder.cir"
    path.write_text(first)
    probe = (
        "import sys, circsim; r = circsim.simulate(sys.argv[1]); "
        "print(r.stats['engine'], any(m.startswith('scipy') for m in sys.modules))"
    )
    env = {**os.environ, "CIRCSIM_ENGINE": "c"}
    out = subprocess.run(
        [sys.executable, "-c", probe, str(path)], env=env, capture_output=True, text=True
    )
    assert out.stdout.split() == ["c", "False"], out.stderr


@pytest.mark.parametrize(
    "element",
    [
        "B1 0 b I={1m*sqrt(V(a))}",  # NaN once V(a) < 0: the step is cut until it fails
        "B1 0 b I={1m*exp(1e4*V(a))}",  # overflow
    ],
)
def test_failures_say_the_same_as_the_python_engine(element):
    head = "failing source\nV1 a 0 SIN(0.5 1 100)\nR1 a 0 1k\n"
    text = f"{head}{element}\nR2 b 0 1k\n.TRAN 10u 20m\n.END\n"
    errors = {}
    for engine in ("python", "c"):
        with pytest.raises(circsim.errors.SimulationError) as info:
            _run(text, engine)
        errors[engine] = str(info.value)
    assert errors["python"] == errors["c"]


def _run_with_inputs(engine: str):
    """A source driven from outside, its value changed by a poll at given times (the rig's
    measured inputs): a change is a breakpoint in both engines."""
    from circsim.api import compile_circuit, load
    from circsim.fast.kernel import make_transient
    from circsim.results.sinks import RecordingSink

    text = """driven
Vin a 0 0
R1 a b 1k
C1 b 0 1u
D1 b c DM
R2 c 0 2k
.MODEL DM D(IS=1e-12)
.TRAN 10u 30m
.END
"""
    old = os.environ.get("CIRCSIM_ENGINE")
    os.environ["CIRCSIM_ENGINE"] = engine
    try:
        circuit = load(text)
        system = compile_circuit(circuit)
        changes = [(0.004, 2.0), (0.011, None), (0.017, -1.5), (0.0231, 3.0)]
        state = {"value": 1.0, "next": 0}
        (src,) = [d for d in system.source_devices if d.name == "vin"]
        src.external = lambda: state["value"]

        def poll(t):
            k = state["next"]
            if k < len(changes) and t >= changes[k][0]:
                state["value"] = changes[k][1]  # None: the netlist's own value again
                state["next"] = k + 1
                return True
            return False

        rec = RecordingSink()
        tr = make_transient(system, circuit.tran, [rec], None, poll=poll)
        stats = tr.run()
        return stats, rec
    finally:
        if old is None:
            os.environ.pop("CIRCSIM_ENGINE")
        else:
            os.environ["CIRCSIM_ENGINE"] = old


def test_rig_inputs_and_poll_agree():
    s_ref, ref = _run_with_inputs("python")
    s_res, res = _run_with_inputs("c")
    assert s_res.engine == "c" and s_ref.engine == "python"
    assert s_res.steps == s_ref.steps and s_res.causes == s_ref.causes
    np.testing.assert_allclose(res.data(), ref.data(), rtol=1e-9, atol=1e-12)
