"""Behavioural expressions: parse, substitute, differentiate, print and compile.

Used by the netlist front end (`{...}` values, `.PARAM`, `.FUNC`) and by the simulation
engine (E/G `VALUE={...}`, B sources, expression-valued R/C/L). Usage:

    from circsim.expr import parse_expr, substitute, compile_expr, FuncDef, Signal
    e = parse_expr("{Emax*V(lv)/(1+k*time)}", pos)      # pos: SourcePos of the text's 1st char
    f = FuncDef("sq", ("x",), parse_expr("x*x"))          # from `.FUNC sq(x) {x*x}`
    e = substitute(e, {"emax": 2.5, "k": parse_expr("sq(0.5)")}, {"sq": f})  # -> constants,
    #   signals and time/temp only; unknown names -> UnresolvedNameError (all at once)
    value = evaluate(substitute(parse_expr("2*pi*fc"), {"fc": 1e3}), pos=pos)  # .PARAM values
    c = compile_expr(e, signals_of(e), temp=27.0)         # inputs: the Signals, in your order
    y = c.value(t, [v_lv]);  y, grad = c.value_and_grad(t, [v_lv])   # floats; exact partials
    if c.is_affine: offset, grad = c.coeffs(t)            # stamp once per time step
    cb = compile_expr(e, c.inputs, backend="numpy")       # same API over arrays (batches)
    rename_signals(e, lambda n: f"x1.{n}", lambda b: f"x1.{b}")   # subcircuit flattening
    to_text(e) reads back with parse_expr; diff(e, Signal("v", ("lv",))) or diff(e, "time").

Errors: NetlistSyntaxError (column of the bad character), UnresolvedNameError, ElaborationError
(domain errors in evaluate, .FUNC recursion, too deep), NotSupportedError (ddt/sdt/hertz).
Compiled functions never raise on 1/0 or log(-1): they return inf/nan. BUILTIN_FUNCTIONS maps
each built-in name to its (min, max) argument count (a .FUNC must not reuse these names).
"""

from circsim.expr.analysis import depends_on_time, free_names, rename_signals, signals_of
from circsim.expr.builtins import ARITY as BUILTIN_FUNCTIONS
from circsim.expr.compile import CompiledExpr, compile_expr
from circsim.expr.diff import diff
from circsim.expr.evaluate import evaluate
from circsim.expr.nodes import (
    Binary,
    Call,
    Const,
    Expr,
    FuncDef,
    Name,
    Signal,
    Ternary,
    Unary,
)
from circsim.expr.parser import parse_expr
from circsim.expr.printer import to_text
from circsim.expr.substitute import substitute

__all__ = [
    "BUILTIN_FUNCTIONS",
    "Binary",
    "Call",
    "CompiledExpr",
    "Const",
    "Expr",
    "FuncDef",
    "Name",
    "Signal",
    "Ternary",
    "Unary",
    "compile_expr",
    "depends_on_time",
    "diff",
    "evaluate",
    "free_names",
    "parse_expr",
    "rename_signals",
    "signals_of",
    "substitute",
    "to_text",
]
