"""Tests of the Excalibur plant core (``fmu_src/tdpa_excalibur_core.py``) and its linear stability
analysis (``fmu_src/tdpa_excalibur_stability.py``) against closed-form physics.

Every contact run here closes the sampled loop the way the real 1 kHz system without a PC does:
the force commanded over step k is the wall force plus the haptic controller's force computed at
the end of step k-1 (``f_cmd = f_ve + f_hc``).
"""
from __future__ import annotations

import json
import math
from dataclasses import fields, replace

import numpy as np
import pytest
from tdpa import stability as stab
from tdpa.fmu_src import tdpa_excalibur_core as ec

H = 1e-3
DEFAULT = ec.ExcaliburParams()


def run_contact(p: ec.ExcaliburParams, duration_s: float = 1.0, h: float = H):
    """Closed loop without PC: ``f_cmd(k) = f_ve + f_hc`` sampled at the end of step k-1.

    Returns ``(states, outputs)``, both including the initial point (length n_steps + 1).
    """
    p.validate()
    s = ec.initial_state(p, h)
    o = ec.outputs_of(p, s)
    states, outs = [s], [o]
    for _ in range(int(round(duration_s / h))):
        s, o = ec.plant_step(p, s, f_cmd=o.f_ve + o.f_hc, h=h)
        states.append(s)
        outs.append(o)
    return states, outs


def run_open_loop(p: ec.ExcaliburParams, f_cmds, h: float = H, state=None):
    p.validate()
    s = state if state is not None else ec.initial_state(p, h)
    states, outs = [s], [ec.outputs_of(p, s)]
    for f in f_cmds:
        s, o = ec.plant_step(p, s, f_cmd=f, h=h)
        states.append(s)
        outs.append(o)
    return states, outs


def is_stable_contact(outputs, h: float = H, window_s: float = 0.5, max_p2p_N: float = 1.0) -> bool:
    """The definition of a *stable* contact used by the tests.

    A contact run is stable when, over the last ``window_s`` seconds (default 500 ms) of the run,

    1. the device is in contact on every sample (``in_contact`` true: no bounce-off), and
    2. the peak-to-peak virtual wall force ``max(f_ve) - min(f_ve)`` is below ``max_p2p_N``
       (default 1 N: a steady push, allowing a dither of about one encoder count, which is
       k_wall x 8 um = 0.4 N at 50 kN/m and 0.72 N at 90 kN/m).

    An unstable sampled wall shows up as a growing oscillation that either bounces the device off
    the wall (condition 1) or, if saturation bounds it, as a force oscillation of many newtons
    (condition 2).
    """
    n = int(round(window_s / h))
    window = outputs[-n:]
    if len(window) < n:
        raise ValueError(f"the run is shorter than the {window_s} s window")
    f = [o.f_ve for o in window]
    return all(o.in_contact for o in window) and (max(f) - min(f)) < max_p2p_N


# ---------------------------------------------------------------------------------------------
# Energy bookkeeping
# ---------------------------------------------------------------------------------------------

def energy_residual(p, states):
    s0, s1 = states[0], states[-1]

    def ke(s):
        return 0.5 * (p.m_device + p.m_hand) * s.v * s.v

    return (s1.E_actuator + s1.W_hand) - (ke(s1) - ke(s0) + s1.D_damping + s1.D_friction)


def test_energy_balance_closes_over_a_contact_run():
    states, outs = run_contact(DEFAULT, 1.0)
    s = states[-1]
    # the run is a real contact run in which every term matters
    assert sum(o.in_contact for o in outs) > 100
    assert min(abs(s.E_actuator), s.D_damping, s.D_friction, abs(s.W_hand)) > 1e-3
    assert abs(energy_residual(DEFAULT, states)) < 1e-6
    # the FMU output is the state's integral, and the actuator's work is -f_applied dx per step
    assert outs[-1].E_actuator == s.E_actuator
    w = math.fsum(-b.f_applied * (b.x - a.x) for a, b in zip(states, states[1:], strict=False))
    assert s.E_actuator == pytest.approx(w, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("kw", [
    dict(delay_samples=1),
    dict(b_wall=20.0, k_wall=50e3),
    dict(obj_enabled=True, gap=0.03),
    dict(v_filter_cutoff=100.0, f_coulomb=3.0),
])
def test_energy_balance_closes_for_other_configurations(kw):
    p = replace(DEFAULT, **kw)
    states, _ = run_contact(p, 1.0)
    assert abs(energy_residual(p, states)) < 1e-6


# ---------------------------------------------------------------------------------------------
# Closed-form cases
# ---------------------------------------------------------------------------------------------

def test_free_coasting_mass_damper_decays_exponentially():
    p = replace(DEFAULT, f_coulomb=0.0, k_hand=0.0,
                encoder_resolution=0.0, gap=0.05, v_approach=0.2, x_wall=0.0)
    states, outs = run_open_loop(p, [0.0] * 100)
    m, b = p.m_device + p.m_hand, p.b_device + p.b_hand
    x0, v0, t = -0.05, 0.2, 100 * H
    decay = math.exp(-b * t / m)
    # m v' = -b v:  v = v0 e^{-bt/m},  x = x0 + v0 m/b (1 - e^{-bt/m})
    assert states[-1].v == pytest.approx(v0 * decay, rel=1e-9)
    assert states[-1].x - x0 == pytest.approx(v0 * m / b * (1 - decay), rel=1e-9)
    # device damping dissipates its share b_device/b of the kinetic energy lost
    ke_lost = 0.5 * m * v0 ** 2 * (1 - decay ** 2)
    assert states[-1].D_damping == pytest.approx(p.b_device / b * ke_lost, rel=1e-9)
    assert -states[-1].W_hand == pytest.approx(p.b_hand / b * ke_lost, rel=1e-9)
    assert not any(o.in_contact for o in outs) and all(o.f_ve == 0.0 for o in outs)


def test_damped_hand_spring_oscillation_matches_closed_form():
    # m x'' + b x' + k (x - x_eq) = 0, underdamped: x - x_eq = e^{-zeta w t}(A cos wd t + B sin wd t)
    p = replace(DEFAULT, f_coulomb=0.0, encoder_resolution=0.0, k_hand=1e4,
                x_wall=0.0, x_push=0.025, gap=0.005, v_approach=0.2)
    states, _ = run_open_loop(p, [0.0] * 100)
    m, b, k = p.m_device + p.m_hand, p.b_device + p.b_hand, 1e4
    sigma, wd = b / (2 * m), math.sqrt(k / m - (b / (2 * m)) ** 2)
    u0, v0, t = -0.005 - 0.025, 0.2, 100 * H  # u = x - x_eq
    A, B = u0, (v0 + sigma * u0) / wd
    e = math.exp(-sigma * t)
    u = e * (A * math.cos(wd * t) + B * math.sin(wd * t))
    du = -sigma * u + e * wd * (-A * math.sin(wd * t) + B * math.cos(wd * t))
    assert states[-1].x - 0.025 == pytest.approx(u, rel=1e-9)
    assert states[-1].v == pytest.approx(du, rel=1e-9)
    assert abs(energy_residual(p, states)) < 1e-9


def test_zoh_constant_force_parabola_is_exact():
    p = replace(DEFAULT, f_coulomb=0.0, k_hand=0.0,
                b_device=0.0, b_hand=0.0, f_max=200.0)
    m = p.m_device + p.m_hand
    s0 = ec.initial_state(p, H)
    x, v = s0.x, s0.v
    # f_cmd held over each step: the device feels -f_applied, so each step is a parabola
    for F, F_applied in ((7.5, 7.5), (-3.0, -3.0), (500.0, 200.0), (-1e4, -200.0)):
        s1, o = ec.plant_step(p, s0, f_cmd=F, h=H)
        assert o.f_applied == F_applied  # saturation at f_max = 200 N
        x_exp = x + v * H - F_applied * H * H / (2 * m)
        v_exp = v - F_applied * H / m
        assert s1.x == pytest.approx(x_exp, abs=1e-12)
        assert s1.v == pytest.approx(v_exp, abs=1e-12)
        assert s1.E_actuator - s0.E_actuator == pytest.approx(-F_applied * (x_exp - x), abs=1e-15)
        s0, x, v = s1, x_exp, v_exp


def test_quantisation_and_measured_velocity_are_exact_over_a_contact_run():
    res = DEFAULT.encoder_resolution
    states, outs = run_contact(DEFAULT, 0.3)
    for prev, s, o in zip(states, states[1:], outs[1:], strict=False):
        assert s.x_meas == res * round(s.x / res)  # the encoder reading of the true position
        assert abs(s.x_meas / res - round(s.x_meas / res)) < 1e-9  # a whole number of counts
        assert abs(s.x_meas - s.x) <= 0.5 * res * (1 + 1e-9)
        assert s.v_meas == (s.x_meas - prev.x_meas) / H  # backward difference, exactly
        assert o.x == s.x_meas and o.v == s.v_meas and o.x_true == s.x and o.v_true == s.v
        # the wall spring acts on the sampled quantised position (b_wall = 0 by default)
        pen = s.x_meas - DEFAULT.x_wall
        assert o.in_contact == (pen > 0)
        assert o.f_ve == (DEFAULT.k_wall * pen if pen > 0 else 0.0)
        # friction compensation assists the measured motion outside the dead band
        fc = DEFAULT.fc_gain
        exp_hc = -fc if s.v_meas > DEFAULT.fc_deadband else (
            fc if s.v_meas < -DEFAULT.fc_deadband else 0.0)
        assert o.f_hc == exp_hc
    assert sum(o.in_contact for o in outs) > 50  # the checks above covered contact samples


def test_quantisation_off_reports_the_true_position():
    p = replace(DEFAULT, encoder_resolution=0.0)
    states, _ = run_contact(p, 0.05)
    assert all(s.x_meas == s.x for s in states[1:])


def test_static_penetration_without_quantisation_is_push_over_stiffness():
    # 20 kN/m and 100 N.s/m: far inside the linear stability limit (about 2 b / T = 211 kN/m)
    p = replace(DEFAULT, k_wall=20e3, b_device=100.0,
                encoder_resolution=0.0, k_hand=200.0, x_push=0.025)
    states, outs = run_contact(p, 3.0)
    s, o = states[-1], outs[-1]
    kw, kh = p.k_wall, p.k_hand
    # at rest the hand spring balances the wall: kh (x_push - x) = kw x ->
    # x_pen = kh x_push / (kw + kh) = 200 * 0.025 / 20200 = 0.2475 mm
    x_pen = kh * p.x_push / (kw + kh)
    assert x_pen == pytest.approx(2.4752475e-4, rel=1e-7)
    assert s.x - p.x_wall == pytest.approx(x_pen, abs=1e-12)
    assert abs(s.v) < 1e-9
    push = kh * (p.x_wall + p.x_push - s.x)
    assert o.f_ve == pytest.approx(push, abs=1e-8)  # wall force = push force
    assert s.x_meas - p.x_wall == pytest.approx(push / kw, abs=1e-12)


def test_static_penetration_with_quantisation_is_within_one_count():
    p = replace(DEFAULT, k_wall=20e3, b_device=100.0,
                k_hand=200.0, x_push=0.025, encoder_resolution=8e-6)
    res = p.encoder_resolution
    states, outs = run_contact(p, 3.0)
    last = list(zip(states[-1000:], outs[-1000:], strict=False))  # the last second
    kw, kh = p.k_wall, p.k_hand
    x_pen = kh * p.x_push / (kw + kh)

    def mean(xs):
        return math.fsum(xs) / len(xs)

    # a quantised stiff wall cannot rest exactly (one count of wall force, 0.16 N, moves the hand
    # spring's equilibrium by 0.8 mm = 100 counts): the device dithers between two adjacent counts
    counts = {round(s.x_meas / res) for s, _ in last}
    assert max(counts) - min(counts) <= 1
    assert all(o.in_contact for _, o in last)
    # on average it sits at the analytic penetration, within one encoder count
    assert abs(mean([s.x for s, _ in last]) - x_pen) < res
    # and on average the wall force balances the push: mean(x_meas) = mean(push) / k_wall
    push = [kh * (p.x_wall + p.x_push - s.x) for s, _ in last]
    assert abs(mean([s.x_meas for s, _ in last]) - p.x_wall - mean(push) / kw) < 0.1 * res
    assert mean([o.f_ve for _, o in last]) == pytest.approx(mean(push), rel=1e-3)


@pytest.mark.parametrize("d", [0, 1, 3])
def test_computational_delay_applies_the_command_d_samples_later(d):
    p = replace(DEFAULT, delay_samples=d)
    f_cmds = [1.0, -2.0, 3.5, 250.0, -4.0, 0.5, 6.0]
    _, outs = run_open_loop(p, f_cmds)
    applied = [o.f_applied for o in outs[1:]]
    lim = p.f_max
    expected = [0.0] * d + [max(-lim, min(lim, f)) for f in f_cmds[:len(f_cmds) - d]]
    assert applied == expected


# ---------------------------------------------------------------------------------------------
# Linear stability
# ---------------------------------------------------------------------------------------------

def linear_kw(p, **over):
    kw = dict(mass_kg=p.m_device + p.m_hand,
              damping_N_s_per_m=p.b_device + p.b_hand,
              hand_stiffness_N_per_m=p.k_hand,
              wall_damping_N_s_per_m=p.b_wall, sample_time_s=H,
              delay_samples=p.delay_samples)
    kw.update(over)
    return kw


def test_default_stability_limit_is_70_kN_per_m():
    k_lim = stab.stability_limit_N_per_m(DEFAULT)
    assert k_lim == pytest.approx(70e3, rel=0.10)
    # and the paper's 90 kN/m wall is beyond it
    assert DEFAULT.k_wall > k_lim


def test_spectral_radius_crosses_one_at_the_limit():
    k_lim = stab.stability_limit_N_per_m(DEFAULT)
    kw = linear_kw(DEFAULT)
    assert stab.spectral_radius(wall_stiffness_N_per_m=0.999 * k_lim, **kw) < 1.0
    assert stab.spectral_radius(wall_stiffness_N_per_m=1.001 * k_lim, **kw) > 1.0
    assert stab.spectral_radius(wall_stiffness_N_per_m=0.5 * k_lim, **kw) < 1.0
    assert stab.spectral_radius(wall_stiffness_N_per_m=2.0 * k_lim, **kw) > 1.0


def test_limit_approaches_colgate_2b_over_T_for_a_soft_hand():
    b = DEFAULT.b_device + DEFAULT.b_hand
    colgate = 2 * b / H  # 2 * 34.9 / 1e-3 = 69.8 kN/m
    k0 = stab.stability_limit_N_per_m(replace(DEFAULT, k_hand=0.0))
    assert k0 == pytest.approx(colgate, rel=0.01)
    # the remaining gap is a finite-mass effect of order b T / m: it vanishes for a heavy device
    gaps = [stab.stability_limit_N_per_m(replace(DEFAULT, k_hand=0.0,
                                                 m_device=m - DEFAULT.m_hand)) / colgate - 1
            for m in (1.8, 18.0, 180.0)]
    assert gaps[0] > gaps[1] > gaps[2] >= 0
    assert gaps[2] < 1e-4


def test_one_sample_of_delay_cuts_the_limit_to_about_a_third():
    k0 = stab.stability_limit_N_per_m(DEFAULT)
    k1 = stab.stability_limit_N_per_m(replace(DEFAULT, delay_samples=1))
    assert k1 < 0.5 * k0
    # Colgate & Schenkel 1997 with d samples of delay: b > K T (1/2 + d) -> K < 2 b / (3 T) for d = 1
    b = DEFAULT.b_device + DEFAULT.b_hand
    assert k1 == pytest.approx(2 * b / (3 * H), rel=0.05)


def test_closed_loop_matrix_is_the_plant_core_step():
    """The analysed linear system is the plant core: one step of the matrix equals one RK4 step."""
    p = replace(DEFAULT, f_coulomb=0.0, encoder_resolution=0.0,
                x_wall=0.0, x_push=0.0)  # hand equilibrium at x = 0: linear about 0
    x0, v0, x_prev, K = 1e-4, 0.05, 0.9e-4, 30e3
    s = ec.PlantState(x=x0, v=v0, x_meas=x0, v_meas=(x0 - x_prev) / H)
    s1, _ = ec.plant_step(p, s, f_cmd=K * x0, h=H)
    M = stab.closed_loop_matrix(wall_stiffness_N_per_m=K, **linear_kw(p))
    z1 = M @ np.array([x0, v0, x_prev])
    assert z1[0] == pytest.approx(s1.x, rel=1e-10)
    assert z1[1] == pytest.approx(s1.v, rel=1e-10)
    assert z1[2] == x0


# ---------------------------------------------------------------------------------------------
# Simulated contact without PC
# ---------------------------------------------------------------------------------------------

def test_contact_without_pc_is_stable_at_50_kN_per_m():
    _, outs = run_contact(replace(DEFAULT, k_wall=50e3), 4.0)
    assert is_stable_contact(outs)


def test_contact_without_pc_is_unstable_at_90_kN_per_m():
    _, outs = run_contact(DEFAULT, 4.0)  # the default wall is the paper's 90 kN/m
    assert DEFAULT.k_wall == 90e3
    assert not is_stable_contact(outs)


def test_stability_definition_distinguishes_a_push_from_a_bounce():
    class PlantOutput:
        def __init__(self, f, c):
            self.f_ve, self.in_contact = f, c
    steady = [PlantOutput(5.0 + 0.4 * (k % 2), True) for k in range(600)]
    assert is_stable_contact(steady)
    assert not is_stable_contact(steady[:-1] + [PlantOutput(0.0, False)])  # one sample off the wall
    assert not is_stable_contact([PlantOutput(5.0 + 1.0 * (k % 2), True) for k in range(600)])  # 1 N p2p
    with pytest.raises(ValueError):
        is_stable_contact(steady[:100])


# ---------------------------------------------------------------------------------------------
# Sub-step convergence
# ---------------------------------------------------------------------------------------------

def test_halving_the_substep_changes_x_true_by_less_than_1_um():
    p = replace(DEFAULT, encoder_resolution=0.0)
    s10, o10 = run_contact(p, 1.0)
    s20, _ = run_contact(replace(p, n_substeps=20), 1.0)
    assert sum(o.in_contact for o in o10) > 100  # bounces and contact both covered
    assert max(abs(a.x - b.x) for a, b in zip(s10, s20, strict=False)) < 1e-6


def test_with_quantisation_substeps_agree_to_1_um_until_an_encoder_count_differs():
    # With the encoder on, a sub-micron integration difference can round x to a different count;
    # from then on the sampled loop sees different forces and the trajectories separate (by tens
    # of um over 1 s at the defaults). Up to that first count difference they agree to < 1 um.
    s10, _ = run_contact(DEFAULT, 1.0)
    s20, _ = run_contact(replace(DEFAULT, n_substeps=20), 1.0)
    first = next((k for k, (a, b) in enumerate(zip(s10, s20, strict=False)) if a.x_meas != b.x_meas), len(s10))
    assert first > 20  # the whole approach and the first impact agree count for count
    assert max(abs(a.x - b.x) for a, b in zip(s10[:first], s20[:first], strict=False)) < 1e-6


# ---------------------------------------------------------------------------------------------
# Parameter validation, bad input, state
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, value", [
    ("m_device", 0.0),
    ("encoder_resolution", -1.0),
    ("n_substeps", 0),
    ("f_max", 0.0),
    ("k_wall", float("nan")),
    ("obj_x_end", -0.07),  # before obj_x_start = -0.06
    ("n_substeps", 2.5),
    ("b_hand", float("inf")),
    ("delay_samples", ec.MAX_DELAY_SAMPLES + 1),
    ("delay_samples", 10**9),
    ("n_substeps", ec.MAX_SUBSTEPS + 1),
    ("noise_seed", -1),
    ("noise_seed", ec.MAX_NOISE_SEED + 1),
    ("obj_enabled", 2),
])
def test_bad_plant_parameter_is_refused_with_its_name(name, value):
    p = replace(DEFAULT, **{name: value})
    with pytest.raises(ec.PlantParameterError) as ei:
        p.validate()
    assert ei.value.name == name
    assert name in str(ei.value) and repr(value) in str(ei.value)


@pytest.mark.parametrize("name", ["delay_samples", "n_substeps", "noise_seed"])
def test_integer_parameters_are_accepted_up_to_their_maximum(name):
    spec = ec.SPEC_BY_NAME[name]
    assert spec.maximum is not None
    replace(DEFAULT, **{name: int(spec.maximum)}).validate()
    with pytest.raises(ec.PlantParameterError, match=f"must be <= {int(spec.maximum)}$"):
        replace(DEFAULT, **{name: int(spec.maximum) + 1}).validate()


def test_every_integer_parameter_has_a_maximum():
    assert {s.name: s.maximum for s in ec.PARAMETER_SPECS if s.kind == "Integer"} == {
        "delay_samples": 1000, "n_substeps": 1000, "noise_seed": 2**31 - 1}


def test_parameter_table_is_the_one_source_of_the_dataclass():
    assert DEFAULT.validate() is DEFAULT
    assert ec.ExcaliburParams.from_fmu_values(DEFAULT.to_fmu_values()) == DEFAULT
    assert [f.name for f in fields(ec.ExcaliburParams)] == [s.name for s in ec.PARAMETER_SPECS]
    for spec in ec.PARAMETER_SPECS:
        assert getattr(DEFAULT, spec.name) == spec.default, spec.name
        assert spec.unit and spec.description and spec.source
        assert "tdpa-background" not in spec.source  # published sources only
    with pytest.raises(ec.PlantParameterError, match="wall_stiffness_N_per_m"):
        ec.ExcaliburParams.from_fmu_values({"wall_stiffness_N_per_m": 1.0})


@pytest.mark.parametrize("kw, name", [
    (dict(f_cmd=float("nan"), h=H), "f_cmd"),
    (dict(f_cmd=float("inf"), h=H), "f_cmd"),
    (dict(f_cmd=1.0, h=0.0), "step_size"),
    (dict(f_cmd=1.0, h=-1e-3), "step_size"),
    (dict(f_cmd=1.0, h=float("nan")), "step_size"),
])
def test_bad_plant_input_is_refused_and_the_state_is_unchanged(kw, name):
    p = replace(DEFAULT, delay_samples=2)
    states, _ = run_contact(p, 0.04)
    s = states[-1]
    before = s.to_dict()
    with pytest.raises(ec.PlantInputError) as ei:
        ec.plant_step(p, s, **kw)
    assert ei.value.name == name and name in str(ei.value)
    assert s.to_dict() == before
    # continuing from it is the same as never having seen the bad input
    s_a, _ = ec.plant_step(p, s, f_cmd=3.0, h=H)
    s_b, _ = ec.plant_step(p, ec.PlantState.from_dict(before), f_cmd=3.0, h=H)
    assert s_a == s_b


def test_state_round_trip_including_the_delay_fifo():
    p = replace(DEFAULT, delay_samples=3)
    s = ec.initial_state(p)
    outs = [ec.outputs_of(p, s)]
    saved = [s.to_dict()]  # saved as the run goes: the ring buffer moves on with each step
    for _ in range(50):
        s, o = ec.plant_step(p, s, f_cmd=outs[-1].f_ve + outs[-1].f_hc, h=H)
        outs.append(o)
        saved.append(s.to_dict())
    states = saved
    mid = ec.PlantState.from_dict(saved[30])
    assert len(mid.f_pending) == 3 and any(f != 0.0 for f in mid.f_pending)
    for d in (saved[30], json.loads(json.dumps(saved[30]))):
        restored = ec.PlantState.from_dict(d)
        assert restored == mid and restored.f_pending == mid.f_pending
        # continue the closed loop from the restored state: identical trajectory
        s, o = restored, outs[30]
        for k in range(31, len(states)):
            s, o = ec.plant_step(p, s, f_cmd=o.f_ve + o.f_hc, h=H)
            assert s.to_dict() == saved[k] and o == outs[k]


def test_the_delay_line_is_a_ring_buffer_written_in_place():
    """One list for the whole run (never copied per step), the FIFO order from its read position;
    a state whose line has moved on is refused rather than stepped with the wrong commands."""
    p = replace(DEFAULT, delay_samples=4).validate()
    s0 = ec.initial_state(p)
    line = s0.f_pending.values
    s = s0
    for k in range(10):
        s, _ = ec.plant_step(p, s, f_cmd=float(k), h=H)
        assert s.f_pending.values is line
    assert s.f_pending.fifo() == [6.0, 7.0, 8.0, 9.0] and s.f_applied == 5.0
    with pytest.raises(ec.PlantStateError, match="already stepped"):
        ec.plant_step(p, s0, f_cmd=0.0, h=H)
    # a refused step does not move the line
    with pytest.raises(ec.PlantInputError):
        ec.plant_step(p, s, f_cmd=float("nan"), h=H)
    assert s.f_pending.fifo() == [6.0, 7.0, 8.0, 9.0]
    s, _ = ec.plant_step(p, s, f_cmd=10.0, h=H)
    assert s.f_applied == 6.0


def test_the_longest_delay_costs_no_more_per_step_than_none():
    """With ``delay_samples`` at its maximum a step touches one slot of the line: the work per
    step is the same list operations as without delay (counted, not timed)."""
    p = replace(DEFAULT, delay_samples=ec.MAX_DELAY_SAMPLES).validate()
    s = ec.initial_state(p)
    line = s.f_pending.values
    for k in range(ec.MAX_DELAY_SAMPLES + 5):
        s, _ = ec.plant_step(p, s, f_cmd=float(k), h=H)
    assert s.f_pending.values is line and len(line) == ec.MAX_DELAY_SAMPLES
    assert s.f_applied == 4.0  # the command of step 4, after 1000 samples of delay


@pytest.mark.parametrize("h", [0.01, 0.04, 0.1, 1.0, 100.0, 1e6, 1e300])
def test_an_absurd_step_size_is_refused_never_a_non_finite_or_huge_silent_result(h):
    """h = 100 s gave f_ve = 1.3e70 N with status OK, then an OverflowError. Now every step is
    either accepted with finite state and outputs or refused naming what would not be finite,
    with the state from before the step."""
    p = DEFAULT
    s = ec.initial_state(p)
    before = s.to_dict()
    try:
        s1, o = ec.plant_step(p, s, f_cmd=0.0, h=h)
    except ec.PlantInputError as err:
        assert err.name in ("step_size", "x_true", "v_true", "x_meas", "v_meas", "E_actuator", "W_hand",
                            "D_damping", "D_friction", "f_ve", "f_hc", "E_kinetic", "f_reset_noise")
        assert s.to_dict() == before
        return
    assert all(math.isfinite(v) for v in s1.to_dict().values() if isinstance(v, float))
    assert all(math.isfinite(getattr(o, f.name)) for f in fields(o) if isinstance(getattr(o, f.name), float))


def test_h_100_s_is_refused_by_name():
    s = ec.initial_state(DEFAULT)
    with pytest.raises(ec.PlantInputError) as ei:
        ec.plant_step(DEFAULT, s, f_cmd=0.0, h=100.0)
    assert ei.value.name == "step_size" and "the plant state was left unchanged" in str(ei.value)
    assert "RK4" in str(ei.value) and "n_substeps" in str(ei.value)


def test_the_rk4_step_limit_is_exact_from_both_sides():
    """The sub-step must keep every eigenvalue of the linearised plant (friction at its steepest,
    f_coulomb / v_coulomb_smooth) inside RK4's stability region, which holds the left half-disc
    of radius 2.5: |R(z)| < 1 there for R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24."""
    import cmath

    def R(z):
        return 1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24

    assert max(abs(R(ec.RK4_STABLE_RADIUS * cmath.exp(1j * math.radians(t)))) for t in range(90, 181)) < 1.0
    p = DEFAULT
    h_max = ec.max_step_size(p)
    c = p.b_device + p.b_hand + p.f_coulomb / p.v_coulomb_smooth
    m = p.total_mass_kg
    lam = (c + math.sqrt(c * c - 4 * m * p.k_hand)) / (2 * m)
    assert h_max == pytest.approx(p.n_substeps * ec.RK4_STABLE_RADIUS / lam, rel=1e-12)
    assert 0.04 < h_max < 0.05  # 43 ms with the defaults: 43 samples at 1 kHz
    s = ec.initial_state(p)
    ec.plant_step(p, s, f_cmd=0.0, h=h_max)
    with pytest.raises(ec.PlantInputError, match="step_size"):
        ec.plant_step(p, s, f_cmd=0.0, h=h_max * (1 + 1e-9))
    # more sub-steps allow a longer step
    assert ec.max_step_size(replace(p, n_substeps=100)) == pytest.approx(10 * h_max)
