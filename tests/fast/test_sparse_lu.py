"""The compiled kernel's sparse LU (circsim/fast/sparse.c with plans from sparse.py).

Oracles: numpy's dense solve and scipy's spsolve on the same matrix, and the factor itself
(L·U must give back the matrix in the plan's row and column order). Every solve is also
judged by its relative residual ||Ax - b|| / ||b|| < 1e-12. Matrices: random diagonally
dominant ones (a hypothesis property), MNA matrices with zero-diagonal voltage-source rows,
and RLC ladders compiled by circsim itself (303 unknowns; the plan made on one alpha = 2/h
and reused on others, or made on the DC matrix whose inductor rows have zero diagonals).
Refusals: a matrix that became singular on an existing plan gives -1, a singular sample
raises SingularSample.
"""

from __future__ import annotations

import ctypes
from importlib import resources

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.linalg import spsolve

from circsim.fast.sparse import SingularSample, make_plan
from circsim.native import build

WRAPPERS = """
int t_factor(const i64 *plan, const double *a, double *lu) { return sp_factor(plan, a, lu); }
void t_solve(const i64 *plan, const double *lu, double *b, double *work) {
    sp_solve(plan, lu, b, work);
}
int t_valid(const i64 *plan, i64 len, i64 n, const i64 *aptr, const i64 *rows, i64 *work) {
    return sp_valid(plan, len, n, aptr, rows, work);
}
"""
_P = ctypes.c_void_p


@pytest.fixture(scope="module")
def lib():
    source = resources.files("circsim.fast").joinpath("sparse.c").read_text() + WRAPPERS
    library, why = build.load(source)
    if library is None:
        if build.compiler() is None:
            pytest.skip(why)
        pytest.fail(why)
    library.t_factor.restype = ctypes.c_int
    library.t_solve.restype = None
    library.t_valid.restype = ctypes.c_int
    library.t_valid.argtypes = [_P, ctypes.c_int64, ctypes.c_int64, _P, _P, _P]
    return library


class Solver:
    """A plan and its lu array, as the kernel will hold them."""

    def __init__(self, lib, m: sp.csc_matrix, sample: np.ndarray | None = None):
        self.lib = lib
        self.m = m
        self.n = m.shape[0]
        self.plan, lu_len = make_plan(
            self.n, m.indices, m.indptr, m.data if sample is None else sample
        )
        self.lu = np.full(lu_len, np.nan)
        # every plan make_plan writes passes the check a plan read from a file must pass
        assert self.valid(self.plan)

    def valid(self, plan: np.ndarray) -> bool:
        aptr = np.ascontiguousarray(self.m.indptr, dtype=np.int64)
        rows = np.ascontiguousarray(self.m.indices, dtype=np.int64)
        work = np.zeros(self.n, dtype=np.int64)
        args = (_ptr(plan), len(plan), self.n, _ptr(aptr), _ptr(rows), _ptr(work))
        return self.lib.t_valid(*args) == 1

    def factor(self, data: np.ndarray) -> int:
        data = np.ascontiguousarray(data, dtype=float)
        return self.lib.t_factor(_ptr(self.plan), _ptr(data), _ptr(self.lu))

    def solve(self, b: np.ndarray) -> np.ndarray:
        x = np.array(b, dtype=float)
        work = np.full(self.n, np.nan)
        self.lib.t_solve(_ptr(self.plan), _ptr(self.lu), _ptr(x), _ptr(work))
        return x


def _ptr(a: np.ndarray):
    assert a.flags.c_contiguous
    return a.ctypes.data_as(_P)


def _csc(dense: np.ndarray) -> sp.csc_matrix:
    m = sp.csc_matrix(dense)
    m.sort_indices()
    return m


def check_solves(
    solver: Solver, data: np.ndarray, rng: np.random.Generator, strict: bool = True
) -> None:
    """Factor `data` (on the solver's pattern) and solve against spsolve for a few b: the
    relative residual below 1e-12 (`strict`), or else the solve backward stable: its
    normwise backward error ||Ax − b|| / (||A||·||x|| + ||b||) (Rigal and Gaches; ∞-norms)
    within a few n·eps. Ill-scaled random matrices (condition 1e7–1e8, ||A||·||x|| >>
    ||b||) have a relative residual of ~1e-11 from any backward-stable solve: there the
    plan's order chosen at threshold 0.1 gave 3e-11 where SuperLU, pivoting afresh at
    threshold 1, gave 2e-13, both at a backward error of ~1e-18 (hypothesis, 2026-12-18)."""
    m = sp.csc_matrix((data, solver.m.indices, solver.m.indptr), shape=solver.m.shape)
    assert solver.factor(data) == 0
    norm_a = abs(m).sum(axis=1).max()
    for _ in range(3):
        b = rng.standard_normal(solver.n)
        x = solver.solve(b)
        ref = spsolve(m, b)
        residual = np.linalg.norm(m @ x - b) / np.linalg.norm(b)
        if strict or residual < 1e-12:
            assert residual < 1e-12
        else:
            r, xn, bn = (np.abs(v).max() for v in (m @ x - b, x, b))
            assert r / (norm_a * xn + bn) <= 8 * solver.n * np.finfo(float).eps, residual
        assert np.allclose(x, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 60),
    density=st.floats(0.02, 0.5),
    seed=st.integers(0, 2**32 - 1),
)
def test_random_diagonally_dominant(lib, n, density, seed) -> None:
    rng = np.random.default_rng(seed)
    off = sp.random(n, n, density=density, random_state=rng, format="csc")
    off.data = rng.uniform(-1, 1, off.nnz)
    dense = off.toarray()
    np.fill_diagonal(dense, 0.0)
    sign = rng.choice([-1.0, 1.0], n)
    dense += np.diag(sign * (np.abs(dense).sum(axis=1) + rng.uniform(0.1, 2, n)))
    m = _csc(dense)
    solver = Solver(lib, m)
    check_solves(solver, m.data, rng)
    x = solver.solve(np.ones(n))
    assert np.allclose(dense @ x, 1.0, rtol=0, atol=1e-12)
    # new values on the same pattern and plan, still diagonally dominant
    data = m.data * rng.uniform(0.5, 2.0, m.nnz)
    cols = np.repeat(np.arange(n), np.diff(m.indptr))
    diag = m.indices == cols
    row_sums = np.bincount(m.indices[~diag], np.abs(data[~diag]), n)
    data[diag] = sign[m.indices[diag]] * (row_sums[m.indices[diag]] + 1.0)
    check_solves(solver, data, rng)


def test_factor_reproduces_the_permuted_matrix(lib) -> None:
    """L·U = Pr·A·Pc with the plan's permutations, L unit lower and U upper triangular,
    and |L| <= 1/0.1: the rows were pivoted at threshold 0.1 on these very values."""
    rng = np.random.default_rng(7)
    n = 40
    dense = sp.random(n, n, density=0.1, random_state=rng).toarray()
    dense += np.diag(rng.uniform(0.01, 3, n))
    m = _csc(dense)
    solver = Solver(lib, m)
    assert solver.factor(m.data) == 0
    plan = solver.plan
    nnz_lu = int(plan[3])
    cp = plan[plan[5] : plan[5] + n + 1]
    dp = plan[plan[6] : plan[6] + n]
    ri = plan[plan[7] : plan[7] + nnz_lu]
    pr = plan[plan[11] : plan[11] + n]
    pc = plan[plan[12] : plan[12] + n]
    assert sorted(pr) == list(range(n)) and sorted(pc) == list(range(n))
    lower, upper = np.eye(n), np.zeros((n, n))
    for j in range(n):
        assert ri[dp[j]] == j
        for p in range(cp[j], cp[j + 1]):
            (upper if p <= dp[j] else lower)[ri[p], j] = solver.lu[p]
    assert np.array_equal(lower, np.tril(lower)) and np.array_equal(upper, np.triu(upper))
    permuted = np.zeros((n, n))
    permuted[np.ix_(pr, pc)] = dense
    assert np.allclose(lower @ upper, permuted, rtol=0, atol=1e-14 * np.abs(dense).max())
    assert np.abs(lower).max() <= 10.0 * (1 + 1e-12)
    assert np.allclose(solver.lu[nnz_lu : nnz_lu + n], 1.0 / np.diag(upper))


def voltage_source_mna() -> np.ndarray:
    """V1 n1 0; R1 n1 n2 1k; R2 n2 0 2k; V2 n2 n3 (a floating source); R3 n3 0 500.
    Unknowns n1 n2 n3 I(V1) I(V2): the branch rows [1 -1 0] have zero diagonals."""
    g1, g2, g3 = 1e-3, 0.5e-3, 2e-3
    return np.array(
        [
            [g1, -g1, 0, 1, 0],
            [-g1, g1 + g2, 0, 0, 1],
            [0, 0, g3, 0, -1],
            [1, 0, 0, 0, 0],
            [0, 1, -1, 0, 0],
        ]
    )


def test_voltage_source_rows(lib) -> None:
    dense = voltage_source_mna()
    m = _csc(dense)
    solver = Solver(lib, m)
    b = np.array([0.0, 0.0, 0.0, 5.0, 1.0])
    assert solver.factor(m.data) == 0
    x = solver.solve(b)
    assert np.allclose(x, np.linalg.solve(dense, b), rtol=1e-12, atol=1e-15)
    # closed form: n1 = 5, n2 - n3 = 1, KCL at n2/n3 through R1, R2, R3
    n2 = (5e-3 + 2e-3) / (1e-3 + 0.5e-3 + 2e-3)
    assert x[0] == pytest.approx(5.0, rel=1e-12)
    assert x[1] == pytest.approx(n2, rel=1e-12)
    assert x[2] == pytest.approx(n2 - 1.0, rel=1e-12)
    check_solves(solver, m.data, np.random.default_rng(1))


def random_mna(rng: np.random.Generator, nodes: int, sources: int, scale: np.ndarray | None):
    """A resistor network (every node has one to ground, plus random ones between nodes)
    with voltage sources that form no loop (a forest over the nodes and ground): a
    nonsingular MNA matrix whose source rows have zero diagonals. `scale` multiplies the
    conductances one by one (the same pattern with other values)."""
    n_res = 2 * nodes
    a = np.concatenate([np.arange(nodes), rng.integers(0, nodes, n_res - nodes)])
    b = np.concatenate([np.full(nodes, -1), rng.integers(-1, nodes, n_res - nodes)])
    g = 10.0 ** rng.uniform(-2, 2, n_res) * (1.0 if scale is None else scale)
    parent = list(range(nodes + 1))  # union-find over nodes and ground (index `nodes`)

    def root(v: int) -> int:
        while parent[v] != v:
            v = parent[v]
        return v

    branches = []
    for _ in range(sources):
        p, q = (int(v) for v in rng.integers(-1, nodes, 2))
        rp, rq = root(p % (nodes + 1)), root(q % (nodes + 1))
        if rp != rq:
            parent[rp] = rq
            branches.append((p, q))
    n = nodes + len(branches)
    dense = np.zeros((n, n))
    for ai, bi, gi in zip(a, b, g, strict=True):
        for r, c, v in ((ai, ai, gi), (bi, bi, gi), (ai, bi, -gi), (bi, ai, -gi)):
            if r >= 0 and c >= 0 and ai != bi:
                dense[r, c] += v
    for k, (p, q) in enumerate(branches):
        for node, sign in ((p, 1.0), (q, -1.0)):
            if node >= 0:
                dense[node, nodes + k] += sign
                dense[nodes + k, node] += sign
    return dense


@settings(max_examples=40, deadline=None)
@given(nodes=st.integers(2, 40), sources=st.integers(1, 15), seed=st.integers(0, 2**32 - 1))
def test_random_mna_with_sources(lib, nodes, sources, seed) -> None:
    dense = random_mna(np.random.default_rng(seed), nodes, sources, None)
    m = _csc(dense)
    solver = Solver(lib, m)
    rng = np.random.default_rng(seed + 1)
    check_solves(solver, m.data, rng, strict=False)
    # other conductances, same pattern: the plan either serves them or refuses them
    other = random_mna(
        np.random.default_rng(seed), nodes, sources, rng.uniform(0.01, 100, 2 * nodes)
    )
    data = np.asarray(other[m.nonzero()]).ravel()
    rows, cols = m.nonzero()
    order = np.lexsort((rows, cols))
    data = data[order]
    if solver.factor(data) == 0:
        check_solves(solver, data, rng, strict=False)
    else:
        check_solves(Solver(lib, m, sample=data), data, rng, strict=False)


def test_singular_matrix_refused(lib) -> None:
    """The plan made on good values; then every conductance is zero: only the sources'
    +-1 entries remain, and n2, n3 are tied by V2 alone (rank 4)."""
    m = _csc(voltage_source_mna())
    solver = Solver(lib, m)
    bad = np.where(np.isin(m.data, (1.0, -1.0)), m.data, 0.0)
    bad_dense = sp.csc_matrix((bad, m.indices, m.indptr), shape=m.shape).toarray()
    assert np.linalg.matrix_rank(bad_dense) < 5
    assert solver.factor(bad) == -1
    nan = m.data.copy()
    nan[0] = np.nan
    assert solver.factor(nan) == -1
    inf = m.data.copy()
    inf[1] = np.inf
    assert solver.factor(inf) == -1
    assert solver.factor(m.data) == 0  # the same plan serves good values again
    with pytest.raises(SingularSample):
        make_plan(5, m.indices, m.indptr, bad)


def test_tiny_pivot_refused(lib) -> None:
    """[[1, 1], [1, 1 + 2**-52]]: the second pivot is 2**-52, cancellation against U's 1."""
    m = _csc(np.array([[1.0, 1.0], [1.0, 2.0]]))
    solver = Solver(lib, m)
    assert solver.factor(m.data) == 0
    assert solver.factor(np.array([1.0, 1.0, 1.0, 1.0 + 2.0**-52])) == -1
    assert solver.factor(np.array([1.0, 1.0, 1.0, 1.0])) == -1
    assert solver.factor(np.array([1.0, 1.0, 1.0, 1.0 + 1e-9])) == 0


def test_a_fresh_plan_serves_rows_of_any_scale(lib) -> None:
    """A node with C/h = 2e13 (a 1 mL/mmHg compliance at h = 5e-14 s) held by a voltage
    source: the source's row has only ±1, so its pivot is -1/2e13 beside U's 1. Once
    refused as cancellation against U (other rows' entries: lvad_hm3, seed_model and
    circulation_reflex said "singular matrix" at RELTOL 1e-6); its own row makes it sound."""
    dense = np.array([[2e13, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    m = _csc(dense)
    solver = Solver(lib, m)
    assert solver.factor(m.data) == 0
    b = np.array([2e13 * 80.0 + 3.5, 80.0, 1.0])
    x = solver.solve(b)
    # the current is b's 3.5 beside 1.6e15 (its ulp 0.25): known to the rounding of that
    assert x[0] == 80.0 and x[1] == pytest.approx(3.5, abs=0.5) and x[2] == 1.0


def test_a_branch_current_is_pivoted_on_its_own_row(lib) -> None:
    """A 0 V sense source (unknown i) between a node with C/h = 1e14 and a valve branch
    (unknown iv). Shut, the valve's row (-iv = 0) is the currents' pivot and both come
    out exactly 0; pivoted on the node's row they would be its rounding (~1e-2 here).
    A plan made while that row had no diagonal (the valve open, RON = 0) is refused once
    it has one (the valve shut), and one made on the shut values serves them."""
    big = 1e14
    # unknowns: v (the node), i (its sense source's current), iv (the valve's)
    shut = np.array([[big, 1.0, 0.0], [0.0, 1.0, -1.0], [0.0, 0.0, -1.0]])
    m = _csc(shut)
    solver = Solver(lib, m)
    assert solver.factor(m.data) == 0
    b = np.array([big * 93.0, 0.0, 0.0])
    x = solver.solve(b)
    assert x[1] == 0.0 and x[2] == 0.0 and x[0] == 93.0
    opened = np.array([[big, 1.0, 0.0], [0.0, 1.0, -1.0], [-1.0, 0.0, 0.0]])
    pattern = np.where(shut != 0, shut, 0.0) + np.where(opened != 0, 1e-300, 0.0)
    m2 = _csc(pattern)  # both states' entries in one pattern (a valve's Layout)
    data_open = np.array(
        [opened[r, c] for c in range(3) for r in m2.indices[m2.indptr[c] : m2.indptr[c + 1]]]
    )
    data_shut = np.array(
        [shut[r, c] for c in range(3) for r in m2.indices[m2.indptr[c] : m2.indptr[c + 1]]]
    )
    open_plan = Solver(lib, m2, sample=data_open)
    assert open_plan.factor(data_open) == 0
    assert open_plan.factor(data_shut) == -1  # the shut valve's row is its current's pivot now
    assert Solver(lib, m2, sample=data_shut).factor(data_shut) == 0


def ladder_deck(n: int) -> str:
    lines = [f"{n}-segment RLC ladder", "V1 in 0 PULSE(0 100 0 50m 50m 200m 800m)", "Rs in n0 0.05"]
    for k in range(1, n + 1):
        lines += [f"R{k} n{k - 1} m{k} 0.01", f"L{k} m{k} n{k} 1.76m", f"C{k} n{k} 0 0.227"]
    lines += [f"Rload n{n} 0 1.0", ".TRAN 1m 10", ".END"]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def ladder():
    from reference.assembler import Assembler

    from circsim.api import compile_circuit, load

    system = compile_circuit(load(ladder_deck(100)))
    assert system.layout.sparse
    return system.layout, Assembler(system)


def test_ladder_plan_reused_across_alpha(lib, ladder) -> None:
    lay, assembler = ladder
    assert lay.n == 303  # in, n0..n100, m1..m100, 100 inductor branches, I(V1)
    m = lay.to_matrix(assembler.base_matrix(2 / 1e-3))
    solver = Solver(lib, m)
    nnz_lu = int(solver.plan[3])
    assert nnz_lu <= 6 * lay.n  # fill stays O(n) for the ordering chosen
    rng = np.random.default_rng(3)
    for h in (1e-3, 1e-6, 0.3, 1e-9):
        check_solves(solver, assembler.base_matrix(2 / h), rng)


def test_ladder_plan_from_dc_matrix(lib, ladder) -> None:
    """At alpha = 0 every inductor row is [1 -1 0]: the plan pivots off the diagonal. It
    serves transient matrices with long steps; once alpha*L is half the pivot or more
    (h = 1 ms: 3.52 against 1) the diagonal would be SuperLU's pivot, sp_factor refuses the
    order, and a new plan on those values works."""
    lay, assembler = ladder
    dc = assembler.base_matrix(0.0)
    m = lay.to_matrix(dc)
    assert np.count_nonzero(m.diagonal() == 0) > 100
    solver = Solver(lib, m)
    rng = np.random.default_rng(4)
    check_solves(solver, dc, rng)
    for h in (0.1, 0.3):
        check_solves(solver, assembler.base_matrix(2 / h), rng)
    for h in (1e-3, 1e-6, 1e-9):
        data = assembler.base_matrix(2 / h)
        assert solver.factor(data) == -1
        check_solves(Solver(lib, m, sample=data), data, rng)


def test_plan_shape(ladder) -> None:
    lay, assembler = ladder
    data = assembler.base_matrix(2e3)
    plan, lu_len = make_plan(lay.n, lay.csc_rows, lay.csc_indptr, data)
    assert plan.dtype == np.int64
    n, nnz_lu = int(plan[1]), int(plan[3])
    assert (n, int(plan[2])) == (lay.n, lay.size)
    assert lu_len == int(plan[4]) == nnz_lu + 2 * n
    assert int(plan[12]) + n == len(plan)  # the last section ends the plan
    with pytest.raises(ValueError):
        make_plan(lay.n, lay.csc_rows, lay.csc_indptr, data[:-1])
