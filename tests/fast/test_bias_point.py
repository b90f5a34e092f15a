"""The kernel's bias point (engine.c's ck_op) against the reference's (reference/bias.py).

Every circuit tests/fast compiles (the device cases, the shipped netlists, the sparse
ladders, the random networks) has its bias point solved by the kernel and by the same
algorithm in Python on the devices' Python loads, on systems of their own, as the
transient starts (holds of .IC/IC=, UIC) and as `.OP` takes it (sources at their DC
values). The two must agree to Newton's tolerance (RELTOL·|x| plus VNTOL or ABSTOL: both
are converged iterates of the same equations, rounded by different LUs), take the same
path (plain Newton, gmin stepping, source stepping) and leave the ideal valves and
switches in the same states. Circuits that need gmin and source stepping (a short ITL1),
.NODESET, .IC holds and the failures are checked too, failures by their message.
"""

import sys
from pathlib import Path

import numpy as np
import pytest
from decks import CASES, NETLISTS, ladder
from reference.bias import PythonBias

from circsim.api import compile_circuit, load
from circsim.errors import SimulationError
from circsim.fast.holds import G_HOLD, hold_entries
from circsim.fast.kernel import Kernel, compiled
from circsim.native import build

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "ngspice"))

from test_random_nonlinear import nonlinear_deck  # noqa: E402
from test_random_valves import valve_deck  # noqa: E402

pytestmark = pytest.mark.skipif(
    build.compiler() is None, reason="no C compiler: the compiled kernel cannot be built"
)

CASES_DIR = Path(__file__).resolve().parents[1] / "ngspice" / "cases"
SPARSE_NONLINEAR = ladder(50).replace(
    ".TRAN",
    "D1 n25 d1 DM\nRd d1 0 20\nB1 0 n40 I={1m*tanh(V(n10))}\n.MODEL DM D(IS=1n N=1.5)\n.TRAN",
)

DECKS = {
    **{f"case_{k}": v for k, v in CASES.items()},
    **{f"netlist_{p.stem}": p for p in NETLISTS},
    "ladder_60": ladder(60),
    "sparse_nonlinear": SPARSE_NONLINEAR,
    **{f"random_shockley_{s}": nonlinear_deck(s)[0] for s in (11, 12)},
    **{f"random_valves_{s}": valve_deck(s)[0] for s in (11, 12)},
    # sparse, UIC, .IC on a node an E source drives (no diagonal entry in the pattern)
    "ic_on_e_driven_node": (CASES_DIR / "lv_ideal_valves" / "case.cir").read_text(),
    "nodeset_and_ic": """held and nudged starts
V1 a 0 5
R1 a b 1k
D1 b c DM
R2 c 0 1k
C1 c 0 1u IC=0.2
R3 b d 10k
C2 d 0 1u
L1 d e 1m IC=1m
R4 e 0 100
.IC V(b)=1.5
.NODESET V(d)=0.3
.MODEL DM D(IS=1e-14)
.TRAN 10u 1m
.END
""",
}


def _system(deck):
    circuit = load(deck, {"tstop": 3} if isinstance(deck, Path) else None)
    return compile_circuit(circuit), circuit


def _uic(deck) -> bool:
    tran = _system(deck)[1].tran
    return bool(tran and (tran.uic or tran.skipbp))


def _both(deck, **how):
    """(x, stats, valve states) from the Python reference and from the kernel."""
    out = []
    for make in (PythonBias, _kernel):
        system, _ = _system(deck)
        x, st = make(system).op(0.0, **how)
        out.append((x, st, [d.on for d in system.event_devices], system))
    return out


def _kernel(system):
    return Kernel(system, *compiled(system))


def _assert_close(py, ker, uic=True):
    (xp, sp, vp, system), (xc, sc, vc, _) = py, ker
    opts = system.options
    atol = np.where(system.is_node, opts.vntol, opts.abstol)
    held = [d for d in system.devices if d.initial_condition == "current"]
    if any(uic or d.element.ic is not None for d in held):
        # UIC holds every inductor's current with G_HOLD on its branch row, so a node
        # between held inductors in series (the LVAD pump's) is fixed only by G_HOLD times
        # the rounding of the common current: both solves get that noise, differently
        atol = atol + G_HOLD * 8 * np.finfo(float).eps * np.abs(xp[~system.is_node]).max()
    tol = opts.reltol * np.maximum(np.abs(xp), np.abs(xc)) + atol
    bad = np.abs(xp - xc) > tol
    where = [system.ix.describe(int(i)) for i in np.where(bad)[0][:5]]
    assert not bad.any(), (where, xp[bad][:5], xc[bad][:5])
    assert sp["op_method"] == sc["op_method"]
    assert vp == vc


@pytest.mark.parametrize("name", sorted(DECKS))
def test_transient_bias_point_agrees(name):
    """As `.TRAN` starts: .IC and IC= held, UIC's consistent start where asked."""
    uic = _uic(DECKS[name])
    _assert_close(*_both(DECKS[name], hold_ic=True, uic=uic), uic=uic)


@pytest.mark.parametrize("name", sorted(DECKS))
def test_dc_operating_point_agrees(name):
    """As `.OP` and `.DC` take it: every source at its DC value where one is given."""
    _assert_close(*_both(DECKS[name], hold_ic=True, dc_values=True), uic=False)


HARD = """a diode string at ~100 A: Newton needs more than ITL1 iterations
V1 a 0 100
R1 a n0 1
D1 n0 n1 DM
D2 n1 n2 DM
D3 n2 0 DM
.MODEL DM D(IS=1e-14 N=1)
.OPTIONS ITL1={itl1}
.OP
.END
"""


# Newton alone diverges on the arctangent from 0 V; a large conductance to ground first
# (gmin stepping) leads it to the root, 1 + tan(1)/3 V
ATAN = "arctangent\nI1 0 a DC 1m\nB1 a 0 I={1m*atan(3*(V(a)-1))}\nR1 a 0 1meg\n.OP\n.END\n"


@pytest.mark.parametrize(
    ("deck", "method"),
    [(ATAN, "gmin stepping"), (HARD.replace("{itl1}", "4"), "source stepping")],
    ids=["gmin", "source"],
)
def test_stepping_paths_agree(deck, method):
    py, ker = _both(deck, hold_ic=True, dc_values=True)
    assert py[1]["op_method"] == method
    assert py[1]["op_iterations"] == ker[1]["op_iterations"]
    _assert_close(py, ker)


@pytest.mark.parametrize(
    "deck",
    [
        "no solution\nR1 a 0 1k\nB1 a 0 I={1 + V(a)*V(a)}\n.OP\n.END\n",
        "singular\nV1 a 0 1\nR1 a b 1k\nE1 b 0 VALUE={V(b)}\nR2 b 0 1k\n.OP\n.END\n",
    ],
    ids=["newton", "singular"],
)
def test_failures_say_the_same(deck):
    errors = []
    for make in (PythonBias, _kernel):
        system, _ = _system(deck)
        with pytest.raises(SimulationError) as info:
            make(system).op(0.0, hold_ic=True, dc_values=True)
        errors.append(str(info.value))
    assert errors[0] == errors[1]
    assert "operating point" in errors[0] or "singular" in errors[0]


def _device_classes():
    from circsim import registry
    from circsim.devices.base import Device

    registry._load()  # every device module
    todo, seen = [Device], []
    while todo:
        cls = todo.pop()
        seen.append(cls)
        todo.extend(cls.__subclasses__())
    return seen


def test_the_product_path_loads_no_python_device(monkeypatch):
    """.OP, .DC and the transient evaluate no device in Python: every device's Python
    `update`, `load`, `switching` and `flow` (the reference's) refuse to run."""
    import circsim

    def refuse(*args, **kwargs):
        raise AssertionError("a Python device evaluation on the product path")

    for cls in _device_classes():
        for name in ("update", "load", "switching", "flow"):
            if name in vars(cls):
                monkeypatch.setattr(cls, name, refuse)
    deck = CASES["valves"].replace(".TRAN 50u 60m", ".OP\n.DC V1 -1 1 0.1\n.TRAN 50u 20m")
    assert deck != CASES["valves"]
    r = circsim.simulate(deck)
    assert r.stats["valve_flips"] > 0
    assert r.stats["engine"] == "c"
    assert r.analyses["op"].stats["engine"] == "c"
    assert r.analyses["dc"].stats["engine"] == "c"


def test_holds_stay_inside_the_matrix():
    """A held node without a diagonal in the sparse pattern is not held (the kernel wrote
    outside the matrix there, and a Python np.add.at added it to the last entry)."""
    system, circuit = _system(DECKS["ic_on_e_driven_node"])
    assert system.layout.sparse and circuit.ic
    for nodeset in (False, True):
        pos, _, _ = hold_entries(system, True, nodeset, uic=True)
        assert len(pos) and (pos >= 0).all()
