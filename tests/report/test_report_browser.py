"""`circsim report`'s page in a real browser (headless Chromium, through the DevTools
protocol): it renders, logs no error, asks for nothing but itself and its inline images,
every image decodes to a real size, every section is laid out, and the strings full of HTML
arrive as text (no script ran). And `--pdf` prints it.

The negative control (a page with a console error and a missing image) shows the checks
can fail. Skips, saying why, where Chromium is absent (`.ci/run` installs it).
"""

from __future__ import annotations

import pytest
from report_data import EVIL, beats_csv, synthetic_recording

from circsim.cli import main
from circsim.commands.report import find_browser

pytest.importorskip("matplotlib", reason="the report's plots need the plot extra")
pytest.importorskip("websockets", reason="tests/browser.py drives chromium over a websocket")
from browser import Browser  # noqa: E402

BROWSER = find_browser()
pytestmark = pytest.mark.skipif(
    BROWSER is None, reason="no headless Chromium on PATH (apt-get install chromium)"
)

IMAGES = """Promise.all([...document.images].map(i => i.decode().then(
    () => [i.naturalWidth, i.naturalHeight, i.complete])))"""
SECTIONS = """[...document.querySelectorAll('section')].map(s => [s.id, s.offsetHeight,
    s.querySelector('h2').textContent])"""


@pytest.fixture(scope="module")
def browser():
    with Browser() as b:
        yield b


def _pages(tmp_path):
    csv, cir = beats_csv(tmp_path)
    rec = synthetic_recording(tmp_path, map_title=EVIL)
    out = []
    for name, argv in (
        ("plain.html", [csv, "--netlist", cir]),
        ("rec.html", [rec.path, "--pair", "p_meas=V(ao)", "--role", "aortic_pressure=V(ao)"]),
    ):
        path = tmp_path / name
        assert main(["report", *map(str, argv), "-o", str(path), "-q"]) == 0
        out.append(path)
    return out


def test_the_checks_can_fail(browser, tmp_path):
    bad = tmp_path / "bad.html"
    bad.write_text(
        '<html><body><script>console.error("boom")</script><img src="missing.png"></body></html>'
    )
    page = browser.open(bad.as_uri())
    sizes = page.evaluate(
        "Promise.all([...document.images].map(i => i.decode().then(() => 1, () => 0)))"
    )
    assert sizes == [0]
    errors = page.errors
    assert any("boom" in e for e in errors) and any("missing.png" in e for e in errors)


def test_report_renders_without_errors_and_its_images_decode(browser, tmp_path):
    for path in _pages(tmp_path):
        page = browser.open(path.as_uri())
        assert page.errors == [], path.name
        schemes = {u.split(":", 1)[0] for u in page.requests}
        assert schemes <= {"file", "data"}, schemes  # nothing from the network
        images = page.evaluate(IMAGES)
        assert len(images) >= 2
        for w, h, complete in images:
            assert complete and w > 300 and h > 200
        sections = page.evaluate(SECTIONS)
        assert [s[0] for s in sections][:: len(sections) - 1] == ["summary", "metadata"]
        assert all(height > 0 for _, height, _ in sections)
        # the HTML in the titles arrived as text: shown as written, and nothing ran
        assert page.evaluate("document.querySelectorAll('script').length") == 0
        assert page.evaluate("typeof window.__pwned") == "undefined"
        assert EVIL in page.evaluate("document.body.innerText") or EVIL in page.evaluate(
            "document.title"
        )


def test_pdf_is_printed(tmp_path, capsys):
    csv, cir = beats_csv(tmp_path)
    out = tmp_path / "r.html"
    code = main(["report", str(csv), "--netlist", str(cir), "-o", str(out), "--pdf"])
    err = capsys.readouterr().err
    assert code == 0, err
    pdf = (tmp_path / "r.pdf").read_bytes()
    assert pdf[:5] == b"%PDF-" and len(pdf) > 20_000  # the images are in it
    assert pdf.count(b"/Type /Page") - pdf.count(b"/Type /Pages") >= 2
    assert f"wrote {tmp_path / 'r.pdf'}" in err
