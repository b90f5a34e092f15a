"""Tall and long expressions: they work up to the documented height, then fail cleanly."""

from __future__ import annotations

import math

import pytest

from circsim.errors import ElaborationError, NetlistSyntaxError
from circsim.expr import FuncDef, Signal, compile_expr, parse_expr, substitute, to_text
from circsim.expr.depth import MAX_HEIGHT

VA = Signal("v", ("a",))


@pytest.mark.parametrize("op", ["+", "*"])
def test_long_chains_compile(op: str) -> None:
    # ~250 levels: beyond Python's own limit of ~200 nested parentheses in source code.
    n = 250
    e = parse_expr(op.join(f"sin(V(a)*{k + 1})" for k in range(n)))
    c = compile_expr(e, [VA])
    x = 0.01
    terms = [math.sin(x * (k + 1)) for k in range(n)]
    dterms = [(k + 1) * math.cos(x * (k + 1)) for k in range(n)]
    if op == "+":
        want, dwant = sum(terms), sum(dterms)
    else:
        want = math.prod(terms)
        dwant = want * sum(d / t for d, t in zip(dterms, terms, strict=True))
    v, (g,) = c.value_and_grad(0.0, [x])
    assert v == pytest.approx(want, rel=1e-10)
    assert g == pytest.approx(dwant, rel=1e-9)
    assert parse_expr(to_text(e)) == e


def test_too_tall_is_a_syntax_error() -> None:
    with pytest.raises(NetlistSyntaxError, match="nested too deeply"):
        parse_expr("+".join(["1"] * (MAX_HEIGHT + 10)))
    with pytest.raises(NetlistSyntaxError, match="nested too deeply"):
        parse_expr("-" * 1000 + "1")
    with pytest.raises(NetlistSyntaxError, match="nested too deeply"):
        parse_expr("sin(" * 600 + "1" + ")" * 600)


def test_deep_func_inlining_fails_cleanly() -> None:
    funcs = {"f0": FuncDef("f0", ("x",), parse_expr("x + 1"))}
    for k in range(1, 3000):
        funcs[f"f{k}"] = FuncDef(f"f{k}", ("x",), parse_expr(f"f{k - 1}(x) * 1.0001"))
    with pytest.raises(ElaborationError, match="nested too deeply"):
        substitute(parse_expr("f2999(V(a))"), {}, funcs)
    # a moderate depth still works
    out = substitute(parse_expr("f50(2)"), {}, funcs)
    assert to_text(out).startswith("3.0")


def test_long_message_text_is_shortened() -> None:
    with pytest.raises(NetlistSyntaxError) as info:
        parse_expr("1 + " * 100 + ")")
    assert len(info.value.message) < 200


@pytest.mark.parametrize("backend", ["python", "numpy"])
def test_long_logic_chains_compile(backend: str) -> None:
    conj = " && ".join(f"V(a) > {k}" for k in range(300))
    c = compile_expr(parse_expr(f"({conj}) ? V(a) : -V(a)"), [VA], backend=backend)
    assert float(c.value(0.0, [500.0])) == 500.0
    assert float(c.value(0.0, [100.0])) == -100.0
    disj = " || ".join(f"V(a) < {-k}" for k in range(300))
    c = compile_expr(parse_expr(disj), [VA], backend=backend)
    assert float(c.value(0.0, [0.5])) == 0.0 and float(c.value(0.0, [-0.5])) == 1.0


def test_long_ternary_chain() -> None:
    # A piecewise definition written as a chain of ?: (150 pieces).
    text = " : ".join(f"V(a) < {k} ? {k}" for k in range(150)) + " : 999"
    c = compile_expr(parse_expr(text), [VA])
    assert c.value(0.0, [10.5]) == 11.0
    assert c.value(0.0, [1000.0]) == 999.0
