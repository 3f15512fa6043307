"""The paper job's parameter maps: eps x tau around Table 1 and approach speed x start gap, run
as sweeps (:func:`tdpa.sweep.run_sweep`), drawn as heat maps and summarised in ``maps.md``."""
from __future__ import annotations

import math
import os
import threading
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
from tdpa.metrics import PRIMARY
from tdpa.paper_tables import reset_cells
from tdpa.plots import heat_map
from tdpa.scenarios import READING_CELLS, READINGS, SAMPLE_TIME_S, TABLE1_CELLS, eps_of
from tdpa.sweep import SweepResult

# The eps x tau map around Table 1 (fig6 scenario): eps from 1e-7 to 1e-1 x Fmax (one value a
# decade, the same products as the table1 scenarios), tau from 1 to 100 samples (1-2-5 steps).
EPS_MAP_FRACTIONS: tuple[float, ...] = (1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)
TAU_MAP_S: tuple[float, ...] = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1)
# The approach map: PC onset advance of fig6 (reset) over fig5 (no reset) per approach speed
# and start gap (the defaults, 0.2 m/s and 3 mm, are on the grid).
APPROACH_V_MPS: tuple[float, ...] = (0.15, 0.16, 0.17, 0.18, 0.19, 0.2, 0.21, 0.22, 0.23, 0.24, 0.25)
APPROACH_GAP_M: tuple[float, ...] = (0.002, 0.003, 0.004, 0.006, 0.008)
# --quick: the corners and centre of each map (a smoke run; the tables are the full job's)
QUICK_EPS_FRACTIONS: tuple[float, ...] = (1e-7, 1e-3, 1e-1)
QUICK_TAU_S: tuple[float, ...] = (0.001, 0.01, 0.1)
QUICK_V_MPS: tuple[float, ...] = (0.15, 0.2)
QUICK_GAP_M: tuple[float, ...] = (0.003,)
ADVANCE_CLAIM_S = 0.1  # the claim the approach map tests: the PC starts at least 100 ms earlier with reset

# eps x tau heat maps: metric -> (file suffix, title, colour-bar label, scale, cell format)
EPS_TAU_HEAT_MAPS: dict[str, tuple[str, str, str, float, str]] = {
    "bounces": ("bounces", f"bounces ({PRIMARY['bounces'][0]})", "bounces", 1.0, "{:.0f}"),
    "pc_onset_s": ("pc_onset", f"PC onset ({PRIMARY['PC onset'][0]})", "PC onset [ms]", 1e3, "{:.0f}"),
    "free_motion_pc_energy_J": ("free_motion_pc", "energy the PC dissipated in free motion",
                                "free-motion PC dissipation [mJ]", 1e3, "{:.2f}"),
    "settled": ("settled", "contact settled (1) or not (0)", "settled", 1.0, "{:.0f}"),
}


def map_executor(workers: int | None, say: Callable[[str], None]) -> object:
    """Local Dask workers when dask is installed and they start; else the serial executor."""
    from tdpa.sweep import DaskExecutor, SerialExecutor, dask_available

    if workers == 0 or not dask_available():
        return SerialExecutor()
    n = workers if workers is not None else max(1, min(os.cpu_count() or 1, 4))
    try:
        return DaskExecutor(workers=n, start_timeout=60.0)
    except Exception as e:  # a CI box that cannot start worker processes: run serially
        say(f"Dask workers did not start ({type(e).__name__}: {e}); running serially")
        return SerialExecutor()


def sweep_robust(points, executor, say, abort: threading.Event | None = None,
                 **kwargs) -> SweepResult:
    """run_sweep on ``executor``; if the cluster fails mid-way, finish serially (resuming),
    unless ``abort`` is set (the main job is stopping and closed the cluster itself)."""
    from tdpa.sweep import SerialExecutor, SweepDefinitionError, run_sweep

    try:
        res = run_sweep(points, executor=executor, resume=False, progress=False, **kwargs)
        if res.interrupted:  # Ctrl-C: stop the main job rather than draw partial maps
            raise KeyboardInterrupt
        return res
    except (SweepDefinitionError, KeyboardInterrupt):
        raise
    except Exception as e:
        if isinstance(executor, SerialExecutor) or (abort is not None and abort.is_set()):
            raise
        say(f"the Dask run failed ({type(e).__name__}: {e}); finishing serially")
        res = run_sweep(points, executor=SerialExecutor(), resume=True, progress=False, **kwargs)
        if res.interrupted:
            raise KeyboardInterrupt from None
        return res


def _map_axes(quick: bool) -> tuple[list[float], list[float], list[float], list[float]]:
    if quick:
        return ([eps_of(f) for f in QUICK_EPS_FRACTIONS], list(QUICK_TAU_S), list(QUICK_V_MPS),
                list(QUICK_GAP_M))
    return ([eps_of(f) for f in EPS_MAP_FRACTIONS], list(TAU_MAP_S), list(APPROACH_V_MPS),
            list(APPROACH_GAP_M))


def run_sweeps(out_dir: Path, models_dir, executor, say, *, maps: bool, readings: bool, quick: bool,
            abort: threading.Event | None = None, controller: str = "python",
            plant: str = "python") -> dict:
    """The metric-only runs, on ``executor``: the readings (I1..I3 x cells) and the two maps."""
    out: dict = {}
    if readings:
        pts = []
        for _name, (_d, values) in READINGS.items():
            if not values:  # the literal reading is the main runs themselves
                continue
            for cell in reset_cells():
                pts.append({"scenario": cell, "controller.reset_signal": 0, "controller.reset_order": 0,
                            "plant.reset_noise": 0.0, **values})
        res = sweep_robust(pts, executor, say, abort, out=out_dir / "table1_readings_runs.csv",
                            models_dir=models_dir, controller=controller, plant=plant)
        say(f"readings: {res.total} runs {res.executor} in {res.wall_s:.1f} s")
        out["readings"] = res
    if maps:
        eps_values, tau_values, v_values, gap_values = _map_axes(quick)
        eps_points = [{"controller.eps": e, "controller.tau": t} for e in eps_values for t in tau_values]
        app_points = [{"scenario": s, "plant.v_approach": v, "plant.gap": g}
                      for s in ("fig5", "fig6") for v in v_values for g in gap_values]
        eps = sweep_robust(eps_points, executor, say, abort, out=out_dir / "eps_tau_map.csv",
                            scenario="fig6", models_dir=models_dir, controller=controller, plant=plant)
        say(f"eps x tau map: {eps.total} fig6 runs {eps.executor} in {eps.wall_s:.1f} s")
        app = sweep_robust(app_points, executor, say, abort, out=out_dir / "approach_map.csv",
                            scenario="fig5", models_dir=models_dir, controller=controller, plant=plant)
        say(f"approach map: {app.total} fig5/fig6 runs {app.executor} in {app.wall_s:.1f} s")
        out["eps_tau"], out["approach"] = eps, app
    return out


def readings_by_cell(res, literal: Mapping[str, Mapping]) -> dict[str, dict[str, Mapping]]:
    """``{reading: {cell: metrics}}`` from the readings sweep and the literal main runs."""
    by: dict[str, dict[str, Mapping]] = {"literal": {c: literal[c] for c in READING_CELLS}}
    for name, (_d, values) in READINGS.items():
        if not values:
            continue
        runs = {c: literal[c] for c in READING_CELLS if c not in reset_cells()}
        for r in res.rows:
            if all(_same(r.get(k), v) for k, v in values.items()):
                if r.get("error"):
                    raise RuntimeError(f"reading {name}, {r['scenario']}: {r['error']}")
                runs[r["scenario"]] = r
        by[name] = runs
    return by


def _same(a, b) -> bool:
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return a == b


def map_grids(eps_rows: Sequence[Mapping], app_rows: Sequence[Mapping], eps_values: Sequence[float],
              tau_values: Sequence[float], v_values: Sequence[float],
              gap_values: Sequence[float]) -> tuple[dict, dict]:
    """The two maps as grids from their sweep rows: ``(eps_tau, approach)``, values as lists
    indexed ``[i_tau][i_eps]`` and ``[i_gap][i_v]``, None where the metric is undefined."""
    from tdpa.sweep import grid_values

    ok_rows = [r for r in eps_rows if not r.get("error")]

    def grid(rows, x, y, metric, xs, ys):
        vals = grid_values(rows, x, y, metric, xs, ys)
        return [[None if not math.isfinite(v) else (bool(v) if metric == "settled" else v) for v in row]
                for row in vals.tolist()]

    eps_tau: dict = {"eps_N": list(eps_values), "tau_s": list(tau_values)}
    for m in ("bounces", "pc_onset_s", "free_motion_pc_energy_J", "settled", "resets", "stable_contact_s"):
        eps_tau[m] = grid(ok_rows, "controller.eps", "controller.tau", m, eps_values, tau_values)
    by = {(r["scenario"], float(r["plant.v_approach"]), float(r["plant.gap"])): r
          for r in app_rows if not r.get("error")}
    adv: list[list[float | None]] = []
    for g in gap_values:
        row = []
        for v in v_values:
            a, b = by.get(("fig5", v, g)), by.get(("fig6", v, g))
            ok = a and b and a["pc_onset_s"] is not None and b["pc_onset_s"] is not None
            row.append(a["pc_onset_s"] - b["pc_onset_s"] if ok else None)
        adv.append(row)
    approach: dict = {"v_approach_mps": list(v_values), "gap_m": list(gap_values), "pc_onset_advance_s": adv,
                      "cells_advance_ge_100ms": [(v, g) for iy, g in enumerate(gap_values)
                                                 for ix, v in enumerate(v_values)
                                                 if adv[iy][ix] is not None
                                                 and adv[iy][ix] >= ADVANCE_CLAIM_S - 1e-9]}
    for sc in ("fig5", "fig6"):
        for m in ("pc_onset_s", "bounces", "settled"):
            approach[f"{sc}_{m}"] = [[(by.get((sc, v, g)) or {}).get(m) for v in v_values]
                                     for g in gap_values]
    return eps_tau, approach


def draw_maps(eps, app, out_dir: Path, say, quick: bool, figures: bool = True) -> dict:
    """Heat maps (with ``figures``) and the summaries of the two map sweeps."""
    from tdpa.sweep import grid_values

    eps_values, tau_values, v_values, gap_values = _map_axes(quick)
    paths: list[Path] = [eps.table_path, app.table_path]
    marks = [(eps_of(frac), n * SAMPLE_TIME_S, case) for case, frac, n, _ in TABLE1_CELLS]
    ok_rows = [r for r in eps.rows if not r.get("error")]
    if figures:
        for metric, (stem, title, cbar, scale, fmt) in EPS_TAU_HEAT_MAPS.items():
            vals = grid_values(ok_rows, "controller.eps", "controller.tau", metric, eps_values, tau_values)
            vals = vals * scale
            paths.append(heat_map(vals, eps_values, tau_values, out_dir / f"eps_tau_map-{stem}.png",
                                  title=f"fig6 (PC + reset), eps x tau: {title}", x_label="controller.eps [N]",
                                  y_label="controller.tau [s]", colorbar_label=cbar, marks=marks, fmt=fmt))
    eps_tau, approach = map_grids(eps.rows, app.rows, eps_values, tau_values, v_values, gap_values)
    eps_tau.update({"csv": eps.table_path, "marks": marks,
                    "png": [p for p in paths if p.name.startswith("eps_tau_map-")]})
    advance = np.array([[np.nan if a is None else a for a in row] for row in approach["pc_onset_advance_s"]])
    png = None
    if figures:
        png = heat_map(advance * 1e3, v_values, [g * 1e3 for g in gap_values],
                       out_dir / "approach_map-pc_onset_advance.png",
                       title="PC onset advance of fig6 (reset) over fig5 (no reset); red: the defaults",
                       x_label="plant.v_approach [m/s]", y_label="plant.gap (start gap) [mm]",
                       colorbar_label="PC onset advance [ms]", marks=[(0.2, 3.0, "default")],
                       log_x=False, log_y=False, fmt="{:.0f}")
        paths.append(png)
    approach.update({"csv": app.table_path, "png": png})
    n_ok = len(approach["cells_advance_ge_100ms"])
    say(f"approach map: PC onset advance >= {ADVANCE_CLAIM_S * 1e3:.0f} ms in {n_ok} of "
        f"{advance.size} (v, gap) cells")
    md_path = out_dir / "maps.md"
    md_path.write_text(maps_summary(eps_tau, approach))
    paths.append(md_path)
    return {"eps_tau": eps_tau, "approach": approach, "paths": paths, "markdown": md_path.read_text()}


def maps_summary(eps_tau: Mapping, approach: Mapping) -> str:
    """The maps' findings as Markdown sentences (README's map text is this, verbatim)."""
    eps_N, tau_s = eps_tau["eps_N"], eps_tau["tau_s"]

    def col(metric, i_eps, fmt):
        return "/".join("-" if v is None else fmt.format(v) for v in (row[i_eps] for row in eps_tau[metric]))

    groups: dict[str, list[int]] = {}
    for i in range(len(eps_N)):
        groups.setdefault(col("bounces", i, "{:.0f}"), []).append(i)
    taus = "/".join(f"{t * 1e3:g}" for t in tau_s)
    parts = []
    for bounces, idx in groups.items():
        settles = all(bool(eps_tau["settled"][j][i]) for i in idx for j in range(len(tau_s)))
        parts.append(f"at eps = {', '.join(f'{eps_N[i]:g}' for i in idx)} N: bounces {bounces}, PC onset "
                     f"{col('pc_onset_s', idx[0], '{:.3f}')} s"
                     + ("" if settles else " (the contact does not settle in every cell)"))
    lines = [f"eps x tau map ({len(eps_N)} x {len(tau_s)} fig6 runs; tau = {taus} ms): "
             + "; ".join(parts) + "."]
    adv = [a for row in approach["pc_onset_advance_s"] for a in row if a is not None]
    n_ok = len(approach["cells_advance_ge_100ms"])

    def span(metric):
        vals = [v for row in approach[metric] for v in row if v is not None]
        return f"{min(vals):.3f}-{max(vals):.3f} s" if vals else "never"

    if adv:
        lines.append(
            f"approach map ({len(approach['v_approach_mps'])} speeds x {len(approach['gap_m'])} start gaps): "
            f"PC onset {span('fig6_pc_onset_s')} with reset, {span('fig5_pc_onset_s')} without; the advance "
            f"is {min(adv) * 1e3:.0f} to {max(adv) * 1e3:.0f} ms, at least {ADVANCE_CLAIM_S * 1e3:.0f} ms "
            f"in {n_ok} of {len(adv)} cells.")
    return "\n\n".join(lines) + "\n"


def run_maps(*, out_dir: Path | str = "results", models_dir: Path | str = "models",
             workers: int | None = None,
             progress: Callable[[str], None] | None = None, quick: bool = False,
             controller: str = "python", plant: str = "python") -> dict:
    """The two parameter maps of the main job, written into ``out_dir``.

    1. ``eps_tau_map.csv`` and ``eps_tau_map-{bounces,pc_onset,free_motion_pc,settled}.png``: the
       fig6 scenario over eps = 1e-7..1e-1 x Fmax (7 decades) x tau = 1..100 ms (7 values), the
       paper's five Table 1 cells outlined.
    2. ``approach_map.csv`` and ``approach_map-pc_onset_advance.png``: fig5 and fig6 over the
       approach speed (``plant.v_approach``, 0.15..0.25 m/s) x start gap (``plant.gap``, 2..8 mm);
       each cell shows the PC onset advance of fig6 over fig5 (fig5's onset minus fig6's).
    3. ``maps.md``: :func:`maps_summary`.

    Runs on local Dask worker processes when dask is installed (``workers``: their number,
    default one per core, at most 4; 0: serial), else serially. ``quick``: 3 x 3 and 2 x 1 grids.
    ``controller``: the controller FMU, "python" (pythonfmu), "native" (C, FMI 2.0) or "fmi3" (C, FMI 3.0).
    ``plant``: the plant FMU, "python" (pythonfmu) or "native" (C).

    Returns:
        ``{"eps_tau": {...}, "approach": {...}, "paths": [...], "markdown": str, "executor": str}``
        (values are lists indexed ``[i_tau][i_eps]`` and ``[i_gap][i_v]``, None where undefined).
    """
    say = progress or (lambda m: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    executor = map_executor(workers, say)
    try:
        res = run_sweeps(out_dir, models_dir, executor, say, maps=True, readings=False, quick=quick,
                      controller=controller, plant=plant)
        where = executor.describe()
    finally:
        executor.close()
    out = draw_maps(res["eps_tau"], res["approach"], out_dir, say, quick)
    out["executor"] = where
    return out
