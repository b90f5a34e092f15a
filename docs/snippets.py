"""The docs' shell and Python snippets, run: the test suite's collector and the docs script.

Every fenced block tagged ``sh`` or ``python`` in README.md and docs/*.md is code a reader
will paste, so tests/docs runs each file's blocks in order in a scratch directory that sees
copies of the repository's `netlists/` and `examples/` (outputs land in the scratch directory):
shell blocks with bash, `circsim` being this Python's circsim; Python blocks in one
namespace per file, as a reader's session would. A block the suite cannot run says so on
the line before its fence, with the reason:

    <!-- docs-test: skip: needs the rig on the network -->

`pip install …` and `pytest` in a shell line are CI's to run (.ci/run runs the README's
Quick start itself) and are left out; the rest of the line runs.

A number beside a Python expression, as a comment (`r.stats["steps"]   # 8239`), is the
expression's value in a real run: the suite checks it, and

    python docs/snippets.py --update

rewrites every such number from a run of the snippets (the numbers cannot drift: a change
that moves one fails the suite until this is run). What a block prints is shown, checked
and rewritten the same way: a plain fenced block right after it, marked

    <!-- docs-test: output -->

holds lines of the block's output (stdout and stderr of a shell block, stdout of a Python
block), in order, not necessarily all of them; `...` in a shown line stands for any text,
and every number in it must be the one printed. Prose beside a snippet quotes no number
of its run: the number goes in such a block, or beside an expression.

A number that a page repeats from another file (the README's speed figures, whose home is
benchmarks/RESULTS.md) is quoted, not copied: a Markdown table right after

    <!-- docs-test: quote benchmarks/RESULTS.md -->

holds rows of that file's tables, each the source's row with the same first cell, word for
word; the suite checks them and `--update` copies them again. This module runs code; it
does not judge waveforms.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHARED = ("netlists", "examples")  # what snippets read, seen from the scratch directory

_FENCE = re.compile(r"^```(\w*)\s*$")
_SKIP = re.compile(r"^<!--\s*docs-test:\s*skip:\s*(.+?)\s*-->\s*$")
_OUTPUT = re.compile(r"^<!--\s*docs-test:\s*output\s*-->\s*$")
_QUOTE = re.compile(r"^<!--\s*docs-test:\s*quote\s+(\S+)\s*-->\s*$")
# a number as a program prints it: 42, -0.67, 1.07e-08, 5.130e-06
_NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
# `expr   # 8239` or `expr  # 97.4`: a value shown beside its expression
_SHOWN = re.compile(r"^(?P<code>[^#\n]*\S)(?P<gap>\s+#\s*)(?P<value>-?\d+(?:\.\d+)?)\s*$")
_NOT_RUN = re.compile(r"^\s*(pip\s+install\b.*|pytest(\s.*)?|python\s+-m\s+pytest\b.*)$")


@dataclass
class Block:
    page: Path
    line: int  # of the first line of code (1-based)
    lang: str
    code: str
    skip: str | None
    output: str | None = None  # the shown output (docs-test: output), if any
    output_line: int = 0  # of its first line (1-based)

    @property
    def where(self) -> str:
        return f"{_name(self.page)}:{self.line}"


def _name(page: Path) -> str:
    return str(page.relative_to(ROOT)) if page.is_relative_to(ROOT) else str(page)


def blocks(page: Path, langs: tuple[str, ...] = ("sh", "python")) -> list[Block]:
    """The fenced blocks of `page` in the given languages, in order."""
    out: list[Block] = []
    lines = page.read_text(encoding="utf-8").splitlines()
    i, last = 0, None
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        lang, start = m.group(1), i + 1
        j = start
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        skip = _SKIP.match(lines[i - 1]) if i else None
        if i and _OUTPUT.match(lines[i - 1]):
            if lang or last is None or last.output is not None:
                raise ValueError(
                    f"{_name(page)}:{i}: docs-test: output marks a plain fenced block "
                    "after a shell or Python block"
                )
            last.output, last.output_line = "\n".join(lines[start:j]) + "\n", start + 1
        else:
            code = "\n".join(lines[start:j]) + "\n"
            last = Block(page, start + 1, lang, code, skip.group(1) if skip else None)
            if lang in langs:
                out.append(last)
        i = j + 1
    return out


def _shown_pattern(line: str) -> tuple[re.Pattern, list[str]]:
    """A shown output line as a pattern over a printed line (numbers captured, `...` any
    text, runs of spaces as printed), and the numbers it shows."""
    parts, numbers = [], []
    for k, piece in enumerate(line.rstrip().split("...")):
        if k:
            parts.append(".*?")
        last = 0
        for m in _NUMBER.finditer(piece):
            parts.append(re.escape(piece[last : m.start()]))
            parts.append(f"({_NUMBER.pattern})")
            numbers.append(m.group())
            last = m.end()
        parts.append(re.escape(piece[last:]))
    return re.compile("".join(parts) + r"\s*"), numbers


def check_output(block: Block, printed: str) -> list[tuple[int, str]]:
    """Compare the block's shown output with what it printed. Returns (line offset, the
    shown line with the printed numbers) for each shown line whose numbers differ; a shown
    line that matches no printed line (in order) is an AssertionError."""
    if block.output is None:
        return []
    lines, at, changed = printed.splitlines(), 0, []
    for k, shown in enumerate(block.output.splitlines()):
        if not shown.strip() or shown.strip() == "...":
            continue
        pattern, numbers = _shown_pattern(shown)
        for i in range(at, len(lines)):
            m = pattern.fullmatch(lines[i])
            if m:
                break
        else:
            raise AssertionError(
                f"{_name(block.page)}:{block.output_line + k}: the shown output line\n  "
                f"{shown}\nis not in what {block.where} printed (after the lines before "
                f"it):\n{printed[-3000:]}"
            )
        at = i + 1
        if list(m.groups()) != numbers:
            # the shown line's own text (its `...` kept), with the printed numbers
            changed.append((k, _with_numbers(shown, list(m.groups()))))
    return changed


def _with_numbers(line: str, numbers: list[str]) -> str:
    """`line` with its numbers, in order, replaced by `numbers`."""
    printed = iter(numbers)
    return _NUMBER.sub(lambda _: next(printed), line)


def _fail_drift(block: Block, changed: list[tuple[int, str]]) -> None:
    if changed:
        k, new = changed[0]
        raise AssertionError(
            f"{_name(block.page)}:{block.output_line + k}: shown\n  "
            f"{block.output.splitlines()[k]}\na run prints\n  {new}\n"
            "(python docs/snippets.py --update rewrites the docs' numbers)"
        )


@contextlib.contextmanager
def scratch():
    """A temporary working directory with copies of the repository's netlists and examples:
    copies, not links, so a block that `cd`s into them and writes output writes into the
    scratch directory (through links, z.csv and deck.*.csv landed in the repository)."""
    with tempfile.TemporaryDirectory(prefix="circsim-docs-") as tmp:
        for name in SHARED:
            shutil.copytree(ROOT / name, Path(tmp) / name)
        yield Path(tmp)


def shell_commands(code: str) -> str:
    """The block as bash runs it, without the install and test-suite commands."""
    kept = []
    for line in code.replace("\\\n", " ").splitlines():
        parts = [p for p in line.split("&&") if not _NOT_RUN.match(p)]
        if parts and any(p.strip() for p in parts):
            kept.append("&&".join(parts).strip())
    return "\n".join(kept) + "\n"


def run_shell(block: Block, cwd: Path, update: bool = False) -> list[tuple[int, str]]:
    """Run a shell block (`set -e`: the first failing command fails it) and check its shown
    output (`check_output`'s changes returned; unless `update`, a change fails)."""
    script = (
        "set -euo pipefail\n"
        f'circsim() {{ "{sys.executable}" -m circsim "$@"; }}\n' + shell_commands(block.code)
    )
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    env["COLUMNS"] = "100"  # argparse's and tqdm's widths: as on a reader's terminal
    done = subprocess.run(
        ["bash", "-c", script],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,  # in the order a reader sees them
        text=True,
        timeout=600,
    )
    if done.returncode:
        raise AssertionError(
            f"{block.where}: the shell block failed (exit {done.returncode})\n"
            f"{shell_commands(block.code)}\n--- output ---\n{done.stdout[-3000:]}"
        )
    changed = check_output(block, done.stdout)
    if not update:
        _fail_drift(block, changed)
    return changed


def _same(shown: str, value) -> bool:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return False
    if "." not in shown:
        return v == int(shown)
    digits = len(shown.split(".")[1])
    return round(v, digits) == float(shown)


def _format_like(shown: str, value) -> str:
    if "." not in shown:
        return str(int(round(float(value))))
    return f"{float(value):.{len(shown.split('.')[1])}f}"


def run_python(
    page_blocks: list[Block], cwd: Path, update: bool = False
) -> tuple[list[tuple[Block, int, str, float]], list[tuple[Block, list[tuple[int, str]]]]]:
    """Run a page's Python blocks in one namespace in `cwd`. Returns each shown number as
    (block, line offset, shown, value of its expression), and each block's shown-output
    changes (`check_output`); unless `update`, a shown number or output line the run does
    not give is an AssertionError."""
    try:
        import matplotlib

        matplotlib.use("Agg")
    except ImportError:  # pragma: no cover - the plot extra is in the test extra
        pass
    namespace: dict = {"__name__": "__docs__"}
    shown: list[tuple[Block, int, str, float]] = []
    outputs: list[tuple[Block, list[tuple[int, str]]]] = []
    old = Path.cwd()
    os.chdir(cwd)
    try:
        for block in (b for b in page_blocks if not b.skip):
            printed = io.StringIO()
            try:
                with contextlib.redirect_stdout(printed):
                    shown += _run_block(block, namespace)
            except Exception as exc:
                raise AssertionError(f"{block.where}: the Python block failed: {exc!r}") from exc
            outputs.append((block, check_output(block, printed.getvalue())))
            if not update:
                _fail_drift(block, outputs[-1][1])
    finally:
        os.chdir(old)
    for block, k, text, value in shown:
        if not update and not _same(text, value):
            raise AssertionError(
                f"{_name(block.page)}:{block.line + k}: shown {text} beside "
                f"`{_SHOWN.match(block.code.splitlines()[k]).group('code').strip()}`, a run "
                f"gives {value} (python docs/snippets.py --update rewrites the docs' numbers)"
            )
    return shown, outputs


def _run_block(block: Block, namespace: dict) -> list[tuple[Block, int, str, float]]:
    """Execute the block; each unindented `expr  # number` line is evaluated where it
    stands (after the lines before it) and its value returned beside the number shown."""
    lines = block.code.splitlines()
    out, start = [], 0
    for k, line in enumerate(lines):
        m = _SHOWN.match(line)
        if not m or line[:1].isspace():
            continue
        exec(compile("\n".join(lines[start:k]) + "\n", block.where, "exec"), namespace)
        value = eval(compile(m.group("code").strip(), block.where, "eval"), namespace)
        out.append((block, k, m.group("value"), value))
        start = k + 1
    exec(compile("\n".join(lines[start:]) + "\n", block.where, "exec"), namespace)
    return out


@dataclass
class Quote:
    """A quoted table: its rows as shown, from `line` on (1-based), and their source."""

    page: Path
    line: int
    source: Path
    rows: list[str]

    @property
    def where(self) -> str:
        return f"{_name(self.page)}:{self.line}"


def quotes(page: Path) -> list[Quote]:
    """The `docs-test: quote FILE` tables of a page."""
    lines = page.read_text(encoding="utf-8").splitlines()
    out = []
    for i, line in enumerate(lines):
        m = _QUOTE.match(line)
        if not m:
            continue
        rows, k = [], i + 1
        while k < len(lines) and lines[k].startswith("|"):
            rows.append(lines[k])
            k += 1
        if not rows:
            raise ValueError(f"{_name(page)}:{i + 1}: a quote marker needs a table after it")
        out.append(Quote(page, i + 2, ROOT / m.group(1), rows))
    return out


def _first_cell(row: str) -> str:
    return row.strip().strip("|").split("|", 1)[0].strip()


def quote_changes(q: Quote) -> list[tuple[int, str]]:
    """(row index, the source's row) for each shown row that differs from its source; a
    row whose first cell the source has not exactly once is an error."""
    if not q.source.is_file():
        raise ValueError(f"{q.where}: quotes {q.source}, which does not exist")
    source = [ln for ln in q.source.read_text(encoding="utf-8").splitlines() if ln.startswith("|")]
    changes = []
    for k, row in enumerate(q.rows):
        if set(row) <= set("|-: "):
            continue  # the header's separator
        key = _first_cell(row)
        found = [ln for ln in source if _first_cell(ln) == key]
        if len(found) != 1:
            raise ValueError(
                f"{q.where}: row {k + 1} ({key!r}) is in {_name(q.source)}'s tables "
                f"{len(found)} times; a quoted row must be there once"
            )
        if found[0] != row:
            changes.append((k, found[0]))
    return changes


def update_page(page: Path, run: bool = True) -> int:
    """Rewrite the shown numbers and output lines of `page` from a run (not with `run`
    false) and its quoted rows from their sources; returns how many lines changed."""
    python = [b for b in blocks(page, ("python",)) if not b.skip]
    shell = [b for b in blocks(page, ("sh",)) if not b.skip]
    results, outputs = [], []
    if not run:  # the quoted rows alone (seconds, not the snippets' minutes)
        python, shell = [], []
    if python:
        with scratch() as cwd:
            results, outputs = run_python(python, cwd, update=True)
    if any(b.output is not None for b in shell):
        with scratch() as cwd:
            outputs += [(b, run_shell(b, cwd, update=True)) for b in shell]
    lines = page.read_text(encoding="utf-8").splitlines(keepends=True)
    changed = 0
    for q in quotes(page):
        for k, new in quote_changes(q):
            lines[q.line - 1 + k] = new + "\n"
            changed += 1
    for block, k, shown, actual in results:
        i = block.line - 1 + k
        m = _SHOWN.match(lines[i].rstrip("\n"))
        new = _format_like(shown, actual)
        if m and new != shown:
            lines[i] = f"{m.group('code')}{m.group('gap')}{new}\n"
            changed += 1
    for block, changes in outputs:
        for k, new in changes:
            lines[block.output_line - 1 + k] = new + "\n"
            changed += 1
    if changed:
        page.write_text("".join(lines), encoding="utf-8")
    return changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--update", action="store_true", help="rewrite the shown numbers")
    ap.add_argument(
        "--quotes-only", action="store_true", help="with --update: only the quoted rows"
    )
    ap.add_argument("pages", nargs="*", type=Path, help="default: README.md and docs/*.md")
    args = ap.parse_args(argv)
    pages = [p.resolve() for p in args.pages] or PAGES
    if not args.update:
        ap.error("run the snippets with pytest tests/docs; this script only --update's")
    for page in pages:
        n = update_page(page, run=not args.quotes_only)
        print(f"{_name(page)}: {n} number(s) rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
