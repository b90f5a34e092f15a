"""The table of bad netlists: error class, line (and column where it means something) and
what the message must name. Also run through `circsim check` (exit 1, no traceback)."""

from __future__ import annotations

from pathlib import Path

import pytest

from circsim.cli import main
from circsim.elaborate import load
from circsim.errors import (
    ElaborationError,
    MultipleErrors,
    NetlistError,
    NetlistSyntaxError,
    NotSupportedError,
    UnresolvedNameError,
)

DATA = Path(__file__).parent / "data"

# (id, netlist text, error class, line, column or None, words the message must contain)
BAD = [
    ("unknown-letter", "t\n9R1 a 0 1\n", NetlistSyntaxError, 2, 1, "unknown element '9r1'"),
    ("bjt", "t\nQ1 c b e qmod\n", NotSupportedError, 2, 1, "not supported yet: bipolar"),
    (
        "xspice",
        "t\n.model amod gain(gain=2)\nV1 a 0 1\n A1 a b amod\n",
        NotSupportedError,
        4,
        2,
        "not supported yet: XSPICE code model (a1)",
    ),
    (
        "xspice-in-subckt",
        "t\n.subckt s a b\nR1 a b 1\nA1 [a] [b] amod\n.model amod gain\n.ends\nX1 n m s\n",
        NotSupportedError,
        4,
        1,
        "not supported yet: XSPICE code model (a1)",
    ),
    ("missing-node", "t\nR1 a\n", NetlistSyntaxError, 2, 5, "expected 2 nodes"),
    ("missing-value", "t\nR1 a b\n", NetlistSyntaxError, 2, 7, "expected a resistance"),
    ("missing-cap", "t\nC1 a b IC=1\n", NetlistSyntaxError, 2, None, "capacitance"),
    ("unbalanced-open", "t\nR1 a b {1+2\n", NetlistSyntaxError, 2, 8, "unbalanced braces"),
    ("unbalanced-close", "t\nR1 a b 1+2}\n", NetlistSyntaxError, 2, 11, "unbalanced braces"),
    ("unbalanced-paren", "t\nV1 a 0 SIN(0 1\n+ 1k\n", NetlistSyntaxError, 2, 11, "parentheses"),
    ("subckt-no-ends", "t\n.subckt s a b\nR1 a b 1\n", NetlistSyntaxError, 2, 1, ".ENDS"),
    ("ends-alone", "t\nR1 a 0 1\n.ends\n", NetlistSyntaxError, 3, 1, ".ENDS without"),
    ("unknown-subckt", "t\nX1 a b nosuch\n", UnresolvedNameError, 2, 8, "'nosuch'"),
    ("unknown-model", "t\nD1 a 0 nomodel\n", UnresolvedNameError, 2, 8, "'nomodel'"),
    ("unknown-param", "t\nR1 a b {foo*2}\n", UnresolvedNameError, 2, 9, "'foo'"),
    ("unknown-bare-param", "t\nR1 a b rr\n", UnresolvedNameError, 2, 8, "'rr'"),
    ("unknown-func", "t\nR1 a b {f(1)}\n", UnresolvedNameError, 2, 9, "'f'"),
    (
        "param-cycle",
        "t\n.param a={b+1}\n.param b={2*a}\nR1 x 0 {a}\n",
        ElaborationError,
        2,
        None,
        "a -> b -> a",
    ),
    ("param-self", "t\n.param a={a}\nR1 x 0 1\n", ElaborationError, 2, 8, "a -> a"),
    ("param-time", "t\n.param a={time}\nR1 x 0 1\n", ElaborationError, 2, None, "constant"),
    ("duplicate", "t\nR1 a 0 1\nC1 a 0 1\nr1 a 0 2\n", ElaborationError, 4, 1, "<text>:2"),
    (
        "duplicate-in-subckt",
        "t\n.subckt s a\nR1 a 0 1\nR1 a 0 2\n.ends\nX1 n s\n",
        ElaborationError,
        4,
        1,
        "x1.r1",
    ),
    (
        "port-count",
        "t\n.subckt s a b\nR1 a b 1\n.ends\nX1 n s\n",
        ElaborationError,
        5,
        1,
        "2 ports",
    ),
    (
        "recursive-subckt",
        "t\n.subckt s a\nX1 a s\n.ends\nX0 n s\n",
        ElaborationError,
        3,
        1,
        "recursive subcircuit: s -> s",
    ),
    (
        "subckt-param",
        "t\n.subckt s a PARAMS: r=1\nR1 a 0 {r}\n.ends\nX1 n s PARAMS: q=2\n",
        UnresolvedNameError,
        5,
        16,
        "no parameter 'q'",
    ),
    ("model-kind", "t\nD1 a 0 sw1\n.model sw1 VSWITCH(RON=1)\n", ElaborationError, 2, 8, "needs D"),
    (
        "laplace",
        "t\nE1 o 0 LAPLACE {V(i)} = {1/(1+s)}\n",
        NotSupportedError,
        2,
        8,
        "not supported yet: LAPLACE",
    ),
    ("gaasfet", "t\nB1 d g s gmod\n", NotSupportedError, 2, 1, "GaAsFET"),
    ("tran-short", "t\nR1 a 0 1\n.tran UIC\n", NetlistSyntaxError, 3, 10, "tstop"),
    ("tran-negative", "t\nR1 a 0 1\n.tran 1m -1\n", NetlistError, 3, 10, "tstop"),
    ("f-control", "t\nF1 a 0 Vnone 2\nR1 a 0 1\n", UnresolvedNameError, 2, 1, "'vnone'"),
    # a capacitor's current is no unknown and no functional of them (R, L, V... are)
    (
        "f-control-kind",
        "t\nL1 a 0 1\nL2 b 0 1\nK1 L1 L2 0.5\nF1 a 0 K1 2\n",
        ElaborationError,
        5,
        1,
        "no current",
    ),
    ("k-missing", "t\nL1 a 0 1\nK1 L1 L2 0.5\n", UnresolvedNameError, 3, 1, "'l2'"),
    ("k-range", "t\nL1 a 0 1\nL2 b 0 1\nK1 L1 L2 1.5\n", NetlistError, 4, 10, "[-1, 1]"),
    ("pwl-order", "t\nV1 a 0 PWL(0 0 2 1 1 0)\n", NetlistError, 2, 20, "before"),
    ("pwl-odd", "t\nV1 a 0 PWL(0 0 2)\n", NetlistSyntaxError, 2, 16, "pairs"),
    ("pwl-file", "t\nV1 a 0 PWL FILE nothere.txt\n", UnresolvedNameError, 2, 17, "nothere.txt"),
    (
        "repeat-open",
        "t\nV1 a 0 PWL REPEAT FOR 2 (0,0) (1,1)\n",
        NetlistSyntaxError,
        2,
        None,
        "ENDREPEAT",
    ),
    ("expr-node", "t\nE1 a 0 VALUE={V(nowhere)}\n", UnresolvedNameError, 2, 1, "nowhere"),
    ("expr-branch", "t\nG1 a 0 VALUE={I(vx)}\nR1 a 0 1\n", UnresolvedNameError, 2, 1, "vx"),
    ("table-odd", "t\nE1 a 0 TABLE {V(a)} = (0,0) (1)\n", NetlistSyntaxError, 2, None, "pairs"),
    ("poly-short", "t\nE1 a 0 POLY(2) b 0 c\n", NetlistSyntaxError, 2, None, "POLY(2) needs"),
    ("empty", "", NetlistSyntaxError, 1, 1, "empty netlist"),
    ("binary", "t\nR1 a 0 1\n\x00\xff\x00", NetlistSyntaxError, 3, 1, "binary"),
    ("continuation-first", "t\n+ 1 2\n", NetlistSyntaxError, 2, 1, "continuation"),
    ("include-missing", "t\n.include nothere.inc\n", UnresolvedNameError, 2, 1, "nothere.inc"),
    (
        "lib-section-missing",
        "t\n.lib tests/netlists/data/lib/models.lib nosec\n",
        UnresolvedNameError,
        2,
        1,
        "no section 'nosec'",
    ),
    ("source-expression", "t\nV1 a 0 {time}\n", NetlistError, 2, 8, "B source"),
    ("zero-resistor", "t\nR1 a 0 0\n", NetlistError, 2, 1, "zero"),
    ("params-inside", "t\n.param = 3\n", NetlistSyntaxError, 2, 8, "'='"),
    (
        "func-arity",
        "t\n.func f(x,y) {x+y}\nR1 a 0 {f(1)}\n",
        ElaborationError,
        3,
        9,
        "takes 2 arguments",
    ),
    ("expr-syntax", "t\nR1 a 0 {1+*2}\n", NetlistSyntaxError, 2, 11, ""),
    (
        "x-multiplier",
        "t\n.subckt s a\nR1 a 0 1\n.ends\nX1 n s M=2\n",
        NotSupportedError,
        5,
        8,
        "M=",
    ),
    ("b-braced-column", "t\nB1 a 0 V={1+*2}\n", NetlistSyntaxError, 2, 13, "operand"),
    (
        "continued-expression",
        "t\nE1 a 0 VALUE={V(a) +\n+   foo*2}\n",
        UnresolvedNameError,
        3,
        5,
        "'foo'",
    ),
    (
        "continued-func",
        "t\n.func f(x) {x +\n+ *2}\nR1 a 0 {f(1)}\n",
        NetlistSyntaxError,
        3,
        3,
        "operand",
    ),
    ("infinite-value", "t\nR1 a 0 1e999\n", NetlistError, 2, 8, "infinite"),
    (
        "infinite-step",
        "t\n.param p=1\nR1 a 0 {p}\n.step param p 1 1e999 1\n",
        NetlistError,
        4,
        None,
        "finite",
    ),
    ("step-unknown", "t\nR1 a 0 1\n.step param nope 1 2 1\n", UnresolvedNameError, 3, 1, "'nope'"),
]


@pytest.mark.parametrize(
    "text, cls, line, col, words", [b[1:] for b in BAD], ids=[b[0] for b in BAD]
)
def test_bad_netlist(text, cls, line, col, words, monkeypatch):
    monkeypatch.chdir(Path(__file__).parents[2])
    with pytest.raises(NetlistError) as info:
        load(text if "\n" in text else text + "\n")
    err = info.value
    shown = err.format()
    assert isinstance(err, cls), f"{type(err).__name__}: {shown}"
    assert err.line == line, shown
    if col is not None:
        assert err.col == col, shown
    assert words in err.message, shown
    # the message shows the file, the line and a caret
    assert shown.startswith(f"<text>:{line}:")


def test_several_errors_in_one_pass():
    with pytest.raises(MultipleErrors) as info:
        load("t\nR1 a 0 {nope}\nC1 a 0 1u\nD1 a 0 nomodel\nX1 a b nosub\n")
    lines = [e.line for e in info.value.errors]
    assert lines == [2, 4, 5]
    text = info.value.format()
    assert "'nope'" in text and "'nomodel'" in text and "'nosub'" in text


def test_errors_point_into_the_included_file(tmp_path):
    (tmp_path / "inc.cir").write_text("* included\nR1 a 0 {missing}\n")
    (tmp_path / "top.cir").write_text("top\n.inc inc.cir\n")
    with pytest.raises(UnresolvedNameError) as info:
        load(tmp_path / "top.cir")
    assert info.value.file == str(tmp_path / "inc.cir") and info.value.line == 2


def test_include_cycle(tmp_path):
    (tmp_path / "a.inc").write_text(".include b.inc\n")
    (tmp_path / "b.inc").write_text(".include a.inc\n")
    (tmp_path / "top.cir").write_text("top\n.include a.inc\nR1 x 0 1\n")
    with pytest.raises(ElaborationError, match="include cycle: .*a.inc -> b.inc -> a.inc"):
        load(tmp_path / "top.cir")


def test_unknown_override_is_named():
    with pytest.raises(UnresolvedNameError, match="nosuch"):
        load("t\n.param a=1\nR1 x 0 {a}\n", overrides={"nosuch": 2.0})


def test_deep_subckt_nesting_is_a_clean_error():
    lines = ["t"]
    for k in range(150):
        lines += [f".subckt s{k} a", f"X1 a s{k + 1}", ".ends"]
    lines += [".subckt s150 a", "R1 a 0 1", ".ends", "X0 n s0"]
    with pytest.raises(ElaborationError, match="nest deeper"):
        load("\n".join(lines) + "\n")


def test_subcircuit_bomb_is_refused_before_flattening():
    lines = ["t"]
    for k in range(8):  # 10**8 resistors if flattened
        lines += [f".subckt s{k} a"] + [f"X{j} a s{k + 1}" for j in range(10)] + [".ends"]
    lines += [".subckt s8 a", "R1 a 0 1", ".ends", "R0 n 0 1", "X0 n s0"]
    with pytest.raises(ElaborationError, match="more than .* elements") as info:
        load("\n".join(lines) + "\n")
    assert info.value.line == len(lines) and "x0" in info.value.message


def test_exponential_func_inlining_is_refused():
    lines = ["t", ".func f0(x) {x+1}"]
    lines += [f".func f{k}(x) {{f{k - 1}(x)+f{k - 1}(x)}}" for k in range(1, 40)]
    lines.append("R1 a 0 {f39(1)}")
    with pytest.raises(ElaborationError, match="f15 expands") as info:
        load("\n".join(lines) + "\n")
    assert info.value.line == 17  # only the first function that is too big is reported


def test_long_parameter_chain_resolves_without_recursion():
    n = 5000
    lines = ["t", ".param p0=1"] + [f".param p{k}={{p{k - 1}+1}}" for k in range(1, n)]
    lines.append(f"R1 a 0 {{p{n - 1}}}")
    c = load("\n".join(lines) + "\n")
    assert c.elements[0].value == float(n)


def test_deeply_nested_expression_is_a_clean_error():
    depth = 20000
    with pytest.raises(NetlistError):
        load("t\nR1 a 0 {" + "(" * depth + "1" + ")" * depth + "}\n")


@pytest.mark.parametrize("case", BAD[:12], ids=[b[0] for b in BAD[:12]])
def test_cli_exit_1_without_traceback(case, tmp_path, capsys):
    path = tmp_path / "bad.cir"
    path.write_bytes(case[1].encode("utf-8", "surrogateescape"))
    code = main(["check", str(path)])
    out, err = capsys.readouterr()
    assert code == 1
    assert "Traceback" not in out + err
    assert f"{path}:{case[3]}:" in err


def test_cli_usage_errors(tmp_path, capsys):
    path = tmp_path / "ok.cir"
    path.write_text("t\n.param a=1\nR1 x 0 {a}\n")
    assert main(["check", str(path), "--param", "a"]) == 2
    assert main(["check", str(path), "--param", "a=xyz"]) == 2
    # a netlist file that cannot be read is a usage error (docs/cli.md: exit 2), for
    # every command that reads one
    missing = str(tmp_path / "missing.cir")
    for argv in (
        ["check", missing],
        ["run", missing],
        ["steady", missing],
        ["hemo", missing],
        ["sweep", missing, "--grid", "a=1:2:2", "-o", str(tmp_path / "t.csv")],
        ["stream", missing, "--map", str(tmp_path / "m.toml"), "--udp", "127.0.0.1:9"],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "missing.cir" in err and "Traceback" not in err
    assert main(["run", str(tmp_path)]) == 2
    assert "a directory" in capsys.readouterr().err
    assert main(["check", str(path), "--param", "A=2k"]) == 0


def test_a_parameter_that_divides_by_zero_says_so(tmp_path, capsys):
    """A default such as TMAX={0.2+0.15*60/HR} with hr=0 and no .RANGE to catch it first:
    the error says that the parameter divides by zero with hr=0, not that it depends on
    time or signals (the shipped models state HR > 0: tests/netlists/test_ranges.py)."""
    path = tmp_path / "t.cir"
    path.write_text(
        "t\n.SUBCKT LV a PARAMS: HR=75 TMAX={0.2+0.15*60/HR}\nR1 a 0 {TMAX}\n.ENDS\n"
        ".PARAM HR=75\nV1 a 0 1\nX1 a LV PARAMS: HR={HR}\n.TRAN 1m 10m\n.END\n"
    )
    assert main(["check", str(path), "--param", "HR=0"]) == 1
    err = capsys.readouterr().err
    assert "cannot be evaluated: division by zero (with hr=0)" in err
    assert "depends on time" not in err


def test_a_parameter_of_time_still_says_it_depends_on_time(tmp_path, capsys):
    path = tmp_path / "t.cir"
    path.write_text("t\n.param a={time*2}\nR1 x 0 {a}\nV1 x 0 1\n.tran 1m 1\n.end\n")
    assert main(["check", str(path)]) == 1
    assert "depends on time or signals" in capsys.readouterr().err


def test_an_error_in_a_subcircuit_shows_the_instantiation_chain(tmp_path, capsys):
    """As compilers show an instantiation: the library line, then each instance line that
    led there (innermost first), then the overrides in force."""
    lib = tmp_path / "blocks.lib"
    lib.write_text(
        ".SUBCKT INNER a b PARAMS: RS=1\nR_S a b {RS}\n.ENDS\n"
        ".SUBCKT OUTER a b PARAMS: R=1\nX_IN a b INNER PARAMS: RS={R}\n.ENDS\n"
    )
    top = tmp_path / "top.cir"
    top.write_text(
        f'chain\n.INCLUDE "{lib}"\n.PARAM R=1\nV1 a 0 1\nX_OUT a 0 OUTER PARAMS: R={{R}}\n'
        ".TRAN 1m 10m\n.END\n"
    )
    assert main(["check", str(top), "--param", "R=0"]) == 1
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if ": error: " in line or "note: " in line]
    assert lines[0].startswith(f"{lib}:2:1: error: r_s: resistance is zero")
    assert lines[1].startswith(f"{lib}:5:1: note: in x_in (subcircuit inner)")
    assert lines[2].startswith(f"{top}:5:1: note: in x_out (subcircuit outer)")
    assert lines[3] == "note: with the parameter overrides r=0"
