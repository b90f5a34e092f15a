"""Compiled expressions that differ only in constants share generated code (a template
with the constants as slots, circsim.expr.compile._CODE): every variant must give exactly
what compiling its own tree gives, value and gradient, including trees where equal
constants make common subexpressions and integer exponents written as literals."""

from __future__ import annotations

import math

import pytest

from circsim.expr import Signal, compile_expr, parse_expr, substitute
from circsim.expr import compile as C

VA = Signal("v", ("a",))
VB = Signal("v", ("b",))

CASES = [
    # (expression of p and q, values of (p, q) for the variants)
    (
        "(0.06 + (p - 0.06) * limit(sin(time * q) ** 2, 0, 1)) * (v(a) - 10)",
        [(2.5, 3), (2.51, 3), (0.06, 3)],
    ),
    ("p * v(a) * v(b) + q * v(a) * v(b)", [(2.0, 2.0), (2.0, 3.0), (-0.0, 1e-300)]),
    ("pow(v(a), p) + v(b) ** q", [(2.0, 3.0), (2.5, 3.0), (2.0, 0.5), (-1.0, 64.0), (3.0, 65.0)]),
    ("exp(v(a) / p) - q / (v(b) + p)", [(0.025, 1e-9), (0.026, 1e-8), (math.inf, 1.0)]),
    ("if(v(a) > p, q * v(a), -q * v(b)) + pwr(v(b), p)", [(0.5, 2.0), (0.7, 2.0)]),
]

POINTS = [(0.0, [0.3, 1.2]), (0.37, [1.7, -0.4]), (1.1, [-2.0, 0.9])]


def _tree(text: str, p: float, q: float):
    return substitute(parse_expr(text), {"p": p, "q": q}, {})


def _call(fn, t, u):
    try:
        return fn.value(t, u), fn.value_and_grad(t, u)
    except (ArithmeticError, ValueError) as exc:  # the same failure either way
        return type(exc), None


def _same(a, b):
    assert repr(a) == repr(b)  # bit for bit, nan and -0.0 included


@pytest.mark.parametrize(("text", "values"), CASES)
def test_variants_through_templates_equal_their_own_compile(monkeypatch, text, values):
    trees = [_tree(text, p, q) for p, q in values]
    inputs = [VA, VB]
    C._CACHE.clear()
    C._CODE.clear()
    shared = [compile_expr(t, inputs) for t in trees]
    C._CACHE.clear()
    C._FACTS.clear()
    monkeypatch.setattr(C, "_template", lambda roots: None)  # each tree's own source
    own = [compile_expr(t, inputs) for t in trees]
    for a, b in zip(shared, own, strict=True):
        assert (a.is_affine, a.time_dependent) == (b.is_affine, b.time_dependent)
        for t, u in POINTS:
            _same(_call(a, t, u), _call(b, t, u))


def test_the_ventricle_compiles_once_for_its_variants():
    text = CASES[0][0]
    C._CACHE.clear()
    C._CODE.clear()
    for k in range(5):
        compile_expr(_tree(text, 1.5 + 0.01 * k, 3.0), [VA])
    assert len(C._CODE) == 1
