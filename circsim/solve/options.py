"""Simulator options: SPICE's tolerances and method choices, from `.OPTIONS` and defaults.

A frozen value built once per run from `Circuit.options` (lower-case keys); unknown keys are
kept in `extra`. Elaboration checks them once (`checked_options`): an unknown option or a
bad value is a warning and is ignored, as in ngspice. Defaults are ngspice's (cktntask.c).
This module only holds values; nothing here reads files or runs analyses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from circsim.errors import ElaborationError
from circsim.fast.stepping import ENGINES

_METHODS = {
    "trap": "trap",
    "trapezoidal": "trap",
    "gear": "gear",
    "bdf2": "gear",
    "euler": "euler",
    "be": "euler",
    "backward_euler": "euler",
}

# The domain of every numeric option (name: (lowest, whether the lowest is allowed, what to
# say)); a value outside it, or one that is not finite, is an error at its card, in
# `circsim check` as in `run` (GMIN=-1 used to run and give wrong voltages).
_DOMAINS: dict[str, tuple[float, bool, str]] = {
    "reltol": (0.0, False, "a positive number"),
    "abstol": (0.0, False, "a positive number"),
    "vntol": (0.0, False, "a positive number"),
    "chgtol": (0.0, False, "a positive number"),
    "trtol": (0.0, False, "a positive number"),
    "gmin": (0.0, True, "zero or a positive number"),
    "itl1": (1.0, True, "a whole number of at least 1"),
    "itl4": (1.0, True, "a whole number of at least 1"),
    "maxord": (1.0, True, "a whole number of at least 1"),
    "max_flips": (1.0, True, "a whole number of at least 1"),
    "sparse_threshold": (0.0, True, "a whole number of at least 0"),
    "interp": (0.0, True, "0 or 1"),
}


@dataclass(frozen=True)
class Options:
    reltol: float = 1e-3
    abstol: float = 1e-12
    vntol: float = 1e-6
    chgtol: float = 1e-14
    trtol: float = 7.0
    itl1: int = 100
    itl4: int = 10
    gmin: float = 1e-12
    method: str = "trap"
    maxord: int = 2
    capmode: str = "charge"  # or "ngspice": i = C(t)·dv/dt
    max_flips: int = 20  # valve flips allowed at one time point before "chattering"
    # unknowns at which the sparse solver takes over. 14: the smallest shipped circuit (the
    # closed-loop LV of benchmarks/cases) and every larger one run faster in the kernel on
    # its sparse LU, once a run keeps its pivot plans (benchmarks/dense_sparse.py,
    # 2026-12-18, RESULTS.md): whole transient 1.48-4.03x (n = 14-36; 1.03-3.98x on a
    # structure's first run), per step 1.76-4.11x; a 3-unknown RC is 0.57x (1 ms). Cost:
    # the first run of a structure imports scipy (0.25 s) for its plans.
    sparse_threshold: int = 14
    interp: bool = False  # output at TSTART + k*TSTEP only (circsim.results.resample)
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_circuit(cls, options: dict[str, Any], pos=None) -> Options:
        """`pos`: one SourcePos for every error, or a dict of them by option name."""
        where = pos if isinstance(pos, dict) else {}

        def at(key: str):
            return where.get(key) if where else pos

        known = {f.name for f in fields(cls)} - {"extra"}
        kw: dict[str, Any] = {}
        extra: dict[str, Any] = {}
        for key, value in options.items():
            k = key.lower()
            if k == "method":
                m = _METHODS.get(str(value).lower())
                if m is None:
                    raise ElaborationError(
                        f".OPTIONS METHOD={value}: expected TRAP, GEAR or EULER", at(k)
                    )
                kw["method"] = m
            elif k == "capmode":
                v = str(value).lower()
                if v not in ("charge", "ngspice"):
                    raise ElaborationError(
                        f".OPTIONS CAPMODE={value}: expected CHARGE or NGSPICE", at(k)
                    )
                kw["capmode"] = v
            elif k == "engine":  # from when there were two engines: see checked_options
                if str(value).lower() not in ENGINES:
                    raise ElaborationError(f".OPTIONS ENGINE={value}: expected AUTO or C", at(k))
            elif k in known:
                try:
                    number = float(value)
                except (TypeError, ValueError):
                    raise ElaborationError(
                        f".OPTIONS {key.upper()}={value}: expected a number", at(k)
                    ) from None
                lowest, inclusive, what = _DOMAINS.get(k, (-math.inf, True, "a number"))
                inside = number >= lowest if inclusive else number > lowest
                whole = what.startswith(("a whole", "0 or"))
                if not math.isfinite(number) or not inside or (whole and number != int(number)):
                    raise ElaborationError(
                        f".OPTIONS {key.upper()}={value}: expected {what}", at(k)
                    )
                kw[k] = type(getattr(cls, k))(number)
            else:
                extra[k] = value
        if kw.get("method") == "euler":
            kw["maxord"] = 1
        if kw.get("method") == "gear" and "maxord" not in kw:
            kw["maxord"] = 2
        kw["maxord"] = max(1, min(int(kw.get("maxord", 2)), 2))
        return cls(**kw, extra=extra)


def checked_options(options: dict[str, Any], pos: dict, warn) -> dict[str, Any]:
    """The options; each option circsim does not use is said through `warn(message, pos)`
    and ignored, as ngspice goes on. A bad value of an option circsim uses (METHOD=nosuch,
    RELTOL=-1) is an ElaborationError naming the card: a run must not go on with a
    tolerance it was not given (issue 17: `check` refuses what `run` would)."""
    good: dict[str, Any] = {}
    for key, value in options.items():
        extra = Options.from_circuit({key: value}, pos).extra
        if extra:
            v = f"{value:g}" if isinstance(value, float) else value
            shown = key.upper() if value is True else f"{key.upper()}={v}"
            warn(f".OPTIONS {shown} is not an option circsim uses; ignored", pos.get(key))
        elif key.lower() == "engine" and str(value).lower() == "python":
            warn(
                f".OPTIONS ENGINE={value}: the Python engine was removed; the compiled kernel runs",
                pos.get(key),
            )
        good[key] = value
    return good
