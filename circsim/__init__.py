"""circsim: a SPICE-like circuit simulator for cardiovascular electric-analog models.

The pipeline is parse -> elaborate -> compile -> solve -> write; see docs/design.md. The
public names are imported lazily so that `circsim --help` and small runs start fast.
"""

from __future__ import annotations

from circsim.errors import CircsimError, NetlistError, SimulationError

__version__ = "0.1.0"

_API = ("simulate", "parse", "load", "check", "read", "run_circuit", "compile_circuit")

__all__ = [
    "CircsimError",
    "NetlistError",
    "Result",
    "SimulationError",
    "__version__",
    "fit",
    "sensitivity",
    "steady_state",
    *_API,
]


def __getattr__(name: str):
    # `circsim.simulate` etc. without importing the engine at `import circsim`
    if name in _API:
        from circsim import api

        return getattr(api, name)
    if name == "steady_state":
        from circsim.steady import steady_state

        return steady_state
    if name == "fit":
        from circsim.inverse.fit import fit

        return fit
    if name == "sensitivity":
        from circsim.inverse.sensitivity import sensitivity

        return sensitivity
    if name == "Result":
        from circsim.results.waveforms import Result

        return Result
    raise AttributeError(f"module 'circsim' has no attribute {name!r}")
