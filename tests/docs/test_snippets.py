"""Every shell and Python snippet of README.md and docs/*.md runs (docs/snippets.py says
how: a scratch directory, one namespace per page, `<!-- docs-test: skip: why -->` for the
few that cannot run here), and every number shown beside a Python expression is what a run
gives. One test per page and language: a page's blocks build on each other."""

from __future__ import annotations

import importlib.util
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
