"""Modified nodal analysis: unknown indices, stamp registration and fast assembly.

The engine solves `F(x, t) + P·dq/dt = 0`: `x` holds node voltages then branch currents,
`q` the charge/flux *states* of reactive devices (one per capacitor, inductor, nonlinear
charge), and `P` says which rows each state's current `dq/dt` enters. Devices register their
contributions once, at compile time, in a `Stamps` object, by how often they change:

- constant: `G` entries (dF/dx), the source vector `b` (F = G·x − b), state rows `S` (q = S·x);
- per step ("tv", time-varying): G entries, b entries and S entries whose *values* a device
  writes into preallocated slots once per time point (sources, C(t), affine ABM);
- per Newton iteration ("nl"): Jacobian entries, companion right-hand-side entries and
  nonlinear charges with their derivatives.

`finalize()` turns the registrations into index arrays so that assembling a Jacobian is a
single `np.bincount` per group into a dense matrix or a CSC data array with a fixed pattern
(the sparse symbolic structure never changes during a run). Ground is index −1: entries that
touch it are registered like any other and dropped here, so devices never special-case
node 0. This module does not know any device or analysis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

GROUND_INDEX = -1


def bincount(idx: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """Sum weights into n float bins (numpy returns ints for empty input)."""
    if len(idx) == 0:
        return np.zeros(n)
    return np.bincount(idx, weights=weights, minlength=n)


@dataclass
class Unknowns:
    """Names of the unknowns: node voltages first, then branch currents."""

    nodes: list[str] = field(default_factory=list)
    branches: list[str] = field(default_factory=list)  # element names owning a branch
    node_index: dict[str, int] = field(default_factory=dict)
    branch_index: dict[str, int] = field(default_factory=dict)
    internal: set[str] = field(default_factory=set)  # device-internal nodes (not output)

    def add_node(self, name: str) -> int:
        if name == "0":
            return GROUND_INDEX
        i = self.node_index.get(name)
        if i is None:
            i = len(self.nodes)
            self.nodes.append(name)
            self.node_index[name] = i
        return i

    def add_branch(self, owner: str) -> int:
        """Branches are numbered after every node: call only once all nodes are known."""
        i = len(self.nodes) + len(self.branches)
        self.branches.append(owner)
        self.branch_index[owner] = i
        return i

    @property
    def size(self) -> int:
        return len(self.nodes) + len(self.branches)

    def describe(self, i: int) -> str:
        """A user-facing name of unknown `i`: `V(node)` or `I(element)`."""
        if i < len(self.nodes):
            return f"V({self.nodes[i]})"
        return f"I({self.branches[i - len(self.nodes)]})"


class _Group:
    """Registered (row, col) positions whose values arrive later, in slot order."""

    def __init__(self) -> None:
        self.rows: list[int] = []
        self.cols: list[int] = []

    def add(self, r: int, c: int) -> int:
        self.rows.append(r)
        self.cols.append(c)
        return len(self.rows) - 1

    def __len__(self) -> int:
        return len(self.rows)


class Stamps:
    """Compile-time registry of every device contribution (see the module docstring)."""

    def __init__(self, unknowns: Unknowns):
        self.u = unknowns
        n = unknowns.size
        self.n = n
        # constant
        self.g = _Group()
        self.g_vals: list[float] = []
        self.b = np.zeros(n)
        # states: q_k = S[k,:]·x (+ tv and nl parts); rows: R[r] += sign·dq_k/dt
        self.n_states = 0
        self.state_owner: list[str] = []
        self.p_rows: list[int] = []
        self.p_states: list[int] = []
        self.p_signs: list[float] = []
        self.s = _Group()  # (state, col)
        self.s_vals: list[float] = []
        # time-varying (values written per step into slots)
        self.tv_g = _Group()
        self.tv_b_rows: list[int] = []
        self.tv_s = _Group()
        # nonlinear (values written per Newton iteration)
        self.nl_g = _Group()
        self.nl_rhs_rows: list[int] = []
        self.nl_q_states: list[int] = []
        self.nl_s = _Group()

    # ---- constant ------------------------------------------------------------------
    def add_g(self, r: int, c: int, v: float) -> None:
        self.g.add(r, c)
        self.g_vals.append(v)

    def add_conductance(self, a: int, b: int, g: float) -> None:
        self.add_g(a, a, g)
        self.add_g(b, b, g)
        self.add_g(a, b, -g)
        self.add_g(b, a, -g)

    def add_b(self, r: int, v: float) -> None:
        if r != GROUND_INDEX:
            self.b[r] += v

    def add_branch_kcl(self, p: int, n: int, br: int) -> None:
        """Branch current `br` leaves node p and enters node n (flows p → n inside)."""
        self.add_g(p, br, 1.0)
        self.add_g(n, br, -1.0)

    def add_voltage_branch(self, p: int, n: int, br: int) -> None:
        """A branch current `br` from p to n whose row starts `v(p) − v(n) …` (V, L, E, H,
        B-V sources); the device adds the rest of the row."""
        self.add_branch_kcl(p, n, br)
        self.add_g(br, p, 1.0)
        self.add_g(br, n, -1.0)

    def add_state(self, owner: str, rows: list[tuple[int, float]]) -> int:
        """A new charge/flux state whose current enters `rows` with the given signs."""
        k = self.n_states
        self.n_states += 1
        self.state_owner.append(owner)
        for r, sign in rows:
            self.p_rows.append(r)
            self.p_states.append(k)
            self.p_signs.append(sign)
        return k

    def add_s(self, k: int, col: int, v: float) -> None:
        self.s.add(k, col)
        self.s_vals.append(v)

    # ---- per step ------------------------------------------------------------------
    def tv_g_slot(self, r: int, c: int) -> int:
        return self.tv_g.add(r, c)

    def tv_b_slot(self, r: int) -> int:
        self.tv_b_rows.append(r)
        return len(self.tv_b_rows) - 1

    def tv_s_slot(self, k: int, col: int) -> int:
        return self.tv_s.add(k, col)

    # ---- per Newton iteration ----------------------------------------------------------
    def nl_g_slot(self, r: int, c: int) -> int:
        return self.nl_g.add(r, c)

    def nl_rhs_slot(self, r: int) -> int:
        self.nl_rhs_rows.append(r)
        return len(self.nl_rhs_rows) - 1

    def nl_q_slot(self, k: int) -> int:
        self.nl_q_states.append(k)
        return len(self.nl_q_states) - 1

    def nl_s_slot(self, k: int, col: int) -> int:
        return self.nl_s.add(k, col)


class Scatter:
    """Adds a group's slot values into a fixed set of positions of a flat array. Ground
    slots (position −1) are dropped; unique positions use one fancy-index add, repeated
    ones a bincount."""

    def __init__(self, pos: np.ndarray, size: int):
        pos = np.asarray(pos, dtype=np.int64)
        keep = pos >= 0
        self.mask = None if keep.all() else keep
        self.pos = pos[keep]
        self.size = size
        self.empty = len(self.pos) == 0
        srt = np.sort(self.pos)  # np.unique would import numpy's masked arrays (start-up)
        self.unique = not bool((srt[1:] == srt[:-1]).any())

    def add(self, target: np.ndarray, vals: np.ndarray) -> None:
        if self.empty:
            return
        v = vals if self.mask is None else vals[self.mask]
        if self.unique:
            target[self.pos] += v
        else:
            target += np.bincount(self.pos, weights=v, minlength=self.size)


class Layout:
    """Index arrays built from `Stamps`: where each slot's value lands in the Jacobian.

    Jacobian positions are numbered in one "pattern": for dense matrices position r·n + c;
    for sparse ones the index into the CSC data array. Every group keeps `pos` (pattern
    position per slot, or −1 for ground) and is summed with `np.bincount`.
    """

    def __init__(self, st: Stamps, sparse: bool):
        self.n = n = st.n
        self.n_states = st.n_states
        self.sparse = sparse
        p_rows = np.asarray(st.p_rows, dtype=np.int64)
        p_states = np.asarray(st.p_states, dtype=np.int64)
        p_signs = np.asarray(st.p_signs, dtype=float)
        keep = p_rows >= 0
        self.p_rows, self.p_states, self.p_signs = p_rows[keep], p_states[keep], p_signs[keep]

        def expand_states(group: _Group):
            """(state, col) entries → (row, col) Jacobian entries via P, with the source slot
            and sign of each expanded entry."""
            ks = np.asarray(group.rows, dtype=np.int64)
            cs = np.asarray(group.cols, dtype=np.int64)
            rows, cols, slots, signs = [], [], [], []
            by_state: dict[int, list[int]] = {}
            for j, k in enumerate(self.p_states):
                by_state.setdefault(int(k), []).append(j)
            for slot, (k, c) in enumerate(zip(ks, cs, strict=True)):
                for j in by_state.get(int(k), ()):
                    rows.append(int(self.p_rows[j]))
                    cols.append(int(c))
                    slots.append(slot)
                    signs.append(float(self.p_signs[j]))
            return (
                np.asarray(rows, dtype=np.int64),
                np.asarray(cols, dtype=np.int64),
                np.asarray(slots, dtype=np.int64),
                np.asarray(signs, dtype=float),
            )

        g_r, g_c = np.asarray(st.g.rows, np.int64), np.asarray(st.g.cols, np.int64)
        s_r, s_c, s_slot, s_sign = expand_states(st.s)
        tvg_r, tvg_c = np.asarray(st.tv_g.rows, np.int64), np.asarray(st.tv_g.cols, np.int64)
        tvs_r, tvs_c, self.tvs_slot, self.tvs_sign = expand_states(st.tv_s)
        nlg_r, nlg_c = np.asarray(st.nl_g.rows, np.int64), np.asarray(st.nl_g.cols, np.int64)
        nls_r, nls_c, self.nls_slot, self.nls_sign = expand_states(st.nl_s)

        all_r = np.concatenate([g_r, s_r, tvg_r, tvs_r, nlg_r, nls_r])
        all_c = np.concatenate([g_c, s_c, tvg_c, tvs_c, nlg_c, nls_c])
        valid = (all_r >= 0) & (all_c >= 0)
        if sparse:
            keys = np.sort(all_r[valid] * n + all_c[valid])
            # the distinct keys: np.unique would import numpy's masked arrays (~12 ms)
            keys = keys[np.concatenate(([True], keys[1:] != keys[:-1]))]
            # CSC order: sort by column, then row
            kr, kc = keys // n, keys % n
            order = np.lexsort((kr, kc))
            keys = keys[order]
            self.csc_rows = (keys // n).astype(np.int32)
            cols_sorted = keys % n
            self.csc_indptr = np.searchsorted(cols_sorted, np.arange(n + 1)).astype(np.int32)
            self.size = len(keys)
            lookup = {int(k): i for i, k in enumerate(keys)}

            def pos_of(r, c):
                out = np.full(len(r), -1, dtype=np.int64)
                for i, (ri, ci) in enumerate(zip(r, c, strict=True)):
                    if ri >= 0 and ci >= 0:
                        out[i] = lookup[int(ri) * n + int(ci)]
                return out
        else:
            self.size = n * n

            def pos_of(r, c):
                return np.where((r >= 0) & (c >= 0), r * n + c, -1)

        def masked(pos, vals=None):
            keep = pos >= 0
            return pos[keep], keep

        self.g_pos, g_keep = masked(pos_of(g_r, g_c))
        self.g_vals = np.asarray(st.g_vals, dtype=float)[g_keep]
        s_pos = pos_of(s_r, s_c)
        s_vals = np.asarray(st.s_vals, dtype=float)[s_slot] * s_sign if len(s_slot) else np.zeros(0)
        self.s_pos, s_keep = masked(s_pos)
        self.s_exp_vals = s_vals[s_keep]
        self.tvg_pos = pos_of(tvg_r, tvg_c)
        self.tvs_pos = pos_of(tvs_r, tvs_c)
        self.nlg_pos = pos_of(nlg_r, nlg_c)
        self.nls_pos = pos_of(nls_r, nls_c)
        self.tvg = Scatter(self.tvg_pos, self.size)
        self.tvs = Scatter(self.tvs_pos, self.size)
        self.nlg = Scatter(self.nlg_pos, self.size)
        self.nls = Scatter(self.nls_pos, self.size)

        # constant parts of the Jacobian: J = JG + alpha·JS
        self.JG = bincount(self.g_pos, self.g_vals, self.size)
        self.JS = bincount(self.s_pos, self.s_exp_vals, self.size)
        # q = S·x (constant part) and P·v, as index arrays (no scipy at start-up)
        sk = np.asarray(st.s.rows, np.int64)
        sc = np.asarray(st.s.cols, np.int64)
        sv = np.asarray(st.s_vals, float)
        ok = sc >= 0
        self.s_k, self.s_c, self.s_v = sk[ok], sc[ok], sv[ok]
        self.tvs_k = np.asarray(st.tv_s.rows, np.int64)
        self.tvs_c = np.asarray(st.tv_s.cols, np.int64)
        self.tvs_ok = self.tvs_c >= 0
        self.nls_k = np.asarray(st.nl_s.rows, np.int64)
        self.nls_c = np.asarray(st.nl_s.cols, np.int64)
        self.nls_ok = self.nls_c >= 0
        slot_of_state = {int(k): i for i, k in enumerate(st.nl_q_states)}
        # for each nl_s entry (state k, col): the nl_q slot holding state k
        self.nls_qslot = np.asarray([slot_of_state[int(k)] for k in self.nls_k], dtype=np.int64)
        self.b_const = st.b.copy()
        self.tv_b = Scatter(st.tv_b_rows, n)
        self.nl_rhs = Scatter(st.nl_rhs_rows, n)
        self.nl_q_states = np.asarray(st.nl_q_states, np.int64)
        self.n_tv_g = len(st.tv_g)
        self.n_tv_b = len(st.tv_b_rows)
        self.n_tv_s = len(st.tv_s)
        self.n_nl_g = len(st.nl_g)
        self.n_nl_rhs = len(st.nl_rhs_rows)
        self.n_nl_q = len(st.nl_q_states)
        self.n_nl_s = len(st.nl_s)

    # ---- assembly helpers ------------------------------------------------------------
    def states_of(self, x: np.ndarray, tv_s: np.ndarray) -> np.ndarray:
        """Linear part of the states, q = S·x + S_tv(t)·x."""
        q = bincount(self.s_k, self.s_v * x[self.s_c], self.n_states)
        if len(self.tvs_k):
            ok = self.tvs_ok
            q += bincount(self.tvs_k[ok], tv_s[ok] * x[self.tvs_c[ok]], self.n_states)
        return q

    def rows_of_states(self, v: np.ndarray) -> np.ndarray:
        """P·v: each state's value added to the rows its current enters."""
        return bincount(self.p_rows, self.p_signs * v[self.p_states], self.n)

    def position(self, r: int, c: int) -> int:
        """Pattern position of entry (r, c), or −1 when it is not in the pattern."""
        if r < 0 or c < 0:
            return -1
        if not self.sparse:
            return r * self.n + c
        lo, hi = self.csc_indptr[c], self.csc_indptr[c + 1]
        hit = np.where(self.csc_rows[lo:hi] == r)[0]
        return int(lo + hit[0]) if len(hit) else -1

    def diagonal_positions(self) -> np.ndarray:
        """Where each diagonal entry (i, i) lives in the data (-1 where the pattern has
        none): the bias point's shunts and gmin steps go there."""
        n = self.n
        if not self.sparse:
            return np.arange(n) * n + np.arange(n)
        pos = np.full(n, -1, dtype=np.int64)
        indptr = np.asarray(self.csc_indptr, dtype=np.int64)
        cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
        hit = np.flatnonzero(np.asarray(self.csc_rows, dtype=np.int64) == cols)
        pos[cols[hit]] = hit  # (a pattern holds each entry once)
        return pos

    def to_matrix(self, data: np.ndarray):
        """The Jacobian pattern's values as a dense (n, n) array or a CSC matrix."""
        if self.sparse:
            import scipy.sparse as sp

            return sp.csc_matrix((data, self.csc_rows, self.csc_indptr), shape=(self.n, self.n))
        return data.reshape(self.n, self.n)
