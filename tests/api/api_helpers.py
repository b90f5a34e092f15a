"""A short copy of the main heart model for the API tests: netlists/cardiovascular.cir with
its .TRAN line cut to a few beats, written next to a copy of its library."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def heart_copy(directory: Path, tstop: float) -> Path:
    shutil.copytree(ROOT / "netlists" / "lib", directory / "lib", dirs_exist_ok=True)
    text = (ROOT / "netlists" / "cardiovascular.cir").read_text()
    cut, n = re.subn(r"(?im)^\.TRAN\b.*$", f".TRAN 1m {tstop:g} UIC", text)
    assert n == 1, "cardiovascular.cir should have exactly one .TRAN line"
    path = directory / "heart.cir"
    path.write_text(cut)
    return path
