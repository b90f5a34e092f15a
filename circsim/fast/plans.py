"""Sparse LU plans kept between runs, and the kernel's sparse LU for the bias point.

Making a plan (circsim.fast.sparse.make_plan) needs SuperLU's orderings, and importing
scipy.sparse costs a quarter of a second, more than the whole run of a 300-unknown circuit.
A plan depends on the pattern and, through pivoting, on the values it was made on; it is
kept on disk next to the compiled kernels, keyed by the pattern and its role (bias point
or transient), and offered first the next time. The kernel's sparse LU refuses a plan that
does not suit the current values (sparse.c), and a fresh one is made then, so a kept plan
can only cost time, never accuracy. `NativeSparseSolver` is LinearSolver's interface on
that LU, for the Python bias point of a compiled run. No circuit knowledge; the only I/O is
the cache.
"""

from __future__ import annotations

import ctypes
import os

import numpy as np

from circsim.fast import build

try:  # blake2 is built in; hashlib would load OpenSSL (start-up time)
    from _blake2 import blake2b
except ImportError:  # pragma: no cover
    from hashlib import blake2b


def pattern_key(layout, role: str) -> str:
    h = blake2b(digest_size=16)
    h.update(f"{role}:{layout.n}:".encode())
    h.update(np.ascontiguousarray(layout.csc_rows, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(layout.csc_indptr, dtype=np.int64).tobytes())
    return h.hexdigest()


def load_plan(key: str) -> tuple[np.ndarray, int] | None:
    path = build.cache_dir() / f"plan-{key}.npy"
    try:
        plan = np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None
    if plan.dtype != np.int64 or plan.ndim != 1 or len(plan) < 16:
        return None
    return plan, int(plan[4])


def save_plan(key: str, plan: np.ndarray) -> None:
    directory = build.cache_dir()
    path = directory / f"plan-{key}.npy"
    tmp = directory / f"plan-{key}.{os.getpid()}.tmp.npy"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        np.save(tmp, plan, allow_pickle=False)
        os.replace(tmp, path)
    except OSError:
        pass  # a cache that cannot be written only costs time


def make_or_load(layout, data: np.ndarray, role: str, tried: set) -> tuple[np.ndarray, int]:
    """A kept plan the first time a role asks, else a new one (kept for next time).
    Raises circsim.fast.sparse.SingularSample."""
    key = pattern_key(layout, role)
    if key not in tried:
        tried.add(key)
        kept = load_plan(key)
        if kept is not None:
            return kept
    from circsim.fast.sparse import make_plan

    plan, lu_len = make_plan(layout.n, layout.csc_rows, layout.csc_indptr, data)
    save_plan(key, plan)
    return plan, lu_len


class NativeSparseSolver:
    """newton.LinearSolver's interface on the kernel's sparse LU (for the bias point)."""

    def __init__(self, system, lib, fallback):
        self.layout = system.layout
        self.system = system
        self.lib = lib
        self.fallback = fallback  # the LinearSolver: its diagnostics name the unknowns
        self.factorizations = 0
        self._tried: set = set()
        self._plan: np.ndarray | None = None
        self._lu: np.ndarray | None = None
        self._data: np.ndarray | None = None
        self._work = np.zeros(system.n)
        lib.ck_sp_factor.restype = ctypes.c_int
        lib.ck_sp_factor.argtypes = [ctypes.c_void_p] * 3
        lib.ck_sp_solve.restype = None
        lib.ck_sp_solve.argtypes = [ctypes.c_void_p] * 4

    def _factor(self, data: np.ndarray) -> bool:
        from circsim.fast.sparse import SingularSample

        for _ in range(2):  # a kept plan, then a fresh one
            if self._plan is not None:
                ok = self.lib.ck_sp_factor(
                    self._plan.ctypes.data, data.ctypes.data, self._lu.ctypes.data
                )
                if ok == 0:
                    return True
            try:
                self._plan, lu_len = make_or_load(self.layout, data, "dc", self._tried)
            except SingularSample:
                return False
            self._lu = np.zeros(lu_len)
        return (
            self.lib.ck_sp_factor(self._plan.ctypes.data, data.ctypes.data, self._lu.ctypes.data)
            == 0
        )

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
