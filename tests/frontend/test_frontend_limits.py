"""Hostile inputs: huge files, long lines, deep nesting, garbage — clean errors only."""

from __future__ import annotations

import random

import pytest

from circsim.cli import main
from circsim.elaborate import load
from circsim.errors import NetlistError
from circsim.netlist import parse
from circsim.netlist.parser import MAX_BYTES


def test_100_mb_file_is_refused_without_reading_it(tmp_path, capsys):
    path = tmp_path / "huge.cir"
    with open(path, "wb") as f:
        f.write(b"huge\nR1 a 0 1\n")
        f.truncate(100_000_000)  # sparse: the check must not read 100 MB
    assert main(["check", str(path)]) == 1
    err = capsys.readouterr().err
    assert "too large" in err and "Traceback" not in err


def test_100_mb_text_is_refused():
    with pytest.raises(NetlistError, match="too large"):
        parse("t\n" + "R1 a 0 1\n" * (MAX_BYTES // 9 + 10))


def test_large_netlist_under_the_limit_elaborates(tmp_path):
    lines = ["big"] + [f"R{i} n{i} n{i + 1} 1k" for i in range(5000)]
    path = tmp_path / "big.cir"
    path.write_text("\n".join(lines) + "\n")
    c = load(path)
    assert len(c.elements) == 5000 and len(c.nodes()) == 5001


def test_one_enormous_line_is_a_clean_error():
    with pytest.raises(NetlistError, match="too long"):
        parse("t\nR1 a 0 " + "1" * 2_000_000 + "\n")


def test_many_unbalanced_parentheses():
    with pytest.raises(NetlistError):
        load("t\nV1 a 0 PWL" + "(" * 50_000 + "\n")


def test_deeply_nested_groups():
    with pytest.raises(NetlistError):
        load("t\nV1 a 0 PWL" + "(" * 30_000 + ")" * 30_000 + "\n")


@pytest.mark.parametrize("seed", range(20))
def test_random_bytes(seed, tmp_path, capsys):
    rng = random.Random(seed)
    data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 3000)))
    if seed % 2:  # printable garbage without NUL bytes
        data = bytes(b for b in data if b not in (0,)) or b"x"
    path = tmp_path / "garbage.cir"
    path.write_bytes(data)
    code = main(["check", str(path)])
    out, err = capsys.readouterr()
    assert code in (0, 1)
    assert "Traceback" not in out + err and "internal error" not in err, err


def test_empty_and_blank_files(tmp_path, capsys):
    for content in (b"", b"\n\n\n", b"   "):
        path = tmp_path / "e.cir"
        path.write_bytes(content)
        code = main(["check", str(path)])
        err = capsys.readouterr().err
        assert code in (0, 1) and "Traceback" not in err


def test_directory_instead_of_a_file(tmp_path, capsys):
    assert main(["check", str(tmp_path)]) == 2  # a usage error (docs/cli.md)
    assert "directory" in capsys.readouterr().err
