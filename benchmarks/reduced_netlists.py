"""What removing the matrix rows a circuit does not need would save the kernel (issue 12).

    python benchmarks/reduced_netlists.py [--rounds 7]

An experiment standing in for a compiler pass circsim does not have yet: each deck is
rewritten by hand-picked text edits into the same circuit without its 0 V current-sense
sources (the flows read as I(R) of the resistor in series instead) and, for the ventricle
bench, without the output-only behavioural source E_VOL; both versions run on the kernel,
dense and sparse, alternating; the table gives the unknowns, steps, Newton iterations,
thread-CPU ns per accepted step (medians; `ck_run` less plan callbacks) and the waveforms'
largest nrms difference on a 1 ms grid (the reduced circuit must be the same circuit). The
rewritten decks go to a temporary directory; an edit that no longer applies stops the
script. Asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import handwritten_ratio as hr  # noqa: E402

LIB = hr.ROOT / "netlists" / "lib" / "cardio.lib"
LV_CPO_NO_VOL = """.SUBCKT LV_CPO_NOVOL lv PARAMS: EMAX=2 EMIN=0.06 PO=-0.6 HR=75 SHAPE=0
+ TMAX={0.2+0.15*60/HR} TS={1.5*(0.2+0.15*60/HR)} VLV0=140
C_LV lv x C={1/ELAST(ACT(MOD(TIME,60/HR),TMAX,TS,SHAPE),EMAX,EMIN)} IC={VLV0*EMIN}
V_PO x 0 {PO}
.ENDS LV_CPO_NOVOL
"""

CASES = [
    (
        "closed-loop LV, Shockley valves",
        hr.HERE / "cases" / "lv_closed_loop.cir",
        [
            ("Vmi la m1 0\n", ""),
            ("Rm m1 m2 0.005", "Rm la m2 0.005"),
            ("Vao lv a1 0\n", ""),
            ("Da a1 a2 DVALVE", "Da lv a2 DVALVE"),
            ("{I(Vmi) - I(Vao)}", "{I(Rm) - I(Ra)}"),
        ],
        (
            ["V(lv)", "V(vol)", "V(ao)", "I(Vmi)", "I(Vao)"],
            ["V(lv)", "V(vol)", "V(ao)", "I(Rm)", "I(Ra)"],
        ),
    ),
    (
        "ventricle bench, ideal valves",
        hr.ROOT / "netlists" / "ventricle_bench.cir",
        [
            ('.INCLUDE "lib/cardio.lib"', f'.INCLUDE "{LIB}"'),
            ("V_MI pv1 m1 0\nX_D1 m1 lv", "X_D1 pv1 lv"),
            ("V_AO lv a1 0\nX_D2 a1 ao", "X_D2 lv ao"),
            ("X_LV lv vol LV_CPO PARAMS:", "X_LV lv LV_CPO_NOVOL PARAMS:"),
            (".TRAN", LV_CPO_NO_VOL + ".TRAN"),
        ],
        (
            ["V(lv)", "V(ao)", "I(x_d1.r_v)", "I(x_d2.r_v)"],
            ["V(lv)", "V(ao)", "I(x_d1.r_v)", "I(x_d2.r_v)"],
        ),
    ),
]


def rewrite(path: Path, edits: list[tuple[str, str]], out: Path) -> Path:
    text = path.read_text()
    for old, new in edits:
        if text.count(old) != 1:
            raise SystemExit(f"{path.name}: the edit of {old!r} no longer applies")
        text = text.replace(old, new)
    out.write_text(text)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    print(
        "| circuit | LU | unknowns full / reduced | steps | Newton | ns/step full |"
        " ns/step reduced | gain | nrms |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as td:
        for title, path, edits, (outs_full, outs_red) in CASES:
            reduced = rewrite(path, edits, Path(td) / f"reduced_{path.name}")
            full_case = {"netlist": path, "outputs": outs_full}
            red_case = {"netlist": reduced, "outputs": outs_red}
            for threshold, lu in ((100000, "dense"), (1, "sparse")):
                runs: dict[str, list[dict]] = {"full": [], "reduced": []}
                hr.run_kernel(full_case, 8.0, threshold)  # warm caches
                hr.run_kernel(red_case, 8.0, threshold)
                for _ in range(args.rounds):
                    runs["full"].append(hr.run_kernel(full_case, 8.0, threshold))
                    runs["reduced"].append(hr.run_kernel(red_case, 8.0, threshold))
                a, b = runs["full"][-1], runs["reduced"][-1]
                na = statistics.median(r["ns_per_step"] for r in runs["full"])
                nb = statistics.median(r["ns_per_step"] for r in runs["reduced"])
                grid = np.arange(0.0, 8.0, 1e-3)
                worst = max(
                    float(np.sqrt(np.mean(d * d)) / np.ptp(a["y"][:, j]))
                    for j in range(a["y"].shape[1])
                    for d in [
                        np.interp(grid, a["time"], a["y"][:, j])
                        - np.interp(grid, b["time"], b["y"][:, j])
                    ]
                )
                print(
                    f"| {title} | {lu} | {a['n']} / {b['n']} | {a['steps']} / {b['steps']} |"
                    f" {a['newton']} / {b['newton']} | {na:.0f} | {nb:.0f} | {na / nb:.2f} |"
                    f" {worst:.1e} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
