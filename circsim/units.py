"""Unit labels for signals: what a plot writes on its axes and the docs call each quantity.

A netlist is in one of two unit systems. "si" is plain SPICE: node voltages in V, branch
currents in A. "cardio" is the electric analogue of the circulation (1 V = 1 mmHg,
1 A = 1 mL/s, 1 F = 1 mL/mmHg); a netlist declares it with the comment directive
`* circsim: units cardio` (hemodynamic `* circsim: role` lines imply it too). Within it a
few node voltages are not pressures (a volume read-out, an elastance):
`* circsim: role lv_volume V(vol)` marks a volume (mL) and
`* circsim: unit V(emx) mmHg/mL` sets any signal's unit explicitly (`-` or `1` for a
dimensionless signal). This module only maps names and annotations to labels: it reads no
files and draws nothing.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from circsim.results.waveforms import canonical_signal

SYSTEMS = ("si", "cardio")

# (voltage unit, current unit) per system.
_BASE = {"si": ("V", "A"), "cardio": ("mmHg", "mL/s")}

QUANTITY = {
    "V": "voltage",
    "A": "current",
    "mmHg": "pressure",
    "mL/s": "flow",
    "mL": "volume",
    "mmHg/mL": "elastance",
    "mL/mmHg": "compliance",
    "": "",
}

_ABBREV = {"lv": "LV", "rv": "RV", "la": "LA", "ra": "RA"}

_DIMENSIONLESS = {"-", "1", "none", "dimensionless"}


@dataclass
class UnitMap:
    """The unit system of one result plus per-signal overrides (canonical name -> unit)."""

    system: str = "si"
    overrides: dict[str, str] = field(default_factory=dict)

    def unit(self, name: str, stored: str | None = None) -> str:
        """The unit of signal `name`; `stored` is what the engine or a reader recorded
        (`V`/`A`), used for the kind when the name does not say it."""
        c = canonical_signal(name)
        if c in self.overrides:
            return self.overrides[c]
        # a bare name the file gives its own unit (a recording's command channel in mm, a
        # measured input in mmHg) is that, not a node voltage
        plain = not name.strip().lower().startswith(("v(", "i("))
        if plain and stored and stored not in ("V", "A", "voltage", "current"):
            return stored
        volt, amp = _BASE[self.system]
        if c.startswith("i(") or stored in ("A", "current"):
            return amp
        if c.startswith("v(") or stored in ("V", "voltage"):
            return volt
        return stored or ""


def units_system(annotations: Iterable[tuple[str, str]] | None) -> str:
    """The unit system a netlist's annotations declare.

    `* circsim: units cardio` gives "cardio", `* circsim: units si` gives "si"; without a
    units line, hemodynamic `role` lines imply "cardio" (only a circulation model names an
    aortic pressure), and anything else is plain SPICE, "si".
    """
    anns = list(annotations or ())
    for key, rest in anns:
        if key.lower() == "units":
            word = rest.split()[0].lower() if rest.split() else ""
            if word in ("cardio", "cardiovascular", "hemodynamic", "mmhg"):
                return "cardio"
            if word in ("si", "spice", "electrical"):
                return "si"
    return "cardio" if any(key.lower() == "role" for key, _ in anns) else "si"


def unit_map(
    annotations: Iterable[tuple[str, str]] | None = None, system: str | None = None
) -> UnitMap:
    """Build the `UnitMap` from `* circsim:` annotations; `system` overrides the declared one."""
    anns = list(annotations or ())
    if system is not None and system not in SYSTEMS:
        raise ValueError(f"unknown unit system {system!r}; expected one of {', '.join(SYSTEMS)}")
    um = UnitMap(system or units_system(anns))
    for key, rest in anns:
        words = rest.split()
        key = key.lower()
        if key == "role" and len(words) >= 2 and um.system == "cardio":
            role, sig = words[0].lower(), words[1].lstrip("-")
            if role.endswith("volume"):
                um.overrides[canonical_signal(sig)] = "mL"
        elif key == "unit" and len(words) >= 2:
            u = " ".join(words[1:])
            um.overrides[canonical_signal(words[0])] = "" if u.lower() in _DIMENSIONLESS else u
    return um


def role_labels(annotations: Iterable[tuple[str, str]] | None) -> dict[str, str]:
    """Canonical signal name -> its hemodynamic role in words (`aortic pressure`), from
    `* circsim: role <role> <signal>` lines; a negated signal (`-I(V_X)`) is left out."""
    out: dict[str, str] = {}
    for key, rest in annotations or ():
        words = rest.split()
        if key.lower() == "role" and len(words) >= 2 and not words[1].startswith("-"):
            text = " ".join(_ABBREV.get(w, w) for w in words[0].lower().split("_"))
            out.setdefault(canonical_signal(words[1]), text)
    return out


def result_unit_map(result, system: str | None = None) -> UnitMap:
    """The `UnitMap` of a `Result`: its `meta["annotations"]` (set when the result came
    from a netlist run) and `meta["units_system"]`, unless `system` is given."""
    meta: Mapping = getattr(result, "meta", None) or {}
    return unit_map(meta.get("annotations"), system or meta.get("units_system"))


def axis_label(unit: str) -> str:
    """`pressure (mmHg)`, `current (A)`, `value` for a dimensionless signal."""
    q = QUANTITY.get(unit)
    if unit == "":
        return "value"
    if q:
        return f"{q} ({unit})"
    return f"({unit})"
