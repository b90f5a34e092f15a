""".OPTIONS INTERP against ngspice 39 running the same deck with the same option.

ngspice's INTERP writes its output at TSTART + k·TSTEP (and TSTOP), linearly interpolated
between its accepted steps. The deck is run by both; the time points must be the same grid
(ngspice accumulates t += TSTEP, so its grid times carry rounding: compared to 1e-9·TSTEP;
circsim's are the exact products, checked bitwise) and the values, both interpolated from
each simulator's own steps, must agree on that grid (nrms and max over the signal's range).
Besides ngspice, circsim's INTERP output must be exactly np.interp of its own accepted
points, recorded by a sink that asks for them (`resamples = True`, as the rig's sinks).
ngspice writes an ASCII rawfile here: its binary rawfile under INTERP repeats rows and keeps
a wrong point count (ngspice 39), and with TSTART > 0 its ASCII one repeats its header
(dropped before reading). The deck caps the step at TSTEP/8: at its default TMAX
ngspice 39's INTERP values were not always the straight line between the steps of the same
deck run without the option (3 of 30 points off by up to 2 % of the range, found while
writing this test), while with the cap they are (to 1e-14), so the comparison judges the
interpolation and not that.
"""

from __future__ import annotations

import os
import subprocess

import harness as h
import numpy as np
import pytest

from circsim import api
from circsim.results.readers import read
from circsim.results.sinks import RecordingSink

DECK = """interp check: RLC driven by a pulse
V1 in 0 PULSE(0 1 1m 0.2m 0.2m 2m 5m)
R1 in a 10
L1 a out 10m
C1 out 0 100u
R2 out 0 50
.tran {tstep} {tstop} {tstart} {tmax}
.options interp
.end
"""

SIGNALS = ["V(out)", "V(a)", "I(L1)"]


def _without_repeated_headers(path):
    """ngspice 39 with INTERP and TSTART > 0 writes the variable list and `Values:` again
    for every step before TSTART (its point counter stays at 1 there); the data after them
    is right. Those repeats are dropped so that the rawfile reader can read it."""
    lines = path.read_text().splitlines(keepends=True)
    first = lines.index("Values:\n")
    head = lines[: first + 1]
    repeats = set(head[head.index("Variables:\n") + 1 :])
    body = [ln for ln in lines[first + 1 :] if ln not in repeats]
    out = path.with_name("ng_clean.raw")
    out.write_text("".join(head + body))
    return out


class _Accepted(RecordingSink):
    resamples = True  # gets the accepted points, not the INTERP grid


@pytest.mark.parametrize(
    "tstep,tstop,tstart",
    [(0.7e-3, "20m", "0"), (0.25e-3, "12m", "3m"), (1e-3, "15m", "0")],
)
def test_interp_matches_ngspice(tstep, tstop, tstart, tmp_path):
    exe = h.require_ngspice()
    deck = DECK.format(tstep=repr(tstep), tstop=tstop, tstart=tstart, tmax=repr(tstep / 8))
    (tmp_path / "d.cir").write_text(deck)
    env = {**os.environ, "SPICE_ASCIIRAWFILE": "1"}
    proc = subprocess.run(
        [exe, "-b", "-r", "ng.raw", "d.cir"], cwd=tmp_path, capture_output=True, text=True, env=env
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Interpolated raw file data" in proc.stdout  # ngspice took the option
    ng = read(_without_repeated_headers(tmp_path / "ng.raw"))

    circuit = api.load(str(tmp_path / "d.cir"))
    acc = _Accepted()
    ours = api.run_circuit(circuit, [acc])
    step, stop, start = circuit.tran.tstep, circuit.tran.tstop, circuit.tran.tstart

    # the grid: exact products TSTART + k*TSTEP, then TSTOP
    k = np.arange(len(ours.time))
    grid = start + k * step
    if abs(grid[-1] - stop) > 1e-6 * step:
        grid = np.append(start + k[:-1] * step, stop)
    else:
        grid[-1] = stop
    assert ours.time.tolist() == grid.tolist()
    # ngspice has no point at TSTART > 0 (no step lands there; circsim's output starts there)
    skip = 1 if start > 0 else 0
    assert len(ours.time) - skip == len(ng.time)
    np.testing.assert_allclose(ours.time[skip:], ng.time, rtol=0, atol=1e-9 * step)
    assert len(acc.time) > len(ours.time)  # the option thinned the output

    for s in SIGNALS:
        # closed form: the straight line between circsim's own accepted steps
        np.testing.assert_allclose(
            ours[s],
            np.interp(
                ours.time, acc.time, acc.values[:, [n.lower() for n in acc.names].index(s.lower())]
            ),
            rtol=1e-12,
            atol=1e-12 * np.ptp(ours[s]),
        )
        # ngspice: the same grid, its own steps
        span = float(np.ptp(ng[s])) or 1.0
        d = ours[s][skip:] - ng[s]
        nrms, mx = np.sqrt(np.mean(d * d)) / span, np.max(np.abs(d)) / span
        assert nrms < 1e-3 and mx < 5e-3, f"{s}: nrms {nrms:.2e} max {mx:.2e}"
