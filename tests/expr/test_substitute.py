"""Parameter substitution, .FUNC inlining, recursion detection and signal renaming."""

from __future__ import annotations

import math

import pytest

from circsim.errors import ElaborationError, NotSupportedError, SourcePos, UnresolvedNameError
from circsim.expr import (
    Binary,
    Const,
    FuncDef,
    Name,
    Signal,
    depends_on_time,
    evaluate,
    free_names,
    parse_expr,
    rename_signals,
    signals_of,
    substitute,
    to_text,
)


def fdef(text: str) -> FuncDef:
    """`name(a,b) = body` -> FuncDef (what the netlist front end builds from .FUNC)."""
    head, body = text.split("=", 1)
    name, params = head.strip().rstrip(")").split("(")
    return FuncDef(name, tuple(p.strip() for p in params.split(",") if p.strip()), parse_expr(body))


def test_numbers_and_nested_params_fold_to_one_constant() -> None:
    params = {"r": 2.0, "c": parse_expr("r*1u"), "tau": parse_expr("r*c")}
    out = substitute(parse_expr("{tau*1k + pi}"), params)
    assert out == Const(2.0 * 2e-6 * 1e3 + math.pi)


def test_kept_names_and_signals_stay() -> None:
    out = substitute(parse_expr("k*V(a)*time + temp"), {"k": 2.0})
    assert out == Binary(
        "+",
        Binary("*", Binary("*", Const(2.0), Signal("v", ("a",))), Name("time")),
        Name("temp"),
    )
    assert depends_on_time(out)
    assert free_names(out) == {"time", "temp"}


def test_keep_is_configurable() -> None:
    with pytest.raises(UnresolvedNameError, match="'time'"):
        substitute(parse_expr("time"), {}, keep=())
    assert substitute(parse_expr("gmin*2"), {}, keep=("gmin",)) == Binary(
        "*", Name("gmin"), Const(2.0)
    )


def test_unknown_names_are_all_reported_with_the_first_position() -> None:
    pos = SourcePos("d.cir", 4, 11, "")
    with pytest.raises(UnresolvedNameError) as info:
        substitute(parse_expr("a + foo*bar + foo", pos), {"a": 1.0}, pos=pos)
    assert info.value.message == "unknown parameters 'foo', 'bar'"
    assert info.value.pos.col == 15


def test_unknown_function() -> None:
    with pytest.raises(UnresolvedNameError, match="unknown function 'nosuch'"):
        substitute(parse_expr("nosuch(1)"), {})


def test_func_inlining_nested_and_with_globals() -> None:
    funcs = {
        "sq": fdef("sq(x) = x*x"),
        "elast": fdef("elast(t, emax) = emax*sq(sin(pi*t/tp)) + emin"),
    }
    params = {"tp": 0.3, "emin": 0.06}
    out = substitute(parse_expr("elast(time, 2.5) * V(lv)"), params, funcs)
    assert free_names(out) == {"time"}
    assert signals_of(out) == [Signal("v", ("lv",))]
    from circsim.expr import compile_expr

    c = compile_expr(out, signals_of(out))
    t, v = 0.1, 7.0
    assert c.value(t, [v]) == pytest.approx((2.5 * math.sin(math.pi * t / 0.3) ** 2 + 0.06) * v)


def test_func_params_shadow_globals_and_do_not_leak() -> None:
    funcs = {"f": fdef("f(a) = a + b"), "g": fdef("g(b) = f(1)")}
    # f's `b` is the global b, not g's parameter b (PSPICE scoping).
    assert evaluate(substitute(parse_expr("g(100)"), {"a": 50.0, "b": 2.0}, funcs)) == 3.0


def test_func_argument_count() -> None:
    with pytest.raises(ElaborationError, match=r"f\(\) takes 2 arguments \(x, y\), got 1"):
        substitute(parse_expr("f(1)"), {}, {"f": fdef("f(x, y) = x + y")})


def test_recursion_is_detected_and_named() -> None:
    funcs = {"f": fdef("f(x) = g(x) + 1"), "g": fdef("g(x) = f(x*2)")}
    with pytest.raises(ElaborationError, match="recursive .FUNC f: f -> g -> f"):
        substitute(parse_expr("1 + f(2)"), {}, funcs)
    with pytest.raises(ElaborationError, match="recursive .FUNC h: h -> h"):
        substitute(parse_expr("h(2)"), {}, {"h": fdef("h(x) = h(x)")})


def test_param_cycle_is_detected() -> None:
    params = {"a": parse_expr("b+1"), "b": parse_expr("a*2")}
    with pytest.raises(ElaborationError, match="a -> b -> a"):
        substitute(parse_expr("a"), params)


def test_same_function_twice_is_not_recursion() -> None:
    funcs = {"sq": fdef("sq(x) = x*x")}
    assert evaluate(substitute(parse_expr("sq(sq(3)) + sq(2)"), {}, funcs)) == 85.0


def test_error_inside_func_body_points_into_the_body() -> None:
    body_pos = SourcePos("d.cir", 9, 20, "")
    f = FuncDef("f", ("x",), parse_expr("x + zz", body_pos), pos=body_pos)
    with pytest.raises(UnresolvedNameError) as info:
        substitute(parse_expr("f(1)"), {}, {"f": f})
    assert info.value.pos.line == 9 and info.value.pos.col == 24


def test_domain_error_subtree_is_left_for_run_time() -> None:
    out = substitute(parse_expr("V(a) + log(-1)"), {})
    assert "log" in to_text(out)
    with pytest.raises(ElaborationError, match="log of a negative number"):
        evaluate(substitute(parse_expr("log(-1)"), {}))


def test_constant_condition_picks_branch_and_if_folds() -> None:
    out = substitute(parse_expr("flag ? V(a) : V(b)"), {"flag": 0.0})
    assert out == Signal("v", ("b",))
    out = substitute(parse_expr("if(flag, V(a), V(b))"), {"flag": 1.0})
    assert out == Signal("v", ("a",))


def test_table_points_must_not_decrease() -> None:
    pos = SourcePos("d.cir", 1, 1, "")
    with pytest.raises(ElaborationError, match="must not decrease"):
        substitute(parse_expr("table(V(a), 0, 0, x, 1)", pos), {"x": -1.0}, pos=pos)


def test_hertz_is_not_supported() -> None:
    with pytest.raises(NotSupportedError, match="hertz"):
        substitute(parse_expr("hertz*2"), {})


def test_rename_signals() -> None:
    e = parse_expr("V(in, mid) * I(L1) + V(0)")
    out = rename_signals(e, lambda n: n if n == "0" else f"x1.{n}", lambda b: f"l.x1.{b}")
    assert signals_of(out) == [
        Signal("v", ("x1.in", "x1.mid")),
        Signal("i", ("l.x1.l1",)),
        Signal("v", ("0",)),
    ]


def test_signals_of_is_unique_in_order() -> None:
    e = parse_expr("V(b) + V(a) * V(b) + I(v1) + V(a, b) + V(A)")
    assert signals_of(e) == [
        Signal("v", ("b",)),
        Signal("v", ("a",)),
        Signal("i", ("v1",)),
        Signal("v", ("a", "b")),
    ]


def test_numpy_and_int_parameter_values() -> None:
    import numpy as np

    out = substitute(parse_expr("a + b + c"), {"a": np.int64(2), "b": np.float32(0.5), "c": 1})
    assert out == Const(3.5)


def test_suggestions_for_misspelt_names() -> None:
    with pytest.raises(
        UnresolvedNameError, match=r"unknown function 'sqr' \(did you mean 'sqrt'\?\)"
    ):
        substitute(parse_expr("sqr(2)"), {})
    with pytest.raises(UnresolvedNameError, match=r"'emaxx' \(did you mean 'emax'\?\)"):
        substitute(parse_expr("emaxx * 2"), {"emax": 1.0, "emin": 0.1})
    with pytest.raises(UnresolvedNameError) as info:
        substitute(parse_expr("zzz * 2"), {"emax": 1.0})
    assert "did you mean" not in info.value.message
