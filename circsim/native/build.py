"""Compiling a kernel's C source into a shared library, once per source, cached on disk.

The compiler is `$CC`, else the first of cc, gcc, clang on PATH, else the `ziglang` package
(a dependency of circsim, so that a machine without a C compiler runs the same engine).
Libraries are cached under `$CIRCSIM_CACHE_DIR` (default `~/.cache/circsim/kernels`),
named by the BLAKE2 hash of the source and the compiler command. A cached library is code
that will run as the user, so the cache is trusted only as far as it is private
(docs/security.md): the directory is created 0700 and refused, with a warning and a fresh
private directory instead, when another user owns it or group/others can write it; each
library is compiled in a private temporary directory, loaded from there, and renamed into
place with the BLAKE2 digest of its bytes recorded beside it; a cached library is loaded only
when it is a regular file the user owns, writable by no one else, whose bytes match that
digest, and it is rebuilt (said on stderr) when they do not or when it lacks a symbol the
caller needs. No compiler, or a failed compile, returns None with the reason; the caller
says so (circsim.fast.kernel.compiled: an error, there is no other engine). This module
knows nothing about circuits.
"""

from __future__ import annotations

import ctypes
import os
import stat
import sys
from collections.abc import Callable
from pathlib import Path

try:  # blake2 is built into CPython; hashlib would load OpenSSL first (start-up time)
    from _blake2 import blake2b
except ImportError:  # pragma: no cover - another Python implementation
    from hashlib import blake2b

FLAGS = ["-O2", "-shared", "-fPIC", "-std=c99", "-ffp-contract=off", "-fno-fast-math"]

# In front of every source: what a library exports (Windows exports nothing by default)
PRELUDE = """#if defined(_WIN32)
#define CS_EXPORT __declspec(dllexport)
#else
#define CS_EXPORT __attribute__((visibility("default")))
#endif
"""

DIGEST_SUFFIX = ".blake2b"  # kernel-<key>.so.blake2b: the hex digest of the library's bytes

# loaded libraries by hash, and by (compiler, text) so that a text seen before is not
# hashed again
_loaded: dict[str | tuple, ctypes.CDLL] = {}
_compiler: list[str] | None | bool = False  # False: not looked up yet

# the directory in use, by the configured one ($CIRCSIM_CACHE_DIR or None): checked once a
# process, and a refused one is replaced by the same fresh directory for the whole process
_dirs: dict[str | None, Path] = {}
_warned: set[str] = set()

# POSIX ownership and modes; Windows has neither getuid nor these bits (its ACLs make a
# profile directory private already), so the checks below are skipped there
_POSIX = hasattr(os, "getuid")


def warn(message: str) -> None:
    """A safety warning on stderr, once a process (not silenced by -q: it says that
    something on disk was not trusted)."""
    if message not in _warned:
        _warned.add(message)
        sys.stderr.write(f"circsim: warning: {message}\n")


def untrusted(st: os.stat_result, kind: str) -> str:
    """Why a file or directory with this stat must not be trusted, or "" when it may be:
    it must be a `kind` ("directory" or "file") that the user owns and that neither group
    nor others can write."""
    is_kind = stat.S_ISDIR(st.st_mode) if kind == "directory" else stat.S_ISREG(st.st_mode)
    if not is_kind:
        return f"it is not a {'directory' if kind == 'directory' else 'regular file'}"
    if not _POSIX:
        return ""
    if st.st_uid != os.getuid():
        return f"it is owned by uid {st.st_uid}, not by you (uid {os.getuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"group or others can write it (mode {stat.S_IMODE(st.st_mode):04o})"
    return ""


def _private_dir(path: Path) -> tuple[str, str]:
    """Create `path` (and missing parents) 0700, or check the one that exists: ("", "")
    when it can be used, else ("unusable", why) (it cannot be made or written: another
    place will do) or ("untrusted", why) (see untrusted: worth a warning)."""
    missing = []
    p = path
    try:
        while not p.exists() and p != p.parent:
            missing.append(p)
            p = p.parent
        for d in reversed(missing):
            try:
                os.mkdir(d, 0o700)
            except FileExistsError:
                pass  # made meanwhile by another process: checked below like any other
        st = os.stat(path)
    except OSError as exc:
        return "unusable", f"it cannot be created ({exc.strerror or exc})"
    why = untrusted(st, "directory")
    if why:
        return "untrusted", why
    if not os.access(path, os.W_OK | os.X_OK):
        return "unusable", "you cannot write it"
    return "", ""


def cache_dir() -> Path:
    """$CIRCSIM_CACHE_DIR, else ~/.cache/circsim/kernels, else (a home that cannot be
    written, as in some CI sandboxes) a per-user directory under the temporary directory.
    One that is not private (see untrusted) gives a warning and a fresh private directory
    for the rest of the process, as does a $CIRCSIM_CACHE_DIR that cannot be made."""
    env = os.environ.get("CIRCSIM_CACHE_DIR") or None
    found = _dirs.get(env)
    if found is not None:
        return found
    import tempfile

    uid = os.getuid() if _POSIX else 0
    if env:
        candidates = [Path(env)]
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        candidates = [Path(base) / "circsim" / "kernels"]
        candidates.append(Path(tempfile.gettempdir()) / f"circsim-kernels-{uid}")
    chosen = None
    for path in candidates:
        status, why = _private_dir(path)
        if not status:
            chosen = path
            break
        if status == "untrusted" or env:
            warn(f"kernel cache {path} refused: {why}; using a fresh private directory")
            break
    if chosen is None:
        chosen = Path(tempfile.mkdtemp(prefix=f"circsim-kernels-{uid}-"))
        _remove_at_exit(chosen)
    _dirs[env] = chosen
    return chosen


def _remove_at_exit(path: Path) -> None:
    """A fresh directory lives as long as the process that made it (forked workers share
    it and leave it alone)."""
    import atexit
    import shutil

    pid = os.getpid()
    atexit.register(lambda: os.getpid() == pid and shutil.rmtree(path, ignore_errors=True))


def compiler() -> list[str] | None:
    """The C compiler command, or None when there is none."""
    global _compiler
    if _compiler is not False:
        return _compiler  # type: ignore[return-value]
    import shutil

    cmd: list[str] | None = None
    env = os.environ.get("CC")
    if env and shutil.which(env.split()[0]):
        # the absolute path: the compiler runs in a temporary directory (see _compile)
        cmd = [shutil.which(env.split()[0]), *env.split()[1:]]
    else:
        for name in ("cc", "gcc", "clang"):
            path = shutil.which(name)
            if path:
                cmd = [path]
                break
    if cmd is None:
        try:
            import ziglang  # noqa: F401

            cmd = [sys.executable, "-m", "ziglang", "cc"]
        except ImportError:
            cmd = None
    _compiler = cmd
    return cmd


def load(
    source: str,
    what: str = "the kernel",
    symbols: tuple[str, ...] = (),
    meanwhile: Callable[[], None] | None = None,
) -> tuple[ctypes.CDLL | None, str]:
    """(the library, "") or (None, why not). `what` names the library in the message
    that announces a compile; `symbols` are the names the caller will look up (a cached
    library without one of them is rebuilt); `meanwhile` is work the caller will need
    next, run only when the library is compiled, while the compiler runs (on another core
    when there is one)."""
    cc = compiler()
    if cc is None:
        return None, "no C compiler (install gcc, or the ziglang package)"
    # by the text itself first: a str keeps its hash, so the core (one string a process)
    # and a .STEP variant's device code are found without hashing them again
    memo = (tuple(cc), source)
    lib = _loaded.get(memo)
    if lib is not None:
        return lib, ""
    lib, why = _load(PRELUDE + source, cc, what, symbols, meanwhile)
    if lib is not None:
        _loaded[memo] = lib
    return lib, why


def library_path(source: str, cc: list[str]) -> Path:
    """Where the library of `source` (PRELUDE included) compiled by `cc` is cached."""
    key = blake2b((" ".join(cc + FLAGS) + "\n" + source).encode(), digest_size=16).hexdigest()
    return cache_dir() / f"kernel-{key}.so"


def digest_of(data: bytes) -> str:
    return blake2b(data, digest_size=32).hexdigest()


def _read_private(path: Path) -> bytes:
    """The bytes of `path` when it is a regular file the user owns and no one else can
    write (opened without following a symbolic link, checked on the open file); raises
    FileNotFoundError when it is missing, ValueError(why) when it is not to be trusted."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0))
    try:
        why = untrusted(os.fstat(fd), "file")
        if why:
            raise ValueError(why)
        with os.fdopen(fd, "rb", closefd=False) as f:
            return f.read()
    finally:
        os.close(fd)


def _cached(path: Path) -> str:
    """ "" when the cached library at `path` may be loaded, "missing" when there is none
    (or no digest beside it: a cache from before digests), else why it must be rebuilt."""
    try:
        data = _read_private(path)
        recorded = _read_private(Path(str(path) + DIGEST_SUFFIX)).decode("ascii", "replace")
    except FileNotFoundError:
        return "missing"
    except ValueError as exc:
        return str(exc)
    except OSError as exc:
        return f"it cannot be read ({exc.strerror or exc})"
    if recorded.strip() != digest_of(data):
        return "its bytes do not match the digest recorded when it was built"
    return ""


def _lacks(lib: ctypes.CDLL, symbols: tuple[str, ...]) -> list[str]:
    return [name for name in symbols if not hasattr(lib, name)]


def _load(
    source: str,
    cc: list[str],
    what: str,
    symbols: tuple[str, ...] = (),
    meanwhile: Callable[[], None] | None = None,
) -> tuple[ctypes.CDLL | None, str]:
    path = library_path(source, cc)
    key = path.name[len("kernel-") : -len(".so")]
    lib = _loaded.get(key)
    if lib is not None:
        return lib, ""
    state = _cached(path)
    if not state:
        try:
            lib = ctypes.CDLL(str(path))
        except OSError as exc:
            state = f"it cannot be loaded ({exc})"
        else:
            missing = _lacks(lib, symbols)
            if not missing:
                _loaded[key] = lib
                return lib, ""
            # the loader keeps this one under its name: the rebuild is loaded from where
            # it is compiled, before it replaces this file
            state = "it lacks " + ", ".join(missing)
    if state != "missing":
        warn(f"cached library {path} not used: {state}; rebuilding it")
    lib, why = _compile(source, cc, what, path, symbols, meanwhile)
    if lib is not None:
        _loaded[key] = lib
    return lib, why


def _compile(
    source: str,
    cc: list[str],
    what: str,
    path: Path,
    symbols: tuple[str, ...],
    meanwhile: Callable[[], None] | None = None,
) -> tuple[ctypes.CDLL | None, str]:
    """Compile `source` in a private temporary directory, load it from there (so what is
    loaded is what was just compiled), then move it and its digest into the cache."""
    import subprocess
    import tempfile

    import circsim.native

    directory = path.parent
    if circsim.native.announce is not None:
        circsim.native.announce(f"compiling {what} (once; cached in {directory})")
    try:
        status, why = _private_dir(directory)  # a test or a user may have removed it
        if status:
            return None, f"cannot build the kernel in {directory}: {why}"
        with tempfile.TemporaryDirectory(dir=directory, ignore_cleanup_errors=True) as tmp:
            c_file = Path(tmp) / "kernel.c"
            c_file.write_text(source)
            out = Path(tmp) / "kernel.so"
            # names relative to the directory: the object records the source's name,
            # and two builds of one source must give the same bytes (and digest)
            with subprocess.Popen(
                [*cc, *FLAGS, "-o", out.name, c_file.name, "-lm"],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                cwd=tmp,
            ) as proc:
                if meanwhile is not None:
                    meanwhile()
                stdout, stderr = proc.communicate()
            if proc.returncode != 0:
                first = (stderr or stdout).strip().splitlines()[:3]
                return None, "the C compiler failed: " + " / ".join(first)
            os.chmod(out, 0o700)  # the compiler follows the umask (group-writable at 002)
            digest = digest_of(out.read_bytes())
            try:
                lib = ctypes.CDLL(str(out))
            except OSError as exc:
                return None, f"cannot load the library just compiled: {exc}"
            missing = _lacks(lib, symbols)
            if missing:
                return None, "the compiled library lacks " + ", ".join(missing)
            # the digest first: a library in place always has its own digest beside it
            # (a concurrent build of the same source writes the same bytes)
            mark = Path(tmp) / "digest"
            fd = os.open(mark, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(digest + "\n")
            os.replace(mark, str(path) + DIGEST_SUFFIX)
            os.replace(out, path)
        _prune(directory)
    except OSError as exc:
        return None, f"cannot build the kernel in {directory}: {exc}"
    return lib, ""


CACHE_LIMIT = 2000  # kernels kept; the oldest tenth goes when there are more


def _prune(directory: Path) -> None:
    try:
        files = sorted(directory.glob("kernel-*.so"), key=lambda p: p.stat().st_mtime)
        if len(files) > CACHE_LIMIT:
            for old in files[: len(files) // 10]:
                old.unlink(missing_ok=True)
                Path(str(old) + DIGEST_SUFFIX).unlink(missing_ok=True)
    except OSError:
        pass  # a cache that cannot be tidied still works
