"""Property-based tests: printing round-trips, and no input text gives a traceback."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from circsim.errors import CircsimError, NetlistError
from circsim.expr import (
    Binary,
    Call,
    Const,
    Name,
    Signal,
    Ternary,
    Unary,
    compile_expr,
    diff,
    evaluate,
    parse_expr,
    signals_of,
    to_text,
)
from circsim.expr.builtins import ARITY, STATEFUL

_LETTERS = "abcdefghijklmnopqrstuvwxyz_"
names = st.builds(
    str.__add__,
    st.sampled_from(_LETTERS),
    st.text(alphabet=_LETTERS + "0123456789.", max_size=6),
)
node_names = st.text(alphabet=_LETTERS + "0123456789.:#+-", min_size=1, max_size=7)
consts = st.builds(
    Const,
    st.floats(allow_nan=False) | st.sampled_from([0.0, 1.0, -1.0, 2.0, 1e-3, 1e3, -0.5]),
)
signals = st.one_of(
    st.builds(lambda a: Signal("v", (a,)), node_names),
    st.builds(lambda a, b: Signal("v", (a, b)), node_names, node_names),
    st.builds(lambda a: Signal("i", (a,)), node_names),
)
leaves = consts | st.builds(Name, names) | signals

BINOPS = ["||", "&&", "==", "!=", "<", "<=", ">", ">=", "+", "-", "*", "/", "**"]
FIXED = {f: lo for f, (lo, hi) in ARITY.items() if lo == hi}


def _fixed_calls(children, exclude=()):
    """Calls of the fixed-arity built-ins (one builds() per arity: no slow flatmap)."""
    by_n: dict[int, list[str]] = {}
    for f, n in sorted(FIXED.items()):
        if f not in exclude:
            by_n.setdefault(n, []).append(f)
    return st.one_of(
        [
            st.builds(lambda f, *a: Call(f, a), st.sampled_from(fs), *[children] * n)
            for n, fs in by_n.items()
        ]
    )


def _calls(children):
    fixed = _fixed_calls(children)
    variadic = st.sampled_from(["min", "max"]).flatmap(
        lambda f: st.lists(children, min_size=2, max_size=4).map(lambda a: Call(f, tuple(a)))
    )
    table = st.lists(children, min_size=1, max_size=3).flatmap(
        lambda pairs: st.tuples(children, st.lists(children, min_size=2, max_size=6)).map(
            lambda xa: Call("table", (xa[0], *xa[1][: len(xa[1]) // 2 * 2]))
        )
    )
    user = st.tuples(names, st.lists(children, max_size=3)).map(
        lambda fa: Call("user_" + fa[0], tuple(fa[1]))
    )
    return fixed | variadic | table | user


def _extend(children):
    return st.one_of(
        st.builds(Unary, st.sampled_from(["-", "!"]), children),
        st.builds(Binary, st.sampled_from(BINOPS), children, children),
        st.builds(Ternary, children, children, children),
        _calls(children),
    )


trees = st.recursive(leaves, _extend, max_leaves=25)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trees)
def test_print_then_parse_gives_the_same_tree(e) -> None:
    text = to_text(e)
    assert parse_expr(text) == e, text
    # and braces / quotes around the whole expression are accepted
    assert parse_expr("{" + text + "}") == e
    assert parse_expr("'" + text + "'") == e


ALPHABET = "ab1.5e3k()(){},+-*/^!~&|<>=?:  VvIi#$'\"x_"
garbage = st.text(alphabet=ALPHABET, max_size=40) | st.text(max_size=20)


@settings(max_examples=800, deadline=None)
@given(garbage)
def test_garbage_gives_only_netlist_errors(text: str) -> None:
    try:
        e = parse_expr(text)
    except NetlistError as err:
        assert err.pos is None and "offset" in err.message
        return
    # Whatever parsed prints and parses back to the same tree...
    assert parse_expr(to_text(e)) == e
    # ...and evaluating or compiling it fails cleanly or gives a float.
    try:
        v = evaluate(e, {"a": 1.0, "x": 0.5})
        assert isinstance(v, float)
    except CircsimError:
        pass
    try:
        c = compile_expr(e, signals_of(e))
    except CircsimError:
        return
    u = [0.5] * len(c.inputs)
    assert isinstance(c.value(0.0, u), float)


finite_trees = st.recursive(
    st.builds(Const, st.floats(-3, 3)) | st.just(Signal("v", ("a",))) | st.just(Name("time")),
    lambda ch: st.one_of(
        st.builds(Unary, st.sampled_from(["-", "!"]), ch),
        st.builds(Binary, st.sampled_from(BINOPS), ch, ch),
        st.builds(Ternary, ch, ch, ch),
        _fixed_calls(ch, exclude=tuple(STATEFUL)),
    ),
    max_leaves=12,
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(finite_trees, st.floats(-3, 3), st.floats(0, 2))
def test_compiled_never_raises_and_backends_agree(e, x: float, t: float) -> None:
    va = Signal("v", ("a",))
    c = compile_expr(e, [va])
    cn = compile_expr(e, [va], backend="numpy")
    v, (g,) = c.value_and_grad(t, [x])
    assert isinstance(v, float) and isinstance(g, float)
    nv, (ng,) = cn.value_and_grad(np.array([t, t]), [np.array([x, x])])
    for a, b in ((v, nv[0]), (g, ng[0])):
        if math.isnan(a) or math.isnan(b):
            assert math.isnan(a) and math.isnan(b), (to_text(e), a, b)
        else:
            assert b == a or abs(b - a) <= 1e-9 * max(1.0, abs(a)), (to_text(e), a, b)
    # The derivative tree prints and parses back too.
    d = diff(e, va)
    assert parse_expr(to_text(d)) == d


closed_trees = st.recursive(
    consts | signals | st.just(Name("time")),
    lambda ch: st.one_of(
        st.builds(Unary, st.sampled_from(["-", "!"]), ch),
        st.builds(Binary, st.sampled_from(BINOPS), ch, ch),
        st.builds(Ternary, ch, ch, ch),
        _fixed_calls(ch, exclude=tuple(STATEFUL)),
        st.lists(ch, min_size=2, max_size=4).map(
            lambda a: Call("table", (a[0], *[p for p in a[1:] for _ in "xy"]))
        ),
    ),
    max_leaves=12,
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(closed_trees, st.floats(allow_nan=False) | st.sampled_from([0.0, 1.0, -1.0]))
def test_any_tree_compiles_cleanly_or_refuses(e, x: float) -> None:
    # Unknown names and functions are refused with circsim errors; anything that compiles
    # returns floats for every input (inf/nan at worst), never raises.
    try:
        c = compile_expr(e, signals_of(e))
    except CircsimError:
        return
    u = [x] * len(c.inputs)
    v, g = c.value_and_grad(x, u)
    assert isinstance(v, float) and all(isinstance(d, float) for d in g)
    assert isinstance(c.value(x, u), float)
