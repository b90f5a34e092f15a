"""The transient's step-control facts, defined once: the kernel's C and its Python driver
read them from here.

What is a number or a rule of the step loop rather than code of it: the TMAX rule, the
first step after a valve opening or another event, the flow coefficient of a valve's
truncation error, why a step was taken (one byte per accepted step, `CAUSES`), what an
overflow is, the output functionals and the run's statistics. The loop itself is engine.c
(circsim/fast); the independent reference integrator lives in tests/reference. This module
is the base of circsim.fast: it imports no other circsim module but circuit and errors, and
runs nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from circsim import circuit as C
from circsim.errors import SimulationError

# `.OPTIONS ENGINE=` and CIRCSIM_ENGINE are accepted as they were when circsim had two
# engines: AUTO and C are the compiled kernel, the one engine now; PYTHON (removed) is a
# warning that the kernel runs (solve/options.py, fast/kernel.py).
ENGINES = ("auto", "c", "python")

CAUSES = ("start", "lte", "tmax", "breakpoint", "event", "newton", "stop", "restart", "grow")
CAUSE = {name: i for i, name in enumerate(CAUSES)}

# The first step after a valve opens (or a switch closes), as a fraction of the step before
# the event: the new path into a compliance is a fast mode (tau = R.C, 0.07 ms for the
# aortic valve into the arterial compliance) that the first two, unjudged steps must not
# overshoot. 0.1 (ngspice's breakpoint rule) gave -22 % on the first step; 1e-2 of a 1 ms
# step gives ~1 % (benchmarks/valve_accuracy.py); 1e-3 was no better there and made the
# located steps of tests/fast's random valve networks sensitive to rounding. After any
# other event the step is a tenth, as after a breakpoint.
OPENING_STEP = 1e-2
RESTART_STEP = 0.1
FLOW_COEFF = 0.5  # the first-order truncation coefficient, for a valve's current
# The step that lands on a breakpoint evaluates the behavioural expressions (elements whose
# value is an expression of time: a C(t), an activation) at the corner's left limit, this
# far (relative to the corner's time, plus HMIN) before it: a corner may be a jump (a square
# activation), and the step that ends there must integrate what held before the jump; the
# step after it sees the value after. Evaluated at the corner itself (which side a
# comparison takes there is rounding) the step's end could carry the jump, so an ideal valve
# the jump turns around was flipped before the jump, by physics that still held the other
# way, and chattered. The margin is far below any step (capped at half the landing step) and
# far above the rounding of a corner's time (~1e-16 relative). The independent sources are
# evaluated at the corner itself: their waveforms are exact there, a PWL's equal times
# holding the last value, as in SPICE. engine.c gets it as a #define (codegen.core_source).
# The rule itself, t_bp − min(LEFT_LIMIT·|t_bp| + HMIN, h/2), is written once, in engine.c's
# step loop.
LEFT_LIMIT = 1e-13


# |value| beyond which a result or a stamp counts as an overflow: no quantity a circuit
# of finite element values reaches, and the product of two such values is already inf
# (1e200² > 1.8e308), so float64 arithmetic has stopped meaning anything there
OVERFLOW = 1e200


def overflowed(values: np.ndarray) -> bool:
    """Whether any value is not finite or beyond ±OVERFLOW (two numpy reductions, no
    temporary: an output chunk is up to 8 MB)."""
    hi, lo = float(values.max(initial=-np.inf)), float(values.min(initial=np.inf))
    return not (hi <= OVERFLOW and lo >= -OVERFLOW)  # NaN fails the test


def tmax_rule(tran: C.Tran) -> float:
    """ngspice: TMAX defaults to min(TSTEP, (TSTOP−TSTART)/50)."""
    span = tran.tstop - tran.tstart if tran.tstop > tran.tstart else tran.tstop
    rule = span / 50 if span > 0 else tran.tstop / 50
    if tran.tstep > 0:
        rule = min(rule, tran.tstep)
    if tran.tmax is not None and tran.tmax > 0:
        return min(tran.tmax, rule) if tran.tstep <= 0 else tran.tmax
    return rule


@dataclass
class TranStats:
    steps: int = 0
    rejected_lte: int = 0
    rejected_newton: int = 0
    event_retries: int = 0
    flips: int = 0
    newton_iterations: int = 0
    factorizations: int = 0
    op: dict = field(default_factory=dict)
    causes: bytearray = field(default_factory=bytearray)
    wall_time: float = 0.0
    failed_at: float | None = None
    t_end: float = 0.0
    engine: str = "c"  # the compiled kernel: the one engine (said in the stats, as before)
    sparse_plans: dict = field(default_factory=dict)  # the kernel's sparse LU plans made/used

    def cause_counts(self) -> dict[str, int]:
        counts = np.bincount(
            np.frombuffer(bytes(self.causes), dtype=np.uint8), minlength=len(CAUSES)
        )
        return {CAUSES[i]: int(c) for i, c in enumerate(counts) if c}

    def as_dict(self) -> dict:
        return {
            "t_end": self.t_end,
            "steps": self.steps,
            "rejected_lte": self.rejected_lte,
            "rejected_newton": self.rejected_newton,
            "event_retries": self.event_retries,
            "valve_flips": self.flips,
            "newton_iterations": self.newton_iterations,
            "factorizations": self.factorizations,
            "step_causes": self.cause_counts(),
            "wall_time_s": round(self.wall_time, 6),
            "engine": self.engine,
            **self.sparse_plans,
            **{f"op_{k}" if not k.startswith("op_") else k: v for k, v in self.op.items()},
        }


class OutputMap:
    """Evaluates the output functionals (at most two terms each) for a whole x at once;
    `specs` are circsim.solve.system.OutputSpec."""

    def __init__(self, specs: Sequence, n: int):
        self.names = [s.name for s in specs]
        self.units = [s.unit for s in specs]
        k = len(specs)
        self.i1 = np.zeros(k, dtype=np.int64)
        self.c1 = np.zeros(k)
        self.i2 = np.zeros(k, dtype=np.int64)
        self.c2 = np.zeros(k)
        for j, s in enumerate(specs):
            if len(s.idx) > 2:
                raise SimulationError(f"output {s.name} has more than two terms")
            if len(s.idx) >= 1:
                self.i1[j], self.c1[j] = s.idx[0], s.coef[0]
            if len(s.idx) == 2:
                self.i2[j], self.c2[j] = s.idx[1], s.coef[1]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.c1 * x[self.i1] + self.c2 * x[self.i2]
