"""The plan of the compiled kernel's sparse LU (circsim/fast/sparse.c): orderings and fill.

Between `Layout` (the Jacobian's fixed CSC pattern) and the C kernel: `make_plan` runs once
per run (and again whenever `sp_factor` refuses a pivot), picks the row and column orders
with SuperLU on row-equilibrated sample values (minimum degree or COLAMD columns, the
natural order or a two-stage one, nodes before the sources' currents, where both leave
U's rows growing; threshold row pivoting),
computes the fill pattern of L and U for exactly that order by a symbolic elimination on the
pattern (not from SuperLU's factors, which may leave out entries that happen to be zero for
these values), renumbers the steps level by level so that the C loops find independent work
next to each other, and flattens everything the C code needs into one int64 array whose
layout is documented at the top of sparse.c. It must not factor numerically for the kernel
or know about circuits; the kernel owns the numbers, this module only the structure.
"""

from __future__ import annotations

import numpy as np

MAGIC = 0x53504C5502  # "SPLU", version 2; must match SP_MAGIC in sparse.c
HEADER = 16
# row pivoting threshold for the ordering run: 0.1 prefers the diagonal (less fill) while
# keeping growth bounded; the kernel replans when its own pivot test fails
PIVOT_THRESHOLD = 0.1
# column orderings tried (minimum degree on A+Aᵀ suits MNA's nearly symmetric pattern,
# COLAMD the rest); the cheapest wins: factor entries plus LEVEL_COST per level of the
# dependency chain, as measured on the ladders (a level costs the latency of a few entries)
ORDERINGS = ("MMD_AT_PLUS_A", "COLAMD")
LEVEL_COST = 3
# U's row growth, max |U[k, m] / U[k, k]| (the amplification of rounding in the back
# substitution; sparse.c's SP_ROW_GROWTH): orders within ROW_GROWTH_OK, or within
# ROW_GROWTH_SPREAD times the best order's, compete on cost; when neither fill-reducing
# order is within ROW_GROWTH_OK the natural order (the dense LU's, which eliminates the
# nodes before the branch currents) joins them, with the two-stage order of
# `_diagonal_first` where that cuts the natural order's growth ROW_GROWTH_SPREAD-fold.
# The plan accepts ROW_GROWTH_SPREAD times its sample's growth (at least ROW_GROWTH_OK)
# before it refuses.
ROW_GROWTH_OK = 1e3
ROW_GROWTH_SPREAD = 10.0
FALLBACK_ORDERING = "NATURAL"


class SingularSample(RuntimeError):
    """The sample values are singular: no pivot order can be chosen from them."""


def make_plan(
    n: int, csc_rows: np.ndarray, csc_indptr: np.ndarray, data: np.ndarray
) -> tuple[np.ndarray, int]:
    """(plan, length of the lu array) for the n×n CSC pattern, ordered on the values `data`.

    Raises SingularSample when SuperLU cannot factor `data` (the caller reports a singular
    matrix, naming its unknowns: System.singular_error)."""
    import scipy.sparse as sp

    rows = np.asarray(csc_rows, dtype=np.int64)
    indptr = np.asarray(csc_indptr, dtype=np.int64)
    data = np.asarray(data, dtype=float)
    if len(indptr) != n + 1 or len(rows) != indptr[-1] or len(data) != len(rows):
        raise ValueError("make_plan: pattern and data sizes do not agree")
    # ordered on row-equilibrated values: rows of very different scales (C/h beside a
    # source's ±1) must not decide the pivots by their units (sparse.c's refusal tests
    # scale the same way)
    scale = np.zeros(n)
    np.maximum.at(scale, rows, np.abs(data))
    scale[scale == 0] = 1.0
    matrix = sp.csc_matrix((data / scale[rows], rows, indptr), shape=(n, n))
    factors = []
    for spec in ORDERINGS:
        factors.append(_order(matrix, spec))
    if min(f[0] for f in factors) > ROW_GROWTH_OK:
        factors.append(_order(matrix, FALLBACK_ORDERING))
        # the two-stage order (less fill) only where it also cuts the natural order's
        # growth ROW_GROWTH_SPREAD-fold: at equal growth its different pivots were less
        # accurate on random ill-scaled MNA (tests/fast/test_sparse_lu.py, 2x SuperLU's
        # residual), while on lvad_hm3 the natural order's growth reaches 2e6 and its own
        # stays below 1e2
        staged = _order(matrix, FALLBACK_ORDERING, _diagonal_first(matrix))
        if staged[0] * ROW_GROWTH_SPREAD <= factors[-1][0]:
            factors.append(staged)
    least = min(f[0] for f in factors)
    best = None
    for growth, pr, pc in factors:
        if growth > max(ROW_GROWTH_OK, ROW_GROWTH_SPREAD * least):
            continue
        columns = _symbolic(n, pr[rows], indptr, _inverse(pc))
        level = _levels(columns)
        entries = sum(len(u) + 1 + len(low) for u, low in columns)
        cost = entries + LEVEL_COST * (max(level) + 1)
        if best is None or cost < best[0]:
            best = (cost, pr, pc, columns, level, growth)
    _, pr, pc, columns, level, growth = best
    # the same eliminations renumbered level by level: the same factor, but consecutive
    # columns (and unknowns of the triangular solves) no longer wait for each other
    new = _inverse(np.lexsort((np.arange(n), np.asarray(level, dtype=np.int64))))
    pr, pc = new[pr], new[pc]
    acol = _inverse(pc)
    arow = pr[rows]
    columns = _renumber(columns, new)
    counts = np.fromiter((len(u) + 1 + len(low) for u, low in columns), np.int64, n)
    cp = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=cp[1:])
    dp = cp[:-1] + np.fromiter((len(u) for u, _ in columns), np.int64, n)
    ri = np.fromiter(
        (i for j, (u, low) in enumerate(columns) for i in (*u, j, *low)), np.int64, int(cp[-1])
    )
    nnz_lu = int(cp[-1])
    sections = [cp, dp, ri, acol, indptr, arow, pr, pc]
    offsets = np.cumsum([HEADER] + [len(s) for s in sections[:-1]])
    header = np.zeros(HEADER, dtype=np.int64)
    header[:5] = (MAGIC, n, len(rows), nnz_lu, nnz_lu + 2 * n)
    header[5 : 5 + len(sections)] = offsets
    header[13] = int(min(max(ROW_GROWTH_OK, ROW_GROWTH_SPREAD * growth), 2.0**62))
    plan = np.concatenate([header, *sections]).astype(np.int64)
    return plan, nnz_lu + 2 * n


def _order(
    matrix, spec: str, first: np.ndarray | None = None
) -> tuple[float, np.ndarray, np.ndarray]:
    """(U's row growth, perm_r, perm_c) of SuperLU's factor of `matrix` in ordering `spec`;
    with `first`, of matrix[first][:, first] (a symmetric permutation, so that SuperLU's
    preferred "diagonal" stays the true one), mapped back to `matrix`."""
    from scipy.sparse.linalg import splu

    m = matrix if first is None else matrix[first][:, first].tocsc()
    try:
        lu = splu(m, permc_spec=spec, diag_pivot_thresh=PIVOT_THRESHOLD)
    except RuntimeError as exc:
        raise SingularSample(str(exc)) from None
    u = abs(lu.U.tocsr())
    diag = u.diagonal()
    growth = float(np.max(u.max(axis=1).toarray().ravel() / diag))
    # SuperLU: Pr·A·Pc = L·U, row r of A at position perm_r[r], column c at perm_c[c]
    pr, pc = np.asarray(lu.perm_r, dtype=np.int64), np.asarray(lu.perm_c, dtype=np.int64)
    if first is not None:
        pr[first], pc[first] = pr.copy(), pc.copy()
    return growth, pr, pc


def _diagonal_first(matrix) -> np.ndarray:
    """A two-stage column order: the unknowns with a nonzero diagonal (the nodes, valve
    branches) first, then those without one (voltage sources' currents), each stage in
    minimum degree order on the whole A+Aᵀ graph (a constrained minimum degree: the
    currents count as neighbours while the first stage runs, so nodes next to a current
    go late and the current's row and column fill less). It eliminates as the natural
    order does (no current pivoted on a node's row first, whose C/h then stays in U: the
    natural order's point) with a fraction of its fill. Plain Python on the elimination
    graph: a plan is made a few times a run, on circuits of tens to hundreds of unknowns."""
    n = matrix.shape[0]
    d = np.abs(matrix.diagonal())
    sym = (abs(matrix) + abs(matrix.T)).tocsr()
    adj = [set(sym.indices[sym.indptr[i] : sym.indptr[i + 1]].tolist()) - {i} for i in range(n)]
    order: list[int] = []
    for stage in (np.flatnonzero(d > 0), np.flatnonzero(d == 0)):
        left = set(stage.tolist())
        while left:
            v = min(left, key=lambda i: (len(adj[i]), i))
            left.discard(v)
            order.append(v)
            near = adj[v]
            for u in near:
                adj[u] |= near
                adj[u].discard(u)
                adj[u].discard(v)
            adj[v] = set()
    return np.asarray(order, dtype=np.int64)


def _symbolic(
    n: int, arow: np.ndarray, indptr: np.ndarray, acol: np.ndarray
) -> list[tuple[list[int], list[int]]]:
    """For each column j of B = Pr·A·Pc: (rows of U above the diagonal, rows of L below),
    ascending. Column j's pattern is the set reachable from B[:, j]'s rows through the
    columns of L already known (Gilbert-Peierls); the diagonal is always kept so that a
    structurally missing pivot becomes a zero pivot in C, not a bad index."""
    rows_of = [arow[indptr[c] : indptr[c + 1]].tolist() for c in acol.tolist()]
    lower: list[list[int]] = []
    out: list[tuple[list[int], list[int]]] = []
    for j in range(n):
        seen: set[int] = set()
        stack = rows_of[j]
        while stack:
            i = stack.pop()
            if i in seen:
                continue
            seen.add(i)
            if i < j:
                stack.extend(k for k in lower[i] if k not in seen)
        seen.discard(j)
        upper = sorted(i for i in seen if i < j)
        below = sorted(i for i in seen if i > j)
        lower.append(below)
        out.append((upper, below))
    return out


def _levels(columns: list[tuple[list[int], list[int]]]) -> list[int]:
    """Each elimination step's depth in the dependency graph (k before j when U[k, j] or
    L[j, k] is an entry). Any order that respects those dependencies gives the same L and U,
    renumbered; the deepest level is the length of the chain that no CPU can overlap."""
    level = [0] * len(columns)
    for j, (upper, below) in enumerate(columns):
        lj = level[j]
        for k in upper:
            if level[k] >= lj:
                lj = level[k] + 1
        level[j] = lj
        for i in below:
            if level[i] <= lj:
                level[i] = lj + 1
    return level


def _inverse(perm: np.ndarray) -> np.ndarray:
    out = np.empty(len(perm), dtype=np.int64)
    out[perm] = np.arange(len(perm), dtype=np.int64)
    return out


def _renumber(
    columns: list[tuple[list[int], list[int]]], new: np.ndarray
) -> list[tuple[list[int], list[int]]]:
    """The columns' patterns under the numbering `new` (upper parts stay above the
    diagonal, lower below: `new` respects every dependency)."""
    m = new.tolist()
    out: list[tuple[list[int], list[int]] | None] = [None] * len(columns)
    for j, (upper, below) in enumerate(columns):
        out[m[j]] = (sorted(m[k] for k in upper), sorted(m[i] for i in below))
    return out  # type: ignore[return-value]
