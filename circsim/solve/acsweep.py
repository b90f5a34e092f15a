"""`.AC`: the small-signal response at the bias point, one complex solve per frequency.

The circuit is linearised once at its operating point (the same bias point as `.OP`):
G = dF/dx and C = P·dq/dx, from the kernel (`circsim.fast.kernel.Kernel.linearise`, the
kernel's own bias point). Every independent source
with an `AC mag [phase]` drives the right-hand side B with mag·e^{j·phase}, in the row and
with the sign its own `update` writes its value with, so no source's stamp is restated
here. Then (G + jωC + D(ω))·X = B per frequency, D the delayed couplings of transmission
lines (`Device.ac_delays`: coefficient·e^(−jω·TD) at a matrix entry), batched dense LAPACK
up to `DENSE_MAX` unknowns, SuperLU per frequency above. The frequencies follow
ngspice 39 (`frequencies`). No I/O here: the Result goes to the sinks that take whole
results (`Sink.result`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from circsim import circuit as C
from circsim.errors import NetlistError, SimulationError
from circsim.results.waveforms import Result

MAX_POINTS = 1_000_000
# Batched dense LAPACK up to this many unknowns, SuperLU per frequency above. Measured on
# the transmission-line ladder (benchmarks/ac_sweep.py's deck, 2-core machine at load ~10,
# 100 frequencies): dense 7 / 144 / 387 µs a frequency at 14 / 32 / 62 unknowns against
# SuperLU's 613 / 502 / 645 µs; at 101 unknowns dense took 10 ms, SuperLU 0.85 ms.
DENSE_MAX = 64
# the batched dense solve holds this many complex matrix entries at a time (~32 MB)
_DENSE_BATCH = 2_000_000


def frequencies(ac: C.Ac) -> np.ndarray:
    """The frequencies of `.AC`, as ngspice 39 makes them, except where its rule fails:

    - DEC: K = floor(log10(fstop/fstart)·n) steps of equal ratio from fstart to exactly
      fstop (ngspice 39 adjusts the ratio so that the sweep ends on fstop); when fstop is
      less than one step above fstart (K = 0) the two ends, or one point when they are
      equal (ngspice runs no point, or does not stop).
    - OCT: fstart·2^(k/n) up to fstop (ngspice's rule: the sweep need not end on fstop).
    - LIN: n points from fstart to fstop, both included (ngspice 39 makes one point for
      n = 2).
    """
    n, f0, f1 = ac.points, ac.fstart, ac.fstop
    if ac.sweep == "lin":
        count = n
    elif ac.sweep == "dec":
        count = math.floor(abs(math.log10(f1 / f0)) * n) + 1
        if count == 1 and f1 > f0:
            count = 2
    else:
        count = math.floor(math.log2(f1 / f0) * n * (1 + 1e-12)) + 1
    if count > MAX_POINTS:
        raise NetlistError(f".AC: {count} frequencies, more than {MAX_POINTS}", ac.pos)
    if ac.sweep == "lin":
        return np.linspace(f0, f1, count) if count > 1 else np.array([f0])
    k = np.arange(count, dtype=float)
    if ac.sweep == "dec":
        f = f0 * (f1 / f0) ** (k / max(count - 1, 1))
        f[-1] = f1
        return f
    return f0 * 2.0 ** (k / n)


def stimulus(system) -> np.ndarray:
    """B: every `AC mag [phase]` source's phasor in its right-hand-side rows. A source's
    rows and sign are read off its own `update` run with a unit value (through the
    `external` hook a rig input uses), at the layout's scatter of right-hand sides."""
    from circsim.devices.base import TvValues

    lay = system.layout
    b = np.zeros(system.n, dtype=complex)
    for d in system.source_devices:
        ac = d.element.ac
        if ac is None or ac[0] == 0:
            continue
        tv = TvValues(np.zeros(lay.n_tv_g), np.zeros(lay.n_tv_b), np.zeros(lay.n_tv_s))
        saved, d.external = d.external, lambda: 1.0
        try:
            d.update(0.0, tv)
        finally:
            d.external = saved
        unit = np.zeros(system.n)
        lay.tv_b.add(unit, tv.b)
        b += unit * (ac[0] * np.exp(1j * math.radians(ac[1])))
    return b


def delays(system) -> list[tuple[int, int, float, float]]:
    """Every (row, column, coefficient, delay) of the devices' delayed couplings."""
    return [e for d in system.devices if hasattr(d, "ac_delays") for e in d.ac_delays()]


def solve(G, Cm, b: np.ndarray, freqs: np.ndarray, pos=None, delayed=()) -> np.ndarray:
    """X[k] solving (G + j·2π·f_k·C + D_k)·X = b for every frequency: (len(freqs), n)
    complex, D_k = Σ coefficient·e^(−j·2π·f_k·delay) at its (row, column) of `delayed`.
    A singular matrix is a SimulationError naming the frequency (at `pos`, the card)."""
    n = len(b)
    w = 2.0 * np.pi * np.asarray(freqs, dtype=float)
    if n > DENSE_MAX:
        return _solve_sparse(G, Cm, b, w, freqs, pos, delayed)
    rows = np.asarray([e[0] for e in delayed], dtype=np.int64)
    cols = np.asarray([e[1] for e in delayed], dtype=np.int64)
    coef = np.asarray([e[2] for e in delayed], dtype=float)
    tds = np.asarray([e[3] for e in delayed], dtype=float)
    Gd = G.toarray() if hasattr(G, "toarray") else np.asarray(G)
    Cd = Cm.toarray() if hasattr(Cm, "toarray") else np.asarray(Cm)
    X = np.empty((len(w), n), dtype=complex)
    batch = max(1, _DENSE_BATCH // max(n * n, 1))
    for a in range(0, len(w), batch):
        ws = w[a : a + batch]
        A = Gd[None, :, :] + (1j * ws)[:, None, None] * Cd[None, :, :]
        if len(rows):
            phase = coef[None, :] * np.exp(-1j * ws[:, None] * tds[None, :])
            for k in range(len(rows)):  # entries may repeat: add each
                A[:, rows[k], cols[k]] += phase[:, k]
        try:
            X[a : a + len(ws)] = np.linalg.solve(A, np.broadcast_to(b, (len(ws), n))[..., None])[
                ..., 0
            ]
        except np.linalg.LinAlgError:
            for k in range(len(ws)):  # which frequency: solve them one by one
                try:
                    X[a + k] = np.linalg.solve(A[k], b)
                except np.linalg.LinAlgError:
                    raise _singular(freqs[a + k], pos) from None
    return X


def _solve_sparse(G, Cm, b, w, freqs, pos, delayed=()) -> np.ndarray:
    from scipy.sparse import csc_matrix
    from scipy.sparse.linalg import splu

    G, Cm = csc_matrix(G), csc_matrix(Cm)
    if delayed:  # D(ω) as a matrix of the same shape per frequency (few entries)
        D = [csc_matrix(([c], ([r], [k])), shape=G.shape) for r, k, c, _ in delayed]
        tds = [e[3] for e in delayed]
    # The layout's two matrices share one pattern: each frequency then only writes the
    # values G + jωC (a sparse sum per frequency cost as much as the factorisation).
    shared = np.array_equal(G.indptr, Cm.indptr) and np.array_equal(G.indices, Cm.indices)
    M = csc_matrix((G.data.astype(complex), G.indices, G.indptr), shape=G.shape)
    X = np.empty((len(w), len(b)), dtype=complex)
    for k, wk in enumerate(w):
        if delayed:
            M = G + (1j * wk) * Cm
            for Dk, td in zip(D, tds, strict=True):
                M = M + Dk * np.exp(-1j * wk * td)
            M = csc_matrix(M)
        elif shared:
            M.data = G.data + (1j * wk) * Cm.data
        else:
            M = (G + (1j * wk) * Cm).tocsc()
        try:
            X[k] = splu(M).solve(b)
        except RuntimeError:  # SuperLU: "Factor is exactly singular"
            raise _singular(freqs[k], pos) from None
    return X


def _singular(f: float, pos) -> SimulationError:
    return SimulationError(
        f".AC: the small-signal matrix is singular at {f:g} Hz (a node with no path to "
        "ground at that frequency, or a loop of voltage sources and inductors)",
        pos,
    )


def _ac_resistances(system, G):
    """G with ngspice's `R … ac=Rac` resistors conducting 1/Rac instead of 1/R: the one
    place a device's small-signal value is not its bias-point slope (the element keeps
    both; its equations, and so the kernel, know only R)."""
    dg = []
    for d in system.devices:
        el = d.element
        if isinstance(el, C.Resistor) and el.ac is not None and d.branch is None:
            a, b = d.idx
            dg.append((a, b, 1.0 / el.ac - 1.0 / float(el.value)))
    if not dg:
        return G
    rows, cols, vals = [], [], []
    for a, b, g in dg:
        for r, c, sign in ((a, a, 1.0), (b, b, 1.0), (a, b, -1.0), (b, a, -1.0)):
            if r >= 0 and c >= 0:
                rows.append(r)
                cols.append(c)
                vals.append(sign * g)
    if hasattr(G, "toarray"):
        from scipy.sparse import coo_matrix

        return (G + coo_matrix((vals, (rows, cols)), shape=G.shape)).tocsc()
    G = np.array(G, dtype=float)
    np.add.at(G, (np.array(rows), np.array(cols)), np.array(vals))
    return G


def ac_sweep(system, ac: C.Ac, outputs, bias) -> Result:
    """The AC Result: `frequency` as its scale, a complex array per output signal."""
    t0 = time.perf_counter()
    x, st = bias.op(0.0, hold_ic=True, dc_values=True)  # the bias point of .OP
    G, Cq = bias.linearise(x, 0.0)
    lay = system.layout
    freqs = frequencies(ac)
    G = _ac_resistances(system, lay.to_matrix(G))
    X = solve(G, lay.to_matrix(Cq), stimulus(system), freqs, ac.pos, delays(system))
    specs = system.outputs(outputs)
    signals = {}
    for s in specs:
        keep = s.idx >= 0
        signals[s.name] = X[:, s.idx[keep]] @ s.coef[keep].astype(complex)
    circuit = system.circuit
    r = Result(
        time=freqs,
        signals=signals,
        title=circuit.title,
        analysis="ac",
        units={s.name: s.unit for s in specs},
        params=dict(circuit.params),
        meta={"annotations": list(circuit.annotations), "ac_columns": circuit.ac_columns},
    )
    r.stats = {
        **st,
        "engine": bias.engine,
        "frequencies": len(freqs),
        "unknowns": system.n,
        "wall_time_s": time.perf_counter() - t0,
    }
    return r
