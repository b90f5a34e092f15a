"""Card splitting and field recognition (circsim.netlist.parse)."""

from __future__ import annotations

import pytest

from circsim.errors import NetlistSyntaxError
from circsim.netlist import Brace, Group, KeyValue, Quoted, Word, parse


def test_title_comments_continuation_positions():
    deck = parse(
        "my title\n"
        "* a comment\n"
        "R1 a b 1k ; inline\n"
        "V1 a 0 PULSE(0 1\n"
        "+ 0 1n) $ ngspice comment\n"
        "\n"
        "C1 a 0 1u // another\n"
        ".end\n"
        "R9 junk after end\n",
        "f.cir",
    )
    assert deck.title == "my title"
    assert [c.name for c in deck.cards] == ["r1", "v1", "c1"]
    v1 = deck.cards[1]
    (a, zero, pulse) = v1.fields
    assert isinstance(pulse, Group) and pulse.head == "PULSE"
    last = pulse.items[-1]
    # the token on the continuation line keeps its own line and column
    assert (last.pos.line, last.pos.col, last.text) == (5, 5, "1n")
    assert last.pos.text == "+ 0 1n) $ ngspice comment"
    assert [f.text for f in deck.cards[2].fields] == ["a", "0", "1u"]


def test_field_kinds():
    deck = parse("t\nE1 x 0 TABLE {V(a)*{2}} = (0,0) (1,1)\nC1 a b Q='v(a)>=1' IC=2\n")
    e1 = deck.cards[0]
    kv = e1.fields[3]
    assert isinstance(kv, KeyValue) and isinstance(kv.key, Brace)
    assert kv.key.text == "V(a)*{2}"
    assert isinstance(kv.value, Group) and kv.value.head is None
    c1 = deck.cards[1]
    q = c1.fields[2]
    assert isinstance(q, KeyValue) and isinstance(q.value, Quoted) and q.value.text == "v(a)>=1"
    assert isinstance(c1.fields[3].key, Word) and c1.fields[3].name == "ic"


def test_annotations_and_control_block():
    deck = parse("t\n* circsim: Role lv pressure\n.control\nrun\n.endc\nR1 a 0 1\n")
    assert [(a.key, a.rest) for a in deck.annotations] == [("role", "lv pressure")]
    assert [c.name for c in deck.cards] == ["r1"]
    # the block's lines are kept for elaboration (circsim.elaborate.control), not skipped
    assert [(c.text, c.pos.line, c.pos.col) for c in deck.control] == [("run", 4, 1)]
    assert not any(".control" in w.message for w in deck.warnings)


@pytest.mark.parametrize(
    "text, line, col, words",
    [
        ("t\nR1 a b {1+2\n", 2, 8, "unbalanced braces"),
        ("t\nR1 a b 1}\n", 2, 9, "unbalanced braces"),
        ("t\nV1 a 0 PULSE(0 1\n", 2, 13, "unbalanced parentheses"),
        ("t\nR1 a b R=\n", 2, 9, "expected a value"),
        ("t\n+ R1 a b 1\n", 2, 1, "continuation"),
        ("t\nR1 a b 'x\n", 2, 8, "unterminated"),
        ("", 1, 1, "empty netlist"),
    ],
)
def test_syntax_errors(text, line, col, words):
    with pytest.raises(NetlistSyntaxError) as info:
        parse(text, "bad.cir")
    err = info.value
    assert (err.line, err.col) == (line, col), err.format()
    assert words in err.message


def test_table_pairs_with_unbalanced_parentheses_are_read_as_ngspice_reads_them():
    """Vendor op-amp models write `((x,y)(x,y))(x,y))`: ngspice reads a TABLE's pairs as
    numbers in order; circsim does too, with a warning at the stray parenthesis. The same
    parenthesis on another card stays an error."""
    deck = parse("t\nG1 0 2 TABLE {V(1)} ((-1,-1m)(0,0))(1,1m))\n", "op.lib")
    (w,) = deck.warnings
    assert (w.pos.line, w.pos.col) == (2, 42) and "TABLE pairs" in w.message
    words = [f.text for f in deck.cards[0].fields[4:]]
    assert words == ["-1", "-1m", "0", "0", "1", "1m"]
    for text in ("t\nG1 0 2 VALUE {V(1)} (1,2))\n", "t\nV1 1 0 PWL((0,0)(1,1))(2,0))\n"):
        with pytest.raises(NetlistSyntaxError):
            parse(text, "op.lib")


def test_binary_garbage_is_a_clean_error():
    with pytest.raises(NetlistSyntaxError, match="binary"):
        parse("t\n\x00\x01\x02", "bin.cir")


def test_an_included_file_is_read_again_when_it_changes(tmp_path):
    """Included decks are kept per process while their file is unchanged (a variant
    elaborated in full re-reads its library otherwise); an edit is seen."""
    from circsim import load

    lib = tmp_path / "parts.lib"
    top = tmp_path / "top.cir"
    top.write_text('include cache\n.INCLUDE "parts.lib"\nV1 a 0 1\n.OP\n.END\n')
    lib.write_text("R1 a 0 1k\n")

    def r1(c):
        return next(e for e in c.elements if e.name == "r1").value

    assert r1(load(top)) == r1(load(top)) == 1000.0
    lib.write_text("R1 a 0 2.2k\n")
    assert r1(load(top)) == 2200.0
