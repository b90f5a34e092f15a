"""The parts of a complex (AC) signal and their names, defined once.

PSPICE's Probe names them `VM(x)` (magnitude), `VDB(x)`, `VP(x)` (phase), `VR(x)`, `VI(x)`,
and `IM(V1)`, … for currents; the AC writers, the Result lookup, `.PRINT AC`, `.MEAS AC`,
compare and plot all take them from here. A leaf module: numpy only, no circsim import.
"""

from __future__ import annotations

import re

import numpy as np

# The parts of a complex (AC) signal, as PSPICE's Probe names them: VM(x), VDB(x), VP(x),
# VR(x), VI(x), and IM(V1), … for currents. The phase is in degrees (PSPICE; ngspice's
# vp() is in radians: docs/semantics.md).
AC_PARTS = {
    "m": "magnitude |x|",
    "db": "magnitude in decibels, 20·log10|x|",
    "p": "phase in degrees, in (−180, 180]",
    "r": "real part",
    "i": "imaginary part",
}
_AC_FORM = re.compile(r"^\s*([vi])(m|db|p|r|i)\s*(\(.*\))\s*$", re.IGNORECASE | re.DOTALL)


def ac_form(name: str) -> tuple[str, str] | None:
    """`VDB(out)` -> ("V(out)", "db"); `IP(V1)` -> ("I(V1)", "p"); None for anything else
    (a plain `V(out)` included)."""
    m = _AC_FORM.match(name)
    if not m:
        return None
    return m.group(1).upper() + m.group(3).strip(), m.group(2).lower()


def ac_label(signal: str, part: str) -> str:
    """The Probe name of one part of a signal: ("V(out)", "db") -> "VDB(out)"."""
    s = signal.strip()
    return s[0].upper() + part.upper() + s[1:]


def ac_part(y: np.ndarray, part: str) -> np.ndarray:
    """One part (a key of AC_PARTS) of a complex signal; "" is the real part, as ngspice
    reads a plain V(x) of an AC analysis."""
    if part == "m":
        return np.abs(y)
    if part == "db":
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(np.abs(y))
    if part == "p":
        return np.degrees(np.angle(y))
    if part == "i":
        return np.imag(y)
    return np.real(y)
