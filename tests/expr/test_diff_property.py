"""diff on random smooth expressions against complex-step differentiation.

The oracle is independent of circsim's derivative rules: a ten-line complex interpreter of
the tree gives f'(x) = Im f(x + ih) / h, exact to rounding for analytic functions.
"""

from __future__ import annotations

import cmath
import math

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from circsim.expr import Binary, Call, Const, Name, Signal, Unary, compile_expr, diff

VA = Signal("v", ("a",))
ONE = Const(1.0)
_F1 = {
    "sin": cmath.sin,
    "cos": cmath.cos,
    "exp": cmath.exp,
    "atan": cmath.atan,
    "tanh": cmath.tanh,
    "sinh": cmath.sinh,
    "cosh": cmath.cosh,
}


def cvalue(e, z: complex, t: float) -> complex:
    if isinstance(e, Const):
        return complex(e.value)
    if isinstance(e, Signal):
        return z
    if isinstance(e, Name):
        return complex(t)
    if isinstance(e, Unary):
        return -cvalue(e.arg, z, t)
    if isinstance(e, Binary):
        a = cvalue(e.left, z, t)
        if e.op == "**":
            return a ** int(e.right.value)
        b = cvalue(e.right, z, t)
        return {"+": a + b, "-": a - b, "*": a * b}[e.op] if e.op != "/" else a / b
    if e.func == "log":  # log(1 + g*g)
        return cmath.log(cvalue(e.args[0], z, t))
    if e.func == "sqrt":
        return cmath.sqrt(cvalue(e.args[0], z, t))
    if e.func == "pow":
        return cvalue(e.args[0], z, t) ** int(e.args[1].value)
    return _F1[e.func](cvalue(e.args[0], z, t))


def _positive(g):
    return Binary("+", ONE, Binary("*", g, g))


smooth = st.recursive(
    st.builds(Const, st.floats(-2, 2)) | st.just(VA) | st.just(Name("time")),
    lambda ch: st.one_of(
        st.builds(Unary, st.just("-"), ch),
        st.builds(Binary, st.sampled_from(["+", "-", "*", "/"]), ch, ch),
        st.builds(lambda a, k: Binary("**", a, Const(float(k))), ch, st.integers(-2, 3)),
        st.builds(lambda a, k: Call("pow", (a, Const(float(k)))), ch, st.integers(0, 3)),
        st.builds(lambda f, a: Call(f, (a,)), st.sampled_from(sorted(_F1)), ch),
        st.builds(lambda f, a: Call(f, (_positive(a),)), st.sampled_from(["log", "sqrt"]), ch),
    ),
    max_leaves=10,
)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(smooth, st.floats(-2, 2), st.floats(0, 1))
def test_diff_matches_complex_step(e, x: float, t: float) -> None:
    # Tiny nonzero inputs only test underflow in x*x (e.g. d(x/x) = 1/x - x/(x*x)).
    assume((x == 0.0 or abs(x) > 1e-6) and (t == 0.0 or t > 1e-6))
    h = 1e-20
    try:
        ref = cvalue(e, complex(x, h), t).imag / h
        val = cvalue(e, complex(x, 0.0), t).real
    except (ZeroDivisionError, OverflowError, ValueError):
        assume(False)
    assume(math.isfinite(ref) and math.isfinite(val) and abs(ref) < 1e12 and abs(val) < 1e12)
    c = compile_expr(e, [VA])
    v, (g,) = c.value_and_grad(t, [x])
    assert v == val or abs(v - val) <= 1e-9 * max(1.0, abs(val))
    assert abs(g - ref) <= 1e-7 * max(1.0, abs(ref)), (g, ref)
    # and with respect to time, the same oracle with the roles swapped
    dt = compile_expr(diff(e, "time"), [VA]).value(t, [x])
    swapped = _swap(e)
    ref_t = cvalue(swapped, complex(t, h), x).imag / h
    if math.isfinite(ref_t) and abs(ref_t) < 1e12:
        assert abs(dt - ref_t) <= 1e-7 * max(1.0, abs(ref_t)), (dt, ref_t)


def _swap(e):
    """e with V(a) and time exchanged (so cvalue differentiates by time)."""
    from circsim.expr.nodes import children, with_children

    if isinstance(e, Signal):
        return Name("time")
    if isinstance(e, Name):
        return VA
    return with_children(e, tuple(_swap(k) for k in children(e)))
