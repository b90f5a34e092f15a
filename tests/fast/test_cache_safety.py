"""The kernel cache is code that runs as the user: it must be private and verified
(circsim/native/build.py, plans.py; docs/security.md).

Each case runs `circsim run` in a child process on a cache prepared for it, since a bad
library used to kill its process (SIGBUS) and the cache directory is chosen once a process.
Oracles: the child's exit status and stderr, the waveform it writes (the RC's closed form,
so a planted or broken kernel cannot pass unnoticed), and a marker file that a planted
library's constructor would write when loaded. The two-user attack needs root (to make a
throwaway user); elsewhere it is skipped with the reason.
"""

from __future__ import annotations

import os
import pwd
import shutil
import stat
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from circsim.fast import codegen
from circsim.native import build

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(
    build.compiler() is None, reason="no C compiler: the compiled kernel cannot be built"
)

ENGINE_C = '"engine": "c"'

RC = """* RC charge: V(out) = 1 - exp(-t/RC), RC = 0.1
V1 in 0 1
R1 in out 1k
C1 out 0 100u
.IC V(out)=0
.TRAN 1m 0.5 UIC
.END
"""

# a library that announces itself when loaded; it exports the names a core has, so that
# only the checks before loading keep it out
PLANT = r"""
#include <stdio.h>
#include <stdlib.h>
__attribute__((constructor)) static void planted(void) {
    FILE *f = fopen(getenv("CIRCSIM_TEST_MARKER"), "w");
    if (f) { fputs("loaded", f); fclose(f); }
}
int ck_run(void) { return 0; }
int ck_sp_valid(void) { return 1; }
int ck_sp_factor(void) { return 0; }
void ck_sp_solve(void) {}
"""


def _core_path(cache: Path) -> Path:
    """Where the core library of this machine's compiler lives in `cache`."""
    return cache / build.library_path(build.PRELUDE + codegen.core_source(), build.compiler()).name


def _seed(cache: Path) -> Path:
    """`cache` made private and filled with this session's libraries (no compile)."""
    from circsim.fast import kernel

    kernel.load_libraries(codegen.generate(_system()))  # the session's cache has them now
    cache.mkdir(mode=0o700, exist_ok=True)
    for lib in build.cache_dir().glob("kernel-*"):
        shutil.copy2(lib, cache / lib.name)
    return _core_path(cache)


def _system():
    from circsim.api import compile_circuit, load

    return compile_circuit(load(RC))


def _run(tmp: Path, env: dict[str, str], user: str | None = None) -> subprocess.CompletedProcess:
    net = tmp / "rc.cir"
    net.write_text(RC)
    full = {**os.environ, "PYTHONPATH": str(ROOT), **env}
    full.setdefault("CIRCSIM_TEST_MARKER", str(tmp / "marker"))
    out = tmp / "rc.csv"
    out.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "circsim.cli", "run", str(net), "-o", str(out), "--stats"]
    return subprocess.run(cmd, env=full, capture_output=True, text=True, timeout=300, user=user)


def _check_waveform(tmp: Path, proc: subprocess.CompletedProcess) -> None:
    assert proc.returncode == 0, proc.stderr
    assert ENGINE_C in proc.stdout + proc.stderr
    data = np.genfromtxt(tmp / "rc.csv", delimiter=",", names=True)
    t, v = data["time"], data["Vout"]
    assert np.max(np.abs(v - (1 - np.exp(-t / 0.1)))) < 5e-3


def _plant(where: Path, marker_env: str = "CIRCSIM_TEST_MARKER") -> None:
    """Compile PLANT to `where`, with its digest recorded beside it (an attacker can do
    both: only ownership and mode keep it out)."""
    c = where.parent / f"plant-{uuid.uuid4().hex}.c"
    c.write_text(PLANT)
    subprocess.run([*build.compiler(), "-shared", "-fPIC", "-o", str(where), str(c)], check=True)
    c.unlink()
    Path(str(where) + build.DIGEST_SUFFIX).write_text(build.digest_of(where.read_bytes()))


def test_the_planted_library_announces_itself_when_loaded(tmp_path):
    # the control for every "not loaded" below: loading it does write the marker
    lib = tmp_path / "plant.so"
    _plant(lib)
    marker = tmp_path / "marker"
    subprocess.run(
        [sys.executable, "-c", f"import ctypes; ctypes.CDLL({str(lib)!r})"],
        env={**os.environ, "CIRCSIM_TEST_MARKER": str(marker)},
        check=True,
        timeout=60,
    )
    assert marker.read_text() == "loaded"


# ---- one user: modes, corruption, missing symbols -------------------------------------


def test_cache_directories_are_made_private_whatever_the_umask(tmp_path):
    cache = tmp_path / "a" / "b" / "kernels"
    old = os.umask(0)
    try:
        net = tmp_path / "rc.cir"
        net.write_text(RC)
        env = {**os.environ, "PYTHONPATH": str(ROOT), "CIRCSIM_CACHE_DIR": str(cache)}
        proc = subprocess.run(
            [sys.executable, "-c", "from circsim.native import build; build.cache_dir()"],
            env=env,
            capture_output=True,
            text=True,
        )
    finally:
        os.umask(old)
    assert proc.returncode == 0, proc.stderr
    for d in (cache, cache.parent, cache.parent.parent):
        assert stat.S_IMODE(d.stat().st_mode) == 0o700, d


def test_a_group_writable_cache_directory_is_refused(tmp_path):
    shared = tmp_path / "shared"
    core = _seed(shared)
    shared.chmod(0o777)
    marker = tmp_path / "marker"
    core.unlink()
    _plant(core)
    proc = _run(tmp_path, {"CIRCSIM_CACHE_DIR": str(shared)})
    assert f"kernel cache {shared} refused: group or others can write it (mode 0777)" in (
        proc.stderr
    )
    assert "using a fresh private directory" in proc.stderr
    assert not marker.exists()
    _check_waveform(tmp_path, proc)


@pytest.mark.parametrize("damage", ["truncate", "flip", "no-digest", "mode"])
def test_a_damaged_cached_library_is_rebuilt_not_loaded(tmp_path, damage):
    cache = tmp_path / "cache"
    core = _seed(cache)
    data = core.read_bytes()
    if damage == "truncate":  # used to give SIGBUS on every later run
        core.write_bytes(data[: len(data) // 2])
    elif damage == "flip":  # same size, one byte off: only the digest sees it
        i = len(data) // 3
        core.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1 :])
    elif damage == "no-digest":
        Path(str(core) + build.DIGEST_SUFFIX).unlink()
    else:
        core.chmod(0o666)
    proc = _run(tmp_path, {"CIRCSIM_CACHE_DIR": str(cache)})
    _check_waveform(tmp_path, proc)
    said = f"cached library {core} not used"
    if damage == "no-digest":
        assert said not in proc.stderr  # a cache from before digests: rebuilt quietly
    else:
        assert said in proc.stderr and "rebuilding it" in proc.stderr
    assert "compiling the simulation core" in proc.stderr
    # rebuilt in place, with its digest beside it (not bit-identical to the first build:
    # zig's output differs from build to build), and the next run loads it silently
    rebuilt = core.read_bytes()
    assert Path(str(core) + build.DIGEST_SUFFIX).read_text().strip() == build.digest_of(rebuilt)
    assert len(rebuilt) > len(data) // 2 and rebuilt[:4] == data[:4]
    assert stat.S_IMODE(core.stat().st_mode) & 0o022 == 0
    again = _run(tmp_path, {"CIRCSIM_CACHE_DIR": str(cache)})
    _check_waveform(tmp_path, again)
    assert "not used" not in again.stderr and "compiling the simulation core" not in again.stderr


def test_a_cached_library_without_its_symbols_is_rebuilt(tmp_path):
    cache = tmp_path / "cache"
    core = _seed(cache)
    # a well-formed library with a matching digest that is not the core (what an
    # interrupted edit of the engine could leave): used to be "internal error: AttributeError"
    c = tmp_path / "other.c"
    c.write_text("int not_the_core(void) { return 1; }\n")
    subprocess.run([*build.compiler(), "-shared", "-fPIC", "-o", str(core), str(c)], check=True)
    core.chmod(0o700)
    Path(str(core) + build.DIGEST_SUFFIX).write_text(build.digest_of(core.read_bytes()))
    proc = _run(tmp_path, {"CIRCSIM_CACHE_DIR": str(cache)})
    _check_waveform(tmp_path, proc)
    assert f"cached library {core} not used: it lacks ck_run" in proc.stderr
    assert "internal error" not in proc.stderr


def test_a_sparse_plan_file_others_can_write_is_ignored(tmp_path):
    from circsim.fast import plans

    cache = tmp_path / "cache"
    _seed(cache)
    net = (ROOT / "benchmarks" / "cases" / "lv_closed_loop.cir").read_text()
    net = net.replace("TSTOP=8", "TSTOP=0.5")
    net = net.replace("\n.TRAN ", "\n.OPTIONS SPARSE_THRESHOLD=1\n.TRAN ")
    (tmp_path / "lv.cir").write_text(net)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env["CIRCSIM_CACHE_DIR"] = str(cache)
    cmd = [sys.executable, "-m", "circsim.cli", "run", str(tmp_path / "lv.cir")]
    cmd += ["-o", str(tmp_path / "lv.csv"), "--stats"]
    first = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    files = sorted(cache.glob("plans-*.bin"))
    assert files, "the run kept no plans"
    for f in files:
        assert stat.S_IMODE(f.stat().st_mode) == 0o600
        f.chmod(0o666)
    second = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stderr
    assert "sparse plans" in second.stderr and "not used: group or others can write" in (
        second.stderr
    )
    assert plans.FILE_MAGIC  # the module the message comes from


# ---- two users: the planted library --------------------------------------------------

# found off PATH too: .ci/run's second pass puts only the virtual environment on PATH
_SBIN = os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/sbin", "/usr/bin", "/bin"])
USERADD, USERDEL = shutil.which("useradd", path=_SBIN), shutil.which("userdel", path=_SBIN)
_CAN_ATTACK = hasattr(os, "geteuid") and os.geteuid() == 0 and bool(USERADD and USERDEL)
_WHY = "the two-user attack needs root and useradd to make a throwaway user"


@pytest.fixture
def attacker():
    """A throwaway local user, removed afterwards. Skipped where it cannot be made, but
    not in CI (`CI=true`, .ci/run as root): a skip there would leave the attack untested."""
    if not _CAN_ATTACK:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI must run the two-user cache attack: {_WHY}")
        pytest.skip(f"{_WHY} (CI runs it)")
    name = f"csatk{uuid.uuid4().hex[:8]}"
    subprocess.run([USERADD, "--no-create-home", "--shell", "/bin/false", name], check=True)
    try:
        yield pwd.getpwnam(name)
    finally:
        subprocess.run([USERDEL, name], check=False)


@pytest.fixture
def public():
    """A directory like /tmp (sticky, world-writable), where the other user can make
    theirs first (pytest's own directories are private to root)."""
    import tempfile

    where = Path(tempfile.mkdtemp(prefix="circsim-test-attack-"))
    where.chmod(0o1777)
    yield where
    shutil.rmtree(where, ignore_errors=True)


def _as(user, tool: str, *args: str) -> None:
    exe = shutil.which(tool, path=_SBIN)  # the other user may not search our PATH
    subprocess.run([exe, *args], check=True, user=user.pw_uid, group=user.pw_gid)


def test_a_library_planted_by_another_user_is_not_loaded(tmp_path, attacker, public):
    """A shared $CIRCSIM_CACHE_DIR that the other user made and owns (mode 0755, so only
    they can write it), holding the victim's core under its right name and digest."""
    shared = public / "shared"
    _as(attacker, "mkdir", "-m", "0755", str(shared))
    core = _core_path(shared)
    staged = public / "staged.so"
    _plant(staged)
    for src, dst in ((staged, core), (Path(str(staged) + build.DIGEST_SUFFIX), None)):
        dst = dst or Path(str(core) + build.DIGEST_SUFFIX)
        os.chmod(src, 0o755)
        _as(attacker, "cp", str(src), str(dst))
    assert core.stat().st_uid == attacker.pw_uid
    marker = tmp_path / "marker"
    proc = _run(tmp_path, {"CIRCSIM_CACHE_DIR": str(shared)})
    assert not marker.exists(), "the planted library was loaded"
    assert f"kernel cache {shared} refused: it is owned by uid {attacker.pw_uid}" in proc.stderr
    _check_waveform(tmp_path, proc)


def test_the_temporary_fallback_made_first_by_another_user_is_refused(tmp_path, attacker, public):
    """The per-user fallback under the temporary directory (used when the home cannot be
    written), created first by the other user: the names are the same for every user."""
    fallback = public / f"circsim-kernels-{os.getuid()}"
    _as(attacker, "mkdir", "-m", "0777", str(fallback))
    core = _core_path(fallback)
    _plant(core)
    os.chown(core, attacker.pw_uid, attacker.pw_gid)
    os.chown(str(core) + build.DIGEST_SUFFIX, attacker.pw_uid, attacker.pw_gid)
    home = tmp_path / "home"
    home.mkdir()
    (home / ".cache").write_text("a file where the cache directory would go")
    env = {"TMPDIR": str(public), "HOME": str(home), "XDG_CACHE_HOME": str(home / ".cache")}
    env = {**env, "CIRCSIM_CACHE_DIR": ""}
    # zig (the compiler of .ci/run's second pass) keeps its own cache in the home too
    zig = os.environ.get("ZIG_GLOBAL_CACHE_DIR") or str(Path.home() / ".cache" / "zig")
    env["ZIG_GLOBAL_CACHE_DIR"] = zig
    proc = _run(tmp_path, env)
    assert not (tmp_path / "marker").exists(), "the planted library was loaded"
    assert f"kernel cache {fallback} refused" in proc.stderr
    _check_waveform(tmp_path, proc)
