"""Parameter sweeps and virtual cohorts: many independent runs of one netlist, one table row each.

This sits on top of the whole pipeline: it builds the list of runs (a Cartesian grid, or a
scrambled Sobol / Latin-hypercube sample from `scipy.stats.qmc`), runs each one through
`circsim.api.simulate_variant` (and `circsim.hemo.analyze` for cardiovascular metrics) in a work
function that any executor can call — in this process, in local worker processes, or on a Dask
distributed cluster — and writes the rows to a CSV table as they finish, so an interrupted
sweep keeps what finished and can be resumed. A failed run is a row with status "error" and its
message, never an exception that stops the sweep. This module must not parse command lines or
print: `circsim.commands.sweep` does that; and it must not simulate or compute metrics itself.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import mmap
import os
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from circsim.errors import CircsimError, MultipleErrors, NotSupportedError, UsageError
from circsim.results.outfile import in_place

METHODS = ("sobol", "lhs")
BASE_COLUMNS = ("status", "error", "wall_time_s", "steps")
SUMMARY_STATS = ("final", "min", "max")


# ----------------------------------------------------------------------------- the run table


@dataclass(frozen=True)
class Run:
    """One point of the sweep: its id (1-based, its place in the plan) and parameter values."""

    run: int
    params: dict[str, float]


def grid_points(axes: Mapping[str, Sequence[float]]) -> list[dict[str, float]]:
    """The Cartesian product of the axes' values; the first axis varies slowest (as nested
    `.STEP`s do)."""
    names = list(axes)
    return [
        dict(zip(names, (float(v) for v in combo), strict=True))
        for combo in itertools.product(*(axes[n] for n in names))
    ]


def linspace_axis(start: float, stop: float, n: int) -> list[float]:
    """`n` evenly spaced values from `start` to `stop` inclusive (one value: `start`)."""
    import numpy as np

    if n < 1:
        raise UsageError(f"a grid axis needs at least 1 point, got {n}")
    return [float(v) for v in np.linspace(start, stop, n)]


def sample_points(
    bounds: Mapping[str, tuple[float, float]], n: int, method: str = "sobol", seed: int = 0
) -> list[dict[str, float]]:
    """`n` quasi-random points in the box `bounds` ({name: (lo, hi)}): scrambled Sobol or a
    Latin hypercube, both seeded, so the same arguments always give the same points.

    Sobol points keep their balance only for n a power of 2; scipy's warning about that is
    silenced here (the command line says it once)."""
    from scipy.stats import qmc

    if n < 1:
        raise UsageError(f"--n must be at least 1, got {n}")
    if seed < 0:
        raise UsageError(f"--seed must be 0 or more, got {seed}")
    if method not in METHODS:
        raise UsageError(f"unknown sampling method {method!r}; known: {', '.join(METHODS)}")
    names = list(bounds)
    if not names:
        raise UsageError("a sample needs at least one NAME=LO:HI")
    lo = [bounds[k][0] for k in names]
    hi = [bounds[k][1] for k in names]
    for k, a, b in zip(names, lo, hi, strict=True):
        if not a < b:
            raise UsageError(f"--sample {k}: LO must be below HI, got {a:g}:{b:g}")
    cls = qmc.Sobol if method == "sobol" else qmc.LatinHypercube
    try:  # scipy >= 1.15 names the seed `rng`; older versions only know `seed`
        engine = cls(len(names), scramble=True, rng=seed)
    except TypeError:
        engine = cls(len(names), scramble=True, seed=seed)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*balance properties of Sobol.*")
        unit = engine.random(n)
    pts = qmc.scale(unit, lo, hi)
    return [dict(zip(names, (float(v) for v in row), strict=True)) for row in pts]


def plan(points: Iterable[Mapping[str, float]]) -> list[Run]:
    """Number the points 1, 2, ...: the id of a run is its place in the (deterministic) plan."""
    return [Run(i, dict(p)) for i, p in enumerate(points, start=1)]


# ----------------------------------------------------------------------------- one run


@dataclass(frozen=True)
class Job:
    """What every run shares: sent to the workers with each run, so it stays small.

    `model` is an absolute path that the workers must be able to read (a shared file system
    on a cluster). `fixed` are `.PARAM` overrides common to every run. With `hemo`, the row
    gets the metrics of `circsim.hemo.analyze(result, roles, beats)`; otherwise the final,
    minimum and maximum value of each of `signals`. With `steady`, each run is its periodic
    steady state (`circsim.steady.steady_state`, period 60/HR): the metrics are those of
    the steady beat, and the row says what the shooting cost (`steady.COST_KEYS`)."""

    model: str
    fixed: dict[str, float] = field(default_factory=dict)
    hemo: bool = False
    roles: dict[str, str] = field(default_factory=dict)
    signals: tuple[str, ...] = ()
    beats: int | None = None
    steady: bool = False

    def metric_columns(self) -> list[str]:
        extra: list[str] = []
        if self.steady:
            from circsim.steady import COST_KEYS

            extra = list(COST_KEYS)
        if self.hemo:
            from circsim.hemo import KEYS

            return [*KEYS, *extra]
        return [f"{s}:{stat}" for s in self.signals for stat in SUMMARY_STATS] + extra

    def columns(self, param_names: Sequence[str]) -> list[str]:
        """The table's header: run, the swept parameters, status, error, wall time, steps,
        metrics."""
        fixed = ["run", *BASE_COLUMNS, *self.metric_columns()]
        clash = sorted({n.lower() for n in param_names} & {c.lower() for c in fixed})
        if clash:
            raise UsageError(
                f"a swept parameter cannot be named {', '.join(clash)}: "
                "that is a column of the table"
            )
        return ["run", *param_names, *BASE_COLUMNS, *self.metric_columns()]


def one_line(exc: BaseException) -> str:
    """An error as one line (the table keeps one record per line): position and message,
    without the echoed source line and caret."""
    if isinstance(exc, MultipleErrors):
        text = "; ".join(one_line(e) for e in exc.errors)
    elif isinstance(exc, CircsimError):
        text = f"{exc.pos}: {exc.message}" if exc.pos else exc.message
    else:
        text = f"internal error: {type(exc).__name__}: {exc}"
    return " ".join(text.split())


def run_one(job: Job, run: int, params: Mapping[str, float]) -> dict[str, Any]:
    """Simulate one run and return its row. Never raises for a failed simulation: the row
    then has status "error" and the message. This is the function the executors ship."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"run": run, **params, "status": "ok", "error": None, "steps": None}
    try:
        if job.steady:
            row.update(_steady_row(job, params))
        else:
            from circsim.api import simulate_variant

            # the runs share one elaboration (circsim.elaborate.variants) in each process
            result = simulate_variant(job.model, job.fixed, params)
            result = result.analyses.get("tran", result)  # the waveforms, beside an .OP or .DC
            steps = result.stats.get("steps")
            row["steps"] = int(steps) if steps is not None else None
            row.update(_metrics(job, result))
    except Exception as exc:  # noqa: BLE001 - every failure becomes a recorded row
        row["status"] = "error"
        row["error"] = one_line(exc)
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def _steady_row(job: Job, params: Mapping[str, float]) -> dict[str, Any]:
    """A run at its periodic steady state: the steady beat's metrics (hemo of the beat
    after it, as `circsim steady` reports them) and the shooting's cost."""
    from circsim.api import variant_circuit
    from circsim.steady import COST_KEYS, steady_state

    circuit, _ = variant_circuit(job.model, job.fixed, params)
    s = steady_state(circuit)
    out: dict[str, Any] = {"steps": s.result.stats.get("steps")}
    if job.hemo:
        out.update(s.hemo.to_dict())
    else:
        out.update(_metrics(job, s.result))
    out.update({k: getattr(s, k) for k in COST_KEYS})
    return out


def _metrics(job: Job, result) -> dict[str, Any]:
    import numpy as np

    if job.hemo:
        from circsim.hemo import analyze

        return analyze(result, job.roles, beats=job.beats).to_dict()
    out: dict[str, Any] = {}
    for s in job.signals:
        y = np.asarray(result[s], dtype=float)
        vals = (y[-1], y.min(), y.max()) if y.size else (None, None, None)
        for stat, v in zip(SUMMARY_STATS, vals, strict=True):
            out[f"{s}:{stat}"] = None if v is None or not math.isfinite(v) else float(v)
    return out


def prepare(
    model: str | os.PathLike,
    fixed: Mapping[str, float] | None = None,
    first: Mapping[str, float] | None = None,
    hemo: bool = False,
    signals: Sequence[str] | None = None,
    beats: int | None = None,
    steady: bool = False,
) -> Job:
    """Check the netlist once, here, before any run: swept names must be `.PARAM`s, `.STEP`
    is refused, and the hemodynamic roles (`* circsim: role` directives, `--hemo`) or the
    summary signals (`signals`; default: the netlist's `.PROBE`/`.SAVE` outputs, else its
    top-level node voltages and source/inductor currents) are fixed now so every row has the
    same columns. With `steady` the netlist must give the period (a `.PARAM HR`) and `beats`
    does not apply (the steady beat is analysed).

    The netlist is elaborated with the first run's values (so a bad name fails here, not in
    every run); if those values make it invalid, with the defaults — the first run will then
    be recorded as failed like any other."""
    from circsim.api import compile_circuit, load
    from circsim.errors import UnknownParameterError, UnresolvedNameError

    path = os.path.abspath(os.fspath(model))
    if not os.path.isfile(path):
        raise UsageError(f"no such file: {model}")
    fixed = {k.lower(): float(v) for k, v in (fixed or {}).items()}
    tries = [{**fixed, **{k.lower(): float(v) for k, v in (first or {}).items()}}, fixed]
    error: CircsimError | None = None
    for overrides in tries:
        try:
            circuit = load(path, overrides or None)
            system = None if hemo else compile_circuit(circuit)
            break
        except UnknownParameterError as exc:
            swept = set(first or {})
            how = "swept parameter" if set(exc.names) <= swept else "fixed parameter"
            raise exc.name_as(how, final=False) from None
        except UnresolvedNameError as exc:
            error = error or exc
        except CircsimError as exc:
            error = error or exc
    else:
        assert error is not None
        raise error
    if circuit.steps:
        raise NotSupportedError(
            "not supported yet: circsim sweep of a netlist with .STEP; remove the .STEP and "
            "sweep that parameter with --grid",
            circuit.steps[0].pos,
        )
    if steady:
        from circsim.steady import period_of

        if beats is not None:
            raise UsageError("--beats does not apply with --steady: the steady beat is analysed")
        period_of(circuit, None)  # 60/HR: refused here, not in every run
    if hemo:
        from circsim.hemo import roles_from_annotations

        roles = roles_from_annotations(circuit.annotations, path)
        if not roles:
            raise UsageError(
                f"{model}: --hemo needs hemodynamic roles: declare them in the netlist with "
                "'* circsim: role <role> <signal>'"
            )
        return Job(path, fixed, True, roles, (), beats, steady)
    if signals:
        names = tuple(system.output_spec(s).name for s in signals)
    else:
        specs = system.outputs(circuit.outputs)
        names = tuple(s.name for s in specs)
        if not circuit.outputs:  # everything: keep the table small, leave subcircuit insides out
            names = tuple(n for n in names if "." not in n) or names
    return Job(path, fixed, False, {}, names, None, steady)


# ----------------------------------------------------------------------------- executors


def execute(
    job: Any,
    runs: Sequence[Run],
    workers: int = 1,
    client: Any = None,
    work: Callable[[Any, int, Mapping[str, float]], dict[str, Any]] | None = None,
) -> Iterator[dict[str, Any]]:
    """Rows of `runs` in completion order: in this process (`workers` 1), in a pool of local
    processes, or on a `dask.distributed.Client`. Only a bounded number of runs is in flight
    at a time, so a cohort of 10^6 runs does not hold 10^6 futures.

    `work(job, run, params) -> row` is what each run does, `run_one` by default; another
    study (circsim.inverse: a fit's Jacobian, Sobol samples) passes its own module-level
    function and job, so every study shares these executors."""
    work = work or run_one
    if client is not None:
        yield from _on_dask(job, runs, client, work)
    elif workers > 1:
        yield from _on_pool(job, runs, workers, work)
    else:
        for r in runs:
            yield work(job, r.run, r.params)


def _lost(r: Run, exc: BaseException, where: str) -> dict[str, Any]:
    """The row of a run whose worker failed (died, could not unpickle, ...)."""
    msg = f"{where}: {type(exc).__name__}: {exc}"
    return {"run": r.run, **r.params, "status": "error", "error": " ".join(msg.split())}


def _on_pool(job: Any, runs: Sequence[Run], workers: int, work) -> Iterator[dict[str, Any]]:
    todo = iter(runs)
    pending: dict[Any, Run] = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        try:
            while True:
                for r in itertools.islice(todo, max(0, 4 * workers - len(pending))):
                    pending[pool.submit(work, job, r.run, r.params)] = r
                if not pending:
                    return
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    r = pending.pop(fut)
                    exc = fut.exception()
                    yield _lost(r, exc, "worker process failed") if exc else fut.result()
        finally:  # interrupted or closed early: do not start what is still queued
            for fut in pending:
                fut.cancel()


def _on_dask(job: Any, runs: Sequence[Run], client: Any, work) -> Iterator[dict[str, Any]]:
    from distributed import as_completed

    threads = sum(client.nthreads().values()) or 1
    todo = iter(runs)
    pending: dict[Any, Run] = {}

    def submit(r: Run):
        fut = client.submit(work, job, r.run, r.params, pure=False)
        pending[fut] = r
        return fut

    queue = as_completed([submit(r) for r in itertools.islice(todo, 4 * threads)])
    try:
        for fut in queue:
            r = pending.pop(fut)
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker still gives a row
                row = _lost(r, exc, "dask task failed")
            fut.release()
            nxt = next(todo, None)
            if nxt is not None:
                queue.add(submit(nxt))
            yield row
    finally:
        if pending:
            client.cancel(list(pending))


# ----------------------------------------------------------------------------- the table


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


class Table:
    """The sweep's table on disk: rows appended (and flushed) as runs finish, then rewritten
    sorted by run id atomically at `finish`.

    For CSV the rows go straight into the output; for Parquet they go into
    `<output>.partial.csv` beside it, turned into Parquet (pandas + pyarrow) at the end. With
    `resume`, what is already there is read back: its columns and each run's parameters must
    match this sweep, and runs with status "ok" are not run again (failed ones are; the
    newest row of a run wins)."""

    def __init__(
        self,
        path: str | os.PathLike,
        columns: Sequence[str],
        runs: Sequence[Run],
        resume: bool = False,
    ):
        self.path = Path(path)
        self.columns = list(columns)
        suffix = self.path.suffix.lower()
        if suffix not in (".csv", ".parquet", ".pq"):
            raise UsageError(f"-o {path}: the table must be .csv or .parquet")
        self.parquet = suffix != ".csv"
        if self.parquet:
            check_parquet()
        self.partial = (
            self.path.with_name(self.path.name + ".partial.csv") if self.parquet else self.path
        )
        # a FIFO or device (`-o /dev/stdout`, a pipe named t.csv) gets its rows as they come:
        # sorting at the end would rename a regular file over it (as root, over /dev/null)
        self.special = in_place(self.path)
        self.done: set[int] = set()
        if resume and self.special:
            raise UsageError(f"--resume: {path} is not a regular file, there is nothing to resume")
        if resume:
            self._resume({r.run: r.params for r in runs})
        else:
            self._start()

    def _start(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.fh = open(self.partial, "w", newline="", encoding="utf-8")  # noqa: SIM115
        except OSError as exc:
            raise UsageError(f"cannot write {self.partial}: {exc.strerror or exc}") from None
        self._write_line(self.columns)

    def _resume(self, plan_params: dict[int, dict[str, float]]) -> None:
        if self.parquet and not self.partial.exists() and self.path.exists():
            self._parquet_to_partial()
        if not self.partial.exists():
            self._start()
            return
        _drop_torn_tail(self.partial)
        with open(self.partial, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header != self.columns:
                raise UsageError(
                    f"--resume: {self.partial} has columns {header}, this sweep writes "
                    f"{self.columns}: not the same sweep (remove the file or drop --resume)"
                )
            status = self.columns.index("status")
            for rec in reader:
                if len(rec) != len(self.columns):
                    continue
                self._check_params(rec, plan_params)
                if rec[status] == "ok":
                    self.done.add(int(rec[0]))
        self.fh = open(self.partial, "a", newline="", encoding="utf-8")  # noqa: SIM115

    def _check_params(self, rec: list[str], plan_params: dict[int, dict[str, float]]) -> None:
        run = int(rec[0])
        want = plan_params.get(run)
        if want is None:
            raise UsageError(
                f"--resume: {self.partial} has run {run}, this sweep has runs 1..{len(plan_params)}"
            )
        for j, name in enumerate(want, start=1):
            got = float(rec[j])
            if not math.isclose(got, want[name], rel_tol=1e-12, abs_tol=1e-300):
                raise UsageError(
                    f"--resume: {self.partial} run {run} has {name}={got!r}, this sweep's run "
                    f"{run} has {name}={want[name]!r}: not the same sweep (same grid, sample, "
                    "--n and --seed?)"
                )

    def _parquet_to_partial(self) -> None:
        import pandas as pd

        df = pd.read_parquet(self.path)
        tmp = self.partial.with_name(self.partial.name + ".tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(list(df.columns))
            for rec in df.itertuples(index=False):
                w.writerow([_cell(None if pd.isna(v) else _py(v)) for v in rec])
        os.replace(tmp, self.partial)

    def _write_line(self, values: Sequence[Any]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([_cell(v) for v in values])
        self.fh.write(buf.getvalue())
        self.fh.flush()

    def append(self, row: Mapping[str, Any]) -> None:
        """Write one finished run (any order; flushed so a crash keeps it)."""
        self._write_line([row.get(c) for c in self.columns])

    def close(self) -> None:
        if not self.fh.closed:
            self.fh.close()

    def finish(self) -> Path:
        """Rewrite the table sorted by run id, one row per run (the newest), atomically."""
        self.close()
        if self.special:  # the rows went out in completion order: nothing to rewrite
            return self.path
        tmp = self.partial.with_name(self.partial.name + ".sorting")
        _sorted_copy(self.partial, tmp)
        if not self.parquet:
            os.replace(tmp, self.path)
            return self.path
        _csv_to_parquet(tmp, self.path, self.columns)
        os.remove(tmp)
        os.remove(self.partial)
        return self.path


def check_parquet() -> None:
    """Refuse Parquet output early, before any run, when pandas or pyarrow is missing."""
    try:
        import pandas  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        raise UsageError(
            "Parquet output needs pandas and pyarrow: pip install 'circsim[parquet]' "
            "(or write a .csv table)"
        ) from None


def _py(v: Any) -> Any:
    return v.item() if hasattr(v, "item") else v


def _drop_torn_tail(path: Path) -> None:
    """A run killed while writing can leave half a record: cut the file after its last
    newline, so the next appended row starts on a line of its own."""
    with open(path, "rb+") as fh:
        size = fh.seek(0, os.SEEK_END)
        if size == 0:
            return
        fh.seek(size - 1)
        if fh.read(1) == b"\n":
            return
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            keep = mm.rfind(b"\n") + 1
        fh.truncate(keep)


def _sorted_copy(src: Path, dst: Path) -> None:
    """Header, then the newest record of each run id in id order. Records are single lines
    (error messages are flattened), so only ids and offsets are held in memory."""
    import numpy as np

    with open(src, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        head_end = mm.find(b"\n") + 1
        ids, starts, ends = [], [], []
        pos = head_end
        size = len(mm)
        while pos < size:
            end = mm.find(b"\n", pos)
            end = size if end < 0 else end + 1
            comma = mm.find(b",", pos, end)
            if comma > pos:
                ids.append(int(mm[pos:comma]))
                starts.append(pos)
                ends.append(end)
            pos = end
        ids_a = np.asarray(ids, dtype=np.int64)
        order = np.lexsort((np.arange(len(ids_a)), ids_a))  # by id, then by position
        last = np.ones(len(order), dtype=bool)
        last[:-1] = ids_a[order][1:] != ids_a[order][:-1]
        with open(dst, "wb") as out:
            out.write(mm[:head_end])
            for k in order[last]:
                line = mm[starts[k] : ends[k]]
                out.write(line if line.endswith(b"\n") else line + b"\n")
            out.flush()
            os.fsync(out.fileno())


def _csv_to_parquet(src: Path, dst: Path, columns: Sequence[str]) -> None:
    import pandas as pd

    text_cols = {"status": "string", "error": "string"}
    df = pd.read_csv(
        src,
        dtype=text_cols,
        keep_default_na=False,
        na_values={c: [""] for c in columns if c not in text_cols},
    )
    df["error"] = df["error"].replace("", pd.NA)
    for c in ("run", "steps", "beats_analyzed"):
        if c in df.columns:
            df[c] = df[c].astype("Int64")
    tmp = dst.with_name(dst.name + ".tmp")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, dst)


# ----------------------------------------------------------------------------- the sweep


@dataclass
class Summary:
    """What a sweep did: runs in the plan, skipped (already ok), ok and failed this time."""

    planned: int
    skipped: int
    ok: int = 0
    failed: int = 0
    path: Path | None = None
    wall_time_s: float = 0.0


def sweep(
    job: Job,
    runs: Sequence[Run],
    output: str | os.PathLike,
    workers: int = 1,
    client: Any = None,
    resume: bool = False,
    on_row: Callable[[dict[str, Any], Summary], None] | None = None,
) -> Summary:
    """Run `runs` (skipping, with `resume`, those already ok in `output`), append each row to
    the table as it finishes, and rewrite it sorted at the end — also when interrupted, so
    what finished is kept in order."""
    t0 = time.perf_counter()
    names = list(runs[0].params) if runs else []
    table = Table(output, job.columns(names), runs, resume)
    todo = [r for r in runs if r.run not in table.done]
    summary = Summary(planned=len(runs), skipped=len(runs) - len(todo))
    try:
        for row in execute(job, todo, workers, client):
            table.append(row)
            if row["status"] == "ok":
                summary.ok += 1
            else:
                summary.failed += 1
            if on_row is not None:
                on_row(row, summary)
    finally:
        summary.path = table.finish()
        summary.wall_time_s = time.perf_counter() - t0
    return summary
