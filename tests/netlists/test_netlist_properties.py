"""Property-based tests of the front end.

1. Random valid flat circuits, printed by `circuit_to_netlist` and read back, give the same
   circuit (positions aside).
2. Random corruptions of the good netlists give a circsim NetlistError or a circuit, never
   another exception; through `circsim check` they exit 0 or 1 and print no traceback.
"""

from __future__ import annotations

import dataclasses
import random
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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
    Inductor,
    Model,
    Op,
    Resistor,
    StepSpec,
    Switch,
    Tran,
    VoltageSource,
    Waveform,
)
from circsim.cli import main
from circsim.elaborate import load
from circsim.errors import NetlistError
from circsim.expr import Binary, Call, Const, Name, Signal, substitute
from circsim.netlist.printer import circuit_to_netlist

DATA = Path(__file__).parent / "data"
NODES = ["0", "n1", "n2", "out", "x_3", "a.b"]


def _strip(obj):
    """A comparable form: dataclasses as tuples without positions."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = [
            (f.name, _strip(getattr(obj, f.name)))
            for f in dataclasses.fields(obj)
            if f.name not in ("pos", "warnings", "source", "off")
        ]
        return (type(obj).__name__, tuple(fields))
    if isinstance(obj, list | tuple):
        return tuple(_strip(x) for x in obj)
    if isinstance(obj, dict):
        return tuple(sorted((k, _strip(v)) for k, v in obj.items()))
    return obj


positive = st.floats(min_value=1e-9, max_value=1e9, allow_nan=False, allow_infinity=False)
anyfloat = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
node = st.sampled_from(NODES)
nonground = st.sampled_from(NODES[1:])


def _exprs(leaves):
    def extend(children):
        return st.one_of(
            st.builds(Binary, st.sampled_from(["+", "-", "*", "/"]), children, children),
            st.builds(lambda a: Call("abs", (a,)), children),
            st.builds(lambda a, b: Call("max", (a, b)), children, children),
        )

    return st.recursive(leaves, extend, max_leaves=6)


leaf = st.one_of(
    st.builds(Const, st.floats(min_value=0.5, max_value=100, allow_nan=False)),
    st.just(Name("time")),
    st.builds(lambda a: Signal("v", (a,)), nonground),
    st.builds(lambda a, b: Signal("v", (a, b)), nonground, nonground),
)
# Canonical (folded) form, as elaboration produces it; must still depend on time/signals.
behaviour = (
    _exprs(leaf).map(lambda e: substitute(e, {}, {})).filter(lambda e: not isinstance(e, Const))
)


@st.composite
def circuits(draw):
    names: set[str] = set()

    def name(letter):
        while True:
            n = letter + draw(st.sampled_from(["1", "2", "3", "_a", "x", "9", "_out"]))
            n += str(len(names))
            if n not in names:
                names.add(n)
                return n

    els = []
    dmod = Model("dm", "d", {"is": draw(positive), "n": draw(positive)})
    smod = Model("sm", "vswitch", {"ron": 1.0, "roff": draw(positive)})
    vsrc = VoltageSource(name("v"), (draw(nonground), "0"), dc=draw(anyfloat), dc_given=True)
    els.append(vsrc)
    inductors = []
    for _ in range(draw(st.integers(1, 10))):
        kind = draw(st.sampled_from("RCLIVDEGFHBSQ"))
        a, b = draw(node), draw(node)
        if kind == "R":
            v = draw(st.one_of(positive, behaviour))
            els.append(Resistor(name("r"), (a, b), value=v, tc1=draw(st.sampled_from([0.0, 1e-3]))))
        elif kind == "C":
            els.append(
                Capacitor(name("c"), (a, b), value=draw(positive), ic=draw(st.none() | anyfloat))
            )
        elif kind == "Q":
            els.append(Capacitor(name("c"), (a, b), value=None, charge=draw(behaviour)))
        elif kind == "L":
            el = Inductor(name("l"), (a, b), value=draw(positive), ic=draw(st.none() | anyfloat))
            els.append(el)
            inductors.append(el.name)
        elif kind in "IV":
            wf = draw(
                st.none()
                | st.builds(
                    lambda args: Waveform("pulse", tuple(args)),
                    st.lists(anyfloat, min_size=2, max_size=7),
                )
                | st.builds(
                    lambda ts, r: Waveform(
                        "pwl",
                        (),
                        tuple((float(t), float(t) * 2) for t in sorted(set(ts))),
                        -1 if r else None,
                        float(min(ts)) if r else 0.0,
                    ),
                    st.lists(st.integers(0, 100), min_size=1, max_size=5),
                    st.booleans(),
                )
            )
            dc_given = draw(st.booleans())
            cls = VoltageSource if kind == "V" else CurrentSource
            els.append(
                cls(
                    name(kind.lower()),
                    (a, b),
                    dc=draw(anyfloat) if dc_given else 0.0,
                    dc_given=dc_given,
                    ac=draw(st.none() | st.tuples(anyfloat, anyfloat)),
                    waveform=wf,
                )
            )
        elif kind == "D":
            els.append(
                Diode(name("d"), (a, b), model=dmod, area=draw(positive), off=draw(st.booleans()))
            )
        elif kind == "E":
            if draw(st.booleans()):
                els.append(VCVS(name("e"), (a, b, draw(node), draw(node)), gain=draw(anyfloat)))
            else:
                els.append(BehavioralSource(name("e"), (a, b), kind="v", expr=draw(behaviour)))
        elif kind == "G":
            els.append(VCCS(name("g"), (a, b, draw(node), draw(node)), gain=draw(anyfloat)))
        elif kind == "F":
            els.append(CCCS(name("f"), (a, b), control=vsrc.name, gain=draw(anyfloat)))
        elif kind == "H":
            els.append(CCVS(name("h"), (a, b), control=vsrc.name, gain=draw(anyfloat)))
        elif kind == "B":
            els.append(
                BehavioralSource(
                    name("b"), (a, b), kind=draw(st.sampled_from("vi")), expr=draw(behaviour)
                )
            )
        elif kind == "S":
            els.append(
                Switch(
                    name("s"),
                    (a, b, draw(node), draw(node)),
                    model=smod,
                    initial_on=draw(st.sampled_from([None, True, False])),
                )
            )
    if len(inductors) >= 2:
        els.append(Coupling(name("k"), (), inductors=tuple(inductors[:2]), k=0.5))
    used = {n for e in els for n in e.nodes} | {
        a
        for e in els
        for v in (getattr(e, "value", None), getattr(e, "expr", None), getattr(e, "charge", None))
        if v is not None and not isinstance(v, float)
        for s in __import__("circsim.expr", fromlist=["signals_of"]).signals_of(v)
        for a in s.args
    }
    for n in sorted(used - {"0"}):  # every node an expression reads must exist
        if not any(n in e.nodes for e in els):
            els.append(Resistor(name("r"), (n, "0"), value=1.0))
    analyses = draw(
        st.lists(
            st.one_of(
                st.just(Op()),
                st.builds(
                    lambda a, b, uic: Tran(a, a + b, 0.0, None, uic),
                    st.floats(0, 1),
                    positive,
                    st.booleans(),
                ),
                st.builds(
                    lambda vals: DCSweep([(vsrc.name, tuple(vals))]),
                    st.lists(anyfloat, min_size=1, max_size=4),
                ),
            ),
            max_size=3,
        )
    )
    c = Circuit(
        title=draw(st.sampled_from(["a title", "RC (test) {x}", "* star title"])),
        elements=els,
        analyses=analyses,
        options=draw(
            st.dictionaries(st.sampled_from(["reltol", "abstol", "gmin"]), positive, max_size=2)
        )
        # an iteration count is a whole number (a fraction is refused, issue 17)
        | draw(st.sampled_from([{}, {"itl4": float(draw(st.integers(1, 500)))}]))
        | draw(st.sampled_from([{}, {"method": "gear"}, {"noecho": True}])),
        ic={
            n: draw(anyfloat)
            for n in draw(
                st.sets(
                    st.sampled_from(
                        [e.nodes[0] for e in els if e.nodes and e.nodes[0] != "0"] or ["n1"]
                    ),
                    max_size=2,
                )
            )
        },
        outputs=draw(st.none() | st.just([f"V({els[0].nodes[0]})", f"I({vsrc.name})"])),
        steps=draw(
            st.sampled_from([[], [StepSpec(vsrc.name, (1.0, 2.0), is_param=True, device=True)]])
        ),
        temp=draw(st.sampled_from([27.0, 37.0])),
        annotations=draw(st.sampled_from([[], [("role", "lv_pressure V(n1)")]])),
    )
    c.ic = {n: v for n, v in c.ic.items() if n in c.nodes()}
    return c


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(circuits())
def test_print_then_parse_gives_the_same_circuit(c):
    text = circuit_to_netlist(c)
    back = load(text)
    assert _strip(back.elements) == _strip(c.elements), text
    assert _strip(back.analyses) == _strip(c.analyses), text
    assert back.options == c.options
    assert back.ic == c.ic and back.outputs == c.outputs and back.temp == c.temp
    assert _strip(back.steps) == _strip(c.steps)
    assert back.annotations == c.annotations
    assert back.title == c.title
    # and printing is stable
    assert circuit_to_netlist(back) == text


GOOD = [p for p in sorted(DATA.glob("*.cir"))]
SPECIALS = list("{}()=,;*+'\"\n\t$/.\\") + ["\x00", "é", "PARAMS:", ".SUBCKT", "X", "{{", "1e999"]


def _mutate(text: str, rng: random.Random) -> str:
    lines = text.split("\n")
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(7)
        if op == 0 and text:
            i = rng.randrange(len(text))
            text = text[:i] + text[i + 1 :]
        elif op == 1:
            i = rng.randrange(len(text) + 1)
            text = text[:i] + rng.choice(SPECIALS) + text[i:]
        elif op == 2:
            lines = text.split("\n")
            if lines:
                del lines[rng.randrange(len(lines))]
            text = "\n".join(lines)
        elif op == 3:
            lines = text.split("\n")
            i = rng.randrange(len(lines))
            lines.insert(rng.randrange(len(lines) + 1), lines[i])
            text = "\n".join(lines)
        elif op == 4:
            text = text[: rng.randrange(len(text) + 1)]
        elif op == 5:
            lines = text.split("\n")
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
            text = "\n".join(lines)
        else:
            words = text.split(" ")
            if words:
                i = rng.randrange(len(words))
                words[i] = rng.choice(["", "0", "{", "x1", "-", "1MEG", "V(", "=", "PWL"])
            text = " ".join(words)
    del lines
    return text


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(GOOD), st.integers(0, 2**32 - 1))
def test_corrupted_netlists_fail_cleanly(path, seed):
    text = _mutate(path.read_text(), random.Random(seed))
    try:
        load(text + "\n")
    except NetlistError as exc:
        exc.format()  # formatting must not fail either


@pytest.mark.parametrize("seed", range(40))
def test_corrupted_netlists_through_the_cli(seed, tmp_path, capsys):
    rng = random.Random(seed)
    path = GOOD[seed % len(GOOD)]
    bad = tmp_path / path.name
    bad.write_text(_mutate(path.read_text(), rng), errors="surrogateescape")
    for extra in path.parent.iterdir():  # includes resolve next to the netlist
        if extra.is_file() and extra.suffix in (".lib", ".net", ".txt"):
            (tmp_path / extra.name).write_bytes(extra.read_bytes())
    code = main(["check", str(bad)])
    out, err = capsys.readouterr()
    assert code in (0, 1), err
    assert "Traceback" not in out + err and "internal error" not in err, err
