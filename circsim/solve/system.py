"""Compile a flat `Circuit` into a `System`: devices, unknowns, stamps and output functionals.

This is the pipeline's compile stage: it instantiates one device per element (the factory
`circsim.registry` names for the element's kind), numbers the unknowns (nodes, then branch
currents), lets every device register its stamps, builds the assembly `Layout`, checks the
topology from the devices' declared facts (nodes without a DC path, loops of voltage
sources or inductors, unknown names) and resolves the requested output signals to linear functionals
of x. It never runs an analysis and never writes files.
"""

from __future__ import annotations

import bisect
import re
from dataclasses import dataclass

import numpy as np

from circsim import circuit as C
from circsim import registry
from circsim.devices.base import Device, SignalMap
from circsim.errors import Diagnostic, ElaborationError, SimulationError, UnresolvedNameError
from circsim.fast.stepping import OVERFLOW
from circsim.mna import GROUND_INDEX, Layout, Stamps, Unknowns
from circsim.solve.options import Options


@dataclass
class OutputSpec:
    """One written signal: value = coef · x[idx] (plus `state` for capacitor currents)."""

    name: str
    idx: np.ndarray
    coef: np.ndarray
    unit: str


# the slot groups whose values devices write at run time, as each engine names its
# arrays' keys (Assembler: tv/nl fields; the kernel: Ctx fields), and what a value is
SLOT_GROUPS = {
    "tv_g": "matrix entry (updated each step)",
    "tv_b": "source value (updated each step)",
    "tv_s": "charge coefficient (updated each step)",
    "nl_g": "Jacobian entry (updated each Newton iteration)",
    "nl_rhs": "right-hand side (updated each Newton iteration)",
    "nl_q": "charge (updated each Newton iteration)",
    "nl_s": "charge derivative (updated each Newton iteration)",
}


def _slot_counts(st: Stamps) -> tuple[int, ...]:
    """How many slots each group of SLOT_GROUPS holds so far (same order)."""
    return (
        len(st.tv_g),
        len(st.tv_b_rows),
        len(st.tv_s),
        len(st.nl_g),
        len(st.nl_rhs_rows),
        len(st.nl_q_states),
        len(st.nl_s),
    )


class _NoBreakpoints:
    def next_breakpoint(self, t: float) -> float:
        return float("inf")


class System:
    """A compiled circuit, ready for the operating point and the transient."""

    def __init__(self, circuit: C.Circuit, options: Options | None = None):
        self.circuit = circuit
        self.options = options or Options.from_circuit(circuit.options, circuit.option_pos)
        self.warnings: list[Diagnostic] = []
        tran = circuit.tran
        tstep = tran.tstep if tran else 0.0
        tstop = tran.tstop if tran else 0.0
        if tran and tstep <= 0:
            tstep = tstop / 50 if tstop > 0 else 0.0
        env = registry.Env(self.options, tstep, tstop, circuit.temp)
        self.devices: list[Device] = [registry.make_device(el, env) for el in circuit.elements]
        ix = self.ix = Unknowns()
        for d in self.devices:
            d.allocate(ix)
        for d in self.devices:
            d.allocate_branches(ix)
        if ix.size == 0:
            raise ElaborationError("the circuit has no nodes to solve for")
        linear_currents = {}
        for d in self.devices:
            lc = d.linear_current()
            if lc is not None:
                linear_currents[d.name] = lc
        self.smap = SignalMap(ix, linear_currents)
        st = self.st = Stamps(ix)
        # where each device's slots start in every group, so that a non-finite slot value
        # at run time names its device (nonfinite_stamp)
        self._slot_marks: list[tuple[tuple[int, ...], str]] = []
        for d in self.devices:
            self._slot_marks.append((_slot_counts(st), d.name))
            d.setup(st, ix, self.smap)
        by_name = {d.name: d for d in self.devices}
        for d in self.devices:
            self._slot_marks.append((_slot_counts(st), d.name))
            d.link(st, by_name)
        self.n = ix.size
        self.layout = Layout(st, sparse=self.n >= self.options.sparse_threshold)
        self.tv_devices = [d for d in self.devices if d.time_varying]
        self.nl_devices = [d for d in self.devices if d.nonlinear]
        # discrete states: valves and switches, and the held switches of behavioural sources
        self.event_devices = [e for d in self.devices for e in d.events()]
        self.flow_devices = [d for d in self.devices if d.has_flow]
        self.source_devices = [d for d in self.devices if d.independent_source]
        exprs = [e for d in self.devices for e in d.expressions()]
        self.expr_breakpoints = _NoBreakpoints()
        if exprs:  # the expression engine is imported only when there are expressions
            from circsim.devices.breakpoints import ExpressionBreakpoints

            self.expr_breakpoints = ExpressionBreakpoints(exprs)
        self.is_node = np.zeros(self.n, dtype=bool)
        self.is_node[: len(ix.nodes)] = True
        self.dc_shunt_nodes = self._check_topology()

    # ---- run-time diagnostics ---------------------------------------------------------
    def nonfinite_stamp(self, slots: dict[str, np.ndarray]) -> str | None:
        """The first device whose per-step or per-iteration slot value in `slots` (arrays
        by SLOT_GROUPS name, either engine's) is not finite, else the first whose value is
        beyond ±OVERFLOW, as "<device>: its <what> is <value>"; None when there is none."""
        for test in (lambda a: ~np.isfinite(a), lambda a: np.abs(a) > OVERFLOW):
            for g, (name, what) in enumerate(SLOT_GROUPS.items()):
                a = slots.get(name)
                if a is None or not len(a):
                    continue
                bad = np.flatnonzero(test(a))
                if not bad.size:
                    continue
                k = int(bad[0])
                starts = [m[0][g] for m in self._slot_marks]
                at = max(0, bisect.bisect_right(starts, k) - 1)
                return f"{self._slot_marks[at][1]}: its {what} is {float(a[k]):.6g}"
        return None

    def overflow_error(
        self, t: float, names: list[str], values: np.ndarray, slots: dict[str, np.ndarray]
    ) -> SimulationError:
        """The error for a result `values` (named `names`) beyond ±OVERFLOW or not finite
        (see overflowed), naming the signal and, when one is, the device's stamp."""
        values = np.asarray(values, dtype=float)
        j = int(np.flatnonzero(~(np.isfinite(values) & (np.abs(values) <= OVERFLOW)))[0])
        who = self.nonfinite_stamp(slots)
        return SimulationError(
            f"the solution overflowed at t={t:.9g} s: {names[j]} = {values[j]:.6g} (beyond "
            f"±{OVERFLOW:g}){'; ' + who if who else ''}; check the element values and "
            "expressions (a result this large is never a simulation)"
        )

    def value_fault(
        self, x, t: float, exc: SimulationError | None = None
    ) -> SimulationError | None:
        """After a failed solve at (x, t): an error naming the devices whose own value is
        the cause (a behavioural R, C or L at 0 or non-finite), with `exc` (what the solver
        saw) as its detail, or None when no device value is at fault."""
        faults = [(d, f) for d in self.devices if (f := d.value_fault(x, t, self.smap))]
        if not faults:
            return None
        text = "; ".join(f for _, f in faults[:3])
        more = f" (and {len(faults) - 3} more)" if len(faults) > 3 else ""
        detail = f" ({exc.message})" if exc is not None else ""
        return SimulationError(
            f"{text}{more}: a resistance, capacitance or inductance given by an expression "
            f"must stay nonzero and finite{detail}",
            faults[0][0].pos,
        )

    def singular_error(
        self, data: np.ndarray, slots: dict[str, np.ndarray] | None
    ) -> SimulationError:
        """The error for a Jacobian (`data`, in the layout's form) that would not factor:
        the device whose stamp in `slots` is not finite, else the unknowns that make the
        matrix singular (zero rows/columns, or the smallest pivots of a rank-revealing QR)."""
        if slots is not None:
            who = self.nonfinite_stamp(slots)
            if who is not None:
                return SimulationError(
                    f"{who}: a device value overflowed or has no value (check its "
                    "element value and expressions)"
                )
        n = self.layout.n
        J = self.layout.to_matrix(data)
        J = J.toarray() if hasattr(J, "toarray") else np.asarray(J)
        if not np.all(np.isfinite(J)):
            bad = sorted({self.ix.describe(int(i)) for i in np.where(~np.isfinite(J))[0]})
            return SimulationError(
                "the circuit matrix has non-finite entries in the rows of "
                + ", ".join(bad[:10])
                + " (a device value overflowed: check element values and expressions)"
            )
        names = []
        zero_rows = np.where(~np.any(J != 0, axis=1))[0]
        zero_cols = np.where(~np.any(J != 0, axis=0))[0]
        for i in list(zero_rows) + list(zero_cols):
            names.append(self.ix.describe(int(i)))
        if not names and n <= 4000:
            import scipy.linalg as sla

            _, r, piv = sla.qr(J, pivoting=True, mode="economic")
            d = np.abs(np.diag(r))
            tol = max(d.max(), 1e-300) * 1e-13
            names = [self.ix.describe(int(piv[k])) for k in np.where(d <= tol)[0]]
        where = ", ".join(dict.fromkeys(names)) or "unknown location"
        return SimulationError(
            f"singular matrix: the circuit equations do not determine {where} (a floating "
            "node, a loop of voltage sources or inductors, or a cut-set of current sources)"
        )

    # ---- topology ---------------------------------------------------------------------
    def _check_topology(self) -> list[int]:
        """Name loops of voltage sources/inductors; return nodes with no DC path to ground
        (they get a GMIN shunt during the operating point, with a warning)."""
        ix = self.ix
        n_nodes = len(ix.nodes)
        parent = list(range(n_nodes + 1))  # n_nodes is ground

        def find(i):
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        def node_id(i):
            return n_nodes if i == GROUND_INDEX else i

        # loops of ideal voltage branches (V, E, H, B-v, L at DC)
        vparent = list(range(n_nodes + 1))

        def vfind(i):
            while vparent[i] != i:
                vparent[i] = vparent[vparent[i]]
                i = vparent[i]
            return i

        vbranches: list[Device] = []
        for d in self.devices:
            el = d.element
            idx = getattr(d, "idx", ())
            if len(idx) < 2:  # K: no terminals of its own
                continue
            a, b = node_id(idx[0]), node_id(idx[1])
            if d.voltage_branch:
                ra, rb = vfind(a), vfind(b)
                if ra == rb:
                    loop = ", ".join(self._loop_members(d, vbranches))
                    raise ElaborationError(
                        f"loop of voltage sources/inductors closed by {el.name} between nodes "
                        f"{self._node_name(idx[0])} and {self._node_name(idx[1])}: the currents "
                        f"are undetermined (elements in the loop: {loop})",
                        el.pos,
                    )
                vparent[ra] = rb
                vbranches.append(d)
            pairs = getattr(d, "dc_pairs", None)
            if pairs is not None:  # a device that says where it conducts (T: port to port)
                for p, q in pairs():
                    parent[find(node_id(p))] = find(node_id(q))
            elif d.conducts_dc:
                parent[find(a)] = find(b)
                inner = getattr(d, "anode_int", None)  # a diode's RS internal node
                if inner is not None and inner != idx[0]:
                    parent[find(node_id(inner))] = find(a)
        ground = find(n_nodes)
        no_dc = [i for i in range(n_nodes) if find(i) != ground]
        needs_op = any(
            not isinstance(a, C.Tran) or not (a.uic or a.skipbp) for a in self.circuit.analyses
        )
        names = [ix.nodes[i] for i in no_dc if ix.nodes[i] not in ix.internal]
        if names and needs_op:
            self.warnings.append(
                Diagnostic(
                    "no DC path to ground from node(s) "
                    + ", ".join(names[:20])
                    + (" …" if len(names) > 20 else "")
                    + f": a {self.options.gmin:g} S shunt to ground is added for the "
                    "operating point only"
                )
            )
        return no_dc

    @staticmethod
    def _loop_members(closing: Device, earlier: list[Device]) -> list[str]:
        """The voltage branches forming the loop that `closing` closes: a breadth-first
        path between its terminals over the branches seen before it."""
        adj: dict[int, list[tuple[int, str]]] = {}
        for d in earlier:
            a, b = d.idx[0], d.idx[1]
            adj.setdefault(a, []).append((b, d.name))
            adj.setdefault(b, []).append((a, d.name))
        start, goal = closing.idx[0], closing.idx[1]
        prev: dict[int, tuple[int, str] | None] = {start: None}
        queue = [start]
        while queue:
            u = queue.pop(0)
            if u == goal:
                break
            for v, name in adj.get(u, ()):
                if v not in prev:
                    prev[v] = (u, name)
                    queue.append(v)
        path = [closing.name]
        u = goal
        while prev.get(u):
            u, name = prev[u]
            path.append(name)
        return path

    def _node_name(self, i: int) -> str:
        return "0" if i == GROUND_INDEX else self.ix.nodes[i]

    # ---- outputs ----------------------------------------------------------------------
    def default_outputs(self) -> list[str]:
        names = [f"V({n})" for n in self.ix.nodes if n not in self.ix.internal]
        for d in self.devices:
            if d.default_output:
                names.append(f"I({d.name})")
        return names

    class _Sig:  # a stand-in for circsim.expr.Signal with the same fields
        def __init__(self, kind, args):
            self.kind, self.args = kind, args

    _SIG = re.compile(r"^\s*([vViI])\s*\(\s*([^,()]+?)\s*(?:,\s*([^,()]+?)\s*)?\)\s*$")

    def output_spec(self, name: str, pos=None) -> OutputSpec:
        m = self._SIG.match(name)
        if not m:
            raise UnresolvedNameError(
                f"output '{name}': expected V(node), V(node1,node2) or I(element)", pos
            )
        kind = m.group(1).lower()
        a, b = m.group(2).lower(), m.group(3)
        args = (a,) if b is None else (a, b.lower())
        if kind == "i" and b is not None:
            raise UnresolvedNameError(f"output '{name}': I() takes one element name", pos)
        idx, coef = self.smap.functional(self._Sig(kind, args), pos)
        label = f"V({','.join(args)})" if kind == "v" else f"I({a})"
        return OutputSpec(
            label,
            np.asarray(idx, dtype=np.int64),
            np.asarray(coef, dtype=float),
            "V" if kind == "v" else "A",
        )

    def outputs(self, requested: list[str] | None = None) -> list[OutputSpec]:
        names = requested if requested else self.default_outputs()
        specs, seen = [], set()
        for nm in names:
            spec = self.output_spec(nm)
            if spec.name.lower() not in seen:
                seen.add(spec.name.lower())
                specs.append(spec)
        return specs
