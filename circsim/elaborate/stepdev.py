"""`.STEP` of a device's value (`.STEP R1 1k 10k 1k`, LTspice and PSPICE) or of a model
parameter (PSPICE's `.STEP RES RMOD(R) 0.9 1.1 0.1`, Xyce's `.STEP DMOD:IS …`) as a
`.STEP PARAM`.

Runs on the spliced cards, before they are sorted into bodies: for each `.STEP` that names
a top-level R, C, L, V or I element (and no `.PARAM` of that name), the element's value
field becomes `{name}` and a hidden `.PARAM name=<value as written>` is added, so the
step is an ordinary parameter step (variants, the run column named after the element)
and the element is the one card it re-builds. The value of a V or I source is its DC
value. It must not evaluate anything (the parameter machinery does) nor change a card
that no device step names; what it cannot rewrite is "not supported yet" at the element.
A model parameter's step works the same on a top-level `.MODEL` card: the parameter's
value becomes `{model.param}` (added with its default when the card does not give it),
a hidden `.PARAM model.param`, and the step card names it.
"""

from __future__ import annotations

from circsim.errors import CircsimError, NotSupportedError
from circsim.netlist.deck import Brace, Card, Field, Group, KeyValue, Word

_LETTERS = "rclvi"
_SWEEPS = ("lin", "dec", "oct")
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


def _model_step(card: Card) -> tuple[str, str, int, int] | None:
    """(model, parameter, first and last index of the fields that name them) of a model
    parameter's `.STEP`: `[LIN|DEC|OCT] TYPE MODEL(PARAM) …` or `… MODEL:PARAM …`."""
    fields = card.fields
    i = 1 if fields and isinstance(fields[0], Word) and fields[0].lower in _SWEEPS else 0
    if i + 1 < len(fields) and isinstance(fields[i], Word) and isinstance(fields[i + 1], Group):
        g = fields[i + 1]
        if fields[i].lower not in _SWEEPS + ("param", "list") and g.head and len(g.items) == 1:
            if isinstance(g.items[0], Word):
                return g.head.lower(), g.items[0].lower, i, i + 1
    if i < len(fields) and isinstance(fields[i], Word) and fields[i].lower.count(":") == 1:
        model, param = fields[i].lower.split(":")
        if model and param:
            return model, param, i, i
    return None


def _rewrite_models(cards: list[Card], errors: list[CircsimError]) -> tuple[list[Card], set[str]]:
    """The model-parameter steps of `cards` made parameter steps (see the docstring)."""
    from circsim.registry import model_params

    wanted: dict[str, list[Card]] = {}
    for c in cards:
        if c.name == ".step" and (hit := _model_step(c)) is not None:
            wanted.setdefault(f"{hit[0]}.{hit[1]}", []).append(c)
    if not wanted:
        return cards, set()
    tables = model_params()
    out, params, done, depth = [], [], set(), 0
    for card in cards:
        if card.name in (".subckt", ".ends"):
            depth += 1 if card.name == ".subckt" else -1
        elif card.name == ".step" and (hit := _model_step(card)) is not None:
            model, param, a, b = hit
            key = f"{model}.{param}"
            f0, f1 = card.fields[a], card.fields[b]
            word = Word(key, f0.where, f0.start, f1.end)
            card = Card(".step", (*card.fields[:a], word, *card.fields[b + 1 :]), card.pos,
                        card.text, card.end_pos)  # fmt: skip
        elif card.name == ".model" and depth == 0 and card.fields:
            model = card.fields[0].lower if isinstance(card.fields[0], Word) else None
            for key in [k for k in wanted if k.split(".", 1)[0] == model]:
                new = _model_param(card, key.split(".", 1)[1], key, tables, params)
                if new is None:
                    errors.append(
                        NotSupportedError(
                            f"not supported yet: .STEP of {key.replace('.', ':').upper()}: "
                            "the model does not read that parameter",
                            wanted[key][0].pos,
                        )
                    )
                    done.add(key)  # said here; not "neither a parameter nor a source" too
                    continue
                card = new
                done.add(key)
        out.append(card)
    elements = {c.name for c in cards if not c.name.startswith(".")}
    for key, steps in wanted.items():
        if key not in done:
            done.add(key)
            owner = key.split(".", 1)[0]
            what = (
                f"an instance parameter ({key.replace('.', ':').upper()})"
                if owner in elements
                else f"a parameter of model {owner!r}: no top-level .MODEL of that name"
            )
            errors.append(NotSupportedError(f"not supported yet: .STEP of {what}", steps[0].pos))
    return params + out, done


def _model_param(card: Card, param: str, key: str, tables, params: list) -> Card | None:
    """`card` (a .MODEL) with `param` reading `{key}`, the hidden `.PARAM key` appended to
    `params`; None when the model's type has no such parameter."""
    fields = list(card.fields)
    kind, at = None, 1
    if len(fields) > 1 and isinstance(fields[1], Group) and fields[1].head:
        kind = fields[1].head.lower()
        items, at = list(fields[1].items), None
    elif len(fields) > 1 and isinstance(fields[1], Word):
        kind = fields[1].lower
        items = fields[2:]
        if items and isinstance(items[0], Group) and items[0].head is None:
            items, at = list(items[0].items), 2
    else:
        return None
    table = {p.name: p for p in tables.get(kind, ())}
    if param not in table:
        return None
    where = card.fields[0]
    value = None
    for k, f in enumerate(items):
        if isinstance(f, KeyValue) and f.name == param:
            value = f.value
            items[k] = KeyValue(f.key, Brace(key, f.value.where, f.value.start, f.value.end),
                                f.start, f.end)  # fmt: skip
            break
    text = card.text
    if value is None:
        default = table[param].default
        if not isinstance(default, float):
            return None
        # the hidden .PARAM's value is read from its card's text: the default is appended
        text = f"{card.text} {default!r}"
        value = Word(repr(default), where.where, len(card.text) + 1, len(text))
        k_word = Word(param, where.where, where.start, where.end)
        items.append(KeyValue(k_word, Brace(key, where.where, where.start, where.end),
                              where.start, where.end))  # fmt: skip
    pkey = Word(key, value.where, value.start, value.end)
    params.append(Card(".param", (KeyValue(pkey, value, value.start, value.end),), card.pos,
                       text, card.end_pos))  # fmt: skip
    if at is None:
        g = fields[1]
        fields[1] = Group(g.head, tuple(items), g.where, g.start, g.end, g.spaced)
    elif at == 2:
        g = fields[2]
        fields[2:3] = [Group(g.head, tuple(items), g.where, g.start, g.end, g.spaced)]
    else:
        fields[2:] = items
    # the text names the parameter too, so that a variant plan sees the model reads it
    # (circsim.elaborate.variants reads card texts) and elaborates each variant in full
    return Card(card.name, tuple(fields), card.pos, f"{card.text} {{{key}}}", card.end_pos)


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
    cards, models = _rewrite_models(cards, errors)
    steps = [c for c in cards if c.name == ".step" and _model_step(c) is None]
    names = {n for c in steps if (n := _stepped_name(c)) is not None} - models
    names -= _param_names(cards)  # `.STEP R1 …` beside `.PARAM r1=…` steps the parameter
    if not names:
        return cards, models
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
    return params + out, done | models


__all__ = ["rewrite"]
