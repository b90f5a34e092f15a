"""Parsing and constant evaluation: every operator and function against closed forms."""

from __future__ import annotations

import math

import pytest

from circsim.errors import ElaborationError, NetlistSyntaxError, SourcePos, UnresolvedNameError
from circsim.expr import (
    Binary,
    Call,
    Const,
    Name,
    Signal,
    Ternary,
    Unary,
    evaluate,
    parse_expr,
)

ENV = {"a": 1.0, "b": 0.0, "c": 1.0, "x": 0.3, "y": -2.5}

# (expression, closed-form value) -- values written independently of the implementation.
CASES = [
    ("2+3*4", 14.0),
    ("(2+3)*4", 20.0),
    ("-2**2", -4.0),
    ("-2^2", -4.0),
    ("(-2)**2", 4.0),
    ("2**3**2", 512.0),
    ("2^3^2", 512.0),
    ("2**-1", 0.5),
    ("-2**-2", -0.25),
    ("10-4-3", 3.0),
    ("64/4/2", 8.0),
    ("2*-3", -6.0),
    ("--3", 3.0),
    ("+3", 3.0),
    ("1k", 1000.0),
    ("2.5meg", 2.5e6),
    ("10u*1e3", 1e-2),
    ("1e-3", 1e-3),
    ("3m", 3e-3),
    (".5", 0.5),
    ("1 ? 2 : 3", 2.0),
    ("0 ? 2 : 3", 3.0),
    ("0 ? 1 : 0 ? 2 : 3", 3.0),
    ("1 ? 0 ? 4 : 5 : 6", 5.0),
    ("b ? 1 : c ? 2 : 3", 2.0),
    ("a & b | c", 1.0),
    ("a && b || c", 1.0),
    ("a | b & b", 1.0),
    ("b | b & a", 0.0),
    ("~a", 0.0),
    ("!b", 1.0),
    ("!0 + 1", 2.0),
    ("1 == 1", 1.0),
    ("1 != 1", 0.0),
    ("1 <> 2", 1.0),
    ("1 < 2", 1.0),
    ("2 <= 2", 1.0),
    ("1 > 2", 0.0),
    ("2 >= 3", 0.0),
    ("1 + 2 > 2", 1.0),
    ("1 < 2 == 1", 1.0),
    ("1 < 2 && 3 < 2", 0.0),
    ("abs(y)", 2.5),
    ("sqrt(16)", 4.0),
    ("exp(1)", math.e),
    ("log(exp(2))", 2.0),
    ("ln(exp(3))", 3.0),
    ("log10(1000)", 3.0),
    ("pow(2, 10)", 1024.0),
    ("pow(-2, 3)", -8.0),
    ("pwr(-2, 2)", 4.0),
    ("pwr(-8, 1/3)", 2.0),
    ("pwrs(-8, 1/3)", -2.0),
    ("pwrs(4, 0.5)", 2.0),
    ("sin(pi/2)", 1.0),
    ("cos(pi)", -1.0),
    ("tan(pi/4)", 1.0),
    ("asin(1)", math.pi / 2),
    ("acos(-1)", math.pi),
    ("atan(1)", math.pi / 4),
    ("arctan(1)", math.pi / 4),
    ("atan2(1, -1)", 3 * math.pi / 4),
    ("sinh(1)", (math.e - 1 / math.e) / 2),
    ("cosh(1)", (math.e + 1 / math.e) / 2),
    ("tanh(1)", (math.e**2 - 1) / (math.e**2 + 1)),
    ("min(3, 1, 2)", 1.0),
    ("max(3, 1, 2)", 3.0),
    ("max(-1, -2)", -1.0),
    ("limit(5, 0, 2)", 2.0),
    ("limit(-5, 0, 2)", 0.0),
    ("limit(1, 0, 2)", 1.0),
    ("limit(5, 2, 0)", 2.0),
    ("limit(-5, 2, 0)", 0.0),
    ("sgn(-3)", -1.0),
    ("sgn(0)", 0.0),
    ("sgn(2)", 1.0),
    ("stp(0.1)", 1.0),
    ("stp(0)", 0.0),
    ("u(-1)", 0.0),
    ("u(3)", 1.0),
    ("u2(0.25)", 0.25),
    ("u2(2)", 1.0),
    ("u2(-2)", 0.0),
    ("uramp(-3)", 0.0),
    ("uramp(3)", 3.0),
    ("floor(-1.5)", -2.0),
    ("ceil(-1.5)", -1.0),
    ("int(-1.7)", -1.0),
    ("int(1.7)", 1.0),
    ("nint(2.5)", 3.0),
    ("nint(-2.5)", -3.0),
    ("nint(1.4)", 1.0),
    ("nint(0.49999999999999994)", 0.0),
    ("mod(7, 3)", 1.0),
    ("mod(-7, 3)", -1.0),
    ("fmod(7.5, 2)", 1.5),
    ("if(1, 2, 3)", 2.0),
    ("if(0, 2, 3)", 3.0),
    ("if(0, log(-1), 3)", 3.0),
    ("table(0.5, 0, 0, 1, 10)", 5.0),
    ("table(-1, 0, 0, 1, 10)", 0.0),
    ("table(7, 0, 0, 1, 10, 2, 0)", 0.0),
    ("table(1.5, 0, 0, 1, 10, 2, 0)", 5.0),
    ("table(1, 0, 0, 1, 10, 2, 0)", 10.0),
    ("{2*x}", 0.6),
    ("'2*x'", 0.6),
    ("{(x+1)*{2}}", 2.6),
    ("A + X", 1.3),
    ("pi", math.pi),
]


@pytest.mark.parametrize(("text", "value"), CASES)
def test_value(text: str, value: float) -> None:
    assert evaluate(parse_expr(text), ENV) == pytest.approx(value, rel=1e-12, abs=1e-15)


def test_trees() -> None:
    assert parse_expr("2+3*4") == Binary("+", Const(2), Binary("*", Const(3), Const(4)))
    assert parse_expr("-2**2") == Unary("-", Binary("**", Const(2), Const(2)))
    assert parse_expr("-2") == Const(-2.0)
    assert parse_expr("a^b") == Binary("**", Name("a"), Name("b"))
    assert parse_expr("a <> b") == Binary("!=", Name("a"), Name("b"))
    assert parse_expr("a & b | ~c") == Binary(
        "||", Binary("&&", Name("a"), Name("b")), Unary("!", Name("c"))
    )
    assert parse_expr("a ? b : c ? d : e") == Ternary(
        Name("a"), Name("b"), Ternary(Name("c"), Name("d"), Name("e"))
    )
    assert parse_expr("MyParam") == Name("myparam")
    assert parse_expr("SIN(X)") == Call("sin", (Name("x"),))


@pytest.mark.parametrize(
    ("text", "signal"),
    [
        ("V(x1.mid)", Signal("v", ("x1.mid",))),
        ("v(N001)", Signal("v", ("n001",))),
        ("V(net-3)", Signal("v", ("net-3",))),
        ("V( a , 0 )", Signal("v", ("a", "0"))),
        ("V(a,b)", Signal("v", ("a", "b"))),
        ("V(x1:in#2+)", Signal("v", ("x1:in#2+",))),
        ("I(Vsense)", Signal("i", ("vsense",))),
        ("i(x1.l_2)", Signal("i", ("x1.l_2",))),
    ],
)
def test_signals(text: str, signal: Signal) -> None:
    assert parse_expr(text) == signal


def test_signal_inside_expression() -> None:
    e = parse_expr("V(net-3)-V(a)*2")
    assert e == Binary("-", Signal("v", ("net-3",)), Binary("*", Signal("v", ("a",)), Const(2.0)))


def test_names_v_and_i_without_parentheses_are_names() -> None:
    assert parse_expr("v*i") == Binary("*", Name("v"), Name("i"))


LINE = "E1 out 0 VALUE={2*(V(a)+ }"


@pytest.mark.parametrize(
    ("text", "offset", "words"),
    [
        ("(1+2", 0, "no matching ')'"),
        ("1+2)", 3, "unbalanced ')'"),
        ("{1+2", 0, "no matching '}'"),
        ("(1+2}", 4, "expected ')'"),
        ("1+", 2, "expected an operand"),
        ("1 + * 2", 4, "expected an operand"),
        ("sin(1, 2)", 0, "sin() takes 1 argument, got 2"),
        ("limit(1, 2)", 0, "limit() takes 3 arguments"),
        ("min(1)", 0, "at least 2"),
        ("table(1, 2)", 0, "x,y pairs"),
        ("1 = 2", 2, "'=='"),
        ("a $ b", 2, "unexpected character '$'"),
        ("a b", 2, "expected an operator"),
        ("V(a", 1, "no matching ')'"),
        ("V()", 2, "expected a node name"),
        ("V(a,b,c)", 0, "one or two node names"),
        ("I(a,b)", 0, "one element name"),
        ("V(a b)", 3, "unexpected ' '"),
        ("1 ? 2", 5, "expected ':'"),
        ("f(1,)", 4, "expected an operand"),
        ("", 0, "empty expression"),
        ("   ", 3, "empty expression"),
    ],
)
def test_error_offsets(text: str, offset: int, words: str) -> None:
    pos = SourcePos("deck.cir", 7, 20, "X" * 19 + text)
    with pytest.raises(NetlistSyntaxError) as info:
        parse_expr(text, pos)
    assert info.value.offset == offset
    assert info.value.pos.col == 20 + offset
    assert info.value.pos.line == 7
    assert words in info.value.message


def test_error_column_in_line_with_caret() -> None:
    start = LINE.index("{")
    pos = SourcePos("deck.cir", 3, start + 1, LINE)
    with pytest.raises(NetlistSyntaxError) as info:
        parse_expr(LINE[start:], pos)
    # The missing operand is reported at the closing brace.
    assert info.value.pos.col == LINE.index("}") + 1
    text = info.value.format()
    assert text.splitlines()[-1].index("^") == 4 + LINE.index("}")


def test_deep_nesting_is_a_syntax_error() -> None:
    with pytest.raises(NetlistSyntaxError, match="nested too deeply"):
        parse_expr("(" * 5000 + "1" + ")" * 5000)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("log(-1)", "log of a negative number"),
        ("log(0)", "log of zero"),
        ("ln(-2)", "ln of a negative number"),
        ("sqrt(-1)", "sqrt of a negative number"),
        ("1/0", "division by zero"),
        ("0**-1", "zero raised to a negative power"),
        ("(-8)**(1/3)", "non-integer power"),
        ("exp(1000)", "overflow"),
        ("1e308 * 10", "overflow"),
        ("1e308 + 1e308", "overflow"),
        ("1e300 / 1e-300", "overflow"),
        ("10 ** 400", "overflow"),
        ("asin(2)", "outside [-1, 1]"),
        ("mod(1, 0)", "mod by zero"),
        ("table(1, 0, 0, -1, 1)", "must not decrease"),
    ],
)
def test_domain_errors(text: str, words: str) -> None:
    with pytest.raises(ElaborationError, match=words.replace("[", r"\[").replace("]", r"\]")):
        evaluate(parse_expr(text))


def test_domain_error_position() -> None:
    pos = SourcePos("d.cir", 2, 10, "")
    with pytest.raises(ElaborationError) as info:
        evaluate(parse_expr("1 + log(-1)", pos), pos=pos)
    assert info.value.pos.col == 14


def test_evaluate_unresolved() -> None:
    with pytest.raises(UnresolvedNameError, match="'zz'"):
        evaluate(parse_expr("1+zz"))
    with pytest.raises(UnresolvedNameError, match="V"):
        evaluate(parse_expr("V(a)"))
    with pytest.raises(UnresolvedNameError, match="unknown function 'foo'"):
        evaluate(parse_expr("foo(1)"))


def test_table_equal_points_are_a_jump() -> None:
    """Equal x points (a PWL source's jump): right-continuous, the last of them holds at
    the point itself, and the same in the evaluator and both compiled backends."""
    from circsim.expr import compile_expr

    e = parse_expr("table(x, 0, 0, 1, 0, 1, 5, 1, 2, 2, 3)")
    want = {0.5: 0.0, 1.0: 2.0, 1.5: 2.5, 0.999: 0.0, 2.0: 3.0}
    for x, v in want.items():
        assert evaluate(e, {"x": x}) == v
    tree = parse_expr("table(time, 0, 0, 1, 0, 1, 5, 1, 2, 2, 3)")
    for backend in ("python", "numpy"):
        fn = compile_expr(tree, [], backend=backend)
        assert [float(fn.value(x, ())) for x in want] == list(want.values()), backend
