"""Parameter sweeps over scenario start values, executed with Dask (or serially, in-process).

A sweep runs one scenario (or several: ``scenario`` may itself be a swept parameter) at many
*points*; a point is ``{"instance.variable": value, ...}`` applied over the scenario's start
values. Points come from a cartesian grid (:func:`parse_grid`, :func:`grid_points`), a CSV of
rows (:func:`read_points_csv`) or explicit ``--point`` strings (:func:`parse_point`).

Execution (:func:`run_sweep`):

* Every parameter name is validated against the FMUs' model descriptions before any run starts
  (:func:`validate_points`); an unknown or non-settable name fails naming the parameter.
* Runs go to an executor: :class:`DaskExecutor` (a ``dask.distributed.LocalCluster`` of worker
  processes with one thread each, or an existing cluster by scheduler address) or
  :class:`SerialExecutor` (in-process, for tests and debugging).
* Each worker process (each worker thread, with several threads) keeps one :class:`Master` per
  FMU set in a cache: the FMUs are extracted and instantiated once per worker and reused by every
  run there. ``Master.run(start_values=...)`` resets the instances (pythonfmu's ``fmi2Reset``
  re-runs the model's ``__init__``, restoring its defaults) and applies the scenario's and the
  point's start values on every run, so no parameter leaks from one run into the next. For an
  external cluster the FMU files are shipped to the workers (scattered once, written to a
  temporary folder per worker process), so the workers need the project installed but not the
  client's file system.
* Finished rows are appended to the output CSV as they arrive, so an interrupted sweep
  (Ctrl-C) keeps them; rerunning the same sweep with the same output resumes: rows whose key
  (scenario, stop time, coupling and parameter values) is already in the table are skipped.
* The table is tidy: one row per run with the scenario, stop time, coupling, every parameter,
  every scalar metric of :meth:`tdpa.metrics.RunMetrics.scalars`, ``error`` (empty unless the
  run failed), ``run_s`` (wall time of the run) and ``worker``. When the sweep ends it is
  rewritten in point order, and also written as Parquet when ``pyarrow`` is installed.
* :func:`heat_maps` draws bounces, PC onset, free-motion PC dissipation and settled over two
  swept axes with :func:`tdpa.plots.heat_map`.
"""
from __future__ import annotations

import atexit
import contextlib
import csv
import hashlib
import itertools
import logging
import math
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from .experiments import FMU_FILES, closed_loop_system, fmu_files, x_wall_of
from .master import CoSimulationError, FmuSpec, Master, System, SystemDefinitionError, connect
from .metrics import RunMetrics, run_metrics
from .scenarios import CONNECTIONS, ORDER, SCENARIOS, Scenario, get_scenario, parse_value

__all__ = [
    "METRIC_COLUMNS",
    "RECORD",
    "HEAT_MAP_METRICS",
    "SweepDefinitionError",
    "parse_grid",
    "parse_axis_values",
    "grid_points",
    "parse_point",
    "read_points_csv",
    "validate_points",
    "row_key",
    "SerialExecutor",
    "DaskExecutor",
    "make_executor",
    "SweepResult",
    "run_sweep",
    "read_table",
    "heat_maps",
    "run_job",
]

METRIC_COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(RunMetrics) if f.name != "po_end_of_episode_J")
# what run_metrics reads; recording only these keeps a sweep run cheap (the metrics are the same)
RECORD: tuple[str, ...] = (
    "plant.in_contact", "plant.f_ve", "plant.f_applied", "plant.x_true",
    "controller.f_pc", "controller.E_obs", "controller.E_pc", "controller.reset_count",
)
KEY_COLUMNS = ("scenario", "stop_time_s", "coupling")
TRAILING_COLUMNS = ("error", "run_s", "worker")
STRING_COLUMNS = {"scenario", "coupling", "error", "worker"}
SCENARIO_PARAM = "scenario"

# metric -> (file suffix, title, colour-bar label, scale, cell format)
HEAT_MAP_METRICS: dict[str, tuple[str, str, str, float, str]] = {
    "bounces": ("bounces", "bounces (contact episodes)", "bounces", 1.0, "{:.0f}"),
    "pc_onset_s": ("pc_onset", "PC onset in contact", "PC onset [ms]", 1e3, "{:.0f}"),
    "free_motion_pc_energy_J": ("free_motion_pc", "energy the PC dissipated in free motion",
                                "free-motion PC dissipation [mJ]", 1e3, "{:.2f}"),
    "settled": ("settled", "contact settled (1) or not (0)", "settled", 1.0, "{:.0f}"),
}


class SweepDefinitionError(ValueError):
    """The sweep is ill-defined (a parameter name, value, grid or output table); raised before
    any run starts."""


# --------------------------------------------------------------------------------------------
# Points
# --------------------------------------------------------------------------------------------


def parse_axis_values(name: str, text: str) -> list:
    """Values of one axis: ``"1e-5,1e-3,0.2"``, ``"lin:0.15:0.25:11"`` (11 evenly spaced values)
    or ``"log:2e-5:20:7"`` (7 log-spaced values); ``scenario`` axes take scenario names."""
    text = text.strip()
    if name == SCENARIO_PARAM:
        values = [v.strip() for v in text.split(",") if v.strip()]
        for v in values:
            if v not in SCENARIOS:
                raise SweepDefinitionError(f"--grid scenario={text}: unknown scenario {v!r}; known: "
                                           f"{', '.join(SCENARIOS)}")
        return values
    low = text.lower()
    if low.startswith(("lin:", "log:")):
        parts = low.split(":")
        if len(parts) != 4:
            raise SweepDefinitionError(f"--grid {name}={text}: expected {parts[0]}:START:STOP:COUNT")
        try:
            a, b, n = float(parts[1]), float(parts[2]), int(parts[3])
        except ValueError:
            raise SweepDefinitionError(f"--grid {name}={text}: expected {parts[0]}:START:STOP:COUNT "
                                       "with numbers and an integer count") from None
        if n < 1:
            raise SweepDefinitionError(f"--grid {name}={text}: COUNT must be >= 1")
        if parts[0] == "log":
            if a <= 0 or b <= 0:
                raise SweepDefinitionError(f"--grid {name}={text}: log spacing needs positive bounds")
            return [float(v) for v in np.geomspace(a, b, n)]
        return [float(v) for v in np.linspace(a, b, n)]
    try:
        return [parse_value(v) for v in text.split(",") if v.strip()]
    except ValueError as e:
        raise SweepDefinitionError(f"--grid {name}={text}: {e}") from None


def _check_name(name: str, where: str) -> str:
    name = name.strip()
    if name == SCENARIO_PARAM:
        return name
    inst, sep, var = name.partition(".")
    if not sep or not inst or not var or "." in var:
        raise SweepDefinitionError(f"{where}: parameter {name!r} must be instance.variable (e.g. "
                                   "controller.eps or plant.k_wall) or 'scenario'")
    return name


def parse_grid(items: Iterable[str]) -> dict[str, list]:
    """``["controller.eps=1e-5,1e-3", "controller.tau=0.001,0.01"]`` -> ``{name: [values]}``
    (axis order kept: the first axis varies slowest in :func:`grid_points`)."""
    axes: dict[str, list] = {}
    for item in items or ():
        if "=" not in item:
            raise SweepDefinitionError(f"--grid {item!r}: expected instance.variable=v1,v2,...")
        name, text = item.split("=", 1)
        name = _check_name(name, f"--grid {item!r}")
        if name in axes:
            raise SweepDefinitionError(f"--grid: axis {name!r} is given twice")
        values = parse_axis_values(name, text)
        if not values:
            raise SweepDefinitionError(f"--grid {item!r}: no values")
        if len(set(map(_canon, values))) != len(values):
            raise SweepDefinitionError(f"--grid {item!r}: repeated values")
        axes[name] = values
    return axes


def grid_points(axes: Mapping[str, Sequence]) -> list[dict]:
    """The cartesian product of the axes, the first axis varying slowest."""
    names = list(axes)
    return [dict(zip(names, combo)) for combo in itertools.product(*(axes[n] for n in names))]


def parse_point(text: str) -> dict:
    """``"controller.eps=0.1,controller.tau=0.01"`` -> ``{"controller.eps": 0.1, ...}``."""
    point = {}
    for part in text.replace(";", ",").split(","):
        part = part.strip()
        if not part:
            continue
        if "=" not in part:
            raise SweepDefinitionError(f"--point {text!r}: {part!r} is not instance.variable=value")
        name, value = part.split("=", 1)
        name = _check_name(name, f"--point {text!r}")
        if name in point:
            raise SweepDefinitionError(f"--point {text!r}: {name!r} is given twice")
        try:
            point[name] = value.strip() if name == SCENARIO_PARAM else parse_value(value)
        except ValueError as e:
            raise SweepDefinitionError(f"--point {text!r}: {e}") from None
    if not point:
        raise SweepDefinitionError(f"--point {text!r}: no parameters")
    return point


def read_points_csv(path: Path | str) -> list[dict]:
    """Points from a CSV file: a header of parameter names (``instance.variable`` or
    ``scenario``), one point a row."""
    path = Path(path)
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise SweepDefinitionError(f"--list {path}: the file is empty") from None
        names = [_check_name(h, f"--list {path}") for h in header]
        if len(set(names)) != len(names):
            raise SweepDefinitionError(f"--list {path}: repeated column names in {header}")
        points = []
        for lineno, row in enumerate(reader, start=2):
            if not any(c.strip() for c in row):
                continue
            if len(row) != len(names):
                raise SweepDefinitionError(f"--list {path}, line {lineno}: {len(row)} values for "
                                           f"{len(names)} columns")
            try:
                points.append({n: (c.strip() if n == SCENARIO_PARAM else parse_value(c))
                               for n, c in zip(names, row)})
            except ValueError as e:
                raise SweepDefinitionError(f"--list {path}, line {lineno}: {e}") from None
    if not points:
        raise SweepDefinitionError(f"--list {path}: no rows")
    return points


def _canon(value):
    """The value as it keys a row: bools stay bools, numbers become floats, strings stay."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, str):
        return value
    return float(value)


def _param_names(points: Sequence[Mapping]) -> list[str]:
    names: list[str] = []
    for p in points:
        for n in p:
            if n != SCENARIO_PARAM and n not in names:
                names.append(n)
    return names


def row_key(scenario: str, stop_time_s: float, coupling: str, params: Mapping, param_names: Sequence[str]) -> tuple:
    """The resume key of a row: scenario, stop time, coupling and every parameter value."""
    return (scenario, float(stop_time_s), coupling, tuple(
        None if params.get(n) is None else _canon(params[n]) for n in param_names))


@dataclass(frozen=True)
class _Run:
    """One planned run (client side)."""

    index: int
    scenario: Scenario
    params: dict  # the point without "scenario"
    start_values: dict
    key: tuple


def _resolve_scenario(base: Scenario | str | None, point: Mapping, stop_time, coupling) -> Scenario:
    name = point.get(SCENARIO_PARAM)
    if name is not None:
        sc = get_scenario(name)
    elif base is None:
        raise SweepDefinitionError("no scenario given (pass one, or sweep 'scenario')")
    else:
        sc = get_scenario(base) if isinstance(base, str) else base
    changes = {}
    if stop_time is not None:
        changes["stop_time_s"] = float(stop_time)
    if coupling is not None:
        changes["coupling"] = coupling
    return sc.with_values({}, **changes) if changes else sc


def validate_points(points: Sequence[Mapping], *, models_dir: Path | str = "models",
                    scenario: Scenario | str | None = None, controller: str = "python") -> list[str]:
    """Check every parameter of every point against the FMUs' model descriptions (no FMU is
    instantiated). Returns the parameter names (without ``scenario``) in first-seen order.

    Raises:
        SweepDefinitionError: naming the first bad parameter (unknown instance or variable, not
            settable, driven by a connection, or a value of the wrong type) and the point.
    """
    if not points:
        raise SweepDefinitionError("the sweep has no points")
    names = _param_names(points)
    sample: dict[str, Any] = {}
    for p in points:
        for n, v in p.items():
            if n == SCENARIO_PARAM:
                if v not in SCENARIOS:
                    raise SweepDefinitionError(f"point {dict(p)}: unknown scenario {v!r}; known: "
                                               f"{', '.join(SCENARIOS)}")
                continue
            sample.setdefault(n, v)
    for n in names:
        inst = n.partition(".")[0]
        if inst not in FMU_FILES:
            raise SweepDefinitionError(f"parameter {n!r}: unknown instance {inst!r}; the instances are "
                                       f"{', '.join(FMU_FILES)}")
    try:
        master = Master(closed_loop_system(models_dir, sample, controller=controller))
    except SystemDefinitionError as e:
        raise SweepDefinitionError(f"invalid sweep parameter: {e}") from None
    try:
        variables = {inst: {v.name: v for v in master.model_description(inst).modelVariables}
                     for inst in master.instance_names}
    finally:
        master.close()
    for i, p in enumerate(points):
        for n, v in p.items():
            if n == SCENARIO_PARAM:
                continue
            inst, _, var = n.partition(".")
            kind = variables[inst][var].type
            ok = True
            if kind == "Real":
                ok = isinstance(v, (int, float, np.number)) and not isinstance(v, (bool, np.bool_)) \
                    and math.isfinite(float(v))
            elif kind in ("Integer", "Enumeration"):
                ok = isinstance(v, (int, float, np.number)) and not isinstance(v, (bool, np.bool_)) \
                    and float(v).is_integer()
            elif kind == "Boolean":
                ok = isinstance(v, (bool, np.bool_)) or (isinstance(v, (int, float)) and v in (0, 1))
            if not ok:
                raise SweepDefinitionError(f"parameter {n!r} in point {i + 1} ({dict(p)}): {v!r} is not a "
                                           f"valid {kind} value")
    return names


# --------------------------------------------------------------------------------------------
# Worker side
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    """What a worker needs for one run (picklable).

    fmus: ``((instance, path, digest), ...)`` in system order; ``digest`` identifies the file's
    content (the worker's cache key); with shipped FMUs the path is the client's and the worker
    uses the bytes shipped under ``digest`` instead.
    """

    index: int
    start_values: dict
    stop_time: float
    step_size: float
    coupling: str
    fmus: tuple


_LOCAL = threading.local()  # per worker thread: {fmu key: Master}
_SHIPPED_DIRS: dict[str, str] = {}  # digest -> folder holding the shipped FMU (per process)
_SHIPPED_LOCK = threading.Lock()


def _shipped_path(digest: str, filename: str, blob: bytes) -> str:
    with _SHIPPED_LOCK:
        folder = _SHIPPED_DIRS.get(digest)
        if folder is None or not os.path.isdir(folder):
            folder = tempfile.mkdtemp(prefix=f"tdpa-sweep-{digest[:12]}-")
            path = os.path.join(folder, filename)
            with open(path, "wb") as fh:
                fh.write(blob)
            _SHIPPED_DIRS[digest] = folder
        return os.path.join(folder, filename)


@atexit.register
def _remove_shipped() -> None:
    for folder in _SHIPPED_DIRS.values():
        shutil.rmtree(folder, ignore_errors=True)
    _SHIPPED_DIRS.clear()


def _worker_master(fmus: tuple, blobs: Mapping[str, bytes] | None) -> tuple[Master, bool]:
    """The cached Master of this worker thread for the FMU set (created on first use)."""
    cache = getattr(_LOCAL, "masters", None)
    if cache is None:
        cache = _LOCAL.masters = {}
    key = tuple((inst, digest) for inst, _path, digest in fmus)
    master = cache.get(key)
    if master is not None and not master.closed:
        return master, False
    paths = {}
    for inst, path, digest in fmus:
        if blobs is not None:
            path = _shipped_path(digest, os.path.basename(path), blobs[digest])
        paths[inst] = path
    system = System(fmus=[FmuSpec(paths[name], name) for name in ORDER],
                    connections=[connect(c) for c in CONNECTIONS])
    master = Master(system)
    master.setup()  # extract and instantiate now, once per worker
    cache[key] = master
    return master, True


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_job(job: Job, blobs: Mapping[str, bytes] | None = None) -> dict:
    """Run one point on this worker's cached Master; returns ``{"index", "metrics", "error",
    "run_s", "worker", "fresh"}`` (``fresh``: the Master was created for this run). Simulation
    failures (a bad parameter value an FMU rejects, a failed FMI call) are returned as
    ``error``; anything else propagates."""
    t0 = time.perf_counter()
    master, fresh = _worker_master(job.fmus, blobs)
    out = {"index": job.index, "metrics": None, "error": None, "worker": _worker_name(), "fresh": fresh}
    try:
        result = master.run(stop_time=job.stop_time, step_size=job.step_size, coupling=job.coupling,
                            order=list(ORDER), record=list(RECORD), start_values=job.start_values)
        out["metrics"] = run_metrics(result, x_wall_m=x_wall_of(job.start_values)).scalars()
    except (CoSimulationError, SystemDefinitionError) as e:
        out["error"] = f"{type(e).__name__}: {e}".replace("\n", " ")
    finally:
        if master.closed:  # a failed run closes the master: the next run creates a new one
            _LOCAL.masters.pop(tuple((i, d) for i, _p, d in job.fmus), None)
    out["run_s"] = time.perf_counter() - t0
    return out


def _fmu_set(models_dir: Path | str, controller: str = "python") -> tuple:
    """``((instance, absolute path, content digest), ...)`` of the closed loop's FMUs."""
    out = []
    for name in ORDER:
        path = os.path.abspath(os.path.join(os.fspath(models_dir), fmu_files(controller)[name]))
        with open(path, "rb") as fh:
            digest = hashlib.sha256(fh.read()).hexdigest()
        out.append((name, path, digest))
    return tuple(out)


# --------------------------------------------------------------------------------------------
# Executors
# --------------------------------------------------------------------------------------------


class SerialExecutor:
    """Runs every job in this process, one after the other (``--workers 0``)."""

    kind = "serial"
    n_workers = 1

    def __init__(self, runner: Callable[[Job, Any], dict] | None = None):
        self._runner = runner or run_job

    def describe(self) -> str:
        return "serially in this process"

    def map_unordered(self, jobs: Sequence[Job], fmus: tuple) -> Iterator[dict]:
        for job in jobs:
            yield self._runner(job, None)

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@contextlib.contextmanager
def _sigint_ignored():
    """Ignore SIGINT while worker processes are spawned, so a Ctrl-C (sent to the whole
    foreground process group) reaches only this process, which then stops the sweep cleanly.
    Spawned interpreters inherit the ignored disposition and keep it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class DaskExecutor:
    """Runs jobs on Dask: a ``LocalCluster`` of ``workers`` processes (one thread each) started
    and closed by this executor, or an existing cluster at ``scheduler`` (``tcp://HOST:8786``).

    ship_fmus: send the FMU files to the workers (default: only for an external scheduler,
    whose workers may not see this machine's files).
    """

    kind = "dask"

    def __init__(self, workers: int | None = None, scheduler: str | None = None, *,
                 ship_fmus: bool | None = None, start_timeout: float = 60.0):
        from dask.distributed import Client, LocalCluster

        self._cluster = None
        self.scheduler = scheduler
        self.ship_fmus = (scheduler is not None) if ship_fmus is None else bool(ship_fmus)
        self._blob_futures: dict[tuple, Any] = {}
        if scheduler is not None:
            try:
                self.client = Client(scheduler, timeout=min(start_timeout, 20.0))
            except (OSError, TimeoutError, ValueError) as e:
                raise SweepDefinitionError(f"cannot connect to the Dask scheduler at {scheduler!r}: "
                                           f"{type(e).__name__}: {e}") from e
        else:
            n = workers if workers is not None else (os.cpu_count() or 1)
            if n < 1:
                raise ValueError("a Dask LocalCluster needs at least one worker (use SerialExecutor "
                                 "for --workers 0)")
            with _sigint_ignored():
                # loopback only; the scheduler's HTTP server (it runs even without a dashboard)
                # on a free port, so a cluster already on :8787 neither clashes nor warns
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                             host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                             silence_logs=logging.ERROR)
            try:
                self.client = Client(self._cluster, timeout=start_timeout)
                self.client.wait_for_workers(n, timeout=start_timeout)
            except BaseException:
                self._cluster.close()
                raise
        self.n_workers = max(1, len(self.client.scheduler_info(n_workers=-1).get("workers", {}))) \
            if scheduler is not None else n

    def describe(self) -> str:
        if self.scheduler is not None:
            return f"on the Dask cluster at {self.scheduler} ({self.n_workers} workers)"
        return f"on {self.n_workers} local Dask worker process{'es' if self.n_workers != 1 else ''}"

    def _blobs(self, fmus: tuple):
        if not self.ship_fmus:
            return None
        key = tuple(d for _i, _p, d in fmus)
        fut = self._blob_futures.get(key)
        if fut is None:
            blobs = {}
            for _inst, path, digest in fmus:
                with open(path, "rb") as fh:
                    blobs[digest] = fh.read()
            fut = self.client.scatter([blobs], broadcast=True)[0]
            self._blob_futures[key] = fut
        return fut

    def map_unordered(self, jobs: Sequence[Job], fmus: tuple) -> Iterator[dict]:
        from dask.distributed import as_completed

        blobs = self._blobs(fmus)
        futures = [self.client.submit(run_job, job, blobs, pure=False, key=f"tdpa-sweep-run-{job.index}-"
                                      f"{os.getpid()}-{time.monotonic_ns()}") for job in jobs]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                self.client.cancel(pending)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def dask_available() -> bool:
    try:
        import dask.distributed  # noqa: F401
    except Exception:
        return False
    return True


def make_executor(workers: int | None = None, scheduler: str | None = None):
    """``workers == 0``: :class:`SerialExecutor`; else a :class:`DaskExecutor` (local processes,
    or the cluster at ``scheduler``)."""
    if scheduler is None and workers == 0:
        return SerialExecutor()
    if not dask_available():
        raise SweepDefinitionError("dask[distributed] is not installed: pip install 'dask[distributed]' "
                                   "(or run serially with --workers 0)")
    return DaskExecutor(workers=workers, scheduler=scheduler)


# --------------------------------------------------------------------------------------------
# Table
# --------------------------------------------------------------------------------------------


def _columns(param_names: Sequence[str]) -> list[str]:
    return [*KEY_COLUMNS, *param_names, *METRIC_COLUMNS, *TRAILING_COLUMNS]


def _format_cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _parse_cell(column: str, text: str):
    if text == "":
        return None
    if column in STRING_COLUMNS:
        return text
    try:
        return parse_value(text)
    except ValueError:
        return text


def read_table(path: Path | str) -> tuple[list[str], list[dict]]:
    """``(columns, rows)`` of a sweep CSV, cells parsed back (empty -> None, true/false -> bool,
    numbers -> int/float)."""
    with Path(path).open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            return [], []
        rows = []
        for row in reader:
            if len(row) != len(header):  # a line cut by a hard kill: ignore it
                continue
            rows.append({c: _parse_cell(c, v) for c, v in zip(header, row)})
    return header, rows


def _table_key(row: Mapping, param_names: Sequence[str]) -> tuple:
    return row_key(row["scenario"], row["stop_time_s"], row["coupling"], row, param_names)


def _write_table(path: Path, columns: Sequence[str], rows: Iterable[Mapping]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([_format_cell(r.get(c)) for c in columns])
    os.replace(tmp, path)


def _write_parquet(path: Path, columns: Sequence[str], rows: Sequence[Mapping]) -> Path | None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows])
    out = path.with_suffix(".parquet")
    pq.write_table(table, out)
    return out


# --------------------------------------------------------------------------------------------
# Progress
# --------------------------------------------------------------------------------------------


class Progress:
    """A plain-text progress bar on stderr: runs done / total, elapsed and estimated time left.
    On a terminal it redraws one line; otherwise it prints a line about every 10 %."""

    def __init__(self, total: int, done: int, label: str, stream=None, width: int = 30):
        self.total, self.done, self.label, self.width = total, done, label, width
        self.stream = stream if stream is not None else sys.stderr
        self.start_done = done
        self.t0 = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_decile = -1
        self.update(0)

    def _line(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        elapsed = time.perf_counter() - self.t0
        ran = self.done - self.start_done
        left = "?" if ran == 0 else f"{elapsed / ran * (self.total - self.done):.0f} s"
        return (f"{self.label} [{'#' * fill}{'.' * (self.width - fill)}] {self.done}/{self.total} runs, "
                f"{elapsed:.0f} s elapsed, ~{left} left")

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.tty:
            self.stream.write("\r" + self._line())
            self.stream.flush()
        else:
            decile = int(10 * self.done / self.total) if self.total else 10
            if decile != self._last_decile:
                self._last_decile = decile
                self.stream.write(self._line() + "\n")
                self.stream.flush()

    def close(self, note: str = "") -> None:
        if self.tty:
            self.stream.write("\r" + self._line() + (f"  {note}" if note else "") + "\n")
        elif note:
            self.stream.write(f"{self.label}: {note}\n")
        self.stream.flush()


# --------------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------------


@dataclass
class SweepResult:
    """The outcome of :func:`run_sweep`.

    rows: the sweep's rows in point order (finished ones; a row of a failed run has ``error``).
    param_names: the parameter columns. axes: ``{name: distinct values}`` of each parameter.
    ran / skipped / failed: runs executed now, rows found done in the table, runs with an error.
    interrupted: the sweep was stopped (Ctrl-C) before every run finished.
    fresh_masters: per worker, how many Masters (FMU extractions + instantiations) it created.
    """

    rows: list[dict]
    table_path: Path
    parquet_path: Path | None
    param_names: list[str]
    axes: dict[str, list]
    total: int
    ran: int
    skipped: int
    failed: int
    interrupted: bool
    wall_s: float
    executor: str
    fresh_masters: dict[str, int] = field(default_factory=dict)
    runs_per_worker: dict[str, int] = field(default_factory=dict)

    def metric(self, name: str) -> list:
        return [r.get(name) for r in self.rows]


def _axes_of(points: Sequence[Mapping]) -> dict[str, list]:
    axes: dict[str, list] = {}
    for p in points:
        for n, v in p.items():
            vals = axes.setdefault(n, [])
            if not any(_canon(v) == _canon(u) and type(_canon(v)) is type(_canon(u)) for u in vals):
                vals.append(v)
    return axes


def run_sweep(points: Sequence[Mapping], *, out: Path | str, scenario: Scenario | str | None = None,
              models_dir: Path | str = "models", executor=None, workers: int | None = None,
              scheduler: str | None = None, stop_time: float | None = None, coupling: str | None = None,
              resume: bool = True, retry_failed: bool = False, progress: bool = True,
              label: str | None = None, controller: str = "python") -> SweepResult:
    """Run ``scenario`` at every point and write the tidy table ``out`` (CSV).

    Args:
        points: ``[{"controller.eps": 0.2, "controller.tau": 0.01}, ...]``; a point may name its
            own ``"scenario"``.
        out: the CSV table; with ``resume`` its finished rows are kept and not run again.
        scenario: the scenario (name or :class:`Scenario`) for points without ``"scenario"``.
        models_dir: folder of the built FMUs.
        executor: a :class:`SerialExecutor` / :class:`DaskExecutor` to use (kept open); None:
            :func:`make_executor(workers, scheduler) <make_executor>` (closed at the end).
        workers: local Dask worker processes (None: one per core, at most one per run; 0: serial).
        scheduler: address of an existing Dask scheduler instead of local workers.
        stop_time / coupling: override the scenario's.
        resume: skip points already in ``out`` (False: start a new table).
        retry_failed: also rerun points whose row has an ``error``.
        progress: draw the progress bar on stderr.
        controller: the controller FMU, "python" or "native" (:func:`tdpa.experiments.fmu_files`).

    Raises:
        SweepDefinitionError before any run for a bad parameter, point or table; the exception
        of a run that failed outside the simulation (the finished rows are kept). A Ctrl-C stops
        the sweep, keeps the finished rows and returns with ``interrupted=True``.
    """
    t_start = time.perf_counter()
    points = [dict(p) for p in points]
    param_names = validate_points(points, models_dir=models_dir, scenario=scenario, controller=controller)
    runs: list[_Run] = []
    seen: set[tuple] = set()
    for i, p in enumerate(points):
        sc = _resolve_scenario(scenario, p, stop_time, coupling)
        params = {n: v for n, v in p.items() if n != SCENARIO_PARAM}
        key = row_key(sc.name, sc.stop_time_s, sc.coupling, params, param_names)
        if key in seen:
            raise SweepDefinitionError(f"point {i + 1} ({p}) is given twice")
        seen.add(key)
        runs.append(_Run(i, sc, params, {**sc.start_values, **params}, key))
    columns = _columns(param_names)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)

    # the table so far
    existing: dict[tuple, dict] = {}
    if out.exists() and not resume:
        out.unlink()
    if out.exists():
        header, old_rows = read_table(out)
        if header and header != columns:
            raise SweepDefinitionError(
                f"{out} holds a table with other columns ({', '.join(header)}); this sweep writes "
                f"({', '.join(columns)}): choose another output or delete the file")
        for r in old_rows:
            existing[_table_key(r, param_names)] = r
    todo = [r for r in runs if r.key not in existing
            or (retry_failed and existing[r.key].get("error"))]
    skipped = len(runs) - len(todo)

    fmus = _fmu_set(models_dir, controller)
    finished: dict[tuple, dict] = {}
    fresh: dict[str, int] = {}
    per_worker: dict[str, int] = {}
    interrupted = False
    own_executor = executor is None and bool(todo)
    desc = "nothing to run"
    bar = None
    write_header = not out.exists() or out.stat().st_size == 0
    try:
        if own_executor:
            n = workers
            if n is None and scheduler is None:
                n = max(1, min(os.cpu_count() or 1, len(todo)))
            executor = make_executor(n, scheduler)
        if todo:
            desc = executor.describe()
            jobs = [Job(r.index, r.start_values, r.scenario.stop_time_s, r.scenario.step_size_s,
                        r.scenario.coupling, fmus) for r in todo]
            by_index = {r.index: r for r in todo}
            if progress:
                bar = Progress(len(runs), skipped, label or f"sweep {out.name}")
            with out.open("a", newline="") as fh:
                writer = csv.writer(fh)
                if write_header:
                    writer.writerow(columns)
                    fh.flush()
                try:
                    for res in executor.map_unordered(jobs, fmus):
                        r = by_index[res["index"]]
                        row = dict.fromkeys(columns)
                        row.update({"scenario": r.scenario.name, "stop_time_s": r.scenario.stop_time_s,
                                    "coupling": r.scenario.coupling, **r.params,
                                    **(res["metrics"] or {}), "error": res["error"],
                                    "run_s": round(res["run_s"], 4), "worker": res["worker"]})
                        writer.writerow([_format_cell(row.get(c)) for c in columns])
                        fh.flush()
                        finished[r.key] = row
                        per_worker[res["worker"]] = per_worker.get(res["worker"], 0) + 1
                        if res.get("fresh"):
                            fresh[res["worker"]] = fresh.get(res["worker"], 0) + 1
                        if bar:
                            bar.update()
                except KeyboardInterrupt:
                    interrupted = True
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar:
            bar.close("interrupted: finished rows kept; rerun the same command to resume"
                      if interrupted else "")
        if own_executor and executor is not None:
            executor.close()
        # rewrite the table: this sweep's rows in point order, then other rows already there
        merged = dict(existing)
        merged.update(finished)
        ordered = [merged[r.key] for r in runs if r.key in merged]
        keys = {r.key for r in runs}
        ordered += [row for k, row in merged.items() if k not in keys]
        if ordered or out.exists():
            _write_table(out, columns, ordered)
    parquet = _write_parquet(out, columns, ordered) if ordered else None
    rows = [merged[r.key] for r in runs if r.key in merged]
    return SweepResult(
        rows=rows, table_path=out, parquet_path=parquet, param_names=param_names,
        axes=_axes_of(points), total=len(runs), ran=len(finished), skipped=skipped,
        failed=sum(1 for r in finished.values() if r.get("error")), interrupted=interrupted,
        wall_s=time.perf_counter() - t_start, executor=desc, fresh_masters=fresh,
        runs_per_worker=per_worker)


# --------------------------------------------------------------------------------------------
# Heat maps
# --------------------------------------------------------------------------------------------


def _is_log_axis(values: Sequence) -> bool:
    nums = [float(v) for v in values if not isinstance(v, (str, bool))]
    return len(nums) == len(values) and len(nums) > 2 and min(nums) > 0 and max(nums) / min(nums) >= 20


def _sorted_axis(values: Sequence) -> list:
    try:
        return sorted(values, key=float)
    except (TypeError, ValueError):
        return list(values)


def grid_values(rows: Sequence[Mapping], x: str, y: str, metric: str | Callable[[Mapping], float | None],
                x_values: Sequence, y_values: Sequence) -> np.ndarray:
    """``values[iy, ix]`` of a metric (a column name or a function of the row) over two axes;
    NaN where no row (or no value) exists."""
    vals = np.full((len(y_values), len(x_values)), np.nan)
    xi = {_canon(v): i for i, v in enumerate(x_values)}
    yi = {_canon(v): i for i, v in enumerate(y_values)}
    for r in rows:
        if r.get(x) is None or r.get(y) is None:
            continue
        ix, iy = xi.get(_canon(r[x])), yi.get(_canon(r[y]))
        if ix is None or iy is None:
            continue
        v = metric(r) if callable(metric) else r.get(metric)
        if v is not None and not (isinstance(v, str)):
            vals[iy, ix] = float(v)
    return vals


def _axis_label(name: str) -> str:
    units = {"controller.eps": "N", "controller.tau": "s", "plant.v_approach": "m/s", "plant.gap": "m",
             "plant.k_wall": "N/m", "plant.b_wall": "N.s/m", "plant.m_hand": "kg", "plant.k_hand": "N/m",
             "plant.b_hand": "N.s/m"}
    return f"{name} [{units[name]}]" if name in units else name


def heat_maps(rows: Sequence[Mapping], x: str, y: str, out_stem: Path | str, *,
              metrics: Sequence[str] = tuple(HEAT_MAP_METRICS), marks: Sequence[tuple[float, float, str]] = (),
              title: str = "") -> list[Path]:
    """Heat maps of ``metrics`` over parameters ``x`` and ``y`` (``<out_stem>-<metric>.png``).

    When other parameters vary too, one set of maps per combination of their values is drawn
    (their values in the file name). Rows with an error are shown as empty cells.
    """
    from .plots import heat_map

    out_stem = Path(out_stem)
    rows = [r for r in rows if not r.get("error")]
    if not rows:
        return []
    others = [c for c in rows[0] if c not in (x, y, *METRIC_COLUMNS, *TRAILING_COLUMNS, "stop_time_s", "coupling")
              and len({_canon(r[c]) if r.get(c) is not None else None for r in rows}) > 1]
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(tuple((c, r.get(c)) for c in others), []).append(r)
    written = []
    for combo, group in groups.items():
        xs = _sorted_axis(list(_axes_of([{x: r[x]} for r in group]).get(x, [])))
        ys = _sorted_axis(list(_axes_of([{y: r[y]} for r in group]).get(y, [])))
        suffix = "".join(f"_{c.replace('.', '-')}={v}" for c, v in combo)
        what = ", ".join(f"{c} = {v}" for c, v in combo)
        for m in metrics:
            stem, mtitle, cbar, scale, fmt = HEAT_MAP_METRICS[m]
            vals = grid_values(group, x, y, m, xs, ys) * scale
            head = f"{title}: " if title else ""
            written.append(heat_map(vals, xs, ys, out_stem.parent / f"{out_stem.name}{suffix}-{stem}.png",
                                    title=f"{head}{mtitle}" + (f" ({what})" if what else ""),
                                    x_label=_axis_label(x), y_label=_axis_label(y), colorbar_label=cbar,
                                    marks=marks, log_x=_is_log_axis(xs), log_y=_is_log_axis(ys), fmt=fmt))
    return written
