"""How the scenario netlists' initial states were found (a tool run by hand, not a test).

A netlist built on netlists/lib/circulation.inc starts from the `.PARAM` initial state
VLV0 ... PPV0 (and a pump's Q0). This runs the netlist for many beats from its present
start, optionally with `--add-ml` millilitres of blood put into the systemic veins first
(split by their compliances), and prints the state at the last beat start as `.PARAM`
lines to paste into the netlist. Tests then check the shipped start is periodic. With the
reflex pacing the heart (REFLEX=1: a cardiac phase V(phi)), the last beat start is where
the phase last crossed an integer, and the reflex's states are printed too (RFX_STATE=1,
each delay chain at its mean there, as circulation_reflex.cir starts).

    PYTHONPATH=. python tests/cardio/initial_state.py netlists/lvad_hm3.cir --beats 120
"""

from __future__ import annotations

import argparse

import numpy as np

from circsim import api

# state of the body: (parameter, signal), thoracic pressures absolute (the body subtracts PTH)
STATE = (
    ("VLV0", "V(vlv)"),
    ("VRV0", "V(vrv)"),
    ("VLA0", "V(vla)"),
    ("VRA0", "V(vra)"),
    ("PSA0", "V(sa)"),
    ("QSA0", "I(x_sa.l_v)"),
    ("PPER0", "V(per)"),
    ("PSV0", "V(sv,rsv)"),
    ("PEV0", "V(ev,rev)"),
    ("PPA0", "V(pa)"),
    ("QPA0", "I(x_pa.l_v)"),
    ("PPP0", "V(pp)"),
    ("PPV0", "V(pv)"),
)


# the reflex's start (circulation.inc's RFX_*): a state, or the mean of a delay chain's nodes
REFLEX_STATE = (
    ("RFX_Y", ("y",)),
    ("RFX_FES2", tuple(f"x_d2.n{k}" for k in range(1, 8)) + ("fes2",)),
    ("RFX_FES5", tuple(f"x_d5.n{k}" for k in range(1, 8)) + ("fes5",)),
    ("RFX_FEV", tuple(f"x_dv.n{k}" for k in range(1, 8)) + ("fevd",)),
    ("RFX_DE", ("de",)),
    ("RFX_DR", ("dr",)),
    ("RFX_DV", ("dv",)),
    ("RFX_DTS", ("dts",)),
    ("RFX_DTV", ("dtv",)),
)


def beat_start(res, t_end: float) -> float:
    """The last beat start: t_end itself at a constant rate, else where the phase last
    crossed an integer (a located time point of the run)."""
    if "V(phi)" not in res:
        return t_end
    phi = np.asarray(res["V(phi)"])
    k = int(np.floor(phi[-1]))
    return float(res.time[int(np.argmin(np.abs(phi - k)))])


def settle(path: str, beats: int, add_ml: float = 0.0, pump: str | None = None, **params):
    """The state after `beats` beats (as .PARAM values) and the run itself."""
    circuit = api.load(path, params or None)
    p = {k.upper(): v for k, v in circuit.params.items()} if hasattr(circuit, "params") else {}
    hr = float(params.get("HR", p.get("HR", 80.0)))
    if add_ml:
        c_sv, c_ev = p.get("C_SV", 61.11), p.get("C_EV", 50.0)
        params = dict(params)
        params["PSV0"] = p["PSV0"] + add_ml / (c_sv + c_ev)
        params["PEV0"] = p["PEV0"] + add_ml / (c_sv + c_ev)
    t_end = beats * 60.0 / hr
    res = api.simulate(path, TSTOP=t_end, **params)
    t_end = beat_start(res, t_end)
    out = {}
    for name, sig in STATE:
        if "," in sig:
            a, b = sig[2:-1].split(",")
            y = res[f"V({a})"] - (res[f"V({b})"] if f"V({b})" in res else 0.0)
        else:
            y = res[sig]
        out[name] = float(np.interp(t_end, res.time, y))
    if pump:
        out["QP0"] = float(np.interp(t_end, res.time, res[pump]))
    if "V(phi)" in res:
        for name, nodes in REFLEX_STATE:
            vals = [np.interp(t_end, res.time, res[f"V(x_rfx.{n})"]) for n in nodes]
            out[name] = float(np.mean(vals))
        out["RFX_STATE"] = 1.0
    return out, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("netlist")
    ap.add_argument("--beats", type=int, default=120)
    ap.add_argument("--add-ml", type=float, default=0.0)
    ap.add_argument("--pump", default=None, help="the pump's flow signal, e.g. I(V_QP)")
    ap.add_argument("--param", action="append", default=[], metavar="N=V")
    a = ap.parse_args()
    params = {k: float(v) for k, v in (s.split("=", 1) for s in a.param)}
    state, _ = settle(a.netlist, a.beats, a.add_ml, a.pump, **params)
    names = list(state)
    for i in range(0, len(names), 5):
        print(".PARAM " + " ".join(f"{n}={state[n]:.8g}" for n in names[i : i + 5]))


if __name__ == "__main__":
    main()
