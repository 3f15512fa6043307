"""Every comparison of the PO/PC core (``fmu_src/tdpa_passivity_core.py``) tested at its
threshold and one ulp either side, and every refusal checked for the exact name, value and words
it reports.

The thresholds are the ones the core's docstring states; values one ulp away come from
``math.nextafter``. The same values are in the native differential inputs
(``test_native_controller.py``) and in the kit's sequences (``tdpa.kit.cases``).
"""
from __future__ import annotations

import math
from dataclasses import replace

import pytest
from tdpa.fmu_src import tdpa_passivity_core as pc

DT = 1e-3
INF = math.inf


def up(x: float) -> float:
    return math.nextafter(x, INF)


def down(x: float) -> float:
    return math.nextafter(x, -INF)


def step(params, state=None, *, v=0.1, f_ve=0.0, f_hc=0.0, dt=DT, f_reset_noise=0.0):
    return pc.passivity_step(params.validate(), state or pc.initial_state(), v=v, f_ve=f_ve, f_hc=f_hc, dt=dt,
                             f_reset_noise=f_reset_noise)


OWING = pc.PassivityState(E_obs=-1e-3, n=3)  # a PO that owes 1 mJ


# ---------------------------------------------------------------------------------------------
# Parameter ranges: each bound accepted at the bound, refused one ulp outside, with the message
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, inside, outside, requirement", [
    ("eps", 0.0, -5e-324, "must be >= 0 N"),
    ("tau", 0.0, -5e-324, "must be >= 0 s"),
    ("f_max", 5e-324, 0.0, "must be > 0 N"),
    ("v_min", 0.0, -5e-324, "must be >= 0 m/s"),
    ("a_max", 0.0, -5e-324, "must be >= 0 N.s/m"),
    ("pairing", 1, 2, "must be 0 (paper) or 1 (held)"),
    ("pairing", 0, -1, "must be 0 (paper) or 1 (held)"),
    ("reset_mode", 1, 2, "must be 0 (zero) or 1 (credit_only)"),
    ("reset_mode", 0, -1, "must be 0 (zero) or 1 (credit_only)"),
    ("reset_signal", 1, 2, "must be 0 (f_ve) or 1 (f_ve + f_hc)"),
    ("reset_signal", 0, -1, "must be 0 (f_ve) or 1 (f_ve + f_hc)"),
    ("reset_order", 1, 2, "must be 0 (after the PO update) or 1 (before it)"),
    ("reset_order", 0, -1, "must be 0 (after the PO update) or 1 (before it)"),
])
def test_each_parameter_bound_from_both_sides(name, inside, outside, requirement):
    ok = replace(pc.PassivityParams(), **{name: inside})
    assert ok.validate() is ok
    bad = replace(pc.PassivityParams(), **{name: outside})
    with pytest.raises(pc.PassivityParameterError) as ei:
        bad.validate()
    assert (ei.value.name, ei.value.value) == (name, outside)
    assert str(ei.value) == f"parameter {name} = {outside!r} is invalid: {requirement}"


@pytest.mark.parametrize("name", ["eps", "tau", "f_max", "v_min", "a_max"])
@pytest.mark.parametrize("value", [math.nan, INF, -INF, True, "0.2", None])
def test_a_real_parameter_must_be_a_finite_number(name, value):
    bad = replace(pc.PassivityParams(), **{name: value})
    with pytest.raises(pc.PassivityParameterError) as ei:
        bad.validate()
    assert ei.value.name == name and ei.value.value is value
    assert str(ei.value) == f"parameter {name} = {value!r} is invalid: must be a finite number"


def test_integers_and_the_largest_finite_value_are_valid_reals():
    for name in ("eps", "tau", "f_max", "v_min", "a_max"):
        for value in (1, 1.7976931348623157e308):
            p = replace(pc.PassivityParams(), **{name: value})
            assert p.validate() is p


# ---------------------------------------------------------------------------------------------
# Inputs: INPUT_LIMIT and dt > 0 from both sides, the refusals' words
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("var", ["v", "f_ve", "f_hc", "f_reset_noise"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_input_limit_from_both_sides(var, sign):
    p = pc.PassivityParams(pc_enabled=False, f_max=1e300)
    at = sign * pc.INPUT_LIMIT
    kw = dict(v=1e-200, f_ve=0.0, f_hc=0.0, f_reset_noise=0.0)
    kw[var] = at
    s, _ = step(p, **kw)  # the limit itself is accepted
    assert s.n == 1
    kw[var] = math.nextafter(at, sign * INF)
    with pytest.raises(pc.PassivityInputError) as ei:
        step(p, **kw)
    assert (ei.value.name, ei.value.value) == (var, kw[var])
    assert str(ei.value) == (f"input {var} = {kw[var]!r} is beyond the input limit of 1e+100 in magnitude; "
                             "the PO state was left unchanged")


@pytest.mark.parametrize("var", ["v", "f_ve", "f_hc", "f_reset_noise", "dt"])
@pytest.mark.parametrize("value", [math.nan, INF, "x", None])
def test_a_non_finite_input_is_refused_by_name_and_value(var, value):
    kw = dict(v=0.1, f_ve=0.0, f_hc=0.0, f_reset_noise=0.0, dt=DT)
    kw[var] = value
    with pytest.raises(pc.PassivityInputError) as ei:
        step(pc.PassivityParams(), OWING, **kw)
    assert ei.value.name == var and ei.value.value is value
    assert str(ei.value) == f"input {var} = {value!r} is not a finite number; the PO state was left unchanged"


def test_dt_must_be_positive_from_both_sides():
    s, o = step(pc.PassivityParams(), OWING, v=0.1, dt=5e-324)  # the least positive dt is a step
    assert s.n == OWING.n + 1 and o.E_obs == -1e-3
    for dt in (0.0, -0.0, -5e-324):
        with pytest.raises(pc.PassivityInputError) as ei:
            step(pc.PassivityParams(), OWING, dt=dt)
        assert (ei.value.name, ei.value.value) == ("dt", dt)
        assert str(ei.value) == f"input dt = {dt!r} must be > 0 s; the PO state was left unchanged"


def test_a_result_that_would_overflow_is_refused_by_the_name_of_the_result():
    # v f2 dT = 1e100 * 1e100 * 1e200 = inf: the PO update itself overflows
    with pytest.raises(pc.PassivityInputError) as ei:
        step(pc.PassivityParams(pc_enabled=False), v=1e100, f_ve=1e100, dt=1e200)
    assert (ei.value.name, ei.value.value) == ("E_obs", INF)
    assert str(ei.value) == "result E_obs = inf would result from these inputs; the PO state was left unchanged"


# ---------------------------------------------------------------------------------------------
# The reset rule: |f_r| < eps, the quiet time against tau, its order, its signal
# ---------------------------------------------------------------------------------------------

RESET0 = pc.PassivityParams(pc_enabled=False, reset_enabled=True, eps=0.2, tau=0.0)  # fires when quiet


@pytest.mark.parametrize("f, quiet", [
    (0.2, False), (down(0.2), True), (up(0.2), False),
    (-0.2, False), (up(-0.2), True), (down(-0.2), False), (0.0, True),
])
def test_quiet_is_strictly_below_eps_on_both_signs(f, quiet):
    s0 = pc.PassivityState(E_obs=5e-3)
    s, o = step(RESET0, s0, v=0.0, f_ve=f)
    assert o.reset_active is quiet
    assert o.E_obs == (0.0 if quiet else 5e-3)
    assert s.quiet_time == (DT if quiet else 0.0)
    assert o.reset_count == (1 if quiet else 0)


def test_the_reset_noise_adds_to_the_tested_force_at_the_threshold():
    s0 = pc.PassivityState(E_obs=5e-3)
    # 0.15 + 0.05 = 0.2 (exactly, in doubles): not quiet; 0.25 - 0.05 = 0.2: not quiet either
    assert not step(RESET0, s0, v=0.0, f_ve=0.15, f_reset_noise=0.05)[1].reset_active
    assert not step(RESET0, s0, v=0.0, f_ve=0.25, f_reset_noise=-0.05)[1].reset_active
    assert step(RESET0, s0, v=0.0, f_ve=0.25, f_reset_noise=-0.06)[1].reset_active
    assert step(RESET0, s0, v=0.0, f_ve=0.1, f_reset_noise=0.05)[1].reset_active


def test_reset_signal_chooses_f_ve_or_the_whole_force_at_the_threshold():
    s0 = pc.PassivityState(E_obs=5e-3)
    whole = replace(RESET0, reset_signal=pc.RESET_SIGNAL_F_VE_PLUS_F_HC)
    # f_ve quiet, f_ve + f_hc = 0.2 at eps: only the f_ve reading fires
    assert step(RESET0, s0, v=0.0, f_ve=0.1, f_hc=0.1)[1].reset_active
    assert not step(whole, s0, v=0.0, f_ve=0.1, f_hc=0.1)[1].reset_active
    # f_ve loud, f_ve + f_hc = 0.25 - 0.0625 = 0.1875 (exact) below eps: only the whole-force reading
    assert not step(RESET0, s0, v=0.0, f_ve=0.25, f_hc=-0.0625)[1].reset_active
    assert step(whole, s0, v=0.0, f_ve=0.25, f_hc=-0.0625)[1].reset_active


# tau such that (tau - 0.5 dT) - 1e-12 max(tau, dT) rounds to exactly 2 dT = 0.002 s (dT = 1 ms):
# the second quiet sample lands on the threshold itself; one ulp of tau either side moves it
TAU_AT_2 = 0.0025000000000025002


def _threshold(tau, dt):
    return tau - 0.5 * dt - 1e-12 * max(tau, dt)


def test_the_quiet_time_fires_at_the_threshold_and_not_one_ulp_before():
    assert _threshold(TAU_AT_2, DT) == DT + DT and _threshold(up(TAU_AT_2), DT) > DT + DT
    assert _threshold(down(TAU_AT_2), DT) < DT + DT
    for tau, fires in ((TAU_AT_2, [False, True]), (up(TAU_AT_2), [False, False]),
                       (down(TAU_AT_2), [False, True])):
        p = replace(RESET0, tau=tau)
        s = pc.initial_state()
        got = []
        for _ in range(2):
            s, o = step(p, s, v=0.0, f_ve=0.0)
            got.append(o.reset_active)
        assert got == fires, tau


def test_half_a_sample_of_tau_rounds_to_the_nearer_count_with_the_relative_margin():
    # tau = 2.5 dT: round half down (2 samples) thanks to the 1e-12 margin; 2.5 dT + 1 ns: 3 samples
    for tau, n_fire in ((0.0025, 2), (0.0025 + 1e-9, 3), (0.0015, 1), (0.0035, 3)):
        p = replace(RESET0, tau=tau)
        s = pc.initial_state()
        flags = []
        for _ in range(4):
            s, o = step(p, s, v=0.0, f_ve=0.0)
            flags.append(o.reset_active)
        assert flags == [k + 1 >= n_fire for k in range(4)], tau
    # tau = 0: every quiet sample fires, whatever dT
    s, o = step(replace(RESET0, tau=0.0), v=0.0, f_ve=0.0, dt=1.0)
    assert o.reset_active and s.quiet_time == 1.0


def test_reset_order_before_the_update_keeps_this_samples_energy():
    before = replace(RESET0, reset_order=pc.RESET_BEFORE_UPDATE)
    s0 = pc.PassivityState(E_obs=5e-3)
    # quiet sample with v f2 dT = 0.1 * 0.1 * 1e-3 = 1e-5 J
    assert step(RESET0, s0, v=0.1, f_ve=0.1)[1].E_obs == 0.0
    assert step(before, s0, v=0.1, f_ve=0.1)[1].E_obs == 0.1 * 0.1 * 1e-3
    credit = replace(before, reset_mode=pc.RESET_CREDIT_ONLY)
    owing = pc.PassivityState(E_obs=-5e-3)
    assert step(credit, owing, v=0.1, f_ve=0.1)[1].E_obs == -5e-3 + 0.1 * 0.1 * 1e-3
    assert step(credit, s0, v=0.1, f_ve=0.1)[1].E_obs == 0.1 * 0.1 * 1e-3


def test_credit_only_reset_at_zero_and_one_ulp_either_side():
    credit = replace(RESET0, reset_mode=pc.RESET_CREDIT_ONLY, reset_order=pc.RESET_BEFORE_UPDATE)
    for e0, e_after in ((0.0, 0.0), (5e-324, 0.0), (-5e-324, -5e-324)):
        _, o = step(credit, pc.PassivityState(E_obs=e0), v=0.0, f_ve=0.0)
        assert o.E_obs == e_after and math.copysign(1.0, o.E_obs) == math.copysign(1.0, e_after)


def test_reset_count_counts_rising_edges_only():
    s = pc.PassivityState(reset_active=True, reset_count=4)
    s1, o = step(RESET0, s, v=0.0, f_ve=0.0)
    assert o.reset_count == 4 and o.reset_active  # still the same episode
    s2, o = step(RESET0, s1, v=0.0, f_ve=1.0)
    assert o.reset_count == 4 and not o.reset_active
    _, o = step(RESET0, s2, v=0.0, f_ve=0.0)
    assert o.reset_count == 5  # a new episode


# ---------------------------------------------------------------------------------------------
# The PC's conditions: E < 0, |v| > v_min, the denominator's and the damping's floors, a_max
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("e0, acts", [(0.0, False), (-0.0, False), (-5e-324, True), (5e-324, False)])
def test_the_pc_acts_only_for_a_negative_po(e0, acts):
    s, o = step(pc.PassivityParams(), pc.PassivityState(E_obs=e0), v=0.1, f_ve=0.0)
    assert o.E_obs == e0
    if acts:  # -E / (dT v^2) = 5e-324 / 1e-5 is subnormal: the least normal damping
        assert o.alpha == pc.DBL_MIN and o.f_pc == pc.DBL_MIN * 0.1
    else:
        assert o.alpha == 0.0 and o.f_pc == 0.0 and o.f_out == 0.0 and s.D_prev == 0.0


@pytest.mark.parametrize("v_min", [0.05, 1.0])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_v_min_from_both_sides(v_min, sign):
    p = pc.PassivityParams(v_min=v_min)
    for v, acts in ((v_min, False), (up(v_min), True), (down(v_min), False)):
        v = sign * v
        _, o = step(p, OWING, v=v)
        if acts:
            assert o.alpha == 1e-3 / (DT * v * v) and o.f_pc == o.alpha * v
        else:
            assert o.alpha == 0.0 and o.f_pc == 0.0


def test_a_velocity_of_one_is_an_ordinary_velocity():
    _, o = step(pc.PassivityParams(), OWING, v=1.0)
    assert o.alpha == 1.0 and o.f_out == 1.0  # 1e-3 / (1e-3 * 1)
    _, o = step(pc.PassivityParams(), OWING, v=-1.0)
    assert o.alpha == 1.0 and o.f_out == -1.0


V_DEN_MIN = 2.0 ** -511  # dT v^2 = 2^-1022 = DBL_MIN exactly with dT = 1 s


def test_the_denominator_floor_from_both_sides():
    assert 1.0 * V_DEN_MIN * V_DEN_MIN == pc.DBL_MIN
    owing = pc.PassivityState(E_obs=-1e-300)
    p = pc.PassivityParams(a_max=1e299)
    _, o = step(p, owing, v=V_DEN_MIN, dt=1.0)  # at the floor: -E / den
    assert o.alpha == 1e-300 / pc.DBL_MIN
    _, o = step(p, owing, v=up(V_DEN_MIN), dt=1.0)
    assert o.alpha == 1e-300 / (up(V_DEN_MIN) * up(V_DEN_MIN))
    _, o = step(p, owing, v=down(V_DEN_MIN), dt=1.0)  # den subnormal: the cap
    assert o.alpha == 1e299
    _, o = step(p, owing, v=-V_DEN_MIN, dt=1.0)
    assert o.alpha == 1e-300 / pc.DBL_MIN and o.f_pc < 0


def test_the_damping_floor_from_both_sides():
    # dT v^2 = 1 (v = 1 m/s, dT = 1 s), so -E / den = -E: at DBL_MIN, one ulp above and below
    for e0, alpha in ((-pc.DBL_MIN, pc.DBL_MIN), (-up(pc.DBL_MIN), up(pc.DBL_MIN)),
                      (-down(pc.DBL_MIN), pc.DBL_MIN), (-5e-324, pc.DBL_MIN)):
        _, o = step(pc.PassivityParams(), pc.PassivityState(E_obs=e0), v=1.0, dt=1.0)
        assert o.alpha == alpha and o.f_pc == alpha


@pytest.mark.parametrize("a_max", [100.0, 40.0])
def test_a_max_from_both_sides(a_max):
    # a = 1e-3 / 1e-5 = 100 exactly: at the cap, one ulp above it and one below it
    for cap, alpha in ((a_max, min(100.0, a_max)), (up(100.0), 100.0), (down(100.0), down(100.0))):
        _, o = step(pc.PassivityParams(a_max=cap), OWING, v=0.1)
        assert o.alpha == alpha
    _, o = step(pc.PassivityParams(a_max=0.0), OWING, v=0.1)
    assert o.alpha == 0.0 and o.f_out == 0.0


# ---------------------------------------------------------------------------------------------
# The actuator limit at f_max and one ulp either side, on both signs
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_f_max_from_both_sides(sign):
    p = pc.PassivityParams(pc_enabled=False, f_max=200.0)
    for f2, out in ((200.0, 200.0), (up(200.0), 200.0), (down(200.0), down(200.0))):
        _, o = step(p, v=0.1, f_ve=sign * f2)
        assert o.f_out == sign * out
    # with the PC on and f2 at the limit: a v pushing further out delivers nothing and all of the
    # wanted dissipation stays owed; a v back inside delivers all of it
    on = pc.PassivityParams(f_max=200.0)
    # E = -0.05 + 0.1 * 200 * 1e-3 = -0.03, a = 0.03 / 1e-5 = 3000
    _, o = step(on, pc.PassivityState(E_obs=-0.05), v=sign * 0.1, f_ve=sign * 200.0)
    assert o.f_out == sign * 200.0 and o.f_pc == 0.0 and o.E_pc == 0.0
    assert o.alpha == pytest.approx(3000.0, rel=1e-12) and o.E_undelivered == pytest.approx(0.03, rel=1e-12)
    # E = -1e-3 - 0.02 = -0.021, a = 2100, a v = -210 (sign of -v): f_out = -10, f_pc = -210
    _, o = step(on, OWING, v=-sign * 0.1, f_ve=sign * 200.0)
    assert o.f_out == pytest.approx(-sign * 10.0, rel=1e-12) and o.f_pc == pytest.approx(-sign * 210.0, rel=1e-12)
    assert o.E_undelivered == pytest.approx(0.0, abs=1e-17) and o.E_pc == pytest.approx(0.021, rel=1e-12)


def test_run_sequence_defaults_f_hc_to_zero_and_validates():
    outs = pc.run_sequence(pc.PassivityParams(), [0.1, 0.1], [1.0, 2.0])
    assert [o.f_out for o in outs] == [1.0, 2.0] and [o.E_obs for o in outs] == [1e-4, 1e-4 + 2e-4]
    outs = pc.run_sequence(pc.PassivityParams(pc_enabled=False), [0.1], [1.0], [-3.0], dt=0.5)
    assert outs[0].f_out == -2.0 and outs[0].E_obs == 0.1 * -2.0 * 0.5


def test_initial_outputs_carry_the_states_sums_and_no_force():
    s = pc.PassivityState(E_obs=-2.0, E_pc=3.0, E_undelivered=4.0, reset_count=5, reset_active=True,
                          f_out_prev=7.0, D_prev=8.0)
    o = pc.initial_outputs(s)
    assert o == pc.PassivityOutputs(f_out=0.0, E_obs=-2.0, alpha=0.0, f_pc=0.0, E_pc=3.0, reset_count=5,
                                    reset_active=True, E_undelivered=4.0)


def test_f_hc_and_the_reset_noise_default_to_zero():
    s, o = pc.passivity_step(pc.PassivityParams(pc_enabled=False), pc.initial_state(), v=0.1, f_ve=2.0, dt=DT)
    assert o.f_out == 2.0 and o.E_obs == 0.1 * 2.0 * DT


def test_run_sequence_stops_at_the_shortest_input():
    assert len(pc.run_sequence(pc.PassivityParams(), [0.1, 0.2, 0.3], [1.0, 2.0])) == 2
    assert len(pc.run_sequence(pc.PassivityParams(), [0.1, 0.2], [1.0, 2.0], [0.0])) == 1


BIG = 1.7976931348623157e308  # the largest double


@pytest.mark.parametrize("state, kw, name", [
    # a restored state whose sums sit at the largest double: the next addition overflows
    (pc.PassivityState(E_obs=-1e300, E_pc=BIG), dict(v=1.0, f_ve=0.0, dt=1.0), "E_pc"),  # delivers 1e300 J
    (pc.PassivityState(E_obs=-1e300, E_undelivered=BIG), dict(v=1.0, f_ve=150.0, dt=1.0), "E_undelivered"),
    (pc.PassivityState(quiet_time=BIG), dict(v=0.0, f_ve=0.0, dt=1e300), "quiet_time"),
])
def test_each_sum_that_would_overflow_is_refused_by_its_name(state, kw, name):
    p = pc.PassivityParams(f_max=1e300 if name == "E_pc" else 200.0, reset_enabled=name == "quiet_time")
    with pytest.raises(pc.PassivityInputError) as ei:
        pc.passivity_step(p, state, **kw)
    assert ei.value.name == name and ei.value.value == INF


def test_a_sum_at_the_largest_double_steps_on_while_nothing_is_added():
    # a = 1e300 / (1 s * 1 m^2/s^2): the PC delivers exactly what it wants, the shortfall adds 0
    p = pc.PassivityParams(f_max=1e300)
    s, o = pc.passivity_step(p, pc.PassivityState(E_obs=-1e300, E_undelivered=BIG), v=1.0, f_ve=0.0, dt=1.0)
    assert o.f_pc == 1e300 and o.E_pc == 1e300 and o.E_undelivered == BIG


# ---------------------------------------------------------------------------------------------
# The parameter table's ranges in words, and a bound of each kind from both sides
# ---------------------------------------------------------------------------------------------

def test_range_text_of_each_kind_of_bound():
    spec = {s.name: s for s in pc.PARAMETER_SPECS}
    assert spec["eps"].range_text() == ">= 0"
    assert spec["f_max"].range_text() == "> 0"
    assert spec["pairing"].range_text() == "0 ... 1"
    assert spec["pc_enabled"].range_text() == ""
    assert pc.ParamSpec("q", "1", 0, "Integer", "", "", 1, True, 9).range_text() == "> 1, <= 9"
    assert pc.ParamSpec("q", "N", 0.0, "Real", "", "", None, False, 2.5).range_text() == "<= 2.5"
    # whole-number bounds are written whole, however large
    assert pc.ParamSpec("q", "1", 0, "Integer", "", "", 0, False, 10**7).range_text() == "0 ... 10000000"


def test_an_upper_bound_from_both_sides_with_its_words():
    q = pc.ParamSpec("q", "N", 0.0, "Real", "", "", 0.0, False, 2.5)
    q.check(2.5)
    with pytest.raises(pc.PassivityParameterError) as ei:
        q.check(up(2.5))
    assert (ei.value.name, ei.value.value) == ("q", up(2.5))
    assert str(ei.value) == f"parameter q = {up(2.5)!r} is invalid: must be <= 2.5 N"
    # a dimensionless bound has no unit
    n = pc.ParamSpec("n", "1", 0, "Integer", "", "", 0, False, 9)
    assert (n.min_requirement(), n.max_requirement()) == ("must be >= 0", "must be <= 9")


def test_an_enumeration_starting_above_zero_refuses_the_values_below_it():
    e = pc.ParamSpec("e", "1", 1, "Integer", "", "", 1, False, 2, ("one", "two"))
    e.check(1)
    e.check(2)
    for bad in (0, 3):
        with pytest.raises(pc.PassivityParameterError) as ei:
            e.check(bad)
        assert str(ei.value) == f"parameter e = {bad} is invalid: must be 1 (one) or 2 (two)"


@pytest.mark.parametrize("value", [2, -1, 0.5, "1", None])
def test_a_boolean_parameter_refuses_anything_but_0_and_1(value):
    with pytest.raises(pc.PassivityParameterError) as ei:
        pc.PassivityParams(pc_enabled=value).validate()
    assert (ei.value.name, ei.value.value) == ("pc_enabled", value)
    assert str(ei.value) == f"parameter pc_enabled = {value!r} is invalid: must be a Boolean (true or false)"
    for ok in (True, False, 0, 1, 0.0, 1.0):
        pc.PassivityParams(pc_enabled=ok).validate()
