"""The 3-axis plant and loop on the cores: a face hit straight on is the one-axis experiment bit
for bit, the energy balance closes in 3-D, the nearest-face contact model's exact forces, and bad
input named by its axis with nothing changed."""
import math

import numpy as np
import pytest
from tdpa import multiaxis
from tdpa.build import reference
from tdpa.fmu_src import tdpa_excalibur3_core as p3
from tdpa.scenarios import get_scenario

ONE_AXIS_PAIRS = [("plant.x", "plant.x_x"), ("plant.v", "plant.v_x"), ("plant.f_ve", "plant.f_ve_x"),
                  ("plant.f_hc", "plant.f_hc_x"), ("plant.x_true", "plant.x_true_x"),
                  ("plant.v_true", "plant.v_true_x"), ("plant.f_applied", "plant.f_applied_x"),
                  ("plant.E_actuator", "plant.E_actuator"), ("plant.in_contact", "plant.in_contact"),
                  ("controller.f_out", "controller.f_out_x"), ("controller.E_obs", "controller.E_obs"),
                  ("controller.alpha", "controller.alpha_x"), ("controller.f_pc", "controller.f_pc_x"),
                  ("controller.E_pc", "controller.E_pc")]


@pytest.mark.parametrize("one_axis, variant, stop_time", [
    ("fig5", "summed", 1.0), ("fig6", "summed-reset", 1.0), ("fig6", "per-axis-reset", 0.6),
])
def test_face_hit_straight_on_is_the_one_axis_experiment_bit_for_bit(one_axis, variant, stop_time):
    r1 = reference.run_reference(get_scenario(one_axis).start_values, stop_time=stop_time)
    r3 = multiaxis.run_reference(multiaxis.get_scenario(f"face/{variant}").start_values, stop_time=stop_time)
    for a, b in ONE_AXIS_PAIRS:
        assert np.array_equal(r1[a], r3[b]), (a, b)
    if variant == "summed-reset":
        assert np.array_equal(r1["controller.reset_count"], r3["controller.reset_count"])
        assert r1["controller.reset_count"][-1] >= 2
    for a in ("y", "z"):  # the other axes never move and never feel a force
        for col in ("plant.x_true", "plant.f_ve", "controller.f_out"):
            assert not np.any(r3[f"{col}_{a}"])
    assert np.count_nonzero(r3["controller.f_pc_x"]) > 20  # the PC fired


def test_energy_balance_closes_in_3d_at_a_corner():
    r = multiaxis.run_reference(multiaxis.get_scenario("corner/summed").start_values, stop_time=0.4)
    ke = r["plant.E_kinetic"]
    supplied = r["plant.W_hand"] + r["plant.E_actuator"] - r["plant.D_damping"] - r["plant.D_friction"]
    assert np.max(np.abs(ke - ke[0] - supplied)) < 1e-9 * max(1.0, np.max(np.abs(r["plant.E_actuator"])))
    # a frictionless corner hit on its diagonal is an unstable equilibrium: the device slides off
    # onto one face (x_min) and the hand pulls it along it, past the y_max and z_max planes
    assert np.max(np.abs(r["plant.f_ve_x"])) > 50.0
    assert not np.any(r["plant.f_ve_y"]) and not np.any(r["plant.f_ve_z"])
    assert r["plant.x_true_y"][-1] < 0.02 - 0.005 and r["plant.x_true_z"][-1] < 0.02 - 0.005
    assert r["plant.in_contact"][-1]


K = 90e3
LO, HI = (0.0, -0.02, -0.02), (0.04, 0.02, 0.02)


def test_nearest_face_force_and_its_switch_at_the_bisector_from_both_sides():
    # 0.5 mm below x_min, 0.3 mm below y_max: pushed out through y_max (toward +y: negative)
    axis, f = p3.block_force(K, 0.0, LO, HI, (0.0005, 0.0197, 0.0), (0.0, 0.0, 0.0))
    assert (axis, f) == (1, -K * (0.02 - 0.0197))
    axis, f = p3.block_force(K, 0.0, LO, HI, (0.0003, 0.0195, 0.0), (0.0, 0.0, 0.0))
    assert (axis, f) == (0, K * 0.0003)
    # on the bisector the first face in order (x_min) wins
    axis, f = p3.block_force(K, 0.0, LO, HI, (0.0005, 0.0195, 0.0), (0.0, 0.0, 0.0))
    assert axis == 0
    # just outside any face: no force; exactly on the surface: none (as the one-axis wall)
    assert p3.block_force(K, 0.0, LO, HI, (0.001, 0.0201, 0.0), (0.0, 0.0, 0.0)) is None
    assert p3.block_force(K, 0.0, LO, HI, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) is None
    # the damper never pulls: leaving the x_max face fast gives 0, not a pull
    axis, f = p3.block_force(K, 1e4, LO, HI, (0.0399, 0.0, 0.0), (-0.5, 0.0, 0.0))
    assert (axis, f) == (0, -(K * (0.04 - 0.0399) + 1e4 * 0.5))
    axis, f = p3.block_force(K, 1e4, LO, HI, (0.0399, 0.0, 0.0), (0.5, 0.0, 0.0))
    assert (axis, f) == (0, -0.0)


def test_the_blocks_force_field_is_conservative():
    # the work of the sampled field around a closed path through the edge region is zero to the
    # path's discretisation: nearest-face contact stores energy and gives it back
    p = p3.Excalibur3Params(encoder_resolution=0.0).validate()
    n = 20000
    t = np.linspace(0.0, 2.0 * math.pi, n + 1)
    path = np.stack([0.0008 + 0.0006 * np.cos(t), 0.0192 + 0.0006 * np.sin(t), np.zeros_like(t)], axis=1)
    work = 0.0
    for k in range(n):
        mid = 0.5 * (path[k] + path[k + 1])
        f, _ = p3.virtual_environment_force(p, tuple(mid), (0.0, 0.0, 0.0))
        work += float(np.dot(f, path[k + 1] - path[k]))
    peak = K * 0.0014 * 0.0012  # force scale times the loop's size
    assert abs(work) < 1e-3 * peak


def test_bad_command_is_named_by_axis_and_changes_nothing():
    p = p3.Excalibur3Params(delay_samples=2).validate()
    s = p3.initial_state(p)
    s, _ = p3.plant3_step(p, s, f_cmd=(1.0, 2.0, 3.0), h=1e-3)
    saved = s.to_dict()
    for cmd, name in (((0.0, math.nan, 0.0), "f_cmd_y"), ((0.0, 0.0, math.inf), "f_cmd_z"), ((0.0, 0.0), "f_cmd")):
        with pytest.raises(p3.PlantInputError) as err:
            p3.plant3_step(p, s, f_cmd=cmd, h=1e-3)
        assert err.value.name == name and f"input {name} = " in str(err.value)
        assert s.to_dict() == saved
    with pytest.raises(p3.PlantInputError, match="step_size = 100.0"):
        p3.plant3_step(p, s, f_cmd=(0.0, 0.0, 0.0), h=100.0)
    assert s.to_dict() == saved
    again, _ = p3.plant3_step(p, p3.Plant3State.from_dict(saved), f_cmd=(0.0, 0.0, 0.0), h=1e-3)
    ahead, _ = p3.plant3_step(p, s, f_cmd=(0.0, 0.0, 0.0), h=1e-3)
    assert again.to_dict() == ahead.to_dict()
    assert [line.fifo() for line in (st.f_pending for st in ahead.axes)] == [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]


@pytest.mark.parametrize("values, name", [
    ({"block1_y_max": -0.02}, "block1_y_max"), ({"k_wall": -1.0}, "k_wall"), ({"m_device_z": 0.0}, "m_device_z"),
    ({"delay_samples": 1.5}, "delay_samples"), ({"x0_q": 0.0}, "x0_q")])
def test_bad_parameter_is_named(values, name):
    with pytest.raises(p3.PlantParameterError, match=f"parameter {name} = "):
        p3.Excalibur3Params.from_fmu_values(values).validate()
