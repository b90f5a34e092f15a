"""Cross-check with ngspice: the good netlists ngspice also reads flatten to the same nodes
and the same number of elements of each letter.

ngspice is run in batch mode on a copy of the netlist whose `.control` block (ours replaces
any the file has) prints the expanded deck (`listing e`: one line per flattened element)
and, after an operating point, the vectors (`display`: one `voltage` vector per node).
Skipped, with the reason shown, when ngspice is not on PATH.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import pytest

from circsim.elaborate import load

DATA = Path(__file__).parent / "data"
NGSPICE = shutil.which("ngspice")

# Good netlists whose elements ngspice keeps one-to-one (it rewrites E/G VALUE, behavioural
# R/C/L and Q= capacitors into helper elements, so those are checked elsewhere).
NGSPICE_ACCEPTS = [
    "rlc_ngspice.cir",
    "rectifier.cir",
    "ngspice_b.cir",
    "ng_subckt.cir",
    "ng_controlled.cir",
]

CONTROL = ".control\nlisting e\nop\ndisplay\nquit\n.endc\n"


def _ngspice_view(path: Path, tmp: Path) -> tuple[Counter, set[str]]:
    text = path.read_text()
    text = re.sub(r"(?ims)^\.control.*?^\.endc[^\n]*\n", "", text)
    text = re.sub(r"(?im)^\.end\s*$", CONTROL + ".end", text)
    deck = tmp / path.name
    deck.write_text(text)
    proc = subprocess.run(
        [NGSPICE, "-b", str(deck)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=path.parent,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "Error" not in out, out
    listing = re.findall(r"^\s*\d+ : (\S+)", out, re.MULTILINE)[1:]  # [0] is the title
    letters = Counter(name[0] for name in listing if not name.startswith("."))
    nodes = set(re.findall(r"^\s+(\S+)\s+: voltage", out, re.MULTILINE))
    return letters, nodes


@pytest.mark.skipif(NGSPICE is None, reason="ngspice is not on PATH (apt-get install ngspice)")
@pytest.mark.parametrize("name", NGSPICE_ACCEPTS)
def test_same_nodes_and_element_counts_as_ngspice(name, tmp_path):
    letters, nodes = _ngspice_view(DATA / name, tmp_path)
    c = load(DATA / name)
    ours = Counter(el.letter for el in c.elements)
    assert ours == letters
    assert set(c.nodes()) == nodes
