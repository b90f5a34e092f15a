"""Run the compiled kernel on one case many times, for a profiler to look at (issue 12).

    perf record -o perf.data python benchmarks/kernel_profile.py lvcl --runs 20 --noinline
    perf report -i perf.data --sort sym --dsos kernel-HASH.so,libm.so.6 --percentage relative
    valgrind --tool=callgrind python benchmarks/kernel_profile.py lvcl --runs 1 --noinline
    callgrind_annotate --tree=calling --inclusive=yes callgrind.out.PID

(Run the interpreter binary itself, not a pyenv shim, under valgrind. `--toggle-collect=ck_run`
collects nothing here: called through libffi, ck_run shows up under a libffi address in
callgrind's output, and its callees — newton, lte_step, dev_update... — under their names.)

Cases are those of handwritten_ratio.py (`lvcl`, `lvcl_ideal`, `vbench`); `--noinline`
builds the kernel with `-g -fno-inline` (in a kernel cache of its own under the temporary
directory, kept so that the profiler can read the library's symbols afterwards; the shared
cache is not touched) so that a profile attributes the time to engine.c's functions
(assembly, LU, device code, LTE, events, output) instead of one inlined ck_run; the
default build is the one circsim runs. Prints the steps and the time in ck_run; asserts
nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("case", choices=["lvcl", "lvcl_ideal", "vbench"])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--tstop", type=float, default=8.0)
    ap.add_argument("--noinline", action="store_true")
    ap.add_argument("--sparse-threshold", type=int, default=None)
    args = ap.parse_args()
    if args.noinline:
        os.environ["CIRCSIM_CACHE_DIR"] = os.path.join(
            tempfile.gettempdir(), "circsim-profile-kernels"
        )
        from circsim.native import build

        build.FLAGS = [*build.FLAGS, "-g", "-fno-inline"]
    import handwritten_ratio as hr

    case = hr.CASES[args.case]
    total_s = total_steps = cpu_ns = 0
    for _ in range(args.runs):
        r = hr.run_kernel(case, args.tstop, args.sparse_threshold)
        total_s += r["loop_s"]
        total_steps += r["steps"]
        cpu_ns += r["ns_per_step"] * r["steps"]
    print(
        f"{args.case}: {args.runs} runs, {total_steps} steps, {total_s * 1e3:.1f} ms in ck_run,"
        f" {total_s / total_steps * 1e9:.0f} ns/step wall, {cpu_ns / total_steps:.0f} CPU"
    )


if __name__ == "__main__":
    main()
