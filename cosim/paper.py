"""The main job: reproduce Section IV and Table 1 of Kim & Hannaford (2001).

Runs the named scenarios through the master, writes each run's CSV, the four-panel figures and a
measured-vs-paper comparison table (Markdown and CSV), and returns the table.
"""
from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .experiments import ScenarioRun, run_scenario
from .master import write_csv
from .metrics import RunMetrics, pc_onset_advance
from .plots import four_panel_figure
from .scenarios import F_MAX_N, SAMPLE_TIME_S, SCENARIOS, TABLE1_CELLS

__all__ = ["PAPER_RUNS", "ComparisonRow", "comparison_rows", "write_comparison", "run_maps", "run_paper",
           "EPS_MAP_FRACTIONS", "TAU_MAP_S", "APPROACH_V_MPS", "APPROACH_GAP_M"]

PAPER_RUNS: tuple[str, ...] = ("fig4", "fig5", "fig6", *(f"table1-{c[0]}" for c in TABLE1_CELLS),
                               "buildup-noreset", "buildup-reset")
FIGURES: dict[str, str] = {
    "fig4": "Fig. 4 - no PC, k = 90 kN/m",
    "fig5": "Fig. 5 - PC, no reset, k = 90 kN/m",
    "fig6": "Fig. 6 - PC + reset (eps = 0.2 N, tau = 10 ms), k = 90 kN/m",
    "buildup-noreset": "Build-up (Sec. III.1) - damped object then wall, PC without reset",
    "buildup-reset": "Build-up (Sec. III.1) - damped object then wall, PC + reset",
}


@dataclass(frozen=True)
class ComparisonRow:
    experiment: str
    quantity: str
    paper: str
    measured: str
    verdict: str  # "matches", "same trend", "differs"


def _fmt_s(x: float | None) -> str:
    return "never" if x is None else f"{x:.3f} s"


def _decreasing_after_passive(m: RunMetrics) -> tuple[int, int]:
    """(number of consecutive decreases, number of pairs) of the PO at episode ends, counted from
    the end of the passive phase."""
    po = m.po_end_of_episode_J[max(m.passive_bounces - 1, 0):]
    pairs = list(zip(po[:-1], po[1:]))
    return sum(1 for a, b in pairs if b < a), len(pairs)


def comparison_rows(metrics: dict[str, RunMetrics]) -> list[ComparisonRow]:
    """The measured-vs-paper table. Verdict rules: "matches" when the paper's statement holds
    (for counts: within +-2 of the paper's number); "same trend" when the direction agrees but
    the number does not; "differs" otherwise."""
    rows: list[ComparisonRow] = []
    add = lambda *a: rows.append(ComparisonRow(*a))
    f4, f5, f6 = metrics["fig4"], metrics["fig5"], metrics["fig6"]

    def count_verdict(measured: int | None, paper: int, trend_ok: bool) -> str:
        if measured is not None and abs(measured - paper) <= 2:
            return "matches"
        return "same trend" if trend_ok else "differs"

    add("fig4", "contact settles", "no (force pulses keep coming)", "yes" if f4.settled else "no",
        "matches" if not f4.settled else "differs")
    add("fig4", "passive bounces before the PO turns negative", "2", str(f4.passive_bounces),
        count_verdict(f4.passive_bounces, 2, f4.passive_bounces >= 1))
    dec, n = _decreasing_after_passive(f4)
    last = f4.po_end_of_episode_J[-1] * 1e3 if f4.po_end_of_episode_J else float("nan")
    add("fig4", "PO at the end of each contact after that", "more negative with each contact",
        f"decreases in {dec} of {n} consecutive episodes; last {last:.1f} mJ",
        "matches" if n and dec >= 0.9 * n and last < 0 else ("same trend" if last < 0 else "differs"))
    add("fig5", "contact settles", "yes", "yes" if f5.settled else "no", "matches" if f5.settled else "differs")
    add("fig5", "bounces", "about 13", str(f5.bounces), count_verdict(f5.bounces, 13, f5.settled))
    add("fig5", "bounce in which the PC starts", "after about 8 bounces", str(f5.pc_onset_bounce),
        count_verdict(f5.pc_onset_bounce, 9, f5.pc_onset_bounce is not None and f5.pc_onset_bounce > 1))
    add("fig5", "PC starts only after the PO build-up is spent", "yes",
        f"PC onset {_fmt_s(f5.pc_onset_s)}, after {f5.passive_bounces} passive bounces",
        "matches" if f5.pc_onset_s is not None and f5.pc_onset_bounce is not None
        and f5.pc_onset_bounce > f5.passive_bounces else "differs")
    add("fig6", "contact settles", "yes", "yes" if f6.settled else "no", "matches" if f6.settled else "differs")
    add("fig6", "bounces", "about 8", str(f6.bounces),
        count_verdict(f6.bounces, 8, f6.settled and f6.bounces <= f5.bounces))
    adv = pc_onset_advance(f5, f6)
    add("fig6 vs fig5", "PC onset advance by the reset", "about 0.2 s",
        "n/a" if adv is None else f"{adv:.3f} s",
        "n/a" if adv is None else ("matches" if 0.1 <= adv <= 0.3 else ("same trend" if adv > 0 else "differs")))
    add("fig6 vs fig5", "bounces with reset vs without", "8 vs 13 (fewer)", f"{f6.bounces} vs {f5.bounces}",
        "matches" if f6.bounces < f5.bounces else ("same trend" if f6.bounces == f5.bounces else "differs"))
    bn, br = metrics.get("buildup-noreset"), metrics.get("buildup-reset")
    if bn is not None and br is not None:
        delay = (None if br.pc_onset_s is None else
                 (math.inf if bn.pc_onset_s is None else bn.pc_onset_s - br.pc_onset_s))
        add("buildup", "PC onset at the wall, without vs with reset",
            "delayed by the banked energy without reset",
            f"{_fmt_s(bn.pc_onset_s)} vs {_fmt_s(br.pc_onset_s)}; settles: "
            f"{'yes' if bn.settled else 'no'} vs {'yes' if br.settled else 'no'}",
            "matches" if delay is not None and delay >= 0.1 else "differs")
    for case, eps_frac, tau_samples, outcome in TABLE1_CELLS:
        m = metrics.get(f"table1-{case}")
        if m is None:
            continue
        add(f"table1 {case} (eps={eps_frac:g} Fmax, tau={tau_samples} T)", "outcome", outcome,
            f"settles: {'yes' if m.settled else 'no'}, bounces {m.bounces}, PC onset {_fmt_s(m.pc_onset_s)}, "
            f"resets {m.resets}, free-motion PC {m.free_motion_pc_energy_J * 1e3:.2f} mJ",
            _table1_verdict(case, m, f6))
    return rows


def _table1_verdict(case: str, m: RunMetrics, good: RunMetrics) -> str:
    """Case 1/2: the PC should work in free motion (free-motion PC energy above the good cell's);
    Case 3/4: no faster stable contact than the good cell; good: settles."""
    if case == "good":
        return "matches" if m.settled else "differs"
    if case in ("case1", "case2"):
        return "matches" if m.free_motion_pc_energy_J > good.free_motion_pc_energy_J else "differs"
    slower = (not m.settled) or (good.stable_contact_s is not None and m.stable_contact_s is not None
                                 and m.stable_contact_s > good.stable_contact_s)
    return "matches" if slower else "differs"


def write_comparison(rows: list[ComparisonRow], out_dir: Path) -> tuple[Path, Path, str]:
    """Write comparison.md and comparison.csv; returns their paths and the Markdown text."""
    out_dir.mkdir(parents=True, exist_ok=True)
    header = ("experiment", "quantity", "paper", "measured", "verdict")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        lines.append("| " + " | ".join(str(getattr(r, h)) for h in header) + " |")
    md = "\n".join(lines) + "\n"
    md_path = out_dir / "comparison.md"
    md_path.write_text(md)
    csv_path = out_dir / "comparison.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([getattr(r, h) for h in header])
    return md_path, csv_path, md


# The eps x tau map around Table 1 (fig6 scenario): eps from 1e-7 to 1e-1 x Fmax (one value a
# decade, the same products as the table1 scenarios), tau from 1 to 100 samples (1-2-5 steps).
EPS_MAP_FRACTIONS: tuple[float, ...] = (1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)
TAU_MAP_S: tuple[float, ...] = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1)
# The approach map: PC onset advance of fig6 (reset) over fig5 (no reset) per approach speed
# and start gap (the defaults, 0.2 m/s and 3 mm, are on the grid).
APPROACH_V_MPS: tuple[float, ...] = (0.15, 0.16, 0.17, 0.18, 0.19, 0.2, 0.21, 0.22, 0.23, 0.24, 0.25)
APPROACH_GAP_M: tuple[float, ...] = (0.002, 0.003, 0.004, 0.006, 0.008)
ADVANCE_CLAIM_S = 0.1  # issue 4: the PC starts at least 100 ms earlier with reset


def _map_executor(workers: int | None, say: Callable[[str], None]):
    """Local Dask workers when dask is installed and they start; else the serial executor."""
    from .sweep import DaskExecutor, SerialExecutor, dask_available

    if workers == 0 or not dask_available():
        return SerialExecutor()
    n = workers if workers is not None else max(1, min(os.cpu_count() or 1, 4))
    try:
        return DaskExecutor(workers=n, start_timeout=60.0)
    except Exception as e:  # a CI box that cannot start worker processes: run serially
        say(f"maps: Dask workers did not start ({type(e).__name__}: {e}); running serially")
        return SerialExecutor()


def _sweep_robust(points, executor, say, **kwargs):
    """run_sweep on ``executor``; if the cluster fails mid-way, finish serially (resuming)."""
    from .sweep import SerialExecutor, SweepDefinitionError, run_sweep

    try:
        res = run_sweep(points, executor=executor, resume=False, progress=False, **kwargs)
        if res.interrupted:  # Ctrl-C: stop the main job rather than draw partial maps
            raise KeyboardInterrupt
        return res
    except (SweepDefinitionError, KeyboardInterrupt):
        raise
    except Exception as e:
        if isinstance(executor, SerialExecutor):
            raise
        say(f"maps: the Dask run failed ({type(e).__name__}: {e}); finishing serially")
        res = run_sweep(points, executor=SerialExecutor(), resume=True, progress=False, **kwargs)
        if res.interrupted:
            raise KeyboardInterrupt
        return res


def run_maps(*, out_dir: Path | str = "results", models_dir: Path | str = "models", workers: int | None = None,
             progress: Callable[[str], None] | None = None, controller: str = "python") -> dict:
    """The two parameter maps of the main job, written into ``out_dir``.

    1. ``eps_tau_map.csv`` and ``eps_tau_map-{bounces,pc_onset,free_motion_pc,settled}.png``: the
       fig6 scenario over eps = 1e-7..1e-1 x Fmax (7 decades) x tau = 1..100 ms (7 values), the
       paper's five Table 1 cells outlined.
    2. ``approach_map.csv`` and ``approach_map-pc_onset_advance.png``: fig5 and fig6 over the
       approach speed (``plant.v_approach``, 0.15..0.25 m/s) x start gap (``plant.gap``, 2..8 mm);
       each cell shows the PC onset advance of fig6 over fig5 (fig5's onset minus fig6's).

    Runs on local Dask worker processes when dask is installed (``workers``: their number,
    default one per core, at most 4; 0: serial), else serially.

    Returns:
        ``{"eps_tau": {...}, "approach": {...}, "paths": [...], "executor": str}``; see the keys
        below (values are lists indexed ``[i_tau][i_eps]`` and ``[i_gap][i_v]``, None where the
        metric is undefined).
    """
    from .plots import heat_map
    from .sweep import grid_values, heat_maps

    say = progress or (lambda m: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    eps_values = [f * F_MAX_N for f in EPS_MAP_FRACTIONS]
    eps_points = [{"controller.eps": e, "controller.tau": t} for e in eps_values for t in TAU_MAP_S]
    app_points = [{"scenario": s, "plant.v_approach": v, "plant.gap": g}
                  for s in ("fig5", "fig6") for v in APPROACH_V_MPS for g in APPROACH_GAP_M]
    paths: list[Path] = []
    executor = _map_executor(workers, say)
    try:
        eps = _sweep_robust(eps_points, executor, say, out=out_dir / "eps_tau_map.csv", scenario="fig6",
                            models_dir=models_dir, controller=controller)
        say(f"eps x tau map: {eps.total} fig6 runs {eps.executor} in {eps.wall_s:.1f} s")
        app = _sweep_robust(app_points, executor, say, out=out_dir / "approach_map.csv", scenario="fig5",
                            models_dir=models_dir, controller=controller)
        say(f"approach map: {app.total} fig5/fig6 runs {app.executor} in {app.wall_s:.1f} s")
        where = executor.describe()
    finally:
        executor.close()
    paths += [eps.table_path, app.table_path]

    # eps x tau heat maps with the Table 1 cells
    marks = [(frac * F_MAX_N, n * SAMPLE_TIME_S, case) for case, frac, n, _ in TABLE1_CELLS]
    paths += heat_maps(eps.rows, "controller.eps", "controller.tau", out_dir / "eps_tau_map", marks=marks,
                       title="fig6 (PC + reset), eps x tau")

    def grid(rows, x, y, metric, xs, ys):
        vals = grid_values(rows, x, y, metric, xs, ys)
        return [[None if not math.isfinite(v) else (bool(v) if metric == "settled" else v) for v in row]
                for row in vals.tolist()]

    eps_tau = {"csv": eps.table_path, "eps_N": eps_values, "tau_s": list(TAU_MAP_S),
               "marks": marks, "png": [p for p in paths if p.name.startswith("eps_tau_map-")]}
    for m in ("bounces", "pc_onset_s", "free_motion_pc_energy_J", "settled", "resets", "stable_contact_s"):
        eps_tau[m] = grid(eps.rows, "controller.eps", "controller.tau", m, eps_values, TAU_MAP_S)

    # approach speed x gap: onset advance of fig6 over fig5
    by = {(r["scenario"], r["plant.v_approach"], r["plant.gap"]): r for r in app.rows if not r.get("error")}
    advance = np.full((len(APPROACH_GAP_M), len(APPROACH_V_MPS)), np.nan)
    for iy, g in enumerate(APPROACH_GAP_M):
        for ix, v in enumerate(APPROACH_V_MPS):
            a, b = by.get(("fig5", v, g)), by.get(("fig6", v, g))
            if a and b and a["pc_onset_s"] is not None and b["pc_onset_s"] is not None:
                advance[iy, ix] = a["pc_onset_s"] - b["pc_onset_s"]
    png = heat_map(advance * 1e3, APPROACH_V_MPS, [g * 1e3 for g in APPROACH_GAP_M],
                   out_dir / "approach_map-pc_onset_advance.png",
                   title="PC onset advance of fig6 (reset) over fig5 (no reset); red: the defaults",
                   x_label="plant.v_approach [m/s]", y_label="plant.gap (start gap) [mm]",
                   colorbar_label="PC onset advance [ms]", marks=[(0.2, 3.0, "default")],
                   log_x=False, log_y=False, fmt="{:.0f}")
    paths.append(png)
    adv = [[None if not math.isfinite(x) else float(x) for x in row] for row in advance.tolist()]
    approach = {"csv": app.table_path, "png": png, "v_approach_mps": list(APPROACH_V_MPS),
                "gap_m": list(APPROACH_GAP_M), "pc_onset_advance_s": adv,
                "cells_advance_ge_100ms": [(v, g) for iy, g in enumerate(APPROACH_GAP_M)
                                           for ix, v in enumerate(APPROACH_V_MPS)
                                           if adv[iy][ix] is not None and adv[iy][ix] >= ADVANCE_CLAIM_S - 1e-9]}
    for sc in ("fig5", "fig6"):
        for m in ("pc_onset_s", "bounces", "settled"):
            approach[f"{sc}_{m}"] = [[(by.get((sc, v, g)) or {}).get(m) for v in APPROACH_V_MPS]
                                     for g in APPROACH_GAP_M]
    n_ok = len(approach["cells_advance_ge_100ms"])
    say(f"approach map: PC onset advance >= {ADVANCE_CLAIM_S * 1e3:.0f} ms in {n_ok} of "
        f"{advance.size} (v, gap) cells")
    return {"eps_tau": eps_tau, "approach": approach, "paths": paths, "executor": where}


def run_paper(*, out_dir: Path | str = "results", models_dir: Path | str = "models",
              runs: tuple[str, ...] = PAPER_RUNS, figures: bool = True,
              progress: Callable[[str], None] | None = None, maps: bool = True,
              map_workers: int | None = None, controller: str = "python") -> dict:
    """Run the paper's experiments and write every artefact into ``out_dir``.

    Args:
        out_dir: output folder (created): ``<run>.csv``, ``<fig>.png/.svg``, ``metrics.json``,
            ``comparison.md``, ``comparison.csv``; with ``maps`` also ``eps_tau_map.csv``,
            ``eps_tau_map-*.png``, ``approach_map.csv``, ``approach_map-pc_onset_advance.png``.
        models_dir: folder with the built FMUs (build them first: :func:`tdpa.build.build_fmus`).
        runs: scenario names to run.
        figures: write the four-panel figures.
        progress: called with a short message per finished run.
        maps: also run the eps x tau map and the approach-speed x gap map (:func:`run_maps`).
        map_workers: Dask worker processes for the maps (None: one per core; 0: serial).
        controller: the controller FMU, "python" (pythonfmu) or "native" (C).

    Returns:
        ``{"runs": {name: ScenarioRun}, "rows": [ComparisonRow], "markdown": str, "paths": [...],
        "maps": <run_maps result> or None}``
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    done: dict[str, ScenarioRun] = {}
    paths: list[Path] = []
    for name in runs:
        run = run_scenario(SCENARIOS[name], models_dir=models_dir, controller=controller)
        done[name] = run
        csv_path = out_dir / f"{name}.csv"
        write_csv(csv_path, run.result)
        paths.append(csv_path)
        if figures and name in FIGURES:
            paths += four_panel_figure(run.result, out_dir / name, title=FIGURES[name])
        if progress:
            m = run.metrics
            progress(f"{name}: bounces {m.bounces}, settled {m.settled}, PC onset {_fmt_s(m.pc_onset_s)}")
    metrics = {name: r.metrics for name, r in done.items()}
    (out_dir / "metrics.json").write_text(json.dumps({n: m.as_dict() for n, m in metrics.items()}, indent=1))
    paths.append(out_dir / "metrics.json")
    rows = comparison_rows(metrics)
    md_path, csv_path, md = write_comparison(rows, out_dir)
    paths += [md_path, csv_path]
    map_result = None
    if maps:
        map_result = run_maps(out_dir=out_dir, models_dir=models_dir, workers=map_workers, progress=progress,
                              controller=controller)
        paths += map_result["paths"]
    return {"runs": done, "rows": rows, "markdown": md, "paths": paths, "maps": map_result}
