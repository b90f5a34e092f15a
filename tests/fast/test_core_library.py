"""The kernel as two libraries: one core for every circuit, a small device library each.

The core (engine.c + sparse.c) does not depend on the circuit, so a cache that already
holds it compiles only the new circuit's device code; the CLI says on stderr when it
compiles (a first run takes a noticeable moment), `-q` silences that.
"""

from pathlib import Path

import pytest

import circsim
from circsim.api import compile_circuit, load
from circsim.cli import main
from circsim.fast import codegen
from circsim.native import build

pytestmark = pytest.mark.skipif(
    build.compiler() is None, reason="no C compiler: the compiled kernel cannot be built"
)

RC = """rc
V1 a 0 PULSE(0 1 0 1u 1u 1m 2m)
R1 a b 1k
C1 b 0 1u
.tran 10u 4m
.end
"""

DIODE = """rectifier
V1 a 0 SIN(0 5 1k)
D1 a b DX
R1 b 0 1k
C1 b 0 1u
.model DX D(IS=1e-14)
.tran 10u 3m
.end
"""


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("CIRCSIM_CACHE_DIR", str(cache))
    monkeypatch.setattr(build, "_loaded", {})  # nothing loaded yet in this process
    return cache


def test_circuits_of_different_structure_share_one_core(fresh_cache):
    circsim.simulate(RC)
    assert len(list(fresh_cache.glob("kernel-*.so"))) == 2  # the core and the RC's devices
    r = circsim.simulate(DIODE)
    assert r.stats["engine"] == "c"
    assert len(list(fresh_cache.glob("kernel-*.so"))) == 3  # one more: the diode's devices


def test_the_core_does_not_depend_on_the_circuit():
    a = codegen.generate(compile_circuit(load(RC)))
    b = codegen.generate(compile_circuit(load(DIODE)))
    assert a.device_source() != b.device_source()
    assert "ck_run" in codegen.core_source() and "ck_run" not in a.device_source()


def test_the_cli_says_when_it_compiles(fresh_cache, tmp_path, capsys):
    net = tmp_path / "rc.cir"
    net.write_text(RC)
    assert main(["run", str(net), "-o", str(tmp_path / "a.csv")]) == 0
    err = capsys.readouterr().err
    assert "compiling the simulation core" in err
    assert "compiling this circuit's device code" in err
    assert str(fresh_cache) in err
    build._loaded.clear()  # as in a new process: the libraries come from the disk cache
    assert main(["run", str(net), "-o", str(tmp_path / "b.csv")]) == 0
    assert "compiling" not in capsys.readouterr().err
    assert Path(tmp_path / "a.csv").read_bytes() == Path(tmp_path / "b.csv").read_bytes()


def test_quiet_compiles_in_silence(fresh_cache, tmp_path, capsys):
    net = tmp_path / "rc.cir"
    net.write_text(RC)
    assert main(["run", str(net), "-q", "-o", str(tmp_path / "a.csv")]) == 0
    assert capsys.readouterr().err == ""


def test_work_meanwhile_runs_while_a_library_compiles_and_only_then(fresh_cache):
    """`build.load(..., meanwhile=)` (a new structure imports what its first sparse plan
    needs while its device library compiles: kernel._plan_imports) is called once, before
    the compiled library is in the cache, and not at all when the library is cached."""
    import uuid

    source = f"/* {uuid.uuid4()} */ CS_EXPORT int cs_probe(void) {{ return 7; }}\n"
    path = build.library_path(build.PRELUDE + source, build.compiler())
    seen: list[bool] = []
    lib, why = build.load(source, "a probe", ("cs_probe",), lambda: seen.append(path.exists()))
    assert why == "" and lib.cs_probe() == 7
    assert seen == [False] and path.exists()
    build._loaded.clear()  # a new process: the library is on disk now
    lib, why = build.load(source, "a probe", ("cs_probe",), lambda: seen.append(path.exists()))
    assert why == "" and lib.cs_probe() == 7
    assert seen == [False]


def test_expression_c_looked_up_is_the_c_generated(monkeypatch):
    """codegen's `_EXPR_C` hands a device whose compiled expression it has seen the C and
    parameters it generated then: a second variant of a stepped diode circuit (the diode's
    function shared, the source's amplitude changed) gets the same source and parameters as
    generating everything anew, and its lookups hit."""
    monkeypatch.setattr(codegen, "_EXPR_C", {})
    deck = DIODE.replace("SIN(0 5 1k)", "SIN(0 {A} 1k)").replace(".tran", ".param A=5\n.tran")
    first = codegen.generate(compile_circuit(load(deck)))
    seen = len(codegen._EXPR_C)
    assert seen > 0
    looked_up = codegen.generate(compile_circuit(load(deck, {"a": 4.0})))
    assert len(codegen._EXPR_C) == seen + 1  # the diode's found: only the new waveform added
    codegen._EXPR_C.clear()
    anew = codegen.generate(compile_circuit(load(deck, {"a": 4.0})))
    assert looked_up.device_source() == anew.device_source() == first.device_source()
    assert looked_up.prm == anew.prm != first.prm
