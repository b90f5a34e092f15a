"""Derivatives against central finite differences; compiled code against evaluate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from circsim.errors import NotSupportedError, UnresolvedNameError
from circsim.expr import (
    Const,
    Signal,
    compile_expr,
    diff,
    evaluate,
    parse_expr,
)
from circsim.expr.nodes import children, with_children

VA = Signal("v", ("a",))
VB = Signal("v", ("b",))
IV = Signal("i", ("vs",))

# Each expression of V(a) (named X here) with points away from kinks and domain edges.
FUNCS = [
    ("abs(X)", [-1.3, 0.7]),
    ("sqrt(X)", [0.2, 4.0]),
    ("exp(X)", [-1.0, 0.5]),
    ("log(X)", [0.3, 5.0]),
    ("ln(X)", [0.3, 5.0]),
    ("log10(X)", [0.3, 5.0]),
    ("pow(X, 3)", [-1.2, 0.8]),
    ("pow(X, 2.5)", [0.4, 2.0]),
    ("pow(2, X)", [-1.0, 1.5]),
    ("pow(X, X)", [0.5, 1.7]),
    ("X ** 2", [-3.0, 1.0]),
    ("X ^ -1", [-3.0, 1.0]),
    ("pwr(X, 1.5)", [-1.7, 0.9]),
    ("pwr(X, 2)", [-1.7, 0.9]),
    ("pwr(1.5, X)", [-1.0, 0.6]),
    ("pwr(X, X)", [-0.7, 0.6]),
    ("pwrs(X, 1.5)", [-1.7, 0.9]),
    ("pwrs(X, 3)", [-1.7, 0.9]),
    ("pwrs(-2, X)", [0.3, 1.1]),
    ("pwrs(X, X)", [-0.7, 0.6]),
    ("sin(X)", [-1.0, 2.0]),
    ("cos(X)", [-1.0, 2.0]),
    ("tan(X)", [-1.0, 0.4]),
    ("asin(X)", [-0.5, 0.8]),
    ("acos(X)", [-0.5, 0.8]),
    ("atan(X)", [-3.0, 0.4]),
    ("arctan(X)", [-3.0, 0.4]),
    ("atan2(X, 2)", [-3.0, 0.4]),
    ("atan2(1.5, X)", [-3.0, 0.4]),
    ("atan2(X, X*X - 2)", [-3.0, 0.4]),
    ("sinh(X)", [-1.0, 2.0]),
    ("cosh(X)", [-1.0, 2.0]),
    ("tanh(X)", [-1.0, 2.0]),
    ("min(X, 1)", [0.5, 1.5]),
    ("min(2, X*X, 3 - X)", [0.5, 1.0, 2.0]),
    ("max(X, 1)", [0.5, 1.5]),
    ("max(-X, X*X, 0.5)", [-2.0, 0.3, 1.5]),
    ("limit(X, -1, 1)", [-2.0, 0.3, 1.5]),
    ("limit(X, 1, -1)", [-2.0, 0.3, 1.5]),
    ("limit(2, X, X + 1)", [0.0, 1.5, 3.0]),
    ("sgn(X) * X", [-2.0, 1.0]),
    ("stp(X) + u(X)", [-2.0, 1.0]),
    ("u2(X)", [-0.5, 0.4, 1.5]),
    ("uramp(X)", [-1.0, 2.0]),
    ("floor(X) + ceil(X) + int(X) + nint(X)", [-1.3, 0.2, 2.7]),
    ("mod(X, 0.7)", [0.3, 1.0, -0.5]),
    ("fmod(2.5, X)", [0.7, 1.1]),
    ("if(X > 0, X*X, -X)", [-1.0, 2.0]),
    ("X > 0 ? sin(X) : X**3", [-1.0, 2.0]),
    ("(X > 0 && X < 1) || X < -2 ? X : 2*X", [-3.0, -1.0, 0.5, 2.0]),
    ("!(X > 0) + X", [-1.0, 1.0]),
    ("table(X, -1, 2, 0, 0, 2, 5)", [-2.0, -0.5, 1.0, 3.0]),
    ("table(X*X, 0, 0, 1, 1, 4, 0)", [0.5, 1.5]),
    ("(X + 1) / (X*X + 2)", [-1.0, 0.0, 3.0]),
    ("1 / X", [-1.0, 2.0]),
    ("-X - 2*X + X*3 - 4/X", [-1.0, 2.0]),
    ("exp(-X*X/2) * cos(3*X)", [-1.0, 0.4]),
]


def _with_x(text: str) -> str:
    return text.replace("X", "V(a)")


def _fd(f, x: float, h: float = 1e-6) -> float:
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize(("text", "points"), FUNCS)
def test_derivative_matches_finite_difference(text: str, points: list[float]) -> None:
    e = parse_expr(_with_x(text))
    c = compile_expr(e, [VA])
    d = diff(e, VA)
    for x in points:
        value, (grad,) = c.value_and_grad(0.0, [x])
        assert value == pytest.approx(c.value(0.0, [x]), rel=1e-14, abs=1e-15)
        numeric = _fd(lambda v: c.value(0.0, [v]), x)
        assert grad == pytest.approx(numeric, rel=1e-6, abs=1e-7), (text, x)
        # diff's tree, run by the interpreter, agrees with the compiled gradient
        assert evaluate(_bind(d, x)) == pytest.approx(grad, rel=1e-12, abs=1e-14)


def _bind(e, x: float):
    """e with V(a) replaced by the constant x (so evaluate can interpret it)."""
    if isinstance(e, Signal):
        return Const(x)
    return with_children(e, tuple(_bind(k, x) for k in children(e)))


@pytest.mark.parametrize(("text", "points"), FUNCS)
def test_compiled_value_matches_evaluate(text: str, points: list[float]) -> None:
    for x in points:
        c = compile_expr(parse_expr(_with_x(text)), [VA])
        const = parse_expr(text.replace("X", f"({x!r})"))
        assert c.value(0.0, [x]) == pytest.approx(evaluate(const), rel=1e-13, abs=1e-15)


@pytest.mark.parametrize(("text", "points"), FUNCS)
def test_numpy_backend_matches_python(text: str, points: list[float]) -> None:
    e = parse_expr(_with_x(text))
    cp = compile_expr(e, [VA])
    cn = compile_expr(e, [VA], backend="numpy")
    xs = np.array(points)
    v, (g,) = cn.value_and_grad(0.0, [xs])
    assert v.shape == g.shape == xs.shape
    for k, x in enumerate(points):
        pv, (pg,) = cp.value_and_grad(0.0, [x])
        assert v[k] == pytest.approx(pv, rel=1e-13, abs=1e-15)
        assert g[k] == pytest.approx(pg, rel=1e-13, abs=1e-15)
    assert np.allclose(cn.value(0.0, [xs]), v, rtol=1e-14, atol=0)


def test_time_derivative_and_time_dependence() -> None:
    e = parse_expr("2 + sin(6.283185307179586*time) * V(a)")
    d = diff(e, "time")
    c = compile_expr(d, [VA])
    t, x = 0.1, 3.0
    assert c.value(t, [x]) == pytest.approx(6.283185307179586 * math.cos(0.6283185307179586) * x)
    ce = compile_expr(e, [VA])
    assert ce.time_dependent
    assert not compile_expr(parse_expr("V(a)*2"), [VA]).time_dependent


def test_two_inputs_and_order() -> None:
    e = parse_expr("V(a)*V(b) + 3*I(vs)")
    c = compile_expr(e, [IV, VB, VA])
    v, g = c.value_and_grad(0.0, [2.0, 5.0, 7.0])
    assert v == 7 * 5 + 6
    assert g == [3.0, 7.0, 5.0]
    assert c.inputs == (IV, VB, VA)
    assert not c.is_affine


@pytest.mark.parametrize(
    ("text", "affine"),
    [
        ("3*V(a) - V(b)/2 + 1", True),
        ("(1 + sin(time)) * (V(a) - V(b)) + time", True),
        ("time > 0.5 ? V(a) : 2*V(b)", True),
        ("if(time > 0.5, V(a), 0)", True),
        ("-(V(a) + 2)", True),
        ("5", True),
        ("V(a) * V(b)", False),
        ("stp(V(a)) * 2", False),
        ("V(a) > 1 ? V(a) : 0", False),
        ("1 / V(a)", False),
        ("abs(V(a))", False),
        ("limit(V(a), 0, 1)", False),
    ],
)
def test_is_affine(text: str, affine: bool) -> None:
    e = parse_expr(text)
    c = compile_expr(e, [VA, VB])
    assert c.is_affine is affine
    if affine:
        rng = np.random.default_rng(1)
        for t in (0.2, 0.9):
            off, grad = c.coeffs(t)
            u = list(rng.normal(size=2))
            assert c.value(t, u) == pytest.approx(off + grad[0] * u[0] + grad[1] * u[1])
    else:
        with pytest.raises(ValueError):
            c.coeffs(0.0)


def test_runtime_domain_errors_give_inf_nan() -> None:
    c = compile_expr(parse_expr("1/V(a) + 0*V(b)"), [VA, VB])
    assert c.value(0.0, [0.0, 1.0]) == math.inf
    v, g = c.value_and_grad(0.0, [0.0, 1.0])
    assert v == math.inf and g[0] == -math.inf
    c = compile_expr(parse_expr("log(V(a)) + sqrt(V(a)) + pow(V(a), 0.5)"), [VA])
    assert math.isnan(c.value(0.0, [-1.0]))
    assert c.value(0.0, [4.0]) == pytest.approx(math.log(4) + 4)
    c = compile_expr(parse_expr("exp(V(a))"), [VA])
    assert c.value(0.0, [1000.0]) == math.inf
    assert isinstance(c.value(0.0, [1.0]), float)


def test_sqrt_derivative_is_finite_at_zero() -> None:
    c = compile_expr(parse_expr("sqrt(V(a))"), [VA])
    v, (g,) = c.value_and_grad(0.0, [0.0])
    assert v == 0.0 and math.isfinite(g) and g > 1e10


def test_compile_refuses() -> None:
    with pytest.raises(ValueError, match="not among the inputs"):
        compile_expr(parse_expr("V(a) + V(b)"), [VA])
    with pytest.raises(NotSupportedError, match="not supported yet: ddt"):
        compile_expr(parse_expr("ddt(V(a))"), [VA])
    with pytest.raises(NotSupportedError, match="sdt"):
        compile_expr(parse_expr("1 + sdt(V(a))"), [VA])
    with pytest.raises(NotSupportedError, match="hertz"):
        compile_expr(parse_expr("hertz * V(a)"), [VA])
    with pytest.raises(UnresolvedNameError, match="'k'"):
        compile_expr(parse_expr("k * V(a)"), [VA])
    with pytest.raises(UnresolvedNameError, match="'foo'"):
        compile_expr(parse_expr("foo(V(a))"), [VA])


def test_temp_and_pi() -> None:
    c = compile_expr(parse_expr("temp + pi"), [], temp=37.0)
    assert c.value(0.0, []) == 37.0 + math.pi
    assert compile_expr(parse_expr("temp"), []).value(0.0, []) == 27.0


def test_numpy_batch_over_time_and_inputs() -> None:
    e = parse_expr("(0.06 + 2.5*(time < 0.3 ? sin(pi*time/0.3) : 0)) * (V(a) - 5)")
    c = compile_expr(e, [VA], backend="numpy")
    t = np.linspace(0, 1, 7)
    v, (g,) = c.value_and_grad(t, [10.0])
    ref = compile_expr(e, [VA])
    for k in range(7):
        assert v[k] == pytest.approx(ref.value(float(t[k]), [10.0]))
        assert g[k] == pytest.approx(ref.value_and_grad(float(t[k]), [10.0])[1][0])
    off, grad = c.coeffs(t)
    assert np.allclose(off + grad[0] * 10.0, v)


def test_constant_expression_compiles() -> None:
    c = compile_expr(Const(4.0), [VA])
    assert c.value_and_grad(0.0, [1.0]) == (4.0, [0.0])
    cn = compile_expr(Const(4.0), [VA], backend="numpy")
    v, g = cn.value_and_grad(np.zeros(3), [np.ones(3)])
    assert v.tolist() == [4.0] * 3 and g[0].tolist() == [0.0] * 3


def test_negative_constants_keep_their_sign_in_generated_code() -> None:
    # A Const(-2) must not print as "-2.0 ** 2" (which Python reads as -(2.0 ** 2)).
    from circsim.expr import Binary

    e = Binary("**", Const(-2.0), Binary("+", Signal("v", ("a",)), Const(0.0)))
    c = compile_expr(e, [VA])
    assert c.value(0.0, [2.0]) == 4.0
    cn = compile_expr(e, [VA], backend="numpy")
    assert float(cn.value(0.0, [2.0])) == 4.0


def test_numpy_scalars_as_inputs_give_floats() -> None:
    c = compile_expr(parse_expr("1/(V(a) - time)"), [VA])
    v = c.value(np.float64(1.0), np.array([1.0]))
    assert v == math.inf and type(v) is float


@pytest.mark.parametrize(
    "text", ["pwrs(V(a), 0.5)", "pwr(V(a), 0.5)", "V(a) ** 0.5", "pow(V(a), 0.3)", "sqrt(V(a))"]
)
def test_fractional_power_slopes_are_finite_at_zero(text: str) -> None:
    # Valve laws like Q = k*pwrs(dp, 0.5) are evaluated at dp = 0 at the operating point.
    c = compile_expr(parse_expr(text), [VA])
    v, (g,) = c.value_and_grad(0.0, [0.0])
    assert v == 0.0 and math.isfinite(g) and g >= 0.0
    # and away from zero the slope is the exact one
    v, (g,) = c.value_and_grad(0.0, [0.25])
    b = 0.3 if "0.3" in text else 0.5
    assert g == pytest.approx(b * 0.25 ** (b - 1))


def test_table_with_points_that_collapse_gives_nan() -> None:
    # A table whose points come from another table that went nan must not crash.
    from circsim.expr import Call, Name, Unary

    t = Name("time")
    inner = Call("table", (Const(0.0), Const(0.0), Const(0.0), t, t))
    e = Unary("-", Call("table", (VA, inner, inner)))
    for backend in ("python", "numpy"):
        c = compile_expr(e, [VA], backend=backend)
        v, g = c.value_and_grad(0.0, [0.0])
        assert math.isnan(v) and math.isnan(g[0])
        assert math.isnan(compile_expr(inner, [], backend=backend).value(0.0, []))


def test_single_point_table() -> None:
    e = parse_expr("table(V(a), 1, 5)")
    for backend in ("python", "numpy"):
        c = compile_expr(e, [VA], backend=backend)
        for x in (0.0, 1.0, 2.0):
            v, (g,) = c.value_and_grad(0.0, [x])
            assert v == 5.0 and g == 0.0


def test_table_points_depending_on_the_input_are_refused() -> None:
    with pytest.raises(NotSupportedError, match="table"):
        compile_expr(parse_expr("table(1, 0, 0, V(a), 1)"), [VA])


def test_trees_and_compiled_expressions_pickle_across_processes(tmp_path) -> None:
    # Sweeps may run in worker processes: a tree unpickled where str hashes differ must still
    # hash like a fresh tree, and a CompiledExpr is rebuilt from its tree.
    import os
    import pickle
    import subprocess
    import sys

    e = parse_expr("V(a) * sin(time) + limit(I(vs), 0, 1)")
    c = compile_expr(e, [VA, IV], backend="python")
    (tmp_path / "x.pkl").write_bytes(pickle.dumps((e, c)))
    script = (
        "import pickle, sys\n"
        "from circsim.expr import parse_expr, Signal\n"
        f"e, c = pickle.loads(open({str(tmp_path / 'x.pkl')!r}, 'rb').read())\n"
        "fresh = parse_expr('V(a) * sin(time) + limit(I(vs), 0, 1)')\n"
        "assert {fresh: 1}[e] == 1 and hash(fresh) == hash(e)\n"
        "v, g = c.value_and_grad(0.5, [2.0, 0.5])\n"
        "print(v, g[0], g[1])\n"
    )
    env = dict(os.environ, PYTHONHASHSEED="12345")
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=60
    )
    assert out.returncode == 0, out.stderr
    v, g0, g1 = map(float, out.stdout.split())
    assert (v, [g0, g1]) == c.value_and_grad(0.5, [2.0, 0.5])
