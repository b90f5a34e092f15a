"""Output node map parsing and validation: good maps read right, bad maps name key and line."""

from __future__ import annotations

import pytest

from circsim.errors import NetlistError
from circsim.rig.nodemap import MapError, load_map, parse_map

GOOD = """
rate_hz = 500
alarm_count = 3
safe_ramp_s = 0.5
title = "test rig"

[[channel]]
name = "piston_mm"
signal = "V(lv)"
scale = 1.5
offset = -10
min = 0.0
max = 150.0
slew = 500.0
unit = "mm"
safe = 20.0

[[channel]]
name = "clamp"
signal = "v( RS , 0 )"
table = [[0.5, 10.0], [1.0, 5.0], [2.0, 1.0]]
min = 0
max = 10

[[channel]]
name = "flow"
signal = "i(Vm)"
min = -500
max = 500

[[input]]
name = "ao_meas"
source = "Vmeas"
timeout_s = 0.05
fallback = "netlist"
"""


def test_good_map_reads_every_key(write_map):
    nm = load_map(write_map(GOOD))
    assert nm.rate_hz == 500.0 and nm.alarm_count == 3 and nm.safe_ramp_s == 0.5
    assert nm.title == "test rig"
    assert nm.names == ["piston_mm", "clamp", "flow"]
    p, c, f = nm.channels
    assert (p.scale, p.offset, p.min, p.max, p.slew, p.unit, p.safe) == (
        1.5,
        -10.0,
        0.0,
        150.0,
        500.0,
        "mm",
        20.0,
    )
    assert c.table == ((0.5, 10.0), (1.0, 5.0), (2.0, 1.0)) and c.slew is None
    assert (f.scale, f.offset) == (1.0, 0.0)
    assert nm.inputs[0].source == "Vmeas" and nm.inputs[0].fallback == "netlist"
    assert nm.inputs[0].timeout_s == 0.05
    # V(RS,0) reads only V(RS): ground is never emitted
    assert nm.required_signals() == ["V(lv)", "V(RS)", "I(Vm)"]


def test_validate_accepts_case_insensitive_names(write_map):
    nm = load_map(write_map(GOOD))
    nm.validate(["time", "v(LV)", "V(rs)", "I(VM)"], sources=["VMEAS"])


def _err(write_map, text: str) -> MapError:
    with pytest.raises(MapError) as ei:
        load_map(write_map(text))
    assert isinstance(ei.value, NetlistError)
    return ei.value


def _line_of(text: str, needle: str, after: str | None = None) -> int:
    lines = text.lstrip("\n").splitlines()
    start = 0
    if after is not None:
        start = next(i for i, ln in enumerate(lines) if after in ln)
    return next(i for i in range(start, len(lines)) if needle in lines[i]) + 1


def test_unknown_signal_names_signal_and_line(write_map):
    nm = load_map(write_map(GOOD))
    with pytest.raises(MapError) as ei:
        nm.validate(["V(lv)", "I(vm)"], sources=["Vmeas"])
    e = ei.value
    assert "V(RS)" in e.message and "clamp" in e.message
    assert e.line == _line_of(GOOD, 'signal = "v( RS , 0 )"')
    assert e.file.endswith("map.toml")
    assert "signal" in e.pos.text
    assert "V(lv)" in e.message  # what exists is listed


def test_unknown_source_for_input(write_map):
    nm = load_map(write_map(GOOD))
    with pytest.raises(MapError) as ei:
        nm.validate(["V(lv)", "V(rs)", "I(vm)"], sources=["V1"])
    assert "Vmeas" in ei.value.message and ei.value.line == _line_of(GOOD, 'source = "Vmeas"')


def test_missing_clamp(write_map):
    text = GOOD.replace("max = 500\n", "")
    e = _err(write_map, text)
    assert "'max'" in e.message and "flow" in e.message
    # the line is the [[channel]] header of the third channel
    assert e.line == _line_of(text, "[[channel]]", after='name = "clamp"')
    assert e.pos.text.strip() == "[[channel]]"


def test_non_monotonic_table(write_map):
    text = GOOD.replace("[1.0, 5.0], [2.0, 1.0]", "[2.0, 5.0], [1.0, 1.0]")
    e = _err(write_map, text)
    assert "table" in e.message and "increasing" in e.message and "row 3" in e.message
    assert e.line == _line_of(text, "table =")


@pytest.mark.parametrize("rate", ["0", "-5", "nan", '"fast"'])
def test_bad_rate(write_map, rate):
    text = GOOD.replace("rate_hz = 500", f"rate_hz = {rate}")
    e = _err(write_map, text)
    assert "rate_hz" in e.message and e.line == 1


def test_missing_rate(write_map):
    e = _err(write_map, GOOD.replace("rate_hz = 500\n", ""))
    assert "rate_hz" in e.message


def test_unknown_key_in_channel(write_map):
    text = GOOD.replace("slew = 500.0", "slew_rate = 500.0")
    e = _err(write_map, text)
    assert "slew_rate" in e.message and "piston_mm" in e.message
    assert e.line == _line_of(text, "slew_rate")
    assert e.col == 1


def test_unknown_top_level_key(write_map):
    text = GOOD.replace("alarm_count = 3", "alarms = 3")
    e = _err(write_map, text)
    assert "alarms" in e.message and e.line == 2


def test_scale_and_table_together(write_map):
    text = GOOD.replace("min = 0\nmax = 10", "min = 0\nmax = 10\nscale = 2")
    e = _err(write_map, text)
    assert "scale" in e.message and "table" in e.message


def test_safe_outside_limits_and_min_above_max(write_map):
    e = _err(write_map, GOOD.replace("safe = 20.0", "safe = 200.0"))
    assert "safe" in e.message
    e = _err(write_map, GOOD.replace("min = -500", "min = 900"))
    assert "max" in e.message and "below" in e.message


def test_bad_signal_text(write_map):
    e = _err(write_map, GOOD.replace('"i(Vm)"', '"P(x)"'))
    assert "signal" in e.message and "P(x)" in e.message


def test_toml_syntax_error_has_line(write_map):
    text = GOOD.replace("scale = 1.5", "scale = ")
    e = _err(write_map, text)
    assert "TOML" in e.message and e.line == _line_of(text, "scale = ")


def test_duplicate_channel_name(write_map):
    text = GOOD.replace('name = "clamp"', 'name = "piston_mm"')
    e = _err(write_map, text)
    assert "duplicate" in e.message and e.line == _line_of(
        text, 'name = "piston_mm"', "safe = 20.0"
    )


def test_bad_fallback_and_no_channels(write_map):
    e = _err(write_map, GOOD.replace('"netlist"', '"panic"'))
    assert "fallback" in e.message
    e = _err(write_map, "rate_hz = 100\n")
    assert "no [[channel]]" in e.message


def test_negative_slew(write_map):
    e = _err(write_map, GOOD.replace("slew = 500.0", "slew = -1"))
    assert "slew" in e.message and "> 0" in e.message


def test_missing_file():
    with pytest.raises(MapError) as ei:
        load_map("/nonexistent/map.toml")
    assert "cannot read" in ei.value.message


def test_parse_map_from_text():
    nm = parse_map('rate_hz = 10\n[[channel]]\nname="a"\nsignal="V(x)"\nmin=0\nmax=1\n')
    assert nm.required_signals() == ["V(x)"]


def test_measures_names_a_channel_or_a_model_signal(write_map):
    # [[input]] measures: what model vs measured pairs it with (report, compare, hemo)
    text = GOOD.replace('fallback = "netlist"', 'fallback = "netlist"\nmeasures = "PISTON_mm"')
    text += '[[input]]\nname = "q_meas"\nsource = "Iq"\nmeasures = "v( Ra )"\n'
    nm = load_map(write_map(text))
    assert nm.pairs() == {"ao_meas": "piston_mm", "q_meas": "v( Ra )"}  # a channel's spelling
    assert nm.inputs[0].measures_ref is None and nm.inputs[1].measures_ref.name == "V(Ra)"
    assert nm.required_signals()[-1] == "V(Ra)"  # emitted, so a recording holds it
    nm.validate(["V(lv)", "V(rs)", "I(vm)", "v(ra)"], sources=["Vmeas", "Iq"])
    with pytest.raises(MapError) as ei:  # a signal the circuit lacks, at its line
        nm.validate(["V(lv)", "V(rs)", "I(vm)"], sources=["Vmeas", "Iq"])
    assert "q_meas" in ei.value.message and "v( Ra )" in ei.value.message
    assert ei.value.line == _line_of(text, 'measures = "v( Ra )"')


@pytest.mark.parametrize("bad", ["V(a,b)", "V(0)", "{2*V(lv)}", ""])
def test_measures_that_is_neither_is_refused_at_its_line(write_map, bad):
    text = GOOD.replace('fallback = "netlist"', f'fallback = "netlist"\nmeasures = "{bad}"')
    with pytest.raises(MapError) as ei:
        load_map(write_map(text))
    assert "neither a channel of this map (piston_mm, clamp, flow)" in ei.value.message
    assert ei.value.line == _line_of(text, "measures =")
    with pytest.raises(MapError, match="must be a string"):
        load_map(write_map(GOOD.replace('fallback = "netlist"', "measures = 3")))
