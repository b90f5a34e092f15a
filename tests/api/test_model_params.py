"""The `.MODEL` parameter tables (declared with the devices, `registry.model_params()`,
which the reference docs print) agree with the device code: devices built from empty models
carry the table's defaults, given values land where the table says (area scaling, the CJ0
alias), the ideal-valve rule holds, and the names the devices read are exactly the table's
names."""

from __future__ import annotations

import ast
import inspect
import math

import pytest

from circsim import api, registry
from circsim.devices import diode, switch

MODEL_PARAMS = registry.model_params()


def _inv(r: float) -> float:
    return 1.0 / r  # the hysteretic switches keep conductances


# How each table parameter shows on the built device: (attribute, value from the parameter).
SHOCKLEY = {
    "is": ("is_", None),
    "n": ("n", None),
    "rs": ("rs", None),
    "bv": ("bv", None),
    "ibv": ("ibv", None),
    "cjo": ("cjo", None),
    "vj": ("vj", None),
    "m": ("m", None),
    "fc": ("fc", None),
    "tt": ("tt", None),
    "eg": ("eg", None),
    "xti": ("xti", None),
    "nr": ("nr", None),
}
IDEAL = {
    "ron": ("ron", None),
    "roff": ("goff", lambda r: 0.0 if math.isinf(r) or r <= 0 else 1.0 / r),
    "vfwd": ("vfwd", None),
}
HYSTERETIC = {"vt": ("vt", None), "vh": ("vh", None), "ron": ("gon", _inv), "roff": ("goff", _inv)}
HYSTERETIC_I = {
    "it": ("vt", None),
    "ih": ("vh", None),
    "ron": ("gon", _inv),
    "roff": ("goff", _inv),
}
SMOOTH = {
    "ron": ("ron", None),
    "roff": ("roff", None),
    "von": ("xon", None),
    "voff": ("xoff", None),
}
SMOOTH_I = {
    "ron": ("ron", None),
    "roff": ("roff", None),
    "ion": ("xon", None),
    "ioff": ("xoff", None),
}

# The one netlist: one device of every model kind; `models` fills the .MODEL cards.
NETLIST = """model parameters
v1 1 0 1
r1 1 0 1k
d1 1 0 dd {area}
s1 1 0 1 0 msw
s2 1 0 1 0 mvs
w1 1 0 v1 mcsw
w2 1 0 v1 mis
.model dd d({d})
.model msw sw({sw})
.model mvs vswitch({vswitch})
.model mcsw csw({csw})
.model mis iswitch({iswitch})
.end
"""


def _devices(area: str = "", **models: str) -> dict[str, object]:
    cards = {k: models.get(k, "") for k in ("d", "sw", "vswitch", "csw", "iswitch")}
    circuit = api.load(NETLIST.format(area=area, **cards))
    return {d.name: d for d in api.compile_circuit(circuit).devices}


def _default(kind: str, name: str):
    return next(p.default for p in MODEL_PARAMS[kind] if p.name == name)


def _check(device, kind: str, mapping: dict, values: dict[str, float] | None = None) -> None:
    for name, (attr, conv) in mapping.items():
        value = values[name] if values else _default(kind, name)
        expected = conv(value) if conv else value
        assert getattr(device, attr) == pytest.approx(expected, rel=1e-12), (kind, name)


def test_the_table_covers_every_model_type_and_parameter_mapping():
    assert set(MODEL_PARAMS) == {k for sig in registry.signatures() for k in sig.models}
    covered = {
        # TNOM moves IS: tests/ngspice/test_step_temp; ISR and IKF (no default) below
        "d": {*SHOCKLEY, *IDEAL, "ideal", "tnom", "isr", "ikf"},
        "sw": set(HYSTERETIC),
        "csw": set(HYSTERETIC_I),
        "vswitch": set(SMOOTH),
        "iswitch": set(SMOOTH_I),
        "r": {"rsh", "defw", "narrow", "short", "r", "tc1", "tc2"},
        "res": {"r", "tc1", "tc2"},
    }
    for kind, params in MODEL_PARAMS.items():
        assert [p.name for p in params] == list(dict.fromkeys(p.name for p in params)), kind
        assert {p.name for p in params} == covered[kind], kind
        assert all(p.doc and p.name == p.name.lower() for p in params), kind


def test_empty_models_give_the_table_defaults():
    devs = _devices()
    assert type(devs["d1"]) is diode.ShockleyDiode
    _check(devs["d1"], "d", SHOCKLEY)
    assert type(devs["s1"]) is type(devs["w1"]) is switch.HystereticSwitch
    _check(devs["s1"], "sw", HYSTERETIC)
    _check(devs["w1"], "csw", HYSTERETIC_I)
    assert type(devs["s2"]) is type(devs["w2"]) is switch.SmoothSwitch
    _check(devs["s2"], "vswitch", SMOOTH)
    _check(devs["w2"], "iswitch", SMOOTH_I)


def test_ideal_valve_defaults_when_only_ideal_is_given():
    dev = _devices(d="ideal=1")["d1"]
    assert type(dev) is diode.IdealDiode
    _check(dev, "d", IDEAL)


@pytest.mark.parametrize("given", ["ron=0.01", "roff=1e9", "vfwd=0.3", "ideal=1", "ideal=0"])
def test_any_ideal_key_selects_the_ideal_valve(given):
    assert type(_devices(d=f"is=1e-12 {given}")["d1"]) is diode.IdealDiode


def test_given_values_land_where_the_table_says():
    d = {"is": 2e-12, "n": 1.7, "rs": 10.0, "bv": 50.0, "ibv": 2e-3}
    d |= {"cjo": 3e-12, "vj": 0.7, "m": 0.33, "fc": 0.4, "tt": 5e-9, "eg": 0.69, "xti": 2.0}
    d |= {"nr": 1.8}
    sw = {"vt": 0.5, "vh": -0.1, "ron": 2.0, "roff": 1e8}
    csw = {"it": 1e-3, "ih": 2e-4, "ron": 3.0, "roff": 1e7}
    vs = {"ron": 0.5, "roff": 1e5, "von": 2.0, "voff": 0.5}
    isw = {"ron": 0.5, "roff": 1e5, "ion": 5e-3, "ioff": 1e-3}

    def card(values: dict[str, float]) -> str:
        return " ".join(f"{k}={v!r}" for k, v in values.items())

    devs = _devices(d=card(d), sw=card(sw), csw=card(csw), vswitch=card(vs), iswitch=card(isw))
    _check(devs["d1"], "d", SHOCKLEY, d)
    _check(devs["s1"], "sw", HYSTERETIC, sw | {"vh": 0.1})  # the hysteresis is |VH|
    _check(devs["w1"], "csw", HYSTERETIC_I, csw)
    _check(devs["s2"], "vswitch", SMOOTH, vs)
    _check(devs["w2"], "iswitch", SMOOTH_I, isw)


def test_area_scales_is_ibv_cjo_and_divides_rs():
    values = {"is": 1e-12, "rs": 10.0, "ibv": 1e-3, "cjo": 1e-12, "n": 2.0}
    dev = _devices(area="4", d=" ".join(f"{k}={v!r}" for k, v in values.items()))["d1"]
    scaled = values | {"is": 4e-12, "rs": 2.5, "ibv": 4e-3, "cjo": 4e-12}
    _check(dev, "d", {k: SHOCKLEY[k] for k in values}, scaled)


def test_isr_and_ikf_are_off_unless_given_and_scale_with_the_area():
    plain = _devices()["d1"]
    assert plain.isr is None and plain.ikf is None
    dev = _devices(area="3", d="isr=2e-11 nr=2 ikf=0.1")["d1"]
    assert dev.isr == pytest.approx(6e-11) and dev.ikf == pytest.approx(0.3) and dev.nr == 2
    assert _devices(d="ikf=0")["d1"].ikf is None  # ngspice: a knee below EPSMIN is none


def test_cj0_is_an_alias_of_cjo():
    assert _devices(d="cj0=7e-12")["d1"].cjo == pytest.approx(7e-12)


def _names_read(module, classes: tuple[str, ...]) -> set[str]:
    """Every string in the first argument of a `p.get(...)` inside the given classes."""
    names: set[str] = set()
    for cls in ast.parse(inspect.getsource(module)).body:
        if isinstance(cls, ast.ClassDef) and cls.name in classes:
            for node in ast.walk(cls):
                if (
                    isinstance(node, ast.Call)
                    and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "get"
                    and ast.unparse(node.func.value) in ("p", "self.p")
                    and node.args
                ):
                    for c in ast.walk(node.args[0]):
                        if isinstance(c, ast.Constant) and isinstance(c.value, str):
                            names.add(c.value)
    return names


def test_the_devices_read_exactly_the_tables_names():
    d = {p.name for p in MODEL_PARAMS["d"]}
    read_d = _names_read(diode, ("ShockleyDiode", "IdealDiode")) | set(diode.IDEAL_KEYS)
    assert read_d - {"cj0"} == d  # CJ0 is CJO's alias, named in its doc
    hyst = _names_read(switch, ("HystereticSwitch",))
    assert hyst == {p.name for k in ("sw", "csw") for p in MODEL_PARAMS[k]}
    smooth = _names_read(switch, ("SmoothSwitch",))
    assert smooth == {p.name for k in ("vswitch", "iswitch") for p in MODEL_PARAMS[k]}
    assert "CJ0" in next(p.doc for p in MODEL_PARAMS["d"] if p.name == "cjo")


def test_the_resistor_elaboration_reads_exactly_the_tables_names():
    """The R/RES model parameters are read where the value is computed (elaboration):
    every `p.get("x")`, `p["x"]` and `model_tc.get("x")` there names a table entry, and
    every entry is read."""
    from circsim.elaborate import elements

    read_names = set()
    for fn in (elements._r_with_model, elements.build_r):
        for node in ast.walk(ast.parse(inspect.getsource(fn))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "get"
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id in ("p", "model_tc")
            ):
                read_names.add(node.args[0].value)
            if (
                isinstance(node, ast.Subscript)
                and isinstance(node.value, ast.Name)
                and node.value.id == "p"
            ):
                read_names.add(node.slice.value)
    table = {p.name for k in ("r", "res") for p in MODEL_PARAMS[k]}
    assert read_names == table
