"""Periodic steady state by shooting: the beat map x(T) − x(0) = 0 solved in a few beats.

The state is what a transient starts from: every capacitor's voltage and every inductor's
current (the valve states and algebraic nodes follow from them in the UIC start). One beat
is one UIC transient of length T from a state (the netlist's own `.TRAN` options, TMAX
fixed to the netlist's so that a beat takes the steps a long run takes), its state read
back from the run's last point. The fixed point is found by Anderson-accelerated shooting
(a multisecant quasi-Newton method: the monodromy matrix is estimated from the differences
of the beats already simulated, so every simulated beat serves both as an iterate and as a
sensitivity; an affine combination of beats keeps every linear invariant — a closed loop's
blood volume — exactly), with a damped least-squares Newton step on a finite-difference
monodromy (one beat per state and iteration) as the other method. When shooting fails, plain beats
continue from the best state found; when they fail too, the error lists the residual per
state. An autonomous beat (`period="auto"`: the heart rate set by the circuit itself, a
reflex pacing a cardiac phase) is shot on its Poincaré map instead: from a state with the
phase φ(0) = φ0 (the phase condition) to the time the phase reaches φ0 + 1, the period an
unknown found each beat. This module runs the pipeline through `circsim.api` and does no
I/O.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from circsim import circuit as C
from circsim.errors import NotSupportedError, SimulationError, UsageError
from circsim.results.waveforms import Result

TOLERANCE = 1e-6  # cycle-to-cycle change, relative to each state's peak over the beat
MAX_SHOOTING_BEATS = 30
FALLBACK_BEATS = 200
OUTPUT_BEATS = 2  # the steady beat and the beat after it (_OutputRun)
METHODS = ("anderson", "newton")
# an Anderson iterate predicted (by the last contraction) to reach a residual below
# SPECULATE·tol is run as the output run (_anderson)
SPECULATE = 1.0
# what a steady state cost, after the hemo keys in `--json` and as `circsim sweep --steady`
# columns
COST_KEYS = ("period_s", "shooting_iterations", "beats_of_work", "beats_to_converge", "residual")
_SCALE_FLOOR = 1e-9  # a state that stays at zero all beat: an absolute tolerance instead
# --period auto: the cardiac phase's node (CARDIAC_PHASE's pin phi: beats since the start),
# how far past the last period found each beat runs (its end is found in the run: on
# circulation_reflex.cir the period moved by at most 0.16 % between iterates, so 2 % is
# ample; 10 % cost 1.5 beats of its 20), and the first period tried when the netlist gives
# no HR
PHASE_NODE = "phi"
AUTO_MARGIN = 0.02
AUTO_FIRST_PERIOD = 1.0


@dataclass
class State:
    """One shooting unknown: the element it initialises and the signal that reads it."""

    element: str
    signal: str
    kind: str  # "voltage" (a capacitor) or "current" (an inductor)


@dataclass
class SteadyState:
    """The outcome of `steady_state`: the steady beat and how it was reached."""

    result: Result  # the steady beat, [0, T]
    states: list[State]
    x0: np.ndarray  # the state at the beat's start (on the limit cycle)
    period_s: float
    shooting_iterations: int
    beats_of_work: int  # every simulated beat: iterates, sensitivities, the output beats
    beats_to_converge: int  # beats spent until the change first fell below the tolerance
    residual: float  # max relative cycle-to-cycle change of the steady beat
    method: str
    hemo: Any = None  # circsim.hemo.HemoReport of the steady beat, when the netlist has roles
    history: list[float] = field(default_factory=list)  # residual of every evaluated beat
    note: str = ""
    own_ic: tuple[str, ...] = ()  # elements with an IC= of their own in the netlist
    params: dict[str, float] = field(default_factory=dict)  # a .STEP variant's values

    def ic_lines(self) -> str:
        """The state at the beat's start as `.IC` lines (see `ic_text`)."""
        return ic_text(self.states, self.x0, self.period_s, self.own_ic)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.hemo is not None:
            out.update(self.hemo.to_dict())
        out.update({k: getattr(self, k) for k in COST_KEYS})
        out["method"] = self.method
        if self.note:
            out["note"] = self.note
        return out


def state_variables(circuit: C.Circuit) -> list[State]:
    """The transient's state, in element order: capacitor voltages, inductor currents."""
    out = []
    for e in circuit.elements:
        if isinstance(e, C.Capacitor):
            a, b = e.nodes[:2]
            out.append(State(e.name, f"V({a})" if b == "0" else f"V({a},{b})", "voltage"))
        elif isinstance(e, C.Inductor):
            out.append(State(e.name, f"I({e.name})", "current"))
    return out


class BeatMap:
    """x(0) -> x(T): one UIC transient of one period per call, counted in `beats`."""

    def __init__(self, circuit: C.Circuit, period: float):
        from circsim.fast.stepping import tmax_rule

        tran = circuit.tran
        if tran is None:
            raise UsageError("steady state needs a .TRAN analysis (its options and TSTEP)")
        if circuit.steps:
            raise NotSupportedError("not supported yet: steady state of a .STEP netlist")
        lines = [e for e in circuit.elements if isinstance(e, C.TransmissionLine)]
        if lines:  # a line's state is its waves over the last TD, not capacitors and inductors
            raise NotSupportedError(
                f"not supported yet: steady state of a circuit with transmission lines "
                f"({lines[0].name}: its state is the history of its waves)",
                lines[0].pos,
            )
        self.circuit = circuit
        self.period = float(period)
        self.states = state_variables(circuit)
        if not self.states:
            raise UsageError("the circuit has no capacitor or inductor: no state to make periodic")
        self.tmax = tmax_rule(tran)
        self.tran = tran
        self.beats = 0
        self.signals = [s.signal for s in self.states]
        self._index = {s.element: k for k, s in enumerate(self.states)}
        self._wraps = _time_varying_capacitors(circuit, self._index)
        # what a time-varying C reads, recorded with the states so its value at the end of a
        # beat can be evaluated
        self._record = list(
            dict.fromkeys([*self.signals, *(n for _, _, names in self._wraps for n in names)])
        )

    def _tran(self, beats: int) -> C.Tran:
        return C.Tran(
            tstep=self.tran.tstep,
            tstop=beats * self.period,
            tmax=self.tmax,
            uic=True,
            pos=self.tran.pos,
        )

    def _circuit(self, x: np.ndarray | None, beats: int) -> C.Circuit:
        """The netlist started from state x (None: its own start), only its transient."""
        elements = self.circuit.elements
        if x is not None:
            elements = [
                dataclasses.replace(e, ic=float(x[self._index[e.name]]))
                if e.name in self._index
                else e
                for e in elements
            ]
            tran, ic = self._tran(beats), {}
        else:  # the netlist's own start (bias point or UIC), for `beats` periods
            tran = dataclasses.replace(self._tran(beats), uic=self.tran.uic)
            ic = self.circuit.ic
        return dataclasses.replace(self.circuit, elements=elements, analyses=[tran], ic=ic)

    def run(
        self,
        x: np.ndarray | None,
        beats: int = 1,
        outputs: list[str] | None = None,
        default_outputs: bool = False,
    ) -> Result:
        """`beats` periods from x; the state signals only, unless `outputs` are named or
        `default_outputs` asks for the netlist's own (every node and branch)."""
        from circsim import api

        c = self._circuit(x, beats)
        self.beats += beats
        if outputs is None and not default_outputs:
            outputs = self._record
        elif outputs is not None:
            outputs = list(dict.fromkeys([*outputs, *self._record]))
        return api.run_circuit(c, outputs=outputs)

    def read(self, r: Result, t: float | None = None) -> np.ndarray:
        """The state at time t of a run (its last point by default)."""
        if t is None:
            return np.array([float(r[s][-1]) for s in self.signals])
        return np.array([float(np.interp(t, r.time, r[s])) for s in self.signals])

    def end_state(self, r: Result) -> np.ndarray:
        """The state one period into a run: x(T), the beat map's value, with the voltage of
        a capacitor whose C reads the time given as the one that keeps its charge across
        the restart at t = 0 (`_charge_kept`)."""
        if r.time[-1] > self.period * (1 + 1e-12):
            return self._charge_kept(r, self.read(r, self.period), self.period)
        return self._charge_kept(r, self.read(r), float(r.time[-1]))

    def _charge_kept(self, r: Result, g: np.ndarray, t: float) -> np.ndarray:
        """A beat ends at the left limit of the sources' wrap (MOD(TIME, T) is a corner the
        step lands on), and the next beat restarts at t = 0 from voltages: a C(t) that
        jumps at the wrap (a double-Hill activation is not 0 at T) would then gain or lose
        charge — blood volume — at every restart (seed_model.cir: +3e-4 mL a beat, so
        its beat map had no fixed point at 1e-6). The voltage carried over is q(T⁻)/C(0)."""
        for k, f, names in self._wraps:
            u = tuple(float(np.interp(t, r.time, r[n])) for n in names)
            c_end, c_start = f.value(t * (1 - 1e-12), u), f.value(0.0, u)
            if c_start:
                g[k] *= c_end / c_start
        return g

    def beat_end(self, r: Result, beats: int = 1) -> float:
        """The time the `beats`-th beat of a run ends."""
        return beats * self.period

    def state_at_end(self, r: Result, beats: int) -> np.ndarray:
        """The state where the `beats`-th beat of a run ends (its start's phase)."""
        t = self.beat_end(r, beats)
        return self._charge_kept(r, self.read(r, t), t)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.end_state(self.run(x))

    def many(self, starts: list[np.ndarray]) -> list[np.ndarray]:
        """x(T) of several starts: serially, or over `CIRCSIM_WORKERS` forked workers when
        that is set (circsim.parallel's rules then: no fork with other threads running,
        serial for fewer than four). Serial by default: on the shared 2-core machine a pool
        of 2 took 2.8 s for the Newton method on circulation.cir at HR 90 against 1.8–2.2 s
        serially (43 beats of ~40 ms; 2026-12-18), the same beats either way."""
        from circsim import parallel

        workers = parallel.workers_for(len(starts)) if os.environ.get("CIRCSIM_WORKERS") else 1
        if workers <= 1:
            return [self(x) for x in starts]
        import multiprocessing as mp

        _JOB["beat"] = self
        try:
            with mp.get_context("fork").Pool(workers) as pool:
                ends = pool.map(_one_beat, starts)
        finally:
            _JOB.clear()
        self.beats += len(starts)  # the workers counted in their own copies
        for e in ends:
            if isinstance(e, BaseException):
                raise e
        return ends


class PhaseBeatMap(BeatMap):
    """The autonomous beat's Poincaré map: from a state with the phase φ(0) = φ0 to the
    state where φ first reaches φ0 + 1, φ given back as φ0 (the phase condition: the beat
    starts where the phase does, so the phase is no unknown and its residual is 0). The
    period is what that takes; each run simulates the last period found plus AUTO_MARGIN
    (longer, by half each time, until the crossing is in it), and `period` follows the
    last beat. `beats` counts simulated time in periods."""

    def __init__(self, circuit: C.Circuit, period: float):
        super().__init__(circuit, period)
        phase = [k for k, st in enumerate(self.states) if st.signal.lower() == f"v({PHASE_NODE})"]
        if not phase:
            raise UsageError(
                f"--period auto needs a cardiac phase: a capacitor from node {PHASE_NODE} to "
                "ground (CARDIAC_PHASE, netlists/lib/cardio.lib) whose crossing of the next "
                "integer ends a beat"
            )
        self.k_phi = phase[0]

    def run(self, x, beats=1, outputs=None, default_outputs=False) -> Result:
        while True:
            r = super().run(x, beats + AUTO_MARGIN, outputs, default_outputs)
            if self._crossing(r, beats) is not None:
                return r
            self.period *= 1.5

    def _crossing(self, r: Result, beats: int = 1) -> float | None:
        """The time the phase reaches φ(0) + beats in the run (a located time point of
        the run: the phase's wrap is an event), or None."""
        phi = np.asarray(r[self.signals[self.k_phi]])
        target = phi[0] + beats
        after = np.nonzero(phi >= target)[0]
        if not after.size:
            return None
        i = int(after[0])
        if i == 0 or phi[i] == target:
            return float(r.time[i])
        t0, t1, p0, p1 = r.time[i - 1], r.time[i], phi[i - 1], phi[i]
        return float(t0 + (target - p0) * (t1 - t0) / (p1 - p0))

    def beat_end(self, r: Result, beats: int = 1) -> float:
        t = self._crossing(r, beats)
        if t is None:
            raise SimulationError("--period auto: the cardiac phase did not complete a beat")
        return t

    def end_state(self, r: Result) -> np.ndarray:
        t = self.beat_end(r)
        self.period = t
        g = self.read(r, t)
        g[self.k_phi] = float(r[self.signals[self.k_phi]][0])
        return g

    def state_at_end(self, r: Result, beats: int) -> np.ndarray:
        g = self.read(r, self.beat_end(r, beats))
        g[self.k_phi] = float(r[self.signals[self.k_phi]][0])
        return g


_JOB: dict = {}  # the beat map, set in the parent before forking


def _time_varying_capacitors(circuit: C.Circuit, index: Mapping[str, int]):
    """(state index, compiled C, the signals it reads) of every capacitor whose C is an
    expression of the time (the others keep C across a restart)."""
    from circsim.expr import compile_expr, depends_on_time, signals_of

    out = []
    for e in circuit.elements:
        if not isinstance(e, C.Capacitor) or e.charge is not None or e.name not in index:
            continue
        if isinstance(e.value, (int, float)) or not depends_on_time(e.value):
            continue
        inputs = signals_of(e.value)
        names = [f"{q.kind.upper()}({','.join(q.args)})" for q in inputs]
        out.append((index[e.name], compile_expr(e.value, inputs), names))
    return out


def _one_beat(x: np.ndarray):
    try:
        return _JOB["beat"](x)
    except Exception as exc:  # noqa: BLE001 - raised in the parent
        return exc


def is_auto(period: float | str | None) -> bool:
    return isinstance(period, str) and period.strip().lower() == "auto"


def period_of(circuit: C.Circuit, period: float | str | None) -> float:
    """The beat period in seconds: `period` (seconds), else 60/HR; for "auto" the first
    period an autonomous beat tries (60/HR, or AUTO_FIRST_PERIOD)."""
    if is_auto(period):
        hr = circuit.params.get("hr")
        return 60.0 / float(hr) if hr and float(hr) > 0 else AUTO_FIRST_PERIOD
    if isinstance(period, str):
        try:
            period = float(period)
        except ValueError:
            raise UsageError(f"--period: expected seconds or 'auto', got {period!r}") from None
    if period is None:
        hr = circuit.params.get("hr")
        if hr is None:
            raise UsageError("no period: give --period T (seconds) or a .PARAM HR (bpm)")
        period = 60.0 / float(hr)
    if not period > 0:
        raise UsageError(f"the period must be positive, got {period:g} s")
    return float(period)


def steady_state(
    source: str | os.PathLike | C.Circuit,
    period: float | str | None = None,
    *,
    tol: float = TOLERANCE,
    method: str = "anderson",
    max_beats: int = MAX_SHOOTING_BEATS,
    fallback_beats: int = FALLBACK_BEATS,
    x0: Mapping[str, float] | None = None,
    **params: float,
) -> SteadyState:
    """The periodic steady state of a netlist driven with period `period` (seconds; default
    60/HR from its `.PARAM HR`), or of an autonomous one (`period="auto"`: the beat ends
    where the cardiac phase V(phi) reaches its start + 1, the period found with the rest;
    PhaseBeatMap).

    Shooting (`method` "anderson", the default, or "newton" with a finite-difference
    monodromy) from the netlist's own start (or from `x0`, {element name: value}) until the
    cycle-to-cycle change of every state, relative to its peak over the beat, is below
    `tol`, within `max_beats` simulated beats; then up to `fallback_beats` plain beats
    from the best state found. Raises `SimulationError` with the residual per state when
    neither converges. `params` override `.PARAM`s as in `circsim.simulate`."""
    if method not in METHODS:
        raise UsageError(f"unknown steady-state method {method!r}; known: {', '.join(METHODS)}")
    if isinstance(source, C.Circuit):
        if params:
            raise UsageError("steady_state: .PARAM overrides apply to a netlist, not a Circuit")
        circuit = source
    else:
        from circsim import api

        circuit = api.load(source, params or None)
    T = period_of(circuit, period)
    beat = PhaseBeatMap(circuit, T) if is_auto(period) else BeatMap(circuit, T)
    final = _OutputRun(beat, circuit)
    # the first beat from the netlist's own start gives the start and each state's scale
    first = beat.run(None)
    start = beat.read(first, 0.0)
    if x0:
        start = start.copy()
        for name, v in x0.items():
            k = beat._index.get(name.lower())
            if k is None:
                raise UsageError(f"x0: no capacitor or inductor named {name!r}")
            start[k] = float(v)
        first = beat.run(start)
    scale = np.maximum(np.array([np.max(np.abs(first[s])) for s in beat.signals]), _SCALE_FLOOR)
    g0 = beat.end_state(first)
    if method == "anderson":
        best, g_best, history, iterations, why, steady = _anderson(
            beat, start, g0, scale, tol, max_beats, final
        )
    else:
        best, g_best, history, iterations, why = _newton(beat, start, g0, scale, tol, max_beats)
        steady = None
    method_used, note = method, ""
    if why:  # shooting failed: plain beats from the best state found
        note = f"shooting did not converge ({why}); plain beats from its best state"
        if fallback_beats < 1:
            raise SimulationError(_failure(beat, best, g_best, scale, tol, "no plain beats"))
        best, g_best, ok = _plain(beat, g_best, scale, tol, fallback_beats, history)
        method_used = "plain beats"
        if not ok:
            raise SimulationError(_failure(beat, best, g_best, scale, tol, note))
    if steady is None:
        # on from the end of the last beat shot (on the cycle already): the output beats
        # give the steady beat, its own residual, and the hemodynamics
        beats_to_converge = math.ceil(beat.beats - 1e-9)
        best = g_best
        steady = final.run(best)
        g_check = beat.end_state(steady)
        residual = float(np.max(np.abs(g_check - best) / scale))
        history.append(residual)
    else:  # the converged beat was the first of the output beats already
        beats_to_converge = math.ceil(beat.beats - (final.beats - 1) - 1e-9)
        residual = history[-1]
        beat.end_state(steady)  # (an autonomous beat's period: the converged beat's)
    T = beat.period
    report = final.hemo(steady)
    if residual >= tol:  # the beat after the converged one changed more: say so
        note = (note + "; " if note else "") + (
            f"the steady beat's own cycle-to-cycle change is {residual:.3g}, above {tol:g}"
        )
    return SteadyState(
        result=_first_beat(steady, T),
        states=beat.states,
        x0=best,
        period_s=T,
        shooting_iterations=iterations,
        beats_of_work=math.ceil(beat.beats - 1e-9),
        beats_to_converge=beats_to_converge,
        residual=residual,
        method=method_used,
        hemo=report,
        history=history,
        note=note,
        own_ic=tuple(
            e.name
            for e in circuit.elements
            if isinstance(e, (C.Capacitor, C.Inductor)) and e.ic is not None
        ),
    )


def steady_variants(
    source: str | os.PathLike,
    circuit: C.Circuit,
    overrides: Mapping[str, float],
    period: float | str | None = None,
    **options: Any,
) -> list[SteadyState]:
    """Every `.STEP` variant of `circuit` (`source` loaded with `overrides`) at its own
    periodic steady state, in `.STEP` order, each with its values in `params`. The variants
    are elaborated as `.STEP` runs are (`api.variant_plan`); `options` are
    `steady_state`'s. The period is found per variant (60/HR follows a stepped HR)."""
    from circsim import api

    variants = api.step_variants(circuit)
    plan = api.variant_plan(source, overrides, [s.name for s in circuit.steps], variants[0])
    out = []
    for v in variants:
        c, _ = plan.circuit(v)
        s = steady_state(dataclasses.replace(c, steps=[]), period, **options)
        s.params = dict(v)
        s.result.params = dict(v)
        out.append(s)
    return out


def _anderson(beat: BeatMap, x: np.ndarray, g: np.ndarray, scale, tol, max_beats, final):
    """Type-II Anderson mixing on the scaled residual f = (g − x)/scale, full memory.
    An iterate the last contraction predicts to converge is simulated as the output run
    (`final`, SPECULATE): when it converges, its beats are the output and cost nothing
    more; when not, its second beat is lost (not a pair of the secant history: a beat
    continued differs from one restarted by up to 3e-5 on seed_model.cir, its first steps
    — the beat map is the restarted one).
    Returns (x, g(x), residual history, iterations, why it failed or "", the output
    run of the converged iterate or None)."""
    xs, gs, fs = [x / scale], [g / scale], [(g - x) / scale]
    res = [float(np.max(np.abs(fs[0])))]
    history = list(res)
    iterations = 0
    steady = None
    while True:
        best = int(np.argmin(res))
        if res[-1] < tol:
            return xs[-1] * scale, gs[-1] * scale, history, iterations, "", steady
        if beat.beats >= max_beats:
            why = f"{beat.beats:g} beats, residual {res[best]:.3g}"
            return xs[best] * scale, gs[best] * scale, history, iterations, why, None
        if res[-1] > 10 * res[best]:
            # a bad secant step: forget the secants, go on from the best beat
            xs, gs, fs, res = [xs[best]], [gs[best]], [fs[best]], [res[best]]
        iterations += 1
        m = len(fs) - 1
        if m == 0:
            y = gs[-1]
            predicted = res[-1]
        else:
            dF = np.column_stack([fs[j + 1] - fs[j] for j in range(m)])
            dG = np.column_stack([gs[j + 1] - gs[j] for j in range(m)])
            gamma = np.linalg.lstsq(dF, fs[-1], rcond=1e-12)[0]
            y = gs[-1] - dG @ gamma
            # the last contraction again (the secant model's own prediction, the least-
            # squares residual, was optimistic: on cardiovascular.cir at HR 90 it cost a beat)
            predicted = res[-1] * min(1.0, res[-1] / res[-2])
        if predicted < SPECULATE * tol:
            run = final.run(y * scale)
            g1 = beat.end_state(run) / scale
            pairs = [(y, g1)]
            if np.max(np.abs(g1 - y)) < tol:
                steady = run
        else:
            pairs = [(y, beat(y * scale) / scale)]
        for yy, gy in pairs:
            xs.append(yy)
            gs.append(gy)
            fs.append(gy - yy)
            res.append(float(np.max(np.abs(fs[-1]))))
            history.append(res[-1])


def _newton(beat: BeatMap, x: np.ndarray, g: np.ndarray, scale, tol, max_beats):
    """Newton on f(x) = g(x) − x with the monodromy by forward differences (one beat per
    state), its step by least squares (the singular direction of a conserved quantity
    left alone) and halved while it does not reduce the residual."""
    import scipy.linalg

    n = len(x)
    y, gy = x / scale, g / scale
    f = gy - y
    history = [float(np.max(np.abs(f)))]
    iterations = 0
    while history[-1] >= tol:
        if beat.beats + n + 1 > max_beats:
            return (
                y * scale,
                gy * scale,
                history,
                iterations,
                (f"{beat.beats} beats, residual {history[-1]:.3g}"),
            )
        iterations += 1
        # scaled states are O(1): a step well above the beat map's noise (its step
        # sequence moves with the start: 1e-6 gave a monodromy 1e-3 off on a linear RC)
        h = 1e-4 * np.maximum(np.abs(y), 1.0)
        starts = []
        for i in range(n):
            e = y.copy()
            e[i] += h[i]
            starts.append(e * scale)
        M = (np.column_stack(beat.many(starts)) / scale[:, None] - gy[:, None]) / h
        J = M - np.eye(n)
        step = scipy.linalg.lstsq(J, -f, cond=1e-8)[0]
        lam = 1.0
        while True:
            yn = y + lam * step
            gn = beat(yn * scale) / scale
            fn = gn - yn
            if np.max(np.abs(fn)) < history[-1] or lam < 1 / 16 or beat.beats >= max_beats:
                break
            lam /= 2
        y, gy, f = yn, gn, fn
        history.append(float(np.max(np.abs(f))))
    return y * scale, gy * scale, history, iterations, ""


def _plain(beat: BeatMap, x: np.ndarray, scale, tol, beats: int, history: list[float]):
    """Plain beats from x: (x, g(x), converged)."""
    g = x
    for _ in range(beats):
        x = g
        g = beat(x)
        history.append(float(np.max(np.abs(g - x) / scale)))
        if history[-1] < tol:
            return x, g, True
    return x, g, False


def _failure(beat: BeatMap, x, g, scale, tol, note) -> str:
    rel = (g - x) / scale
    order = np.argsort(-np.abs(rel))
    lines = [
        f"steady state not converged: cycle-to-cycle change {np.max(np.abs(rel)):.3g} "
        f"(tolerance {tol:g}) after {beat.beats} beats; {note}",
        "  residual per state (relative to its peak over the beat):",
    ]
    for k in order:
        s = beat.states[k]
        lines.append(f"    {s.signal:<28s} {rel[k]: .3e}  (start {x[k]:.6g}, end {g[k]:.6g})")
    return "\n".join(lines)


class _OutputRun:
    """The run the outputs come from: OUTPUT_BEATS beats from a state on the cycle with the
    netlist's outputs (plus the states), one when the netlist has no hemodynamic roles.
    Its first beat is the steady beat; the hemodynamics are those of its second beat, the
    one away from the UIC start (whose first steps differ from a continued run's and move
    a metric read at the beat's onset, the EDP, by up to 1e-2: the restart, not the
    record's edge, is what matters), read on that beat repeated (`_periodic`): a steady
    beat is its own continuation to the tolerance, so the beat after it need not be
    simulated for its onset to be found."""

    def __init__(self, beat: BeatMap, circuit: C.Circuit):
        from circsim.hemo import roles_from_annotations

        self.beat = beat
        self.roles = roles_from_annotations(circuit.annotations, circuit.source or "<netlist>")
        self.outputs = None
        if circuit.outputs is not None:
            self.outputs = list(dict.fromkeys([*circuit.outputs, *beat.signals]))
        self.beats = OUTPUT_BEATS if self.roles else 1

    def run(self, x: np.ndarray) -> Result:
        return self.beat.run(
            x, self.beats, outputs=self.outputs, default_outputs=self.outputs is None
        )

    def hemo(self, r: Result):
        from circsim.hemo import analyze

        if not self.roles:
            return None
        t1, t2 = self.beat.beat_end(r, 1), self.beat.beat_end(r, 2)
        report = analyze(_periodic(r, t1, t2), self.roles, beats=1)
        # the copies are equal by construction: their change says nothing (`residual` does)
        report.metrics["cycle_to_cycle_change"] = None
        return report


def _periodic(r: Result, t1: float, t2: float, copies: int = 3) -> Result:
    """The run's beat [t1, t2] repeated `copies` times from t = 0 (each copy's first point
    left out: it is the previous copy's last to the tolerance)."""
    t = np.asarray(r.time)
    eps = 1e-9 * t2
    seg = np.nonzero((t >= t1 - eps) & (t <= t2 + eps))[0]
    period = float(t[seg[-1]] - t[seg[0]])
    tail = seg[1:]
    idx = np.concatenate([seg] + [tail] * (copies - 1))
    shift = np.concatenate(
        [np.zeros(seg.size)] + [np.full(tail.size, k * period) for k in range(1, copies)]
    )
    return dataclasses.replace(
        r,
        time=t[idx] - t[seg[0]] + shift,
        signals={k: np.asarray(v)[idx] for k, v in r.signals.items()},
        analyses={},
    )


def _first_beat(r: Result, T: float) -> Result:
    """The run's points in [0, T] as their own Result (the second beat only served hemo)."""
    t = np.asarray(r.time)
    end = int(np.searchsorted(t, T * (1 + 1e-12), side="right"))
    return dataclasses.replace(
        r,
        time=t[:end],
        signals={k: np.asarray(v)[:end] for k, v in r.signals.items()},
        analyses={},
    )


def ic_text(states: list[State], x: np.ndarray, period: float, own_ic=()) -> str:
    """The state as lines a netlist can `.INCLUDE`: `.IC V(node)=value` per grounded
    capacitor node. `.IC` sets node voltages only, and an element's own IC= wins over it
    under UIC, so inductor currents and the elements in `own_ic` are listed as comments
    (their IC= values are to be set in the netlist)."""
    own = set(own_ic)
    lines = [f"* periodic steady state (period {period:.9g} s), written by circsim steady"]
    for s, v in zip(states, x, strict=True):
        why = ""
        if s.kind == "current" or "," in s.signal:
            why = "  (not settable by .IC: set IC= on the element)"
        elif s.element in own:
            why = "  (the element's own IC= wins over .IC: set it there)"
        lines.append(f"* {s.element}: {s.signal} = {v:.12g}{why}")
    for s, v in zip(states, x, strict=True):
        if s.kind == "voltage" and "," not in s.signal:
            lines.append(f".IC {s.signal}={v:.12g}")
    return "\n".join(lines) + "\n"
