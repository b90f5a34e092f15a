"""Error and warning values shared by every stage of the pipeline.

Every stage (parse, elaborate, compile, solve, write) reports problems with these classes so
that `cli.py` can map them to messages and exit codes in one place. A `SourcePos` points at a
file, a 1-based line (the title is line 1) and a 1-based column, and carries the line's text
so the message can show it with a caret. This module must not import anything from the rest
of circsim: it sits underneath all of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class SourcePos:
    """Where something came from: file, 1-based line and column, and the line's text."""

    file: str
    line: int
    col: int = 1
    text: str = ""

    def at_col(self, col: int) -> SourcePos:
        """The same line, another column."""
        return SourcePos(self.file, self.line, col, self.text)

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}"


def format_diagnostic(kind: str, message: str, pos: SourcePos | None) -> str:
    """`FILE:LINE:COL: kind: message`, then the line and a caret under the column."""
    if pos is None:
        return f"{kind}: {message}"
    head = f"{pos}: {kind}: {message}"
    if not pos.text:
        return head
    text = pos.text.rstrip("\r\n").replace("\t", " ")
    if len(text) > 200:  # a 100 MB single line must not be echoed whole
        start = max(0, pos.col - 100)
        text = text[start : start + 200]
        caret_col = pos.col - start
    else:
        caret_col = pos.col
    caret = " " * max(caret_col - 1, 0) + "^"
    return f"{head}\n    {text}\n    {caret}"


class CircsimError(Exception):
    """Base of every error circsim reports to a user (never shown as a traceback)."""

    exit_code = 1

    def __init__(self, message: str, pos: SourcePos | None = None):
        super().__init__(message)
        self.message = message
        self.pos = pos
        # where the error was reached from, innermost first: the subcircuit instances a
        # library line was flattened through, the overrides in force (as compilers show an
        # instantiation chain)
        self.notes: list[tuple[str, SourcePos | None]] = []

    def add_note(self, text: str, pos: SourcePos | None = None) -> None:
        if (text, pos) not in self.notes:
            self.notes.append((text, pos))

    @property
    def file(self) -> str | None:
        return self.pos.file if self.pos else None

    @property
    def line(self) -> int | None:
        return self.pos.line if self.pos else None

    @property
    def col(self) -> int | None:
        return self.pos.col if self.pos else None

    def format(self) -> str:
        head = format_diagnostic("error", self.message, self.pos)
        return "\n".join([head, *(format_diagnostic("note", t, p) for t, p in self.notes)])

    def __str__(self) -> str:
        return self.format()


class NetlistError(CircsimError):
    """A problem in the netlist text or its meaning (syntax, unresolved names, bad values)."""


class NetlistFileError(NetlistError):
    """The netlist file named on the command line cannot be read (missing, a directory,
    unreadable): a usage error, exit status 2, as docs/cli.md's table says."""

    exit_code = 2


class NetlistSyntaxError(NetlistError):
    """The text does not form valid cards (bad token, unbalanced braces, missing field)."""


class UnresolvedNameError(NetlistError):
    """A parameter, model, subcircuit, node, function or include file that does not resolve."""


class UnknownParameterError(UnresolvedNameError):
    """Overrides of parameters the netlist does not define. The elaborator does not know
    how the caller spelled them, so each caller names them its way: the CLI by its flag
    (`--param nope`, `--grid nope`), the API by its argument (`simulate(nope=...)`)."""

    def __init__(self, names: list[str], known: list[str], how: str = "parameter override"):
        self.names = sorted(names)
        self.known = sorted(known)
        self.how = how
        self.named = False  # set once a caller has said how the names were given
        super().__init__(self._text())

    def _text(self) -> str:
        have = ", ".join(self.known) or "none"
        return (
            f"{self.how} {', '.join(self.names)}: no such .PARAM in the netlist (defined: {have})"
        )

    def name_as(self, how: str, final: bool = True) -> UnknownParameterError:
        """The same error, the names given as `how`. The outermost caller knows best (the
        CLI calls the API), so an API names them with `final=False` and a CLI command's
        naming wins; a command that named them already (`final`) is not overridden."""
        if not self.named:
            self.how, self.named = how, final
            self.message = self._text()
            self.args = (self.message,)
        return self


class ElaborationError(NetlistError):
    """The cards are well formed but do not make a valid circuit (duplicates, cycles, ...)."""


class NonFiniteValueError(ElaborationError):
    """A value that evaluates to no finite number ({0/0}, {log(0)}, {exp(1000)}); the
    elaborator puts the element's name in front."""


class NotSupportedError(NetlistError):
    """A feature that is recognised but not implemented yet; always says so plainly."""


class MultipleErrors(NetlistError):
    """Several independent errors collected in one pass."""

    def __init__(self, errors: list[CircsimError]):
        super().__init__(f"{len(errors)} errors", errors[0].pos if errors else None)
        self.errors = errors

    def format(self) -> str:
        return "\n".join(e.format() for e in self.errors)


class KernelUnsupported(Exception):
    """Internal, never shown as such: the circuit needs something the compiled kernel's code
    generator does not implement (circsim.fast); `pos` is the card of the element that
    needs it, when known. circsim.fast.kernel.compiled makes it a NotSupportedError."""

    pos = None


class SimulationError(CircsimError):
    """The circuit could not be simulated (singular matrix, Newton failure, step too small)."""


class UsageError(CircsimError):
    """Bad command-line use: exit status 2."""

    exit_code = 2


@dataclass
class Diagnostic:
    """A warning or note collected while processing; printed to stderr."""

    message: str
    pos: SourcePos | None = None
    kind: str = "warning"

    def format(self) -> str:
        return format_diagnostic(self.kind, self.message, self.pos)


@dataclass
class Diagnostics:
    """An ordered collection of warnings that stages append to."""

    items: list[Diagnostic] = field(default_factory=list)

    def warn(self, message: str, pos: SourcePos | None = None) -> None:
        self.items.append(Diagnostic(message, pos))

    def __iter__(self):
        return iter(self.items)

    def __len__(self) -> int:
        return len(self.items)
