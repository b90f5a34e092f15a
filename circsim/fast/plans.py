"""Sparse LU plans kept within a run and between runs, and the kernel's sparse LU for the
bias point.

Making a plan (circsim.fast.sparse.make_plan) needs SuperLU's orderings: ~1–2 ms, and
importing scipy.sparse costs a quarter of a second, more than the whole run of a
300-unknown circuit. A plan depends on the pattern and, through pivoting, on the values it
was made on: a circuit whose matrix changes character (a valve opening or closing) needs
two or three static pivot orders, and the kernel's LU refuses the one in use when it no
longer suits (sparse.c). So a `PlanSet` keeps every plan of a pattern and role (bias point
or transient) and, when a plan is refused, tries the others on the current values, most
recently successful first, before it asks SuperLU for a new one; the set is kept on disk
next to the compiled kernels (bounded, written atomically, checksummed, and every plan
checked against the pattern when loaded: a bad file is ignored and replaced). A kept plan
can only cost time, never accuracy. `NativeSparseSolver` is LinearSolver's interface on
that LU, for the Python bias point of a compiled run. No circuit knowledge; the only I/O is
the cache.
"""

from __future__ import annotations

import ctypes
import os

import numpy as np

from circsim.fast import build
from circsim.fast.sparse import HEADER, MAGIC

try:  # blake2 is built in; hashlib would load OpenSSL (start-up time)
    from _blake2 import blake2b
except ImportError:  # pragma: no cover
    from hashlib import blake2b

# plans kept per pattern and role: the shipped valve circuits need 2–3 (benchmarks/
# RESULTS.md), so 8 leaves room and bounds the tries of a refusal to 8 factorisations
MAX_PLANS = 8
FILE_MAGIC = 0x53504C5353  # "SPLSS": a set of plans, then a blake2b digest of the rest
FILE_VERSION = 1


def pattern_key(layout, role: str) -> str:
    h = blake2b(digest_size=16)
    h.update(f"{role}:{layout.n}:".encode())
    h.update(np.ascontiguousarray(layout.csc_rows, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(layout.csc_indptr, dtype=np.int64).tobytes())
    return h.hexdigest()


def _digest(words: np.ndarray) -> int:
    return int.from_bytes(blake2b(words.tobytes(), digest_size=8).digest(), "little", signed=True)


def _path(key: str):
    return build.cache_dir() / f"plans-{key}.npy"


def valid_plan(plan: np.ndarray, layout) -> bool:
    """Whether `plan` is one sparse.c can run on `layout`'s pattern without reading or
    writing out of bounds and without leaving out a fill entry (which would give a wrong
    factor, not an error): the header and sections as make_plan writes them, permutations,
    each column of L+U strictly ascending around its diagonal, and the pattern closed under
    the elimination (A's entries, and every L column its U entries use)."""
    n, rows, indptr = layout.n, layout.csc_rows, layout.csc_indptr
    nnz_a = len(rows)
    if plan.dtype != np.int64 or plan.ndim != 1 or len(plan) < HEADER:
        return False
    nnz_lu = int(plan[3])
    if plan[0] != MAGIC or plan[1] != n or plan[2] != nnz_a or not n <= nnz_lu <= n * n:
        return False
    if plan[4] != nnz_lu + 2 * n:
        return False
    sizes = [n + 1, n, nnz_lu, n, n + 1, nnz_a, n, n]
    offsets = np.cumsum([HEADER, *sizes])
    if not np.array_equal(plan[5:13], offsets[:-1]) or len(plan) != offsets[-1]:
        return False
    cp, dp, ri, acol, aptr, arow, pr, pc = (
        plan[a:b] for a, b in zip(offsets[:-1], offsets[1:], strict=True)
    )
    every = np.arange(n)
    if not (
        np.array_equal(aptr, indptr)
        and np.array_equal(np.sort(pr), every)
        and np.array_equal(np.sort(pc), every)
        and np.array_equal(acol[pc], every)
        and np.array_equal(arow, pr[rows])
        and cp[0] == 0
        and cp[-1] == nnz_lu
        and np.all(np.diff(cp) > 0)
        and np.all((dp >= cp[:-1]) & (dp < cp[1:]))
        and np.all((ri >= 0) & (ri < n))
    ):
        return False
    col = np.repeat(every, np.diff(cp))
    if not np.array_equal(ri[dp], every) or not np.all(np.diff(col * n + ri) > 0):
        return False  # the diagonal where dp says, rows strictly ascending in a column
    have = col * n + ri  # sorted: the test above
    # the fill each column must hold: its entries of A, and L(k) for each k in its U part
    a_cols = pc[np.repeat(every, np.diff(indptr))]
    is_u = np.arange(nnz_lu) < dp[col]
    u_col, u_row = col[is_u], ri[is_u]
    lo, hi = dp[u_row] + 1, cp[u_row + 1]
    count = hi - lo
    start = np.repeat(lo - np.concatenate(([0], np.cumsum(count)[:-1])), count)
    fill_rows = ri[start + np.arange(int(count.sum()))]
    need = np.concatenate((a_cols * n + arow, np.repeat(u_col, count) * n + fill_rows))
    at = np.searchsorted(have, need)
    return bool(
        np.all(at < len(have)) and np.array_equal(have[np.minimum(at, len(have) - 1)], need)
    )


def load_plans(key: str, layout) -> list[np.ndarray]:
    """The valid plans of the set on disk (none when the file is missing or damaged)."""
    try:
        words = np.load(_path(key), allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return []
    if words.dtype != np.int64 or words.ndim != 1 or len(words) < 4:
        return []
    count = int(words[2])
    if words[0] != FILE_MAGIC or words[1] != FILE_VERSION or not 0 <= count <= MAX_PLANS:
        return []
    if _digest(words[:-1]) != int(words[-1]):
        return []
    lengths = words[3 : 3 + count]
    if len(lengths) != count or np.any(lengths < HEADER):
        return []
    if 3 + count + int(lengths.sum()) + 1 != len(words):
        return []
    out, at = [], 3 + count
    for length in lengths.tolist():
        plan = words[at : at + length].copy()
        at += length
        if valid_plan(plan, layout):
            out.append(plan)
    return out


def save_plans(key: str, plans: list[np.ndarray], layout) -> None:
    """Write the set (`plans` first, then those another process saved meanwhile, at most
    MAX_PLANS), atomically: a reader sees the old file or the new one, never a part."""
    merged: list[np.ndarray] = []
    for plan in [*plans, *load_plans(key, layout)]:
        if len(merged) < MAX_PLANS and not any(np.array_equal(plan, m) for m in merged):
            merged.append(plan)
    head = np.array([FILE_MAGIC, FILE_VERSION, len(merged), *map(len, merged)], dtype=np.int64)
    body = np.concatenate([head, *merged])
    words = np.concatenate([body, np.array([_digest(body)], dtype=np.int64)])
    directory = build.cache_dir()
    path = _path(key)
    tmp = directory / f"plans-{key}.{os.getpid()}.tmp.npy"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        np.save(tmp, words, allow_pickle=False)
        os.replace(tmp, path)
    except OSError:
        try:
            tmp.unlink()
        except OSError:
            pass
        # a cache that cannot be written only costs time


class PlanSet:
    """The plans of one pattern and role: those kept on disk, then those made in this run,
    each with its own factor array, offered most recently successful first."""

    def __init__(self, layout, role: str, lib):
        self.layout = layout
        self.key = pattern_key(layout, role)
        self.lib = lib
        lib.ck_sp_factor.restype = ctypes.c_int
        lib.ck_sp_factor.argtypes = [ctypes.c_void_p] * 3
        self._plans: list[tuple[np.ndarray, np.ndarray]] | None = None  # (plan, lu)
        self.made = 0  # plans made by SuperLU in this run
        self.changes = 0  # plans taken into use (the first included)

    def _kept(self) -> list[tuple[np.ndarray, np.ndarray]]:
        if self._plans is None:  # read once, when the first matrix asks for a plan
            self._plans = [(p, np.zeros(int(p[4]))) for p in load_plans(self.key, self.layout)]
        return self._plans

    def _factors(self, plan: np.ndarray, lu: np.ndarray, data: np.ndarray) -> bool:
        return self.lib.ck_sp_factor(plan.ctypes.data, data.ctypes.data, lu.ctypes.data) == 0

    def factor(
        self, data: np.ndarray, refused: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """(plan, lu) with `data` factored into lu, or None when `data` is singular (no
        kept plan suits it, and SuperLU cannot order it or its order fails too). `refused`:
        the plan in use, which has just refused these values (not tried again)."""
        data = np.ascontiguousarray(data, dtype=float)
        if not np.isfinite(data).all():
            return None  # every plan refuses a NaN; no new order helps
        kept = self._kept()
        for i, (plan, lu) in enumerate(kept):
            if plan is not refused and self._factors(plan, lu, data):
                if i:
                    kept.insert(0, kept.pop(i))
                self.changes += 1
                return plan, lu
        from circsim.fast.sparse import SingularSample, make_plan

        lay = self.layout
        try:
            plan, lu_len = make_plan(lay.n, lay.csc_rows, lay.csc_indptr, data.copy())
        except SingularSample:
            return None
        self.made += 1
        lu = np.zeros(lu_len)
        kept.insert(0, (plan, lu))
        del kept[MAX_PLANS:]
        save_plans(self.key, [p for p, _ in kept], lay)
        if not self._factors(plan, lu, data):
            return None  # a fresh order on these very values refuses them: singular
        self.changes += 1
        return plan, lu


class NativeSparseSolver:
    """newton.LinearSolver's interface on the kernel's sparse LU (for the bias point)."""

    def __init__(self, system, lib, fallback):
        self.layout = system.layout
        self.system = system
        self.fallback = fallback  # the LinearSolver: its diagnostics name the unknowns
        self.factorizations = 0
        self.plans = PlanSet(system.layout, "dc", lib)
        self.lib = lib
        self._plan: np.ndarray | None = None
        self._lu: np.ndarray | None = None
        self._data: np.ndarray | None = None
        self._work = np.zeros(system.n)
        lib.ck_sp_solve.restype = None
        lib.ck_sp_solve.argtypes = [ctypes.c_void_p] * 4

    def _factor(self, data: np.ndarray) -> bool:
        if self._plan is not None and self.plans._factors(self._plan, self._lu, data):
            return True
        found = self.plans.factor(data, refused=self._plan)
        if found is None:
            return False
        self._plan, self._lu = found
        return True

    def solve(self, data, rhs, changed: bool = False, check: bool = True) -> np.ndarray:
        data = np.ascontiguousarray(data, dtype=float)
        same = not changed and self._data is not None and np.array_equal(data, self._data)
        if not same:
            if not self._factor(data):
                raise self.fallback._singular(data)
            self._data = data.copy()
            self.factorizations += 1
        x = np.array(rhs, dtype=float)
        self.lib.ck_sp_solve(
            self._plan.ctypes.data, self._lu.ctypes.data, x.ctypes.data, self._work.ctypes.data
        )
        if check and not np.isfinite(x).all():
            raise self.fallback._singular(data)
        return x

    def _singular(self, data):
        return self.fallback._singular(data)
