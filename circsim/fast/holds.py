"""The bias point's facts, defined once: the holds of .IC, .NODESET and IC= values, and
the conductances of gmin stepping.

The bias point (engine.c's ck_op, through circsim.fast.kernel.Kernel.op) is Newton, then
gmin stepping, then source stepping. Capacitors are open and inductors short. `.IC` node
voltages and `IC=` on capacitors and inductors are *held* during it (PSPICE semantics): a
G_HOLD Norton hold forces each value, as ngspice does for `.NODESET`; `.NODESET` values are
held for a first solve only, then released. Ideal valves start off and are flipped one at a
time until every valve's state agrees. This module computes the holds' matrix entries and
right-hand side and the gmin steps; it solves nothing (the reference bias point of
tests/reference takes them from here too).
"""

from __future__ import annotations

import numpy as np

G_HOLD = 1e10


def hold_entries(system, include_ic: bool, nodeset: bool, uic: bool = False):
    """Temporary entries (positions, values) and rhs holding .IC/.NODESET/IC= values.
    With `uic`, every capacitor is held at its IC= (else at the difference of its nodes'
    .IC values, 0 for nodes without one) and every inductor at its IC current: the
    consistent t=0 point of a UIC transient."""
    lay = system.layout
    n = system.n
    pos, vals = [], []
    rhs = np.zeros(n)
    node_vals = {}
    if include_ic:
        node_vals.update(system.circuit.ic)
    if nodeset:
        for k, v in system.circuit.nodeset.items():
            node_vals.setdefault(k, v)
    for node, v in node_vals.items():
        i = system.ix.node_index.get(node.lower())
        # a node whose sparse pattern has no diagonal (its voltage set by an E or V source)
        # is not held: the hold would have nowhere to go (np.add.at at -1 once added it to
        # an unrelated entry, and the kernel must not write outside the matrix)
        if i is None or lay.position(i, i) < 0:
            continue
        pos.append(lay.position(i, i))
        vals.append(G_HOLD)
        rhs[i] += G_HOLD * v
    ic_node = {k.lower(): v for k, v in system.circuit.ic.items()}
    if include_ic:
        for d in system.devices:
            el = d.element
            if d.initial_condition == "voltage" and (el.ic is not None or uic):
                a, b = d.idx
                if el.ic is not None:
                    ic = el.ic
                else:  # UIC without IC=: the .IC node values, 0 where none is given
                    ic = ic_node.get(el.nodes[0], 0.0) - ic_node.get(el.nodes[1], 0.0)
                for r, c, g in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
                    p = lay.position(r, c)
                    if p >= 0:
                        pos.append(p)
                        vals.append(g * G_HOLD)
                if a >= 0:
                    rhs[a] += G_HOLD * ic
                if b >= 0:
                    rhs[b] -= G_HOLD * ic
            elif d.initial_condition == "current" and (el.ic is not None or uic):
                br = d.branch
                if lay.position(br, br) < 0:
                    continue
                pos.append(lay.position(br, br))
                vals.append(G_HOLD)
                rhs[br] += G_HOLD * (el.ic or 0.0)
    return np.asarray(pos, dtype=np.int64), np.asarray(vals, dtype=float), rhs


def gmin_steps(gmin: float) -> np.ndarray:
    """The conductances of gmin stepping, largest first: 1e-2, 1e-3, … down to ~10·GMIN
    (to 1e-11 for GMIN=0, which is allowed: the last solve is at GMIN itself)."""
    return 10.0 ** np.arange(-2, np.log10(max(gmin, 1e-12)) - 0.5, -1.0)
