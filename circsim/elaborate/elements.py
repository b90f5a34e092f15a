"""Element cards -> circuit elements: R, C, L, K, D, S, W here; sources and controlled
sources in `sources.py` and `controlled.py`.

Each builder takes one card, the scope it is elaborated in (parameters, functions, the
subcircuit prefix and port map) and a context that resolves models and collects warnings,
and returns the `circsim.circuit` element with hierarchical lower-case names. What a card
may contain comes from the card's `Signature` in `circsim.registry` (declared with its
device). This module must not flatten subcircuits or touch files.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

from circsim.circuit import (
    Capacitor,
    Coupling,
    Diode,
    Element,
    Inductor,
    Model,
    Resistor,
    Switch,
    TransmissionLine,
)
from circsim.elaborate.cardfields import Split, split, take_nodes
from circsim.elaborate.expressions import Scope, field_number, field_value
from circsim.errors import NetlistError, NetlistSyntaxError, NotSupportedError, SourcePos
from circsim.netlist.deck import Card, Field, Word
from circsim.registry import card as signature


class Context(Protocol):
    def model(self, name: Word, letter: str, scope: Scope) -> Model: ...

    def warn(self, message: str, pos: SourcePos | None) -> None: ...

    def base_dir(self, card: Card) -> str: ...


def _check_keywords(card: Card, sp: Split, ctx: Context) -> None:
    """Keywords the card's signature does not list are ignored with a warning."""
    if not sp.keywords:  # most cards: no signature lookup
        return
    allowed = {p.name for p in signature(card.name[0]).keywords}
    for key, kv in sp.keywords.items():
        if key not in allowed:
            ctx.warn(f"{card.name}: parameter {key.upper()}= is not used; ignored", kv.pos)


def _extra(card: Card, fields: list[Field], what: str) -> None:
    if fields:
        raise NetlistSyntaxError(f"{card.name}: unexpected {what}", fields[0].pos)


def _tc(card: Card, sp: Split, scope: Scope) -> tuple[float, float]:
    tc1 = tc2 = 0.0
    if "tc" in sp.keywords:
        tc1 = field_number(sp.keywords["tc"].value, scope, "TC1")
        extra = sp.after.pop("tc", [])
        if extra:
            tc2 = field_number(extra[0], scope, "TC2")
            _extra(card, extra[1:], "field after TC=tc1,tc2")
    if "tc1" in sp.keywords:
        tc1 = field_number(sp.keywords["tc1"].value, scope, "TC1")
    if "tc2" in sp.keywords:
        tc2 = field_number(sp.keywords["tc2"].value, scope, "TC2")
    return tc1, tc2


def _value(card: Card, sp: Split, key: str, what: str, ctx: Context, scope: Scope) -> Any:
    """The main value: the first positional field or KEY=; a model name before it is
    PSPICE's `R1 a b RMOD 1k` form (the model is not used)."""
    pos = sp.positional
    if key in sp.keywords:
        if pos:
            raise NetlistSyntaxError(
                f"{card.name}: both a positional {what} and {key.upper()}= given", pos[0].pos
            )
        return field_value(sp.keywords[key].value, scope, what)
    if not pos:
        raise NetlistSyntaxError(f"{card.name}: expected a {what} value", card.end_pos)
    if (
        len(pos) >= 2
        and isinstance(pos[0], Word)
        and pos[0].value is None
        and pos[0].lower not in scope.params
    ):
        ctx.warn(
            f"{card.name}: model {pos[0].text} is not used (only the value counts)", pos[0].pos
        )
        pos = pos[1:]
    _extra(card, pos[1:], "field after the value")
    return field_value(pos[0], scope, what)


# ngspice's resistor length when the card gives none (measured with ngspice 39: RSH=100,
# DEFW=2u and no L give 500 ohm)
_R_LENGTH = 10e-6


def _r_model_word(sp: Split, scope: Scope) -> Word | None:
    """The positional word that names a .MODEL visible here, if any."""
    body = scope.body
    for f in sp.positional:
        # a word that starts with a letter is never a number (no parse needed)
        if (
            isinstance(f, Word)
            and f.text[0].isalpha()
            and body is not None
            and body.find_model(f.lower) is not None
            and f.lower not in scope.params
        ):
            return f
    return None


def _r_with_model(card: Card, sp: Split, scope: Scope, ctx: Context, word: Word) -> Any:
    """The resistance of `R … model …`: ngspice's R model (the value if given, else
    RSH·(L − 2·SHORT)/(W − 2·NARROW), else its R=) or PSPICE's RES model (the value times
    R=). The model's TC1/TC2 are the element's unless it gives its own."""
    model = ctx.model(word, "r", scope)
    rest = [f for f in sp.positional if f is not word]
    _extra(card, rest[1:], "field after the value")
    value = field_value(rest[0], scope, "resistance") if rest else None
    if "r" in sp.keywords:
        if value is not None:
            raise NetlistSyntaxError(
                f"{card.name}: both a positional resistance and R= given", rest[0].pos
            )
        value = field_value(sp.keywords["r"].value, scope, "resistance")
    p = model.params
    geometric = model.kind == "r" and value is None and p.get("rsh", 0.0) != 0.0
    for key in ("l", "w"):
        if key in sp.keywords and not geometric:
            ctx.warn(
                f"{card.name}: {key.upper()}= is used only with an R model's RSH and no "
                "value; ignored",
                sp.keywords[key].pos,
            )
    if model.kind == "res":
        if value is None:
            raise NetlistSyntaxError(f"{card.name}: expected a resistance value", card.end_pos)
        return _scale(value, p.get("r", 1.0))
    if value is not None:
        return value
    if geometric:
        length = _kw_number(sp, "l", scope, _R_LENGTH)
        width = _kw_number(sp, "w", scope, p.get("defw", 10e-6))
        eff_l = length - 2 * p.get("short", 0.0)
        eff_w = width - 2 * p.get("narrow", 0.0)
        if not (eff_l > 0 and eff_w > 0):
            raise NetlistError(
                f"{card.name}: the effective length ({eff_l:g} m) and width ({eff_w:g} m) "
                f"of model {model.name} must be positive (ngspice makes a zero width an "
                "open circuit, a negative one a negative resistance)",
                card.pos,
            )
        return p["rsh"] * eff_l / eff_w
    if "r" in p:
        return float(p["r"])
    raise NetlistSyntaxError(
        f"{card.name}: expected a resistance value (model {model.name} has neither RSH nor R)",
        card.end_pos,
    )


def _kw_number(sp: Split, key: str, scope: Scope, default: float) -> float:
    if key not in sp.keywords:
        return default
    return field_number(sp.keywords[key].value, scope, key.upper())


def build_r(card: Card, scope: Scope, ctx: Context) -> Element:
    sp = split(card, 2, "n+ n-")
    _check_keywords(card, sp, ctx)
    pos = sp.positional
    word = None
    # the usual `R a b 1k` needs no model lookup (the front end's speed is per card)
    if len(pos) != 1 or (isinstance(pos[0], Word) and pos[0].text[0] > "9"):  # a letter
        word = _r_model_word(sp, scope)
    model_tc: dict[str, float] = {}
    if word is not None:
        value = _r_with_model(card, sp, scope, ctx, word)
        model_tc = ctx.model(word, "r", scope).params
    else:
        if sp.keywords:
            for key in ("l", "w"):
                if key in sp.keywords:
                    ctx.warn(
                        f"{card.name}: {key.upper()}= is used only with an R model; ignored",
                        sp.keywords[key].pos,
                    )
        value = _value(card, sp, "r", "resistance", ctx, scope)
    if isinstance(value, float) and value == 0.0:
        raise NetlistError(f"{card.name}: resistance is zero", card.pos)
    factor = _scale_factor(card, sp, scope) / _multiplier(card, sp, scope)
    value = _scale(value, factor)
    ac = None
    if "ac" in sp.keywords:
        ac = field_number(sp.keywords["ac"].value, scope, "AC resistance") * factor
        if not isinstance(value, float):
            raise NotSupportedError(
                f"not supported yet: {card.name}: AC= on a behavioural resistor",
                sp.keywords["ac"].pos,
            )
        if not ac > 0:
            raise NetlistError(f"{card.name}: AC= must be positive", sp.keywords["ac"].value.pos)
    tc1, tc2 = _tc(card, sp, scope)
    if model_tc and "tc" not in sp.keywords and "tc1" not in sp.keywords:
        if "tc2" not in sp.keywords:
            tc1, tc2 = model_tc.get("tc1", 0.0), model_tc.get("tc2", 0.0)
    _extra(card, sum(sp.after.values(), []), "field")
    return Resistor(
        scope.element(card.name),
        tuple(scope.node(w.text) for w in sp.nodes),
        value=value,
        tc1=tc1,
        tc2=tc2,
        ac=ac,
        pos=card.pos,
    )


def _parasitics(
    card: Card, sp: Split, scope: Scope, nodes: tuple[str, ...], series: tuple[str, ...]
) -> tuple[tuple[str, str], list[Element]]:
    """LTspice's `Rser= Lser= Rpar= Cpar=` on an L or C as elements of their own: the
    series ones (in `series` order) between an internal node `<name>#ser` (`#ser2` for the
    second) and n−, the parallel ones across n+ n−. Returns the main element's nodes and
    the extra elements (named `<name>#rser`, `#lser`, `#rpar`, `#cpar`); a zero series or
    parallel-C value adds nothing, as in LTspice."""
    name = scope.element(card.name)
    vals = {}
    for key in ("rser", "lser", "rpar", "cpar"):
        if key in sp.keywords:
            v = field_number(sp.keywords[key].value, scope, key.upper())
            if v < 0 or (key == "rpar" and v == 0):
                raise NetlistError(
                    f"{card.name}: {key.upper()}= must be "
                    + ("positive" if key == "rpar" else "zero or positive"),
                    sp.keywords[key].value.pos,
                )
            vals[key] = v
    extra: list[Element] = []
    a, b = nodes
    chain = [k for k in series if vals.get(k)]
    # n+ -[main]- #ser -[first]- #ser2 -[second]- n-
    stops = [f"{name}#ser{'' if i == 0 else i + 1}" for i in range(len(chain))] + [b]
    for i, key in enumerate(chain):
        cls = Resistor if key == "rser" else Inductor
        extra.append(cls(f"{name}#{key}", (stops[i], stops[i + 1]), value=vals[key], pos=card.pos))
    main_b = stops[0]
    if "rpar" in vals:
        extra.append(Resistor(f"{name}#rpar", (a, b), value=vals["rpar"], pos=card.pos))
    if vals.get("cpar"):
        extra.append(Capacitor(f"{name}#cpar", (a, b), value=vals["cpar"], pos=card.pos))
    return (a, main_b), extra


def build_c(card: Card, scope: Scope, ctx: Context) -> Element | list[Element]:
    sp = split(card, 2, "n+ n-")
    _check_keywords(card, sp, ctx)
    nodes = tuple(scope.node(w.text) for w in sp.nodes)
    extra: list[Element] = []
    if sp.keywords:
        nodes, extra = _parasitics(card, sp, scope, nodes, ("rser", "lser"))
    ic = _ic(sp, scope, "initial voltage")
    _unused_tc(card, sp, scope, ctx)
    _extra(card, sum(sp.after.values(), []), "field")
    m = _multiplier(card, sp, scope)
    if "q" in sp.keywords:
        if sp.positional or "c" in sp.keywords:
            raise NetlistSyntaxError(
                f"{card.name}: give either Q= (charge form) or a capacitance", sp.keywords["q"].pos
            )
        from circsim.elaborate.expressions import to_expr

        charge = to_expr(field_value(sp.keywords["q"].value, scope, "charge expression"))
        charge = _scale(charge, m * _scale_factor(card, sp, scope))
        main = Capacitor(
            scope.element(card.name), nodes, value=None, charge=charge, ic=ic, pos=card.pos
        )
        return [main, *extra] if extra else main
    value = _scale(
        _value(card, sp, "c", "capacitance", ctx, scope), m * _scale_factor(card, sp, scope)
    )
    _not_negative(card, value, "capacitance")
    main = Capacitor(scope.element(card.name), nodes, value=value, ic=ic, pos=card.pos)
    return [main, *extra] if extra else main


def build_l(card: Card, scope: Scope, ctx: Context) -> Element | list[Element]:
    sp = split(card, 2, "n+ n-")
    _check_keywords(card, sp, ctx)
    nodes = tuple(scope.node(w.text) for w in sp.nodes)
    extra: list[Element] = []
    if sp.keywords:
        nodes, extra = _parasitics(card, sp, scope, nodes, ("rser",))
    ic = _ic(sp, scope, "initial current")
    _unused_tc(card, sp, scope, ctx)
    _extra(card, sum(sp.after.values(), []), "field")
    value = _value(card, sp, "l", "inductance", ctx, scope)
    value = _scale(value, _scale_factor(card, sp, scope) / _multiplier(card, sp, scope))
    _not_negative(card, value, "inductance")
    main = Inductor(scope.element(card.name), nodes, value=value, ic=ic, pos=card.pos)
    return [main, *extra] if extra else main


def _not_negative(card: Card, value: Any, what: str) -> None:
    # a negative constant C or L has no physical reading here (a compliance or an inertance)
    # and makes the transient unstable; an expression is the model's own business
    if isinstance(value, float) and value < 0:
        raise NetlistError(f"{card.name}: {what} is negative ({value:g})", card.pos)


def _multiplier(card: Card, sp: Split, scope: Scope) -> float:
    """ngspice/PSPICE `M=n`: n elements in parallel."""
    return _positive_factor(card, sp, scope, "m", "M (multiplier)")


def _scale_factor(card: Card, sp: Split, scope: Scope) -> float:
    """ngspice's `scale=s`: the element's value times s (R, C and L alike)."""
    return _positive_factor(card, sp, scope, "scale", "SCALE")


def _positive_factor(card: Card, sp: Split, scope: Scope, key: str, label: str) -> float:
    """The element's `key=` factor (1 when absent), refused unless positive."""
    if key not in sp.keywords:
        return 1.0
    value = sp.keywords[key].value
    f = field_number(value, scope, label)
    if not f > 0:
        raise NetlistError(f"{card.name}: {key.upper()}= must be positive", value.pos)
    return f


def _scale(value: Any, factor: float) -> Any:
    if factor == 1.0 or value is None:
        return value
    if isinstance(value, float):
        return value * factor
    from circsim.expr import Binary, Const

    return Binary("*", value, Const(factor))


def _unused_tc(card: Card, sp: Split, scope: Scope, ctx: Context) -> None:
    tc1, tc2 = _tc(card, sp, scope)
    if tc1 or tc2:
        ctx.warn(
            f"{card.name}: temperature coefficients are not simulated on this element", card.pos
        )


def _ic(sp: Split, scope: Scope, what: str) -> float | None:
    if "ic" in sp.keywords:
        return field_number(sp.keywords["ic"].value, scope, what)
    return None


def build_k(card: Card, scope: Scope, ctx: Context) -> Element:
    fields = list(card.fields)
    if len(fields) < 3:
        raise NetlistSyntaxError(
            f"{card.name}: expected two or more inductor names and a coupling coefficient",
            card.end_pos,
        )
    names = []
    for f in fields[:-1]:
        if not isinstance(f, Word) or not f.lower.startswith("l"):
            raise NetlistSyntaxError(f"{card.name}: expected an inductor name (L...)", f.pos)
        names.append(scope.element(f.text))
    k = field_number(fields[-1], scope, "coupling coefficient")
    # ngspice takes 0 (no coupling: a placeholder an `alter` sets) and a negative k (the
    # opposite winding sense); |k| > 1 is no physical transformer
    if not -1.0 <= k <= 1.0:
        raise NetlistError(
            f"{card.name}: coupling coefficient {k:g} is not in [-1, 1]", fields[-1].pos
        )
    return Coupling(scope.element(card.name), (), inductors=tuple(names), k=k, pos=card.pos)


def build_d(card: Card, scope: Scope, ctx: Context) -> Element:
    sig = signature("d")
    sp = split(card, 2, "anode cathode", sig.flags)
    _check_keywords(card, sp, ctx)
    if not sp.positional or not isinstance(sp.positional[0], Word):
        raise NetlistSyntaxError(f"{card.name}: expected a model name", card.end_pos)
    model = ctx.model(sp.positional[0], "d", scope)
    area = 1.0
    if len(sp.positional) > 1:
        area = field_number(sp.positional[1], scope, "area")
        _extra(card, sp.positional[2:], "field")
    if "area" in sp.keywords:
        area = field_number(sp.keywords["area"].value, scope, "area")
    area *= _multiplier(card, sp, scope)  # M parallel diodes = M times the area
    _extra(card, sum(sp.after.values(), []), "field")
    return Diode(
        scope.element(card.name),
        tuple(scope.node(w.text) for w in sp.nodes),
        model=model,
        area=area,
        off="off" in sp.flags,
        ic=_ic(sp, scope, "initial voltage"),
        pos=card.pos,
    )


def _switch_model(card: Card, sp: Split, scope: Scope, ctx: Context, letter: str):
    """The model of an S or W card: one word after the nodes, nothing after it."""
    _check_keywords(card, sp, ctx)
    if not sp.positional or not isinstance(sp.positional[0], Word):
        raise NetlistSyntaxError(f"{card.name}: expected a switch model name", card.end_pos)
    _extra(card, sp.positional[1:], "field after the model")
    return ctx.model(sp.positional[0], letter, scope)


def build_s(card: Card, scope: Scope, ctx: Context) -> Element:
    sp = split(card, 4, "n+ n- nc+ nc-", ("on", "off"))
    model = _switch_model(card, sp, scope, ctx, "s")
    return Switch(
        scope.element(card.name),
        tuple(scope.node(w.text) for w in sp.nodes),
        model=model,
        initial_on=_on(sp),
        pos=card.pos,
    )


def build_w(card: Card, scope: Scope, ctx: Context) -> Element:
    nodes, rest = take_nodes(card, 3, "n+ n- vname")
    sp = split(card, 3, "n+ n- vname", ("on", "off"))
    model = _switch_model(card, sp, scope, ctx, "w")
    return Switch(
        scope.element(card.name),
        tuple(scope.node(w.text) for w in nodes[:2]),
        model=model,
        control=scope.element(nodes[2].text),
        initial_on=_on(sp),
        pos=card.pos,
    )


def _on(sp: Split) -> bool | None:
    if "on" in sp.flags:
        return True
    if "off" in sp.flags:
        return False
    return None


def build_t(card: Card, scope: Scope, ctx: Context) -> Element:
    """T n1+ n1- n2+ n2- Z0= (TD= | F= [NL=]) [REL=] [ABS=] (circsim.devices.tline)."""
    sp = split(card, 4, "n1+ n1- n2+ n2-")
    for key in ("ic", "v1", "i1", "v2", "i2"):
        if key in sp.keywords:
            raise NotSupportedError(
                f"not supported yet: initial conditions of a transmission line ({card.name}: "
                f"{key.upper()}=); it starts from the bias point",
                sp.keywords[key].pos,
            )
    _check_keywords(card, sp, ctx)
    _extra(card, sp.positional + sum(sp.after.values(), []), "field (T takes KEY=value)")
    kw = sp.keywords

    def number(key: str) -> float | None:
        return field_number(kw[key].value, scope, key.upper()) if key in kw else None

    z0 = number("z0")
    if z0 is None:
        z0 = number("zo")
    if z0 is None:
        raise NetlistError(
            f"{card.name}: Z0= (the characteristic impedance) must be given", card.pos
        )
    if not z0 > 0 or not math.isfinite(z0):
        raise NetlistError(
            f"{card.name}: Z0 must be positive, got {z0:g}", kw["z0" if "z0" in kw else "zo"].pos
        )
    td = number("td")
    if td is None:
        f = number("f")
        if f is None:
            raise NetlistError(f"{card.name}: give TD= (the delay) or F= [NL=]", card.pos)
        nl = number("nl")
        nl = signature("t").keyword("nl").default if nl is None else nl
        if not f > 0 or not nl > 0:
            raise NetlistError(f"{card.name}: F and NL must be positive", kw["f"].pos)
        td = nl / f
    if not td > 0 or not math.isfinite(td):
        raise NetlistError(f"{card.name}: the delay TD must be positive, got {td:g}", card.pos)
    rel, ab = number("rel"), number("abs")
    return TransmissionLine(
        scope.element(card.name),
        tuple(scope.node(w.text) for w in sp.nodes),
        z0=z0,
        td=td,
        rel=TransmissionLine.rel if rel is None else rel,
        abs=TransmissionLine.abs if ab is None else ab,
        pos=card.pos,
    )
