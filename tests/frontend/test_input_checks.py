"""Input that is checked before it runs, and results that overflow are errors (issue 17).

`circsim check` used to accept what `run` then rejected (option domains, loops of voltage
sources) or ran to a wrong answer (GMIN=-1, negative C or L, {log(0)}), and a diode with
N=0.01 across a source returned I = -3.2e295 A with exit 0. Oracles: the exit status and
the message (the card's file:line, the element's name); a FIFO or /dev/zero as the
netlist must be refused, not read forever (in a child process with a timeout, so a
regression cannot hang the suite).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from circsim.cli import main

ROOT = Path(__file__).resolve().parents[2]

BASE = "t\nV1 a 0 1\nR1 a b 1k\n{extra}\n.TRAN 1m 10m\n.END\n"


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "in.cir"
    p.write_text(text)
    return p


def _both(tmp_path, capsys, text: str) -> list[tuple[str, int, str]]:
    """(command, exit status, stderr) of `check` and of `run` on `text`."""
    p = _write(tmp_path, text)
    out = []
    for cmd in (["check", str(p)], ["run", str(p), "-q", "-o", str(tmp_path / "o.csv")]):
        rc = main(cmd)
        out.append((cmd[0], rc, capsys.readouterr().err))
    return out


@pytest.mark.parametrize(
    "option,said",
    [
        ("METHOD=nosuch", "expected TRAP, GEAR or EULER"),
        ("RELTOL=-1", "expected a positive number"),
        ("ABSTOL=NaN", "expected a positive number"),
        ("GMIN=-1", "expected zero or a positive number"),
        ("GMIN=NaN", "expected zero or a positive number"),
        ("TRTOL=0", "expected a positive number"),
        ("ITL1=0", "expected a whole number of at least 1"),
        ("ITL4=2.5", "expected a whole number of at least 1"),
        ("VNTOL=inf", "expected a positive number"),
    ],
)
def test_option_domains_are_checked_by_check_and_run(tmp_path, capsys, option, said):
    text = BASE.format(extra=f"C1 b 0 1u\n.OPTIONS {option}")
    for cmd, rc, err in _both(tmp_path, capsys, text):
        assert rc == 1, (cmd, err)
        assert "in.cir:5:" in err and said in err and "internal error" not in err, (cmd, err)


def test_a_zero_gmin_is_allowed(tmp_path, capsys):
    text = BASE.format(extra="C1 b 0 1u\n.OPTIONS GMIN=0")
    for cmd, rc, err in _both(tmp_path, capsys, text):
        assert rc == 0, (cmd, err)


def test_a_loop_of_voltage_sources_is_found_by_check(tmp_path, capsys):
    text = BASE.format(extra="V2 a 0 2")
    for cmd, rc, err in _both(tmp_path, capsys, text):
        assert rc == 1 and "in.cir:4:1:" in err and "loop of voltage sources" in err, (cmd, err)


@pytest.mark.parametrize("card,what", [("C1 b 0 -1u", "capacitance"), ("L1 b 0 -1m", "inductance")])
def test_negative_c_and_l_are_refused(tmp_path, capsys, card, what):
    name = card.split()[0].lower()
    for cmd, rc, err in _both(tmp_path, capsys, BASE.format(extra=card)):
        assert rc == 1 and f"in.cir:4:1: error: {name}: {what} is negative" in err, (cmd, err)


@pytest.mark.parametrize(
    "value,why",
    [
        ("{0/0}", "division by zero"),
        ("{log(0)}", "log of zero"),
        ("{sqrt(-1)}", "sqrt of a negative number"),
        ("{exp(1000)}", "overflow in exp(1000)"),
        ("{1/0}", "division by zero"),
    ],
)
def test_values_without_a_finite_value_name_the_element_and_line(tmp_path, capsys, value, why):
    text = BASE.format(extra=f"R2 b 0 {value}")
    for cmd, rc, err in _both(tmp_path, capsys, text):
        assert rc == 1, (cmd, err)
        assert "in.cir:4:" in err
        assert f"error: r2: resistance {value} has no finite value: {why}" in err


def test_a_non_finite_value_in_a_subcircuit_names_the_instance_element(tmp_path, capsys):
    text = (
        "t\n.SUBCKT cell p\nR1 p 0 {1/k}\n.ENDS\n.PARAM k=0\nV1 a 0 1\nX1 a cell\n"
        ".TRAN 1m 10m\n.END\n"
    )
    rc = main(["check", str(_write(tmp_path, text))])
    err = capsys.readouterr().err
    assert rc == 1 and "in.cir:3:" in err and "x1.r1: resistance" in err, err


def test_a_diode_whose_current_overflows_is_an_error(tmp_path, capsys):
    text = "t\nV1 a 0 1\nD1 a 0 dd\n.model dd D(N=0.01)\n.TRAN 1m 10m\n.END\n"
    rc = main(["run", str(_write(tmp_path, text)), "-q", "-o", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 1, err  # used to exit 0 with I(v1) = -3.2e295
    assert "the solution overflowed at t=0 s: I(v1) = " in err and "d1: its" in err
    assert not (tmp_path / "o.csv").exists()


def test_a_source_that_overflows_at_run_time_is_named(tmp_path, capsys):
    text = "t\nR1 a 0 1\nB1 a 0 I={exp(1e5*time)}\n.TRAN 1u 10m\n.END\n"
    rc = main(["run", str(_write(tmp_path, text)), "-q", "-o", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 1, err
    # was "singular matrix: … do not determine unknown location"
    assert "unknown location" not in err and "b1: its source value" in err, err
    assert (tmp_path / "o.partial.csv").exists()


def _check_in_child(path: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "circsim.cli", "check", path],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,  # reading a FIFO with no writer used to block forever
    )


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")
def test_a_fifo_as_netlist_is_refused(tmp_path):
    fifo = tmp_path / "pipe.cir"
    os.mkfifo(fifo)
    proc = _check_in_child(str(fifo))
    assert proc.returncode == 1
    assert f"not a netlist file (not a regular file: a pipe, device or socket): {fifo}" in (
        proc.stderr
    )


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_dev_zero_as_netlist_is_refused():
    proc = _check_in_child("/dev/zero")  # used to read without end
    assert proc.returncode == 1 and "not a regular file" in proc.stderr


def test_an_include_that_is_a_fifo_is_refused(tmp_path, capsys):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this system")
    os.mkfifo(tmp_path / "parts.inc")
    text = BASE.format(extra=".INCLUDE parts.inc")
    rc = main(["check", str(_write(tmp_path, text))])
    assert rc == 1 and "not a regular file" in capsys.readouterr().err


def test_a_pwl_file_that_is_a_fifo_is_refused_not_missing(tmp_path, capsys):
    # it said "PWL file not found" of a FIFO that was right there
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this system")
    os.mkfifo(tmp_path / "wave.txt")
    text = BASE.format(extra="I9 0 a PWL FILE=wave.txt")
    rc = main(["check", str(_write(tmp_path, text))])
    err = capsys.readouterr().err
    assert rc == 1 and "PWL file wave.txt is not a regular file" in err, err
    assert "not found" not in err


def _base36(k: int) -> str:
    digits = ""
    while True:
        k, d = divmod(k, 36)
        digits = "0123456789abcdefghijklmnopqrstuvwxyz"[d] + digits
        if not k:
            return digits


def _flat(n: int) -> str:
    """V1 then n-1 elements of an RC ladder, node names in base 36 (500,000 fit 10 MB)."""
    lines, k = ["flat", "V1 1 0 1"], 1
    while len(lines) - 1 < n:
        a, b = _base36(k), _base36(k + 1)
        lines.append(f"R{a} {a} {b} 1")
        if len(lines) - 1 < n:
            lines.append(f"C{a} {b} 0 1u")
        k += 1
    return "\n".join([*lines, ".TRAN 1u 10u", ".END"]) + "\n"


def test_a_flat_netlist_over_the_element_limit_is_a_clean_error(tmp_path, capsys, monkeypatch):
    import circsim.elaborate.elaborator as elab

    monkeypatch.setattr(elab, "MAX_ELEMENTS", 40)  # the same code path as 500,001 elements
    rc = main(["check", str(_write(tmp_path, _flat(41)))])
    err = capsys.readouterr().err
    assert rc == 1 and "the netlist has 41 elements; the limit is 40" in err, err
    assert "internal error" not in err  # was "max() arg is an empty sequence"


def test_a_flat_netlist_at_the_element_limit_checks(tmp_path, capsys, monkeypatch):
    # The limits admit a 500,000-element netlist: that many elements, and their text (short
    # names) under the byte limit. Checking one takes minutes, the front end's cost per
    # element being flat (benchmarks/frontend_scale.py --sizes 500000 measures it); here
    # the limit's boundary on the same code path at 10,000: exactly the limit checks (one
    # more is refused: the test below).
    import circsim.elaborate.elaborator as elab
    from circsim.netlist.parser import MAX_BYTES

    assert elab.MAX_ELEMENTS >= 500_000
    assert len(_flat(500_000).encode()) <= MAX_BYTES
    monkeypatch.setattr(elab, "MAX_ELEMENTS", 10_000)
    path = _write(tmp_path, _flat(10_000))
    assert main(["check", str(path)]) == 0, capsys.readouterr().err
    assert "elements: 10000" in capsys.readouterr().out
