"""Top-level directives -> analyses, options, initial conditions, outputs, steps, temperature.

`.TRAN .OP .DC .AC .OPTIONS .IC .NODESET .PROBE/.PRINT/.SAVE .STEP .TEMP .GLOBAL` fill the
`Circuit` (`.MEAS`/`.FOUR` through meascards.py); PSPICE and ngspice directives circsim
does not simulate are accepted with a warning naming them; an unknown directive is a warning
too (as in ngspice). Signal names in outputs and `.IC` are checked later against the
flattened circuit by the elaborator. This module must not build elements.
"""

from __future__ import annotations

import math

from circsim.acparts import AC_PARTS, ac_label
from circsim.circuit import Ac, Circuit, DCSweep, StepSpec, Tran
from circsim.elaborate.expressions import Scope, describe, field_number
from circsim.errors import NetlistError, NetlistSyntaxError, NotSupportedError, SourcePos
from circsim.netlist.deck import Card, Field, Group, KeyValue, Quoted, Word

NOT_SIMULATED = {
    ".autoconverge": "PSPICE .AUTOCONVERGE",
    ".watch": "PSPICE .WATCH",
    ".mc": "Monte Carlo analysis (.MC)",
    ".wcase": "worst-case analysis (.WCASE)",
    ".text": "PSPICE .TEXT",
    ".width": ".WIDTH",
    ".sens": "sensitivity analysis (.SENS)",
    ".noise": "noise analysis (.NOISE)",
    ".tf": "transfer-function analysis (.TF)",
    ".pz": "pole-zero analysis (.PZ)",
    ".disto": "distortion analysis (.DISTO)",
    ".plot": ".PLOT",
    ".distribution": "PSPICE .DISTRIBUTION",
    ".loadbias": "PSPICE .LOADBIAS",
    ".savebias": "PSPICE .SAVEBIAS",
    ".extern": "PSPICE .EXTERNAL",
    ".external": "PSPICE .EXTERNAL",
    ".stimulus": "PSPICE .STIMULUS",
    ".vector": "PSPICE .VECTOR",
    ".csparam": ".CSPARAM",
    ".sp": ".SP analysis",
    ".alter": "ngspice .ALTER",
    ".data": ".DATA",
}

_STRING_OPTIONS = {"method"}


def tran(card: Card, scope: Scope) -> Tran:
    nums: list[tuple[float, Field]] = []
    uic = skipbp = False
    for f in card.fields:
        if isinstance(f, Word) and f.lower == "uic":
            uic = True
        elif isinstance(f, Word) and f.lower == "skipbp":
            skipbp = True
        elif isinstance(f, KeyValue):
            raise NetlistSyntaxError(f"unexpected {describe(f)} in .TRAN", f.pos)
        else:
            nums.append((field_number(f, scope, ".TRAN time"), f))
    if not nums:
        raise NetlistSyntaxError(
            ".TRAN needs [tstep] tstop [tstart [tmax]] [UIC|SKIPBP]", card.end_pos
        )
    if len(nums) == 1:  # LTspice's `.tran Tstop`: no print step, as `.tran 0 Tstop`
        nums.insert(0, (0.0, nums[0][1]))
    if len(nums) > 4:
        raise NetlistSyntaxError("unexpected field after tmax in .TRAN", nums[4][1].pos)
    tstep, tstop = nums[0][0], nums[1][0]
    tstart = nums[2][0] if len(nums) > 2 else 0.0
    tmax = nums[3][0] if len(nums) > 3 else None
    if tstep < 0 or not math.isfinite(tstep):
        raise NetlistError(".TRAN: tstep must be 0 or positive", nums[0][1].pos)
    if not tstop > 0 or not math.isfinite(tstop):
        raise NetlistError(".TRAN: tstop must be positive", nums[1][1].pos)
    if not 0 <= tstart < tstop:
        raise NetlistError(".TRAN: tstart must be in [0, tstop)", nums[2][1].pos)
    if tmax is not None and not tmax > 0:
        raise NetlistError(".TRAN: tmax must be positive", nums[3][1].pos)
    return Tran(tstep, tstop, tstart, tmax, uic, skipbp, pos=card.pos)


def _sweep_values(
    card: Card, fields: list[Field], i: int, scope: Scope, what: str
) -> tuple[str, tuple[float, ...], int, bool]:
    """`[LIN|DEC|OCT] [PARAM] name start stop incr` or `name LIST v…` from index i."""
    mode = "lin"
    is_param = False
    if i < len(fields) and isinstance(fields[i], Word) and fields[i].lower in ("lin", "dec", "oct"):
        mode = fields[i].lower
        i += 1
    if i < len(fields) and isinstance(fields[i], Word) and fields[i].lower == "param":
        is_param = True
        i += 1
    if i >= len(fields) or not isinstance(fields[i], Word):
        raise NetlistSyntaxError(
            f"{what}: expected the name of what is swept",
            fields[i].pos if i < len(fields) else card.end_pos,
        )
    name_f = fields[i]
    name = name_f.lower
    i += 1
    if i < len(fields) and isinstance(fields[i], Word) and fields[i].lower == "list":
        i += 1
        vals = []
        while i < len(fields) and _is_number_field(fields[i]):
            vals.append(field_number(fields[i], scope, f"{what} value"))
            i += 1
        if not vals:
            raise NetlistSyntaxError(f"{what}: LIST needs values", card.end_pos)
        return name, tuple(vals), i, is_param
    nums = []
    while len(nums) < 3 and i < len(fields) and _is_number_field(fields[i]):
        nums.append((field_number(fields[i], scope, f"{what} value"), fields[i]))
        i += 1
    if len(nums) < 3:
        raise NetlistSyntaxError(
            f"{what}: expected start stop increment (or LIST v1 v2 ...) after {name_f.text}",
            fields[i].pos if i < len(fields) else card.end_pos,
        )
    (start, _), (stop, _), (inc, inc_f) = nums
    return name, _expand(mode, start, stop, inc, inc_f, what), i, is_param


def _is_number_field(f: Field) -> bool:
    if isinstance(f, Word):
        return f.value is not None or f.lower not in ("lin", "dec", "oct", "param", "list")
    return not isinstance(f, KeyValue | Group)


def _expand(mode: str, start: float, stop: float, inc: float, inc_f: Field, what: str):
    limit = 1_000_000
    if not all(math.isfinite(v) for v in (start, stop, inc)):
        raise NetlistError(f"{what}: start, stop and increment must be finite numbers", inc_f.pos)
    if mode == "lin":
        if inc == 0:
            raise NetlistError(f"{what}: the increment is zero", inc_f.pos)
        n = math.floor((stop - start) / inc + 1e-9)
        if n < 0:
            raise NetlistError(f"{what}: the increment has the wrong sign", inc_f.pos)
        if n + 1 > limit:
            raise NetlistError(f"{what}: more than {limit} points", inc_f.pos)
        return tuple(start + k * inc for k in range(n + 1))
    if start <= 0 or stop <= 0:
        raise NetlistError(f"{what}: DEC/OCT sweeps need positive start and stop", inc_f.pos)
    if inc < 1 or inc != int(inc):
        raise NetlistError(
            f"{what}: points per decade/octave must be a whole number >= 1", inc_f.pos
        )
    base = 10.0 if mode == "dec" else 2.0
    n_per = int(inc)
    span = math.log(stop / start, base)
    n = math.floor(abs(span) * n_per + 1e-9)
    if n + 1 > limit:
        raise NetlistError(f"{what}: more than {limit} points", inc_f.pos)
    sign = 1 if stop >= start else -1
    return tuple(start * base ** (sign * k / n_per) for k in range(n + 1))


def dc(card: Card, scope: Scope) -> DCSweep:
    fields = list(card.fields)
    sweeps = []
    i = 0
    while i < len(fields) and len(sweeps) < 2:
        name, vals, i, _ = _sweep_values(card, fields, i, scope, ".DC")
        sweeps.append((name, vals))
    if not sweeps:
        raise NetlistSyntaxError(".DC needs a source and start stop increment", card.end_pos)
    if i < len(fields):
        raise NetlistSyntaxError(f"unexpected {describe(fields[i])} in .DC", fields[i].pos)
    return DCSweep(sweeps, pos=card.pos)


def ac(card: Card, scope: Scope) -> Ac:
    """`.AC LIN|DEC|OCT n fstart fstop` (PSPICE and ngspice alike)."""
    fields = list(card.fields)
    usage = ".AC needs LIN|DEC|OCT n fstart fstop"
    if not fields or not (isinstance(fields[0], Word) and fields[0].lower in ("lin", "dec", "oct")):
        raise NetlistSyntaxError(usage, fields[0].pos if fields else card.end_pos)
    if len(fields) < 4:
        raise NetlistSyntaxError(usage, card.end_pos)
    if len(fields) > 4:
        raise NetlistSyntaxError(f"unexpected {describe(fields[4])} in .AC", fields[4].pos)
    sweep = fields[0].lower
    n = field_number(fields[1], scope, ".AC number of points")
    fstart = field_number(fields[2], scope, ".AC start frequency")
    fstop = field_number(fields[3], scope, ".AC stop frequency")
    if not (math.isfinite(n) and n >= 1 and n == int(n)):
        what = "in all" if sweep == "lin" else f"per {'decade' if sweep == 'dec' else 'octave'}"
        raise NetlistError(
            f".AC: the number of points {what} must be a whole number >= 1", fields[1].pos
        )
    if not math.isfinite(fstart) or fstart < 0 or (fstart == 0 and sweep != "lin"):
        need = "0 or above" if sweep == "lin" else "above 0 for DEC and OCT"
        raise NetlistError(f".AC: the start frequency must be {need}", fields[2].pos)
    if not math.isfinite(fstop) or fstop < fstart:
        raise NetlistError(".AC: the stop frequency must not be below the start", fields[3].pos)
    return Ac(sweep, int(n), fstart, fstop, pos=card.pos)


def step(card: Card, scope: Scope) -> StepSpec:
    fields = list(card.fields)
    if len(fields) >= 2 and isinstance(fields[1], Group) and isinstance(fields[0], Word):
        if fields[0].lower not in ("lin", "dec", "oct", "param", "list"):
            raise NotSupportedError(
                f"not supported yet: .STEP of a model parameter ({fields[0].text} "
                f"{card.raw(fields[1].start, fields[1].end)})",
                fields[1].pos,
            )
    name, vals, i, is_param = _sweep_values(card, fields, 0, scope, ".STEP")
    if i < len(fields):
        raise NetlistSyntaxError(f"unexpected {describe(fields[i])} in .STEP", fields[i].pos)
    return StepSpec(name, vals, is_param, pos=card.pos)


def options(card: Card, scope: Scope, circuit: Circuit) -> None:
    for f in card.fields:
        if isinstance(f, KeyValue) and f.name:
            key = f.name
            v = f.value
            circuit.option_pos[key] = v.pos
            if key in _STRING_OPTIONS or (isinstance(v, Word) and v.value is None):
                if isinstance(v, Word | Quoted):
                    circuit.options[key] = v.text.lower()
                    continue
            circuit.options[key] = field_number(v, scope, f"option {key.upper()}")
        elif isinstance(f, Word):
            circuit.options[f.lower] = True
            circuit.option_pos[f.lower] = f.pos
        else:
            raise NetlistSyntaxError(f"unexpected {describe(f)} in .OPTIONS", f.pos)


def initial(
    card: Card,
    scope: Scope,
    target: dict[str, float],
    positions: dict[str, SourcePos] | None = None,
) -> None:
    """`.IC V(n)=x …` / `.NODESET …` into `target` (node -> value); `positions` gets where
    each node was given."""
    if positions is None:
        positions = {}
    if not card.fields:
        raise NetlistSyntaxError(f"{card.name.upper()} needs V(node)=value", card.end_pos)
    fields = list(card.fields)
    i = 0
    while i < len(fields):
        f = fields[i]
        i += 1
        if (
            isinstance(f, KeyValue)
            and isinstance(f.key, Group)
            and f.key.lower == "v"
            and len(f.key.items) == 1
            and isinstance(f.key.items[0], Word)
        ):
            node = scope.node(f.key.items[0].text)
            target[node] = field_number(f.value, scope, "initial value")
            positions[node] = f.pos
        elif isinstance(f, Group) and f.lower == "v" and len(f.items) == 1 and i < len(fields):
            # `.IC V(1) 2` (no '=')
            node = scope.node(f.items[0].text) if isinstance(f.items[0], Word) else None
            if node is None:
                raise NetlistSyntaxError("expected V(node)=value", f.pos)
            target[node] = field_number(fields[i], scope, "initial value")
            positions[node] = f.pos
            i += 1
        else:
            raise NetlistSyntaxError(
                f"{card.name.upper()}: expected V(node)=value, got {describe(f)}", f.pos
            )


_AC_HEADS = {f"{k}{p}": (k, p) for k in ("v", "i") for p in AC_PARTS}


def outputs(
    card: Card, scope: Scope
) -> tuple[list[tuple[str, SourcePos]] | None, list[tuple[str | None, str, SourcePos]], list[str]]:
    """Signals a `.PROBE`/`.PRINT`/`.SAVE` asks for, or None for "all"; ngspice's `allv`
    and `alli` come back as the markers "ALLV" and "ALLI".

    Returns (signals with positions, the AC forms asked for as (form, its signal, position)
    in order: `VDB(out)` is ("VDB(out)", "V(out)", pos), a plain `V(out)` (None, "V(out)",
    pos), and the texts of fields that are not signals
    circsim writes: PSPICE W()/D()/NOISE(), ngspice @dev[param] ...). A form's signal is
    among the signals too (it is what the analyses compute). A `.PRINT`/`.PLOT` of another
    analysis (`.PRINT TRAN V(2)`) asks for no AC form: as in ngspice and PSPICE, it does not
    choose the AC output's columns (its signals are still saved)."""
    sigs: list[tuple[str, SourcePos]] = []
    forms: list[tuple[str | None, str, SourcePos]] = []
    skipped: list[str] = []
    fields = list(card.fields)
    other_analysis = False
    if card.name in (".print", ".plot") and fields and isinstance(fields[0], Word):
        if fields[0].lower in ("tran", "dc", "ac", "op", "noise"):
            other_analysis = fields[0].lower != "ac"
            fields = fields[1:]
    if not fields:
        return None, forms, skipped
    everything = False
    for f in fields:
        if isinstance(f, Group) and f.lower in _AC_HEADS:
            kind, part = _AC_HEADS[f.lower]
            items = list(f.items)
            if all(isinstance(it, Word) for it in items) and (
                1 <= len(items) <= (2 if kind == "v" else 1)
            ):
                if kind == "v":
                    sig = f"V({','.join(scope.node(it.text) for it in items)})"
                else:
                    sig = f"I({scope.element(items[0].text)})"
                sigs.append((sig, f.pos))
                forms.append((ac_label(sig, part), sig, f.pos))
                continue
        if isinstance(f, Word) and f.lower in ("all", "*"):
            everything = True
            continue
        if isinstance(f, Word) and f.lower in ("allv", "alli"):  # ngspice
            sigs.append((f.lower.upper(), f.pos))  # expanded once the circuit is flat
            continue
        if isinstance(f, Group) and f.lower in ("v", "i"):
            items = list(f.items)
            if len(items) == 1 and isinstance(items[0], Group) and items[0].lower == "alias":
                items = list(items[0].items)  # PSPICE alias(x) is x
            if len(items) == 1 and isinstance(items[0], Word) and items[0].text == "*":
                everything = True
                continue
            if all(isinstance(it, Word) for it in items) and (
                1 <= len(items) <= (2 if f.lower == "v" else 1)
            ):
                if f.lower == "v":
                    names = [scope.node(it.text) for it in items]
                    sigs.append((f"V({','.join(names)})", f.pos))
                else:
                    sigs.append((f"I({scope.element(items[0].text)})", f.pos))
                forms.append((None, sigs[-1][0], f.pos))
                continue
        if isinstance(f, Word) and f.value is None and not f.text.startswith("@"):
            sigs.append((f"V({scope.node(f.text)})", f.pos))  # ngspice `.save out`
            forms.append((None, sigs[-1][0], f.pos))
            continue
        skipped.append(card.raw(f.start, f.end))
    if other_analysis:
        forms = []
    if everything:
        return None, forms, skipped
    return sigs, forms, skipped


def temp(card: Card, scope: Scope) -> list[float]:
    vals = [field_number(f, scope, "temperature") for f in card.fields]
    if not vals:
        raise NetlistSyntaxError(".TEMP needs a temperature", card.end_pos)
    return vals
