"""circsim: a SPICE-like circuit simulator for cardiovascular electric-analog models.

The pipeline is parse -> elaborate -> compile -> solve -> write; see docs/design.md. The
public names are imported lazily so that `circsim --help` and small runs start fast.
"""

from __future__ import annotations

from circsim.errors import CircsimError, NetlistError, SimulationError

__version__ = "0.1.0"

__all__ = ["CircsimError", "NetlistError", "SimulationError", "__version__"]
