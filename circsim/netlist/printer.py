"""Circuit -> netlist text that circsim reads back to the same Circuit.

Used by the round-trip property tests and to export a flattened, parameter-free netlist.
Numbers are written with `repr` (exact floats), expressions with `circsim.expr.to_text`
in braces, models once each, analyses/options/outputs as directives. Hierarchical names
whose first character is not their element letter (`x1.r2`) are written with the letter in
front, ngspice style (`r.x1.r2`), since a card named `x1.r2` would read as a subcircuit
instance; references to them (controlling sources, coupled inductors, `I()` in expressions
and outputs) are renamed alike. Only such names do not round-trip. F/H sources that
elaboration turned into behavioural sources (POLY) are written as B sources under the same
rule. Each element kind's card is written by the function below that its registration in
`circsim.registry` names. This module must not parse.
"""

from __future__ import annotations

from circsim.circuit import (
    BehavioralSource,
    Capacitor,
    Circuit,
    Coupling,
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
    TransmissionLine,
    Waveform,
)
from circsim.registry import kind_of


def _num(v: float) -> str:
    return repr(float(v))


def _kind(el: Element):
    kind = kind_of(el)
    if kind is None:
        raise TypeError(f"cannot print {type(el).__name__}")
    return kind


def card_letter(el: Element) -> str:
    """The letter of the card that reads back as this element."""
    return _kind(el).card_letter(el)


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

    def head(self, el: Element) -> str:
        """The card's name and nodes."""
        return f"{self.names[el.name]} {' '.join(el.nodes)}"

    def model(self, m: Model) -> str:
        """The model's name; the model is written once after the elements."""
        self.models[m.name] = m
        return m.name

    def element(self, el: Element) -> str:
        return _kind(el).print(el, self)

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
        hidden = {s.name for s in c.steps if s.device}  # re-made from `.step r1 …` on reading
        for name, v in c.params.items():
            if name not in hidden:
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
            if s.device and "." in s.name:  # a model parameter's step, read back as Xyce's
                name = s.name.replace(".", ":", 1)
            param = "param " if s.is_param and s.name != "temp" and not s.device else ""
            lines.append(f".step {param}{name} LIST {vals}")
        if c.temp != 27.0:
            lines.append(f".temp {_num(c.temp)}")
        lines.append(".end")
        return "\n".join(lines) + "\n"


def circuit_to_netlist(c: Circuit) -> str:
    """The netlist text of a flat circuit."""
    return _Printer(c).text()


# ---- one card per element kind: the `printer` each kind names in circsim.registry ----


def resistor_card(el: Resistor, p: _Printer) -> str:
    s = f"{p.head(el)} {p.val(el.value)}"
    if el.tc1 or el.tc2:
        s += f" tc1={_num(el.tc1)} tc2={_num(el.tc2)}"
    return s


def _ic(el) -> str:
    return f" IC={_num(el.ic)}" if el.ic is not None else ""


def capacitor_card(el: Capacitor, p: _Printer) -> str:
    if el.charge is not None:
        return f"{p.head(el)} Q={p.val(el.charge)}{_ic(el)}"
    return f"{p.head(el)} {p.val(el.value)}{_ic(el)}"


def inductor_card(el: Inductor, p: _Printer) -> str:
    return f"{p.head(el)} {p.val(el.value)}{_ic(el)}"


def coupling_card(el: Coupling, p: _Printer) -> str:
    return f"{p.names[el.name]} {' '.join(p.ref(n) for n in el.inductors)} {_num(el.k)}"


def source_card(el: Source, p: _Printer) -> str:
    s = p.head(el)
    if el.dc_given:
        s += f" DC {_num(el.dc)}"
    if el.ac is not None:
        s += f" AC {_num(el.ac[0])} {_num(el.ac[1])}"
    if el.waveform is not None:
        s += " " + _waveform(el.waveform)
    if getattr(el, "m", 1.0) != 1.0:
        s += f" M={_num(el.m)}"
    return s


def diode_card(el: Diode, p: _Printer) -> str:
    s = f"{p.head(el)} {p.model(el.model)} {_num(el.area)}"
    if el.off:
        s += " OFF"
    return s + _ic(el)


def linear_controlled_card(el, p: _Printer) -> str:
    """E, G (nodes include the controlling pair), F, H (a controlling source)."""
    control = getattr(el, "control", None)
    if control is not None:
        return f"{p.head(el)} {p.ref(control)} {_num(el.gain)}"
    return f"{p.head(el)} {_num(el.gain)}"


def behavioral_card(el: BehavioralSource, p: _Printer) -> str:
    if card_letter(el) in "eg":
        return f"{p.head(el)} VALUE={p.val(el.expr)}"
    return f"{p.head(el)} {el.kind.upper()}={p.val(el.expr)}"


def switch_card(el: Switch, p: _Printer) -> str:
    state = "" if el.initial_on is None else (" ON" if el.initial_on else " OFF")
    if el.control is not None:
        return f"{p.head(el)} {p.ref(el.control)} {p.model(el.model)}{state}"
    return f"{p.head(el)} {p.model(el.model)}{state}"


def tline_card(el: TransmissionLine, p: _Printer) -> str:
    s = f"{p.head(el)} Z0={_num(el.z0)} TD={_num(el.td)}"
    if el.rel != TransmissionLine.rel:
        s += f" REL={_num(el.rel)}"
    if el.abs != TransmissionLine.abs:
        s += f" ABS={_num(el.abs)}"
    return s
