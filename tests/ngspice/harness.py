"""The ngspice cross-check harness: run one deck through ngspice (tight) and circsim (default).

A case is a folder `tests/ngspice/cases/<case>/` holding `case.cir`, the deck circsim reads,
whose header comments say its purpose, the expected behaviour, the oracle and the
per-signal tolerances:

    * compare: V(out) nrms=3e-3 max=8e-2      one line per judged signal
    * ngspice-translate: limit pwr table      named rewrites for ngspice (see TRANSLATIONS)
    * ngspice-tmax: 2u                        TMAX of the tight reference run
    * kernel-only: why                        the Python engine refuses it (checked)

The harness hands ngspice a translated copy of the deck with tight tolerances
(`TIGHT_OPTIONS`), a small TMAX and a `.control` block that writes the judged signals to a
binary rawfile (float64; much faster to write and read than `wrdata` text), reads it back
with `circsim.results.readers.read`, runs circsim at its default tolerances through
`circsim.api.simulate` (or the `circsim run` CLI), and judges each signal with
`circsim.compare.compare` on the reference's grid: RMS error and largest error, both
divided by the reference signal's range. It writes nothing outside a pytest tmp_path: the
oracle is recomputed in every run.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from circsim.compare import compare
from circsim.results.readers import read
from circsim.results.waveforms import Result

CASES = Path(__file__).parent / "cases"

# The oracle must be the exact answer of the deck, so ngspice runs far tighter than circsim.
TIGHT_OPTIONS = ".options reltol=1e-6 abstol=1e-15 vntol=1e-9 chgtol=1e-16 itl4=100"

DEFAULT_NRMS = 3e-3
DEFAULT_MAX = 8e-2


def require_ngspice() -> str:
    exe = shutil.which("ngspice")
    if exe is None:
        pytest.skip(
            "ngspice not on PATH: the ngspice cross-checks are skipped (.ci/run installs it)"
        )
    return exe


# ---- deck translations (circsim's PSPICE dialect -> what ngspice 39 computes the same) ----


def _call_at(text: str, func: str, pos: int):
    """(start, end, args) of the first call `func(...)` at or after `pos` (case-insensitive),
    nested parentheses respected, args split on top-level commas; None when there is none."""
    m = re.compile(rf"\b{func}\s*\(", re.IGNORECASE).search(text, pos)
    if not m:
        return None
    depth, i, args, start_arg = 1, m.end(), [], m.end()
    while depth:
        ch = text[i]
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif ch == "," and depth == 1:
            args.append(text[start_arg:i])
            start_arg = i + 1
        i += 1
    args.append(text[start_arg : i - 1])
    return m.start(), i, args


def _rewrite_calls(text: str, func: str, build) -> str:
    """Replace every call of `func` (arguments rewritten first) by `build(args)`, scanning
    left to right once so that a replacement that calls `func` itself is not revisited."""
    pos = 0
    while (found := _call_at(text, func, pos)) is not None:
        s, e, args = found
        new = build([_rewrite_calls(a, func, build) for a in args])
        text = text[:s] + new + text[e:]
        pos = s + len(new)
    return text


def _limit(text: str) -> str:
    # ngspice 39 evaluates limit() to 0 silently; PSPICE clamps x to [lo, hi].
    return _rewrite_calls(text, "limit", lambda a: f"min(max({a[0]},{a[1]}),{a[2]})")


def _pwr(text: str) -> str:
    # PSPICE pwr(x,y) = |x|**y; ngspice's B-source pwr is sign-preserving.
    return _rewrite_calls(text, "pwr", lambda a: f"pwr(abs({a[0]}),{a[1]})")


_TABLE = re.compile(
    r"^(?P<name>E\S*)\s+(?P<p>\S+)\s+(?P<n>\S+)\s+TABLE\s*\{(?P<expr>.*)\}\s*=?\s*(?P<pts>.*)$",
    re.IGNORECASE,
)


def _table(text: str) -> str:
    """`E n+ n- TABLE {x} = (x1,y1) ...` -> `B n+ n- V=pwl(min(max(x,x1),xn), x1,y1, ...)`:
    ngspice turns an E TABLE into an XSPICE pwl with rounded corners (and trtol=1 for the
    whole deck); the B-source pwl() interpolates linearly but extrapolates beyond the end
    points, so the argument is clamped to hold the end values, as PSPICE's TABLE does."""
    out = []
    for line in text.splitlines():
        m = _TABLE.match(line.strip())
        if m:
            pts = re.findall(r"\(\s*([^,()]+?)\s*,\s*([^,()]+?)\s*\)", m["pts"])
            flat = ", ".join(f"{x},{y}" for x, y in pts)
            arg = f"min(max({m['expr']},{pts[0][0]}),{pts[-1][0]})"
            line = f"B{m['name']} {m['p']} {m['n']} V=pwl({arg}, {flat})"
        out.append(line)
    return "\n".join(out)


def _tran0(text: str) -> str:
    # ngspice refuses a zero print step.
    def fix(m):
        parts = m.group(0).split()
        if float(_num(parts[1])) == 0:
            parts[1] = f"{_num(parts[2]) / 1000:g}"
        return " ".join(parts)

    return re.sub(r"(?im)^\.tran\s+.*$", fix, text)


def _tc(text: str) -> str:
    # ngspice refuses Capture's `TC=0,0` on resistors.
    return re.sub(r"(?i)\s+TC\s*=\s*[-+0-9.eE]+(\s*,\s*[-+0-9.eE]+)?", "", text)


_DMODEL = re.compile(r"^\.model\s+(?P<name>\S+)\s+d\s*\((?P<params>.*)\)\s*$", re.IGNORECASE)


def _ideal_diode(text: str) -> str:
    """Diodes of an ideal (RON/ROFF/VFWD) model -> XSPICE `A` elements of a `sidiode`
    model with the same parameters: ngspice's piecewise-linear diode (LTspice's names),
    the closest ngspice has to circsim's event-located ideal diode."""
    lines = text.splitlines()
    ideal = set()
    for k, line in enumerate(lines):
        m = _DMODEL.match(line.strip())
        if m and re.search(r"\b(ron|roff|vfwd)\s*=", m["params"], re.IGNORECASE):
            ideal.add(m["name"].lower())
            lines[k] = f".model {m['name']} sidiode({m['params']})"
    for k, line in enumerate(lines):
        parts = line.split()
        if len(parts) >= 4 and parts[0][0] in "dD" and parts[3].lower() in ideal:
            lines[k] = " ".join(["A" + parts[0], *parts[1:]])
    return "\n".join(lines)


_CEXPR = re.compile(
    r"^(?P<name>C\S*)\s+(?P<p>\S+)\s+(?P<n>\S+)\s+C\s*=\s*\{(?P<expr>.*)\}\s*$",
    re.IGNORECASE,
)


def _tvcap(text: str) -> str:
    """`C n+ n- C={expr}` -> `C n+ n- Q={(expr)*V(n+,n-)}`: circsim's time-varying C is
    charge based; ngspice's C= form is i = C*dv/dt, its Q= form is charge based."""
    out = []
    for line in text.splitlines():
        m = _CEXPR.match(line.strip())
        if m:
            v = f"V({m['p']})" if m["n"] == "0" else f"V({m['p']},{m['n']})"
            line = f"{m['name']} {m['p']} {m['n']} Q={{({m['expr']})*{v}}}"
        out.append(line)
    return "\n".join(out)


_PARASITIC = re.compile(r"\s+(rser|lser|rpar|cpar)\s*=\s*(\S+)", re.IGNORECASE)


def _parasitics(text: str) -> str:
    """LTspice's `Rser= Lser= Rpar= Cpar=` on L and C cards (ngspice refuses them) ->
    the equivalent circuit written out: the element, then Rser, then Lser in series to
    n- through nodes `<name>_s1`, `<name>_s2`; Rpar and Cpar across n+ n-."""
    lines = text.splitlines()
    out = lines[:1]  # the title
    for line in lines[1:]:
        found = dict((k.lower(), v) for k, v in _PARASITIC.findall(line))
        if not found or line.strip()[:1].lower() not in ("l", "c"):
            out.append(line)
            continue
        name, p, n, *rest = _PARASITIC.sub("", line).split()
        series = [(k, found[k]) for k in ("rser", "lser") if k in found and _num(found[k]) != 0]
        ends = [f"{name}_s{i + 1}" for i in range(len(series))] + [n]
        out.append(" ".join([name, p, ends[0], *rest]))
        for i, (k, v) in enumerate(series):
            out.append(f"{k[0]}{k}_{name} {ends[i]} {ends[i + 1]} {v}")
        if "rpar" in found:
            out.append(f"rpar_{name} {p} {n} {found['rpar']}")
        if "cpar" in found and _num(found["cpar"]) != 0:
            out.append(f"cpar_{name} {p} {n} {found['cpar']}")
    return "\n".join(out)


TRANSLATIONS = {
    "parasitics": _parasitics,
    "tvcap": _tvcap,
    "limit": _limit,
    "pwr": _pwr,
    "table": _table,
    "tran0": _tran0,
    "tc": _tc,
    "ideal-diode": _ideal_diode,
}


def _num(s: str) -> float:
    from circsim.numbers import parse_number

    return float(parse_number(s))


# ---- the case files ----------------------------------------------------------------------


@dataclass
class Case:
    name: str
    path: Path
    text: str
    tolerances: dict[str, tuple[float, float]] = field(default_factory=dict)
    translations: list[str] = field(default_factory=list)
    tmax: float | None = None
    kernel_only: str = ""  # why only the kernel runs the deck (the reference refuses it)

    @property
    def signals(self) -> list[str]:
        return list(self.tolerances)


_COMPARE = re.compile(
    r"^\*\s*compare:\s*(?P<sig>\S+)(?:\s+nrms=(?P<nrms>\S+))?(?:\s+max=(?P<max>\S+))?",
    re.IGNORECASE,
)


def parse_header(name: str, path: Path, text: str) -> Case:
    case = Case(name, path, text)
    for line in text.splitlines():
        s = line.strip()
        m = _COMPARE.match(s)
        if m:
            case.tolerances[m["sig"]] = (
                float(m["nrms"] or DEFAULT_NRMS),
                float(m["max"] or DEFAULT_MAX),
            )
            continue
        low = s.lower()
        if low.startswith("* ngspice-translate:"):
            words = s.split(":", 1)[1].replace(",", " ").split()
            case.translations = [w.lower() for w in words if w.lower() != "none"]
            unknown = set(case.translations) - set(TRANSLATIONS)
            assert not unknown, f"{path}: unknown translation(s) {unknown}"
        elif low.startswith("* ngspice-tmax:"):
            case.tmax = _num(s.split(":", 1)[1].strip())
        elif low.startswith("* kernel-only:"):
            case.kernel_only = s.split(":", 1)[1].strip()
    assert case.tolerances, f"{path}: no '* compare:' lines"
    return case


def case_names() -> list[str]:
    return sorted(p.name for p in CASES.iterdir() if (p / "case.cir").is_file())


def load_case(name: str) -> Case:
    path = CASES / name / "case.cir"
    return parse_header(name, path, path.read_text())


def tran_start(text: str) -> float:
    """TSTART of the deck's .TRAN card (0 when absent)."""
    m = re.search(r"(?im)^\.tran\s+(.*)$", text)
    nums = [p for p in m.group(1).split() if p.lower() not in ("uic", "skipbp")] if m else []
    return _num(nums[2]) if len(nums) > 2 else 0.0


# ---- running both simulators -------------------------------------------------------------


def _ng_signal(name: str) -> str:
    """circsim's `I(V1)` is the current into V1's + terminal: ngspice's i(v1) too."""
    return name.lower()


OUT_TOKEN = "@@OUT@@"  # where run_ngspice puts the rawfile's path


def ngspice_deck(text: str, signals: list[str], translations=(), tmax=None) -> str:
    """The deck handed to ngspice: translated, tight options, TMAX, a .control block."""
    for t in translations:
        text = TRANSLATIONS[t](text)
    lines = text.splitlines()
    body = []
    for line in lines:
        low = line.strip().lower()
        if low.split()[:1] == [".end"]:  # not .ends/.endif/.endc
            break
        if low.startswith(".options") and "capmode" in low:
            continue  # a circsim-only option
        if low.startswith(".tran") and tmax is not None:
            parts = line.split()
            nums = [p for p in parts[1:] if p.lower() not in ("uic", "skipbp")]
            flags = [p for p in parts[1:] if p.lower() in ("uic", "skipbp")]
            tstart = nums[2] if len(nums) > 2 else "0"
            line = " ".join([".tran", nums[0], nums[1], tstart, f"{tmax:g}", *flags])
        body.append(line)
    vecs = " ".join(_ng_signal(s) for s in signals)
    body += [
        TIGHT_OPTIONS,
        ".control",
        "set filetype=binary",
        "run",
        f"write {OUT_TOKEN} {vecs}",
        ".endc",
        ".end",
    ]
    return "\n".join(body) + "\n"


_INCLUDE = re.compile(r'^(\.include\s+)"([^"]+)"', re.IGNORECASE | re.MULTILINE)
_RANGE_CARD = re.compile(r"^\.range\b.*\n(?:\+.*\n)*", re.IGNORECASE | re.MULTILINE)


def _without_ranges(deck: str, workdir: Path) -> str:
    """The deck with circsim's `.RANGE` cards left out, in it and in the files it includes
    (copies in `workdir`): ngspice stops at a dot card it does not know (docs/language.md)."""

    def copy(m: re.Match) -> str:
        src = Path(m.group(2))
        text = src.read_text() if src.is_file() else ""
        if not _RANGE_CARD.search(text):
            return m.group(0)
        dst = workdir / f"norange_{src.name}"
        dst.write_text(_RANGE_CARD.sub("", text))
        return f'{m.group(1)}"{dst}"'

    return _RANGE_CARD.sub("", _INCLUDE.sub(copy, deck if deck.endswith("\n") else deck + "\n"))


def run_ngspice(deck: str, workdir: Path, name: str = "ref") -> Result:
    exe = require_ngspice()
    out = workdir / f"{name}.raw"
    deck_text = _without_ranges(deck.replace(OUT_TOKEN, str(out)), workdir)
    cir = workdir / f"{name}_ngspice.cir"
    cir.write_text(deck_text)
    proc = subprocess.run(
        [exe, "-b", str(cir)], capture_output=True, text=True, timeout=120, cwd=workdir
    )
    if not out.exists():
        raise AssertionError(
            f"ngspice wrote no output for {cir}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        )
    log = (proc.stdout + proc.stderr).splitlines()
    bad = [
        ln for ln in log if any(w in ln.lower() for w in ("error", "timestep too small", "aborted"))
    ]
    assert not bad, f"the ngspice oracle failed on {cir}:\n" + "\n".join(bad[:20])
    return read(out)


def run_circsim(source: Path | str, via: str = "api", workdir: Path | None = None) -> Result:
    """circsim at its default tolerances, through the Python API or the `circsim run` CLI."""
    if via == "api":
        from circsim.api import simulate

        return simulate(source)
    assert workdir is not None
    out = workdir / "circsim.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "circsim.cli", "run", str(source), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, f"circsim run failed ({proc.returncode}):\n{proc.stderr}"
    return read(out)


# ---- judging -----------------------------------------------------------------------------


@dataclass
class Score:
    signal: str
    nrms: float
    max_rel: float
    t_worst: float
    nrms_tol: float
    max_tol: float

    @property
    def ok(self) -> bool:
        return self.nrms <= self.nrms_tol and self.max_rel <= self.max_tol

    def __str__(self) -> str:
        return (
            f"{self.signal:<14} nrms {self.nrms:9.3g} (<= {self.nrms_tol:g})  "
            f"max {self.max_rel:9.3g} (<= {self.max_tol:g}) at t={self.t_worst:.6g} s"
            f"  {'ok' if self.ok else 'FAIL'}"
        )


def score(
    reference: Result,
    candidate: Result,
    tolerances: dict[str, tuple[float, float]],
    window: tuple[float | None, float | None] | None = None,
) -> list[Score]:
    """Per-signal RMS and max error over the reference's range, on the reference's grid."""
    rep = compare(reference, candidate, signals=list(tolerances), window=window)
    by_key = {s.name.lower(): s for s in rep.signals}
    out = []
    for sig, (nt, mt) in tolerances.items():
        s = by_key[reference.key(sig).lower()]
        # a flat reference would pass any candidate that is flat too: judge only what moves
        assert s.ref_range > 1e-12, f"reference {sig} is flat: judging it tests nothing"
        rng = s.ref_range
        out.append(Score(sig, s.nrms, s.max_abs / rng, s.t_max, nt, mt))
    return out


def assert_scores(scores: list[Score], label: str) -> None:
    table = "\n".join(str(s) for s in scores)
    print(f"\n[{label}]\n{table}")
    bad = [s for s in scores if not s.ok]
    if bad:
        worst = max(bad, key=lambda s: max(s.nrms / s.nrms_tol, s.max_rel / s.max_tol))
        raise AssertionError(
            f"{label}: {len(bad)} signal(s) off; worst {worst.signal} near t={worst.t_worst:.6g}"
            f" s\n{table}"
        )
