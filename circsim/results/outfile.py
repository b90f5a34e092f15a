"""Output files that are never silently destroyed: written beside their name, then renamed.

Every waveform writer (csv_io, raw_io) opens its file through `OutputFile`: the bytes go
to a hidden temporary file in the target's directory (same filesystem, so the rename is
atomic), which replaces the target only when the run succeeded (`commit`). A failed run
keeps what it wrote under a clear name beside the target (`keep_partial`: `out.csv` →
`out.partial.csv`, cut back to its last complete line for a text format) and leaves an
older `out.csv` untouched; an error while writing (a full disk) is an `OutputError`
naming the file, never a bare OSError. A target that exists and is not a regular file (`-o
/dev/null`, a FIFO) is written in place: a rename would replace the device itself (as
root, /dev/null became a regular file). This module formats nothing and knows no format.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from circsim.results.readers.base import OutputError


def in_place(path: str | Path) -> bool:
    """True when `path` exists and is not a regular file (a device, a FIFO): it is written
    as it is, never replaced by a rename."""
    try:
        return not stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        return False


def partial_name(path: Path) -> Path:
    """Where a failed run's output is kept: `out.csv` → `out.partial.csv`."""
    return path.with_name(f"{path.stem}.partial{path.suffix}")


class OutputFile:
    """A binary file object for `path` that becomes `path` only on `commit`.

    `write` raises OutputError (naming `path`) when the system refuses the bytes; the
    caller then ends with `keep_partial` or `discard`."""

    def __init__(self, path: str | Path, text: bool = True):
        self.path = Path(path)
        self.text = text  # a text format: a kept partial is cut at its last newline
        self.special = in_place(self.path)
        self.tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        try:
            if self.special:  # nothing to keep or replace: written as it comes
                fd = os.open(self.path, os.O_WRONLY | _BINARY)
            else:  # 0o666 and the umask, as open() would give the file itself
                fd = os.open(self.tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | _BINARY, 0o666)
        except OSError as exc:
            raise self._error(exc) from None
        self._f = os.fdopen(fd, "wb")
        self.partial: Path | None = None

    def _error(self, exc: OSError) -> OutputError:
        return OutputError(f"cannot write {self.path}: {exc.strerror or exc}")

    def write(self, data) -> int:
        try:
            return self._f.write(data)
        except OSError as exc:
            raise self._error(exc) from None

    def flush(self) -> None:
        try:
            self._f.flush()
        except OSError as exc:
            raise self._error(exc) from None

    def __enter__(self) -> OutputFile:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if kind is None:
            self.commit()
        else:
            self.keep_partial()

    def commit(self) -> None:
        """Put the finished file in place of `path`."""
        try:
            self._f.close()
            if not self.special:
                os.replace(self.tmp, self.path)
        except OSError as exc:
            self.keep_partial()
            raise self._error(exc) from None

    def keep_partial(self) -> Path | None:
        """Keep what was written as `partial_name(path)` (None when nothing was)."""
        try:
            self._f.close()
        except OSError:
            pass  # the bytes the system refused are lost; those it took are kept
        if self.special:
            return None  # what was written went where it was sent
        try:
            size = os.path.getsize(self.tmp)
            if self.text and size:
                _cut_at_last_newline(self.tmp, size)
            if os.path.getsize(self.tmp) == 0:
                os.unlink(self.tmp)
                return None
            self.partial = partial_name(self.path)
            os.replace(self.tmp, self.partial)
        except OSError:
            return None
        return self.partial

    def discard(self) -> None:
        try:
            self._f.close()
        except OSError:
            pass
        if self.special:
            return
        try:
            os.unlink(self.tmp)
        except OSError:
            pass


_BINARY = getattr(os, "O_BINARY", 0)


def _cut_at_last_newline(path: Path, size: int) -> None:
    """Truncate a text file after its last newline (a full disk stops a row midway)."""
    with open(path, "r+b") as f:
        back = min(size, 1 << 16)
        while True:
            f.seek(size - back)
            tail = f.read(back)
            at = tail.rfind(b"\n")
            if at >= 0:
                f.truncate(size - back + at + 1)
                return
            if back == size:
                f.truncate(0)
                return
            back = min(size, back * 4)
