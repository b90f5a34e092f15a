"""Assembly, linear solves and Newton in Python, on a compiled System: for the reference.

Not the product's (the compiled kernel assembles and solves in C): the tests' independent
reference integrator (integrator.py) and bias point (bias.py) solve with it, and the
Jacobian tests evaluate residuals with it. At one time point the integrator turns
`P·dq/dt` into `P·(alpha·q + beta)`; this module assembles `J = dF/dx + alpha·P·dq/dx`
from the stamp groups (the devices' own Python `update`/`load`, generated from the same
device description as the kernel's C), forms the companion right-hand side and iterates
`J·x_new = rhs` until SPICE's convergence test holds: `|Δx| ≤ reltol·max(|x_new|, |x_old|)
+ (vntol for voltages, abstol for currents)`, with no junction limiting in the last
iteration. Factorisations are reused while the matrix values do not change.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from circsim.devices.base import NlValues, TvValues
from circsim.errors import SimulationError
from circsim.mna import bincount


@dataclass
class NewtonResult:
    x: np.ndarray
    converged: bool
    iterations: int
    worst: int = -1  # unknown with the largest last update


# Up to this many unknowns a sparse layout is solved densely (LAPACK on the scattered
# matrix): SuperLU's per-call cost made the Python solve 2.1–2.4× slower on the shipped
# 14–36-unknown netlists (measured 2026-12-18).
DENSE_SOLVE_MAX = 200


class LinearSolver:
    """Solves J·x = rhs, refactoring only when J's values change."""

    def __init__(self, system):
        self.layout = system.layout
        self.system = system
        self._data: np.ndarray | None = None
        self._lu = None
        self.factorizations = 0
        # the engine's slot arrays by SLOT_GROUPS name, for naming a non-finite stamp
        self.stamps: Callable[[], dict[str, np.ndarray]] | None = None
        lay = self.layout
        self._dense_pos = None  # where each CSC entry lands in a dense n·n array
        if lay.sparse and lay.n <= DENSE_SOLVE_MAX:
            counts = np.diff(np.asarray(lay.csc_indptr, dtype=np.int64))
            cols = np.repeat(np.arange(lay.n, dtype=np.int64), counts)
            self._dense_pos = np.asarray(lay.csc_rows, dtype=np.int64) * lay.n + cols

    def solve(
        self, data: np.ndarray, rhs: np.ndarray, changed: bool = False, check: bool = True
    ) -> np.ndarray:
        """`changed=True` skips the reuse test when the caller knows J was rebuilt;
        `check=False` leaves a non-finite solution to the caller (Newton cuts the step)."""
        lay = self.layout
        same = not changed and self._data is not None and np.array_equal(data, self._data)
        if lay.sparse and self._dense_pos is None:
            if not same:
                from scipy.sparse.linalg import splu

                try:
                    self._lu = splu(lay.to_matrix(data), permc_spec="COLAMD")
                except RuntimeError:
                    raise self._singular(data) from None
                self._data = data.copy()
                self.factorizations += 1
            x = self._lu.solve(rhs)
        else:
            if not same:
                if self._dense_pos is not None:  # a small sparse layout, scattered
                    dense = np.zeros(lay.n * lay.n)
                    dense[self._dense_pos] = data
                    self._lu = dense.reshape(lay.n, lay.n)
                else:
                    self._lu = data.reshape(lay.n, lay.n)
                # a rebuilt J (`changed`) is not kept: the next unchanged one must not match
                # a stale copy and reuse this matrix
                self._data = None if changed else data.copy()
                self.factorizations += 1
            try:
                x = np.linalg.solve(self._lu, rhs)
            except np.linalg.LinAlgError:
                raise self._singular(data) from None
        if check and not math.isfinite(float(x.sum())):
            raise self._singular(data)
        return x

    def _singular(self, data: np.ndarray) -> SimulationError:
        stamps = self.stamps() if self.stamps is not None else None
        return self.system.singular_error(data, stamps)


class Assembler:
    """Holds the per-step and per-iteration slot arrays and assembles J and rhs."""

    def __init__(self, system):
        self.sys = system
        lay = self.lay = system.layout
        self.tv = TvValues(np.zeros(lay.n_tv_g), np.zeros(lay.n_tv_b), np.zeros(lay.n_tv_s))
        self.nl = NlValues(
            np.zeros(lay.n_nl_g),
            np.zeros(lay.n_nl_rhs),
            np.zeros(lay.n_nl_q),
            np.zeros(lay.n_nl_s),
            gmin=system.options.gmin,
            reltol=system.options.reltol,
            abstol=system.options.abstol,
        )
        self.solver = LinearSolver(system)
        self.solver.stamps = self.slot_arrays
        self.extra_diag: np.ndarray | None = None  # (n,) conductances to ground (gmin, shunts)
        self.extra_pos: np.ndarray | None = None  # other temporary entries (IC holds)
        self.extra_vals: np.ndarray | None = None
        self.extra_rhs: np.ndarray | None = None
        self.diag_pos = lay.diagonal_positions()
        self.atol = np.where(system.is_node, system.options.vntol, system.options.abstol)

    def slot_arrays(self) -> dict[str, np.ndarray]:
        tv, nl = self.tv, self.nl
        return {
            "tv_g": tv.g,
            "tv_b": tv.b,
            "tv_s": tv.s,
            "nl_g": nl.g,
            "nl_rhs": nl.rhs,
            "nl_q": nl.q,
            "nl_s": nl.s,
        }

    def update_time(self, t: float, source_scale: float = 1.0, te: float | None = None) -> None:
        """The per-step slots at time t; the devices other than the independent sources
        see `te` when given (a landing step's left limit, circsim.fast.stepping.LEFT_LIMIT)."""
        self.tv.source_scale = source_scale
        if te is None:
            te = t
        for d in self.sys.tv_devices:
            d.update(t if d.independent_source else te, self.tv)

    def base_matrix(self, alpha: float) -> np.ndarray:
        lay = self.lay
        J = lay.JG + alpha * lay.JS if alpha else lay.JG.copy()
        tv = self.tv
        lay.tvg.add(J, tv.g)
        if lay.n_tv_s and alpha:
            lay.tvs.add(J, alpha * lay.tvs_sign * tv.s[lay.tvs_slot])
        if self.extra_diag is not None:
            keep = self.diag_pos >= 0
            J[self.diag_pos[keep]] += self.extra_diag[keep]
        if self.extra_pos is not None:
            np.add.at(J, self.extra_pos, self.extra_vals)
        return J

    def base_rhs(self, alpha: float, beta: np.ndarray | None) -> np.ndarray:
        lay = self.lay
        rhs = lay.b_const.copy()
        lay.tv_b.add(rhs, self.tv.b)
        if beta is not None and lay.n_states:
            rhs -= lay.rows_of_states(beta)
        if self.extra_rhs is not None:
            rhs += self.extra_rhs
        return rhs

    def states(self, x: np.ndarray, x_load: np.ndarray | None) -> np.ndarray:
        """The charge/flux states at x (nonlinear parts linearised at the last load)."""
        lay = self.lay
        q = lay.states_of(x, self.tv.s)
        if lay.n_nl_q:
            nl = self.nl
            qn = nl.q.copy()
            if lay.n_nl_s and x_load is not None:
                ok = lay.nls_ok
                dx = x[lay.nls_c[ok]] - x_load[lay.nls_c[ok]]
                np.add.at(qn, lay.nls_qslot[ok], nl.s[ok] * dx)
            q += bincount(lay.nl_q_states, qn, lay.n_states)
        return q

    def _with_nonlinear(self, x, t, alpha, J0, rhs0, has_q):
        """J and rhs with every nonlinear device loaded (linearised) at x."""
        lay, nl = self.lay, self.nl
        nl.limited = False
        xl = x.tolist()  # devices read scalars: a list is far cheaper than an array
        for d in self.sys.nl_devices:
            d.load(xl, t, nl)
        J = J0.copy()
        lay.nlg.add(J, nl.g)
        rhs = rhs0.copy()
        lay.nl_rhs.add(rhs, nl.rhs)
        if has_q:
            lay.nls.add(J, alpha * lay.nls_sign * nl.s[lay.nls_slot])
            # companion of a nonlinear charge: alpha·P·(dq/dx·x − q)
            comp = -nl.q
            if lay.n_nl_s:
                ok = lay.nls_ok
                comp = comp + bincount(lay.nls_qslot[ok], nl.s[ok] * x[lay.nls_c[ok]], lay.n_nl_q)
            qv = bincount(lay.nl_q_states, comp, lay.n_states)
            rhs += alpha * lay.rows_of_states(qv)
        return J, rhs

    def residual_and_jacobian(
        self, x: np.ndarray, t: float, alpha: float, beta: np.ndarray | None
    ) -> tuple[np.ndarray, object]:
        """The discretised residual G(x) = J·x − rhs and its Jacobian J at exactly x (no
        junction limiting), after `update_time(t)`. For tests and diagnostics."""
        x = np.asarray(x, dtype=float)
        for d in self.sys.nl_devices:
            d.init_newton(x)  # limiting starts from x itself: loads happen at x
        J0 = self.base_matrix(alpha)
        rhs0 = self.base_rhs(alpha, beta)
        J, rhs = self._with_nonlinear(x, t, alpha, J0, rhs0, bool(self.lay.n_nl_q and alpha))
        M = self.lay.to_matrix(J)
        return M @ x - rhs, M

    def newton(
        self,
        x0: np.ndarray,
        t: float,
        alpha: float,
        beta: np.ndarray | None,
        max_iter: int,
        min_iter: int = 2,
        x_ref: np.ndarray | None = None,
    ) -> NewtonResult:
        """Iterate from x0. `min_iter=1` accepts the first iterate when it already moved
        less than the tolerance (x0 is then a predictor close to the solution, and the
        Newton error after the step is of the order of that move squared). Junction
        limiting starts from `x_ref` (the last accepted point) when given, never from a
        predicted guess."""
        sys_ = self.sys
        lay = self.lay
        opts = sys_.options
        self.x_load = None
        J0 = self.base_matrix(alpha)
        rhs0 = self.base_rhs(alpha, beta)
        if not sys_.nl_devices:
            try:
                x = self.solver.solve(J0, rhs0)
            except SimulationError as exc:
                raise sys_.value_fault(x0, t, exc) or exc from None
            return NewtonResult(x, True, 1)
        x = x0.copy()
        for d in sys_.nl_devices:
            d.init_newton(x if x_ref is None else x_ref)
        nl = self.nl
        atol = self.atol
        reltol = opts.reltol
        has_q = bool(lay.n_nl_q and alpha)
        worst = -1
        for it in range(1, max_iter + 1):
            J, rhs = self._with_nonlinear(x, t, alpha, J0, rhs0, has_q)
            try:
                x_new = self.solver.solve(J, rhs, changed=True, check=False)
            except SimulationError as exc:
                raise sys_.value_fault(x, t, exc) or exc from None
            if not math.isfinite(float(x_new.sum())):  # overflow: cut the step
                return NewtonResult(x, False, it, int(np.argmin(np.isfinite(x_new))))
            dx = np.abs(x_new - x)
            excess = dx - reltol * np.maximum(np.abs(x_new), np.abs(x)) - atol
            self.x_load = x  # where the device values in `nl` were evaluated
            x = x_new
            if excess.max() <= 0.0:
                if not nl.limited and it >= min_iter:
                    return NewtonResult(x, True, it)
            else:
                worst = int(np.argmax(excess))
        return NewtonResult(x, False, max_iter, worst)
