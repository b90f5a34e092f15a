"""Which pivot makes the kernel's sparse LU ask for a new plan, and when (issue 12).

    python benchmarks/why_replan.py [netlist ...]   # default: the three that replan

Runs each netlist on the sparse path (`.OPTIONS SPARSE_THRESHOLD=1`) and, at every plan
callback from the kernel, factors the matrix of that moment with the plan in use through a
copy of circsim/fast/sparse.c's `sp_factor` that returns the refused column instead of -1
(compiled into a temporary directory; the kernel is not changed). Prints how many plans were
asked for, the refused unknowns counted, and the first few (time within the beat, unknown).
Asserts nothing, writes nothing outside its temporary directory. Since a run keeps its
plans (circsim/fast/plans.py) the kernel calls back only when none of them suits, so this
sees the first refusal of each order; the plans cached on disk are left out (as if the
cache were empty) so that a repeated run still sees them.
"""

from __future__ import annotations

import ctypes
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from circsim.api import compile_circuit, load  # noqa: E402
from circsim.fast.transient import make_transient  # noqa: E402
from circsim.native import build  # noqa: E402

DEFAULT = [
    ROOT / "netlists" / "cardiovascular.cir",
    ROOT / "netlists" / "mitral_regurgitation.cir",
    ROOT / "benchmarks" / "cases" / "lv_closed_loop.cir",
]
REFUSAL = "            return -1;"  # the pivot test's refusal in sp_factor


def diagnostic_factor(tmp: Path):
    src = (ROOT / "circsim" / "fast" / "sparse.c").read_text()
    if src.count(REFUSAL) != 1:
        raise SystemExit("sparse.c's pivot refusal is no longer where this script expects it")
    src = src.replace(REFUSAL, "            return -(int)(j + 2);")
    src = src.replace("static int sp_factor(", "int sp_factor_column(")
    c_file, so = tmp / "spdiag.c", tmp / "spdiag.so"
    c_file.write_text(src)
    cc = build.compiler()
    if cc is None:
        raise SystemExit("no C compiler")
    subprocess.run([*cc, *build.FLAGS, "-o", str(so), str(c_file), "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    lib.sp_factor_column.restype = ctypes.c_int
    lib.sp_factor_column.argtypes = [ctypes.c_void_p] * 3
    return lib.sp_factor_column


def main() -> None:
    paths = [Path(p) for p in sys.argv[1:]] or DEFAULT
    with tempfile.TemporaryDirectory() as td:
        factor = diagnostic_factor(Path(td))
        for path in paths:
            c = load(path)
            c.options["sparse_threshold"] = 1
            system = compile_circuit(c)
            tr = make_transient(system, c.tran, [], None)
            period = 60 / c.params["hr"] if "hr" in c.params else None
            inner, seen = tr.kernel._replan, []
            tr.plans._plans = []  # not the plans on disk: see the docstring

            def replan(ctx, inner=inner, seen=seen, system=system, tr=tr, period=period):
                # the plan in use: the kernel switches between kept plans by itself
                at = ctypes.cast(ctx.sp_plan, ctypes.c_void_p).value
                plan = next((e[0] for e in tr.plans.entries() if e[2] == at), None)
                if plan is not None and len(plan) > 16:
                    values = tr._keep["J"].copy()
                    lu = np.zeros(int(plan[4]))
                    r = factor(plan.ctypes.data, values.ctypes.data, lu.ctypes.data)
                    phase = ctx.t % period if period else ctx.t
                    if r < -1:
                        acol = plan[plan[8] : plan[8] + plan[1]]
                        seen.append((round(phase, 3), system.ix.describe(int(acol[-r - 2]))))
                    else:
                        seen.append((round(phase, 3), "accepted now" if r == 0 else "bad plan"))
                return inner(ctx)

            tr.kernel._replan = replan
            tr.run()
            print(
                f"{path.name}: {tr.plans.made} plans made, {tr.replans} taken into use,"
                f" {len(seen)} refusals of a plan in use"
            )
            for name, count in Counter(d for _, d in seen).most_common():
                print(f"    {count:3d}x  {name}")
            print("    first (time in the beat, refused column):", seen[:6])


if __name__ == "__main__":
    main()
