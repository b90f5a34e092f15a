"""Inputs for the report tests, with what they must show known beforehand, and a reader of
the page they give.

- `beats_csv`: ten synthetic beats (tests/hemo/hemo_synth.py, metrics in closed form) as a
  circsim CSV, with a netlist naming their roles and a title full of HTML.
- `synthetic_recording`: a recording written through `circsim.rig.recording.Recording`
  itself, so every number of it is chosen here: host times exactly k/rate, a lateness that
  rises linearly, a safe ramp whose packets must not count, measured packets (1.05 × the
  model's aortic pressure) with a gap of 3 sequence numbers, and a `late` event.
- `Page`: the report's HTML read back with the standard library's parser (sections, the
  cells of every table with their data attributes, images, scripts, links).
"""

from __future__ import annotations

import base64
import struct
import sys
from dataclasses import dataclass, field
from html.parser import HTMLParser
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "hemo"))
from hemo_synth import make_beats  # noqa: E402

from circsim.results.csv_io import write_csv  # noqa: E402

EVIL = "<script>window.__pwned = 1</script> & \"quoted\" 'single' </td>"
ROLE_LINES = """* circsim: role lv_pressure V(lv)
* circsim: role lv_volume V(vol)
* circsim: role aortic_pressure V(ao)
* circsim: role aortic_flow I(vao)
* circsim: role mitral_flow I(vmi)
"""
# a netlist that elaborates (its parameters, its roles); the CSV's signals are synthetic
NETLIST = f"""{EVIL}
{ROLE_LINES}.PARAM RP=1.25 HR=75
V1 ao 0 DC 100
R1 ao 0 {{RP}}
.TRAN 1m 8
.END
"""
SV, EDV = 70.0, 120.0
RATE = 1000.0


def beats_csv(tmp_path: Path, name: str = "beats.csv") -> tuple[Path, Path]:
    """(CSV of ten beats, its netlist)."""
    result = make_beats([EDV] * 11, [SV] * 10, points_per_beat=400)
    csv = tmp_path / name
    write_csv(result, str(csv))
    cir = tmp_path / "beats.cir"
    cir.write_text(NETLIST)
    return csv, cir


MAP = """title = "synthetic {title}"
rate_hz = 1000
safe_ramp_s = 0.2
[[channel]]
name = "pao_set"
signal = "V(ao)"
min = 0
max = 300
unit = "mmHg"
safe = 0
[[input]]
name = "p_meas"
source = "Vmeas"
unit = "mmHg"
"""


@dataclass
class Recorded:
    path: Path
    map_path: Path
    n_model: int  # command packets of the model (the ramp follows)
    n_ramp: int
    late: np.ndarray  # lateness of every command packet, ramp included
    seq: np.ndarray  # sequence numbers of the measured packets recorded
    lost: int
    events: list[tuple[str, str]] = field(default_factory=list)


def synthetic_recording(tmp_path: Path, map_title: str = "") -> Recorded:
    from circsim.rig.nodemap import load_map
    from circsim.rig.recording import Recording

    src = make_beats([EDV] * 11, [SV] * 10, points_per_beat=400)
    map_path = tmp_path / "syn.toml"
    map_path.write_text(MAP.replace("{title}", map_title.replace('"', '\\"')))
    nm = load_map(str(map_path))
    n_model = int(8.0 * RATE)
    n_ramp = 200
    k = np.arange(n_model)
    t = k / RATE
    model = {name: np.interp(t, src.time, src[name]) for name in src.names}
    rec = Recording(str(tmp_path / "syn.tdms"))
    rec.open(nm, list(model), mode="stream", params={"rp": 1.25}, overrides={"rp": 1.25})
    n = n_model + n_ramp
    late = 1e-4 + 2e-8 * np.arange(n)  # rises: a drift to find, a max that is the last
    ramp_vals = np.linspace(model["V(ao)"][-1], 0.0, n_ramp)
    cmd = np.concatenate([model["V(ao)"], ramp_vals])
    kk = np.arange(n)
    rec.commands(kk, kk / RATE, kk / RATE, cmd[:, None], late)
    rec.model(0, t, np.column_stack([model[s] for s in model]))
    # measured: the command x 1.05 (the model's aortic pressure, then the ramp: the rig
    # answers that too), every 2nd sample, host time exact, and three sequence numbers
    # missing (lost packets) a third of the way in
    mk = np.arange(0, n, 2)
    seq = np.arange(len(mk))
    seq[len(mk) // 3 :] += 3
    for s, kj in zip(seq, mk, strict=True):
        rec.measured(int(s), kj / RATE, kj / RATE, [1.05 * cmd[kj]])
    events = [("late", "7 packet(s) left more than one sample period late (worst 1.1 ms)")]
    events.append(("safe_ramp", "park at the normal end"))
    rec.event(*events[0], index=1234, host_t=1.234)
    rec.event(*events[1], index=n_model, host_t=n_model / RATE)
    rec.close("ok")
    events.append(("end", "ok"))
    return Recorded(
        tmp_path / "syn.tdms", map_path, n_model, n_ramp, late, seq, lost=3, events=events
    )


class Page(HTMLParser):
    """The parts of a report page the tests look at."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.sections: list[str] = []
        self.tags: list[tuple[str, dict]] = []
        self.cells: list[dict] = []  # every <td>: its attributes and "text"
        self.title = ""
        self._cell: dict | None = None
        self._th: str | None = None
        self._row_th: str | None = None  # a key/value row's heading
        self._in_title = False
        self._tables: list[str] = []  # the class of each open <table>
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag == "section":
            self.sections.append(a.get("id", ""))
        elif tag == "table":
            self._tables.append(a.get("class", ""))
        elif tag == "tr":
            self._row_th = None
        elif tag == "th":
            self._th = ""
        elif tag == "td":
            table = self._tables[-1] if self._tables else ""
            self._cell = {**a, "text": "", "key": self._row_th, "table": table}
        elif tag == "title":
            self._in_title = True

    def handle_endtag(self, tag):
        if tag == "table" and self._tables:
            self._tables.pop()
        elif tag == "td" and self._cell is not None:
            self.cells.append(self._cell)
            self._cell = None
        elif tag == "th" and self._th is not None:
            self._row_th, self._th = self._th, None
        elif tag == "title":
            self._in_title = False

    def handle_data(self, data):
        if self._th is not None:
            self._th += data
        if self._cell is not None:
            self._cell["text"] += data
        if self._in_title:
            self.title += data

    def table(self, cls: str) -> list[dict]:
        """The cells of the tables whose class is `cls`, in document order."""
        return [c for c in self.cells if c["table"] == cls]

    def images(self) -> list[str]:
        return [a.get("src", "") for t, a in self.tags if t == "img"]

    def kv(self, label: str) -> str:
        """The value of a key/value row `<th>label</th><td>value</td>` (the first one)."""
        for c in self.cells:
            if c["key"] == label:
                return c["text"]
        raise KeyError(label)


def png_size(src: str) -> tuple[int, int]:
    """Width and height of a data:image/png;base64 URL's image (from its IHDR chunk)."""
    head = "data:image/png;base64,"
    assert src.startswith(head), src[:40]
    data = base64.b64decode(src[len(head) :], validate=True)
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])
