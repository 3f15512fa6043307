"""Every comparison of the plant core (``fmu_src/tdpa_excalibur_core.py``) at its threshold and
one ulp or one encoder count either side: the wall surface, the wall damper's sign and its
"never pulls" floor, both edges of the damped object, the friction compensation's dead band, the
actuator limit, the parameter ranges, and the refusals' exact words."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest
from tdpa.fmu_src import tdpa_excalibur_core as ec

H = 1e-3
INF = math.inf
DEFAULT = ec.ExcaliburParams()
COUNT = DEFAULT.encoder_resolution  # 8 um


def up(x: float) -> float:
    return math.nextafter(x, INF)


def down(x: float) -> float:
    return math.nextafter(x, -INF)


# ---------------------------------------------------------------------------------------------
# The virtual wall and the damped object
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("x_wall", [0.0, 0.01])
def test_the_wall_pushes_only_past_its_surface(x_wall):
    p = replace(DEFAULT, x_wall=x_wall)
    assert ec.virtual_environment_force(p, x_wall, 0.0) == 0.0  # on the surface: no force
    assert ec.virtual_environment_force(p, x_wall - COUNT, 0.0) == 0.0
    assert ec.virtual_environment_force(p, up(x_wall), 0.0) == p.k_wall * (up(x_wall) - x_wall) > 0.0
    assert ec.virtual_environment_force(p, x_wall + COUNT, 0.0) == p.k_wall * ((x_wall + COUNT) - x_wall)
    # a damper on the surface itself adds nothing either: b v starts one ulp inside
    damped = replace(p, b_wall=100.0)
    assert ec.virtual_environment_force(damped, x_wall, 0.1) == 0.0
    assert ec.virtual_environment_force(damped, up(x_wall), 0.1) == damped.k_wall * (up(x_wall) - x_wall) + 10.0
    # and the outputs call it contact only past the surface
    for x_meas, contact in ((x_wall, False), (up(x_wall), True), (down(x_wall), False)):
        s = ec.PlantState(x=x_meas, v=0.0, x_meas=x_meas, v_meas=0.0)
        assert ec.outputs_of(p, s).in_contact is contact


def test_the_wall_damper_adds_b_v_and_never_pulls():
    p = replace(DEFAULT, b_wall=100.0)
    pen = 3 * COUNT
    # moving in (v > 0): the damper adds to the spring; moving out slowly: it subtracts
    assert ec.virtual_environment_force(p, pen, 0.1) == p.k_wall * pen + 100.0 * 0.1
    assert ec.virtual_environment_force(p, pen, -0.01) == p.k_wall * pen - 100.0 * 0.01
    # moving out fast: k pen + b v < 0 would pull the device into the wall: 0 instead
    assert ec.virtual_environment_force(p, pen, -10.0) == 0.0
    # at the floor itself (k pen = -b v exactly): 0 either way; one ulp of v either side
    v_zero = -p.k_wall * pen / 100.0
    assert p.k_wall * pen + 100.0 * v_zero == 0.0
    assert ec.virtual_environment_force(p, pen, v_zero) == 0.0
    assert ec.virtual_environment_force(p, pen, down(v_zero)) == 0.0
    assert ec.virtual_environment_force(p, pen, up(v_zero)) == p.k_wall * pen + 100.0 * up(v_zero) > 0.0
    # with b_wall = 0 the velocity plays no part
    assert ec.virtual_environment_force(DEFAULT, pen, -10.0) == DEFAULT.k_wall * pen


OBJ = replace(DEFAULT, obj_enabled=True, obj_x_start=-0.06, obj_x_end=-0.01, b_obj=300.0)


@pytest.mark.parametrize("edge, inside", [("obj_x_start", up), ("obj_x_end", down)])
def test_both_edges_of_the_damped_object_from_both_sides(edge, inside):
    x = getattr(OBJ, edge)
    outside = down if inside is up else up
    v = 0.2
    assert ec.virtual_environment_force(OBJ, x, v) == 300.0 * v  # on the edge: inside
    assert ec.virtual_environment_force(OBJ, inside(x), v) == 300.0 * v
    assert ec.virtual_environment_force(OBJ, outside(x), v) == 0.0
    step = -COUNT if inside is up else COUNT  # one encoder count outside
    assert ec.virtual_environment_force(OBJ, x + step, v) == 0.0
    assert ec.virtual_environment_force(OBJ, x - step, v) == 300.0 * v
    # disabled, the region does nothing
    assert ec.virtual_environment_force(replace(OBJ, obj_enabled=False), x, v) == 0.0


def test_an_object_region_inside_the_wall_adds_to_the_wall():
    p = replace(OBJ, obj_x_start=0.0, obj_x_end=0.001)
    pen = 2 * COUNT
    assert ec.virtual_environment_force(p, pen, -0.1) == p.k_wall * pen + 300.0 * -0.1


# ---------------------------------------------------------------------------------------------
# The haptic controller's friction compensation and gravity term
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_friction_compensation_dead_band_from_both_sides(sign):
    p = replace(DEFAULT, fc_gain=1.5, fc_deadband=0.005, f_gravity_comp=0.25)
    d = 0.005
    assert ec.haptic_controller_force(p, sign * d) == 0.25  # at the dead band: no compensation
    assert ec.haptic_controller_force(p, sign * down(d)) == 0.25
    assert ec.haptic_controller_force(p, sign * up(d)) == 0.25 - sign * 1.5  # assists the motion
    assert ec.haptic_controller_force(p, 0.0) == 0.25
    assert ec.haptic_controller_force(replace(p, fc_deadband=0.0), sign * 5e-324) == 0.25 - sign * 1.5


# ---------------------------------------------------------------------------------------------
# The encoder and the measured velocity
# ---------------------------------------------------------------------------------------------

def test_quantise_rounds_to_the_nearest_count_and_zero_resolution_is_exact():
    assert ec.quantise(0.123456789, 0.0) == 0.123456789
    assert ec.quantise(3.4 * COUNT, COUNT) == 3 * COUNT
    assert ec.quantise(3.6 * COUNT, COUNT) == 4 * COUNT
    assert ec.quantise(-3.6 * COUNT, COUNT) == -4 * COUNT
    assert ec.quantise(2.5, 1.0) == 2.0 and ec.quantise(3.5, 1.0) == 4.0  # half to even


def test_a_filter_below_1_hz_filters_too():
    p = replace(DEFAULT, v_filter_cutoff=0.5)
    s0 = ec.initial_state(p)
    s1, o1 = ec.plant_step(p, s0, f_cmd=0.0, h=H)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 0.5 * H)
    assert o1.v == s0.v_meas + alpha * ((s1.x_meas - s0.x_meas) / H - s0.v_meas) != (s1.x_meas - s0.x_meas) / H


def test_the_velocity_filter_is_off_at_zero_cutoff_and_on_above():
    s0 = ec.initial_state(DEFAULT)
    s1, o1 = ec.plant_step(DEFAULT, s0, f_cmd=0.0, h=H)
    assert o1.v == (s1.x_meas - s0.x_meas) / H  # raw backward difference
    p = replace(DEFAULT, v_filter_cutoff=50.0)
    s0 = ec.initial_state(p)
    s1, o1 = ec.plant_step(p, s0, f_cmd=0.0, h=H)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 50.0 * H)
    raw = (s1.x_meas - s0.x_meas) / H
    assert o1.v == s0.v_meas + alpha * (raw - s0.v_meas)


def test_the_first_measured_velocity_is_the_approach_speed_over_the_counts():
    s = ec.initial_state(DEFAULT, H)
    x0 = DEFAULT.x_wall - DEFAULT.gap
    prev = ec.quantise(x0 - DEFAULT.v_approach * H, COUNT)
    assert s.x == x0 and s.v == DEFAULT.v_approach and s.x_meas == ec.quantise(x0, COUNT)
    assert s.v_meas == (s.x_meas - prev) / H


# ---------------------------------------------------------------------------------------------
# The actuator limit, the delay line, the step size
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_actuator_limit_from_both_sides(sign):
    s0 = ec.initial_state(DEFAULT)
    for f_cmd, applied in ((200.0, 200.0), (up(200.0), 200.0), (down(200.0), down(200.0))):
        s1, o = ec.plant_step(DEFAULT, s0, f_cmd=sign * f_cmd, h=H)
        assert o.f_applied == sign * applied
        # the actuator's work is that of the held force over the step
        assert s1.E_actuator == -(sign * applied) * (s1.x - s0.x)


def test_a_stepped_state_with_a_delay_line_cannot_be_stepped_again():
    p = replace(DEFAULT, delay_samples=2)
    s0 = ec.initial_state(p)
    s1, _ = ec.plant_step(p, s0, f_cmd=1.0, h=H)
    with pytest.raises(ec.PlantStateError, match="was already stepped"):
        ec.plant_step(p, s0, f_cmd=1.0, h=H)
    s2, o2 = ec.plant_step(p, s1, f_cmd=2.0, h=H)
    _, o3 = ec.plant_step(p, s2, f_cmd=3.0, h=H)
    assert (o2.f_applied, o3.f_applied) == (0.0, 1.0)  # two samples late
    # without a delay line a state can be stepped as often as one likes
    t0 = ec.initial_state(DEFAULT)
    assert ec.plant_step(DEFAULT, t0, f_cmd=1.0, h=H)[0] == ec.plant_step(DEFAULT, t0, f_cmd=1.0, h=H)[0]


def test_step_size_must_be_positive_from_both_sides():
    s0 = ec.initial_state(DEFAULT)
    s1, _ = ec.plant_step(DEFAULT, s0, f_cmd=0.0, h=1e-9)
    assert s1.n == 1
    for h in (0.0, -0.0, -5e-324):
        with pytest.raises(ec.PlantInputError) as ei:
            ec.plant_step(DEFAULT, s0, f_cmd=0.0, h=h)
        assert (ei.value.name, ei.value.value) == ("step_size", h)
        assert str(ei.value) == f"input step_size = {h!r} must be > 0 s; the plant state was left unchanged"


@pytest.mark.parametrize("value", [math.nan, INF, "x", None])
def test_a_non_finite_command_is_refused_by_name_and_value(value):
    with pytest.raises(ec.PlantInputError) as ei:
        ec.plant_step(DEFAULT, ec.initial_state(DEFAULT), f_cmd=value, h=H)
    assert ei.value.name == "f_cmd" and ei.value.value is value
    assert str(ei.value) == f"input f_cmd = {value!r} is not a finite number; the plant state was left unchanged"


def test_the_rk4_limit_at_a_critically_damped_plant_and_without_dynamics():
    # c^2 = 4 m k exactly: m = 1, c = 2, k = 1 -> the repeated eigenvalue 1 /s
    p = replace(DEFAULT, m_device=1.0, m_hand=0.0, b_device=2.0, b_hand=0.0, f_coulomb=0.0, k_hand=1.0,
                n_substeps=4)
    assert ec.max_step_size(p) == 4 * ec.RK4_STABLE_RADIUS / 1.0
    # c^2 - 4 m k == 0 in floating point (m = 1.8, c = 3, k = 1.25), where the repeated root c / 2m
    # and sqrt(k / m) differ in the last bit: the limit takes c / 2m
    q = replace(p, m_device=1.8, b_device=3.0, k_hand=1.25)
    assert 3.0 * 3.0 - 4.0 * 1.8 * 1.25 == 0.0 and 3.0 / (2.0 * 1.8) != math.sqrt(1.25 / 1.8)
    assert ec.max_step_size(q) == 4 * ec.RK4_STABLE_RADIUS / (3.0 / (2.0 * 1.8))
    # just over-damped (c^2 - 4 m k = 0.4, below 1): the faster real root
    q = replace(p, k_hand=0.9)
    assert ec.max_step_size(q) == 4 * ec.RK4_STABLE_RADIUS / ((2.0 + math.sqrt(2.0 * 2.0 - 4.0 * 0.9)) / 2.0)
    # under-damped: |lambda| = sqrt(k / m), with m != 1 so k / m and k m differ
    q = replace(p, m_device=1.8, b_device=1.0)
    assert ec.max_step_size(q) == 4 * ec.RK4_STABLE_RADIUS / math.sqrt(1.0 / 1.8)
    p = replace(p, b_device=1.0)
    assert ec.max_step_size(p) == 4 * ec.RK4_STABLE_RADIUS / math.sqrt(1.0)
    # over-damped: the faster root (c + sqrt(c^2 - 4 m k)) / 2m
    p = replace(p, b_device=5.0)
    assert ec.max_step_size(p) == 4 * ec.RK4_STABLE_RADIUS / ((5.0 + math.sqrt(21.0)) / 2.0)
    # no spring, no damping: nothing to destabilise
    p = replace(p, b_device=0.0, k_hand=0.0)
    assert ec.max_step_size(p) == INF


# ---------------------------------------------------------------------------------------------
# Parameter ranges from both sides, with the words of each refusal
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("spec", [s for s in ec.PARAMETER_SPECS if s.minimum is not None], ids=lambda s: s.name)
def test_each_lower_bound_from_both_sides(spec):
    lo = spec.minimum
    if spec.kind == "Integer":
        ok, bad = (lo + 1, lo) if spec.strict_min else (lo, lo - 1)
        ec.validate_parameter(spec.name, int(ok))
        bad = int(bad)
    else:
        ok, bad = (up(lo), lo) if spec.strict_min else (lo, down(lo))
        ec.validate_parameter(spec.name, ok)
    with pytest.raises(ec.PlantParameterError) as ei:
        ec.validate_parameter(spec.name, bad)
    unit = "" if spec.unit == "1" else f" {spec.unit}"
    op = ">" if spec.strict_min else ">="
    lo_text = str(lo) if isinstance(lo, int) else f"{lo:g}"
    assert (ei.value.name, ei.value.value) == (spec.name, bad)
    assert str(ei.value) == f"parameter {spec.name} = {bad!r} is invalid: must be {op} {lo_text}{unit}"


@pytest.mark.parametrize("spec", [s for s in ec.PARAMETER_SPECS if s.maximum is not None], ids=lambda s: s.name)
def test_each_upper_bound_from_both_sides(spec):
    hi = int(spec.maximum)
    ec.validate_parameter(spec.name, hi)
    with pytest.raises(ec.PlantParameterError) as ei:
        ec.validate_parameter(spec.name, hi + 1)
    assert str(ei.value) == f"parameter {spec.name} = {hi + 1!r} is invalid: must be <= {hi}"


@pytest.mark.parametrize("value", [math.nan, INF, True, "1", None])
def test_a_real_parameter_must_be_a_finite_number(value):
    with pytest.raises(ec.PlantParameterError) as ei:
        ec.validate_parameter("k_wall", value)
    assert (ei.value.name, ei.value.value) == ("k_wall", value)
    assert str(ei.value) == f"parameter k_wall = {value!r} is invalid: must be a finite number [N/m]"


def test_integer_and_boolean_parameters():
    ec.validate_parameter("n_substeps", 3.0)  # a whole float is a whole number
    with pytest.raises(ec.PlantParameterError) as ei:
        ec.validate_parameter("n_substeps", 2.5)
    assert str(ei.value) == "parameter n_substeps = 2.5 is invalid: must be a whole number"
    for ok in (True, False, 0, 1):
        ec.validate_parameter("obj_enabled", ok)
    for bad in (2, -1, 0.5, "1", None):
        with pytest.raises(ec.PlantParameterError) as ei:
            ec.validate_parameter("obj_enabled", bad)
        assert str(ei.value) == f"parameter obj_enabled = {bad!r} is invalid: must be a Boolean"
    with pytest.raises(ec.PlantParameterError) as ei:
        ec.validate_parameter("wall_stiffness", 1.0)
    assert str(ei.value) == "parameter wall_stiffness = 1.0 is invalid: is not a plant parameter"


def test_the_object_region_may_be_empty_but_not_reversed():
    p = replace(OBJ, obj_x_end=OBJ.obj_x_start)
    assert p.validate() is p
    bad = replace(OBJ, obj_x_end=down(OBJ.obj_x_start))
    with pytest.raises(ec.PlantParameterError) as ei:
        bad.validate()
    assert (ei.value.name, ei.value.value) == ("obj_x_end", bad.obj_x_end)
    assert str(ei.value) == (f"parameter obj_x_end = {bad.obj_x_end!r} is invalid: "
                             f"must be >= obj_x_start = {OBJ.obj_x_start!r} m")


def test_the_moving_mass_may_be_the_device_alone_however_light():
    assert replace(DEFAULT, m_hand=0.0).validate().total_mass_kg == DEFAULT.m_device
    assert replace(DEFAULT, m_device=5e-324, m_hand=0.0).validate().total_mass_kg == 5e-324


def test_range_text_of_each_kind_of_bound():
    spec = ec.SPEC_BY_NAME
    assert spec["k_wall"].range_text() == ">= 0"
    assert spec["m_device"].range_text() == "> 0"
    assert spec["delay_samples"].range_text() == "0 ... 1000"
    assert spec["x_wall"].range_text() == ""
    assert ec.ParamSpec("q", "1", 0, "Integer", "", "", 1, True, 9).range_text() == "> 1, <= 9"
    assert ec.ParamSpec("q", "1", 0.0, "Real", "", "", None, False, 2.5).range_text() == "<= 2.5"


def test_the_damping_and_mass_totals():
    assert DEFAULT.total_mass_kg == DEFAULT.m_device + DEFAULT.m_hand == 1.8
    assert DEFAULT.total_damping_N_s_per_m == DEFAULT.b_device + DEFAULT.b_hand == 34.9


def test_reset_noise_is_exactly_zero_when_off_and_in_range_when_on():
    assert all(ec.reset_noise_force(DEFAULT, n) == 0.0 for n in range(5))
    p = replace(DEFAULT, reset_noise=0.5, noise_seed=7)
    values = [ec.reset_noise_force(p, n) for n in range(2000)]
    assert all(-0.5 <= u < 0.5 for u in values) and len(set(values)) == len(values)
    assert abs(sum(values) / len(values)) < 0.03  # mean of a uniform on [-0.5, 0.5)
    assert values != [ec.reset_noise_force(replace(p, noise_seed=8), n) for n in range(2000)]


def test_an_unknown_parameter_name_is_refused_with_its_value_and_the_known_names():
    with pytest.raises(ec.PlantParameterError) as ei:
        ec.ExcaliburParams.from_fmu_values({"k_wall": 1.0, "wall_k": 2.5})
    assert (ei.value.name, ei.value.value) == ("wall_k", 2.5)
    assert str(ei.value) == ("parameter wall_k = 2.5 is invalid: is not a plant parameter (known: "
                             + ", ".join(s.name for s in ec.PARAMETER_SPECS) + ")")


def test_delay_lines_are_equal_only_with_the_same_commands_in_the_same_order():
    assert ec.DelayLine([1.0, 2.0]) == ec.DelayLine([2.0, 1.0], oldest=1)  # the same fifo
    assert ec.DelayLine([1.0, 2.0]) != ec.DelayLine([2.0, 1.0])
    assert ec.DelayLine([1.0]) != ec.DelayLine([1.0, 1.0])
    assert ec.DelayLine([1.0]) != [1.0]


def test_the_initial_state_assumes_the_default_1_ms_step():
    assert ec.initial_state(DEFAULT) == ec.initial_state(DEFAULT, 1e-3)
    assert ec.initial_state(DEFAULT).v_meas != ec.initial_state(DEFAULT, 2e-3).v_meas


def test_a_step_whose_result_would_be_infinite_is_refused_by_the_results_name():
    # 2 m deep in a wall of 1e308 N/m: f_ve = 2e308 N overflows
    p = replace(DEFAULT, k_wall=1e308, encoder_resolution=0.0)
    s = ec.PlantState(x=2.0, v=0.0, x_meas=2.0, v_meas=0.0)
    with pytest.raises(ec.PlantInputError) as ei:
        ec.plant_step(p, s, f_cmd=0.0, h=H)
    assert (ei.value.name, ei.value.value) == ("f_ve", INF)
    assert str(ei.value) == "result f_ve = inf would result from this step; the plant state was left unchanged"


def test_regression_the_reset_noise_sequence_is_fixed_by_seed_and_sample():
    """Regression: the noise values a run sees (runs repeat exactly, on any machine); paired with
    the independent check of test_reset_noise_is_exactly_zero_when_off_and_in_range_when_on (the
    range and mean of a uniform on [-reset_noise, reset_noise), distinct values, seed dependence)."""
    p = replace(DEFAULT, reset_noise=0.5, noise_seed=7)
    assert [ec.reset_noise_force(p, n) for n in range(4)] == [
        0.3251894241893655, 0.024745332601195047, -0.028139399168184975, 0.469234051863746]
    p = replace(DEFAULT, reset_noise=2.0, noise_seed=2**31 - 1)
    assert [ec.reset_noise_force(p, n) for n in (0, 10**6)] == [-1.2799540850914246, 1.6275004447857673]


def test_the_kinetic_energy_output_is_half_m_v_squared():
    s = ec.PlantState(x=0.0, v=-0.3, x_meas=0.0, v_meas=0.0)
    assert ec.outputs_of(DEFAULT, s).E_kinetic == 0.5 * (DEFAULT.m_device + DEFAULT.m_hand) * 0.09


def test_a_state_built_with_a_delay_list_belongs_to_its_own_sample():
    p = replace(DEFAULT, delay_samples=2)
    s = ec.PlantState(x=-0.003, v=0.2, x_meas=-0.003, v_meas=0.2, f_pending=[1.5, 2.5], n=7)
    assert s.f_pending.n == 7 and s.f_pending.fifo() == [1.5, 2.5]
    s1, o1 = ec.plant_step(p, s, f_cmd=3.5, h=H)  # steppable: its line is at its sample
    assert (s1.n, o1.f_applied, s1.f_pending.fifo()) == (8, 1.5, [2.5, 3.5])


def test_the_refusals_of_a_step_name_the_step_size_and_its_value():
    s = ec.initial_state(DEFAULT)
    h_max = ec.max_step_size(DEFAULT)
    h = up(h_max)
    with pytest.raises(ec.PlantInputError) as ei:
        ec.plant_step(DEFAULT, s, f_cmd=0.0, h=h)
    assert (ei.value.name, ei.value.value) == ("step_size", h)
    assert str(ei.value) == (f"input step_size = {h!r} is too long for 10 RK4 sub-steps: their integration is "
                             f"unstable above h = {h_max:.6g} s (raise n_substeps); the plant state was left unchanged")
    # 1e200 m from the hand's equilibrium: the hand spring's energy (x_eq - x)^2 overflows
    p = replace(DEFAULT, k_hand=0.0, encoder_resolution=0.0)
    far = ec.PlantState(x=1e200, v=0.0, x_meas=1e200, v_meas=0.0)
    with pytest.raises(ec.PlantInputError) as ei:
        ec.plant_step(p, far, f_cmd=0.0, h=H)
    assert (ei.value.name, ei.value.value) == ("step_size", H)
    assert str(ei.value) == "input step_size = 0.001 makes the plant state overflow; the plant state was left unchanged"


# no spring, damper or friction: one RK4 sub-step, the device driven by its actuator alone
BARE = replace(DEFAULT, b_device=0.0, b_hand=0.0, f_coulomb=0.0, k_hand=0.0, n_substeps=1, encoder_resolution=0.0)


def test_a_step_whose_velocity_or_position_overflows_is_refused_by_that_name():
    # 1e300 N on 1e-8 kg: each RK4 stage's acceleration is -1e308 m/s^2 and their sum overflows,
    # while the position (from the stage velocities, about 1e305 m/s) stays finite
    p = replace(BARE, m_device=1e-8, m_hand=0.0, f_max=1e300)
    s = ec.PlantState(x=0.0, v=0.0, x_meas=0.0, v_meas=0.0)
    with pytest.raises(ec.PlantInputError) as ei:
        ec.plant_step(p, s, f_cmd=1e300, h=H)
    assert (ei.value.name, ei.value.value) == ("v_true", -INF)
    # at 1e308 m/s with no force the velocity stays finite and the position overflows
    s = ec.PlantState(x=0.0, v=1e308, x_meas=0.0, v_meas=0.0)
    with pytest.raises(ec.PlantInputError) as ei:
        ec.plant_step(BARE, s, f_cmd=0.0, h=H)
    assert (ei.value.name, ei.value.value) == ("x_true", INF)
    assert str(ei.value) == "result x_true = inf would result from this step; the plant state was left unchanged"


def test_an_encoder_increment_whose_count_overflows_reads_infinity_and_the_step_is_refused():
    # 3 mm / 5e-324 m is beyond the largest double: the reading is -inf, not 0
    assert ec.quantise(-0.003, 5e-324) == -INF and ec.quantise(0.003, 5e-324) == INF
    p = replace(DEFAULT, encoder_resolution=5e-324)
    s = ec.PlantState(x=-0.003, v=0.2, x_meas=-0.003, v_meas=0.2)
    with pytest.raises(ec.PlantInputError) as ei:
        ec.plant_step(p, s, f_cmd=0.0, h=H)
    assert (ei.value.name, ei.value.value) == ("x_meas", -INF)


def test_the_noise_output_is_the_samples_noise_at_any_amplitude():
    for amplitude in (1.0, 0.5):
        p = replace(DEFAULT, reset_noise=amplitude, noise_seed=3)
        s = ec.initial_state(p)
        assert ec.outputs_of(p, s).f_reset_noise == ec.reset_noise_force(p, 0) != 0.0
        for n in range(1, 4):
            s, o = ec.plant_step(p, s, f_cmd=0.0, h=H)
            assert o.f_reset_noise == ec.reset_noise_force(p, n) != 0.0
            assert -amplitude <= o.f_reset_noise < amplitude


def test_the_energy_balance_closes_from_the_outputs_alone():
    """What the FMU reports balances: E_kinetic(n) - E_kinetic(0) = E_actuator + W_hand -
    D_damping - D_friction, to the integration error, on a contact run with every term active."""
    p = replace(DEFAULT, b_wall=20.0)
    s = ec.initial_state(p)
    o0 = o = ec.outputs_of(p, s)
    for _ in range(300):
        s, o = ec.plant_step(p, s, f_cmd=o.f_ve + o.f_hc, h=H)
    assert (o.W_hand, o.D_damping, o.D_friction) == (s.W_hand, s.D_damping, s.D_friction)
    assert min(abs(o.E_actuator), abs(o.W_hand), o.D_damping, o.D_friction) > 1e-3
    residual = (o.E_kinetic - o0.E_kinetic) - (o.E_actuator + o.W_hand - o.D_damping - o.D_friction)
    assert abs(residual) < 1e-6
