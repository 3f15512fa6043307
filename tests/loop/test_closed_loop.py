"""Closed-loop system tests: the two FMUs coupled by the master reproduce the paper's claims.

The claims are the paper's (what the reproduction must show), asserted on the default
parameters of each named scenario. The FMU path is also checked against the pure-core loop
(`tdpa.build.reference`), sample by sample, so any FMI-glue error shows up as an exact mismatch.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tdpa.build.reference import REFERENCE_COLUMNS, run_reference
from tdpa.experiments import run_scenario
from tdpa.metrics import pc_onset_advance, run_metrics
from tdpa.scenarios import READINGS, get_scenario


@pytest.fixture(scope="module")
def models_dir(built_fmus) -> Path:
    return Path(built_fmus["PassivityController"]).parent


@pytest.fixture(scope="module")
def runs(models_dir):
    names = ("fig4", "fig5", "fig6", "buildup-noreset", "buildup-reset")
    return {name: run_scenario(name, models_dir=models_dir) for name in names}


@pytest.mark.parametrize("name,coupling", [("fig6", "gauss-seidel"), ("fig4", "jacobi"),
                                           ("buildup-reset", "gauss-seidel")])
def test_fmu_loop_equals_core_loop_exactly(models_dir, name, coupling):
    sc = get_scenario(name)
    run = run_scenario(sc, models_dir=models_dir, coupling=coupling, stop_time=1.0)
    ref = run_reference(sc.start_values, stop_time=1.0, step_size=sc.step_size_s, coupling=coupling)
    assert run.result.shape == ref.shape
    np.testing.assert_array_equal(run.result["time"], ref["time"])
    for col in REFERENCE_COLUMNS:
        np.testing.assert_array_equal(run.result[col], ref[col], err_msg=col)


def test_fig4_unstable_and_po_decreases_after_passive_phase(runs):
    m = runs["fig4"].metrics
    assert not m.settled
    assert m.bounces >= 20  # the contact keeps bouncing for the whole 3 s
    assert 1 <= m.passive_bounces < m.episodes  # an initial passive phase (the PO rises over a
    # bounce), then active bounces ...
    po = np.array(m.po_end_of_episode_J)
    assert po[0] > 0  # ... the PO initially positive ...
    after = po[m.passive_bounces:]
    assert after.size >= 10 and (np.diff(after) < 0).all()  # ... more negative with each contact
    assert after[-1] < 0 and m.passive_bounces_sign < m.episodes


def test_fig5_settles_and_pc_starts_only_after_buildup_is_spent(runs):
    m = runs["fig5"].metrics
    r = runs["fig5"].result
    assert m.settled
    assert m.pc_onset_s is not None and m.bounces_before_pc >= 1
    onset_row = int(round(m.pc_onset_s / 1e-3))
    first = int(round(m.first_contact_s / 1e-3))
    E = r["controller.E_obs"]
    # the PO banked credit at the first impact and the PC did nothing in contact until it was spent
    assert E[first:onset_row].max() > 5e-3
    assert E[onset_row] < 0
    contact = r["plant.in_contact"].astype(bool)
    f_pc = np.abs(r["controller.f_pc"])
    assert (f_pc[first:onset_row][contact[first:onset_row]] < 0.5).all()


def test_fig6_settles_sooner_pc_at_least_100ms_earlier_no_more_bounces(runs):
    m5, m6 = runs["fig5"].metrics, runs["fig6"].metrics
    assert m6.settled
    assert pc_onset_advance(m5, m6) >= 0.1
    assert m6.bounces <= m5.bounces
    assert m6.resets >= 1
    assert m6.stable_contact_s < m5.stable_contact_s


def test_buildup_without_reset_delays_pc_by_at_least_100ms(runs):
    mn, mr = runs["buildup-noreset"].metrics, runs["buildup-reset"].metrics
    assert mr.pc_onset_s is not None
    # without reset the banked damped-object energy keeps the PC off: never, or >= 100 ms later
    assert mn.pc_onset_s is None or mn.pc_onset_s - mr.pc_onset_s >= 0.1
    r = runs["buildup-noreset"].result
    first = int(round(mn.first_contact_s / 1e-3))
    assert r["controller.E_obs"][first] > 0.1  # the object banked > 0.1 J before the wall


def test_jacobi_coupling_is_an_extra_sample_of_delay_and_destabilises_50kN(models_dir):
    """50 kN/m is stable without PC in the real synchronous loop (Gauss-Seidel) but not with the
    one-sample delay Jacobi coupling adds (linear limit about 23 kN/m, see the plant tests)."""
    base = get_scenario("fig4").with_values({"plant.k_wall": 50e3}, stop_time_s=4.0)
    gs = run_scenario(base, models_dir=models_dir)
    jac = run_scenario(base, models_dir=models_dir, coupling="jacobi")
    assert gs.metrics.settled
    assert not jac.metrics.settled


def test_recorded_metrics_columns_through_fmpy_csv(models_dir, tmp_path):
    """The CSV the master writes holds the same columns the metrics use, exactly."""
    from tdpa.master import read_csv

    out = tmp_path / "fig6.csv"
    run = run_scenario("fig6", models_dir=models_dir, stop_time=0.5, output_file=out)
    back = read_csv(out, dtype=run.result.dtype)
    assert run_metrics(back) == run.metrics


def test_table1_case1_readings(models_dir):
    """Case 1 (eps = 2e-5 N, tau = 1 ms): under the literal reading f_ve is exactly 0 in free
    motion, the reset fires in every flight and the PC is off there; reading I1 (|f_ve + f_hc|:
    the 1 N friction compensation is never below 2e-5 N while moving) and I2 (reset before the
    update: each sample's friction-compensation energy is kept, so the PO is negative) turn the
    PC on in most free-motion samples; I3's 0.072 N noise is below 2e-5 N so rarely that the
    PO is never reset and the run is fig5's."""
    case1 = {name: run_scenario("table1-case1", models_dir=models_dir, overrides=values).metrics
             for name, (_d, values) in READINGS.items()}
    lit = case1["literal"]
    assert lit.free_motion_pc_pct == 0.0 and lit.resets >= lit.episodes
    for name in ("I1", "I2"):
        assert case1[name].free_motion_pc_pct >= 50.0, name
        assert case1[name].free_motion_pc_mean_N > 0.3, name
    assert case1["I3"].resets == 0
    assert case1["I3"].scalars() == run_scenario("fig5", models_dir=models_dir).metrics.scalars()


@pytest.mark.parametrize("name", ["fig4", "fig5"])
def test_readings_do_not_change_a_run_without_reset(models_dir, name):
    """The readings change only the reset rule: with the reset off (fig4, fig5) every reading
    gives the literal run, sample for sample (so the main job does not run them again)."""
    base = run_scenario(name, models_dir=models_dir).result
    for reading, (_d, values) in READINGS.items():
        r = run_scenario(name, models_dir=models_dir, overrides=values).result
        for col in REFERENCE_COLUMNS:
            if col != "plant.f_reset_noise":
                np.testing.assert_array_equal(r[col], base[col], err_msg=f"{reading}: {col}")
