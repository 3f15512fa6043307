"""The main job: reproduce Section IV and Table 1 of Kim & Hannaford (2001).

Runs the named scenarios through the master, writes each run's CSV, the four-panel figures and a
measured-vs-paper comparison table (Markdown and CSV), and returns the table.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .experiments import ScenarioRun, run_scenario
from .master import write_csv
from .metrics import RunMetrics, pc_onset_advance
from .plots import four_panel_figure
from .scenarios import SCENARIOS, TABLE1_CELLS

__all__ = ["PAPER_RUNS", "ComparisonRow", "comparison_rows", "write_comparison", "run_paper"]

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


def run_paper(*, out_dir: Path | str = "results", models_dir: Path | str = "models",
              runs: tuple[str, ...] = PAPER_RUNS, figures: bool = True,
              progress: Callable[[str], None] | None = None) -> dict:
    """Run the paper's experiments and write every artefact into ``out_dir``.

    Args:
        out_dir: output folder (created): ``<run>.csv``, ``<fig>.png/.svg``, ``metrics.json``,
            ``comparison.md``, ``comparison.csv``.
        models_dir: folder with the built FMUs (build them first: :func:`cosim.build.build_fmus`).
        runs: scenario names to run.
        figures: write the four-panel figures.
        progress: called with a short message per finished run.

    Returns:
        ``{"runs": {name: ScenarioRun}, "rows": [ComparisonRow], "markdown": str, "paths": [...]}``
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    done: dict[str, ScenarioRun] = {}
    paths: list[Path] = []
    for name in runs:
        run = run_scenario(SCENARIOS[name], models_dir=models_dir)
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
    return {"runs": done, "rows": rows, "markdown": md, "paths": paths}
