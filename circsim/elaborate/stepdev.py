"""`.STEP` of a device's value (`.STEP R1 1k 10k 1k`, LTspice and PSPICE) as a `.STEP PARAM`.

Runs on the spliced cards, before they are sorted into bodies: for each `.STEP` that names
a top-level R, C, L, V or I element (and no `.PARAM` of that name), the element's value
field becomes `{name}` and a hidden `.PARAM name=<value as written>` is added, so the
step is an ordinary parameter step (variants, the run column named after the element)
and the element is the one card it re-builds. The value of a V or I source is its DC
value. It must not evaluate anything (the parameter machinery does) nor change a card
that no device step names; what it cannot rewrite is "not supported yet" at the element.
"""

from __future__ import annotations

from circsim.errors import CircsimError, NotSupportedError
from circsim.netlist.deck import Brace, Card, Field, KeyValue, Word

_LETTERS = "rclvi"
_KEYS = {"r": ("r", "resistance"), "c": ("c",), "l": ("l",), "v": ("dc",), "i": ("dc",)}


def _stepped_name(card: Card) -> str | None:
    """The device name a `.STEP` card names, or None (a PARAM or TEMP step, or unreadable)."""
    i = 0
    fields = card.fields
    if i < len(fields) and isinstance(fields[i], Word) and fields[i].lower in ("lin", "dec", "oct"):
        i += 1
    if i >= len(fields) or not isinstance(fields[i], Word):
        return None
    name = fields[i].lower
    if name in ("param", "temp") or name[0] not in _LETTERS:
        return None
    return name


def _param_names(cards: list[Card]) -> set[str]:
    out = set()
    for c in cards:
        if c.name == ".param":
            for f in c.fields:
                if isinstance(f, KeyValue) and isinstance(f.key, Word):
                    out.add(f.key.lower)
    return out


def _value_index(card: Card) -> tuple[int, bool] | None:
    """Where the element's value is in its fields: (index, is the value of a KeyValue)."""
    fields = card.fields
    letter = card.name[0]
    keys = _KEYS[letter]
    for k, f in enumerate(fields[2:], 2):
        if isinstance(f, KeyValue) and f.name in keys:
            return k, True
    if len(fields) < 3:
        return None
    f = fields[2]
    if letter in "vi" and isinstance(f, Word) and f.lower == "dc":
        return (3, False) if len(fields) > 3 and _is_value(fields[3]) else None
    return (2, False) if _is_value(f) else None


def _is_value(f: Field) -> bool:
    return isinstance(f, Brace) or (isinstance(f, Word) and f.value is not None)


def rewrite(cards: list[Card], errors: list[CircsimError]) -> tuple[list[Card], set[str]]:
    """`cards` with every device `.STEP`'s element made to read a hidden parameter, and
    the names of those elements (and parameters)."""
    steps = [c for c in cards if c.name == ".step"]
    names = {n for c in steps if (n := _stepped_name(c)) is not None}
    if not names:
        return cards, set()
    names -= _param_names(cards)  # `.STEP R1 …` beside `.PARAM r1=…` steps the parameter
    if not names:
        return cards, set()
    done = set()
    out: list[Card] = []
    params: list[Card] = []
    depth = 0
    for card in cards:
        if card.name == ".subckt":
            depth += 1
        elif card.name == ".ends":
            depth -= 1
        elif depth == 0 and card.name in names:
            hit = _value_index(card)
            if hit is None:
                errors.append(
                    NotSupportedError(
                        f"not supported yet: .STEP of {card.name.upper()}'s value as it is "
                        "written (a plain value, or DC value of a source, is stepped)",
                        card.pos,
                    )
                )
                out.append(card)
                continue
            k, in_kv = hit
            f = card.fields[k]
            value = f.value if in_kv else f
            brace = Brace(card.name, value.where, value.start, value.end)
            new = KeyValue(f.key, brace, f.start, f.end) if in_kv else brace
            fields = (*card.fields[:k], new, *card.fields[k + 1 :])
            key = Word(card.name, value.where, value.start, value.end)
            pv = KeyValue(key, value, value.start, value.end)
            params.append(Card(".param", (pv,), card.pos, card.text, card.end_pos))
            card = Card(card.name, fields, card.pos, card.text, card.end_pos)
            done.add(card.name)
        out.append(card)
    return params + out, done


__all__ = ["rewrite"]
