"""Circuit -> netlist text that circsim reads back to the same Circuit.

Used by the round-trip property tests and to export a flattened, parameter-free netlist.
Numbers are written with `repr` (exact floats), expressions with `circsim.expr.to_text`
in braces, models once each, analyses/options/outputs as directives. Hierarchical names
whose first character is not their element letter (`x1.r2`) are written with the letter in
front, ngspice style (`r.x1.r2`), since a card named `x1.r2` would read as a subcircuit
instance; only such names do not round-trip. F/H sources that elaboration turned into
behavioural sources (POLY) are written as B sources under the same rule. This module must
not parse.
"""

from __future__ import annotations

from circsim.circuit import (
    CCCS,
    CCVS,
    VCCS,
    VCVS,
    BehavioralSource,
    Capacitor,
    Circuit,
    Coupling,
    CurrentSource,
    DCSweep,
    Diode,
    Element,
    Inductor,
    Model,
    Op,
    Resistor,
    Source,
    Switch,
    Tran,
    VoltageSource,
    Waveform,
)


def _num(v: float) -> str:
    return repr(float(v))


def _val(v) -> str:
    if isinstance(v, float | int):
        return _num(v)
    from circsim.expr import to_text

    return "{" + to_text(v) + "}"


def _name(el: Element, letter: str) -> str:
    return el.name if el.name[:1] == letter else f"{letter}.{el.name}"


def _waveform(w: Waveform) -> str:
    if w.kind != "pwl":
        return f"{w.kind.upper()}({' '.join(_num(a) for a in w.args)})"
    pts = " ".join(f"{_num(t)} {_num(v)}" for t, v in w.points)
    out = f"PWL({pts})"
    if w.repeat == -1:
        out += f" r={_num(w.repeat_from)}"
    elif w.repeat is not None:
        raise ValueError("finite PWL repeats are expanded into points by elaboration")
    if w.delay:
        out += f" td={_num(w.delay)}"
    return out


def _element(el: Element, models: dict[str, Model]) -> str:
    nodes = " ".join(el.nodes)
    if isinstance(el, Resistor):
        s = f"{_name(el, 'r')} {nodes} {_val(el.value)}"
        if el.tc1 or el.tc2:
            s += f" tc1={_num(el.tc1)} tc2={_num(el.tc2)}"
        return s
    if isinstance(el, Capacitor):
        if el.charge is not None:
            s = f"{_name(el, 'c')} {nodes} Q={_val(el.charge)}"
        else:
            s = f"{_name(el, 'c')} {nodes} {_val(el.value)}"
        return s + (f" IC={_num(el.ic)}" if el.ic is not None else "")
    if isinstance(el, Inductor):
        s = f"{_name(el, 'l')} {nodes} {_val(el.value)}"
        return s + (f" IC={_num(el.ic)}" if el.ic is not None else "")
    if isinstance(el, Coupling):
        return f"{_name(el, 'k')} {' '.join(el.inductors)} {_num(el.k)}"
    if isinstance(el, Source):
        letter = "v" if isinstance(el, VoltageSource) else "i"
        assert isinstance(el, VoltageSource | CurrentSource)
        s = f"{_name(el, letter)} {nodes}"
        if el.dc_given:
            s += f" DC {_num(el.dc)}"
        if el.ac is not None:
            s += f" AC {_num(el.ac[0])} {_num(el.ac[1])}"
        if el.waveform is not None:
            s += " " + _waveform(el.waveform)
        return s
    if isinstance(el, Diode):
        models[el.model.name] = el.model
        s = f"{_name(el, 'd')} {nodes} {el.model.name} {_num(el.area)}"
        if el.off:
            s += " OFF"
        return s + (f" IC={_num(el.ic)}" if el.ic is not None else "")
    if isinstance(el, VCVS):
        return f"{_name(el, 'e')} {nodes} {_num(el.gain)}"
    if isinstance(el, VCCS):
        return f"{_name(el, 'g')} {nodes} {_num(el.gain)}"
    if isinstance(el, CCCS):
        return f"{_name(el, 'f')} {nodes} {el.control} {_num(el.gain)}"
    if isinstance(el, CCVS):
        return f"{_name(el, 'h')} {nodes} {el.control} {_num(el.gain)}"
    if isinstance(el, BehavioralSource):
        letter = el.name[:1]
        if letter == "e" and el.kind == "v" or letter == "g" and el.kind == "i":
            return f"{el.name} {nodes} VALUE={_val(el.expr)}"
        return f"{_name(el, 'b')} {nodes} {el.kind.upper()}={_val(el.expr)}"
    if isinstance(el, Switch):
        models[el.model.name] = el.model
        state = "" if el.initial_on is None else (" ON" if el.initial_on else " OFF")
        if el.control is not None:
            return f"{_name(el, 'w')} {nodes} {el.control} {el.model.name}{state}"
        return f"{_name(el, 's')} {nodes} {el.model.name}{state}"
    raise TypeError(f"cannot print {type(el).__name__}")


def _analysis(a) -> str:
    if isinstance(a, Tran):
        s = f".tran {_num(a.tstep)} {_num(a.tstop)}"
        if a.tstart or a.tmax is not None:
            s += f" {_num(a.tstart)}"
        if a.tmax is not None:
            s += f" {_num(a.tmax)}"
        if a.uic:
            s += " uic"
        if a.skipbp:
            s += " skipbp"
        return s
    if isinstance(a, Op):
        return ".op"
    if isinstance(a, DCSweep):
        parts = [f"{name} LIST {' '.join(_num(v) for v in vals)}" for name, vals in a.sweeps]
        return ".dc " + " ".join(parts)
    raise TypeError(f"cannot print {type(a).__name__}")


def circuit_to_netlist(c: Circuit) -> str:
    """The netlist text of a flat circuit."""
    title = c.title.replace("\n", " ") or "circsim netlist"
    lines = [title]
    for key, rest in c.annotations:
        lines.append(f"* circsim: {key} {rest}".rstrip())
    for name, v in c.params.items():
        lines.append(f".param {name}={_num(v)}")
    models: dict[str, Model] = {}
    for el in c.elements:
        lines.append(_element(el, models))
    for m in models.values():
        params = " ".join(f"{k}={_num(v)}" for k, v in m.params.items())
        lines.append(f".model {m.name} {m.kind}({params})")
    for a in c.analyses:
        lines.append(_analysis(a))
    if c.options:
        parts = []
        for k, v in c.options.items():
            if v is True:
                parts.append(k)
            elif isinstance(v, str):
                parts.append(f"{k}={v}")
            else:
                parts.append(f"{k}={_num(v)}")
        lines.append(".options " + " ".join(parts))
    if c.ic:
        lines.append(".ic " + " ".join(f"V({n})={_num(v)}" for n, v in c.ic.items()))
    if c.nodeset:
        lines.append(".nodeset " + " ".join(f"V({n})={_num(v)}" for n, v in c.nodeset.items()))
    if c.outputs is not None:
        lines.append(".probe " + " ".join(c.outputs) if c.outputs else "")
    for s in c.steps:
        vals = " ".join(_num(v) for v in s.values)
        lines.append(f".step {'param ' if s.is_param else ''}{s.name} LIST {vals}")
    if c.temp != 27.0:
        lines.append(f".temp {_num(c.temp)}")
    lines.append(".end")
    return "\n".join(lines) + "\n"
