"""Parameter sweeps over scenario start values, executed with Dask (or serially, in-process).

A sweep runs one scenario (or several: ``scenario`` may itself be a swept parameter) at many
*points* (:mod:`tdpa.sweep.points`) on an executor (:mod:`tdpa.sweep.executors`) and writes a
tidy table (:mod:`tdpa.sweep.table`). This module is the facade: :func:`run_sweep`, its
:class:`SweepResult` and the :func:`heat_maps` over two swept axes.

* Every parameter name is validated against the FMUs' model descriptions before any run starts;
  an unknown or non-settable name fails naming the parameter.
* The loop is the scenario layer's (:func:`tdpa.experiments.loop_system` on
  :func:`tdpa.loop.loop_fmu_files`, or the ``fmu_files`` given): the sweep knows no
  connection.
* Finished rows are appended to the output CSV as they arrive, so an interrupted sweep (Ctrl-C)
  keeps them; rerunning the same sweep with the same output resumes: rows whose key (scenario,
  stop time, coupling and parameter values) is already in the table are skipped.
* The progress bar is tqdm's.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
from tdpa.loop import loop_fmu_files
from tdpa.scenarios import Scenario, get_scenario
from tdpa.sweep.executors import (
    DaskExecutor,
    Job,
    SerialExecutor,
    dask_available,
    fmu_set,
    make_executor,
    run_job,
)
from tdpa.sweep.points import (
    SCENARIO_PARAM,
    SweepDefinitionError,
    canon,
    check_points,
    grid_points,
    parse_axis_values,
    parse_grid,
    parse_point,
    read_points_csv,
    round_value,
    row_key,
    validate_points,
)
from tdpa.sweep.table import (
    METRIC_COLUMNS,
    TRAILING_COLUMNS,
    header_line,
    read_table,
    table_key,
    table_line,
    write_parquet,
    write_table,
)
from tdpa.sweep.table import columns as table_columns
from tqdm import tqdm

__all__ = [
    "METRIC_COLUMNS",
    "HEAT_MAP_METRICS",
    "SweepDefinitionError",
    "parse_grid",
    "parse_axis_values",
    "grid_points",
    "parse_point",
    "read_points_csv",
    "validate_points",
    "row_key",
    "Job",
    "SerialExecutor",
    "DaskExecutor",
    "make_executor",
    "dask_available",
    "SweepResult",
    "run_sweep",
    "read_table",
    "grid_values",
    "heat_maps",
    "run_job",
]

# metric -> (file suffix, title, colour-bar label, scale, cell format)
HEAT_MAP_METRICS: dict[str, tuple[str, str, str, float, str]] = {
    "bounces": ("bounces", "bounces (contact episodes)", "bounces", 1.0, "{:.0f}"),
    "pc_onset_s": ("pc_onset", "PC onset in contact", "PC onset [ms]", 1e3, "{:.0f}"),
    "free_motion_pc_energy_J": ("free_motion_pc", "energy the PC dissipated in free motion",
                                "free-motion PC dissipation [mJ]", 1e3, "{:.2f}"),
    "settled": ("settled", "contact settled (1) or not (0)", "settled", 1.0, "{:.0f}"),
}


@dataclass(frozen=True)
class _Run:
    """One planned run (client side)."""

    index: int
    scenario: Scenario
    params: dict  # the point without "scenario"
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


@dataclass
class SweepResult:
    """The outcome of :func:`run_sweep`.

    Attributes:
        rows: the sweep's rows in point order (finished ones; a failed run's row has ``error``).
        table_path: the CSV table.
        parquet_path: the Parquet copy (None without pyarrow).
        param_names: the parameter columns.
        units: ``{parameter: unit}`` from the model descriptions.
        axes: ``{name: distinct values}`` of each parameter.
        total: runs of the sweep.
        ran: runs executed now.
        skipped: rows found done in the table.
        failed: runs executed now that have an error.
        interrupted: the sweep was stopped (Ctrl-C) before every run finished.
        wall_s: wall time of the sweep.
        executor: where the runs ran (:meth:`describe` of the executor).
        fresh_masters: per worker, how many Masters (FMU extractions + instantiations) it made.
        runs_per_worker: per worker, how many runs it did.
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
    units: dict[str, str] = field(default_factory=dict)


def _axes_of(points: Sequence[Mapping]) -> dict[str, list]:
    axes: dict[str, list] = {}
    for p in points:
        for n, v in p.items():
            vals = axes.setdefault(n, [])
            if not any(canon(v) == canon(u) and type(canon(v)) is type(canon(u)) for u in vals):
                vals.append(v)
    return axes


def _table_path(out: Path | str, scenario: Scenario | str | None) -> Path:
    """``out``, or ``out/sweep-SCENARIO.csv`` when ``out`` is a folder (or ends with a slash)."""
    text = os.fspath(out)
    path = Path(text)
    if path.is_dir() or text.endswith(("/", os.sep)):
        name = scenario if isinstance(scenario, str) else getattr(scenario, "name", None)
        return path / (f"sweep-{name}.csv" if name else "sweep.csv")
    return path


def run_sweep(points: Sequence[Mapping], *, out: Path | str, scenario: Scenario | str | None = None,
              models_dir: Path | str = "models", executor=None, workers: int | None = None,
              scheduler: str | None = None, stop_time: float | None = None, coupling: str | None = None,
              resume: bool = True, retry_failed: bool = False, progress: bool = True,
              label: str | None = None, fmu_files: Mapping[str, Path | str] | None = None,
              controller: str = "python", plant: str = "python") -> SweepResult:
    """Run ``scenario`` at every point and write the tidy table ``out`` (CSV).

    Args:
        points: ``[{"controller.eps": 0.2, "controller.tau": 0.01}, ...]``; a point may name its
            own ``"scenario"``. Float values are rounded to 12 significant digits.
        out: the CSV table (a folder: ``out/sweep-SCENARIO.csv``); with ``resume`` its finished
            rows are kept and not run again.
        scenario: the scenario (name or :class:`Scenario`) for points without ``"scenario"``.
        models_dir: folder of the built FMUs.
        executor: a :class:`SerialExecutor` / :class:`DaskExecutor` to use (kept open); None:
            :func:`make_executor(workers, scheduler) <make_executor>` (closed at the end).
        workers: local Dask worker processes (None: one per core, at most one per run; 0: serial).
        scheduler: address of an existing Dask scheduler instead of local workers.
        stop_time: override the scenario's run length [s].
        coupling: override the scenario's coupling.
        resume: skip points already in ``out`` (False: start a new table).
        retry_failed: also rerun points whose row has an ``error``.
        progress: draw the progress bar (tqdm) on stderr.
        label: the progress bar's label.
        fmu_files: ``{instance: FMU file}`` of the loop (default:
            :func:`tdpa.loop.loop_fmu_files` of ``models_dir``, ``controller`` and ``plant``).
        controller: the controller FMU when ``fmu_files`` is not given, "python", "native" or "fmi3".
        plant: the plant FMU when ``fmu_files`` is not given, "python" or "native".

    Raises:
        SweepDefinitionError: before any run, for a bad parameter, point or table. The exception
            of a run that failed outside the simulation propagates (the finished rows are kept).
            A Ctrl-C stops the sweep, keeps the finished rows and returns with
            ``interrupted=True``.
    """
    t_start = time.perf_counter()
    points = [{n: round_value(v) for n, v in p.items()} for p in points]
    fmu_files = dict(loop_fmu_files(models_dir, controller, plant) if fmu_files is None else fmu_files)
    param_names, units = check_points(points, fmu_files=fmu_files)
    runs: list[_Run] = []
    seen: set[tuple] = set()
    for i, p in enumerate(points):
        sc = _resolve_scenario(scenario, p, stop_time, coupling)
        params = {n: v for n, v in p.items() if n != SCENARIO_PARAM}
        key = row_key(sc.name, sc.stop_time_s, sc.coupling, params, param_names)
        if key in seen:
            raise SweepDefinitionError(f"point {i + 1} ({p}) is given twice")
        seen.add(key)
        runs.append(_Run(i, sc, params, key))
    columns = table_columns(param_names)
    out = _table_path(out, scenario)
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
            existing[table_key(r, param_names)] = r
    todo = [r for r in runs if r.key not in existing
            or (retry_failed and existing[r.key].get("error"))]
    skipped = len(runs) - len(todo)

    fmus = fmu_set(fmu_files)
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
            jobs = [Job(r.index, r.scenario.with_values(r.params), fmus) for r in todo]
            by_index = {r.index: r for r in todo}
            bar = tqdm(total=len(runs), initial=skipped, desc=label or f"sweep {out.name}", unit="run",
                       disable=not progress, dynamic_ncols=True)
            with out.open("a", newline="") as fh:
                if write_header:
                    fh.write(header_line(columns))
                    fh.flush()
                try:
                    for res in executor.map_unordered(jobs, fmus):
                        r = by_index[res["index"]]
                        row = dict.fromkeys(columns)
                        row.update({"scenario": r.scenario.name, "stop_time_s": r.scenario.stop_time_s,
                                    "coupling": r.scenario.coupling, **r.params,
                                    **(res["metrics"] or {}), "error": res["error"],
                                    "run_s": round(res["run_s"], 4), "worker": res["worker"]})
                        fh.write(table_line(columns, row))
                        fh.flush()
                        finished[r.key] = row
                        per_worker[res["worker"]] = per_worker.get(res["worker"], 0) + 1
                        if res.get("fresh"):
                            fresh[res["worker"]] = fresh.get(res["worker"], 0) + 1
                        bar.update()
                except KeyboardInterrupt:
                    interrupted = True
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            if interrupted:
                bar.set_postfix_str("interrupted: finished rows kept; rerun the same command to resume")
            bar.close()
        if own_executor and executor is not None:
            executor.close()
        # rewrite the table: this sweep's rows in point order, then other rows already there
        merged = dict(existing)
        merged.update(finished)
        ordered = [merged[r.key] for r in runs if r.key in merged]
        keys = {r.key for r in runs}
        ordered += [row for k, row in merged.items() if k not in keys]
        if ordered or out.exists():
            write_table(out, columns, ordered)
    parquet = write_parquet(out, columns, ordered) if ordered else None
    rows = [merged[r.key] for r in runs if r.key in merged]
    return SweepResult(
        rows=rows, table_path=out, parquet_path=parquet, param_names=param_names,
        axes=_axes_of(points), total=len(runs), ran=len(finished), skipped=skipped,
        failed=sum(1 for r in finished.values() if r.get("error")), interrupted=interrupted,
        wall_s=time.perf_counter() - t_start, executor=desc, fresh_masters=fresh,
        runs_per_worker=per_worker, units=units)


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
    xi = {canon(v): i for i, v in enumerate(x_values)}
    yi = {canon(v): i for i, v in enumerate(y_values)}
    for r in rows:
        if r.get(x) is None or r.get(y) is None:
            continue
        ix, iy = xi.get(canon(r[x])), yi.get(canon(r[y]))
        if ix is None or iy is None:
            continue
        v = metric(r) if callable(metric) else r.get(metric)
        if v is not None and not (isinstance(v, str)):
            vals[iy, ix] = float(v)
    return vals


def _axis_label(name: str, units: Mapping[str, str]) -> str:
    return f"{name} [{units[name]}]" if units.get(name) else name


def heat_maps(rows: Sequence[Mapping], x: str, y: str, out_stem: Path | str, *,
              metrics: Sequence[str] = tuple(HEAT_MAP_METRICS),
              marks: Sequence[tuple[float, float, str]] = (), title: str = "",
              units: Mapping[str, str] | None = None) -> list[Path]:
    """Heat maps of ``metrics`` over parameters ``x`` and ``y`` (``<out_stem>-<metric>.png``).

    When other parameters vary too, one set of maps per combination of their values is drawn
    (their values in the file name). Rows with an error are shown as empty cells.

    Args:
        rows: the sweep's rows (:attr:`SweepResult.rows`).
        x: the parameter along the horizontal axis.
        y: the parameter along the vertical axis.
        out_stem: the maps are ``<out_stem>-<metric>.png``.
        metrics: keys of :data:`HEAT_MAP_METRICS`.
        marks: ``(x, y, label)`` cells to outline.
        title: the maps' title prefix.
        units: ``{parameter: unit}`` for the axis labels (:attr:`SweepResult.units`, from the
            model descriptions).
    """
    from tdpa.plots import heat_map

    units = units or {}
    out_stem = Path(out_stem)
    rows = [r for r in rows if not r.get("error")]
    if not rows:
        return []
    fixed = (x, y, *METRIC_COLUMNS, *TRAILING_COLUMNS, "stop_time_s", "coupling")
    others = [c for c in rows[0] if c not in fixed
              and len({canon(r[c]) if r.get(c) is not None else None for r in rows}) > 1]
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(tuple((c, r.get(c)) for c in others), []).append(r)
    written = []
    for combo, group in groups.items():
        xs = _sorted_axis(list(_axes_of([{x: r[x]} for r in group]).get(x, [])))
        ys = _sorted_axis(list(_axes_of([{y: r[y]} for r in group]).get(y, [])))
        suffix = "".join(f"_{c.replace('.', '-')}={round_value(v)}" for c, v in combo)
        what = ", ".join(f"{c} = {v}" for c, v in combo)
        for m in metrics:
            stem, mtitle, cbar, scale, fmt = HEAT_MAP_METRICS[m]
            vals = grid_values(group, x, y, m, xs, ys) * scale
            head = f"{title}: " if title else ""
            png = out_stem.parent / f"{out_stem.name}{suffix}-{stem}.png"
            full_title = f"{head}{mtitle}" + (f" ({what})" if what else "")
            written.append(heat_map(vals, xs, ys, png, title=full_title,
                                    x_label=_axis_label(x, units), y_label=_axis_label(y, units),
                                    colorbar_label=cbar, marks=marks, log_x=_is_log_axis(xs),
                                    log_y=_is_log_axis(ys), fmt=fmt))
    return written
