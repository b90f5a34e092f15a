"""Substituted tree -> fast callables for the simulation engine, with exact derivatives.

`compile_expr` generates Python source once (common subexpressions hoisted into locals),
compiles it with `compile()` and keeps the functions; nothing walks the tree at run time.
The partial derivatives come from `diff`. Two backends share one code generator:

- "python" (default): floats in, floats out, using the `math` module. Division by zero or a
  math domain error raises inside the fast path; the call is then redone once by the numpy
  backend, which follows IEEE rules, so the caller gets inf/nan instead of an exception
  (the engine detects non-finite values and reports them with context).
- "numpy": t and each input may be numpy arrays (a batch of circuit variants); conditionals
  become np.where, results are broadcast to the common shape of the inputs.

This module does not resolve parameters (substitute first) and does no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from circsim.errors import NotSupportedError, UnresolvedNameError
from circsim.expr import builtins as bi
from circsim.expr.analysis import depends_on_time, signals_of, walk
from circsim.expr.depth import deep
from circsim.expr.diff import diff
from circsim.expr.nodes import (
    COMPARISONS,
    Binary,
    Call,
    Const,
    Expr,
    Name,
    Signal,
    Ternary,
    Unary,
    children,
)

_CMP_PY = {"==": "==", "!=": "!=", "<": "<", "<=": "<=", ">": ">", ">=": ">="}

# One-argument functions that map to a namespace function of the same spelling in both
# backends (math.* for python, the numpy ufunc for numpy).
_SIMPLE1 = {
    "sqrt": "_sqrt",
    "exp": "_exp",
    "log": "_log",
    "ln": "_log",
    "log10": "_log10",
    "sin": "_sin",
    "cos": "_cos",
    "tan": "_tan",
    "asin": "_asin",
    "acos": "_acos",
    "atan": "_atan",
    "arctan": "_atan",
    "sinh": "_sinh",
    "asinh": "_asinh",
    "acosh": "_acosh",
    "atanh": "_atanh",
    "cosh": "_cosh",
    "tanh": "_tanh",
    "sgn": "_sgn",
    "nint": "_nint",
    "sqrt_deriv": "_sqrt_deriv",
}


def _py_pwrs(x: float, y: float) -> float:
    return bi.sgn(x) * math.pow(abs(x), y)


def _py_table_dyn(x: float, *pts: float) -> float:
    xs, ys = pts[0::2], pts[1::2]
    if any(not b > a for a, b in zip(xs, xs[1:], strict=False)):
        return math.nan
    return bi.table_value(x, xs, ys)


def _py_table_slope_dyn(x: float, *pts: float) -> float:
    xs, ys = pts[0::2], pts[1::2]
    if any(not b > a for a, b in zip(xs, xs[1:], strict=False)):
        return math.nan
    return bi.table_slope(x, xs, ys)


_PY_NS: dict[str, Any] = {
    "_sqrt": math.sqrt,
    "_exp": math.exp,
    "_log": math.log,
    "_log10": math.log10,
    "_sin": math.sin,
    "_cos": math.cos,
    "_tan": math.tan,
    "_asin": math.asin,
    "_acos": math.acos,
    "_atan": math.atan,
    "_sinh": math.sinh,
    "_asinh": math.asinh,
    "_acosh": math.acosh,
    "_atanh": math.atanh,
    "_cosh": math.cosh,
    "_tanh": math.tanh,
    "_atan2": math.atan2,
    "_pow": math.pow,
    "_pwrs": _py_pwrs,
    "_fmod": math.fmod,
    "_floor": bi.ffloor,
    "_ceil": bi.fceil,
    "_trunc": bi.ftrunc,
    "_sgn": bi.sgn,
    "_nint": bi.nint,
    "_limit": bi.limit,
    "_sqrt_deriv": bi.sqrt_deriv,
    "_table_dyn": _py_table_dyn,
    "_table_slope_dyn": _py_table_slope_dyn,
    "_inf": math.inf,
    "_nan": math.nan,
}


# Python's parser refuses code nested ~200 parentheses deep: a subtree whose generated code
# spans this many tree levels is put into a local first.
_CUT = 16


class _Gen:
    """Generates the body of one function: a list of `_tN = ...` lines and result code."""

    def __init__(self, backend: str, inputs: Sequence[Signal], ns: dict[str, Any], temp: float):
        self.np = backend == "numpy"
        self.index = {s: k for k, s in enumerate(inputs)}
        self.ns = ns
        self.temp = temp
        self.lines: list[str] = []
        self.temps: dict[Expr, str] = {}
        self.shared: set[Expr] = set()
        self.span: dict[int, int] = {}  # id(node) -> tree levels its code spans (0: a name)

    def plan(self, roots: Sequence[Expr]) -> None:
        """Mark the non-trivial subtrees used more than once (common subexpressions)."""
        count: dict[Expr, int] = {}
        stack = list(roots)
        while stack:
            e = stack.pop()
            if isinstance(e, Const | Name | Signal):
                continue
            n = count.get(e, 0) + 1
            count[e] = n
            if n == 1:
                stack.extend(children(e))
        self.shared = {e for e, n in count.items() if n > 1}

    def const(self, v: float) -> str:
        if self.np:
            name = f"_k{len(self.ns)}"
            self.ns[name] = self.ns["_float64"](v)
            return name
        if math.isnan(v):
            return "_nan"
        if math.isinf(v):
            return "_inf" if v > 0 else "(-_inf)"
        # Parenthesised: "-2.0 ** 2" would be -(2.0 ** 2) in Python.
        return f"({v!r})" if math.copysign(1.0, v) < 0 else repr(float(v))

    def value(self, e: Expr) -> str:
        if e in self.temps:
            return self.temps[e]
        code = self._value(e)
        kids = children(e)
        h = 1 + max(self.span.get(id(k), 0) for k in kids) if kids else 0
        if kids and (e in self.shared or h >= _CUT):
            name = f"_t{len(self.temps)}"
            self.lines.append(f"{name} = {code}")
            self.temps[e] = name
            self.span[id(e)] = 0
            return name
        self.span[id(e)] = h
        return code

    def cond(self, e: Expr) -> str:
        """Code for `e != 0` as a boolean (a bool array for numpy)."""
        if e in self.temps or e in self.shared:
            return f"({self.value(e)} != 0.0)"
        code = self.raw_cond(e)
        kids = children(e)
        h = 1 + max(self.span.get(id(k), 0) for k in kids) if kids else 0
        if h >= _CUT:  # a long && / || chain: keep the boolean in a local
            name = f"_b{len(self.lines)}"
            self.lines.append(f"{name} = {code}")
            self.span[id(e)] = 0
            return name
        self.span[id(e)] = h
        return code

    def raw_cond(self, e: Expr) -> str:
        if isinstance(e, Binary) and e.op in COMPARISONS:
            return f"({self.value(e.left)} {_CMP_PY[e.op]} {self.value(e.right)})"
        if isinstance(e, Binary) and e.op in ("&&", "||"):
            a, b = self.cond(e.left), self.cond(e.right)
            if self.np:
                return f"{'_land' if e.op == '&&' else '_lor'}({a}, {b})"
            return f"({a} {'and' if e.op == '&&' else 'or'} {b})"
        if isinstance(e, Unary) and e.op == "!":
            c = self.cond(e.arg)
            return f"_lnot({c})" if self.np else f"(not {c})"
        return f"({self.value(e)} != 0.0)"

    def select(self, c: str, a: str, b: str) -> str:
        if self.np:
            return f"_where({c}, {a}, {b})"
        return f"({a} if {c} else {b})"

    def _value(self, e: Expr) -> str:
        if isinstance(e, Const):
            if type(e) is _Slot:  # a template's constant: read from the namespace
                return f"_p{int(e.value)}"
            return self.const(e.value)
        if isinstance(e, Signal):
            return f"u{self.index[e]}"
        if isinstance(e, Name):
            if e.name == "time":
                return "t"
            if e.name == "temp":
                return self.const(self.temp)
            if e.name == "pi":
                return self.const(math.pi)
            raise UnresolvedNameError(f"unknown parameter '{e.name}'")
        if isinstance(e, Unary):
            if e.op == "-":
                return f"(-{self.value(e.arg)})"
            if e.op == "+":
                return self.value(e.arg)
            return self.select(self.raw_cond(e), self.const(1.0), self.const(0.0))
        if isinstance(e, Ternary):
            return self.select(self.cond(e.cond), self.value(e.a), self.value(e.b))
        if isinstance(e, Binary):
            op = e.op
            if op in COMPARISONS or op in ("&&", "||"):
                return self.select(self.raw_cond(e), self.const(1.0), self.const(0.0))
            a = self.value(e.left)
            if op == "**":
                return self.power(a, e.right)
            return f"({a} {op} {self.value(e.right)})"
        if isinstance(e, Call):
            return self.call(e)
        raise TypeError(f"not an expression node: {e!r}")

    def power(self, a: str, exponent: Expr) -> str:
        if (
            not self.np
            and type(exponent) is Const
            and float(exponent.value).is_integer()
            and abs(exponent.value) <= 64
        ):
            # float ** int never gives a complex number, unlike float ** float.
            return f"({a} ** {int(exponent.value)})"
        return f"_pow({a}, {self.value(exponent)})"

    def call(self, e: Call) -> str:
        f, args = e.func, e.args
        if f in bi.STATEFUL:
            raise NotSupportedError(
                f"not supported yet: {f}() in a behavioural expression (it needs simulator state)"
            )
        if f not in bi.ARITY:
            raise UnresolvedNameError(f"unknown function '{f}'")
        if f == "if":
            return self.select(self.cond(args[0]), self.value(args[1]), self.value(args[2]))
        if f == "table" or f == "table_slope":
            return self.table(f, args)
        return self.builtin(f, args, [self.value(a) for a in args])

    def builtin(self, f: str, args: tuple[Expr, ...], v: list[str]) -> str:
        """Code of built-in `f` on argument code `v` (args: their trees), for this backend."""
        np_ = self.np
        if f in _SIMPLE1:
            return f"{_SIMPLE1[f]}({v[0]})"
        if f == "abs":
            return f"_abs({v[0]})" if np_ else f"abs({v[0]})"
        if f == "pow":
            return self.power(v[0], args[1])
        if f == "pwr":
            return f"_pow({'_abs' if np_ else 'abs'}({v[0]}), {v[1]})"
        if f == "pwrs":
            if np_:
                return f"(_sgn({v[0]}) * _pow(_abs({v[0]}), {v[1]}))"
            return f"_pwrs({v[0]}, {v[1]})"
        if f == "atan2":
            return f"_atan2({v[0]}, {v[1]})"
        if f in ("min", "max"):
            if np_:
                fn = "_minimum" if f == "min" else "_maximum"
                code = v[-1]
                for x in reversed(v[:-1]):
                    code = f"{fn}({x}, {code})"
                return code
            return f"{f}({', '.join(v)})"
        if f == "limit":
            return f"_limit({v[0]}, {v[1]}, {v[2]})"
        if f in ("stp", "u"):
            return self.select(f"({v[0]} > 0.0)", self.const(1.0), self.const(0.0))
        if f == "u2":
            return f"_limit({v[0]}, {self.const(0.0)}, {self.const(1.0)})"
        if f == "uramp":
            return f"_maximum({v[0]}, 0.0)" if np_ else f"max({v[0]}, 0.0)"
        if f in ("floor", "ceil", "int"):
            fn = {"floor": "_floor", "ceil": "_ceil", "int": "_trunc"}[f]
            return f"{fn}({v[0]})"
        if f in ("mod", "fmod"):
            return f"_fmod({v[0]}, {v[1]})"
        raise NotSupportedError(f"not supported yet: {f}() in compiled expressions")

    def table(self, f: str, args: tuple[Expr, ...]) -> str:
        x = self.value(args[0])
        pts = args[1:]
        if all(isinstance(p, Const) for p in pts):
            xs, ys = bi.split_table([p.value for p in pts])  # type: ignore[union-attr]
            name = f"_tab{len(self.ns)}"
            if self.np:
                self.ns[name + "x"] = self.ns["_array"](xs)
                self.ns[name + "y"] = self.ns["_array"](ys)
                fn = "_interp" if f == "table" else "_table_slope"
                return f"{fn}({x}, {name}x, {name}y)"
            impl = bi.table_value if f == "table" else bi.table_slope
            self.ns[name] = lambda x, _xs=xs, _ys=ys, _f=impl: _f(x, _xs, _ys)
            return f"{name}({x})"
        fn = "_table_dyn" if f == "table" else "_table_slope_dyn"
        return f"{fn}({x}, {', '.join(self.value(p) for p in pts)})"


def _is_affine(e: Expr) -> bool:
    """True when e = c0(t) + sum c_k(t) u_k exactly (signals only in affine positions)."""
    with_signal = _signal_nodes(e)

    def free(x: Expr) -> bool:
        return id(x) not in with_signal

    def go(x: Expr) -> bool:
        if isinstance(x, Signal) or free(x):
            return True
        if isinstance(x, Unary):
            return x.op in ("-", "+") and go(x.arg)
        if isinstance(x, Binary):
            if x.op in ("+", "-"):
                return go(x.left) and go(x.right)
            if x.op == "*":
                return (free(x.left) and go(x.right)) or (free(x.right) and go(x.left))
            if x.op == "/":
                return free(x.right) and go(x.left)
            return False
        if isinstance(x, Ternary):
            return free(x.cond) and go(x.a) and go(x.b)
        if isinstance(x, Call) and x.func == "if":
            return free(x.args[0]) and go(x.args[1]) and go(x.args[2])
        return False

    return go(e)


def _signal_nodes(e: Expr) -> set[int]:
    """ids of the nodes of e that contain a Signal (one post-order pass)."""
    out: set[int] = set()
    seen: set[int] = set()
    stack: list[tuple[Expr, bool]] = [(e, False)]
    while stack:
        x, done = stack.pop()
        if done:
            if isinstance(x, Signal) or any(id(k) in out for k in children(x)):
                out.add(id(x))
        elif id(x) not in seen:
            seen.add(id(x))
            stack.append((x, True))
            stack.extend((k, False) for k in children(x))
    return out


def _check_names(expr: Expr) -> None:
    for n in walk(expr):
        if isinstance(n, Name) and n.name not in ("time", "temp", "pi"):
            if n.name == "hertz":
                raise NotSupportedError("not supported yet: 'hertz' (frequency-domain analysis)")
            raise UnresolvedNameError(
                f"unknown parameter '{n.name}' in a compiled expression (substitute first)"
            )
        if isinstance(n, Call) and n.func in bi.ARITY and not bi.arity_ok(n.func, len(n.args)):
            raise ValueError(
                f"{n.func}() takes {bi.arity_text(n.func)}, got {len(n.args)} (malformed tree)"
            )
        if isinstance(n, Call) and n.func in bi.STATEFUL:
            raise NotSupportedError(
                f"not supported yet: {n.func}() in a behavioural expression (it needs "
                "simulator state)"
            )


def _function(
    gen: _Gen, name: str, n: int, roots: Sequence[Expr], as_list: bool, uses_time: bool
) -> list[str]:
    """Source lines of `def name(t, u)` returning roots[0] or (roots[0], [roots[1:]])."""
    gen.plan(roots)
    outs = [gen.value(r) for r in roots]
    head = [f"def {name}(t, u):"]
    if gen.np:
        head.append("    t = _asarray(t, dtype=float)")
        head += [f"    u{k} = _asarray(u[{k}], dtype=float)" for k in range(n)]
        head.append(f"    _s = _shape(t{''.join(f', u{k}' for k in range(n))})")
        body = ["with _errstate(all='ignore'):"]
        outs = [f"_full({o}, _s)" for o in outs]
    else:
        # float(): numpy scalars would warn instead of raising, bypassing the IEEE fallback.
        if uses_time:
            head.append("    t = float(t)")
        if n:
            head.append(f"    {''.join(f'u{k}, ' for k in range(n))}= map(float, u)")
        body = ["try:"]
    body += ["    " + line for line in gen.lines]
    if as_list:
        body.append(f"    return ({outs[0]}, [{', '.join(outs[1:])}])")
    else:
        body.append(f"    return {outs[0]}")
    if not gen.np:
        body.append("except (ArithmeticError, ValueError):")
        body.append(f"    return {name}_fallback(t, u)")
    return head + ["    " + b for b in body]


class _Slot(Const):
    """A constant of a template tree (its value is the index of the constant)."""


def _literal_exponent(e: Expr) -> bool:
    """An exponent the python backend writes as a literal (`x ** 2`): kept in templates."""
    return type(e) is Const and float(e.value).is_integer() and abs(e.value) <= 64


def _template(roots: Sequence[Expr]) -> tuple[tuple[Expr, ...], list[float]] | None:
    """The roots with every constant replaced by a slot (equal subtrees stay equal, so the
    common subexpressions are those of the roots), and the constants in slot order; None
    when the code would depend on constant values beyond their slot (tables)."""
    values: list[float] = []
    memo: dict[Expr, Expr] = {}

    def go(e: Expr) -> Expr:
        hit = memo.get(e)
        if hit is not None:
            return hit
        if type(e) is Const:
            values.append(e.value)
            r: Expr = _Slot(float(len(values) - 1))
        elif isinstance(e, Name | Signal):
            r = e
        elif isinstance(e, Unary):
            r = Unary(e.op, go(e.arg))
        elif isinstance(e, Binary):
            right = e.right if e.op == "**" and _literal_exponent(e.right) else go(e.right)
            r = Binary(e.op, go(e.left), right)
        elif isinstance(e, Ternary):
            r = Ternary(go(e.cond), go(e.a), go(e.b))
        elif isinstance(e, Call):
            if e.func in ("table", "table_slope"):
                raise _NoTemplate
            args = list(e.args)
            for k, a in enumerate(args):
                args[k] = a if (e.func == "pow" and k == 1 and _literal_exponent(a)) else go(a)
            r = Call(e.func, tuple(args))
        else:
            raise _NoTemplate
        memo[e] = r
        return r

    try:
        return tuple(go(r) for r in roots), values
    except _NoTemplate:
        return None


class _NoTemplate(Exception):
    pass


# The python backend's generated code, by template (the trees with their constants as
# slots): the variants of a .STEP differ in constants only, so they compile once and bind
# their own constants into a fresh namespace.
_CODE: dict = {}


def _build(
    backend: str,
    inputs: Sequence[Signal],
    expr: Expr,
    grads: Sequence[Expr],
    temp: float,
    fallbacks: tuple[Callable, Callable] | None = None,
    uses_time: bool | None = None,
) -> tuple[Callable, Callable, str]:
    """Generate and compile `_value(t, u)` and `_vg(t, u)` in one source; return both."""
    if backend == "numpy":
        from circsim.expr.npbackend import NAMESPACE

        ns = dict(NAMESPACE)
    else:
        ns = dict(_PY_NS)
        assert fallbacks is not None
        ns["_value_fallback"], ns["_vg_fallback"] = fallbacks
    if uses_time is None:
        uses_time = depends_on_time(expr)  # d/du never brings in time
    n = len(inputs)
    tpl = _template((expr, *grads)) if backend == "python" else None
    if tpl is not None:
        roots, values = tpl
        key = (roots, tuple(inputs), temp, uses_time)
        hit = _CODE.get(key)
        ns.update({f"_p{k}": v for k, v in enumerate(values)})
        if hit is not None:
            code, source = hit
            exec(code, ns)  # noqa: S102 - compiled below from a checked tree
            return ns["_value"], ns["_vg"], source
        expr, grads = roots[0], roots[1:]
    lines = _function(_Gen(backend, inputs, ns, temp), "_value", n, [expr], False, uses_time)
    lines += _function(_Gen(backend, inputs, ns, temp), "_vg", n, [expr, *grads], True, uses_time)
    source = "\n".join(lines) + "\n"
    code = compile(source, f"<circsim expr {backend}>", "exec")
    if tpl is not None:
        if len(_CODE) >= _CACHE_SIZE:
            _CODE.pop(next(iter(_CODE)))
        _CODE[key] = (code, source)
    exec(code, ns)  # noqa: S102 - the source is generated above from a checked tree
    return ns["_value"], ns["_vg"], source


class CompiledExpr:
    """A behavioural expression compiled for fixed inputs; see compile_expr."""

    def __init__(
        self,
        expr: Expr,
        inputs: Sequence[Signal],
        backend: str,
        temp: float,
        facts: tuple[bool, bool] | None = None,
    ):
        self.expr = expr
        self.inputs: tuple[Signal, ...] = tuple(inputs)
        self.backend = backend
        self.temp = temp
        self.grads: tuple[Expr, ...] = tuple(diff(expr, s) for s in self.inputs)
        if facts is None:
            facts = (_is_affine(expr), depends_on_time(expr))
        self.is_affine: bool = facts[0]
        self.time_dependent: bool = facts[1]
        self._np: tuple[Callable, Callable] | None = None
        if backend == "numpy":
            self.value, self.value_and_grad, self.source = _build(
                "numpy", self.inputs, expr, self.grads, temp, uses_time=facts[1]
            )
        else:
            slow = (self._slow_value, self._slow_vg)
            self.value, self.value_and_grad, self.source = _build(
                "python", self.inputs, expr, self.grads, temp, slow, facts[1]
            )

    def _numpy(self) -> tuple[Callable, Callable]:
        if self._np is None:
            value, vg, _ = _build("numpy", self.inputs, self.expr, self.grads, self.temp)
            self._np = (value, vg)
        return self._np

    # The python backend's exception path: the same values with IEEE semantics.
    def _slow_value(self, t: float, u: Sequence[float]) -> float:
        return float(self._numpy()[0](float(t), [float(x) for x in u]))

    def _slow_vg(self, t: float, u: Sequence[float]) -> tuple[float, list[float]]:
        v, g = self._numpy()[1](float(t), [float(x) for x in u])
        return float(v), [float(x) for x in g]

    def coeffs(self, t: float) -> tuple[Any, list[Any]]:
        """(value at u = 0, gradient) at time t; exact only when is_affine."""
        if not self.is_affine:
            raise ValueError("coeffs() needs an affine expression (is_affine is False)")
        return self.value_and_grad(t, [0.0] * len(self.inputs))

    def __reduce__(self):
        # Generated functions do not pickle; a worker process recompiles from the tree.
        return (CompiledExpr, (self.expr, self.inputs, self.backend, self.temp))

    def __repr__(self) -> str:
        from circsim.expr.printer import to_text

        return f"CompiledExpr({to_text(self.expr)!r}, inputs={[str(s) for s in self.inputs]})"


@deep
def compile_expr(
    expr: Expr,
    inputs: Sequence[Signal],
    *,
    backend: str = "python",
    temp: float = 27.0,
) -> CompiledExpr:
    """Compile a substituted expression into value / value_and_grad functions of (t, u).

    `u[k]` is the value of `inputs[k]`; every signal of `expr` must be among the inputs
    (ValueError otherwise). `temp` is the value of the name `temp` (deg C).
    """
    if backend not in ("python", "numpy"):
        raise ValueError(f"unknown backend {backend!r} (python or numpy)")
    inputs = tuple(inputs)
    key = (expr, inputs, backend, temp)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    # What depends on the tree's structure only (its signals, names, affinity, time) is
    # the same for every tree of one template: checked once per template.
    tpl = _template((expr,))
    fkey = (tpl[0][0], inputs) if tpl is not None else None
    facts = _FACTS.get(fkey) if fkey is not None else None
    if facts is None:
        if len(set(inputs)) != len(inputs):
            raise ValueError(f"duplicate inputs in {[str(s) for s in inputs]}")
        missing = [s for s in signals_of(expr) if s not in set(inputs)]
        if missing:
            raise ValueError(
                f"signals {[str(s) for s in missing]} are not among the inputs "
                f"{[str(s) for s in inputs]}"
            )
        _check_names(expr)
        facts = (_is_affine(expr), depends_on_time(expr))
        if fkey is not None:
            if len(_FACTS) >= _CACHE_SIZE:
                _FACTS.pop(next(iter(_FACTS)))
            _FACTS[fkey] = facts
    compiled = CompiledExpr(expr, inputs, backend, temp, facts)
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))  # the oldest entry
    _CACHE[key] = compiled
    return compiled


# The variants of a .STEP (and a sweep's runs) compile the same expressions again and again:
# trees hash by structure in O(1), so the compiled functions are looked up instead.
_CACHE: dict = {}
_CACHE_SIZE = 2048
_FACTS: dict = {}  # template of a tree, inputs -> (is_affine, time_dependent)
