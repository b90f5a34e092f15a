"""`.MEAS` and `.FOUR` against ngspice's own output on the same decks.

ngspice runs each deck in batch mode (`ngspice -b`) with NGSPICE_MEAS_PRECISION=12 so
that it prints its measures with 13 digits (its default of 6 would limit the comparison);
the printed `name = value` lines are parsed and compared with `Result.measures` to 1e-6
relative. ngspice's values come from ngspice's own time points, so the decks are chosen
where the piecewise-linear waveform through the accepted points is the same in both
simulators whatever the points:

- PWL sources seen through resistors: the waveform is exactly linear between the corners,
  and both simulators step onto every corner (a breakpoint), so interpolating between
  any of their points gives the same function; FROM/TO of AVG, MIN, MAX and PP sit on
  corners, because ngspice does not interpolate those windows' edges (docs/language.md);
- a smooth RC charge with a tight TMAX (τ/2000), where the interpolation and integration
  errors of either set of points are below 1e-7 of the values;
- a DC sweep, where both compute at the same sweep values (with tight Newton tolerances:
  at RELTOL 1e-3 ngspice's bias points are 1e-4 off the closed form).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from circsim import api

PWL_DECK = """measures on piecewise-linear waveforms
V1 in 0 PWL(0 0 1m 1 2m 1 3m -1 4m 0.5)
V2 ref 0 PWL(0 0.8 4m -0.4)
R1 in out 1k
R2 out 0 1k
R3 ref 0 1k
.tran 10u 4m
.meas tran tr1 WHEN v(out)=0.25
.meas tran tr2 WHEN v(out)=0.1 FALL=1
.meas tran tr3 WHEN v(out)=0.1 CROSS=LAST
.meas tran tr4 WHEN v(in)=0.3 RISE=LAST
.meas tran tr5 WHEN v(out)=-0.2 CROSS=2
.meas tran tr6 WHEN v(out)=0.3 TD=1.5m
.meas tran f1 FIND v(in) AT=1.5m
.meas tran f2 FIND v(in) WHEN v(out)=0.2 RISE=2
.meas tran f3 FIND v(ref) WHEN v(in)=v(ref) CROSS=1
.meas tran w1 WHEN v(in)=v(ref) CROSS=2
.meas tran d1 TRIG v(in) VAL=0.5 RISE=1 TARG v(in) VAL=0.5 FALL=1
.meas tran d2 TRIG AT=1m TARG v(out) VAL=0 FALL=1 TD=0.5m
.meas tran d3 TRIG v(out) VAL=0.1 FALL=1 TARG v(ref) VAL=0 CROSS=1
.meas tran a1 AVG v(in) FROM=1m TO=3m
.meas tran a2 AVG v(in)
.meas tran r1 RMS v(in) FROM=0.5m TO=3.5m
.meas tran r2 RMS v(out)
.meas tran i1 INTEG v(in) FROM=0.5m TO=3.5m
.meas tran i2 INTEG i(v1)
.meas tran mx MAX v(in)
.meas tran mn MIN v(in) FROM=1m TO=3m
.meas tran mn2 MIN v(ref)
.meas tran pp1 PP v(in)
.meas tran mxa MAX_AT v(in)
.meas tran mna MIN_AT v(out)
.meas tran p1 PARAM='mx*2+a1'
.meas tran p2 PARAM='d1/tr1'
.end
"""

RC_DECK = """an RC charge, smooth, with a tight TMAX
V1 in 0 PULSE(0 1 0.1m 1u 1u 5m 20m)
R1 in out 1k
C1 out 0 1u
.tran 1u 4m 0 0.5u
.meas tran t50 WHEN v(out)=0.5
.meas tran t90 WHEN v(out)=0.9 RISE=1
.meas tran rise TRIG v(out) VAL=0.1 RISE=1 TARG v(out) VAL=0.9 RISE=1
.meas tran v2m FIND v(out) AT=2m
.meas tran iat FIND i(v1) WHEN v(out)=0.5
.meas tran q INTEG i(v1) FROM=0.1m TO=4m
.meas tran vrms RMS v(out) FROM=0.1m TO=4m
.end
"""

DC_DECK = """a DC sweep through a nonlinear divider
V1 in 0 0
R1 in out 1k
B1 out 0 I={1e-3*v(out)*v(out)}
.dc V1 0 5 0.05
.options reltol=1e-9 vntol=1e-12 abstol=1e-15
.meas dc vx WHEN v(out)=1
.meas dc vy WHEN i(v1)=-2m
.meas dc o3 FIND v(out) AT=3
.meas dc omax MAX v(out)
.meas dc omin MIN v(out) FROM=1 TO=4
.meas dc oavg AVG v(out) FROM=1 TO=4
.meas dc ratio PARAM='o3/omax'
.end
"""

_LINE = re.compile(r"^(\w+)\s+=\s+([-+]?[0-9.]+(?:e[-+]?[0-9]+)?)", re.IGNORECASE | re.MULTILINE)


def ngspice_measures(deck: str, tmp_path: Path) -> dict[str, float]:
    exe = shutil.which("ngspice")
    if exe is None:
        pytest.skip("ngspice not on PATH: the ngspice cross-checks are skipped")
    path = tmp_path / "deck.cir"
    path.write_text(deck)
    env = {**os.environ, "NGSPICE_MEAS_PRECISION": "12"}
    out = subprocess.run(
        [exe, "-b", str(path)], capture_output=True, text=True, timeout=120, env=env, check=False
    )
    found = {m.group(1).lower(): float(m.group(2)) for m in _LINE.finditer(out.stdout)}
    assert found, out.stdout + out.stderr
    return found


def _check(deck: str, tmp_path: Path, rel: float = 1e-6, skip=()) -> dict:
    theirs = ngspice_measures(deck, tmp_path)
    ours = api.simulate(deck).measures
    names = [n for n in ours if n not in skip]
    assert set(names) <= set(theirs), f"ngspice printed no {sorted(set(names) - set(theirs))}"
    bad = {}
    for n in names:
        a, b = ours[n], theirs[n]
        scale = max(abs(b), 1e-12)
        if not math.isclose(a, b, rel_tol=rel, abs_tol=rel * scale):
            bad[n] = (a, b)
    assert not bad, f"circsim vs ngspice: {bad}"
    return ours


def test_measures_on_piecewise_linear_waveforms_match_ngspice(tmp_path):
    ours = _check(PWL_DECK, tmp_path)
    assert len(ours) == 27 and all(math.isfinite(v) for v in ours.values())


def test_measures_of_a_smooth_rc_charge_match_ngspice(tmp_path):
    ours = _check(RC_DECK, tmp_path)
    # and the closed form: v = 1 - exp(-(t - 0.1m)/1ms) after the pulse edge (1 us ramp)
    assert ours["t50"] == pytest.approx(0.1e-3 + 0.5e-6 + 1e-3 * math.log(2), rel=1e-4)


def test_dc_measures_match_ngspice(tmp_path):
    _check(DC_DECK, tmp_path)


FOUR_DECK = """a sine through a square-law distortion
V1 in 0 SIN(0.5 1 1k 0 0 30)
B1 out 0 V={v(in)+0.1*v(in)*v(in)}
R1 out 0 1k
.tran 1u 3m 0 0.1u
.four 1k v(out) v(in)
.end
"""

_FOUR_HEAD = re.compile(r"Fourier analysis for (\S+):\s*\n\s*No\. Harmonics: (\d+), THD: (\S+) %")
_FOUR_ROW = re.compile(r"^\s*(\d+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s*$", re.MULTILINE)


def test_fourier_matches_ngspice_and_the_closed_form(tmp_path):
    """ngspice prints its Fourier tables with 6 digits (numdgt does not change them), so
    the comparison is to 2e-5 of the fundamental; the closed form of
    v + 0.1·v² for v = 0.5 + sin(ωt + 30°) is DC 0.575, 1.1 at 30°, 0.05 at −30°."""
    exe = shutil.which("ngspice")
    if exe is None:
        pytest.skip("ngspice not on PATH")
    path = tmp_path / "four.cir"
    path.write_text(FOUR_DECK)
    text = subprocess.run(
        [exe, "-b", str(path)], capture_output=True, text=True, timeout=120
    ).stdout
    heads = list(_FOUR_HEAD.finditer(text))
    assert [h.group(1) for h in heads] == ["v(out)", "v(in)"], text
    r = api.simulate(FOUR_DECK)
    for k, h in enumerate(heads):
        end = heads[k + 1].start() if k + 1 < len(heads) else len(text)
        rows = [tuple(map(float, m.groups())) for m in _FOUR_ROW.finditer(text, h.end(), end)]
        f = r.fourier[h.group(1)]
        assert len(rows) == int(h.group(2)) == len(f.frequency) == 10
        fund = f.magnitude[1]
        for i, _freq, mag, phase, *_ in rows:
            i = int(i)
            assert f.magnitude[i] == pytest.approx(mag, abs=2e-5 * fund)
            if mag > 1e-6 * fund:  # the phase of a harmonic at rounding level is noise
                assert f.phase[i] == pytest.approx(phase, abs=1e-3)
        assert f.thd == pytest.approx(float(h.group(3)), rel=2e-5, abs=1e-9)
    out = r.fourier["v(out)"]
    assert out.dc == pytest.approx(0.575, rel=1e-6)
    assert out.magnitude[1:3] == pytest.approx([1.1, 0.05], rel=1e-5)
    assert out.phase[1:3] == pytest.approx([30.0, -30.0], abs=1e-3)
    assert out.thd == pytest.approx(100 * 0.05 / 1.1, rel=1e-5)


AC_DECK = """AC measures of a series RLC band-pass
V1 in 0 DC 0 AC 1
R1 in a 50
L1 a b 10m
C1 b out 1u
R2 out 0 100
.ac dec 200 10 100k
.meas ac m1 FIND vm(out) AT=1.2k
.meas ac d1 FIND vdb(out) AT=1.2k
.meas ac re1 FIND vr(out) AT=800
.meas ac im1 FIND vi(out) AT=800
.meas ac plain FIND v(out) AT=800
.meas ac lo WHEN vdb(out)=-6.5 RISE=1
.meas ac hi WHEN vdb(out)=-6.5 FALL=1
.meas ac pk MAX vm(out)
.meas ac dmax MAX vdb(out) FROM=20 TO=50k
.meas ac mmin MIN vm(out)
.meas ac bw PARAM='hi-lo'
.meas ac ph FIND vp(out) AT=2k
.end
"""


def test_ac_measures_match_ngspice(tmp_path):
    """ngspice's vp() is in radians, circsim's VP in degrees (PSPICE's Probe; see
    docs/semantics.md): `ph` is compared after the conversion. The FROM/TO window holds
    the peak inside (ngspice does not interpolate a window's edges)."""
    ours = _check(AC_DECK, tmp_path, skip=("ph",))
    theirs = ngspice_measures(AC_DECK, tmp_path)
    assert ours["ph"] == pytest.approx(math.degrees(theirs["ph"]), rel=1e-6)
    # the closed form of the peak: at resonance H = R2/(R1 + R2)
    assert ours["pk"] == pytest.approx(100 / 150, rel=1e-4)
    assert ours["plain"] == ours["re1"]  # a plain V() of a complex signal: its real part
