"""The kernel's C builds for the platforms circsim promises, with the compiler pip brings.

circsim depends on the `ziglang` package so that a machine with only Python and pip (no
cc, gcc or clang) still runs the compiled engine. zig cross-compiles, so the same sources
are built here for macOS (linked into a shared library) and Windows (compiled: linking
would first build MinGW's C library, minutes of work), and the entry points the Python
side loads must be exported: on Windows a symbol is exported only when marked so.
"""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from circsim.api import compile_circuit, load
from circsim.fast import codegen
from circsim.native import build

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ziglang") is None, reason="the ziglang package is not installed"
)

NETLIST = """valve into a compliance
V1 a 0 SIN(0 100 1)
D1 a b DV
R1 b 0 1
C1 b 0 1
.model DV D(RON=0.01)
.tran 1m 1
.end
"""


def _sources() -> dict[str, str]:
    devices = codegen.generate(compile_circuit(load(NETLIST))).device_source()
    helpers = Path(build.__file__).parent  # native.c and numfmt.c beside build.py
    return {
        "core": build.PRELUDE + codegen.core_source(),
        "devices": build.PRELUDE + devices,
        "native": build.PRELUDE + (helpers / "native.c").read_text(),
        "numfmt": build.PRELUDE + (helpers / "numfmt.c").read_text(),
    }


def _zig(tmp_path, target: str, name: str, text: str, link: bool):
    c_file = tmp_path / f"{name}.c"
    c_file.write_text(text)
    out = tmp_path / f"{name}-{target}.{'lib' if link else 'o'}"
    flags = [f for f in build.FLAGS if f not in ("-shared", "-fPIC")]
    cmd = [sys.executable, "-m", "ziglang", "cc", "-target", target, *flags]
    cmd += ["-shared", "-o", str(out), str(c_file), "-lm"] if link else ["-c", "-o", str(out)]
    if not link:
        cmd.append(str(c_file))
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out.read_bytes()


ENTRY_POINTS = {
    "core": [
        "ck_run",
        "ck_op",
        "ck_states",
        "ck_linearise",
        "ck_sp_factor",
        "ck_sp_solve",
        "ck_sp_valid",
    ],
    "devices": [f"cs_{f}" for f in codegen.DEVICE_FUNCTIONS],
    "native": ["slew_rows"],
    "numfmt": ["csv_rows", "csv_cell_max", "csv_slack", "csv_pow10_min"],
}


@pytest.mark.parametrize("name", sorted(ENTRY_POINTS))
def test_macos_shared_library_exports_the_entry_points(tmp_path, name):
    lib = _zig(tmp_path, "aarch64-macos", name, _sources()[name], link=True)
    for symbol in ENTRY_POINTS[name]:
        assert b"_" + symbol.encode() in lib  # Mach-O names carry a leading underscore


@pytest.mark.parametrize("name", sorted(ENTRY_POINTS))
def test_windows_objects_mark_the_entry_points_exported(tmp_path, name):
    obj = _zig(tmp_path, "x86_64-windows-gnu", name, _sources()[name], link=False)
    for symbol in ENTRY_POINTS[name]:
        assert b"-export:" + symbol.encode() in obj  # the linker directive of dllexport
