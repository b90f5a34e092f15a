"""Circuit -> netlist text that circsim reads back to the same Circuit.

Used by the round-trip property tests and to export a flattened, parameter-free netlist.
Numbers are written with `repr` (exact floats), expressions with `circsim.expr.to_text`
in braces, models once each, analyses/options/outputs as directives. Hierarchical names
whose first character is not their element letter (`x1.r2`) are written with the letter in
front, ngspice style (`r.x1.r2`), since a card named `x1.r2` would read as a subcircuit
instance; references to them (controlling sources, coupled inductors, `I()` in expressions
and outputs) are renamed alike. Only such names do not round-trip. F/H sources that
elaboration turned into behavioural sources (POLY) are written as B sources under the same
rule. This module must not parse.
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


_LETTER = {
    Resistor: "r",
    Capacitor: "c",
    Inductor: "l",
    Coupling: "k",
    VoltageSource: "v",
    CurrentSource: "i",
    Diode: "d",
    VCVS: "e",
    VCCS: "g",
    CCCS: "f",
    CCVS: "h",
}


def card_letter(el: Element) -> str:
    """The letter of the card that reads back as this element."""
    if isinstance(el, BehavioralSource):
        letter = el.name[:1]
        if letter == "e" and el.kind == "v" or letter == "g" and el.kind == "i":
            return letter
        return "b"
    if isinstance(el, Switch):
        return "w" if el.control is not None else "s"
    return _LETTER[type(el)]


def printed_name(el: Element) -> str:
    """`el.name`, or `letter.name` when the name does not start with the card's letter."""
    letter = card_letter(el)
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


class _Printer:
    def __init__(self, c: Circuit):
        self.c = c
        self.names = {el.name: printed_name(el) for el in c.elements}
        self.models: dict[str, Model] = {}

    def ref(self, name: str) -> str:
        return self.names.get(name, name)

    def val(self, v) -> str:
        if isinstance(v, float | int):
            return _num(v)
        from circsim.expr import rename_signals, to_text

        v = rename_signals(v, lambda n: n, self.ref)
        return "{" + to_text(v) + "}"

    def output(self, sig: str) -> str:
        if sig[:2].upper() == "I(" and sig.endswith(")"):
            return f"I({self.ref(sig[2:-1])})"
        return sig

    def element(self, el: Element) -> str:
        name = self.names[el.name]
        nodes = " ".join(el.nodes)
        if isinstance(el, Resistor):
            s = f"{name} {nodes} {self.val(el.value)}"
            if el.tc1 or el.tc2:
                s += f" tc1={_num(el.tc1)} tc2={_num(el.tc2)}"
            return s
        if isinstance(el, Capacitor):
            if el.charge is not None:
                s = f"{name} {nodes} Q={self.val(el.charge)}"
            else:
                s = f"{name} {nodes} {self.val(el.value)}"
            return s + (f" IC={_num(el.ic)}" if el.ic is not None else "")
        if isinstance(el, Inductor):
            s = f"{name} {nodes} {self.val(el.value)}"
            return s + (f" IC={_num(el.ic)}" if el.ic is not None else "")
        if isinstance(el, Coupling):
            return f"{name} {' '.join(self.ref(n) for n in el.inductors)} {_num(el.k)}"
        if isinstance(el, Source):
            s = f"{name} {nodes}"
            if el.dc_given:
                s += f" DC {_num(el.dc)}"
            if el.ac is not None:
                s += f" AC {_num(el.ac[0])} {_num(el.ac[1])}"
            if el.waveform is not None:
                s += " " + _waveform(el.waveform)
            return s
        if isinstance(el, Diode):
            self.models[el.model.name] = el.model
            s = f"{name} {nodes} {el.model.name} {_num(el.area)}"
            if el.off:
                s += " OFF"
            return s + (f" IC={_num(el.ic)}" if el.ic is not None else "")
        if isinstance(el, VCVS | VCCS):
            return f"{name} {nodes} {_num(el.gain)}"
        if isinstance(el, CCCS | CCVS):
            return f"{name} {nodes} {self.ref(el.control)} {_num(el.gain)}"
        if isinstance(el, BehavioralSource):
            if card_letter(el) in "eg":
                return f"{name} {nodes} VALUE={self.val(el.expr)}"
            return f"{name} {nodes} {el.kind.upper()}={self.val(el.expr)}"
        if isinstance(el, Switch):
            self.models[el.model.name] = el.model
            state = "" if el.initial_on is None else (" ON" if el.initial_on else " OFF")
            if el.control is not None:
                return f"{name} {nodes} {self.ref(el.control)} {el.model.name}{state}"
            return f"{name} {nodes} {el.model.name}{state}"
        raise TypeError(f"cannot print {type(el).__name__}")

    def analysis(self, a) -> str:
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
            parts = [
                f"{self.ref(name)} LIST {' '.join(_num(v) for v in vals)}"
                for name, vals in a.sweeps
            ]
            return ".dc " + " ".join(parts)
        raise TypeError(f"cannot print {type(a).__name__}")

    def text(self) -> str:
        c = self.c
        title = c.title.replace("\n", " ") or "circsim netlist"
        lines = [title]
        for key, rest in c.annotations:
            lines.append(f"* circsim: {key} {rest}".rstrip())
        for name, v in c.params.items():
            lines.append(f".param {name}={_num(v)}")
        for el in c.elements:
            lines.append(self.element(el))
        for m in self.models.values():
            params = " ".join(f"{k}={_num(v)}" for k, v in m.params.items())
            lines.append(f".model {m.name} {m.kind}({params})")
        for a in c.analyses:
            lines.append(self.analysis(a))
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
            pairs = " ".join(f"V({n})={_num(v)}" for n, v in c.nodeset.items())
            lines.append(".nodeset " + pairs)
        if c.outputs:
            lines.append(".probe " + " ".join(self.output(o) for o in c.outputs))
        for s in c.steps:
            vals = " ".join(_num(v) for v in s.values)
            name = s.name if s.is_param else self.ref(s.name)
            lines.append(f".step {'param ' if s.is_param else ''}{name} LIST {vals}")
        if c.temp != 27.0:
            lines.append(f".temp {_num(c.temp)}")
        lines.append(".end")
        return "\n".join(lines) + "\n"


def circuit_to_netlist(c: Circuit) -> str:
    """The netlist text of a flat circuit."""
    return _Printer(c).text()
