"""The flat circuit: the value that elaboration produces and the engine compiles.

A `Circuit` is plain data: elements with hierarchical names and node *names* (not matrix
indices), resolved models, evaluated numbers, behavioural expressions as `Expr` trees whose
parameters and `.FUNC` calls are already substituted (only `time`, `temp` and signals such as
`V(a)`, `V(a,b)`, `I(Vx)` remain), analyses, options and the requested outputs. Tests build
circuits by hand with these classes. This module must not know about matrices, files or the
netlist syntax; it only describes what is there.

Naming conventions: every name (node, element, model) is stored lower-case, since SPICE is
case-insensitive; ground is the node "0" (elaboration maps `GND` to it). Element names keep
their letter prefix (`r1`, `vin`, `x1.c2`); Capture prefixes (`r_r1`) are kept as written
and the engine's `I(...)` lookup also accepts the name without the prefix.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from circsim.errors import Diagnostic, SourcePos

GROUND = "0"

# A value is a number, or an expression tree (circsim.expr.Expr) when it depends on `time`
# or on signals. Elaboration folds everything that is constant into a float.
Value = float | Any


@dataclass
class Model:
    """A resolved `.MODEL name type(params)`; `kind` is the lower-case type (d, sw, csw,
    vswitch, iswitch, ...); `params` maps lower-case parameter names to floats."""

    name: str
    kind: str
    params: dict[str, float] = field(default_factory=dict)
    pos: SourcePos | None = None


@dataclass
class Waveform:
    """A transient source function.

    `kind` is one of "pulse", "sin", "exp", "sffm", "pwl". `args` are the numbers in the
    order the SPICE manuals give them (missing trailing ones are filled with defaults by the
    device, which knows TSTEP/TSTOP). For "pwl", `points` holds (t, v) pairs and:
      - `repeat` = None (no repeat), or the number of repetitions (PSPICE `REPEAT FOR n`),
        or -1 for forever (`REPEAT FOREVER`, ngspice `r=` ); `repeat_from` is the time the
        repeated section starts at (ngspice `r=value`; 0 for PSPICE repeat blocks), and
      - `delay` is ngspice's `td=` shift.
    PSPICE `REPEAT` blocks inside a longer PWL are expanded by elaboration into `points`
    when they are finite; `PWL FILE` is read by elaboration into `points`.
    """

    kind: str
    args: tuple[float, ...] = ()
    points: tuple[tuple[float, float], ...] = ()
    repeat: int | None = None
    repeat_from: float = 0.0
    delay: float = 0.0


# A 0 V source `<element>#i` in series with an element whose current an output asks for
# but which has no current unknown (a B I= source, a switch, a capacitor…): elaboration
# adds it (circsim.elaborate.elaborator) and `I(<element>)` reads its branch.
SENSE_SUFFIX = "#i"


@dataclass
class Element:
    """Base of all elements: hierarchical lower-case name, node names, where it came from."""

    name: str
    nodes: tuple[str, ...]
    pos: SourcePos | None = field(default=None, kw_only=True)

    @property
    def letter(self) -> str:
        return self.name.rsplit(".", 1)[-1][:1]


@dataclass
class Resistor(Element):
    """R n+ n- value. `value` is ohms, or an Expr of time/signals (behavioural R); `ac`
    is ngspice's `ac=` resistance of the `.AC` analysis (None: the same as `value`)."""

    value: Value = 0.0
    tc1: float = 0.0
    tc2: float = 0.0
    ac: float | None = None


@dataclass
class Capacitor(Element):
    """C n+ n- value [IC=v], or C n+ n- Q={expr} (charge form).

    `value` is farads or an Expr of time/signals; `charge` is an Expr for the charge form
    (then `value` is None). `ic` is the initial voltage or None.
    """

    value: Value | None = 0.0
    charge: Any = None
    ic: float | None = None


@dataclass
class Inductor(Element):
    """L n+ n- value [IC=i]; `value` henries or an Expr (behavioural L, flux = L·i)."""

    value: Value = 0.0
    ic: float | None = None


@dataclass
class Coupling(Element):
    """K name L1 L2 [L3 …] k — mutual coupling; `inductors` are element names. nodes=()."""

    inductors: tuple[str, ...] = ()
    k: float = 0.0


@dataclass
class Source(Element):
    """Independent V or I source. `dc` in volts/amperes; `ac` = (magnitude, phase in deg);
    `waveform` the transient function or None (then the DC value holds for all t)."""

    dc: float = 0.0
    ac: tuple[float, float] | None = None
    waveform: Waveform | None = None
    dc_given: bool = False


@dataclass
class VoltageSource(Source):
    pass


@dataclass
class CurrentSource(Source):
    """`m`: ngspice's multiplier `M=`, m sources in parallel (the current is m times the
    source's value at every point: DC, AC, waveform, a .DC sweep's value)."""

    m: float = 1.0


@dataclass
class Diode(Element):
    """D anode cathode model [area] [OFF] [IC=v]."""

    model: Model | None = None
    area: float = 1.0
    off: bool = False
    ic: float | None = None


@dataclass
class VCVS(Element):
    """E n+ n- nc+ nc- gain: v(n+,n-) = gain·v(nc+,nc-). nodes = (n+, n-, nc+, nc-)."""

    gain: float = 0.0


@dataclass
class VCCS(Element):
    """G n+ n- nc+ nc- gm: current gm·v(nc+,nc-) flows from n+ through the element to n-."""

    gain: float = 0.0


@dataclass
class CCCS(Element):
    """F n+ n- vname gain: current gain·I(vname) from n+ through the element to n-."""

    control: str = ""
    gain: float = 0.0


@dataclass
class CCVS(Element):
    """H n+ n- vname r: v(n+,n-) = r·I(vname)."""

    control: str = ""
    gain: float = 0.0


@dataclass
class BehavioralSource(Element):
    """A source whose value is an expression of time and signals.

    `kind` "v": v(n+,n-) = expr (E VALUE/TABLE/POLY, H POLY, ngspice B V=);
    `kind` "i": current expr flows from n+ through the element to n- (G VALUE/TABLE/POLY,
    F POLY, ngspice B I=). POLY and TABLE are turned into expressions by elaboration.
    """

    kind: str = "v"
    expr: Any = None


@dataclass
class Switch(Element):
    """S n+ n- nc+ nc- model (voltage controlled; nodes has 4 entries) or
    W n+ n- vname model (current controlled; `control` names the V source)."""

    model: Model | None = None
    control: str | None = None
    initial_on: bool | None = None


@dataclass
class TransmissionLine(Element):
    """T n1+ n1- n2+ n2- Z0= TD=: a lossless line (nodes: port 1's pair, then port 2's)."""

    z0: float = 0.0  # characteristic impedance (Ω; mmHg·s/mL)
    td: float = 0.0  # one-way delay (s)
    # the corner test of its waves (circsim.devices.tline): ngspice's REL is 1, which
    # finds only slope reversals (a ramp that starts from flat is missed); 0.5 also finds
    # a slope halving or doubling, hence every corner of a PULSE
    rel: float = 0.5
    abs: float = 1.0  # V/s


@dataclass
class Op:
    """.OP"""

    pos: SourcePos | None = None


@dataclass
class Tran:
    """.TRAN tstep tstop [tstart [tmax]] [UIC] [SKIPBP]; tmax None = the simulator's rule."""

    tstep: float
    tstop: float
    tstart: float = 0.0
    tmax: float | None = None
    uic: bool = False
    skipbp: bool = False
    pos: SourcePos | None = None


@dataclass
class DCSweep:
    """.DC src start stop incr [src2 start2 stop2 incr2]; each sweep is (name, values)."""

    sweeps: list[tuple[str, tuple[float, ...]]] = field(default_factory=list)
    pos: SourcePos | None = None


@dataclass
class StepSpec:
    """.STEP [LIN|DEC|OCT] [PARAM] name start stop incr | LIST v…; `values` expanded."""

    name: str
    values: tuple[float, ...]
    is_param: bool = True
    pos: SourcePos | None = None
    # `.STEP R1 …`: the element reads a hidden .PARAM of its name (circsim.elaborate.stepdev)
    device: bool = False


@dataclass
class Ac:
    """.AC LIN|DEC|OCT n fstart fstop: the small-signal response at the bias point, at
    the frequencies `circsim.solve.acsweep.frequencies` makes of these fields."""

    sweep: str  # "lin", "dec" or "oct"
    points: int  # LIN: in all; DEC: per decade; OCT: per octave
    fstart: float
    fstop: float
    pos: SourcePos | None = None


Analysis = Op | Tran | DCSweep | Ac


@dataclass
class ControlWrite:
    """A `.control` block's `write FILE [vectors]` (a rawfile) or `wrdata FILE vectors`
    (ngspice's text columns) of the analysis `after` (its index in `Circuit.analyses`: the
    last one run before the command). `signals` are circsim's names of the vectors (`V(b)`,
    `I(v1)`; empty: every signal), `names` the vectors as written (lower case). The
    settings are the block's `set` variables at the command."""

    command: str
    path: str
    after: int
    signals: list[str] = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    # a vector written as an expression of signals (`v(a)-v(b)`): its entry in `signals`
    # is its name as written, and this maps that name to the tree
    expressions: dict[str, Any] = field(default_factory=dict)
    inputs: dict[str, list[str]] = field(default_factory=dict)  # an expression's signals
    binary: bool = True  # filetype=binary (ngspice's default) or ascii
    append: bool = False  # appendwrite
    singlescale: bool = False  # wr_singlescale
    vecnames: bool = False  # wr_vecnames
    pos: SourcePos | None = None

    def reads(self, s: str) -> list[str]:
        """The circuit's signals that vector `s` of this write reads (itself, or those of
        its expression, in `signals_of` order)."""
        return self.inputs.get(s, [s])


@dataclass
class Circuit:
    """A flat, validated circuit, ready for the engine."""

    title: str = ""
    elements: list[Element] = field(default_factory=list)
    analyses: list[Analysis] = field(default_factory=list)
    # per analysis (same order), the circuit it runs on when a `.control` block changed it
    # before that analysis (`alter`, `option`, `alterparam` + `reset`), else None; empty
    # when nothing changed (circsim.elaborate.control)
    analysis_circuits: list[Circuit | None] = field(default_factory=list, repr=False)
    # the `write`/`wrdata` commands of a `.control` block (circsim.elaborate.control)
    control_writes: list[ControlWrite] = field(default_factory=list)
    options: dict[str, Any] = field(default_factory=dict)
    option_pos: dict[str, Any] = field(default_factory=dict)  # key -> SourcePos of its value
    ic: dict[str, float] = field(default_factory=dict)
    nodeset: dict[str, float] = field(default_factory=dict)
    # Requested output signals in SPICE syntax ("V(ao)", "I(vs)", "V(a,b)"); None = default set.
    outputs: list[str] | None = None
    # The AC forms a .PRINT/.PROBE asks for ("VDB(out)", "IP(v1)"): the AC output's
    # columns (their signals are in `outputs`); None = magnitude and phase of every output.
    ac_columns: list[str] | None = None
    steps: list[StepSpec] = field(default_factory=list)
    # `.MEAS` and `.FOUR` cards (circsim.measure.Measure / FourierSpec), in deck order
    measures: list[Any] = field(default_factory=list)
    fouriers: list[Any] = field(default_factory=list)
    temp: float = 27.0
    params: dict[str, float] = field(default_factory=dict)
    # `* circsim: key value…` comment directives in order (hemodynamic roles, units, ...),
    # as (lower-case key, rest of the line as written).
    annotations: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[Diagnostic] = field(default_factory=list)
    source: str = ""
    # the netlist files read (the top one, then every .INCLUDE/.LIB), so that a run can
    # refuse to write over one of them
    files: list[str] = field(default_factory=list)

    def nodes(self) -> list[str]:
        """Every node name in order of first appearance, ground excluded."""
        seen: dict[str, None] = {}
        for el in self.elements:
            for n in el.nodes:
                if n != GROUND:
                    seen.setdefault(n, None)
        return list(seen)

    def element(self, name: str) -> Element:
        name = name.lower()
        for el in self.elements:
            if el.name == name:
                return el
        raise KeyError(name)

    @property
    def tran(self) -> Tran | None:
        for a in self.analyses:
            if isinstance(a, Tran):
                return a
        return None
