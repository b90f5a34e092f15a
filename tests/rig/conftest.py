"""Fixtures for the rig tests."""

from __future__ import annotations

import textwrap

import pytest


@pytest.fixture
def write_map(tmp_path):
    def _write(text: str, name: str = "map.toml") -> str:
        p = tmp_path / name
        p.write_text(textwrap.dedent(text).lstrip("\n"))
        return str(p)

    return _write
