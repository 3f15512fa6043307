"""The paper job's tables: the verdict rules, the measured-vs-paper comparison, the metric
sensitivity table and the Table 1 readings table (Markdown and CSV), from the runs' metrics."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

from tdpa.master.results import write_table
from tdpa.metrics import RunMetrics, pc_onset_advance
from tdpa.scenarios import READING_CELLS, READINGS, SCENARIOS, TABLE1_CELLS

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


def fmt_seconds(x: float | None) -> str:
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
        f"{(f5.po_at_pc_onset_J or 0.0) * 1e3:+.3f} mJ at the PC onset ({fmt_seconds(f5.pc_onset_s)})"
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
        f"{_yn(_faster(f6.scalars(), f5.scalars()))} (stable from {fmt_seconds(f6.stable_contact_s)} vs "
        f"{fmt_seconds(f5.stable_contact_s)})", verdict_yes_no(_faster(f6.scalars(), f5.scalars()), True))
    bn, br = metrics.get("buildup-noreset"), metrics.get("buildup-reset")
    if bn is not None and br is not None:
        delayed = br.pc_onset_s is not None and (bn.pc_onset_s is None
                                                 or bn.pc_onset_s - br.pc_onset_s >= 0.1)
        add("buildup", "PC onset at the wall delayed by banked energy without reset", "yes",
            f"{_yn(delayed)}: {fmt_seconds(bn.pc_onset_s)} vs {fmt_seconds(br.pc_onset_s)} with reset; settles: "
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


def write_md_csv(out_dir: Path, stem: str, header: Sequence[str], rows: Sequence[Sequence],
                 md_rows: Sequence[Sequence] | None = None, md_header: Sequence[str] | None = None,
                 preamble: str = "") -> tuple[Path, Path, str]:
    """``<stem>.md`` (a Markdown table, optionally after ``preamble``) and ``<stem>.csv``.

    ``rows`` hold raw values (numbers, Booleans, None, text), written in the project's one CSV
    format (:func:`tdpa.master.results.write_table`); ``md_rows`` (default ``rows``) are the Markdown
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
    return write_md_csv(Path(out_dir), "comparison", header, [[getattr(r, h) for h in header] for r in rows])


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


def write_sensitivity(tables: Mapping[str, list[dict]], out_dir: Path) -> tuple[Path, Path, str]:
    csv_rows, md_rows = sensitivity_rows(tables)
    return write_md_csv(out_dir, "metric_sensitivity",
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


def write_readings(by_reading: Mapping[str, Mapping[str, Mapping]], out_dir: Path) -> tuple[Path, Path, str]:
    records = _readings_records(by_reading)
    rows = [_readings_display(r) for r in records]
    # the summary: reading x cell -> matches, then the readings themselves
    summary = ["| reading | " + " | ".join(READING_CELLS) + " |", "|" + "---|" * (len(READING_CELLS) + 1)]
    for reading in by_reading:
        marks = {r[1]: r[9] for r in rows if r[0] == reading}
        summary.append(f"| {reading} | " + " | ".join(marks[c] for c in READING_CELLS) + " |")
    tests = "\n".join(f"- `{c}`: {CELL_DESCRIPTIONS[c]} -> {CELL_TESTS[c]}" for c in READING_CELLS)
    readings = "\n".join(f"- **{k}**: {d}" for k, (d, _v) in READINGS.items())
    same = ", ".join(c for c in READING_CELLS if c not in reset_cells())
    preamble = ("Does each cell behave as the paper describes it (yes/no), per reading:\n\n"
                + "\n".join(summary) + "\n\nReadings:\n\n" + readings
                + f"\n\n{same}: the reset is off, so every reading is the literal run (a test shows it "
                "sample for sample); they are not run again."
                + "\n\nThe test applied to each cell:\n\n" + tests + "\n\nThe runs:\n")
    md_header = ("reading", "cell", "settles", "bounces", "PC on in free motion [% of samples]",
                 "mean free-motion abs(f_pc) [N]", "resets", "stable contact from [s]", "paper", "matches")
    return write_md_csv(out_dir, "table1_readings", READINGS_COLUMNS, records, md_rows=rows,
                        md_header=md_header, preamble=preamble)


# --------------------------------------------------------------------------------------------
# The parameter maps


def reset_cells() -> list[str]:
    """The reading cells with the reset on. The readings change only the reset rule, so with the
    reset off (fig4, fig5) every reading is the literal run, sample for sample (shown by
    tests/loop/test_closed_loop.py::test_readings_do_not_change_a_run_without_reset): not run again."""
    return [c for c in READING_CELLS if SCENARIOS[c].start_values.get("controller.reset_enabled", False)]
