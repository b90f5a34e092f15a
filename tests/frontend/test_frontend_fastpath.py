"""The hand-written card recogniser (netlist/parser.py `_fast_fields`) against the lark grammar.

The fast path exists only to keep lark out of start-up; it must give exactly the fields and
offsets lark gives, and must never accept a card lark rejects (lark then gives the message).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from circsim.errors import NetlistSyntaxError
from circsim.netlist import parser as P

ROOT = Path(__file__).resolve().parents[2]


def _posmap(text: str) -> P._PosMap:
    return P._PosMap("<t>", [P._Segment(0, 1, 1, text, text)])


def _lark(text: str, posmap):
    try:
        return P._parse_fields(text, posmap)
    except NetlistSyntaxError:
        return None


def _same(text: str) -> None:
    posmap = _posmap(text)
    fast = P._fast_fields(text, posmap)
    slow = _lark(text, posmap)
    assert fast == slow, text


_ALPHABET = st.sampled_from(list("ab1.=(){}'\", <>!\t") + ["==", ">=", "x "])


@settings(max_examples=1500, deadline=None)
@given(st.lists(_ALPHABET, max_size=24).map("".join))
def test_random_text_same_as_lark(text):
    _same(text)


_word = st.sampled_from(["r1", "in", "0", "1k", "2.2u", "V(out)", "a>=b", "x==1", "tc"])
_atom = st.one_of(
    _word,
    st.sampled_from(["{a*2}", "{ {x} + 1 }", "'q'", '"s p"', "{sin(t)}", "{}", "()"]),
)


def _structured(inner):
    return st.one_of(
        st.tuples(
            st.sampled_from(["PULSE", "SIN", "pwl", "D ", "V"]), st.lists(inner, max_size=5)
        ).map(lambda t: f"{t[0]}({' '.join(t[1])})"),
        st.lists(inner, max_size=4).map(lambda xs: "(" + ", ".join(xs) + ")"),
        st.tuples(_word, inner).map(lambda t: f"{t[0]}={t[1]}"),
        st.tuples(_word, inner).map(lambda t: f"{t[0]} = {t[1]}"),
    )


_field = st.recursive(_atom, _structured, max_leaves=12)


@settings(max_examples=800, deadline=None)
@given(st.lists(_field, min_size=1, max_size=8).map(" ".join))
def test_structured_cards_same_as_lark(text):
    # _same also proves the fast path takes every card lark accepts (None only on errors)
    _same(text)


def test_every_card_in_the_repository_same_as_lark():
    files = [p for d in ("tests", "benchmarks", "examples") for p in (ROOT / d).rglob("*.cir")]
    files += [p for d in ("tests", "benchmarks") for p in (ROOT / d).rglob("*.sp")]
    seen = 0
    for f in files:
        try:
            text = P.decode(f.read_bytes(), str(f))
        except Exception:
            continue
        for line in text.splitlines():
            line = P._strip_comment(line).strip()
            if line and line[0] not in "*+":
                _same(line)
                seen += 1
    assert seen > 100


def test_known_edge_cases():
    for text in [
        "r1 a b ==c",
        "a=b=c",
        "e1 a 0 value={v(x)*2} tc=1,2",
        "D (IS=1 N=2)",
        "x 0 (a, b)",
        "b1 a 0 v=a>=b(1)",
        "q 'unterminated",
        "q {a {b}",
        "q )",
        "q }",
        "q = 1",
        "v1 1 0 PULSE(0 1 0 1n 1n 5m 10m)",
        "q\x0c(1)",
    ]:
        _same(text)


def test_plain_run_does_not_import_lark():
    netlist = ROOT / "benchmarks/cases/generated/rc_tiny.cir"
    code = (
        "import sys; from circsim.netlist import parse; "
        f"parse(open({str(netlist)!r}).read()); "
        "print('lark' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
