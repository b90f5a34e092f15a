"""SPICE numbers: engineering suffixes and ignored trailing letters.

Used by the netlist parser and the expression parser alike, so both read `10uF`, `2.2k`,
`1MEG`, `5Vdc` and `25MIL` the same way. `M` is milli and `MEG` mega; `1F` is one femto;
`A` is no scale (`5A` is 5 amperes, as in ngspice 39 and PSPICE: no atto). The table is
checked against ngspice itself by tests/ngspice/test_numbers.py and documented in
docs/language.md. This module only converts text to floats; it knows nothing of cards or
expressions.
"""

from __future__ import annotations

import re
from decimal import Decimal

# Decimal so that `10u` is exactly the float nearest 1e-5, as a C strtod of "10e-6" gives.
SCALE = {
    "t": Decimal("1e12"),
    "g": Decimal("1e9"),
    "meg": Decimal("1e6"),
    "k": Decimal("1e3"),
    "mil": Decimal("25.4e-6"),
    "m": Decimal("1e-3"),
    "u": Decimal("1e-6"),
    "µ": Decimal("1e-6"),
    "n": Decimal("1e-9"),
    "p": Decimal("1e-12"),
    "f": Decimal("1e-15"),
}

# A mantissa, then optional letters; the scale is the longest suffix that matches the
# letters' start (meg and mil before m), the rest of the letters are ignored.
NUMBER_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_LETTERS = re.compile(r"[A-Za-zµ_]*")


def _scale_of(letters: str) -> Decimal | None:
    low = letters.lower()
    for suffix in ("meg", "mil"):
        if low.startswith(suffix):
            return SCALE[suffix]
    if low and low[0] in SCALE:
        return SCALE[low[0]]
    return None


def match_number(text: str, start: int = 0) -> tuple[float, int] | None:
    """Read a SPICE number at `start`; return (value, end index) or None if none is there.

    The letters after the mantissa are consumed (they are part of the token), but only a
    known scale prefix among them counts: `5Vdc` is 5, `10uF` is 1e-5.
    """
    m = NUMBER_RE.match(text, start)
    if not m:
        return None
    end = m.end()
    mantissa = m.group(0)
    # `1e` followed by a letter that is not an exponent: the regex already refused it.
    lm = _LETTERS.match(text, end)
    letters = lm.group(0) if lm else ""
    scale = _scale_of(letters)
    value = float(mantissa) if scale is None else float(Decimal(mantissa) * scale)
    return value, end + len(letters)


def parse_number(text: str) -> float | None:
    """The value of a whole token such as `2.2k` or `1MEG`, or None if it is not a number."""
    text = text.strip()
    r = match_number(text)
    if r is None or r[1] != len(text):
        return None
    return r[0]
