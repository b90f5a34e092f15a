"""The numpy namespace for compiled expressions (batches of circuit variants).

compile.py generates the same source for both backends; with the numpy backend the names
in that source (`_sqrt`, `_where`, `_limit`, ...) resolve to the ufuncs and helpers here, so
every input may be an array and conditionals become np.where. Imported only when a numpy
function is built (numpy costs ~50 ms to import). Must not generate code itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from circsim.errors import NotSupportedError
from circsim.expr import builtins as bi


def _np_nint(x):
    t = np.trunc(x)
    return np.where(np.abs(x - t) >= 0.5, t + np.sign(x), t)


def _np_limit(x, lo, hi):
    return np.minimum(np.maximum(x, np.minimum(lo, hi)), np.maximum(lo, hi))


def _np_table_slope(x, xs, ys):
    if len(xs) < 2:
        return np.zeros(np.shape(x))
    slopes = np.diff(ys) / np.diff(xs)
    k = np.searchsorted(xs, x, side="right") - 1
    inside = (x >= xs[0]) & (x < xs[-1])
    return np.where(inside, slopes[np.clip(k, 0, len(slopes) - 1)], 0.0)


def _np_split(pts):
    xs = np.stack(np.broadcast_arrays(*pts[0::2]))
    ys = np.stack(np.broadcast_arrays(*pts[1::2]))
    return xs, ys


def _np_table_dyn(x, *pts):
    xs, ys = _np_split(pts)
    if xs.ndim > 1:
        raise NotSupportedError("not supported yet: table() points that vary across a batch")
    if np.any(np.diff(xs) <= 0) or np.any(np.isnan(xs)):
        return np.full(np.shape(x), np.nan)
    return np.interp(x, xs, ys)


def _np_table_slope_dyn(x, *pts):
    xs, ys = _np_split(pts)
    if xs.ndim > 1:
        raise NotSupportedError("not supported yet: table() points that vary across a batch")
    if np.any(np.diff(xs) <= 0) or np.any(np.isnan(xs)):
        return np.full(np.shape(x), np.nan)
    return _np_table_slope(x, xs, ys)


def _np_shape(*xs) -> tuple[int, ...]:
    return np.broadcast_shapes(*(np.shape(x) for x in xs))


def _np_full(x, shape):
    return np.array(np.broadcast_to(x, shape), dtype=float)


NAMESPACE: dict[str, Any] = {
    "_sqrt": np.sqrt,
    "_exp": np.exp,
    "_log": np.log,
    "_log10": np.log10,
    "_sin": np.sin,
    "_cos": np.cos,
    "_tan": np.tan,
    "_asin": np.arcsin,
    "_acos": np.arccos,
    "_atan": np.arctan,
    "_sinh": np.sinh,
    "_asinh": np.arcsinh,
    "_acosh": np.arccosh,
    "_atanh": np.arctanh,
    "_cosh": np.cosh,
    "_tanh": np.tanh,
    "_atan2": np.arctan2,
    "_pow": np.power,
    "_abs": np.abs,
    "_fmod": np.fmod,
    "_floor": np.floor,
    "_ceil": np.ceil,
    "_trunc": np.trunc,
    "_sgn": np.sign,
    "_nint": _np_nint,
    "_limit": _np_limit,
    "_sqrt_deriv": lambda x: 0.5 / np.sqrt(np.maximum(x, bi.SQRT_DERIV_FLOOR)),
    "_minimum": np.minimum,
    "_maximum": np.maximum,
    "_where": np.where,
    "_land": np.logical_and,
    "_lor": np.logical_or,
    "_lnot": np.logical_not,
    "_interp": np.interp,
    "_table_slope": _np_table_slope,
    "_table_dyn": _np_table_dyn,
    "_table_slope_dyn": _np_table_slope_dyn,
    "_asarray": np.asarray,
    "_shape": _np_shape,
    "_full": _np_full,
    "_errstate": np.errstate,
    "_float64": np.float64,
    "_array": np.array,
}
