"""`circsim report RECORDING|RESULT -o report.html [--netlist MODEL.cir] [--map MAP] [--pdf]`.

Wiring only: reads the input with `circsim.results.readers.read` (a `--record` TDMS
recording or any result file), finds its netlist and map (the flags, else the paths the
recording names), elaborates the netlist for its parameters and `* circsim: role` lines,
loads the map, hashes the files, and hands all of it to `circsim.report`, which assembles
and renders the page; then writes the HTML and, with `--pdf`, prints it to a PDF through a
headless Chromium (`--print-to-pdf`), failing loudly when there is none. Errors are
`CircsimError`s for cli.py to print.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from circsim.commands.check import add_param_flag
from circsim.errors import CircsimError, UsageError

# Headless browsers that print HTML to PDF, in order of preference; CIRCSIM_BROWSER names
# another executable.
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")
PDF_TIMEOUT_S = 120


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="a recording (--record FILE.tdms) or a result file")
    parser.add_argument("-o", "--output", required=True, metavar="REPORT.html", help="HTML file")
    parser.add_argument(
        "--netlist",
        metavar="MODEL.cir",
        help="the netlist of the run (default: the one the recording names): its parameters "
        "and `* circsim: role` lines",
    )
    parser.add_argument(
        "--map", metavar="MAP.toml", help="the output node map (default: the recording's)"
    )
    parser.add_argument(
        "--pair",
        action="append",
        default=[],
        metavar="MEASURED=MODEL",
        help="a measured signal and the model signal it measures, e.g. p_meas=V(ao) "
        "(repeatable; over the map's `measures` keys): overlaid, compared, and the model's "
        "hemodynamic roles measured",
    )
    parser.add_argument(
        "--role",
        action="append",
        default=[],
        metavar="ROLE=SIGNAL",
        help="a hemodynamic role of a model signal, e.g. aortic_pressure=V(ao) (repeatable; "
        "over the netlist's `* circsim: role` lines)",
    )
    parser.add_argument("--beats", type=int, metavar="N", help="analyse the last N complete beats")
    parser.add_argument("--title", help="the report's title (default: the result's)")
    parser.add_argument(
        "--pdf",
        action="store_true",
        help="also print the report to a PDF beside it (REPORT.pdf), with headless Chromium",
    )
    add_param_flag(
        parser, "a .PARAM value the result was run with (repeatable; not for a recording)"
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no 'wrote ...' lines")


def _pairs(items: list[str], option: str, form: str) -> dict[str, str]:
    out = {}
    for it in items:
        a, sep, b = it.partition("=")
        if not sep or not a.strip() or not b.strip():
            raise UsageError(f"{option} wants {form}, not {it!r}")
        out[a.strip()] = b.strip()
    return out


def _netlist(path: str, overrides: dict[str, float]):
    from circsim.elaborate import load
    from circsim.hemo import roles_from_annotations

    circuit = load(path, overrides or None)
    return circuit, roles_from_annotations(circuit.annotations, path)


def gather(args: argparse.Namespace):
    """The `circsim.report.ReportInput` of the command line (all the reading happens here)."""
    from circsim.commands.check import parse_overrides
    from circsim.commands.hemo import is_netlist
    from circsim.hemo import ROLES
    from circsim.report import FileInfo, ReportInput
    from circsim.results.readers import read
    from circsim.rig.recording import file_sha256, locate

    src = Path(args.input)
    if not src.is_file():
        raise UsageError(f"no such file: {args.input}")
    if is_netlist(src):
        raise UsageError(
            f"{args.input} is a netlist: report on its run instead "
            f"(circsim run {args.input} -o run.csv, then circsim report run.csv --netlist ...)"
        )
    if args.beats is not None and args.beats < 1:
        raise UsageError(f"--beats must be at least 1, got {args.beats}")
    result = read(src)
    rec = (result.meta or {}).get("recording")
    overrides = parse_overrides(args.param)
    if overrides and rec is not None:
        raise UsageError("--param: a recording holds the parameters its session ran with")
    inp = ReportInput(
        result=result,
        source=args.input,
        source_sha256=file_sha256(str(src)),
        pairs=_pairs(args.pair, "--pair", "MEASURED=MODEL"),
        beats=args.beats,
        title=args.title,
        overrides=overrides,
    )
    base = src.resolve().parent
    rec = rec or {}

    netlist = args.netlist or locate(rec.get("netlist", ""), base)
    if args.netlist and not Path(args.netlist).is_file():
        raise UsageError(f"no such file: {args.netlist}")
    if rec.get("netlist") and netlist is None:
        inp.notes.append(f"the recording's netlist {rec['netlist']} is not found: --netlist")
    roles: dict[str, str] = {}
    if netlist:
        inp.netlist = FileInfo(netlist, str(rec.get("netlist_sha256", "")), file_sha256(netlist))
        try:
            circuit, roles = _netlist(netlist, overrides)
        except CircsimError as exc:
            if args.netlist:  # asked for: its error is the answer
                raise
            inp.notes.append(f"the recording's netlist does not load now: {exc.message}")
        else:
            inp.netlist.title = circuit.title
            inp.params = dict(circuit.params)
            # the netlist's units (cardio: mmHg, mL/s, mL) for the plots' axes
            result.meta["annotations"] = list(circuit.annotations)
    for role, sig in _pairs(args.role, "--role", "ROLE=SIGNAL").items():
        if role.lower() not in ROLES:
            raise UsageError(f"--role: unknown role {role!r}; known: {', '.join(ROLES)}")
        roles[role.lower()] = sig
    inp.roles = roles

    map_path = args.map or locate(rec.get("map", ""), base)
    if args.map and not Path(args.map).is_file():
        raise UsageError(f"no such file: {args.map}")
    if rec.get("map") and map_path is None:
        inp.notes.append(f"the recording's map {rec['map']} is not found: --map")
    if map_path:
        from circsim.rig.nodemap import load_map

        inp.map = FileInfo(map_path, str(rec.get("map_sha256", "")), file_sha256(map_path))
        try:
            inp.nodemap = load_map(map_path)
        except CircsimError as exc:
            if args.map:
                raise
            inp.notes.append(f"the recording's map does not load now: {exc.message}")
        else:
            inp.map.title = inp.nodemap.title
    if inp.nodemap is not None:  # the map's `measures` keys pair too; --pair overrides them
        for meas, model in inp.nodemap.pairs().items():
            if meas in inp.pairs:
                continue
            if meas in result and model in result:
                inp.pairs[meas] = model
            else:
                inp.notes.append(
                    f"the map's input {meas} measures {model}, which {args.input} does not hold"
                )
    for meas, model in inp.pairs.items():
        for name in (meas, model):
            if name not in result:
                raise UsageError(
                    f"--pair {meas}={model}: no signal {name!r} in {args.input}; it has: "
                    + ", ".join(result.names)
                )
    return inp


def find_browser() -> str | None:
    """A headless-capable Chromium/Chrome executable, or None."""
    env = os.environ.get("CIRCSIM_BROWSER")
    if env:
        return shutil.which(env)
    for name in BROWSERS:
        found = shutil.which(name)
        if found:
            return found
    return None


def remove_profile(profile: str) -> None:
    """Remove a chromium profile directory. Its helper processes (GPU, crashpad, the
    zygote) can still be writing into it for a moment after the browser process exited,
    and then a single rmtree finds a directory not empty (seen in CI, 2026-12-18): retry for
    up to 5 s, then leave what is left in the temporary directory (a PDF already written is
    no failure of the command)."""
    for _ in range(50):
        try:
            shutil.rmtree(profile)
            return
        except FileNotFoundError:
            return
        except OSError:
            time.sleep(0.1)
    shutil.rmtree(profile, ignore_errors=True)


def html_to_pdf(html_path: Path, pdf_path: Path) -> None:
    """Print an HTML file to PDF with headless Chromium; a CircsimError if it cannot."""
    browser = find_browser()
    if browser is None:
        raise UsageError(
            "--pdf needs a converter: a headless Chromium or Chrome (e.g. apt-get install "
            f"chromium); none of {', '.join(BROWSERS)} is on PATH (CIRCSIM_BROWSER names another)"
        )
    profile = tempfile.mkdtemp(prefix="circsim-pdf-")
    try:
        cmd = [
            browser,
            "--headless",
            "--disable-gpu",
            f"--user-data-dir={profile}",
            "--no-pdf-header-footer",
            f"--print-to-pdf={pdf_path}",
            html_path.resolve().as_uri(),
        ]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            cmd.insert(1, "--no-sandbox")  # Chromium refuses to run as root with its sandbox
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=PDF_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            raise CircsimError(f"--pdf: {browser} did not finish in {PDF_TIMEOUT_S} s") from None
        except OSError as exc:
            raise CircsimError(f"--pdf: cannot run {browser}: {exc.strerror or exc}") from None
    finally:
        remove_profile(profile)
    try:
        head = pdf_path.read_bytes()[:5]
    except OSError:
        head = b""
    if proc.returncode != 0 or head != b"%PDF-":
        tail = (proc.stderr or "").strip().splitlines()[-3:]
        raise CircsimError(
            f"--pdf: {browser} wrote no PDF (exit status {proc.returncode})"
            + (": " + " / ".join(tail) if tail else "")
        )


def run(args: argparse.Namespace) -> int:
    from circsim.report import build, render

    out = Path(args.output)
    if out.resolve() == Path(args.input).resolve():
        raise UsageError(f"-o {args.output} is the input: choose another file")
    inp = gather(args)
    page = render(build(inp))
    try:
        out.write_text(page, encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    if not args.quiet:
        sys.stderr.write(f"report: wrote {out.resolve()} ({len(page) // 1024} kB)\n")
    if args.pdf:
        pdf = out.with_suffix(".pdf")
        html_to_pdf(out, pdf)
        if not args.quiet:
            sys.stderr.write(f"report: wrote {pdf.resolve()}\n")
    return 0
