"""The files `circsim run` writes for a deck's analyses: one each, or one raw file of plots.

Naming (docs/cli.md): a deck with one analysis writes `FILE.csv` (or the `-o` name) as
before; with several, each analysis writes a CSV of its own named by its key
(circsim.solve.analyses.analysis_keys): `FILE.op.csv`, `FILE.dc.csv`, `FILE.tran.csv`,
`FILE.tran2.csv`, and with `-o out.csv` `out.op.csv`, `out.dc.csv`, …. A raw output (`-o
x.raw`, `--format raw|rawbin`) is one file with one plot per analysis in deck order, as
ngspice's `-r` writes it. A transient streams into its file as its points come (CsvSink,
or a held RawSink); an analysis that is finished all at once (`.OP`, `.DC`) is written
when it is done, by the writer its Result's `analysis` chooses (csv_io.write_csv and
raw_io's plots dispatch on it), so another kind of analysis plugs in through its writers.
Every file is atomic (circsim.results.outfile): a failed analysis leaves its older file
alone and keeps what it computed as `*.partial.*`. This module simulates nothing and is
the AnalysisOutputs of circsim.solve.analyses.run_analyses.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from circsim import circuit as C
from circsim.results.waveforms import Result


def output_paths(out: Path, fmt: str, keys: list[str]) -> dict[str, Path]:
    """Where each analysis goes: `out` itself for one analysis or a raw file, else
    `out`'s stem + `.key` + its suffix."""
    if fmt != "csv" or len(keys) == 1:
        return dict.fromkeys(keys, out)
    return {k: out.with_name(f"{out.stem}.{k}{out.suffix}") for k in keys}


class AnalysisFiles:
    """The outputs of one run (see the module docstring); `close()` after the run."""

    def __init__(self, out: Path, fmt: str, keys: list[str], title: str = "circsim"):
        self.fmt = fmt
        self.paths = output_paths(out, fmt, keys)
        self.written: dict[str, Path] = {}  # key -> the file it is in, once done
        self.partials: dict[str, Path] = {}  # key -> what a failed analysis left
        self._sinks: dict[str, object] = {}
        self._raw = None
        if fmt != "csv":
            from circsim.results.raw_io import RawPlots

            self._raw = RawPlots(out, binary=(fmt == "rawbin"), title=title)
        self._failed: list[str] = []

    def sinks(self, key: str, analysis) -> list:
        if not isinstance(analysis, C.Tran):
            return []  # written whole when done
        if self._raw is not None:
            sink = self._raw.sink()
        else:
            from circsim.results.csv_io import CsvSink

            sink = CsvSink(self.paths[key])
        self._sinks[key] = sink
        return [sink]

    def done(self, key: str, result: Result) -> None:
        if key not in self._sinks:
            if self._raw is not None:
                self._raw.add(result)
            else:
                from circsim.results.csv_io import write_csv

                write_csv(result, self.paths[key])
        if self._raw is None:
            self.written[key] = self.paths[key]

    def failed(self, key: str, error) -> None:
        self._failed.append(key)
        partial = getattr(self._sinks.get(key), "partial", None)
        if partial is not None:
            self.partials[key] = partial

    def close(self, progress: Callable[[Path], Callable] | None = None) -> None:
        """Put the raw file in place (as `*.partial.raw` when an analysis failed);
        `progress(path)` gives its writer's `progress`, as write_stepped's."""
        if self._raw is None:
            return
        tell = None if progress is None else progress(self._raw.path)
        path = self._raw.close(not self._failed, tell)
        if path is None:
            return
        for key in self.paths:  # after a failure, all of them are in *.partial.raw
            (self.partials if key in self._failed else self.written)[key] = path


def write_stepped(
    result: Result, out: Path, fmt: str, progress: Callable[[Path], Callable] | None = None
) -> dict[str, Path]:
    """The files of a `.STEP` run, once every variant is done: each analysis's runs in
    long format (CSV, a `run` column) or one plot per run and analysis (raw).
    `progress(path)` gives the writer's `progress` for that file (csv_io.write_csv's,
    raw_io.write_raw's)."""
    analyses = result.analyses or {result.analysis: result}
    paths = output_paths(out, fmt, list(analyses))
    if fmt == "csv":
        from circsim.results.csv_io import write_csv

        for key, r in analyses.items():
            write_csv(r, paths[key], None if progress is None else progress(paths[key]))
    else:
        from circsim.results.raw_io import write_raw

        tell = None if progress is None else progress(out)
        write_raw(list(analyses.values()), out, binary=(fmt == "rawbin"), progress=tell)
    return paths
