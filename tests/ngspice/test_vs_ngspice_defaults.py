"""circsim at its default tolerances is at least as accurate as ngspice at its own
defaults, case by case: against the same tight reference, every judged signal's nrms
satisfies nrms(circsim) <= 1.5 * nrms(ngspice defaults) + 1e-4.

This is the issue's "as accurate as ngspice" taken literally, on top of the absolute bar
of test_cases. It failed on pulse_defaults (V(f1) 1.3e-3 against 2.0e-4) and
subckt_params (1.8e-4 against 1.1e-5) while the first step after a breakpoint went
unchecked (engine-bugs.md #6/#7, fixed by keeping the history across breakpoints).
"""

from __future__ import annotations

import os

import harness as h
import pytest

from circsim.errors import NotSupportedError


@pytest.mark.parametrize("name", h.case_names())
def test_as_accurate_as_ngspice_defaults(name: str, tmp_path) -> None:
    h.require_ngspice()
    case = h.load_case(name)
    if case.kernel_only and os.environ.get("CIRCSIM_ENGINE") == "python":
        with pytest.raises(NotSupportedError, match="not supported yet"):
            h.run_circsim(case.path, workdir=tmp_path)
        return
    tight = h.ngspice_deck(case.text, case.signals, case.translations, case.tmax)
    ref = h.run_ngspice(tight, tmp_path)
    loose = h.ngspice_deck(case.text, case.signals, case.translations, None)
    dflt = h.run_ngspice(loose.replace(h.TIGHT_OPTIONS, ""), tmp_path, "dflt")
    ours = h.score(ref, h.run_circsim(case.path), case.tolerances)
    theirs = h.score(ref, dflt, case.tolerances)
    rows = [
        f"{a.signal:<10} circsim {a.nrms:9.3g}  ngspice defaults {b.nrms:9.3g}"
        + ("" if a.nrms <= 1.5 * b.nrms + 1e-4 else "  WORSE")
        for a, b in zip(ours, theirs, strict=True)
    ]
    table = "\n".join(rows)
    print(f"\n[{name}]\n{table}")
    assert "WORSE" not in table, table
