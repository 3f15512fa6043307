"""The main job: reproduce Section IV and Table 1 of Kim & Hannaford (2001).

Runs the named scenarios through the master, writes each run's CSV, the four-panel figures, the
fig5-vs-fig6 overlay and four tables (Markdown and CSV): the measured-vs-paper comparison (primary
metric definitions), the metric sensitivity table (every definition at several thresholds), the
Table 1 readings table (literal, I1, I2, I3 x the Table 1 cells and Figs. 4-6) and the parameter
maps (eps x tau, approach speed x start gap).

Work is spread over both cores: the runs that need full results (CSVs, figures) run in this
process while the metric-only runs (readings, maps) run at the same time on local Dask worker
processes through :func:`tdpa.sweep.run_sweep`; identical runs are run once.
"""
from __future__ import annotations

import concurrent.futures
import json
import os
import threading
import time
from pathlib import Path
from typing import Callable

from tdpa.experiments import ScenarioRun, run_scenario, x_wall_of
from tdpa.master import write_csv
from tdpa.metrics import definition_table
from tdpa.paper_maps import (
    APPROACH_GAP_M,
    APPROACH_V_MPS,
    EPS_MAP_FRACTIONS,
    TAU_MAP_S,
    draw_maps,
    map_executor,
    map_grids,
    maps_summary,
    readings_by_cell,
    run_maps,
    run_sweeps,
)
from tdpa.paper_tables import (
    SENSITIVITY_RUNS,
    TOLERANCE,
    ComparisonRow,
    cell_matches,
    comparison_rows,
    fmt_seconds,
    readings_rows,
    sensitivity_rows,
    verdict_number,
    verdict_yes_no,
    write_comparison,
    write_readings,
    write_sensitivity,
)
from tdpa.plots import four_panel_figure, overlay_figure
from tdpa.scenarios import SCENARIOS, TABLE1_CELLS

__all__ = ["PAPER_RUNS", "ComparisonRow", "TOLERANCE", "verdict_number", "verdict_yes_no",
           "comparison_rows", "write_comparison", "cell_matches", "readings_rows", "sensitivity_rows",
           "map_grids", "maps_summary", "README_BLOCKS", "README_FIGURES", "update_readme",
           "run_maps", "run_paper", "EPS_MAP_FRACTIONS", "TAU_MAP_S", "APPROACH_V_MPS", "APPROACH_GAP_M"]

PAPER_RUNS: tuple[str, ...] = ("fig4", "fig5", "fig6", *(f"table1-{c[0]}" for c in TABLE1_CELLS),
                               "buildup-noreset", "buildup-reset")
FIGURES: dict[str, str] = {
    "fig4": "Fig. 4 - no PC, k = 90 kN/m",
    "fig5": "Fig. 5 - PC, no reset, k = 90 kN/m",
    "fig6": "Fig. 6 - PC + reset (eps = 0.2 N, tau = 10 ms), k = 90 kN/m",
    "buildup-noreset": "Build-up (Sec. III.1) - damped object then wall, PC without reset",
    "buildup-reset": "Build-up (Sec. III.1) - damped object then wall, PC + reset",
}

# --------------------------------------------------------------------------------------------
# The main job
# --------------------------------------------------------------------------------------------


class _Figures:
    """Draws the figures: in one worker process beside this one when this process runs the sweeps
    too (both FMUs native; otherwise the Dask workers have the other core), else in line. The
    figures are a third of the native job's CPU time, all of it in matplotlib."""

    def __init__(self, side_process: bool):
        self._pool = concurrent.futures.ProcessPoolExecutor(1) if side_process else None

    def draw(self, fn, *args, **kwargs) -> concurrent.futures.Future:
        if self._pool is not None:
            return self._pool.submit(fn, *args, **kwargs)
        done: concurrent.futures.Future = concurrent.futures.Future()
        done.set_result(fn(*args, **kwargs))
        return done

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


def _drawn(paths: list) -> list[Path]:
    """``paths`` with each figure's future replaced by the path(s) it wrote, in order."""
    out: list[Path] = []
    for item in paths:
        if isinstance(item, concurrent.futures.Future):
            item = item.result()
            out += item if isinstance(item, list) else [item]
        else:
            out.append(item)
    return out


def _run_key(name: str) -> tuple:
    sc = SCENARIOS[name]
    return (tuple(sorted((k, repr(v)) for k, v in sc.start_values.items())), sc.stop_time_s, sc.step_size_s,
            sc.coupling)


def run_paper(*, out_dir: Path | str = "results", models_dir: Path | str = "models",
              runs: tuple[str, ...] = PAPER_RUNS, figures: bool = True,
              progress: Callable[[str], None] | None = None, maps: bool = True,
              map_workers: int | None = None, readings: bool = True, quick: bool = False,
              controller: str = "python", plant: str = "python") -> dict:
    """Run the paper's experiments and write every artefact into ``out_dir``.

    Args:
        out_dir: output folder (created): ``<run>.csv``, ``<fig>.png/.svg``, ``fig5_vs_fig6.png``,
            ``metrics.json``, ``comparison.md/.csv``, ``metric_sensitivity.md/.csv``; with
            ``readings`` also ``table1_readings.md/.csv`` (and the runs' ``table1_readings_runs.csv``);
            with ``maps`` also ``eps_tau_map.csv``, ``eps_tau_map-*.png``, ``approach_map.csv``,
            ``approach_map-pc_onset_advance.png`` and ``maps.md`` (no PNG or SVG without ``figures``).
        models_dir: folder with the built FMUs (build them first: :func:`tdpa.build.fmus.build_fmus`).
        runs: scenario names to run (the comparison needs fig4, fig5 and fig6; the readings need
            the Table 1 cells too).
        figures: write the figures (the four-panel figures, the overlay, the maps' heat maps);
            without them every table is the same.
        progress: called with a short message per finished run or sweep.
        maps: also run the eps x tau map and the approach-speed x gap map (see :func:`run_maps`).
        map_workers: Dask worker processes for the readings and maps (None: one per core, or
            serial when both FMUs are native: a run then takes about 15 ms, less than Dask's
            cluster start and per-task cost; 0: serial).
        readings: also run Table 1's readings I1..I3.
        quick: small maps (3 x 3 and 2 x 1) and no SVG figures; every table is the full job's.
        controller: the controller FMU, "python" (pythonfmu), "native" (C, FMI 2.0) or "fmi3" (C, FMI 3.0).
        plant: the plant FMU, "python" (pythonfmu), "native" (C, FMI 2.0) or "fmi3" (C, FMI 3.0).

    Returns:
        ``{"runs": {name: ScenarioRun}, "rows": [ComparisonRow], "markdown": str,
        "sensitivity": str, "readings": str or None, "paths": [...], "maps": {...} or None}``
    """
    say = progress or (lambda m: None)
    # absolute before any thread starts: fmpy changes the process's working directory while it
    # loads an FMU's library, so a relative path taken meanwhile in another thread (the sweeps
    # run beside the main runs) would point into that FMU's binaries folder
    out_dir, models_dir = Path(out_dir).resolve(), Path(models_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    from tdpa.sweep import dask_available

    if map_workers is None and controller == plant == "native":
        map_workers = 0
    drawing = _Figures(figures and map_workers == 0 and (os.cpu_count() or 1) > 1)
    background = None
    pool = None
    executors: list = []  # the executor of the sweeps, once started
    abort = threading.Event()

    def sweeps_on_workers() -> dict:
        executors.append(map_executor(map_workers, say))  # starting the cluster takes a while
        if abort.is_set():
            raise RuntimeError("the main job stopped")
        return run_sweeps(out_dir, models_dir, executors[0], say, maps=maps, readings=readings, quick=quick,
                       abort=abort, controller=controller, plant=plant)

    if (maps or readings) and map_workers != 0 and dask_available():
        # the worker processes run the metric-only sweeps while this process runs the main runs
        pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="tdpa-sweeps")
        background = pool.submit(sweeps_on_workers)
    try:
        done: dict[str, ScenarioRun] = {}
        by_key: dict[tuple, ScenarioRun] = {}
        paths: list[Path] = []
        for name in runs:
            key = _run_key(name)
            run = by_key.get(key)
            if run is None:  # table1-good is fig6: the same start values, run once
                run = by_key[key] = run_scenario(SCENARIOS[name], models_dir=models_dir,
                                                 controller=controller, plant=plant)
            done[name] = run
            csv_path = out_dir / f"{name}.csv"
            write_csv(csv_path, run.result)
            paths.append(csv_path)
            if figures and name in FIGURES:
                paths.append(drawing.draw(four_panel_figure, run.result, out_dir / name, title=FIGURES[name],
                                          formats=("png",) if quick else ("png", "svg")))
            m = run.metrics
            say(f"{name}: bounces {m.bounces}, settled {m.settled}, PC onset {fmt_seconds(m.pc_onset_s)}")
        metrics = {name: r.metrics for name, r in done.items()}
        (out_dir / "metrics.json").write_text(json.dumps({n: m.as_dict() for n, m in metrics.items()},
                                                         indent=1))
        paths.append(out_dir / "metrics.json")
        rows = comparison_rows(metrics)
        md_path, csv_path, md = write_comparison(rows, out_dir)
        paths += [md_path, csv_path]
        tables = {}
        for n in SENSITIVITY_RUNS:
            sv = done[n].scenario.start_values
            tables[n] = definition_table(done[n].result, x_wall_m=x_wall_of(sv),
                                         pc_enabled=bool(sv.get("controller.pc_enabled", True)))
        s_md_path, s_csv_path, s_md = write_sensitivity(tables, out_dir)
        paths += [s_md_path, s_csv_path]
        if figures:
            onsets = {n: done[n].metrics.pc_onset_s for n in ("fig5", "fig6")}
            paths.append(drawing.draw(overlay_figure, {FIGURES[n]: done[n].result for n in ("fig5", "fig6")},
                                      {FIGURES[n]: onsets[n] for n in ("fig5", "fig6")},
                                      out_dir / "fig5_vs_fig6.png",
                                      title="Fig. 5 (no reset) and Fig. 6 (reset) overlaid; dashed: PC onset"))
        if background is not None:
            sweeps = background.result()
        elif maps or readings:  # no Dask: the sweeps run serially, after the main runs
            executors.append(map_executor(0, say))
            sweeps = run_sweeps(out_dir, models_dir, executors[0], say, maps=maps, readings=readings,
                             quick=quick, controller=controller, plant=plant)
        else:
            sweeps = {}
    except BaseException:
        abort.set()  # Ctrl-C or a failed run: stop the workers instead of finishing the sweeps
        drawing.close()
        raise
    finally:
        if pool is not None:
            if abort.is_set():
                # close the cluster first, so a sweep still running in the background ends at once
                # (the thread may still be starting it: wait for that, then close)
                while not background.done() and not executors:
                    time.sleep(0.05)
                for ex in executors:
                    ex.close()
            pool.shutdown(wait=True, cancel_futures=True)
        for ex in executors:
            ex.close()
    try:
        r_md = None
        if readings:
            by_reading = readings_by_cell(sweeps["readings"], {n: m.scalars() for n, m in metrics.items()})
            r_md_path, r_csv_path, r_md = write_readings(by_reading, out_dir)
            paths += [sweeps["readings"].table_path, r_md_path, r_csv_path]
        map_result = None
        if maps:
            map_result = draw_maps(sweeps["eps_tau"], sweeps["approach"], out_dir, say, quick, figures)
            paths += map_result["paths"]
        paths = _drawn(paths)
    finally:
        drawing.close()
    return {"runs": done, "rows": rows, "markdown": md, "sensitivity": s_md, "readings": r_md,
            "paths": paths, "maps": map_result}


# README's generated blocks: marker name -> the file of the job pasted between its markers
README_BLOCKS: dict[str, str] = {"comparison table": "comparison.md",
                                 "sensitivity table": "metric_sensitivity.md",
                                 "readings": "table1_readings.md", "maps text": "maps.md"}
# README's copies in docs/figures/: results file -> docs/figures file
README_FIGURES: dict[str, str] = {
    **{f"{n}.png": f"{n}.png" for n in ("fig4", "fig5", "fig6", "fig5_vs_fig6", "eps_tau_map-bounces")},
    "approach_map-pc_onset_advance.png": "approach_map.png",
    "eps_tau_map.csv": "eps_tau_map.csv", "approach_map.csv": "approach_map.csv",
}


def update_readme(results_dir: Path | str, readme: Path | str) -> list[Path]:
    """Paste a full job's generated files into README's ``<!-- NAME: generated by `tdpa paper` -->``
    ... ``<!-- end of NAME -->`` blocks and copy its figures and map tables into the
    ``docs/figures`` folder next to README. Returns the written paths.

    Raises:
        ValueError: a block's markers are missing, or the results are a ``--quick`` run's (their
            maps are not the full grids README shows).
    """
    import shutil

    results_dir, readme = Path(results_dir), Path(readme)
    from tdpa.sweep import read_table

    n_eps = len(read_table(results_dir / "eps_tau_map.csv")[1])
    if n_eps != len(EPS_MAP_FRACTIONS) * len(TAU_MAP_S):
        raise ValueError(f"{results_dir}/eps_tau_map.csv has {n_eps} rows, not the full map's "
                         f"{len(EPS_MAP_FRACTIONS) * len(TAU_MAP_S)}: run tdpa paper without --quick")
    text = readme.read_text()
    for name, file in README_BLOCKS.items():
        start, end = f"<!-- {name}: generated by `tdpa paper` -->\n", f"<!-- end of {name} -->"
        if start not in text or end not in text:
            raise ValueError(f"{readme}: the markers of the generated block {name!r} are missing")
        a, b = text.index(start) + len(start), text.index(end)
        text = text[:a] + (results_dir / file).read_text().strip() + "\n" + text[b:]
    readme.write_text(text)
    figures = readme.parent / "docs" / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    written = [readme]
    for src, dst in README_FIGURES.items():
        shutil.copyfile(results_dir / src, figures / dst)
        written.append(figures / dst)
    return written
