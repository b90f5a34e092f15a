"""Every test here runs under the Python engine and the compiled kernel (tests/engines.py):
`.AC` linearises on either (PythonBias.linearise, Kernel.linearise)."""

from engines import both_engines  # noqa: F401 - an autouse fixture
