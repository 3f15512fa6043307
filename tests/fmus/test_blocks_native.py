"""The native C 3-axis plant (ExcaliburBlocksNative) equals the Python 3-axis core bit for bit:
closed loops of the 3-axis study's scenarios with the M-port core as controller, and random
parameter sets with random commands from starts inside the blocks, so that faces of every axis
and both normals, edges, corners and two overlapping blocks are in contact; it refuses a bad
command, step or parameter with the core's words and changes nothing."""
from __future__ import annotations

import math
import random

import pytest
from fmpy.fmi2 import fmi2Discard, fmi2Error, fmi2OK
from tdpa import multiaxis
from tdpa.build.multiaxis import BLOCKS_NATIVE_NAME
from tdpa.fmu_src import tdpa_excalibur3_core as plant3
from tdpa.fmu_src import tdpa_multiaxis_core as ma

AXES = plant3.AXES
H = 1e-3


@pytest.fixture(scope="module")
def native(built_multiaxis_fmus):
    if BLOCKS_NATIVE_NAME not in built_multiaxis_fmus:
        pytest.skip("no C compiler: tdpa build did not build the native 3-axis plant")
    return built_multiaxis_fmus[BLOCKS_NATIVE_NAME]


def _outputs(fmu) -> list[str]:
    return [v.name for v in fmu.md.modelVariables if v.causality == "output"]


def _same(got, want) -> bool:
    if math.isnan(want):
        return math.isnan(got)
    return got == want and math.copysign(1.0, got) == math.copysign(1.0, want)


def _assert_same(fmu, names, want: dict, k: int) -> None:
    got = fmu.get(names)
    bad = [n for n in names if not _same(float(got[n]), float(want[n]))]
    assert not bad, (k, {n: (got[n], want[n]) for n in bad})


def _contact_face(p, out) -> tuple | None:
    """``(axis, normal)`` of the face the core's blocks push through, or None."""
    for lo, hi in p.blocks:
        hit = plant3.block_force(p.k_wall, p.b_wall, lo, hi, out.x, out.v)
        if hit is not None:
            return hit[0], 1 if hit[1] < 0 else -1
    return None


# a face hit straight on, a corner with both POs and the reset, sliding along a face (the random
# parameter sets below reach every face, edge and corner)
SCENARIOS = ("face/summed-reset", "corner/per-axis-reset", "slide/per-axis-reset")


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_closed_loop_of_the_study_equals_the_core_bit_for_bit(native, open_fmu, scenario):
    p, c = multiaxis.split_start_values(multiaxis.get_scenario(scenario).start_values)
    fmu = open_fmu(native)
    assert fmu.initialize({k: v for k, v in p.to_fmu_values().items()}) == fmi2OK
    names = _outputs(fmu)
    ps = plant3.initial_state(p, H)
    po = plant3.outputs_of(p, ps)
    _assert_same(fmu, names, po.as_fmu_outputs(), 0)
    cs = ma.initial_state(c, 3)
    co = ma.initial_outputs(cs)
    contact = 0
    for k in range(600):
        fmu.set({f"f_cmd_{a}": f for a, f in zip(AXES, co.f_out, strict=True)})
        assert fmu.step(k * H, H) == fmi2OK, fmu.messages[-3:]
        ps, po = plant3.plant3_step(p, ps, f_cmd=co.f_out, h=H)
        _assert_same(fmu, names, po.as_fmu_outputs(), k + 1)
        contact += po.in_contact
        cs, co = ma.multiaxis_step(c, cs, v=po.v, f_ve=po.f_ve, f_hc=po.f_hc, f_reset_noise=po.f_reset_noise, dt=H)
    assert contact > 50  # the device hit the blocks


def _random_parameters(rng: random.Random, corner: int) -> dict:
    """A random parameter set whose start is just inside corner ``corner`` (0-7: bit i set = the
    upper face along axis i) of block 1, the hand pressing 6 mm further in, with a second block,
    block 1 moved 5 mm along x, in the sets at an upper x face and in half the others."""
    values = {"k_wall": rng.choice([90e3, 2e4, 3e5]), "b_wall": rng.choice([0.0, 5.0, 40.0]),
              "encoder_resolution": rng.choice([8e-6, 0.0, 1e-4]), "f_max": rng.choice([200.0, 7.0]),
              "delay_samples": rng.choice([0, 0, 1, 3]), "v_filter_cutoff": rng.choice([0.0, 150.0]),
              "reset_noise": rng.choice([0.0, 0.3]), "noise_seed": rng.choice([1, 2**31 - 2, 2**31 - 1]),
              "fc_deadband": rng.choice([0.005, 0.0]), "m_hand": rng.choice([0.8, 0.0]),
              "block2_enabled": corner & 1 or rng.random() < 0.5, "block2_x_min": 0.005, "block2_x_max": 0.045,
              "block2_z_min": -0.02, "block2_z_max": 0.02}
    for i, a in enumerate(AXES):
        values[f"m_device_{a}"] = rng.uniform(0.3, 2.0)
        values[f"f_coulomb_{a}"] = rng.choice([1.0, 0.0, 3.0])
        values[f"fc_gain_{a}"] = rng.choice([1.0, 0.0])
        values[f"f_gravity_comp_{a}"] = rng.choice([0.0, -2.5])
        lo, hi = (0.0, 0.04) if a == "x" else (-0.02, 0.02)
        face, inward = (hi, -1.0) if corner >> i & 1 else (lo, 1.0)
        values[f"x0_{a}"] = face + inward * rng.uniform(0.0002, 0.0015)
        values[f"x_eq_{a}"] = face + inward * 0.006
        values[f"v0_{a}"] = rng.uniform(-0.1, 0.1)
    return values


def _faces_within(p, x, depth: float) -> int:
    """How many faces of block 1 the sampled position is inside of by less than ``depth``."""
    lo, hi = p.blocks[0]
    return sum((0.0 < x[i] - lo[i] < depth) + (0.0 < hi[i] - x[i] < depth) for i in range(3))


def _run_random(native, open_fmu, seed: int) -> dict:
    rng = random.Random(seed)
    values = _random_parameters(rng, corner=seed % 8)
    p = plant3.Excalibur3Params(**values).validate()
    fmu = open_fmu(native)
    assert fmu.initialize(values) == fmi2OK
    names = _outputs(fmu)
    state = plant3.initial_state(p, H)
    _assert_same(fmu, names, plant3.outputs_of(p, state).as_fmu_outputs(), 0)
    seen = {"faces": set(), "edges": 0, "corners": 0, "two_blocks": 0}
    for k in range(250):
        f_cmd = [rng.choice([0.0, -0.0, rng.uniform(-20, 20), rng.uniform(-400, 400), 1e-310]) for _ in AXES]
        fmu.set({f"f_cmd_{a}": f for a, f in zip(AXES, f_cmd, strict=True)})
        assert fmu.step(k * H, H) == fmi2OK, fmu.messages[-3:]
        state, out = plant3.plant3_step(p, state, f_cmd=f_cmd, h=H)
        _assert_same(fmu, names, out.as_fmu_outputs(), k + 1)
        face = _contact_face(p, out)
        if face is not None:
            seen["faces"].add(face)
            near = _faces_within(p, out.x, 0.002)
            seen["edges"] += near == 2
            seen["corners"] += near == 3
            seen["two_blocks"] += sum(f != 0.0 for f in out.f_ve) > 1
    return seen


def test_random_parameters_and_commands_equal_the_core_bit_for_bit(native, open_fmu):
    seen = [_run_random(native, open_fmu, seed) for seed in range(8)]
    faces = set().union(*(s["faces"] for s in seen))
    # every face (each axis, both normals) pushed, within 2 mm of edges and corners, two blocks at once
    assert faces == {(i, n) for i in range(3) for n in (-1, 1)}, faces
    assert sum(s["edges"] for s in seen) > 20 and sum(s["corners"] for s in seen) > 20, seen
    assert sum(s["two_blocks"] for s in seen) > 0, seen


# (parameters, f_cmd, step): a refused step, and the core's error
REFUSED_STEPS = [
    ({}, [0.0, math.nan, 0.0], H),
    ({}, [0.0, 0.0, -math.inf], H),
    ({}, [0.0, 0.0, 0.0], 1.0),  # too long for the RK4 sub-steps
    ({}, [0.0, 0.0, 0.0], 0.0),
    ({"v0_y": 1e154}, [0.0, 0.0, 0.0], H),  # the y axis's hand work overflows: named W_hand_y
    ({"v0_y": 1e160}, [0.0, 0.0, 0.0], H),  # the hand spring's work overflows
    ({"b_wall": 1e308, "x0_x": 0.001, "v0_x": 5.0}, [0.0, 0.0, 0.0], H),  # the blocks' force: f_ve_x
]


@pytest.mark.parametrize("parameters, f_cmd, h", REFUSED_STEPS)
def test_a_refused_step_has_the_cores_words_and_changes_nothing(native, open_fmu, parameters, f_cmd, h):
    p = plant3.Excalibur3Params(**parameters).validate()
    state = plant3.initial_state(p, H)
    with pytest.raises(plant3.PlantInputError) as err:
        plant3.plant3_step(p, state, f_cmd=f_cmd, h=h)
    fmu = open_fmu(native)
    assert fmu.initialize(parameters) == fmi2OK
    names = _outputs(fmu)
    before = fmu.get(names)
    fmu.set({f"f_cmd_{a}": f for a, f in zip(AXES, f_cmd, strict=True)})
    assert fmu.step(0.0, h) in (fmi2Discard, fmi2Error)
    assert str(err.value) in fmu.messages[-1][2], (str(err.value), fmu.messages[-1])
    after = fmu.get(names)
    assert all(_same(float(after[n]), float(before[n])) for n in names)
    if parameters:  # the initial outputs are the core's too
        _assert_same(fmu, names, plant3.outputs_of(p, state).as_fmu_outputs(), 0)
    if "v0_y" in parameters or "b_wall" in parameters:
        return  # every step from this state is refused
    fmu.set({f"f_cmd_{a}": 1.5 for a in AXES})
    assert fmu.step(0.0, H) == fmi2OK, fmu.messages[-3:]
    _, out = plant3.plant3_step(p, state, f_cmd=[1.5] * 3, h=H)
    _assert_same(fmu, names, out.as_fmu_outputs(), 1)


@pytest.mark.parametrize("parameters", [{"block1_y_max": -0.02}, {"block2_z_max": 0.0, "block2_z_min": 0.01},
                                        {"m_device_z": 0.0, "m_hand": 0.0}, {"m_device_y": -1.0},
                                        {"n_substeps": 0}, {"encoder_resolution": math.nan},
                                        {"noise_seed": -1}])
def test_a_bad_parameter_is_refused_with_the_cores_words(native, open_fmu, parameters):
    with pytest.raises(plant3.PlantParameterError) as err:
        plant3.Excalibur3Params(**parameters).validate()
    fmu = open_fmu(native)
    assert fmu.initialize(parameters) == fmi2Error
    assert any(str(err.value) in text for _, _, text in fmu.messages), (str(err.value), fmu.messages[-3:])
