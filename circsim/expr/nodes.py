"""The expression tree: immutable nodes shared by the parser, the rewriters and the compiler.

Every stage of the expression engine (parse, substitute, diff, print, compile) builds or reads
these frozen dataclasses and nothing else; they hold no behaviour beyond their fields. Nodes
compare and hash by structure only; the hash is computed once, when a node is built from its
children, so hashing a tall tree is O(1) and never recurses. The optional `off` (the
character offset of the node in the text it was parsed from, for error messages) is
excluded, so a tree built by hand equals the parsed one. This module must not import from
the rest of circsim.expr.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from circsim.errors import SourcePos


@dataclass(frozen=True)
class Const:
    """A number (suffixes already applied: `2.5meg` is Const(2.5e6))."""

    value: float
    off: int | None = field(default=None, compare=False, repr=False)
    _hash: int = field(default=0, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_hash", hash(("Const", self.value)))

    def __reduce__(self):  # rebuild on unpickling: str hashes differ between processes
        return (Const, (self.value, self.off))

    def __hash__(self) -> int:
        return self._hash


@dataclass(frozen=True)
class Name:
    """A parameter or reserved variable (`time`, `temp`), lower-case."""

    name: str
    off: int | None = field(default=None, compare=False, repr=False)
    _hash: int = field(default=0, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_hash", hash(("Name", self.name)))

    def __reduce__(self):  # rebuild on unpickling: str hashes differ between processes
        return (Name, (self.name, self.off))

    def __hash__(self) -> int:
        return self._hash


@dataclass(frozen=True)
class Call:
    """A built-in or user-function call, function name lower-case."""

    func: str
    args: tuple[Expr, ...]
    off: int | None = field(default=None, compare=False, repr=False)
    _hash: int = field(default=0, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_hash", hash(("Call", self.func, self.args)))

    def __reduce__(self):  # rebuild on unpickling: str hashes differ between processes
        return (Call, (self.func, self.args, self.off))

    def __hash__(self) -> int:
        return self._hash


@dataclass(frozen=True)
class Unary:
    """`-x` or `!x` (PSPICE `~` is read as `!`; a unary `+` leaves no node)."""

    op: str
    arg: Expr
    off: int | None = field(default=None, compare=False, repr=False)
    _hash: int = field(default=0, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_hash", hash(("Unary", self.op, self.arg)))

    def __reduce__(self):  # rebuild on unpickling: str hashes differ between processes
        return (Unary, (self.op, self.arg, self.off))

    def __hash__(self) -> int:
        return self._hash


@dataclass(frozen=True)
class Binary:
    """`left op right`; op is one of BINARY_OPS (`^` is stored as `**`, `<>` as `!=`,
    PSPICE `&`/`|` as `&&`/`||`)."""

    op: str
    left: Expr
    right: Expr
    off: int | None = field(default=None, compare=False, repr=False)
    _hash: int = field(default=0, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_hash", hash(("Binary", self.op, self.left, self.right)))

    def __reduce__(self):  # rebuild on unpickling: str hashes differ between processes
        return (Binary, (self.op, self.left, self.right, self.off))

    def __hash__(self) -> int:
        return self._hash


@dataclass(frozen=True)
class Ternary:
    """`cond ? a : b` (nonzero cond picks a)."""

    cond: Expr
    a: Expr
    b: Expr
    off: int | None = field(default=None, compare=False, repr=False)
    _hash: int = field(default=0, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_hash", hash(("Ternary", self.cond, self.a, self.b)))

    def __reduce__(self):  # rebuild on unpickling: str hashes differ between processes
        return (Ternary, (self.cond, self.a, self.b, self.off))

    def __hash__(self) -> int:
        return self._hash


@dataclass(frozen=True)
class Signal:
    """`V(n)`, `V(n1,n2)` or `I(vname)`: kind 'v' or 'i', names lower-case as written."""

    kind: str
    args: tuple[str, ...]
    off: int | None = field(default=None, compare=False, repr=False)
    _hash: int = field(default=0, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_hash", hash(("Signal", self.kind, self.args)))

    def __reduce__(self):  # rebuild on unpickling: str hashes differ between processes
        return (Signal, (self.kind, self.args, self.off))

    def __hash__(self) -> int:
        return self._hash

    def __str__(self) -> str:
        return f"{self.kind}({','.join(self.args)})"


Expr = Const | Name | Call | Unary | Binary | Ternary | Signal


@dataclass(frozen=True)
class FuncDef:
    """A `.FUNC name(params) {body}` definition; `pos` locates the body's text for errors."""

    name: str
    params: tuple[str, ...]
    body: Expr
    pos: SourcePos | None = field(default=None, compare=False, repr=False)


BINARY_OPS = ("||", "&&", "==", "!=", "<", "<=", ">", ">=", "+", "-", "*", "/", "**")
COMPARISONS = frozenset(("==", "!=", "<", "<=", ">", ">="))
LOGIC = frozenset(("&&", "||"))


def children(e: Expr) -> tuple[Expr, ...]:
    """The direct sub-expressions of a node, in source order."""
    if isinstance(e, Call):
        return e.args
    if isinstance(e, Unary):
        return (e.arg,)
    if isinstance(e, Binary):
        return (e.left, e.right)
    if isinstance(e, Ternary):
        return (e.cond, e.a, e.b)
    return ()


def with_children(e: Expr, kids: tuple[Expr, ...]) -> Expr:
    """The same node with other children (no simplification); `e` itself if unchanged."""
    if all(a is b for a, b in zip(kids, children(e), strict=True)):
        return e
    if isinstance(e, Call):
        return Call(e.func, kids, off=e.off)
    if isinstance(e, Unary):
        return Unary(e.op, kids[0], off=e.off)
    if isinstance(e, Binary):
        return Binary(e.op, kids[0], kids[1], off=e.off)
    if isinstance(e, Ternary):
        return Ternary(kids[0], kids[1], kids[2], off=e.off)
    return e
