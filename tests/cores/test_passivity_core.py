"""Tests of the PO/PC/reset core (``fmu_src/tdpa_passivity_core.py``) against the equations of
Kim & Hannaford (2001), Sections II-III.

The hand-worked sequences spell their expected numbers out (with the arithmetic in a comment);
they never call the core's formulas to compute what the core should return.
"""
from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tdpa.fmu_src import tdpa_passivity_core as pc

DT = 1e-3
TOL = dict(rel=1e-12, abs=1e-15)


def approx(x):
    return pytest.approx(x, **TOL)


def run(params, samples, state=None, dt=DT):
    """Run samples ``(v, f_ve, f_hc)`` (or ``(v, f_ve, f_hc, dt)``); return (states, outputs)."""
    params.validate()
    s = state if state is not None else pc.initial_state()
    states, outs = [], []
    for smp in samples:
        v, f_ve, f_hc = smp[:3]
        d = smp[3] if len(smp) > 3 else dt
        s, o = pc.passivity_step(params, s, v=v, f_ve=f_ve, f_hc=f_hc, dt=d)
        states.append(s)
        outs.append(o)
    return states, outs


# ---------------------------------------------------------------------------------------------
# Hand-worked sequences
# ---------------------------------------------------------------------------------------------

def test_pc_off_accumulates_v_f2_dT_and_passes_f2_through():
    p = pc.PassivityParams(pc_enabled=False)
    samples = [(0.2, 0.0, -1.0), (0.1, 10.0, -1.0), (-0.3, 20.0, 1.0), (0.0, 5.0, 0.0)]
    _, o = run(p, samples)
    # E1 = 0     + 0.2*(-1)*1e-3  = -2e-4
    # E2 = -2e-4 + 0.1*( 9)*1e-3  = -2e-4 + 9e-4 = 7e-4
    # E3 = 7e-4  + -0.3*(21)*1e-3 = 7e-4 - 6.3e-3 = -5.6e-3
    # E4 = -5.6e-3 + 0*5*1e-3     = -5.6e-3
    assert [x.E_obs for x in o] == [approx(-2e-4), approx(7e-4), approx(-5.6e-3), approx(-5.6e-3)]
    assert [x.f_out for x in o] == [-1.0, 9.0, 21.0, 5.0]  # f_out = f2 = f_ve + f_hc
    assert all(x.alpha == 0.0 and x.f_pc == 0.0 and x.E_pc == 0.0 for x in o)
    # a negative PO with the PC off is only observed, never acted on
    assert o[2].E_obs < 0 and o[2].alpha == 0.0


def test_pc_on_paper_pairing_hand_worked():
    p = pc.PassivityParams()  # PC on, paper pairing, no reset, f_max 200 N
    samples = [(0.1, 0.0, -2.0), (0.2, 0.0, -1.0), (0.1, 30.0, -1.0), (-0.5, 10.0, 1.0), (-0.5, 0.0, -2.0)]
    _, o = run(p, samples)
    # n1: f2 = -2. E1 = 0 + 0.1*(-2)*1e-3 = -2e-4 < 0
    #     a1 = 2e-4 / (1e-3 * 0.1^2) = 2e-4 / 1e-5 = 20 N.s/m;  f_pc = 20*0.1 = 2;  f_out = -2 + 2 = 0
    #     dissipated a1 v1^2 dT = 20 * 0.01 * 1e-3 = 2e-4 J
    # n2: f2 = -1. E2 = -2e-4 + 0.2*(-1)*1e-3 + 2e-4 (credit of n1) = -2e-4
    #     a2 = 2e-4 / (1e-3 * 0.04) = 5;  f_pc = 5*0.2 = 1;  f_out = 0;  dissipated 5*0.04*1e-3 = 2e-4
    # n3: f2 = 29. E3 = -2e-4 + 0.1*29*1e-3 + 2e-4 = 2.9e-3 >= 0 -> a3 = 0, f_out = 29
    # n4: f2 = 11. E4 = 2.9e-3 + (-0.5)*11*1e-3 + 0 = 2.9e-3 - 5.5e-3 = -2.6e-3
    #     a4 = 2.6e-3 / (1e-3 * 0.25) = 10.4;  f_pc = 10.4*(-0.5) = -5.2;  f_out = 11 - 5.2 = 5.8
    #     dissipated 10.4 * 0.25 * 1e-3 = 2.6e-3
    # n5: f2 = -2. E5 = -2.6e-3 + (-0.5)*(-2)*1e-3 + 2.6e-3 = 1e-3 -> a5 = 0, f_out = -2
    assert [x.E_obs for x in o] == [approx(-2e-4), approx(-2e-4), approx(2.9e-3), approx(-2.6e-3), approx(1e-3)]
    assert [x.alpha for x in o] == [approx(20.0), approx(5.0), 0.0, approx(10.4), 0.0]
    assert [x.f_pc for x in o] == [approx(2.0), approx(1.0), 0.0, approx(-5.2), 0.0]
    assert [x.f_out for x in o] == [pytest.approx(0.0, abs=1e-12), pytest.approx(0.0, abs=1e-12), 29.0,
                                    approx(5.8), -2.0]
    # E_pc: 2e-4, 4e-4, 4e-4, 4e-4 + 2.6e-3 = 3.0e-3, 3.0e-3
    assert [x.E_pc for x in o] == [approx(2e-4), approx(4e-4), approx(4e-4), approx(3.0e-3), approx(3.0e-3)]
    assert all(x.E_undelivered == pytest.approx(0.0, abs=1e-18) for x in o)
    # E_obs is the PO *before* the PC acts: it is negative right after an active sample (n2 shows
    # the PO at -2e-4 although the PC had dissipated exactly the 2e-4 owed at n1).
    assert o[1].E_obs < 0


def test_held_pairing_hand_worked():
    p = pc.PassivityParams(pairing=pc.PAIRING_HELD)
    samples = [(0.1, 0.0, -2.0), (0.2, 0.0, -1.0), (0.1, 30.0, -1.0), (-0.5, 10.0, 1.0), (-0.4, 0.0, 0.0)]
    _, o = run(p, samples)
    # E(n) = E(n-1) + f_out(n-1) v(n) dT, f_out(0) = 0
    # n1: E1 = 0 + 0*0.1*1e-3 = 0 -> a = 0, f_out = -2
    # n2: E2 = 0 + (-2)*0.2*1e-3 = -4e-4 -> a = 4e-4/(1e-3*0.04) = 10, f_pc = 2, f_out = -1 + 2 = 1
    # n3: E3 = -4e-4 + 1*0.1*1e-3 = -3e-4 -> a = 3e-4/1e-5 = 30, f_pc = 3, f_out = 29 + 3 = 32
    # n4: E4 = -3e-4 + 32*(-0.5)*1e-3 = -0.0163 -> a = 0.0163/(1e-3*0.25) = 65.2, f_pc = -32.6,
    #     f_out = 11 - 32.6 = -21.6
    # n5: E5 = -0.0163 + (-21.6)*(-0.4)*1e-3 = -0.0163 + 0.00864 = -0.00766
    #     a = 0.00766/(1e-3*0.16) = 47.875, f_pc = -19.15, f_out = -19.15
    assert [x.E_obs for x in o] == [0.0, approx(-4e-4), approx(-3e-4), approx(-0.0163), approx(-0.00766)]
    assert [x.alpha for x in o] == [0.0, approx(10.0), approx(30.0), approx(65.2), approx(47.875)]
    assert [x.f_out for x in o] == [-2.0, approx(1.0), approx(32.0), approx(-21.6), approx(-19.15)]
    # E_pc = sum f_pc v dT: 0, 2*0.2e-3 = 4e-4, +3*0.1e-3 = 7e-4, +32.6*0.5e-3 = 0.017, +19.15*0.4e-3 = 0.02466
    assert [x.E_pc for x in o] == [0.0, approx(4e-4), approx(7e-4), approx(0.017), approx(0.02466)]


def test_pairings_on_a_sampled_spring_match_the_zoh_energy_identities():
    """tdpa-background sec. 3: for f = K x_k, the paper pairing sums to K/2 x_n^2 + K/2 sum dx^2
    (looks dissipative) and the held pairing to K/2 x_n^2 - K/2 sum dx^2 (the exact ZOH energy)."""
    K, T = 1000.0, DT
    xs = [0.0, 1e-3, 3e-3, 4e-3, 2e-3, 2.5e-3]  # x_0 = 0 so that f(0) = 0 = f_out_prev(initial)
    samples = [((xs[k] - xs[k - 1]) / T, K * xs[k], 0.0) for k in range(1, len(xs))]
    off = dict(pc_enabled=False)
    _, o_paper = run(pc.PassivityParams(**off), samples, dt=T)
    _, o_held = run(pc.PassivityParams(pairing=pc.PAIRING_HELD, **off), samples, dt=T)
    # dx = 1, 2, 1, -2, 0.5 mm -> sum dx^2 = (1 + 4 + 1 + 4 + 0.25) e-6 = 10.25e-6 m^2
    # K/2 x_n^2 = 500 * 6.25e-6 = 3.125e-3 J;  K/2 sum dx^2 = 500 * 10.25e-6 = 5.125e-3 J
    assert o_paper[-1].E_obs == pytest.approx(3.125e-3 + 5.125e-3, rel=1e-12)  # 8.25e-3 J
    assert o_held[-1].E_obs == pytest.approx(3.125e-3 - 5.125e-3, rel=1e-12)  # -2.0e-3 J: active
    # the paper pairing of a pure spring never goes negative (background sec. 3 consequence)
    assert all(x.E_obs >= 0 for x in o_paper)


# ---------------------------------------------------------------------------------------------
# Reset rule
# ---------------------------------------------------------------------------------------------

RESET = pc.PassivityParams(pc_enabled=False, reset_enabled=True, eps=0.2, tau=0.01)
LOUD = (0.1, 10.0, 0.0)  # |f_ve| = 10 >= eps
QUIET = (0.1, 0.1, 0.0)  # |f_ve| = 0.1 < eps; adds 0.1*0.1*1e-3 = 1e-5 J


def test_reset_fires_on_the_Nth_quiet_sample_and_not_the_N_minus_1th():
    # N = round(0.01 / 0.001) = 10
    _, o = run(RESET, [LOUD] + [QUIET] * 9)
    # E = 10*0.1*1e-3 = 1e-3, then 9 quiet samples: 1e-3 + 9e-5 = 1.09e-3, no reset yet
    assert o[-1].E_obs == approx(1.09e-3)
    assert not any(x.reset_active for x in o) and o[-1].reset_count == 0
    _, o = run(RESET, [LOUD] + [QUIET] * 10)
    assert o[-1].reset_active and o[-1].E_obs == 0.0 and o[-1].reset_count == 1
    assert o[-2].E_obs == approx(1.09e-3) and not o[-2].reset_active


def test_reset_keeps_firing_while_quiet_and_counts_episodes():
    seq = [LOUD] + [QUIET] * 12 + [(0.1, 0.2, 0.0)] + [QUIET] * 10
    _, o = run(RESET, seq)
    # samples 10..12 of the quiet run (indices 10, 11, 12) all reset: E = 0 each time although each
    # quiet sample adds 1e-5 J before the reset
    assert [x.reset_active for x in o[10:13]] == [True, True, True]
    assert [x.E_obs for x in o[10:13]] == [0.0, 0.0, 0.0]
    assert [x.reset_count for x in o[10:13]] == [1, 1, 1]  # one episode, not three
    # |f_ve| = 0.2 is not < eps = 0.2: the episode ends, E = 0 + 0.1*0.2*1e-3 = 2e-5
    assert not o[13].reset_active and o[13].E_obs == approx(2e-5) and o[13].reset_count == 1
    # a new run of quiet samples: 9 do not reset (E = 2e-5 + 9e-5 = 1.1e-4), the 10th does
    assert not any(x.reset_active for x in o[14:23]) and o[22].E_obs == approx(1.1e-4)
    assert o[23].reset_active and o[23].E_obs == 0.0 and o[23].reset_count == 2  # second rising edge


def test_a_loud_sample_restarts_the_quiet_count():
    seq = [LOUD] + [QUIET] * 5 + [LOUD] + [QUIET] * 9
    _, o = run(RESET, seq)
    assert not any(x.reset_active for x in o)  # 14 quiet samples, but never 10 consecutive
    _, o = run(RESET, seq + [QUIET])
    assert o[-1].reset_active and o[-1].reset_count == 1


def test_reset_looks_at_f_ve_only_not_at_the_hc_force():
    # f_hc = 5 N (friction compensation) does not prevent the free-motion detection
    _, o = run(RESET, [LOUD] + [(0.1, 0.0, 5.0)] * 10)
    assert o[-1].reset_active and o[-1].E_obs == 0.0
    # and the reset does nothing when it is disabled
    _, o = run(replace(RESET, reset_enabled=False), [LOUD] + [QUIET] * 20)
    assert not any(x.reset_active for x in o) and o[-1].reset_count == 0
    assert o[-1].E_obs == approx(1e-3 + 20e-5)


def test_reset_is_time_based_when_dT_varies():
    seq = [LOUD + (0.001,)]
    durations = [0.002, 0.002, 0.002, 0.001, 0.001, 0.001, 0.001]
    # cumulative quiet time: 2, 4, 6, 7, 8, 9, 10 ms -> tau = 10 ms is reached on the 7th quiet
    # sample (a fixed count of round(tau/dT) = 10 samples would not fire there)
    seq += [QUIET + (d,) for d in durations]
    _, o = run(RESET, seq)
    assert [x.reset_active for x in o[1:]] == [False] * 6 + [True]
    # with dT = 2 ms throughout, N = round(10/2) = 5: the 5th fires, the 4th does not
    _, o = run(RESET, [LOUD + (0.002,)] + [QUIET + (0.002,)] * 5)
    assert [x.reset_active for x in o[1:]] == [False] * 4 + [True]
    # with dT = 0.5 ms, N = 20
    _, o = run(RESET, [LOUD + (0.0005,)] + [QUIET + (0.0005,)] * 20)
    assert [x.reset_active for x in o[1:]] == [False] * 19 + [True]


def test_tau_zero_resets_on_every_quiet_sample_and_eps_zero_never():
    _, o = run(replace(RESET, tau=0.0), [LOUD, QUIET, LOUD, QUIET])
    assert [x.reset_active for x in o] == [False, True, False, True]
    assert [x.reset_count for x in o] == [0, 1, 1, 2]
    _, o = run(replace(RESET, eps=0.0), [LOUD] + [(0.1, 0.0, 0.0)] * 30)  # |0| < 0 is false
    assert not any(x.reset_active for x in o)


def test_reset_modes_zero_forgets_a_debt_credit_only_keeps_it():
    debt = (0.1, 0.1, -3.0)  # quiet (|f_ve| = 0.1), v f2 dT = 0.1*(-2.9)*1e-3 = -2.9e-4 J
    zero = RESET
    credit = replace(RESET, reset_mode=pc.RESET_CREDIT_ONLY)
    # credit: positive PO -> both modes discard it
    _, oz = run(zero, [LOUD] + [QUIET] * 10)
    _, oc = run(credit, [LOUD] + [QUIET] * 10)
    assert oz[-1].E_obs == 0.0 and oc[-1].E_obs == 0.0
    # debt: 10 samples of -2.9e-4 J -> E = -2.9e-3 J at the 10th, when the reset fires
    _, oz = run(zero, [debt] * 10)
    _, oc = run(credit, [debt] * 10)
    assert oz[-1].reset_active and oc[-1].reset_active
    assert oz[-1].E_obs == 0.0  # zero mode (the paper) forgets generated energy
    assert oc[-1].E_obs == approx(-2.9e-3)  # credit_only: E = min(E, 0) keeps the debt
    assert oc[-1].reset_count == 1


# ---------------------------------------------------------------------------------------------
# Degenerate velocities, v_min, a_max, clipping
# ---------------------------------------------------------------------------------------------

OWING = pc.PassivityState(E_obs=-1e-3, n=3)  # a PO that owes 1 mJ


@pytest.mark.parametrize("v", [0.0, -0.0])
def test_zero_velocity_with_negative_po_gives_no_pc_and_no_division_error(v):
    s, o = pc.passivity_step(pc.PassivityParams(), OWING, v=v, f_ve=3.0, f_hc=0.0, dt=DT)
    assert o.alpha == 0.0 and o.f_pc == 0.0 and o.f_out == 3.0
    assert o.E_obs == -1e-3  # E = -1e-3 + 0*3*1e-3: the debt stays owed
    # it is paid as soon as the device moves: a = 1e-3 / (1e-3 * 0.1^2) = 100
    _, o2 = pc.passivity_step(pc.PassivityParams(), s, v=0.1, f_ve=0.0, f_hc=0.0, dt=DT)
    assert o2.alpha == approx(100.0) and o2.f_out == approx(10.0)


@pytest.mark.parametrize("v", [1e-160, 1e-170, -1e-200, 5e-324])
def test_tiny_nonzero_velocity_saturates_the_pc_without_arithmetic_errors(v):
    # dT v^2 underflows (to a subnormal or to 0) for such v: a is then beyond any cap, so it takes
    # a_max; the output saturates in the direction of v and everything stays finite.
    for a_max in (pc.A_MAX_NO_CAP, 50.0):
        p = pc.PassivityParams(a_max=a_max)
        _, o = pc.passivity_step(p, OWING, v=v, f_ve=3.0, f_hc=0.0, dt=DT)
        assert o.alpha == a_max
        assert all(math.isfinite(x) for x in (o.f_out, o.E_obs, o.alpha, o.f_pc, o.E_pc, o.E_undelivered))
        if a_max * abs(v) > 1e3:  # the PC force a v swamps f2 = 3 N: the output saturates
            assert o.f_out == math.copysign(200.0, v)
        else:  # 5e-324 m/s: a v is far below one ulp of f2
            assert o.f_out == 3.0


def test_v_min_dead_band():
    p = pc.PassivityParams(v_min=0.05)
    for v in (0.04, -0.05, 0.05):  # |v| <= v_min: PC off
        _, o = pc.passivity_step(p, OWING, v=v, f_ve=0.0, f_hc=0.0, dt=DT)
        assert o.alpha == 0.0 and o.E_obs == -1e-3
    _, o = pc.passivity_step(p, OWING, v=-0.1, f_ve=0.0, f_hc=0.0, dt=DT)
    assert o.alpha == approx(100.0)  # 1e-3 / (1e-3 * 0.01)
    assert o.f_out == approx(-10.0)  # a v = 100 * (-0.1)


def test_a_max_caps_the_damping_and_the_rest_stays_owed():
    p = pc.PassivityParams(a_max=40.0)
    s, o = pc.passivity_step(p, OWING, v=0.1, f_ve=0.0, f_hc=0.0, dt=DT)
    # uncapped a = 1e-3/(1e-3*0.01) = 100 -> capped to 40; f_pc = 40*0.1 = 4 N
    assert o.alpha == 40.0 and o.f_pc == approx(4.0) and o.f_out == approx(4.0)
    assert o.E_pc == approx(4e-4)  # 40 * 0.01 * 1e-3
    assert o.E_undelivered == 0.0  # the cap is not the actuator limit
    # next sample credits 4e-4 only: E = -1e-3 + 4e-4 + 0.1*0*1e-3 = -6e-4, a = 6e-4/1e-5 = 60 -> 40
    s, o = pc.passivity_step(p, s, v=0.1, f_ve=0.0, f_hc=0.0, dt=DT)
    assert o.E_obs == approx(-6e-4) and o.alpha == 40.0
    _, o = pc.passivity_step(p, s, v=0.1, f_ve=0.0, f_hc=0.0, dt=DT)
    assert o.E_obs == approx(-2e-4) and o.alpha == approx(20.0)  # -6e-4 + 4e-4; 2e-4/1e-5 = 20


def test_clipping_at_f_max_carries_the_undelivered_dissipation_forward():
    p = pc.PassivityParams()  # f_max = 200 N
    s0 = pc.PassivityState(E_obs=-0.05, n=7)
    samples = [(0.1, 150.0, 0.0), (0.1, 150.0, 0.0), (0.1, 50.0, 0.0), (0.1, 50.0, 0.0)]
    _, o = run(p, samples, state=s0)
    # n1: E = -0.05 + 0.1*150*1e-3 = -0.035;  a = 0.035/(1e-3*0.01) = 3500;  f2 + a v = 150 + 350
    #     = 500 -> clipped to 200;  f_pc = 200 - 150 = 50;  delivered 50*0.1*1e-3 = 5e-3
    #     wanted 3500*0.01*1e-3 = 0.035 -> undelivered 0.03
    # n2: E = -0.035 + 0.015 + 5e-3 (only what was delivered) = -0.015;  a = 1500;  150 + 150 = 300
    #     -> 200;  f_pc = 50;  delivered 5e-3;  wanted 0.015 -> undelivered += 0.01 -> 0.04
    # n3: E = -0.015 + 0.1*50*1e-3 + 5e-3 = -5e-3;  a = 500;  f_out = 50 + 50 = 100 (not clipped)
    #     delivered = wanted = 5e-3
    # n4: E = -5e-3 + 5e-3 + 5e-3 = 5e-3 >= 0 -> a = 0, f_out = 50
    assert [x.E_obs for x in o] == [approx(-0.035), approx(-0.015), approx(-5e-3), approx(5e-3)]
    assert [x.alpha for x in o] == [approx(3500.0), approx(1500.0), approx(500.0), 0.0]
    assert [x.f_out for x in o] == [200.0, 200.0, approx(100.0), 50.0]
    assert [x.f_pc for x in o] == [50.0, 50.0, approx(50.0), 0.0]
    assert [x.E_pc for x in o] == [approx(5e-3), approx(0.01), approx(0.015), approx(0.015)]
    # E_undelivered is the running sum of the per-sample shortfalls (wanted - delivered)
    assert [x.E_undelivered for x in o] == [approx(0.03), approx(0.04), approx(0.04), approx(0.04)]


def test_f2_beyond_f_max_f_pc_is_the_marginal_contribution_with_the_sign_of_a_v():
    p = pc.PassivityParams()  # f_max = 200
    s0 = pc.PassivityState(E_obs=-0.01)
    # v < 0 with f2 = 250 > f_max: E = -0.01 + (-0.1)*250*1e-3 = -0.035, a = 0.035/1e-5 = 3500,
    # a v = -350, f2 + a v = -100 (inside the limit) -> f_out = -100
    # without the PC the device would show clip(250) = 200, so f_pc = -100 - 200 = -300 (sign of a v)
    # delivered -300 * -0.1 * 1e-3 = 0.03; wanted 3500 * 0.01 * 1e-3 = 0.035 -> 5e-3 undelivered
    s, o = pc.passivity_step(p, s0, v=-0.1, f_ve=250.0, f_hc=0.0, dt=DT)
    assert o.E_obs == approx(-0.035) and o.alpha == approx(3500.0)
    assert o.f_out == approx(-100.0) and o.f_pc == approx(-300.0)
    assert o.E_pc == approx(0.03) and o.E_undelivered == approx(5e-3)
    # v > 0 with f2 = 250: a v > 0 pushes further past the limit, so the PC delivers nothing
    # E = -0.1 + 0.1*250*1e-3 = -0.075, a = 7500, f_out = clip(250 + 750) = 200, f_pc = 200 - 200 = 0
    _, o = pc.passivity_step(p, pc.PassivityState(E_obs=-0.1), v=0.1, f_ve=250.0, f_hc=0.0, dt=DT)
    assert o.f_out == 200.0 and o.f_pc == 0.0 and o.E_pc == 0.0
    assert o.E_undelivered == approx(0.075)  # 7500 * 0.01 * 1e-3, all of it owed
    # f2 = -300 with a v < 0: f_out = clip(-300 - 10) = -200 = clip(f2) -> f_pc = 0
    _, o = pc.passivity_step(p, pc.PassivityState(E_obs=-1e-4), v=-0.1, f_ve=-300.0, f_hc=0.0, dt=DT)
    assert o.E_obs == approx(-1e-4 + 0.03) and o.alpha == 0.0 and o.f_out == -200.0  # PO positive here
    _, o = pc.passivity_step(p, pc.PassivityState(E_obs=-0.04), v=-0.1, f_ve=-300.0, f_hc=0.0, dt=DT)
    # E = -0.04 + 0.03 = -0.01, a = 1000, a v = -100, f_out = clip(-400) = -200, f_pc = 0
    assert o.alpha == approx(1000.0) and o.f_out == -200.0 and o.f_pc == 0.0


# ---------------------------------------------------------------------------------------------
# Parameter validation and bad input
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, value", [
    ("eps", -0.1), ("tau", -1e-3), ("f_max", 0.0), ("f_max", -5.0), ("v_min", -1e-6), ("a_max", -1.0),
    ("eps", float("nan")), ("tau", float("nan")), ("f_max", float("nan")), ("v_min", float("nan")),
    ("a_max", float("nan")), ("f_max", float("inf")), ("pairing", 2), ("reset_mode", 5),
])
def test_bad_parameter_is_refused_with_its_name_and_value(name, value):
    p = replace(pc.PassivityParams(), **{name: value})
    with pytest.raises(pc.PassivityParameterError) as ei:
        p.validate()
    assert ei.value.name == name
    assert name in str(ei.value) and repr(value) in str(ei.value)
    with pytest.raises(pc.PassivityParameterError):
        pc.run_sequence(p, [0.1], [0.0])


def test_boundary_parameters_are_accepted():
    for kw in (dict(eps=0.0), dict(tau=0.0), dict(v_min=0.0), dict(a_max=0.0), dict(f_max=1e-9),
               dict(pairing=pc.PAIRING_HELD, reset_mode=pc.RESET_CREDIT_ONLY)):
        p = replace(pc.PassivityParams(), **kw)
        assert p.validate() is p


GOOD = [(0.1, 0.0, -2.0), (0.2, 5.0, -1.0), (-0.3, 20.0, 1.0), (0.05, 0.1, 0.0), (0.1, 0.0, 0.0)]


@pytest.mark.parametrize("var, value", [
    ("v", float("nan")), ("v", float("inf")), ("f_ve", float("nan")), ("f_ve", float("-inf")),
    ("f_hc", float("nan")), ("f_hc", float("inf")), ("dt", 0.0), ("dt", -1e-3), ("dt", float("nan")),
])
def test_bad_input_is_refused_and_the_state_is_unchanged(var, value):
    p = pc.PassivityParams(reset_enabled=True)
    states, _ = run(p, GOOD[:3])
    s = states[-1]
    before = s.to_dict()
    kw = dict(v=0.05, f_ve=0.1, f_hc=0.0, dt=DT)
    kw[var] = value
    with pytest.raises(pc.PassivityInputError) as ei:
        pc.passivity_step(p, s, **kw)
    assert ei.value.name == var
    assert var in str(ei.value) and repr(value) in str(ei.value)
    assert s.to_dict() == before
    # continuing from the state after the refused sample = a run that never saw it
    _, cont = run(p, GOOD[3:], state=s)
    _, ref = run(p, GOOD)
    assert cont == ref[3:]


# ---------------------------------------------------------------------------------------------
# State copy / restore
# ---------------------------------------------------------------------------------------------

def test_state_round_trip_and_restored_run_continues_identically():
    p = pc.PassivityParams(reset_enabled=True, reset_mode=pc.RESET_CREDIT_ONLY, f_max=5.0, a_max=300.0)
    seq = ([(0.1, 0.0, -2.0, DT)] * 5  # friction compensation generates energy: the PC acts
           + [(-0.3, 18.0, 1.0, DT)] * 3  # pulled out of the wall: f2 and the PC force clipped at 5 N
           + [(0.05, 0.1, -0.5, 0.0011)] * 14  # free motion: the reset rule counts, then fires
           + [(0.2, 30.0, -1.0, DT), (-0.2, 30.0, 1.0, 0.0009)] * 4)
    states, outs = run(p, seq)
    counting, firing = states[12], states[20]  # 5 and 13 quiet samples into the free motion
    assert counting.quiet_time > 0 and not counting.reset_active and counting.E_pc > 0
    assert counting.E_undelivered > 0 and counting.f_out_prev != 0
    assert firing.reset_active and firing.reset_count == 1
    for k, mid in ((12, counting), (20, firing)):
        for restored in (pc.PassivityState.from_dict(mid.to_dict()),
                         pc.PassivityState.from_dict(json.loads(json.dumps(mid.to_dict())))):
            assert restored == mid
            _, cont = run(p, seq[k + 1:], state=restored)
            assert cont == outs[k + 1:]


# ---------------------------------------------------------------------------------------------
# Property-based tests
# ---------------------------------------------------------------------------------------------

finite_f = st.floats(-200.0, 200.0, allow_nan=False, allow_subnormal=False)
nonzero_v = st.tuples(st.floats(1e-3, 2.0), st.booleans()).map(lambda t: t[0] if t[1] else -t[0])
dts = st.floats(1e-4, 1e-2)
PROP = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@PROP
@given(st.lists(st.tuples(nonzero_v, finite_f, st.floats(-5.0, 5.0), dts), min_size=1, max_size=60))
def test_pc_restores_passivity_every_sample_in_paper_pairing(seq):
    """With the PC on, no clipping and v != 0 (paper pairing):

    E_obs(n) is the PO *before* the PC acts, and it can be negative: after an active sample the
    credit d(n-1) = -E(n-1) brings the PO back to exactly 0, and the new term v(n) f2(n) dT may
    be negative. What the PC guarantees is that the PO including the PC's own dissipation of the
    current sample, P(n) = E(n) + a(n) v(n)^2 dT, is >= 0 (it is 0 when the PC acts, E(n) >= 0
    otherwise). By the update rule P(n) = P(n-1) + v(n) f_out(n) dT, so P(n) is the energy that
    has flowed into the port of the observed network through the force actually output: the
    network with the PC is passive at every sample. Consequently E_obs(n) >= min(0, v(n) f2(n) dT),
    i.e. E_obs is never more negative than the one sample's flow.
    """
    p = pc.PassivityParams(f_max=1e12)
    s = pc.initial_state()
    port = []
    scale = 0.0
    for v, f_ve, f_hc, dt in seq:
        s, o = pc.passivity_step(p, s, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt)
        f2 = f_ve + f_hc
        assert o.f_pc == pytest.approx(o.alpha * v, rel=1e-9, abs=1e-9 * abs(f2))  # no clipping
        scale += abs(v * f2 * dt) + abs(o.f_pc * v * dt)
        tol = 1e-12 * scale + 1e-300
        P = o.E_obs + o.f_pc * v * dt
        assert P >= -tol
        if o.alpha > 0:
            assert abs(P) <= tol  # the PC dissipates exactly what is owed
        else:
            assert o.E_obs >= 0
        assert o.E_obs >= min(0.0, v * f2 * dt) - tol
        port.append(v * o.f_out * dt)
        assert math.fsum(port) >= -tol  # energy through the port, with the force actually output
        assert math.fsum(port) == pytest.approx(P, abs=tol)


@PROP
@given(st.lists(st.tuples(nonzero_v, finite_f, st.floats(-5.0, 5.0)), min_size=1, max_size=60),
       st.sampled_from([0.2, 5.0, 50.0]), st.sampled_from([0.0, 0.002, 0.01]), st.booleans())
def test_credit_only_reset_never_raises_the_po(seq, eps, tau, pc_on):
    credit = pc.PassivityParams(pc_enabled=pc_on, reset_enabled=True, eps=eps, tau=tau,
                                reset_mode=pc.RESET_CREDIT_ONLY, f_max=1e12)
    plain = replace(credit, reset_enabled=False)
    s_c = s_p = pc.initial_state()
    for v, f_ve, f_hc in seq:
        # one sample: the reset applied to the PO update of the same state
        _, o_update = pc.passivity_step(plain, s_c, v=v, f_ve=f_ve, f_hc=f_hc, dt=DT)
        s_c, o_c = pc.passivity_step(credit, s_c, v=v, f_ve=f_ve, f_hc=f_hc, dt=DT)
        assert o_c.E_obs <= o_update.E_obs
        assert o_c.E_obs == (min(o_update.E_obs, 0.0) if o_c.reset_active else o_update.E_obs)
        # whole run: by induction (E + d = max(E, 0) is monotone in E) the credit_only PO stays
        # at or below the PO of a run without reset, PC on or off
        s_p, o_p = pc.passivity_step(plain, s_p, v=v, f_ve=f_ve, f_hc=f_hc, dt=DT)
        assert o_c.E_obs <= o_p.E_obs + 1e-12 * (1.0 + abs(o_p.E_obs))


special_v = st.sampled_from([0.0, -0.0, 1e-170, -1e-160, 5e-324, 1e-3, -1e-3])
any_v = st.one_of(special_v, st.floats(-5.0, 5.0, allow_nan=False))
any_f = st.floats(-1e3, 1e3, allow_nan=False)


@PROP
@given(st.lists(st.tuples(any_v, any_f, st.floats(-10.0, 10.0), st.floats(1e-5, 0.1)), min_size=1, max_size=50),
       st.builds(pc.PassivityParams, pc_enabled=st.booleans(), reset_enabled=st.booleans(),
                 eps=st.sampled_from([0.0, 0.2, 20.0]), tau=st.sampled_from([0.0, 0.001, 0.01]),
                 pairing=st.sampled_from([0, 1]), reset_mode=st.sampled_from([0, 1]),
                 f_max=st.sampled_from([1.0, 200.0, 1e6]), v_min=st.sampled_from([0.0, 1e-3]),
                 a_max=st.sampled_from([0.0, 10.0, 1e4, pc.A_MAX_NO_CAP])))
def test_outputs_finite_bounded_and_monotone_for_finite_inputs(seq, p):
    p.validate()
    s = pc.initial_state()
    prev = None
    for v, f_ve, f_hc, dt in seq:
        s, o = pc.passivity_step(p, s, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt)
        vals = (o.f_out, o.E_obs, o.alpha, o.f_pc, o.E_pc, o.E_undelivered)
        assert all(math.isfinite(x) for x in vals)
        assert -p.f_max <= o.f_out <= p.f_max
        assert 0.0 <= o.alpha <= p.a_max
        assert o.alpha == 0.0 or p.pc_enabled
        # f_pc = clip(f2 + a v) - clip(f2): the sign of a v (a >= 0) and no larger than |a v|
        assert o.f_pc * v >= 0.0
        assert abs(o.f_pc) <= abs(o.alpha * v) * (1 + 1e-12) + 1e-12 * abs(f_ve + f_hc)
        if prev is not None:
            assert o.E_pc >= prev.E_pc  # the PC only dissipates
            assert o.reset_count >= prev.reset_count
            assert o.reset_count <= prev.reset_count + 1
        prev = o
    assert s.n == len(seq)
