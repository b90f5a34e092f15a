"""Compiling a kernel's C source into a shared library, once per source, cached on disk.

The compiler is `$CC`, else the first of cc, gcc, clang on PATH, else the `ziglang` package
(a dependency of circsim, so that a machine without a C compiler runs the same engine).
Libraries are cached under `$CIRCSIM_CACHE_DIR` (default `~/.cache/circsim/kernels`),
named by the BLAKE2 hash of the source and the compiler command, written to a temporary
name and renamed into place, so concurrent runs (sweep workers) never load a half-written
file. No compiler, or a failed compile, returns None with the reason; the caller then runs
the Python engine. This module knows nothing about circuits.
"""

from __future__ import annotations

import ctypes
import os
import sys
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

# loaded libraries by hash, and by (compiler, text) so that a text seen before is not
# hashed again
_loaded: dict[str | tuple, ctypes.CDLL] = {}
_compiler: list[str] | None | bool = False  # False: not looked up yet


_cache_dir: Path | None = None


def cache_dir() -> Path:
    """$CIRCSIM_CACHE_DIR, else ~/.cache/circsim/kernels, else (a home that cannot be
    written, as in some CI sandboxes) a per-user directory under the temporary directory."""
    global _cache_dir
    env = os.environ.get("CIRCSIM_CACHE_DIR")
    if env:
        return Path(env)
    if _cache_dir is None:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        home = Path(base) / "circsim" / "kernels"
        try:
            home.mkdir(parents=True, exist_ok=True)
            if not os.access(home, os.W_OK):
                raise PermissionError(home)
            _cache_dir = home
        except OSError:
            import tempfile

            uid = os.getuid() if hasattr(os, "getuid") else 0
            _cache_dir = Path(tempfile.gettempdir()) / f"circsim-kernels-{uid}"
    return _cache_dir


def compiler() -> list[str] | None:
    """The C compiler command, or None when there is none."""
    global _compiler
    if _compiler is not False:
        return _compiler  # type: ignore[return-value]
    import shutil

    cmd: list[str] | None = None
    env = os.environ.get("CC")
    if env and shutil.which(env.split()[0]):
        cmd = env.split()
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


def load(source: str, what: str = "the kernel") -> tuple[ctypes.CDLL | None, str]:
    """(the library, "") or (None, why not). `what` names the library in the message
    that announces a compile."""
    cc = compiler()
    if cc is None:
        return None, "no C compiler (install gcc, or the ziglang package)"
    # by the text itself first: a str keeps its hash, so the core (one string a process)
    # and a .STEP variant's device code are found without hashing them again
    memo = (tuple(cc), source)
    lib = _loaded.get(memo)
    if lib is not None:
        return lib, ""
    lib, why = _load(PRELUDE + source, cc, what)
    if lib is not None:
        _loaded[memo] = lib
    return lib, why


def _load(source: str, cc: list[str], what: str) -> tuple[ctypes.CDLL | None, str]:
    key = blake2b((" ".join(cc + FLAGS) + "\n" + source).encode(), digest_size=16).hexdigest()
    lib = _loaded.get(key)
    if lib is not None:
        return lib, ""
    directory = cache_dir()
    path = directory / f"kernel-{key}.so"
    if not path.exists():
        import subprocess
        import tempfile

        import circsim.fast

        if circsim.fast.announce is not None:
            circsim.fast.announce(f"compiling {what} (once; cached in {directory})")
        try:
            directory.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=directory) as tmp:
                c_file = Path(tmp) / "kernel.c"
                c_file.write_text(source)
                out = Path(tmp) / "kernel.so"
                proc = subprocess.run(
                    [*cc, *FLAGS, "-o", str(out), str(c_file), "-lm"],
                    capture_output=True,
                    text=True,
                )
                if proc.returncode != 0:
                    first = (proc.stderr or proc.stdout).strip().splitlines()[:3]
                    return None, "the C compiler failed: " + " / ".join(first)
                os.replace(out, path)
            _prune(directory)
        except OSError as exc:
            return None, f"cannot build the kernel in {directory}: {exc}"
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        return None, f"cannot load {path}: {exc}"
    _loaded[key] = lib
    return lib, ""


CACHE_LIMIT = 2000  # kernels kept; the oldest tenth goes when there are more


def _prune(directory: Path) -> None:
    try:
        files = sorted(directory.glob("kernel-*.so"), key=lambda p: p.stat().st_mtime)
        if len(files) > CACHE_LIMIT:
            for old in files[: len(files) // 10]:
                old.unlink(missing_ok=True)
    except OSError:
        pass  # a cache that cannot be tidied still works
