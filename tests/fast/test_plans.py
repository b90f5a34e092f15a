"""The kernel's sparse LU plans kept within a run and on disk (circsim/fast/plans.py).

A circuit whose valves open and close needs two or three static pivot orders; the run keeps
every plan it makes and tries them before SuperLU, so the number of plans made is bounded
by the orders the circuit needs, not by its valve events (before: one per refusal, 22 on
8 s of the closed-loop LV). Oracles: the plan counts in the run's stats, the waveforms of
the same netlist on the dense LU, and the cache file itself (a damaged one must be ignored,
never run: sparse.c does no bounds checks).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

import circsim
from circsim.api import compile_circuit, load
from circsim.fast import codegen, plans
from circsim.native import build

ROOT = Path(__file__).resolve().parents[2]
LV = ROOT / "benchmarks" / "cases" / "lv_closed_loop.cir"

pytestmark = pytest.mark.skipif(
    build.compiler() is None, reason="no C compiler: the compiled kernel cannot be built"
)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty plan cache, with the compiled libraries copied (no rebuild)."""
    for lib in build.cache_dir().glob("kernel-*"):
        shutil.copy2(lib, tmp_path / lib.name)
    monkeypatch.setenv("CIRCSIM_CACHE_DIR", str(tmp_path))
    return tmp_path


def _lv(threshold: int, tstop: float = 4.0) -> str:
    text = LV.read_text().replace("TSTOP=8", f"TSTOP={tstop}")
    return text.replace("\n.TRAN ", f"\n.OPTIONS SPARSE_THRESHOLD={threshold}\n.TRAN ")


def _same(a, b, tol=1e-8):
    for name in a.signals:
        x = a.signals[name]
        y = np.interp(a.time, b.time, b.signals[name])
        scale = max(np.ptp(x), np.abs(x).max(), 1e-30)
        assert np.sqrt(np.mean((x - y) ** 2)) / scale <= tol, name


def _heart(threshold: int, where: Path) -> str:
    """netlists/cardiovascular.cir (ideal valves) for 4 s, with its library, in `where`."""
    shutil.copytree(ROOT / "netlists" / "lib", where / "lib", dirs_exist_ok=True)
    text = (ROOT / "netlists" / "cardiovascular.cir").read_text()
    text = text.replace(".PARAM TSTOP=8", ".PARAM TSTOP=4")
    path = where / f"heart-{threshold}.cir"
    path.write_text(text.replace("\n.TRAN ", f"\n.OPTIONS SPARSE_THRESHOLD={threshold}\n.TRAN "))
    return str(path)


def test_a_run_with_valve_events_reuses_its_plans(cache, tmp_path):
    dense = circsim.simulate(_heart(100000, tmp_path))
    first = circsim.simulate(_heart(1, tmp_path))
    s = first.stats
    assert s["engine"] == "c" and s["unknowns"] < 100000
    # the ideal valves refuse the order as they open and close (11 times in 4 s here;
    # the Shockley-valve LV stopped doing so once valve currents joined the step control):
    # each refusal is a change of plan, but only the first of each order is made
    assert s["sparse_plan_changes"] >= 10
    assert 1 <= s["sparse_plans_made"] <= 3
    _same(dense, first)
    # the next run finds all of them on disk: no SuperLU at all, the same run
    again = circsim.simulate(_heart(1, tmp_path))
    assert again.stats["sparse_plans_made"] == 0
    assert again.stats["steps"] == s["steps"]
    np.testing.assert_array_equal(again.signals["V(lv)"], first.signals["V(lv)"])


def _tran_key_and_layout(threshold: int = 1):
    """The transient plans' key, the pattern's plan check, and the pattern."""
    system = compile_circuit(load(_lv(threshold)))
    core, why = build.load(codegen.core_source())
    assert core is not None, why
    layout = system.layout
    return plans.pattern_key(layout, "tran"), plans.Checker(layout, core), layout


def _sections(plan: np.ndarray) -> list[np.ndarray]:
    o = [*plan[5:13].tolist(), len(plan)]
    return [plan[a:b].copy() for a, b in zip(o[:-1], o[1:], strict=True)]


def _pack(plan: np.ndarray, sections: list[np.ndarray]) -> np.ndarray:
    """A plan with its header redone around new sections (sparse.c's layout)."""
    head = plan[:16].copy()
    n, nnz_lu = int(plan[1]), len(sections[2])
    head[3], head[4] = nnz_lu, nnz_lu + 2 * n
    head[5:13] = np.cumsum([16] + [len(s) for s in sections[:-1]])
    return np.concatenate([head, *sections])


def _without_a_fill_entry(plan: np.ndarray, layout) -> np.ndarray:
    """The plan with one entry of L+U that is fill (not an entry of A) left out."""
    cp, dp, ri, acol, aptr, arow, pr, pc = _sections(plan)
    n = layout.n
    col = np.repeat(np.arange(n), np.diff(cp))
    a_keys = set((pc[np.repeat(np.arange(n), np.diff(aptr))] * n + arow).tolist())
    fill = [p for p in range(len(ri)) if int(col[p] * n + ri[p]) not in a_keys]
    assert fill, "the closed loop's factor has fill (58 entries for 40)"
    p, j = fill[0], col[fill[0]]
    cp[j + 1 :] -= 1
    dp[dp > p] -= 1
    return _pack(plan, [cp, dp, np.delete(ri, p), acol, aptr, arow, pr, pc])


def test_the_cache_keeps_a_bounded_set_of_valid_plans(cache):
    circsim.simulate(_lv(1, tstop=1.0))
    key, valid, layout = _tran_key_and_layout()
    kept = plans.load_plans(key, valid)
    assert 1 <= len(kept) <= plans.MAX_PLANS
    assert all(valid(p) for p in kept)
    # more distinct plans than the bound (not runnable ones: only the file is looked at)
    many = [np.concatenate([kept[0], [i]]) for i in range(plans.MAX_PLANS + 3)]
    plans.save_plans(key, many, valid)
    words = np.fromfile(plans._path(key), dtype="<i8")
    assert words[2] == plans.MAX_PLANS
    assert plans.load_plans(key, valid) == []  # none of them is a plan of this pattern
    plans.save_plans(key, [kept[0], kept[0]], valid)
    assert np.fromfile(plans._path(key), dtype="<i8")[2] == 1  # one copy of a plan


@pytest.mark.parametrize(
    "damage", ["truncated", "garbage", "bit flipped", "wrong pattern", "missing fill"]
)
def test_a_damaged_plan_file_is_ignored_and_replaced(cache, damage):
    ref = circsim.simulate(_lv(1, tstop=1.0))
    key, valid, layout = _tran_key_and_layout()
    path = plans._path(key)
    assert path.parent == cache
    good = plans.load_plans(key, valid)
    assert good
    if damage == "truncated":
        raw = path.read_bytes()
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "garbage":
        path.write_bytes(b"not a plan at all" * 16)
    elif damage == "bit flipped":
        words = np.fromfile(path, dtype="<i8")
        words[len(words) // 2] ^= 1 << 3  # the checksum no longer matches
        words.tofile(path)
    else:  # a well-formed file (its checksum right) with plans sparse.c must not run
        if damage == "wrong pattern":
            bad = [p.copy() for p in good]
            for p in bad:
                p[1] += 1  # another n
        else:
            bad = [_without_a_fill_entry(p, layout) for p in good]
        path.unlink()
        plans.save_plans(key, bad, valid)
        assert np.fromfile(path, dtype="<i8")[2] == len(bad)  # in the file ...
    assert plans.load_plans(key, valid) == []  # ... but never loaded
    res = circsim.simulate(_lv(1, tstop=1.0))
    assert res.stats["sparse_plans_made"] >= 1
    np.testing.assert_array_equal(res.signals["V(lv)"], ref.signals["V(lv)"])
    assert plans.load_plans(key, valid), "the damaged file was not replaced"


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_an_exception_in_the_replan_callback_ends_the_run(cache, monkeypatch, exc):
    # The replan callback is Python code run from inside the kernel: a signal arriving while
    # the kernel computes has its handler run there. Its exception is kept until the kernel
    # returns and then raised as itself, not as a singular matrix or an internal error (a
    # regression lock; the stream's second signal there: tests/rig/test_rig_failure_modes.py)
    key, _, _ = _tran_key_and_layout(1)
    real = plans.PlanSet.factor
    calls = []

    def factor(self, data, refused=None, fresh=False):
        if self.key == key and fresh:
            calls.append(exc)
            raise exc("raised inside the kernel's callback")
        return real(self, data, refused, fresh)

    monkeypatch.setattr(plans.PlanSet, "factor", factor)
    with pytest.raises(exc, match="inside the kernel's callback"):
        circsim.simulate(_lv(1, tstop=2.0))
    assert len(calls) == 1


def test_a_run_does_not_depend_on_the_plans_the_cache_holds(cache, tmp_path):
    """Plans on disk from a run with other values (another heart rate and vascular
    resistance at the default RELTOL: its valves open and close at other times, with other
    steps) serve this run at RELTOL 1e-6 or are refused; either way the run is the one an
    empty cache gives, to Newton's tolerance (the plans pivot in other orders). Before
    (2026-12-18), rv_failure_lvad at RELTOL 1e-6 passed or said "singular matrix"
    depending on the plans it found."""
    path = Path(_heart(1, tmp_path))
    base = path.read_text()
    text = base.replace("\n.TRAN ", "\n.OPTIONS RELTOL=1e-6\n.TRAN ")
    other = base.replace(".PARAM HR=75", ".PARAM HR=110").replace(" R=1.0\n", " R=1.4\n")
    assert other != base
    path.write_text(text)
    fresh = circsim.simulate(str(path))
    assert fresh.stats["sparse_plans_made"] >= 1
    for f in cache.glob("plans-*.bin"):
        f.unlink()
    seeded = tmp_path / "other.cir"
    seeded.write_text(other)
    circsim.simulate(str(seeded))  # leaves its plans
    res = circsim.simulate(str(path))
    _same(fresh, res, tol=1e-7)
    assert res.stats["steps"] == pytest.approx(fresh.stats["steps"], rel=0.02)
