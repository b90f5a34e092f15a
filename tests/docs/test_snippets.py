"""Every shell and Python snippet of README.md and docs/*.md runs (docs/snippets.py says
how: a scratch directory, one namespace per page, `<!-- docs-test: skip: why -->` for the
few that cannot run here), and every number shown beside a Python expression is what a run
gives, and every shown output (`<!-- docs-test: output -->`) is what the block prints. One
test per page and language: a page's blocks build on each other."""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("snippets", ROOT / "docs" / "snippets.py")
snippets = importlib.util.module_from_spec(_spec)
sys.modules["snippets"] = snippets  # dataclasses look their module up
_spec.loader.exec_module(snippets)

CASES = [
    (page, lang)
    for page in snippets.PAGES
    for lang in ("sh", "python")
    if snippets.blocks(page, (lang,))
]


@pytest.mark.parametrize(
    "page, lang", CASES, ids=[f"{p.relative_to(ROOT)}-{lang}" for p, lang in CASES]
)
def test_page_snippets_run(page, lang):
    page_blocks = snippets.blocks(page, (lang,))
    runnable = [b for b in page_blocks if not b.skip]
    if not runnable:
        pytest.skip("; ".join(f"{b.where}: {b.skip}" for b in page_blocks))
    with snippets.scratch() as cwd:
        if lang == "python":
            snippets.run_python(runnable, cwd)
        else:
            for block in runnable:
                snippets.run_shell(block, cwd)


def test_the_collector_sees_the_pages_and_reads_skip_reasons(tmp_path):
    assert ROOT / "README.md" in snippets.PAGES
    page = tmp_path / "p.md"
    page.write_text(
        "text\n<!-- docs-test: skip: needs the rig -->\n```sh\ncircsim stream x\n```\n"
        "```python\nx = 2 + 3\nx   # 5\n```\n```spice\nR1 a 0 1\n```\n"
    )
    sh, py = snippets.blocks(page)
    assert (sh.lang, sh.skip, sh.line) == ("sh", "needs the rig", 4)
    assert py.skip is None and py.code == "x = 2 + 3\nx   # 5\n"
    assert snippets.shell_commands("pip install -e . && circsim run a.cir\npytest\n") == (
        "circsim run a.cir\n"
    )
    shown = snippets._run_block(py, {})
    assert [(k, text, value) for _, k, text, value in shown] == [(1, "5", 5)]
    wrong = snippets.Block(ROOT / "README.md", 1, "python", "y = 4\ny  # 5\n", None)
    with pytest.raises(AssertionError, match="shown 5 beside `y`, a run gives 4"):
        snippets.run_python([wrong], tmp_path)


def test_a_shown_output_is_what_the_block_prints(tmp_path):
    page = tmp_path / "p.md"
    page.write_text(
        "```sh\necho 'tran: 8 s in 8239 steps, 0.27 s'; echo noise\necho 'CO  5.232  L/min'\n"
        "```\n\n"
        "<!-- docs-test: output -->\n```\ntran: 8 s in 8239 steps, ... s\n"
        "CO  5.232  L/min\n```\n"
        "```python\nprint('beats', 4)\n```\n<!-- docs-test: output -->\n```\nbeats 4\n```\n"
    )
    sh, py = snippets.blocks(page)
    assert sh.output == "tran: 8 s in 8239 steps, ... s\nCO  5.232  L/min\n"
    assert (sh.output_line, py.output) == (8, "beats 4\n")
    assert snippets.run_shell(sh, tmp_path) == []  # `...` hides the wall time
    snippets.run_python([py], tmp_path)
    # a number that drifts fails, naming the shown line and the printed one; --update's
    # replacement keeps the shown line's text
    drift = snippets.Block(page, 1, "sh", "echo 'tran: 8 s in 8240 steps, 0.3 s'\n", None)
    drift.output, drift.output_line = sh.output.splitlines()[0] + "\n", 8
    with pytest.raises(AssertionError, match=r"p.md:8: shown\n  tran: 8 s in 8239 steps"):
        snippets.run_shell(drift, tmp_path)
    assert snippets.run_shell(drift, tmp_path, update=True) == [
        (0, "tran: 8 s in 8240 steps, ... s")
    ]
    # a line that is not printed at all (or not in order) fails too
    gone = snippets.Block(page, 1, "python", "print('CO 5.2')\nprint('beats 4')\n", None)
    gone.output, gone.output_line = "beats 4\nCO 5.2\n", 6
    with pytest.raises(AssertionError, match="p.md:7: the shown output line\n  CO 5.2"):
        snippets.run_python([gone], tmp_path)
    stray = tmp_path / "stray.md"
    stray.write_text("text\n<!-- docs-test: output -->\n```\nx\n```\n")
    with pytest.raises(ValueError, match="stray.md:2: docs-test: output marks"):
        snippets.blocks(stray)


def test_update_rewrites_shown_numbers_and_outputs(tmp_path):
    page = tmp_path / "p.md"
    page.write_text(
        "```sh\necho 'steps 8240, 0.3 s'\n```\n<!-- docs-test: output -->\n```\n"
        "steps 8239, ... s\n```\n```python\nx = 6\nx  # 5\nprint(x + 1)\n```\n"
        "<!-- docs-test: output -->\n```\n5\n```\n"
    )
    assert snippets.update_page(page) == 3
    assert page.read_text() == (
        "```sh\necho 'steps 8240, 0.3 s'\n```\n<!-- docs-test: output -->\n```\n"
        "steps 8240, ... s\n```\n```python\nx = 6\nx  # 6\nprint(x + 1)\n```\n"
        "<!-- docs-test: output -->\n```\n7\n```\n"
    )


def test_a_snippet_writing_into_netlists_does_not_touch_the_repository():
    # the scratch directory linked the repository's netlists/: a block that ran
    # `cd netlists && circsim run … -o z.csv` wrote z.csv into the repository
    with snippets.scratch() as tmp:
        (tmp / "netlists" / "written_by_a_snippet.csv").write_text("x\n")
        assert (tmp / "netlists" / "cardiovascular.cir").is_file()
    assert not (ROOT / "netlists" / "written_by_a_snippet.csv").exists()


QUOTED = [page for page in snippets.PAGES if snippets.quotes(page)]


@pytest.mark.parametrize("page", QUOTED, ids=[str(p.relative_to(ROOT)) for p in QUOTED])
def test_quoted_rows_are_their_sources_word_for_word(page):
    """The README's speed figures live in benchmarks/RESULTS.md: the rows it shows are
    that file's, as they are now (`python docs/snippets.py --update --quotes-only`)."""
    for q in snippets.quotes(page):
        assert snippets.quote_changes(q) == [], (
            f"{q.where}: rows differ from {q.source.name}; run python docs/snippets.py "
            "--update --quotes-only"
        )


def test_readme_quotes_the_speed_and_copies_no_ratio_of_its_own():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    speed = readme.split("## Speed", 1)[1].split("\n## ", 1)[0]
    at = readme[: readme.index("## Speed")].count("\n") + 1
    (q,) = [q for q in snippets.quotes(ROOT / "README.md") if q.line > at]
    assert q.source == ROOT / "benchmarks" / "RESULTS.md" and len(q.rows) >= 5
    prose = "\n".join(ln for ln in speed.splitlines() if not ln.startswith("|"))
    assert not re.search(r"\d\s*×|\d+(\.\d+)?x\b|\d+(\.\d+)? s\b", prose), prose


def test_a_quote_follows_its_source_and_refuses_an_ambiguous_row(tmp_path):
    src = tmp_path / "src.md"
    src.write_text("| target | measured |\n|---|---|\n| a | **1.0×** |\n| b | 2 |\n| b | 3 |\n")
    page = tmp_path / "p.md"
    page.write_text(
        "x\n<!-- docs-test: quote src.md -->\n| target | measured |\n|---|---|\n| a | 0.9× |\n"
    )
    monkey = snippets.ROOT
    snippets.ROOT = tmp_path  # sources are named from the repository's root
    try:
        (q,) = snippets.quotes(page)
        assert (q.line, q.source) == (3, src)
        assert snippets.quote_changes(q) == [(2, "| a | **1.0×** |")]
        assert snippets.update_page(page, run=False) == 1
        assert page.read_text().splitlines()[4] == "| a | **1.0×** |"
        page.write_text("<!-- docs-test: quote src.md -->\n| b | 2 |\n")
        with pytest.raises(ValueError, match=r"row 1 \('b'\) is in src.md's tables 2 times"):
            snippets.quote_changes(snippets.quotes(page)[0])
    finally:
        snippets.ROOT = monkey


def test_the_sobol_table_is_the_stored_run():
    """docs/sensitivity.md's Sobol table is rendered from docs/results/ (a real run of the
    documented study by `python docs/sobol_table.py`), not typed."""
    spec = importlib.util.spec_from_file_location("sobol_table", ROOT / "docs" / "sobol_table.py")
    sobol = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sobol)
    assert sobol.main(["--check"]) == 0
    run = json.loads(sobol.STORED.read_text())
    assert run["result"]["sobol"]["n"] == 256 and run["command"].endswith("--n 256 --json -q")
    page = sobol.PAGE.read_text(encoding="utf-8")
    assert sobol.render(run) in page and f"{run['wall_s'] / 60:.1f} min" in page
