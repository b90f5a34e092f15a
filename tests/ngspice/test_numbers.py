"""Number suffixes against ngspice 39 itself: every scale factor and trailing unit.

Each token drives a current source into 1 ohm, so ngspice's operating point prints the
value it read as a node voltage. The same deck goes through circsim (elaboration and the
.OP), and each token through `circsim.numbers.parse_number`: all three must agree to
rounding. Tokens are tried as element values, inside `{expr}` and in a B source
expression (ngspice reads those with two different number parsers). The one place the two
simulators deliberately differ (`MIL` inside ngspice's numparam, i.e. `{…}` and `.param`,
is milli there) is checked to be that and nothing else; docs/language.md has the table.
"""

from __future__ import annotations

import subprocess

import harness as h
import numpy as np
import pytest

from circsim.numbers import parse_number
from circsim.results.readers import read

# Every scale factor, upper and lower case, with and without a trailing unit, and the
# units people write after a bare number (the trap: `5A` is 5, not 5 atto).
TOKENS = [
    "5", "5A", "1a", "1Amp", "1atto", "10V", "5Vdc", "3Hz", "2ohm", "1x",
    "1T", "1t", "2THz", "1G", "1g", "1GHz",
    "1MEG", "1meg", "1Meg", "1MEGohm", "1mega",
    "1K", "1k", "2.2k", "1kohm", ".5k",
    "1M", "1m", "10mV", "1mA", "2meter", "1ms",
    "1MIL", "1mil", "1.5mils",
    "1U", "1u", "1uF", "1uA", "1µ",
    "1N", "1n", "1nF", "1P", "1p", "1pF",
    "1F", "1f", "1FARAD", "1fF",
    "1e3k", "1.5e-2MEG", "2e-3u", "1E6",
]  # fmt: skip

# Tokens that ngspice's numparam ({...}, .param) reads differently from its element-value
# reader; circsim reads them one way everywhere (PSPICE's MIL = 25.4e-6).
NUMPARAM_DIFFERS = {"1MIL": 1e-3, "1mil": 1e-3, "1.5mils": 1.5e-3}


def _deck(form: str) -> str:
    lines = ["number suffixes"]
    for k, tok in enumerate(TOKENS):
        value = {"plain": tok, "brace": f"{{1*{tok}}}"}.get(form)
        if form == "bsource":
            lines.append(f"b{k} 0 n{k} i=1*{tok}")
        else:
            lines.append(f"i{k} 0 n{k} {value}")
        lines.append(f"r{k} n{k} 0 1")
    return "\n".join(lines) + "\n"


def _ngspice(deck: str, tmp_path) -> list[float]:
    exe = h.require_ngspice()
    out = tmp_path / "op.raw"
    vecs = " ".join(f"v(n{k})" for k in range(len(TOKENS)))
    cir = tmp_path / "n.cir"
    cir.write_text(deck + f".control\nop\nwrite {out} {vecs}\n.endc\n.end\n")
    proc = subprocess.run([exe, "-b", str(cir)], capture_output=True, text=True, timeout=60)
    assert out.exists(), proc.stdout + proc.stderr
    r = read(out)
    return [float(np.asarray(r[f"V(n{k})"])[0]) for k in range(len(TOKENS))]


@pytest.mark.parametrize("form", ["plain", "brace", "bsource"])
def test_number_suffixes_match_ngspice(form: str, tmp_path) -> None:
    deck = _deck(form)
    ref = _ngspice(deck, tmp_path)
    r = h.run_circsim(deck + ".OP\n.END\n")
    rows = []
    for k, tok in enumerate(TOKENS):
        ours = float(np.asarray(r[f"V(n{k})"])[0])
        parsed = parse_number(tok)
        expect = ref[k]
        if form == "brace" and tok in NUMPARAM_DIFFERS:
            # ngspice's numparam quirk: check it is the documented one, then hold circsim
            # to the element-value reading.
            assert ref[k] == pytest.approx(NUMPARAM_DIFFERS[tok], rel=1e-12), tok
            expect = 25.4e-6 * float(tok.lower().split("mil")[0])
        ok = ours == pytest.approx(expect, rel=1e-9) and parsed == pytest.approx(expect, rel=1e-12)
        mark = "" if ok else "FAIL"
        rows.append(f"{tok:<10} ngspice {ref[k]:<12.6g} circsim {ours:<12.6g} {mark}")
    table = "\n".join(rows)
    print(f"\n[{form}]\n{table}")
    assert "FAIL" not in table, table
