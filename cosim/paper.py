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
import math
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from .experiments import ScenarioRun, run_scenario, x_wall_of
from .master import write_csv
from .metrics import PRIMARY, RunMetrics, definition_table, pc_onset_advance
from .plots import four_panel_figure, heat_map, overlay_figure
from .results import write_table
from .scenarios import READING_CELLS, READINGS, SAMPLE_TIME_S, SCENARIOS, TABLE1_CELLS, eps_of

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
# Verdicts
# --------------------------------------------------------------------------------------------

TOLERANCE = 0.25  # "matches": the measured number within +-25 % of the paper's


def verdict_number(measured: float | None, paper: float, *, trend_holds: bool) -> str:
    """``"matches"`` when ``measured`` is within ``TOLERANCE`` (25 %) of ``paper``; else
    ``"same trend"`` when the ordering claim behind the number holds (``trend_holds``); else
    ``"differs"`` (also when nothing was measured)."""
    if measured is not None and math.isfinite(measured) \
            and abs(measured - paper) <= TOLERANCE * abs(paper) + 1e-12:
        return "matches"
    return "same trend" if trend_holds and measured is not None else "differs"


def verdict_yes_no(measured: bool, paper: bool, *, trend_holds: bool = False) -> str:
    """``"matches"`` when the measured yes/no is the paper's; else ``"same trend"`` when a weaker
    ordering claim still holds (``trend_holds``); else ``"differs"``."""
    if bool(measured) == bool(paper):
        return "matches"
    return "same trend" if trend_holds else "differs"


@dataclass(frozen=True)
class ComparisonRow:
    experiment: str
    quantity: str
    paper: str
    measured: str
    verdict: str  # "matches", "same trend", "differs"


def _fmt_s(x: float | None) -> str:
    return "never" if x is None else f"{x:.3f} s"


def _yn(x: bool) -> str:
    return "yes" if x else "no"


def _po_trend(m: RunMetrics) -> tuple[bool, bool, str]:
    """Fig. 4's "initially positive, but grew to more and more negative values with each
    contact": (holds, holds for most contacts, measured text)."""
    po = list(m.po_end_of_episode_J)
    after = po[m.passive_bounces:]
    pairs = list(zip(after[:-1], after[1:], strict=True))
    dec = sum(1 for a, b in pairs if b < a)
    starts_positive = bool(po) and po[0] > 0.0
    ends_negative = bool(po) and po[-1] < 0.0
    holds = starts_positive and ends_negative and bool(pairs) and dec == len(pairs)
    most = starts_positive and ends_negative and bool(pairs) and dec >= 0.5 * len(pairs)
    head = ", ".join(f"{e * 1e3:+.2f}" for e in po[:8])
    text = (f"{head}{', ...' if len(po) > 8 else ''} mJ; after bounce {m.passive_bounces} it falls at "
            f"{dec} of {len(pairs)} contacts; last {po[-1] * 1e3:.1f} mJ" if po else "no contact")
    return holds, most, text


def _faster(m: Mapping, ref: Mapping | None) -> bool:
    """``m`` reaches a stable contact, and sooner than ``ref`` (or ``ref`` never does)."""
    if not m["settled"]:
        return False
    if ref is None or not ref["settled"]:
        return True
    return m["stable_contact_s"] < ref["stable_contact_s"]


PC_ON_IN_FREE_MOTION_PCT = 50.0  # "the PC was operating all the time": in most free-motion samples

# cell -> the paper's description of it
CELL_DESCRIPTIONS: dict[str, str] = {
    **{f"table1-{case}": outcome for case, _f, _n, outcome in TABLE1_CELLS},
    "fig4": "the contact was unstable (force pulses)",
    "fig5": "a stable contact was achieved",
    "fig6": "stable contact; transient shorter than Fig. 5's (8 vs 13 bounces)",
}
# cell -> the test applied to a run of it
CELL_TESTS: dict[str, str] = {
    "table1-case1": f"PC acts in >= {PC_ON_IN_FREE_MOTION_PCT:.0f} % of the free-motion samples",
    "table1-case2": f"PC acts in >= {PC_ON_IN_FREE_MOTION_PCT:.0f} % of the free-motion samples",
    "table1-good": f"settles; PC acts in < {PC_ON_IN_FREE_MOTION_PCT:.0f} % of the free-motion samples",
    "table1-case3": "does not settle, or settles later than the good cell",
    "table1-case4": "does not settle, or settles later than the good cell",
    "fig4": "does not settle",
    "fig5": "settles",
    "fig6": "settles sooner than fig5, with fewer bounces",
}


def cell_matches(cell: str, m: Mapping, same_reading: Mapping[str, Mapping]) -> bool:
    """Whether a run of ``cell`` behaves as the paper describes that cell (:data:`CELL_TESTS`).

    ``m`` and the values of ``same_reading`` (the other cells' runs under the same reading, keyed
    by cell) are metric mappings (:meth:`RunMetrics.scalars` or a sweep row).
    """
    pc_on = m["free_motion_pc_pct"] >= PC_ON_IN_FREE_MOTION_PCT
    if cell in ("table1-case1", "table1-case2"):
        return pc_on
    if cell == "table1-good":
        return bool(m["settled"]) and not pc_on
    if cell in ("table1-case3", "table1-case4"):
        good = same_reading.get("table1-good")
        return (not m["settled"]) or (good is not None and good["settled"]
                                      and m["stable_contact_s"] > good["stable_contact_s"])
    if cell == "fig4":
        return not m["settled"]
    if cell == "fig5":
        return bool(m["settled"])
    if cell == "fig6":
        f5 = same_reading.get("fig5")
        return _faster(m, f5) and (f5 is None or m["bounces"] < f5["bounces"])
    raise KeyError(f"unknown cell {cell!r}; known: {', '.join(CELL_TESTS)}")


def comparison_rows(metrics: Mapping[str, RunMetrics]) -> list[ComparisonRow]:
    """The measured-vs-paper table, every quantity under its primary definition
    (:data:`tdpa.metrics.PRIMARY`), verdicts by :func:`verdict_number` / :func:`verdict_yes_no`."""
    rows: list[ComparisonRow] = []

    def add(*a):
        rows.append(ComparisonRow(*a))

    f4, f5, f6 = metrics["fig4"], metrics["fig5"], metrics["fig6"]
    add("fig4", "contact settles", "no (force pulses keep coming)", _yn(f4.settled),
        verdict_yes_no(f4.settled, False))
    add("fig4", "passive bounces (PO rise over the bounce)", "2", str(f4.passive_bounces),
        verdict_number(f4.passive_bounces, 2, trend_holds=1 <= f4.passive_bounces < f4.episodes))
    holds, most, text = _po_trend(f4)
    add("fig4", "PO at the end of each contact", "initially positive, more negative with each contact",
        text, verdict_yes_no(holds, True, trend_holds=most))
    add("fig5", "contact settles", "yes", _yn(f5.settled), verdict_yes_no(f5.settled, True))
    add("fig5", "passive bounces (PO rise over the bounce)", "1", str(f5.passive_bounces),
        verdict_number(f5.passive_bounces, 1, trend_holds=f5.passive_bounces >= 1))
    add("fig5", "bounces (force pulses)", "about 13", str(f5.bounces),
        verdict_number(f5.bounces, 13, trend_holds=f5.settled and f6.bounces < f5.bounces))
    add("fig5", "bounces before the PC starts", "8", str(f5.bounces_before_pc),
        verdict_number(f5.bounces_before_pc, 8, trend_holds=f5.bounces_before_pc is not None
                       and f5.bounces_before_pc >= max(1, f5.passive_bounces)))
    spent = (f5.pc_onset_s is not None and f5.po_at_pc_onset_J is not None and f5.po_at_pc_onset_J <= 0.0
             and bool(f5.po_end_of_episode_J) and f5.po_end_of_episode_J[0] > 0.0)
    add("fig5", "PC starts only after the PO build-up is spent", "yes",
        f"{_yn(spent)}: PO {f5.po_end_of_episode_J[0] * 1e3:+.1f} mJ after bounce 1, "
        f"{(f5.po_at_pc_onset_J or 0.0) * 1e3:+.3f} mJ at the PC onset ({_fmt_s(f5.pc_onset_s)})"
        if f5.po_end_of_episode_J else "no contact", verdict_yes_no(spent, True))
    add("fig6", "contact settles", "yes", _yn(f6.settled), verdict_yes_no(f6.settled, True))
    add("fig6", "bounces (force pulses)", "about 8", str(f6.bounces),
        verdict_number(f6.bounces, 8, trend_holds=f6.settled and f6.bounces < f5.bounces))
    add("fig6", "PO reset after the first and second bounce", "yes",
        f"{_yn(f6.resets_after_first_bounces == 2)} ({f6.resets} resets in all)",
        verdict_yes_no(f6.resets_after_first_bounces == 2, True))
    adv = pc_onset_advance(f5, f6)
    add("fig6 vs fig5", "PC onset advance by the reset", "about 0.2 s",
        "n/a" if adv is None else f"{adv:.3f} s",
        verdict_number(adv, 0.2, trend_holds=adv is not None and adv > 0.0))
    add("fig6 vs fig5", "fewer bounces with reset", "yes (8 vs 13)", f"{_yn(f6.bounces < f5.bounces)} "
        f"({f6.bounces} vs {f5.bounces})", verdict_yes_no(f6.bounces < f5.bounces, True))
    add("fig6 vs fig5", "shorter contact transient", "yes",
        f"{_yn(_faster(f6.scalars(), f5.scalars()))} (stable from {_fmt_s(f6.stable_contact_s)} vs "
        f"{_fmt_s(f5.stable_contact_s)})", verdict_yes_no(_faster(f6.scalars(), f5.scalars()), True))
    bn, br = metrics.get("buildup-noreset"), metrics.get("buildup-reset")
    if bn is not None and br is not None:
        delayed = br.pc_onset_s is not None and (bn.pc_onset_s is None
                                                 or bn.pc_onset_s - br.pc_onset_s >= 0.1)
        add("buildup", "PC onset at the wall delayed by banked energy without reset", "yes",
            f"{_yn(delayed)}: {_fmt_s(bn.pc_onset_s)} vs {_fmt_s(br.pc_onset_s)} with reset; settles: "
            f"{_yn(bn.settled)} vs {_yn(br.settled)}", verdict_yes_no(delayed, True))
    literal = {n: m.scalars() for n, m in metrics.items()}
    for case, eps_frac, tau_samples, outcome in TABLE1_CELLS:
        m = metrics.get(f"table1-{case}")
        if m is None:
            continue
        add(f"table1 {case} (eps={eps_frac:g} Fmax, tau={tau_samples} T)", "outcome", outcome,
            f"settles: {_yn(m.settled)}, bounces {m.bounces}, resets {m.resets}, PC on in "
            f"{m.free_motion_pc_pct:.0f} % of free motion", verdict_yes_no(
                cell_matches(f"table1-{case}", literal[f"table1-{case}"], literal), True))
    return rows


# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------


def _write_table(out_dir: Path, stem: str, header: Sequence[str], rows: Sequence[Sequence],
                 md_rows: Sequence[Sequence] | None = None, md_header: Sequence[str] | None = None,
                 preamble: str = "") -> tuple[Path, Path, str]:
    """``<stem>.md`` (a Markdown table, optionally after ``preamble``) and ``<stem>.csv``.

    ``rows`` hold raw values (numbers, Booleans, None, text), written in the project's one CSV
    format (:func:`tdpa.results.write_table`); ``md_rows`` (default ``rows``) are the Markdown
    table's human-formatted cells."""
    out_dir.mkdir(parents=True, exist_ok=True)
    mh = list(md_header or header)
    lines = ["| " + " | ".join(mh) + " |", "|" + "---|" * len(mh)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in (md_rows if md_rows is not None else rows)]
    md = (preamble + "\n" if preamble else "") + "\n".join(lines) + "\n"
    md_path = out_dir / f"{stem}.md"
    md_path.write_text(md)
    csv_path = write_table(out_dir / f"{stem}.csv", header,
                           (dict(zip(header, r, strict=True)) for r in rows))
    return md_path, csv_path, md


def write_comparison(rows: list[ComparisonRow], out_dir: Path) -> tuple[Path, Path, str]:
    """Write comparison.md and comparison.csv; returns their paths and the Markdown text."""
    header = ("experiment", "quantity", "paper", "measured", "verdict")
    return _write_table(Path(out_dir), "comparison", header, [[getattr(r, h) for h in header] for r in rows])


SENSITIVITY_RUNS = ("fig4", "fig5", "fig6")
SENSITIVITY_PAPER = {
    "bounces": "fig5: about 13; fig6: about 8",
    "passive bounces": "fig4: 2; fig5: 1",
    "PC onset": "fig5: after 8 bounces; fig6: about 0.2 s sooner",
}


def sensitivity_rows(tables: Mapping[str, list[dict]]) -> tuple[list[list], list[list]]:
    """(CSV rows, Markdown rows) of the sensitivity table from :func:`definition_table` of each
    of fig4/fig5/fig6. CSV: one row per quantity, definition, threshold and run; Markdown: one
    row per definition and threshold, a column per run (PC onsets with the number of primary
    bounces before them, fig6's also with its advance over fig5)."""
    csv_rows, md_rows = [], []
    base = tables[SENSITIVITY_RUNS[0]]
    for i, d in enumerate(base):
        cells = []
        for run in SENSITIVITY_RUNS:
            r = tables[run][i]
            csv_rows.append([d["quantity"], d["definition"], d["threshold"], "yes" if d["primary"] else None,
                             run, r["value"], r.get("bounces_before")])
            if d["quantity"] == "PC onset":
                if r["value"] is None:
                    cell = "never"
                else:
                    cell = f"{r['value']:.3f} s ({r['bounces_before']})"
                    f5 = tables["fig5"][i]["value"]
                    if run == "fig6" and f5 is not None:
                        cell += f"; {f5 - r['value']:.3f} s sooner"
            else:
                cell = str(r["value"])
            cells.append(cell)
        name = f"**{d['definition']}** (primary)" if d["primary"] else d["definition"]
        md_rows.append([d["quantity"], name, d["threshold"], *cells, SENSITIVITY_PAPER[d["quantity"]]])
    return csv_rows, md_rows


def _write_sensitivity(tables: Mapping[str, list[dict]], out_dir: Path) -> tuple[Path, Path, str]:
    csv_rows, md_rows = sensitivity_rows(tables)
    return _write_table(out_dir, "metric_sensitivity",
                        ("quantity", "definition", "threshold", "primary", "run", "value", "bounces_before"),
                        csv_rows, md_rows=md_rows,
                        md_header=("quantity", "definition", "threshold", *SENSITIVITY_RUNS, "paper"))


READINGS_COLUMNS: tuple[str, ...] = ("reading", "cell", "settles", "bounces", "free_motion_pc_pct",
                                     "free_motion_pc_mean_N", "resets", "stable_contact_s", "paper",
                                     "matches")


def _readings_records(by_reading: Mapping[str, Mapping[str, Mapping]]) -> list[list]:
    """The rows of :func:`readings_rows` as raw values (Booleans, numbers, None), the CSV's."""
    rows = []
    for reading, runs in by_reading.items():
        for cell in READING_CELLS:
            m = runs[cell]
            rows.append([reading, cell, bool(m["settled"]), m["bounces"], m["free_motion_pc_pct"],
                         m["free_motion_pc_mean_N"], m["resets"], m["stable_contact_s"],
                         CELL_DESCRIPTIONS[cell], bool(cell_matches(cell, m, runs))])
    return rows


def _readings_display(row: Sequence) -> list:
    reading, cell, settles, bounces, pct, mean, resets, stable, paper, matches = row
    return [reading, cell, _yn(settles), bounces, f"{pct:.1f}", f"{mean:.3f}", resets,
            "" if stable is None else f"{stable:.3f}", paper, _yn(matches)]


def readings_rows(by_reading: Mapping[str, Mapping[str, Mapping]]) -> list[list]:
    """One row per reading and cell, formatted for the Markdown table: ``[reading, cell,
    settles, bounces, free-motion PC %, mean free-motion |f_pc| N, resets, stable contact s,
    description, matches]``."""
    return [_readings_display(r) for r in _readings_records(by_reading)]


def _write_readings(by_reading: Mapping[str, Mapping[str, Mapping]], out_dir: Path) -> tuple[Path, Path, str]:
    records = _readings_records(by_reading)
    rows = [_readings_display(r) for r in records]
    # the summary: reading x cell -> matches, then the readings themselves
    summary = ["| reading | " + " | ".join(READING_CELLS) + " |", "|" + "---|" * (len(READING_CELLS) + 1)]
    for reading in by_reading:
        marks = {r[1]: r[9] for r in rows if r[0] == reading}
        summary.append(f"| {reading} | " + " | ".join(marks[c] for c in READING_CELLS) + " |")
    tests = "\n".join(f"- `{c}`: {CELL_DESCRIPTIONS[c]} -> {CELL_TESTS[c]}" for c in READING_CELLS)
    readings = "\n".join(f"- **{k}**: {d}" for k, (d, _v) in READINGS.items())
    same = ", ".join(c for c in READING_CELLS if c not in _reset_cells())
    preamble = ("Does each cell behave as the paper describes it (yes/no), per reading:\n\n"
                + "\n".join(summary) + "\n\nReadings:\n\n" + readings
                + f"\n\n{same}: the reset is off, so every reading is the literal run (a test shows it "
                "sample for sample); they are not run again."
                + "\n\nThe test applied to each cell:\n\n" + tests + "\n\nThe runs:\n")
    md_header = ("reading", "cell", "settles", "bounces", "PC on in free motion [% of samples]",
                 "mean free-motion abs(f_pc) [N]", "resets", "stable contact from [s]", "paper", "matches")
    return _write_table(out_dir, "table1_readings", READINGS_COLUMNS, records, md_rows=rows,
                        md_header=md_header, preamble=preamble)


# --------------------------------------------------------------------------------------------
# The parameter maps
# --------------------------------------------------------------------------------------------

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
ADVANCE_CLAIM_S = 0.1  # issue 4: the PC starts at least 100 ms earlier with reset

# eps x tau heat maps: metric -> (file suffix, title, colour-bar label, scale, cell format)
EPS_TAU_HEAT_MAPS: dict[str, tuple[str, str, str, float, str]] = {
    "bounces": ("bounces", f"bounces ({PRIMARY['bounces'][0]})", "bounces", 1.0, "{:.0f}"),
    "pc_onset_s": ("pc_onset", f"PC onset ({PRIMARY['PC onset'][0]})", "PC onset [ms]", 1e3, "{:.0f}"),
    "free_motion_pc_energy_J": ("free_motion_pc", "energy the PC dissipated in free motion",
                                "free-motion PC dissipation [mJ]", 1e3, "{:.2f}"),
    "settled": ("settled", "contact settled (1) or not (0)", "settled", 1.0, "{:.0f}"),
}


def _map_executor(workers: int | None, say: Callable[[str], None]):
    """Local Dask workers when dask is installed and they start; else the serial executor."""
    from .sweep import DaskExecutor, SerialExecutor, dask_available

    if workers == 0 or not dask_available():
        return SerialExecutor()
    n = workers if workers is not None else max(1, min(os.cpu_count() or 1, 4))
    try:
        return DaskExecutor(workers=n, start_timeout=60.0)
    except Exception as e:  # a CI box that cannot start worker processes: run serially
        say(f"Dask workers did not start ({type(e).__name__}: {e}); running serially")
        return SerialExecutor()


def _sweep_robust(points, executor, say, abort: threading.Event | None = None, **kwargs):
    """run_sweep on ``executor``; if the cluster fails mid-way, finish serially (resuming),
    unless ``abort`` is set (the main job is stopping and closed the cluster itself)."""
    from .sweep import SerialExecutor, SweepDefinitionError, run_sweep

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


def _sweeps(out_dir: Path, models_dir, executor, say, *, maps: bool, readings: bool, quick: bool,
            abort: threading.Event | None = None, controller: str = "python", plant: str = "python") -> dict:
    """The metric-only runs, on ``executor``: the readings (I1..I3 x cells) and the two maps."""
    out: dict = {}
    if readings:
        pts = []
        for _name, (_d, values) in READINGS.items():
            if not values:  # the literal reading is the main runs themselves
                continue
            for cell in _reset_cells():
                pts.append({"scenario": cell, "controller.reset_signal": 0, "controller.reset_order": 0,
                            "plant.reset_noise": 0.0, **values})
        res = _sweep_robust(pts, executor, say, abort, out=out_dir / "table1_readings_runs.csv",
                            models_dir=models_dir, controller=controller, plant=plant)
        say(f"readings: {res.total} runs {res.executor} in {res.wall_s:.1f} s")
        out["readings"] = res
    if maps:
        eps_values, tau_values, v_values, gap_values = _map_axes(quick)
        eps_points = [{"controller.eps": e, "controller.tau": t} for e in eps_values for t in tau_values]
        app_points = [{"scenario": s, "plant.v_approach": v, "plant.gap": g}
                      for s in ("fig5", "fig6") for v in v_values for g in gap_values]
        eps = _sweep_robust(eps_points, executor, say, abort, out=out_dir / "eps_tau_map.csv",
                            scenario="fig6", models_dir=models_dir, controller=controller, plant=plant)
        say(f"eps x tau map: {eps.total} fig6 runs {eps.executor} in {eps.wall_s:.1f} s")
        app = _sweep_robust(app_points, executor, say, abort, out=out_dir / "approach_map.csv",
                            scenario="fig5", models_dir=models_dir, controller=controller, plant=plant)
        say(f"approach map: {app.total} fig5/fig6 runs {app.executor} in {app.wall_s:.1f} s")
        out["eps_tau"], out["approach"] = eps, app
    return out


def _reset_cells() -> list[str]:
    """The reading cells with the reset on. The readings change only the reset rule, so with the
    reset off (fig4, fig5) every reading is the literal run, sample for sample (shown by
    tests/test_closed_loop.py::test_readings_do_not_change_a_run_without_reset): not run again."""
    return [c for c in READING_CELLS if SCENARIOS[c].start_values.get("controller.reset_enabled", False)]


def _readings_by_cell(res, literal: Mapping[str, Mapping]) -> dict[str, dict[str, Mapping]]:
    """``{reading: {cell: metrics}}`` from the readings sweep and the literal main runs."""
    by: dict[str, dict[str, Mapping]] = {"literal": {c: literal[c] for c in READING_CELLS}}
    for name, (_d, values) in READINGS.items():
        if not values:
            continue
        runs = {c: literal[c] for c in READING_CELLS if c not in _reset_cells()}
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
    from .sweep import grid_values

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


def _draw_maps(eps, app, out_dir: Path, say, quick: bool) -> dict:
    """Heat maps and the summaries of the two map sweeps."""
    from .sweep import grid_values

    eps_values, tau_values, v_values, gap_values = _map_axes(quick)
    paths: list[Path] = [eps.table_path, app.table_path]
    marks = [(eps_of(frac), n * SAMPLE_TIME_S, case) for case, frac, n, _ in TABLE1_CELLS]
    ok_rows = [r for r in eps.rows if not r.get("error")]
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
    ``controller``, ``plant``: the controller and plant FMUs, "python" (pythonfmu) or "native" (C).

    Returns:
        ``{"eps_tau": {...}, "approach": {...}, "paths": [...], "markdown": str, "executor": str}``
        (values are lists indexed ``[i_tau][i_eps]`` and ``[i_gap][i_v]``, None where undefined).
    """
    say = progress or (lambda m: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    executor = _map_executor(workers, say)
    try:
        res = _sweeps(out_dir, models_dir, executor, say, maps=True, readings=False, quick=quick,
                      controller=controller, plant=plant)
        where = executor.describe()
    finally:
        executor.close()
    out = _draw_maps(res["eps_tau"], res["approach"], out_dir, say, quick)
    out["executor"] = where
    return out


# --------------------------------------------------------------------------------------------
# The main job
# --------------------------------------------------------------------------------------------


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
            ``approach_map-pc_onset_advance.png`` and ``maps.md``.
        models_dir: folder with the built FMUs (build them first: :func:`tdpa.build.build_fmus`).
        runs: scenario names to run (the comparison needs fig4, fig5 and fig6; the readings need
            the Table 1 cells too).
        figures: write the four-panel figures and the overlay.
        progress: called with a short message per finished run or sweep.
        maps: also run the eps x tau map and the approach-speed x gap map (see :func:`run_maps`).
        map_workers: Dask worker processes for the readings and maps (None: one per core, or
            serial when both FMUs are native: a run then takes about 15 ms, less than Dask's
            cluster start and per-task cost; 0: serial).
        readings: also run Table 1's readings I1..I3.
        quick: small maps (3 x 3 and 2 x 1) and no SVG figures; every table is the full job's.
        controller: the controller FMU, "python" (pythonfmu) or "native" (C).
        plant: the plant FMU, "python" (pythonfmu) or "native" (C).

    Returns:
        ``{"runs": {name: ScenarioRun}, "rows": [ComparisonRow], "markdown": str,
        "sensitivity": str, "readings": str or None, "paths": [...], "maps": {...} or None}``
    """
    say = progress or (lambda m: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    from .sweep import dask_available

    if map_workers is None and controller == plant == "native":
        map_workers = 0
    background = None
    pool = None
    executors: list = []  # the executor of the sweeps, once started
    abort = threading.Event()

    def sweeps_on_workers() -> dict:
        executors.append(_map_executor(map_workers, say))  # starting the cluster takes a while
        if abort.is_set():
            raise RuntimeError("the main job stopped")
        return _sweeps(out_dir, models_dir, executors[0], say, maps=maps, readings=readings, quick=quick,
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
                paths += four_panel_figure(run.result, out_dir / name, title=FIGURES[name],
                                           formats=("png",) if quick else ("png", "svg"))
            m = run.metrics
            say(f"{name}: bounces {m.bounces}, settled {m.settled}, PC onset {_fmt_s(m.pc_onset_s)}")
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
        s_md_path, s_csv_path, s_md = _write_sensitivity(tables, out_dir)
        paths += [s_md_path, s_csv_path]
        if figures:
            onsets = {n: done[n].metrics.pc_onset_s for n in ("fig5", "fig6")}
            paths.append(overlay_figure({FIGURES[n]: done[n].result for n in ("fig5", "fig6")},
                                        {FIGURES[n]: onsets[n] for n in ("fig5", "fig6")},
                                        out_dir / "fig5_vs_fig6.png",
                                        title="Fig. 5 (no reset) and Fig. 6 (reset) overlaid; "
                                              "dashed: PC onset"))
        if background is not None:
            sweeps = background.result()
        elif maps or readings:  # no Dask: the sweeps run serially, after the main runs
            executors.append(_map_executor(0, say))
            sweeps = _sweeps(out_dir, models_dir, executors[0], say, maps=maps, readings=readings,
                             quick=quick, controller=controller, plant=plant)
        else:
            sweeps = {}
    except BaseException:
        abort.set()  # Ctrl-C or a failed run: stop the workers instead of finishing the sweeps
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
    r_md = None
    if readings:
        by_reading = _readings_by_cell(sweeps["readings"], {n: m.scalars() for n, m in metrics.items()})
        r_md_path, r_csv_path, r_md = _write_readings(by_reading, out_dir)
        paths += [sweeps["readings"].table_path, r_md_path, r_csv_path]
    map_result = None
    if maps:
        map_result = _draw_maps(sweeps["eps_tau"], sweeps["approach"], out_dir, say, quick)
        paths += map_result["paths"]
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
    from .sweep import read_table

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
