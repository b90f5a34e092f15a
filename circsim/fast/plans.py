"""Sparse LU plans kept within a run and between runs.

Making a plan (circsim.fast.sparse.make_plan) needs SuperLU's orderings: ~1–2 ms, and
importing scipy.sparse costs a quarter of a second, more than the whole run of a
300-unknown circuit. A plan depends on the pattern and, through pivoting, on the values it
was made on: a circuit whose matrix changes character (a valve opening or closing) needs
two or three static pivot orders, and the kernel's LU refuses the one in use when it no
longer suits (sparse.c). So a `PlanSet` keeps every plan of a pattern and role (bias point
or transient) and, when a plan is refused, tries the others on the current values, most
recently made last (a fixed order: a run that reads an earlier run's plans repeats it bit
for bit), before it asks SuperLU for a new one; the set is kept on disk
next to the compiled kernels (bounded, written atomically and 0600, checksummed, read only
when the user owns it and no one else can write it, and every plan checked against the
pattern by sparse.c's `sp_valid` when loaded: a bad file is ignored and replaced). A kept plan
can only cost time, never accuracy. No circuit knowledge; the only I/O is the cache.
"""

from __future__ import annotations

import ctypes
import os

import numpy as np

from circsim.fast.sparse import HEADER
from circsim.native import build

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
    return build.cache_dir() / f"plans-{key}.bin"


def kept(layout, role: str) -> bool:
    """Whether plans for this pattern and role are on disk (they may still be refused
    when read: a plan is then made)."""
    return _path(pattern_key(layout, role)).exists()


class Checker:
    """sparse.c's plan check (`sp_valid`) bound to one pattern: whether a plan read from a
    file can run on it (bounds, permutations, fill closed under the elimination)."""

    def __init__(self, layout, lib):
        self.n = layout.n
        self._aptr = np.ascontiguousarray(layout.csc_indptr, dtype=np.int64)
        self._rows = np.ascontiguousarray(layout.csc_rows, dtype=np.int64)
        self._work = np.zeros(max(1, self.n), dtype=np.int64)
        lib.ck_sp_valid.restype = ctypes.c_int
        lib.ck_sp_valid.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64] + [
            ctypes.c_void_p
        ] * 3
        self._valid = lib.ck_sp_valid
        self._at = (self._aptr.ctypes.data, self._rows.ctypes.data, self._work.ctypes.data)

    def __call__(self, plan: np.ndarray) -> bool:
        if plan.dtype != np.int64 or plan.ndim != 1 or not plan.flags.c_contiguous:
            return False
        return bool(self._valid(plan.ctypes.data, len(plan), self.n, *self._at))


def load_plans(key: str, valid: Checker) -> list[np.ndarray]:
    """The valid plans of the set on disk (none when the file is missing or damaged).
    A raw little-endian int64 file: FILE_MAGIC, FILE_VERSION, count, each plan's length,
    the plans, a blake2b digest of all that (np.load would cost ~0.3 ms a file)."""
    try:
        raw = build._read_private(_path(key))
    except ValueError as exc:  # another user's file, or one others can write: not ours
        build.warn(f"sparse plans {_path(key)} not used: {exc}")
        return []
    except OSError:
        return []
    if len(raw) % 8 or len(raw) < 32:
        return []
    words = np.frombuffer(raw, dtype="<i8").astype(np.int64)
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
        if valid(plan):
            out.append(plan)
    return out


def save_plans(key: str, plans: list[np.ndarray], valid: Checker) -> None:
    """Write the set (`plans` first, then those another process saved meanwhile, at most
    MAX_PLANS), atomically: a reader sees the old file or the new one, never a part."""
    merged: list[np.ndarray] = []
    for plan in [*plans, *load_plans(key, valid)]:
        if len(merged) < MAX_PLANS and not any(np.array_equal(plan, m) for m in merged):
            merged.append(plan)
    head = np.array([FILE_MAGIC, FILE_VERSION, len(merged), *map(len, merged)], dtype=np.int64)
    body = np.concatenate([head, *merged]).astype(np.int64)
    words = np.concatenate([body, np.array([_digest(body)], dtype=np.int64)])
    directory = build.cache_dir()
    tmp = directory / f"plans-{key}.{os.getpid()}.tmp"
    try:
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_BINARY", 0), 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(words.astype("<i8").tobytes())
        os.replace(tmp, _path(key))
    except OSError:
        try:
            tmp.unlink()
        except OSError:
            pass
        # a cache that cannot be written only costs time


class PlanSet:
    """The plans of one pattern and role: those kept on disk, then those made in this run,
    each with its own factor array, offered in that order."""

    def __init__(self, layout, role: str, lib):
        self.layout = layout
        self.key = pattern_key(layout, role)
        self.lib = lib
        self.valid = Checker(layout, lib)
        lib.ck_sp_factor.restype = ctypes.c_int
        lib.ck_sp_factor.argtypes = [ctypes.c_void_p] * 3
        # (plan, lu, their addresses): a refusal tries several, at a few µs of ctypes each
        self._plans: list[tuple[np.ndarray, np.ndarray, int, int]] | None = None
        self.made = 0  # plans made by SuperLU in this run
        self.changes = 0  # plans taken into use (the first included)

    @staticmethod
    def _entry(plan: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
        lu = np.zeros(int(plan[4]))
        return plan, lu, plan.ctypes.data, lu.ctypes.data

    def _kept(self) -> list[tuple[np.ndarray, np.ndarray, int, int]]:
        if self._plans is None:  # read once, when the first matrix asks for a plan
            self._plans = [self._entry(p) for p in load_plans(self.key, self.valid)]
        return self._plans

    def factors(self, plan: np.ndarray, lu: np.ndarray, data: np.ndarray) -> bool:
        """Whether `plan` factors `data` (into `lu`)."""
        return self.lib.ck_sp_factor(plan.ctypes.data, data.ctypes.data, lu.ctypes.data) == 0

    def entries(self) -> list[tuple[np.ndarray, np.ndarray, int, int]]:
        """The kept (plan, lu, plan address, lu address), oldest first (read from disk on
        the first call)."""
        return self._kept()

    def factor(
        self, data: np.ndarray, refused: np.ndarray | None = None, fresh: bool = False
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """(plan, lu) with `data` factored into lu, or None when `data` is singular (no
        kept plan suits it, and SuperLU cannot order it or its order fails too). `refused`:
        the plan in use, which has just refused these values (not tried again); `fresh`:
        the caller has tried every kept plan already."""
        data = np.ascontiguousarray(data, dtype=float)
        if not np.isfinite(data).all():
            return None  # every plan refuses a NaN; no new order helps
        kept = self._kept()
        at, sp_factor = data.ctypes.data, self.lib.ck_sp_factor
        for plan, lu, plan_at, lu_at in [] if fresh else kept:
            if plan is not refused and sp_factor(plan_at, at, lu_at) == 0:
                self.changes += 1
                return plan, lu
        from circsim.fast.sparse import SingularSample, make_plan

        lay = self.layout
        try:
            plan, _ = make_plan(lay.n, lay.csc_rows, lay.csc_indptr, data.copy())
        except SingularSample:
            return None
        self.made += 1
        entry = self._entry(plan)
        kept.append(entry)
        del kept[:-MAX_PLANS]  # a full set forgets its oldest plan
        save_plans(self.key, [e[0] for e in kept], self.valid)
        if sp_factor(entry[2], at, entry[3]) != 0:
            return None  # a fresh order on these very values refuses them: singular
        self.changes += 1
        return plan, entry[1]
