"""Output cards against ngspice: `.save` of the currents of resistors, B I= sources,
switches and capacitors, which circsim measures through a 0 V sense source that
elaboration puts in series (docs/language.md, Outputs), and ngspice reads as `@dev[i]`.

The same deck runs in both; ngspice (tight tolerances) writes `@r1[i]` … to a rawfile,
circsim writes `I(r1)` …; each is judged on ngspice's grid, RMS and largest error over the
reference's range, as the case harness does (the switch flips on a 1 us control ramp, so
both simulators switch at the same time). The sense sources must not move anything
else: V(a) is compared too, and a run without the `.save` gives the same V(a).
"""

from __future__ import annotations

import subprocess

import harness as h
import numpy as np

from circsim.api import simulate
from circsim.results.readers import read

BODY = """currents of elements without a current unknown
V1 in 0 SIN(0 1 50)
R1 in a 1k
B1 b 0 I=V(a)*1m
R2 b 0 1k
V2 ctl 0 PULSE(0 1 10m 1u 1u 10m 20m)
S1 a s ctl 0 sm
R4 s 0 500
.model sm sw(vt=0.5 ron=1 roff=1e6)
C1 a 0 1u
"""

PAIRS = {"I(r1)": "@r1[i]", "I(b1)": "@b1[i]", "I(s1)": "@s1[i]", "I(c1)": "@c1[i]", "V(a)": "v(a)"}


def _ngspice(tmp_path):
    exe = h.require_ngspice()
    out = tmp_path / "ng.raw"
    vecs = " ".join(PAIRS.values())
    cir = tmp_path / "ng.cir"
    cir.write_text(
        BODY + f".save {vecs}\n.tran 0.1m 40m 0 10u\n{h.TIGHT_OPTIONS}\n"
        f".control\nset filetype=binary\nrun\nwrite {out} {vecs}\n.endc\n.end\n"
    )
    proc = subprocess.run([exe, "-b", str(cir)], capture_output=True, text=True, timeout=60)
    assert out.exists(), proc.stdout + proc.stderr
    return read(out)


def test_currents_of_sensed_elements_match_ngspice(tmp_path) -> None:
    ref = _ngspice(tmp_path)
    names = list(ref.signals)
    ours = simulate(BODY + ".save " + " ".join(PAIRS) + "\n.tran 0.1m 40m\n.end\n")
    assert list(ours.signals) == list(PAIRS)
    rows = []
    for (sig, _), ng in zip(PAIRS.items(), names, strict=True):
        r = np.asarray(ref[ng])
        c = np.interp(ref.time, ours.time, np.asarray(ours[sig]))
        rng = float(r.max() - r.min())
        assert rng > 0, sig
        nrms = float(np.sqrt(np.mean((c - r) ** 2))) / rng
        mx = float(np.max(np.abs(c - r))) / rng
        ok = nrms <= 3e-3 and mx <= 8e-2
        rows.append(f"{sig:<6} nrms {nrms:.3g} max {mx:.3g} {'ok' if ok else 'FAIL'}")
    table = "\n".join(rows)
    print("\n" + table)
    assert "FAIL" not in table, table


def test_sense_sources_leave_the_circuit_as_it_was() -> None:
    plain = simulate(BODY + ".save v(a)\n.tran 0.1m 40m\n.end\n")
    sensed = simulate(BODY + ".save v(a) i(b1) i(s1) i(c1)\n.tran 0.1m 40m\n.end\n")
    c = np.interp(plain.time, sensed.time, np.asarray(sensed["V(a)"]))
    assert np.max(np.abs(c - np.asarray(plain["V(a)"]))) <= 1e-3
