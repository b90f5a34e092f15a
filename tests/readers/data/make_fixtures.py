"""Writes the hand-made foreign-format fixtures in this folder (run once; output committed).

Every file holds the same RC circuit (V1 PULSE(0 1 0 1n 1n 1 2), R1 = 1 kΩ from in to out,
C1 = 1 µF to ground; stepped files also R1 = 2 kΩ), in the layout each tool's documentation
describes (see /work/shared/spice-reference.md), with the awkward cases each format allows,
printed at each tool's precision. As real simulators do, t=0 is the bias point (all zero)
and the end of the 1 ns edge is a time point. The tests check the values against the
closed form; nothing here uses circsim's writers.
Usage: python tests/readers/data/make_fixtures.py
"""

from __future__ import annotations

import math
from pathlib import Path

HERE = Path(__file__).parent
C = 1e-6
TR = 1e-9  # the source's rise time
TIMES = sorted(
    {
        0.0,
        TR,
        1e-6,
        3e-6,
        1e-5,
        3.7e-5,
        1e-4,
        2.2e-4,
        4.1e-4,
        7.5e-4,
        1e-3,
        1.3e-3,
        1.9e-3,
        2.6e-3,
        3.3e-3,
        4.2e-3,
        5e-3,
    }
)


def rc(t: float, r: float = 1e3) -> tuple[float, float, float]:
    """V(IN), V(OUT), I(R1) of the RC driven by a 0→1 V ramp of TR; I(V1) = -I(R1)."""
    tau = r * C
    if t <= TR:
        vin = t / TR
        vout = (t - tau * -math.expm1(-t / tau)) / TR
    else:
        vin = 1.0
        vout = 1.0 - (tau / TR) * math.expm1(TR / tau) * math.exp(-t / tau)
    return vin, vout, (vin - vout) / r


def e2(x: float, digits: int = 3) -> str:
    """PSPICE CSDF style: 4 significant digits, exponent `E00`, `E-04`."""
    m, e = f"{x:.{digits}E}".split("E")
    return f"{m}E{int(e):02d}" if int(e) >= 0 else f"{m}E-{-int(e):02d}"


def e3(x: float, digits: int) -> str:
    """3-digit exponents as Windows printf gives: 1.000000e+000."""
    m, e = f"{x:.{digits}e}".split("e")
    return f"{m}e{'+' if int(e) >= 0 else '-'}{abs(int(e)):03d}"


def csdf() -> None:
    out = [
        "#H",
        "SOURCE='PSpice' VERSION='17.4.0' ",
        "TITLE='* rc step test' ",
        "SUBTITLE='' TIME='10:20:30' DATE='12/14/2026' TEMPERATURE='27.0' ",
        "ANALYSIS='Transient Analysis' SERIALNO='123456' ",
        "ALLVALUES='NO' COMPLEXVALUES='NO' NODES='4' ",
        "SWEEPVAR='Time' SWEEPMODE='VAR_STEP' ",
        "XBEGIN='0.0' XEND='5.000E-03' ",
        "FORMAT='0 VOLTSorAMPS;EFLOAT : NODEorBRANCH;NODE  ' ",
        "DGTLDATA='NO' ",
        "#N",
        "'V(IN)' 'V(OUT)' ",
        "'I(R_R1)' 'I(V_V1)' ",
    ]
    for k, t in enumerate(TIMES):
        vin, vout, ir = rc(t)
        out.append(f"#C {t:.8E} 4")
        pairs = [f"{e2(vin)}:1", f"{e2(vout)}:2", f"{e2(ir)}:3", f"{e2(-ir)}:4"]
        # wrapped differently from point to point, as the format allows
        if k % 3 == 0:
            out.append("  ".join(pairs))
        elif k % 3 == 1:
            out += ["  ".join(pairs[:3]), pairs[3]]
        else:
            out += [pairs[0], "  ".join(pairs[1:])]
    out.append("#;")
    (HERE / "pspice_rc.csd").write_text("\n".join(out) + "\n")


def csdf_stepped_hex() -> None:
    """Two blocks (R1 = 1k, 2k), 12 traces so the hex indices reach A..C, 0-based."""
    names = ["V(IN)", "V(OUT)", "I(R_R1)"] + [f"V(N{k})" for k in range(1, 10)]
    out = []
    for r in (1e3, 2e3):
        out += [
            "#H",
            "SOURCE='PSpice' VERSION='17.4.0' TITLE='* rc stepped' ",
            f"SUBTITLE='STEP PARAM R = {e2(r, 4)}' ANALYSIS='Transient Analysis' ",
            "ALLVALUES='NO' COMPLEXVALUES='NO' NODES='12' SWEEPVAR='Time' ",
            "#N",
            " ".join(f"'{n}'" for n in names[:6]),
            " ".join(f"'{n}'" for n in names[6:]),
        ]
        for t in TIMES:
            vin, vout, ir = rc(t, r)
            vals = [vin, vout, ir] + [k * 0.1 for k in range(1, 10)]
            pairs = [f"{e2(v)}:{j:x}" for j, v in enumerate(vals)]
            out.append(f"#C {t:.8E} 12")
            out += ["  ".join(pairs[:5]), "  ".join(pairs[5:9]), "  ".join(pairs[9:])]
        out.append("#;")
    (HERE / "pspice_stepped.csd").write_text("\n".join(out) + "\n")


BANNER = "**** 12/14/26 10:20:30 ******* PSpice 17.4.0 (Nov 2018) ******* ID# 0 ********"


def page(title: str) -> list[str]:
    return [
        "",
        BANNER,
        "",
        ' ** Profile: "SCHEMATIC1-tran"  [ C:\\rc\\rc-pspicefiles\\tran.sim ] ',
        "",
        "",
        f" ****     {title:<33}TEMPERATURE =   27.000 DEG C",
        "",
        "",
        "*" * 78,
        "",
        "",
    ]


def out_listing() -> None:
    lines = page("CIRCUIT DESCRIPTION")
    lines += [
        "",
        "",
        '** Creating circuit file "tran.cir"',
        "** WARNING: THIS AUTOMATICALLY GENERATED FILE MAY BE OVERWRITTEN",
        "",
        "*Libraries: ",
        '.lib "nom.lib"',
        "",
        "*Analysis directives: ",
        ".TRAN  0 5ms 0",
        ".PRINT TRAN V(OUT) V(IN)",
        ".PRINT TRAN I(R_R1)",
        ".PROBE64 V(alias(*)) I(alias(*))",
        '.INC "..\\SCHEMATIC1.net"',
        "",
        "**** INCLUDING SCHEMATIC1.net ****",
        "* source RC",
        "V_V1  IN 0 PULSE 0 1 0 1u 1u 1 2",
        "R_R1  IN OUT 1k TC=0,0",
        "C_C1  OUT 0 1u TC=0,0",
        "",
        "**** RESUMING tran.cir ****",
        ".END",
    ]
    lines += page("SMALL SIGNAL BIAS SOLUTION")
    lines += [
        " NODE   VOLTAGE     NODE   VOLTAGE     NODE   VOLTAGE     NODE   VOLTAGE",
        "",
        "",
        "(   IN)    0.0000  (  OUT)    0.0000                   ",
        "",
        "",
        "    VOLTAGE SOURCE CURRENTS",
        "    NAME         CURRENT",
        "",
        "    V_V1         0.000E+00",
        "",
        "    TOTAL POWER DISSIPATION   0.00E+00  WATTS",
    ]
    half = len(TIMES) // 2
    # first table, broken by a page header in the middle (the header row repeats)
    lines += page("TRANSIENT ANALYSIS")
    lines += ["", "  TIME        V(OUT)      V(IN)       ", ""]
    for k, t in enumerate(TIMES):
        if k == half:
            lines += page("TRANSIENT ANALYSIS") + ["", "  TIME        V(OUT)      V(IN)       ", ""]
        vin, vout, _ = rc(t)
        lines.append(f"  {t:.3E}   {vout:.3E}   {vin:.3E}")
    lines += page("TRANSIENT ANALYSIS")
    lines += ["", "  TIME        I(R_R1)     ", ""]
    for t in TIMES:
        lines.append(f"  {t:.3E}   {rc(t)[2]:.3E}")
    lines += ["", "          JOB CONCLUDED", ""]
    lines += page("JOB STATISTICS SUMMARY")
    lines += ["  Total job time (using Solver 1)   =         .02", ""]
    (HERE / "pspice_rc.out").write_bytes(("\r\n".join(lines) + "\r\n").encode("latin-1"))


def probe_exports() -> None:
    # tab separated text, quoted names, trailing blanks and tabs
    rows = ['"Time"\t"V(OUT)"\t"I(R_R1)"\t ']
    for t in TIMES:
        _, vout, ir = rc(t)
        rows.append(f"{e3(t, 12)}\t{e3(vout, 12)}\t{e3(ir, 12)}\t  ")
    (HERE / "probe_rc.txt").write_text("\n".join(rows) + "\n")
    # CSV with a UTF-8 BOM, CRLF, repeated Time columns, alias() names, blanks after commas
    rows = ["Time,V(alias(OUT)),Time, I(V_V1)"]
    for t in TIMES:
        _, vout, ir = rc(t)
        rows.append(f"{e3(t, 6)}, {e3(vout, 6)},{e3(t, 6)} ,{e3(-ir, 6)} ")
    (HERE / "probe_rc.csv").write_bytes(b"\xef\xbb\xbf" + ("\r\n".join(rows) + "\r\n").encode())


def ltspice_txt() -> None:
    rows = ["time\tV(out)\tI(R1)"]
    for run, r in enumerate((1e3, 2e3), start=1):
        rows.append(f"Step Information: R={r / 1e3:g}K  (Run: {run}/2)")
        for t in TIMES:
            _, vout, ir = rc(t, r)
            rows.append(f"{e3(t, 15)}\t{e3(vout, 6)}\t{e3(ir, 6)}")
    (HERE / "ltspice_rc_stepped.txt").write_text("\n".join(rows) + "\n")
    rows = ["time\tV(out)\tV(in)"]
    for t in TIMES:
        vin, vout, _ = rc(t)
        rows.append(f"{e3(t, 15)}\t{e3(vout, 6)}\t{e3(vin, 6)}")
    (HERE / "ltspice_rc.txt").write_text("\n".join(rows) + "\n")


def xyce() -> None:
    rows = [f"{'Index':<12}{'TIME':<16}{'V(OUT)':<16}{'I(V1)':<16}"]
    for k, t in enumerate(TIMES):
        _, vout, ir = rc(t)
        rows.append(f"{k:<12d}{t:<16.8e}{vout:<16.8e}{-ir:<16.8e}")
    rows.append("End of Xyce(TM) Simulation")
    (HERE / "xyce_rc.prn").write_text("\n".join(rows) + "\n")
    rows = ["TIME,V(OUT),I(V1)"]
    for t in TIMES:
        _, vout, ir = rc(t)
        rows.append(f"{t:.8e},{vout:.8e},{-ir:.8e}")
    (HERE / "xyce_rc.csv").write_text("\n".join(rows) + "\n")


def wrdata_plain() -> None:
    """wrdata without wr_singlescale/wr_vecnames: every vector with its own time column."""
    rows = []
    for t in TIMES:
        _, vout, ir = rc(t)
        rows.append(f" {t:.8e}  {vout:.8e}  {t:.8e}  {-ir:.8e} ")
    (HERE / "wrdata_plain.txt").write_text("\n".join(rows) + "\n")


def raw_multi_plot() -> None:
    """An ASCII rawfile with an operating point, then two transient plots with different
    variables: the reader takes the first transient plot."""

    def plot(name, names, rows):
        head = [
            "Title: rc multi",
            "Date: Mon Dec 14 10:20:30  2026",
            f"Plotname: {name}",
            "Flags: real",
            f"No. Variables: {len(names)}",
            f"No. Points: {len(rows)}",
            "Variables:",
        ]
        head += [f"\t{i}\t{n}\t{k}" for i, (n, k) in enumerate(names)]
        head.append("Values:")
        for i, row in enumerate(rows):
            head.append(f" {i}\t{row[0]:.15e}")
            head += [f"\t{v:.15e}" for v in row[1:]]
            head.append("")
        return head

    op = plot("Operating Point", [("v(in)", "voltage"), ("v(out)", "voltage")], [[0.0, 0.0]])
    t1 = plot(
        "Transient Analysis",
        [("time", "time"), ("v(out)", "voltage"), ("v1#branch", "current")],
        [[t, rc(t)[1], -rc(t)[2]] for t in TIMES],
    )
    t2 = plot(
        "Transient Analysis", [("time", "time"), ("v(in)", "voltage")], [[t, 1.0] for t in TIMES]
    )
    (HERE / "ngspice_multi.raw").write_text("\n".join(op + t1 + t2) + "\n")


if __name__ == "__main__":
    csdf()
    csdf_stepped_hex()
    out_listing()
    probe_exports()
    ltspice_txt()
    xyce()
    wrdata_plain()
    raw_multi_plot()
