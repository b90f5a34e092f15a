"""The plan of the compiled kernel's sparse LU (circsim/fast/sparse.c): orderings and fill.

Between `Layout` (the Jacobian's fixed CSC pattern) and the C kernel: `make_plan` runs once
per run (and again whenever `sp_factor` refuses a pivot), picks the row and column orders
with SuperLU on sample values (COLAMD columns, threshold row pivoting), computes the fill
pattern of L and U for exactly that order by a symbolic elimination on the pattern (not from
SuperLU's factors, which may leave out entries that happen to be zero for these values), and
flattens everything the C code needs into one int64 array whose layout is documented at the
top of sparse.c. It must not factor numerically for the kernel or know about circuits; the
kernel owns the numbers, this module only the structure.
"""

from __future__ import annotations

import numpy as np

MAGIC = 0x53504C5501  # "SPLU", version 1; must match SP_MAGIC in sparse.c
HEADER = 16
# row pivoting threshold for the ordering run: 0.1 prefers the diagonal (less fill) while
# keeping growth bounded; the kernel replans when its own pivot test fails
PIVOT_THRESHOLD = 0.1


class SingularSample(RuntimeError):
    """The sample values are singular: no pivot order can be chosen from them."""


def make_plan(
    n: int, csc_rows: np.ndarray, csc_indptr: np.ndarray, data: np.ndarray
) -> tuple[np.ndarray, int]:
    """(plan, length of the lu array) for the n×n CSC pattern, ordered on the values `data`.

    Raises SingularSample when SuperLU cannot factor `data` (the caller reports a singular
    matrix, as the Python engine does)."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    rows = np.asarray(csc_rows, dtype=np.int64)
    indptr = np.asarray(csc_indptr, dtype=np.int64)
    data = np.asarray(data, dtype=float)
    if len(indptr) != n + 1 or len(rows) != indptr[-1] or len(data) != len(rows):
        raise ValueError("make_plan: pattern and data sizes do not agree")
    matrix = sp.csc_matrix((data, rows, indptr), shape=(n, n))
    try:
        lu = splu(matrix, permc_spec="COLAMD", diag_pivot_thresh=PIVOT_THRESHOLD)
    except RuntimeError as exc:
        raise SingularSample(str(exc)) from None
    # SuperLU: Pr·A·Pc = L·U with row r of A at position perm_r[r], column c at perm_c[c]
    pr = np.asarray(lu.perm_r, dtype=np.int64)
    pc = np.asarray(lu.perm_c, dtype=np.int64)
    acol = np.empty(n, dtype=np.int64)
    acol[pc] = np.arange(n, dtype=np.int64)
    arow = pr[rows]

    columns = _symbolic(n, arow, indptr, acol)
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
    plan = np.concatenate([header, *sections]).astype(np.int64)
    return plan, nnz_lu + 2 * n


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
