"""The lossless transmission line T against its closed forms (the lattice of reflections).

A line of impedance Z0 driven through Rs by a PULSE p(t) and loaded by RL launches
v+ = Z0/(Z0+Rs)·p; with ΓL = (RL−Z0)/(RL+Z0) and ΓS = (Rs−Z0)/(Rs+Z0) the port voltages
are exact sums of delayed copies of v+ (`lattice`). A PULSE is piecewise linear, and the
line's corners are breakpoints, so the transient is exact up to rounding: the tolerances
are 1e-9 of the range. The transient runs on the compiled kernel only; under the Python
engine (tests/engines.py runs this directory under both) each transient test checks that
the Python engine refuses it plainly instead.
"""

from __future__ import annotations

import closed_form as cf
import numpy as np
import pytest

from circsim.errors import NetlistError

EXACT = 1e-9


def pulse(t, td=1e-9, tr=0.1e-9, pw=2e-9, tf=0.1e-9):
    """PULSE(0 1 td tr tf pw) with no repetition."""
    s = np.asarray(t, dtype=float) - td
    up = np.clip(s / tr, 0.0, 1.0)
    down = np.clip((s - tr - pw) / tf, 0.0, 1.0)
    return up - down


def lattice(t, rs, rl, z0, td, port, p=pulse, n=40):
    """The exact port voltage (port 1 or 2) of the line by the sum over its reflections."""
    vplus = z0 / (z0 + rs)
    gl = (rl - z0) / (rl + z0) if np.isfinite(rl) else 1.0
    gs = (rs - z0) / (rs + z0)
    t = np.asarray(t, dtype=float)
    v = np.zeros_like(t) if port == 2 else vplus * p(t)
    for k in range(n):
        r = (gl * gs) ** k
        if port == 2:
            v = v + (1 + gl) * r * vplus * p(t - (2 * k + 1) * td)
        else:
            v = v + gl * (1 + gs) * r * vplus * p(t - (2 * k + 2) * td)
    return v


def deck(rs: float, load: str, line: str = "Z0=50 TD=3n", tran: str = ".TRAN 0.05n 20n") -> str:
    return "\n".join(
        [
            "line",
            "V1 in 0 PULSE(0 1 1n 0.1n 0.1n 2n 100n)",
            f"R1 in a {rs}",
            f"T1 a 0 b 0 {line}",
            load,
            tran,
            ".END",
        ]
    )


def transient(text: str):
    """The run, on the kernel (its stats say so)."""
    r = cf.run(text)
    for run in r.runs or [r]:
        assert run.stats["engine"] == "c"
    return r


def test_matched_line_delays_a_pulse_by_td_exactly() -> None:
    td = 3.0123e-9  # off the TSTEP grid: the corners below are not reached by chance
    r = transient(deck(50, "R2 b 0 50", line="Z0=50 TD=3.0123n"))
    cf.assert_close(r, "V(a)", lambda t: 0.5 * pulse(t), EXACT, EXACT)
    cf.assert_close(r, "V(b)", lambda t: 0.5 * pulse(t - td), EXACT, EXACT)
    # the pulse's four corners, TD later, are time points of the run (the values between
    # points are exact without them; the waveform drawn through the points is not)
    for corner in (1e-9, 1.1e-9, 3.1e-9, 3.2e-9):
        assert np.min(np.abs(r.time - (corner + td))) <= 1e-21, corner
    cf.assert_work(r, 450, 1)  # 400 TMAX steps and two at each of the 8 corners


def test_open_line_reflects_the_wave_back_doubled() -> None:
    # nothing at b: port 2 carries no current, V(b) is twice the incident wave and the
    # reflection reaches a 2·TD after the launch (the matched source absorbs it)
    r = transient(deck(50, ".PROBE V(in) V(a) V(b) I(T1)"))
    cf.assert_close(r, "V(b)", lambda t: pulse(t - 3e-9), EXACT, EXACT)
    cf.assert_close(r, "V(a)", lambda t: 0.5 * pulse(t) + 0.5 * pulse(t - 6e-9), EXACT, EXACT)
    assert np.max(np.abs(r["I(T1)"] - (r["V(in)"] - r["V(a)"]) / 50)) < 1e-15


def test_mismatched_ends_ring_as_the_lattice_says() -> None:
    # the echoes shrink by 1/9 a round trip; a corner that interpolation over one step
    # misses by less than RELTOL of the wave is not made a breakpoint (engine.c
    # dl_record), so from the fourth echo on the values are within that, not exact
    # (measured: max 2e-7 of the range at 40 ns)
    r = transient(deck(25, "R2 b 0 100", tran=".TRAN 0.05n 40n"))
    for port, sig in ((1, "V(a)"), (2, "V(b)")):
        cf.assert_close(r, sig, lambda t, p=port: lattice(t, 25, 100, 50, 3e-9, p), 1e-6, 1e-5)


def test_f_and_nl_give_the_delay() -> None:
    # TD = NL/F: 0.25/250 MHz = 1 ns, and NL=0.5 at 250 MHz is 2 ns
    for line, td in (("Z0=50 F=250meg", 1e-9), ("ZO=50 F=250meg NL=0.5", 2e-9)):
        r = transient(deck(50, "R2 b 0 50", line=line))
        cf.assert_close(r, "V(b)", lambda t, td=td: 0.5 * pulse(t - td), EXACT, EXACT)


def test_the_record_and_the_corner_list_grow() -> None:
    # a delay of 2000 steps (the record starts at 256 rows) and a pulse train with ~400
    # corners in flight (the corner list starts at 64)
    def train(t):
        per = 0.5e-9
        s = np.asarray(t) % per
        return np.clip(s / 0.1e-9, 0, 1) - np.clip((s - 0.3e-9) / 0.1e-9, 0, 1)

    text = "\n".join(
        [
            "long line, fast train",
            "V1 in 0 PULSE(0 1 0 0.1n 0.1n 0.2n 0.5n)",
            "R1 in a 50",
            "T1 a 0 b 0 Z0=50 TD=50n",
            "R2 b 0 50",
            ".TRAN 0.025n 60n",
            ".END",
        ]
    )
    r = transient(text)
    cf.assert_close(r, "V(b)", lambda t: 0.5 * train(t - 50e-9) * (t >= 50e-9), EXACT, EXACT)


def test_bias_point_is_a_short_between_the_ports() -> None:
    # both engines: 2 V through 10 Ω into 30 Ω across port 2 (whose reference c is not
    # port 1's: the line joins v(a) to v(b, c) and i1 to −i2, not the references)
    r = cf.run(
        "dc\nV1 in 0 2\nR1 in a 10\nT1 a 0 b c Z0=50 TD=1u\nR2 b c 30\nR3 c 0 1k\n"
        ".PROBE V(a) V(b) V(c) I(T1)\n.OP\n.END"
    )
    assert r["V(a)"][0] == pytest.approx(1.5, rel=1e-12)
    assert r["V(b)"][0] - r["V(c)"][0] == pytest.approx(1.5, rel=1e-12)
    assert r["V(c)"][0] == pytest.approx(0.0, abs=1e-12)
    assert r["I(T1)"][0] == pytest.approx(0.05, rel=1e-12)


@pytest.mark.parametrize(
    "line, message",
    [
        ("T1 a 0 b 0 TD=1n", "Z0= .* must be given"),
        ("T1 a 0 b 0 Z0=50", "give TD= .* or F="),
        ("T1 a 0 b 0 Z0=-5 TD=1n", "Z0 must be positive"),
        ("T1 a 0 b 0 Z0=50 TD=0", "delay TD must be positive"),
        ("T1 a 0 b 0 Z0=50 TD=1n IC=0,0,0,0", "not supported yet: initial conditions"),
        ("T1 a 0 b 0 Z0=50 TD=1n 7", "unexpected field"),
    ],
)
def test_bad_cards_say_where(line: str, message: str) -> None:
    with pytest.raises(NetlistError, match=message) as exc:
        cf.run(f"bad\nR1 a 0 1\n{line}\nR2 b 0 1\n.OP\n.END")
    assert exc.value.pos is not None and exc.value.pos.line == 3


def test_stepped_delays_each_delay_exactly() -> None:
    # .STEP variants share the kernel library: each run binds its own delay and waves
    text = deck(50, "R2 b 0 50", line="Z0={ZL} TD={TDL}").replace(
        "line\n", "line\n.PARAM TDL=3n ZL=50\n.STEP PARAM TDL LIST 2n 3.3n 4n\n", 1
    )
    r = transient(text)
    assert [run.params["tdl"] for run in r.runs] == [2e-9, 3.3e-9, 4e-9]
    for run in r.runs:
        td = run.params["tdl"]
        cf.assert_close(run, "V(b)", lambda t, td=td: 0.5 * pulse(t - td), EXACT, EXACT)


def test_dc_sweep_sees_the_short() -> None:
    r = cf.run("dc\nV1 in 0 1\nR1 in a 10\nT1 a 0 b 0 Z0=50 TD=1n\nR2 b 0 30\n.DC V1 0 4 1\n.END")
    np.testing.assert_allclose(r["V(b)"], 0.75 * np.arange(5), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r["V(a)"], r["V(b)"], rtol=1e-12, atol=1e-15)
