"""Metric and verdict functions on constructed signals with known answers (no FMU, no run).

Every metric a claim of the comparison depends on is checked here on a signal built so that the
answer is known by hand, with the boundary of each threshold approached from both sides; the
verdict functions are checked so that a verdict that always said "matches" (or never did) fails.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from tdpa.metrics import (
    RunMetrics,
    bounces_before,
    contact_episodes,
    definition_table,
    episode_of,
    force_pulses,
    free_motion_pc_activity,
    free_motion_pc_energy,
    passive_bounces_by_rise,
    passive_bounces_by_sign,
    pc_onset_advance,
    pc_onset_index,
    pc_onset_relative_index,
    po_end_of_episodes,
    po_negative_index,
    resets_after_bounces,
    run_metrics,
    settled,
    visible_bounces,
)
from tdpa.paper import cell_matches, comparison_rows, verdict_number, verdict_yes_no

DT = 1e-3


def _t(n: int) -> np.ndarray:
    return np.arange(n) * DT


# --------------------------------------------------------------------------------------------
# episodes, bounces
# --------------------------------------------------------------------------------------------


def test_episodes_merge_one_sample_gaps_and_split_two_sample_gaps():
    c = np.array([0, 1, 1, 0, 1, 1, 0, 0, 1, 0, 0, 0], dtype=bool)
    # a 1-sample gap merges (encoder chatter); a 2-sample gap (2 ms) separates
    assert contact_episodes(c, _t(12)) == [(1, 5), (8, 8)]
    assert contact_episodes(np.zeros(5, bool), _t(5)) == []


def test_visible_bounces_merge_across_low_flights_only():
    episodes = [(2, 3), (6, 7), (10, 11)]
    x = np.zeros(14)
    x[4:6] = -0.05e-3  # a 0.05 mm flight: not visible at 0.1 mm
    x[8:10] = [-0.1e-3, -0.3e-3]  # a 0.3 mm flight
    assert visible_bounces(episodes, x, height_m=0.1e-3) == [(2, 7), (10, 11)]
    assert visible_bounces(episodes, x, height_m=0.05e-3) == episodes  # the boundary counts
    assert visible_bounces(episodes, x, height_m=0.051e-3) == [(2, 7), (10, 11)]
    assert len(visible_bounces(episodes, x, height_m=1e-3)) == 1
    # the wall position shifts the height
    assert visible_bounces(episodes, x + 0.2e-3, x_wall_m=0.2e-3, height_m=0.1e-3) == [(2, 7), (10, 11)]


def test_force_pulses_count_peaks_against_the_first_peak():
    episodes = [(0, 1), (3, 4), (6, 7), (9, 9)]
    f = np.zeros(10)
    f[[1, 3, 7, 9]] = [-10.0, 0.5, 2.0, 1.99]  # the sign does not matter
    assert force_pulses(episodes, f, fraction=0.2) == [(0, 1), (6, 7)]
    assert force_pulses(episodes, f, fraction=0.198) == [(0, 1), (6, 7), (9, 9)]
    assert force_pulses(episodes, f, fraction=0.05) == episodes
    assert force_pulses([], f) == []


def test_bounces_before_counts_bounces_that_ended():
    b = [(2, 4), (7, 9), (12, 20)]
    assert bounces_before(None, b) is None
    assert bounces_before(4, b) == 0  # still in the first bounce
    assert bounces_before(5, b) == 1
    assert bounces_before(13, b) == 2
    assert bounces_before(21, b) == 3


def test_episode_of_is_one_based_and_inclusive():
    eps = [(2, 4), (7, 9)]
    assert [episode_of(r, eps) for r in (1, 2, 4, 5, 7, 9, 10)] == [None, 1, 1, None, 2, 2, None]
    assert episode_of(None, eps) is None


# --------------------------------------------------------------------------------------------
# settled
# --------------------------------------------------------------------------------------------


def test_settled_needs_continuous_contact_and_a_quiet_force_in_the_last_window():
    n = 1001  # 1 s
    t = _t(n)
    c = np.ones(n, bool)
    f = np.full(n, 5.0)
    f[-100] = 5.0 + 0.999  # peak-to-peak just under 1 N
    assert settled(c, f, t)
    f[-100] = 5.0 + 1.0  # at the limit: not below it
    assert not settled(c, f, t)
    f[-100] = 5.0
    c[-3] = False  # one sample out of contact
    assert not settled(c, f, t)
    c[-3] = True
    c[: n - 500] = False  # bouncing before the window does not matter
    f[100] = 80.0
    assert settled(c, f, t)
    assert not settled(c[:400], f[:400], t[:400])  # shorter than the window


# --------------------------------------------------------------------------------------------
# PC onset
# --------------------------------------------------------------------------------------------


def test_pc_onset_index_needs_contact_the_force_level_and_the_first_row():
    f = np.array([0.0, 0.6, 0.49, 0.5, 0.7, 3.0])
    c = np.array([1, 0, 1, 1, 1, 1], dtype=bool)
    assert pc_onset_index(f, c) == 3  # 0.6 N is out of contact; 0.49 N is below 0.5 N
    assert pc_onset_index(f, c, first_row=4) == 4
    assert pc_onset_index(f, c, force_N=2.0) == 5
    assert pc_onset_index(f, c, force_N=5.0) is None


def test_pc_onset_relative_index_uses_the_peak_of_the_whole_run():
    f = np.array([0.0, 1.2, 0.0, 0.99, 1.0, 0.0, -10.0, 0.0])
    assert pc_onset_relative_index(f) == 1
    assert pc_onset_relative_index(f, first_row=2) == 4  # 0.99 < 10 % of 10 N <= 1.0
    assert pc_onset_relative_index(f, first_row=2, fraction=0.5) == 6
    assert pc_onset_relative_index(np.zeros(5)) is None


def test_po_negative_index_only_with_the_pc():
    E = np.array([0.0, 1e-3, 0.0, -1e-9, -1.0])
    assert po_negative_index(E) == 3  # exactly 0 is not negative
    assert po_negative_index(E, first_row=4) == 4
    assert po_negative_index(E, pc_enabled=False) is None
    assert po_negative_index(np.ones(3)) is None


# --------------------------------------------------------------------------------------------
# passive bounces, PO per episode, resets
# --------------------------------------------------------------------------------------------


def _three_bounces():
    # bounce i = contact episode + the flight after it; the PO rises over bounces 1 and 2, falls
    # over bounce 3 but stays positive until bounce 4, where it ends negative
    episodes = [(1, 2), (4, 5), (7, 8), (10, 11)]
    E = np.array([0.0, 5.0, 4.0, 4.0, 6.0, 4.5, 4.5, 3.0, 2.0, 2.0, 0.5, -1.0, -1.0])
    return episodes, E


def test_passive_bounces_by_rise_and_by_sign_differ_as_constructed():
    episodes, E = _three_bounces()
    # rises: bounce 1: 4.0 - 0 >= 0, bounce 2: 4.5 - 4.0 >= 0, bounce 3: 2.0 - 4.5 < 0
    assert passive_bounces_by_rise(E, episodes) == 2
    assert po_end_of_episodes(E, episodes) == [4.0, 4.5, 2.0, -1.0]
    assert passive_bounces_by_sign(E, episodes) == 3
    E2 = E.copy()
    E2[3] = -0.001  # the end of bounce 1's flight below the PO before it: active from bounce 1
    assert passive_bounces_by_rise(E2, episodes) == 0
    assert passive_bounces_by_rise(E, []) == 0 and passive_bounces_by_sign(E, []) == 0


def test_a_flat_po_over_a_bounce_is_passive():
    episodes = [(1, 1), (3, 3)]
    E = np.array([0.0, 2.0, 2.0, 2.0, 1.0])
    assert passive_bounces_by_rise(E, episodes) == 1  # rise 2 - 0 and then 1 - 2 < 0


def test_resets_after_bounces_finds_the_flights_with_a_reset():
    bounces = [(1, 2), (5, 6), (9, 10)]
    r = np.array([0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 2, 2])
    assert resets_after_bounces(r, bounces) == [1, 3]  # none between bounces 2 and 3


# --------------------------------------------------------------------------------------------
# free motion
# --------------------------------------------------------------------------------------------


def test_free_motion_pc_energy_sums_the_increments_out_of_contact():
    E_pc = np.array([0.5, 0.5, 1.5, 1.75, 3.75, 4.0])  # increments 0.5, 0, 1, 0.25, 2, 0.25
    c = np.array([0, 1, 1, 0, 1, 0], dtype=bool)
    assert free_motion_pc_energy(E_pc, c) == pytest.approx(0.5 + 0.25 + 0.25, abs=1e-15)
    assert free_motion_pc_energy(E_pc, np.ones(6, bool)) == 0.0


def test_free_motion_pc_activity_share_and_mean():
    f = np.array([1.0, 0.0, -0.5, 9.0, 0.0])
    c = np.array([0, 0, 0, 1, 0], dtype=bool)  # free motion: 1.0, 0.0, -0.5, 0.0
    pct, mean = free_motion_pc_activity(f, c)
    assert pct == pytest.approx(50.0) and mean == pytest.approx(1.5 / 4)
    assert free_motion_pc_activity(f, np.ones(5, bool)) == (0.0, 0.0)


# --------------------------------------------------------------------------------------------
# run_metrics and the definition table on one constructed run
# --------------------------------------------------------------------------------------------


def _constructed_run():
    """Two big impacts and a small one 20 % of the first, then a settled contact from row 40."""
    n = 700
    contact = np.zeros(n, bool)
    for a, b in ((5, 9), (15, 19), (25, 27), (40, n - 1)):
        contact[a:b + 1] = True
    f = np.where(contact, 5.0, 0.0)
    f[7], f[17], f[26] = 50.0, 30.0, 10.0
    x = np.where(contact, 1e-5, -0.5e-3)
    x[28:40] = -0.05e-3  # the flight before the final contact is low
    E = np.zeros(n)
    E[5:] = 0.01
    E[15:] = 0.012  # bounce 2 rises
    E[25:] = 0.008  # bounce 3 falls
    E[45:] = -0.001
    f_pc = np.zeros(n)
    f_pc[45:] = 0.05
    f_pc[46] = 2.0  # the peak: onset at 10 % = 0.2 N -> row 46
    f_pc[10:12] = 0.01  # out of contact after bounce 1
    E_pc = np.cumsum(np.abs(f_pc)) * 1e-6
    resets = np.zeros(n, int)
    resets[12:] = 1
    return {"time": _t(n), "plant.in_contact": contact, "plant.f_ve": f, "plant.f_applied": f,
            "plant.x_true": x, "controller.f_pc": f_pc, "controller.E_obs": E, "controller.E_pc": E_pc,
            "controller.reset_count": resets}


def test_run_metrics_of_a_constructed_run():
    m = run_metrics(_constructed_run())
    # 10 % of the 50 N first peak is 5 N: the 10 N pulse and the 5 N final contact count; the
    # flight before the final contact is 0.05 mm high, so in the position plot they are one bounce
    assert (m.episodes, m.bounces, m.visible_bounces) == (4, 4, 3)
    assert m.first_contact_s == pytest.approx(0.005)
    assert m.settled and m.stable_contact_s == pytest.approx(0.040)
    assert m.pc_onset_s == pytest.approx(0.046)
    assert m.bounces_before_pc == 3 and m.po_at_pc_onset_J == -0.001
    assert (m.passive_bounces, m.passive_bounces_sign) == (2, 3)
    assert m.resets == 1 and m.resets_after_first_bounces == 1
    assert m.po_end_of_episode_J == (0.01, 0.012, 0.008, -0.001)
    assert m.free_motion_pc_pct == pytest.approx(100 * 2 / (700 - 5 - 5 - 3 - 660))
    later = replace(m, pc_onset_s=0.3)
    assert pc_onset_advance(later, m) == pytest.approx(0.254)
    assert pc_onset_advance(replace(m, pc_onset_s=None), m) is None


def test_definition_table_primary_rows_are_the_run_metrics():
    res = _constructed_run()
    m = run_metrics(res)
    rows = definition_table(res)
    primary = {r["quantity"]: r for r in rows if r["primary"]}
    assert set(primary) == {"bounces", "passive bounces", "PC onset"}
    assert primary["bounces"]["value"] == m.bounces
    assert primary["passive bounces"]["value"] == m.passive_bounces
    assert primary["PC onset"]["value"] == pytest.approx(m.pc_onset_s)
    assert primary["PC onset"]["bounces_before"] == m.bounces_before_pc
    by = {(r["quantity"], r["definition"], r["threshold"]): r["value"] for r in rows}
    assert by[("bounces", "contact episodes", "gap >= 2 ms")] == 4
    assert by[("bounces", "force pulses (peak of f_applied)", ">= 30% of the first")] == 2
    assert by[("PC onset", "first PO < 0 with the PC enabled", "E_obs < 0")] == pytest.approx(0.045)
    assert by[("PC onset", "first abs(f_pc) in contact above a force", ">= 0.5 N")] == pytest.approx(0.046)
    no_pc = definition_table(res, pc_enabled=False)
    assert all(r["value"] is None for r in no_pc if r["quantity"] == "PC onset")
    # at least three thresholds for every thresholded definition
    counts: dict = {}
    for r in rows:
        counts[(r["quantity"], r["definition"])] = counts.get((r["quantity"], r["definition"]), 0) + 1
    assert counts[("bounces", "visible bounces (flight height)")] >= 3
    assert counts[("bounces", "force pulses (peak of f_applied)")] >= 3
    assert counts[("PC onset", "first abs(f_pc) in contact above a force")] >= 3
    assert counts[("PC onset", "first abs(f_pc) above a fraction of its peak")] >= 3


# --------------------------------------------------------------------------------------------
# verdicts
# --------------------------------------------------------------------------------------------


def test_verdict_number_tolerance_from_both_sides():
    assert verdict_number(13, 13, trend_holds=False) == "matches"
    assert verdict_number(16.25, 13, trend_holds=False) == "matches"  # +25 %
    assert verdict_number(9.75, 13, trend_holds=False) == "matches"  # -25 %
    assert verdict_number(16.3, 13, trend_holds=False) == "differs"
    assert verdict_number(9.7, 13, trend_holds=False) == "differs"
    assert verdict_number(16.3, 13, trend_holds=True) == "same trend"
    assert verdict_number(21, 13, trend_holds=True) == "same trend"
    assert verdict_number(0.183, 0.2, trend_holds=True) == "matches"
    assert verdict_number(0.323, 0.2, trend_holds=True) == "same trend"
    assert verdict_number(None, 0.2, trend_holds=True) == "differs"
    assert verdict_number(float("nan"), 0.2, trend_holds=False) == "differs"


def test_verdict_yes_no():
    assert verdict_yes_no(True, True) == "matches"
    assert verdict_yes_no(False, False) == "matches"
    assert verdict_yes_no(False, True) == "differs"
    assert verdict_yes_no(True, False) == "differs"
    assert verdict_yes_no(False, True, trend_holds=True) == "same trend"


def _cell(**kw):
    base = {"settled": True, "stable_contact_s": 0.7, "bounces": 16, "free_motion_pc_pct": 10.0}
    return {**base, **kw}


def test_cell_matches_both_ways_for_every_cell():
    f5 = _cell(stable_contact_s=0.9, bounces=21)
    good = _cell()
    runs = {"fig5": f5, "table1-good": good}
    for case in ("table1-case1", "table1-case2"):
        assert cell_matches(case, _cell(free_motion_pc_pct=50.0), runs)
        assert not cell_matches(case, _cell(free_motion_pc_pct=49.9), runs)
    assert cell_matches("table1-good", good, runs)
    assert not cell_matches("table1-good", _cell(free_motion_pc_pct=60.0), runs)
    assert not cell_matches("table1-good", _cell(settled=False), runs)
    for case in ("table1-case3", "table1-case4"):
        assert cell_matches(case, _cell(settled=False, stable_contact_s=None), runs)
        assert cell_matches(case, _cell(stable_contact_s=0.8), runs)
        assert not cell_matches(case, _cell(stable_contact_s=0.7), runs)  # as fast as the good cell
        assert not cell_matches(case, _cell(stable_contact_s=0.5), runs)
    assert cell_matches("fig4", _cell(settled=False), runs) and not cell_matches("fig4", good, runs)
    assert cell_matches("fig5", f5, runs) and not cell_matches("fig5", _cell(settled=False), runs)
    assert cell_matches("fig6", good, runs)
    assert not cell_matches("fig6", _cell(bounces=21), runs)  # not fewer bounces
    assert not cell_matches("fig6", _cell(stable_contact_s=0.95), runs)  # not sooner
    with pytest.raises(KeyError, match="unknown cell"):
        cell_matches("fig7", good, runs)


def _metrics(**kw) -> RunMetrics:
    base = dict(bounces=13, episodes=13, visible_bounces=13, first_contact_s=0.016, settled=True,
                stable_contact_s=0.9, pc_onset_s=0.8, bounces_before_pc=8, po_at_pc_onset_J=-1e-5,
                passive_bounces=1, passive_bounces_sign=8, peak_force_N=80.0, max_penetration_m=1e-3,
                free_motion_pc_energy_J=0.0, free_motion_pc_pct=5.0, free_motion_pc_mean_N=0.05, resets=0,
                resets_after_first_bounces=0, po_end_of_episode_J=(0.01, 0.005, -0.001))
    return RunMetrics(**{**base, **kw})


def test_comparison_verdicts_follow_the_measured_numbers():
    """The paper's own numbers give "matches" everywhere; numbers off by more than 25 % do not."""
    paper = {
        "fig4": _metrics(settled=False, stable_contact_s=None, pc_onset_s=None, bounces_before_pc=None,
                         po_at_pc_onset_J=None, passive_bounces=2, episodes=30,
                         po_end_of_episode_J=(0.007, 0.003, 0.001, -0.001, -0.002, -0.004)),
        "fig5": _metrics(),
        "fig6": _metrics(bounces=8, stable_contact_s=0.6, pc_onset_s=0.6, resets=5,
                         resets_after_first_bounces=2),
    }
    rows = {(r.experiment, r.quantity): r.verdict for r in comparison_rows(paper)}
    assert set(rows.values()) == {"matches"}, rows
    off = dict(paper, fig5=_metrics(bounces=21, bounces_before_pc=17, passive_bounces=2),
               fig6=_metrics(bounces=16, stable_contact_s=0.7, pc_onset_s=0.4, resets=5,
                             resets_after_first_bounces=1))
    rows = {(r.experiment, r.quantity): r.verdict for r in comparison_rows(off)}
    assert rows[("fig5", "bounces (force pulses)")] == "same trend"  # 21 vs 13, but fig6 has fewer
    assert rows[("fig6", "bounces (force pulses)")] == "same trend"
    assert rows[("fig5", "bounces before the PC starts")] == "same trend"
    assert rows[("fig5", "passive bounces (PO rise over the bounce)")] == "same trend"
    assert rows[("fig6 vs fig5", "PC onset advance by the reset")] == "same trend"  # 0.4 s vs 0.2 s
    assert rows[("fig6", "PO reset after the first and second bounce")] == "differs"
    worse = dict(off, fig6=_metrics(bounces=25, stable_contact_s=1.0, pc_onset_s=0.9))
    rows = {(r.experiment, r.quantity): r.verdict for r in comparison_rows(worse)}
    assert rows[("fig6", "bounces (force pulses)")] == "differs"  # more bounces with reset
    assert rows[("fig6 vs fig5", "PC onset advance by the reset")] == "differs"  # later with reset
    assert rows[("fig6 vs fig5", "fewer bounces with reset")] == "differs"
    assert rows[("fig6 vs fig5", "shorter contact transient")] == "differs"
    flat = dict(paper, fig4=replace(paper["fig4"], po_end_of_episode_J=(0.007, 0.003, 0.004, 0.005)))
    rows = {(r.experiment, r.quantity): r.verdict for r in comparison_rows(flat)}
    assert rows[("fig4", "PO at the end of each contact")] == "differs"  # never negative


# --------------------------------------------------------------------------------------------
# the tables' CSVs: the project's one format (tdpa.master.results), raw values
# --------------------------------------------------------------------------------------------


def test_paper_tables_write_raw_values_in_the_one_csv_format(tmp_path):
    """comparison/metric_sensitivity/table1_readings .csv are written by results.write_table
    (quoted header, floats as shortest repr, Booleans 1/0, None empty) from raw values; the
    human formatting stays in the .md tables."""
    from tdpa.master.results import read_table
    from tdpa.paper import write_comparison, write_readings, write_sensitivity
    from tdpa.scenarios import READING_CELLS

    paper = {"fig4": _metrics(settled=False, stable_contact_s=None, pc_onset_s=None, bounces_before_pc=None,
                              po_at_pc_onset_J=None, passive_bounces=2, episodes=30),
             "fig5": _metrics(), "fig6": _metrics(bounces=8, stable_contact_s=0.6, pc_onset_s=0.6)}
    _md, csv_path, _text = write_comparison(comparison_rows(paper), tmp_path)
    assert csv_path.read_text().startswith('"experiment","quantity","paper","measured","verdict"\n')
    header, rows = read_table(csv_path, text_columns=("experiment", "quantity", "paper", "measured", "verdict"))
    assert {r["verdict"] for r in rows} <= {"matches", "same trend", "differs"} and len(rows) >= 10

    res = _constructed_run()
    tables = {run: definition_table(res) for run in ("fig4", "fig5", "fig6")}
    _md, csv_path, md = write_sensitivity(tables, tmp_path)
    assert csv_path.read_text().startswith('"quantity","definition","threshold","primary","run"')
    _h, rows = read_table(csv_path)
    onset = [r for r in rows if r["quantity"] == "PC onset" and r["primary"] == "yes"]
    want = next(r["value"] for r in tables["fig5"] if r["quantity"] == "PC onset" and r["primary"])
    assert [r["value"] for r in onset] == [want] * 3  # bit-exact, not a rounded text
    assert f"{want:.3f} s" in md

    pct, mean, stable = 12.345678901234, 0.0123456789, 0.7123456789
    cell = _cell(free_motion_pc_pct=pct, free_motion_pc_mean_N=mean, resets=3, stable_contact_s=stable)
    runs = {c: dict(cell) for c in READING_CELLS}
    runs["fig4"] = _cell(settled=False, stable_contact_s=None, free_motion_pc_mean_N=mean, resets=0)
    md_path, csv_path, md = write_readings({"literal": runs}, tmp_path)
    text = csv_path.read_text()
    assert text.startswith('"reading","cell","settles","bounces","free_motion_pc_pct"')
    _h, rows = read_table(csv_path, text_columns=("reading", "cell", "paper"))
    by = {r["cell"]: r for r in rows}
    assert by["fig5"]["free_motion_pc_pct"] == pct and by["fig5"]["free_motion_pc_mean_N"] == mean
    assert by["fig5"]["stable_contact_s"] == stable and by["fig5"]["resets"] == 3
    assert (by["fig5"]["settles"], by["fig5"]["matches"]) == (1, 1)  # Booleans as 1/0
    assert (by["fig4"]["settles"], by["fig4"]["stable_contact_s"]) == (0, None)
    # the Markdown keeps the human formatting
    assert "| literal | fig5 | yes | 16 | 12.3 | 0.012 | 3 | 0.712 |" in md
    assert md_path.read_text() == md
