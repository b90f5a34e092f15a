"""The compiled kernel's sparse LU against SuperLU on the RLC-ladder Jacobians (information).

    python benchmarks/sparse_lu.py [--reps N]

For the 100- and 1000-segment ladders of benchmarks/cases/generated/ (303 and 3003
unknowns), at alpha = 2/h for h = 1 ms: the time of make_plan (once per run), of one
sp_factor + sp_solve pair (the kernel's cost per Newton iteration, timed in a C loop so that
ctypes is not in it; factor and solve also alone), and of scipy's splu + solve on the same
matrix (what the Python assembly of tests/reference does per refactorisation). Prints a
table; asserts nothing, writes nothing.
"""

from __future__ import annotations

import argparse
import ctypes
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np

from circsim.api import compile_circuit, load
from circsim.fast.sparse import make_plan
from circsim.native import build

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference.assembler import Assembler  # noqa: E402 - the tests' Python assembly

CASES = Path(__file__).parent / "cases" / "generated"
LOOPS = """
int b_both(const i64 *p, const double *a, double *lu, double *b, double *w, i64 reps) {
    int r = 0;
    for (i64 k = 0; k < reps; k++) { r |= sp_factor(p, a, lu); sp_solve(p, lu, b, w); }
    return r;
}
int b_factor(const i64 *p, const double *a, double *lu, i64 reps) {
    int r = 0;
    for (i64 k = 0; k < reps; k++) r |= sp_factor(p, a, lu);
    return r;
}
void b_solve(const i64 *p, const double *lu, double *b, double *w, i64 reps) {
    for (i64 k = 0; k < reps; k++) sp_solve(p, lu, b, w);
}
"""


def best_of(fn, reps: int, rounds: int = 5) -> float:
    """Seconds per call: the best of a few rounds of `reps` calls."""
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        fn(reps)
        times.append((time.perf_counter() - t) / reps)
    return min(times)


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.c_void_p)


def measure(lib, segments: int, reps: int) -> str:
    """One table row for the `segments`-segment ladder."""
    from scipy.sparse.linalg import splu

    system = compile_circuit(load(CASES / f"ladder_{segments}.cir"))
    lay = system.layout
    data = Assembler(system).base_matrix(2 / 1e-3)
    make_plan(lay.n, lay.csc_rows, lay.csc_indptr, data)  # scipy imported, caches warm
    t = time.perf_counter()
    plan, lu_len = make_plan(lay.n, lay.csc_rows, lay.csc_indptr, data)
    t_plan = time.perf_counter() - t
    lu, work = np.zeros(lu_len), np.zeros(lay.n)
    b = np.random.default_rng(0).standard_normal(lay.n)
    x = b.copy()
    p, a, f, xs, w = _ptr(plan), _ptr(data), _ptr(lu), _ptr(x), _ptr(work)
    n64 = ctypes.c_int64
    if lib.b_factor(p, a, f, n64(1)) != 0:
        return f"ladder{segments}: the factor refused its own plan"
    both = best_of(lambda r: lib.b_both(p, a, f, xs, w, n64(r)), reps)
    factor = best_of(lambda r: lib.b_factor(p, a, f, n64(r)), reps)
    solve = best_of(lambda r: lib.b_solve(p, f, xs, w, n64(r)), reps)
    matrix = lay.to_matrix(data)

    def superlu(r: int) -> None:
        for _ in range(r):
            splu(matrix, permc_spec="COLAMD").solve(b)

    scipy_time = best_of(superlu, max(20, reps // 20))
    return (
        f"{'ladder' + str(segments):<12}{lay.n:>6}{lay.size:>7}{int(plan[3]):>8}"
        f"{t_plan * 1e3:>9.2f}{both * 1e6:>10.1f}{factor * 1e6:>8.1f}{solve * 1e6:>8.1f}"
        f"{scipy_time * 1e6:>15.1f}{scipy_time / both:>7.1f}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=2000, help="calls per timing round")
    args = parser.parse_args()
    source = resources.files("circsim.fast").joinpath("sparse.c").read_text() + LOOPS
    lib, why = build.load(source)
    if lib is None:
        print(f"no kernel: {why}")
        return 1
    print(
        f"{'case':<12}{'n':>6}{'nnz A':>7}{'nnz LU':>8}{'plan ms':>9}"
        f"{'C f+s us':>10}{'factor':>8}{'solve':>8}{'splu+solve us':>15}{'ratio':>7}"
    )
    for segments in (100, 1000):
        print(measure(lib, segments, args.reps))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
