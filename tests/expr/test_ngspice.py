"""Cross-check compiled expressions against ngspice B sources over a DC sweep of V(a).

Only constructs on which the dialects agree are used. Where circsim deliberately follows
PSPICE instead of ngspice 39 (found with this harness): `a**b**c` is right-associative here
(ngspice B sources and .param: left), `nint` rounds half away from zero (ngspice: to even),
`pwr(x,y)` is |x|**y (ngspice B sources: sign-preserving), nested `?:` in `.param` (ngspice
numparam parses `1 ? 0 ? 4 : 5 : 6` as 4, C and ngspice B sources as 5). Thresholds are
kept off the 0.05 sweep grid, since ngspice's swept values carry rounding.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from circsim.expr import Signal, compile_expr, parse_expr

EXPRS = [
    "abs(V(a))*exp(-V(a)*V(a)/2) + sin(3*V(a))*cos(V(a)) - tan(V(a)/3)",
    "sqrt(abs(V(a))+1) + ln(V(a)+3) + log10(V(a)+3) + log(V(a)+2.5)",
    "atan(V(a)) + asin(V(a)/3) + acos(V(a)/4) + sinh(V(a)) - cosh(V(a)/2) + tanh(2*V(a))",
    "V(a) > 0.57 ? 2*V(a) : V(a) < -1.07 && V(a) > -1.73 ? -V(a)**2 : 1 - V(a)",
    "min(V(a), 0.5) + max(V(a)*V(a), 1) + uramp(V(a)-0.3) + u(V(a)-0.03) + u2(V(a)+0.35)",
    "pow(V(a)+3, 1.5) + (V(a)+3)^0.5 + floor(3*V(a)+0.01) + ceil(2*V(a)+0.01)",
    "V(a)*2.5meg/1k - 10u*1e6 + 2**-1 - -2**2 + (V(a) >= 0.27 || V(a) < -1.12) * 3",
    "(V(a) > 0.32 && V(a) < 1.01) + !(V(a) <= 0.47) + sgn(V(a) - 0.03) * abs(V(a))**3",
]


def test_b_sources_match_ngspice(tmp_path) -> None:
    ngspice = shutil.which("ngspice")
    if ngspice is None:
        pytest.skip("ngspice not on PATH: cross-check against ngspice B sources skipped")
    lines = ["expression cross-check", "V1 a 0 0"]
    lines += [f"B{k} o{k} 0 V={{{e}}}" for k, e in enumerate(EXPRS)]
    outs = " ".join(f"v(o{k})" for k in range(len(EXPRS)))
    lines += [
        ".control",
        "set numdgt=12",
        "set wr_singlescale",
        "set wr_vecnames",
        "dc v1 -2 2 0.05",
        f"wrdata {tmp_path / 'out.txt'} {outs}",
        ".endc",
        ".end",
    ]
    deck = tmp_path / "x.cir"
    deck.write_text("\n".join(lines) + "\n")
    run = subprocess.run(
        [ngspice, "-b", str(deck)], capture_output=True, text=True, timeout=60, cwd=tmp_path
    )
    assert (tmp_path / "out.txt").exists(), run.stdout + run.stderr
    data = np.loadtxt(tmp_path / "out.txt", skiprows=1)
    x = data[:, 0]
    assert len(x) == 81
    va = Signal("v", ("a",))
    for k, text in enumerate(EXPRS):
        c = compile_expr(parse_expr(text), [va])
        ours = np.array([c.value(0.0, [float(v)]) for v in x])
        theirs = data[:, k + 1]
        scale = max(1.0, float(np.max(np.abs(theirs))))
        worst = int(np.argmax(np.abs(ours - theirs)))
        assert np.max(np.abs(ours - theirs)) <= 1e-9 * scale, (
            f"{text}: at V(a)={x[worst]} circsim {ours[worst]} ngspice {theirs[worst]}"
        )
