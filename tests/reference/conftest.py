"""Every test here runs under the Python engine and the compiled kernel (tests/engines.py)."""

from engines import both_engines  # noqa: F401 - an autouse fixture
