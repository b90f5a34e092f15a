"""Bad circuits get named diagnostics through `circsim run`: exit status, message, no
traceback. Loops of voltage sources and inductors name the elements; nodes without a DC
path get the documented GMIN shunt with a warning naming them (and a truly floating pair
then fails naming the node); Newton failures name the time, the unknown and the device.
"""

from __future__ import annotations

import subprocess
import sys

import pytest


def circsim_run(tmp_path, deck: str) -> subprocess.CompletedProcess:
    src = tmp_path / "bad.cir"
    src.write_text(deck)
    proc = subprocess.run(
        [sys.executable, "-m", "circsim.cli", "run", str(src), "-o", str(tmp_path / "o.csv")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    return proc


@pytest.mark.parametrize(
    ("deck", "names", "line"),
    [
        (
            "two sources in parallel\nV1 a 0 1\nV2 a 0 2\nR1 a 0 1k\n.TRAN 1u 1m\n.END\n",
            ["v1", "v2"],
            ":3:",
        ),
        (
            "V, V and E around a loop\nV1 a 0 1\nV2 a b 2\nE1 b 0 a 0 1\nR1 a 0 1k\n"
            ".TRAN 1u 1m\n.END\n",
            ["v1", "v2", "e1"],
            ":4:",
        ),
        (
            "an inductor across a source (a loop at DC)\nV1 a 0 1\nL1 a 0 1m\n.TRAN 1u 1m\n.END\n",
            ["v1", "l1"],
            ":3:",
        ),
    ],
    ids=["V-V", "V-V-E", "V-L"],
)
def test_voltage_source_loop_names_the_elements(tmp_path, deck, names, line) -> None:
    proc = circsim_run(tmp_path, deck)
    assert proc.returncode == 1, proc.stderr
    msg = proc.stderr.lower()
    assert "loop" in msg and all(n in msg for n in names), proc.stderr
    assert line in proc.stderr  # file:line:column of the card that closes the loop


def test_no_dc_path_warns_naming_the_nodes(tmp_path) -> None:
    """x and y hang off the circuit through a capacitor only: the operating point gets a
    GMIN shunt (documented) and the run goes on, with a warning naming both nodes."""
    proc = circsim_run(
        tmp_path,
        "capacitively coupled island\nV1 a 0 1\nR1 a 0 1k\nR2 x y 1k\nC1 y a 1u\n"
        ".TRAN 1u 1m\n.END\n",
    )
    assert proc.returncode == 0, proc.stderr
    warn = [ln for ln in proc.stderr.splitlines() if "warning" in ln.lower()]
    assert warn and "x" in warn[0] and "y" in warn[0] and "dc path" in warn[0].lower()


def test_floating_pair_fails_naming_the_node(tmp_path) -> None:
    proc = circsim_run(
        tmp_path, "floating resistor\nV1 a 0 1\nR1 a 0 1k\nR2 x y 1k\n.TRAN 1u 1m\n.END\n"
    )
    assert proc.returncode == 1, proc.stderr
    err = proc.stderr.lower()
    assert "error" in err and ("v(x)" in err or "v(y)" in err), proc.stderr


def test_operating_point_without_solution(tmp_path) -> None:
    # V(a)/1k + 1 + V(a)^2 = 0 has no real root
    proc = circsim_run(tmp_path, "no solution\nR1 a 0 1k\nB1 a 0 I={1 + V(a)*V(a)}\n.OP\n.END\n")
    assert proc.returncode == 1, proc.stderr
    err = proc.stderr.lower()
    assert "operating point" in err and "v(a)" in err, proc.stderr
    # where ngspice would try its transient operating point, circsim says it has none
    # (ngspice's TI op-amp example decks, TLV9002/TLV6001, reach theirs only that way)
    assert "'optran'" in err and "not supported yet" in err, proc.stderr


def test_newton_failure_in_transient_names_time_node_device(tmp_path) -> None:
    # the B source loses its solution once V(in) rises at 0.5 ms
    proc = circsim_run(
        tmp_path,
        "no solution after 0.5 ms\nV1 in 0 PULSE(0 1 0.5m 1u 1u 1 2)\nR1 a 0 1k\n"
        "B1 a 0 I={V(in)*(1 + V(a)*V(a))}\n.TRAN 1u 1m\n.END\n",
    )
    assert proc.returncode == 1, proc.stderr
    err = proc.stderr.lower()
    assert "newton" in err and "t=0.0005" in err and "v(a)" in err and "b1" in err, proc.stderr


@pytest.mark.parametrize(
    ("card", "what"),
    [("R3 b 0 {1k + ddt(V(a))}", "ddt"), ("C3 b 0 {1u + SDT(V(a))}", "sdt")],
    ids=["ddt", "sdt"],
)
def test_unsupported_function_names_the_card(tmp_path, card, what) -> None:
    """Not done yet fails loudly, at the card (engine-bugs.md #8): ddt/sdt run in E/G/B
    sources (tests/analytic/test_stateful.py), not in an R, C or L value."""
    deck = f"unsupported\nV1 a 0 SIN(0 1 1k)\nR1 a 0 1k\n{card}\nR2 b 0 1k\n.TRAN 1u 1m\n.END\n"
    proc = circsim_run(tmp_path, deck)
    assert proc.returncode == 1, proc.stderr
    assert "not supported yet" in proc.stderr and what in proc.stderr.lower()
    assert "bad.cir:4:" in proc.stderr and card in proc.stderr, proc.stderr


# A behavioural R, C or L whose value reaches 0 or goes non-finite: the error names the
# element, its card and the time, in the bias point and mid-run.
VALUE_FAULTS = {
    "R zero at t=0": ("V1 a 0 1\nR1 a 0 {time}\n", "the resistance of r1 is 0 at t=0 s", 3),
    "R zero at the guess": (
        "V1 a 0 PWL(0 1 1 -1)\nR1 a 0 {V(a)}\n",
        "the resistance of r1 is 0 at t=0 s",
        3,
    ),
    "R nan mid-run": (
        "V1 a 0 SIN(0 1 1)\nR1 a b {sqrt(0.5-time)}\nR2 b 0 1\n",
        "the resistance of r1 is nan at t=0.5",
        3,
    ),
    "L nan mid-run": (
        "V1 a 0 SIN(0 1 1)\nL1 a b {sqrt(0.3-time)}\nR2 b 0 1\n",
        "the inductance of l1 is nan at t=0.3",
        3,
    ),
    "C inf at t=0": (
        "V1 a 0 SIN(0 1 1)\nR1 a b 1\nC1 b 0 {1/time}\n",
        "the capacitance of c1 is inf at t=0 s",
        4,
    ),
}


@pytest.mark.parametrize("case", sorted(VALUE_FAULTS))
def test_behavioural_value_at_zero_or_not_finite_names_element_and_time(case) -> None:
    from circsim.api import simulate
    from circsim.errors import SimulationError

    body, words, line = VALUE_FAULTS[case]
    with pytest.raises(SimulationError) as err:
        simulate(f"value fault\n{body}.TRAN 1m 1\n.END\n")
    assert words in err.value.message, err.value.message
    assert "must stay nonzero and finite" in err.value.message
    assert err.value.pos is not None and err.value.pos.line == line


def test_behavioural_value_fault_through_the_cli(tmp_path) -> None:
    proc = circsim_run(
        tmp_path, "t\nV1 a 0 SIN(0 1 1)\nR1 a b 1\nC1 b 0 {1/time}\n.TRAN 1m 1\n.END\n"
    )
    assert proc.returncode == 1
    assert ":4:1: error: the capacitance of c1 is inf at t=0 s" in proc.stderr, proc.stderr
    assert "Warning" not in proc.stderr, proc.stderr  # no numpy noise before the message


def test_overflowed_flags_what_is_not_a_result():
    """stepping.overflowed, the check of every output chunk: NaN, ±inf and beyond ±OVERFLOW
    anywhere are an overflow; the bound itself and an empty chunk are not."""
    import numpy as np

    from circsim.fast.stepping import OVERFLOW, overflowed

    assert not overflowed(np.ones((4, 3))) and not overflowed(np.zeros((0, 3)))
    for v, bad in [(np.nan, True), (np.inf, True), (-np.inf, True), (2 * OVERFLOW, True)]:
        for sign in (1.0, -1.0):
            block = np.ones((4, 3))
            block[2, 1] = sign * v
            assert overflowed(block) == bad, (sign, v)
    assert not overflowed(np.array([[OVERFLOW, -OVERFLOW]]))
