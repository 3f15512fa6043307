"""The C99 plant model (fmu_src/native/plant/model.c) against the Python plant core, bit for bit:
the model with the glue's parameter checks and messages (glue_core.c) and its generated header,
compiled into a shared library with the FMU's flags and driven through ctypes, on the plant's
reference case, every scenario's closed loop, random parameter sets and random inputs with
extremes; the same refusals with the same messages. (Booleans are 0 or 1 by construction: the
glue stores an fmi2Boolean so, as pythonfmu does.)"""
from __future__ import annotations

import ctypes
import dataclasses
import math
import struct
import subprocess

import numpy as np
import pytest
from tdpa.build import native as native_build
from tdpa.build import native_facts, native_model, native_plant, reference
from tdpa.build import reference_results as build
from tdpa.fmu_src import tdpa_excalibur_core as core
from tdpa.fmu_src import tdpa_passivity_core as pc_core
from tdpa.scenarios import SCENARIOS

SPECS = core.PARAMETER_SPECS
STATE_FIELDS = ("x", "v", "x_meas", "v_meas", "f_applied", "E_actuator", "W_hand", "D_damping", "D_friction")
OUTPUT_FIELDS = tuple(f.name for f in dataclasses.fields(core.PlantOutputs))
_C_TYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}


class CParams(ctypes.Structure):
    _fields_ = [(s.name, _C_TYPE[s.kind]) for s in SPECS]


class CState(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in STATE_FIELDS] + [
        ("n", ctypes.c_longlong), ("n_pending", ctypes.c_int), ("oldest", ctypes.c_int),
        ("f_pending", ctypes.c_double * core.MAX_DELAY_SAMPLES)]


class COutputs(ctypes.Structure):
    _fields_ = [(f.name, ctypes.c_int if f.type in (bool, "bool") else ctypes.c_double)
                for f in dataclasses.fields(core.PlantOutputs)]


class CError(ctypes.Structure):
    _fields_ = [("what", ctypes.c_char_p), ("name", ctypes.c_char_p), ("value", ctypes.c_double),
                ("is_integer", ctypes.c_int), ("requirement", ctypes.c_char_p), ("text", ctypes.c_char * 160)]


def compile_model(out):
    """plant/model.c with glue_core.c and the generated model_table.h as a shared library with the
    FMU's CFLAGS, its functions visible."""
    cc = native_build.find_compiler()
    if cc is None:
        pytest.skip("no C compiler on this machine")
    flags = [f for f in native_build.CFLAGS if f != "-fvisibility=hidden"]
    src = native_facts.NATIVE_DIR
    (out.parent / native_model.GENERATED_HEADER).write_text(native_model.header_text(native_plant.plant_model()))
    subprocess.run([cc, *flags, "-I", str(out.parent), "-I", str(src), "-I", str(src / "plant"), "-o", str(out),
                    str(src / "plant" / "model.c"), str(src / "glue_core.c"), "-lm"], check=True, capture_output=True,
                   text=True)
    so = ctypes.CDLL(str(out))
    P, S, Out, E = (ctypes.POINTER(c) for c in (CParams, CState, COutputs, CError))
    so.glue_validate.argtypes = [P, E]
    so.excalibur_max_step_size.argtypes = [P]
    so.excalibur_max_step_size.restype = ctypes.c_double
    so.excalibur_initial_state.argtypes = [P, ctypes.c_double, S]
    so.excalibur_outputs_of.argtypes = [P, S, Out]
    so.excalibur_step.argtypes = [P, S, ctypes.c_double, ctypes.c_double, S, Out, E]
    so.glue_format_error.argtypes = [E, ctypes.c_char_p, ctypes.c_size_t]
    so.glue_default_params.argtypes = [P]
    return so


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return compile_model(tmp_path_factory.mktemp("plant_model") / "excalibur_model.so")


def bits(x) -> bytes:
    """The double's bytes: tells -0.0 from 0.0 and compares NaN payloads."""
    return struct.pack("<d", float(x))


def c_params(values: dict) -> CParams:
    p = CParams()
    for s in SPECS:
        setattr(p, s.name, int(values[s.name]) if s.kind != "Real" else float(values[s.name]))
    return p


def message(lib, err: CError) -> str:
    buf = ctypes.create_string_buffer(512)
    lib.glue_format_error(ctypes.byref(err), buf, len(buf))
    return buf.value.decode()


class CPlant:
    """The C model stepped like the Python core (one C state, written in place)."""

    def __init__(self, lib, p: core.ExcaliburParams, h0: float = 1e-3):
        self.lib, self.p = lib, c_params(p.to_fmu_values())
        self.state, self.out, self.err = CState(), COutputs(), CError()
        lib.excalibur_initial_state(ctypes.byref(self.p), h0, ctypes.byref(self.state))
        lib.excalibur_outputs_of(ctypes.byref(self.p), ctypes.byref(self.state), ctypes.byref(self.out))

    def step(self, f_cmd: float, h: float) -> str | None:
        """None, or the refusal's message (state and outputs left as they were)."""
        s = ctypes.byref(self.state)
        if self.lib.excalibur_step(ctypes.byref(self.p), s, f_cmd, h, s, ctypes.byref(self.out),
                                   ctypes.byref(self.err)):
            return message(self.lib, self.err)
        return None

    def assert_equal(self, ps: core.PlantState, po: core.PlantOutputs, where=""):
        for name in STATE_FIELDS:
            assert bits(getattr(self.state, name)) == bits(getattr(ps, name)), (where, name)
        assert self.state.n == ps.n, where
        pending = [self.state.f_pending[(self.state.oldest + i) % max(1, self.state.n_pending)]
                   for i in range(self.state.n_pending)]
        assert [bits(v) for v in pending] == [bits(v) for v in ps.f_pending.fifo()], where
        for name in OUTPUT_FIELDS:
            got, want = getattr(self.out, name), getattr(po, name)
            if isinstance(want, bool):
                assert bool(got) == want, (where, name)
            else:
                assert bits(got) == bits(want), (where, name, got, want)


def step_both(lib, p, inputs, h0=1e-3, c_changes=None):
    """Step the core and the C model through ``inputs`` (``(f_cmd, h)`` pairs), every state and
    output compared bit for bit; a refused step must be refused by both with the same message
    and leave both unchanged. Returns (accepted, refused)."""
    c = CPlant(lib, dataclasses.replace(p, **(c_changes or {})), h0)
    s = core.initial_state(p, h0)
    o = core.outputs_of(p, s)
    c.assert_equal(s, o, "initial")
    accepted = refused = 0
    for k, (f_cmd, h) in enumerate(inputs):
        why = c.step(f_cmd, h)
        try:
            s, o = core.plant_step(p, s, f_cmd=f_cmd, h=h)
        except core.PlantInputError as err:
            assert why == str(err), (k, f_cmd, h)
            refused += 1
        else:
            assert why is None, (k, f_cmd, h, why)
            accepted += 1
        c.assert_equal(s, o, (k, f_cmd, h))
    return accepted, refused


def test_defaults_are_the_tables(lib):
    p = CParams()
    lib.glue_default_params(ctypes.byref(p))
    for s in SPECS:
        assert bits(getattr(p, s.name)) == bits(s.default), s.name


def test_reference_case_is_bit_identical(lib):
    case = build.plant_reference_case()
    p = core.ExcaliburParams.from_fmu_values(case["parameters"]).validate()
    accepted, refused = step_both(lib, p, [(f, case["h"]) for f in case["f_cmd"]])
    assert (accepted, refused) == (300, 0)


def closed_loop_with_c_plant(lib, start_values, stop_time, step_size, coupling):
    """run_reference's loop with the C model as the plant; returns the plant's output rows."""
    p, c = reference.split_start_values(start_values)
    plant = CPlant(lib, p, step_size)
    cs = pc_core.initial_state()
    f_out, rows = 0.0, [[getattr(plant.out, n) for n in OUTPUT_FIELDS]]
    for _ in range(int(round(stop_time / step_size))):
        if coupling == "gauss-seidel":
            assert plant.step(f_out, step_size) is None
            cs, co = pc_core.passivity_step(c, cs, v=plant.out.v, f_ve=plant.out.f_ve, f_hc=plant.out.f_hc,
                                            dt=step_size, f_reset_noise=plant.out.f_reset_noise)
        else:
            cs, co = pc_core.passivity_step(c, cs, v=plant.out.v, f_ve=plant.out.f_ve, f_hc=plant.out.f_hc,
                                            dt=step_size, f_reset_noise=plant.out.f_reset_noise)
            assert plant.step(f_out, step_size) is None
        f_out = co.f_out
        rows.append([getattr(plant.out, n) for n in OUTPUT_FIELDS])
    return rows


def closed_loop_with_core(start_values, stop_time, step_size, coupling):
    p, c = reference.split_start_values(start_values)
    s = core.initial_state(p, step_size)
    o = core.outputs_of(p, s)
    cs = pc_core.initial_state()
    f_out, rows = 0.0, [[getattr(o, n) for n in OUTPUT_FIELDS]]
    for _ in range(int(round(stop_time / step_size))):
        if coupling == "gauss-seidel":
            s, o = core.plant_step(p, s, f_cmd=f_out, h=step_size)
            cs, co = pc_core.passivity_step(c, cs, v=o.v, f_ve=o.f_ve, f_hc=o.f_hc, dt=step_size,
                                            f_reset_noise=o.f_reset_noise)
        else:
            cs, co = pc_core.passivity_step(c, cs, v=o.v, f_ve=o.f_ve, f_hc=o.f_hc, dt=step_size,
                                            f_reset_noise=o.f_reset_noise)
            s, o = core.plant_step(p, s, f_cmd=f_out, h=step_size)
        f_out = co.f_out
        rows.append([getattr(o, n) for n in OUTPUT_FIELDS])
    return rows


LOOPS = [(name, sc.start_values, sc.stop_time_s, sc.step_size_s, sc.coupling) for name, sc in SCENARIOS.items()]
LOOPS += [  # the noise of reading I3, a computational delay, the velocity filter, Jacobi coupling
    ("fig6-noise", {**SCENARIOS["fig6"].start_values, "plant.reset_noise": 0.072, "plant.noise_seed": 12345},
     1.0, 1e-3, "gauss-seidel"),
    ("fig5-delay-filter", {"plant.delay_samples": 3, "plant.v_filter_cutoff": 200.0, "plant.b_wall": 20.0},
     1.0, 1e-3, "gauss-seidel"),
    ("fig5-jacobi", {}, 1.0, 1e-3, "jacobi"),
]


@pytest.mark.parametrize("name, start_values, stop_time, step_size, coupling", LOOPS, ids=[x[0] for x in LOOPS])
def test_every_scenario_closed_loop_is_bit_identical(lib, name, start_values, stop_time, step_size, coupling):
    got = closed_loop_with_c_plant(lib, start_values, stop_time, step_size, coupling)
    want = closed_loop_with_core(start_values, stop_time, step_size, coupling)
    assert len(got) == len(want) == int(round(stop_time / step_size)) + 1
    for k, (a, b) in enumerate(zip(got, want, strict=True)):
        assert [bits(x) for x in a] == [bits(x) for x in b], (name, k)
    # the loop did what the scenario is about: contact happened
    assert any(row[OUTPUT_FIELDS.index("in_contact")] for row in want)


def random_params(rng) -> dict:
    """A parameter set with every parameter drawn within its range over four decades around its
    default (sign either way where the range allows); in half the sets one parameter is then set
    to an extreme value (a bound, just past one, subnormal, huge, inf, NaN)."""
    values = {}
    for s in SPECS:
        if s.kind == "Boolean":
            values[s.name] = int(rng.integers(0, 2))
        elif s.kind == "Integer":
            lo = int(s.minimum)
            values[s.name] = int(rng.integers(lo, lo + 13))
        else:
            base = s.default if s.default != 0.0 else 1.0
            sign = -1.0 if s.minimum is None and rng.random() < 0.3 else 1.0
            values[s.name] = float(sign * abs(base) * 10.0 ** rng.uniform(-2, 2))
    if values["obj_x_end"] < values["obj_x_start"] and rng.random() < 0.8:
        values["obj_x_start"], values["obj_x_end"] = values["obj_x_end"], values["obj_x_start"]
    if rng.random() < 0.5:
        s = SPECS[int(rng.integers(len(SPECS)))]
        if s.kind == "Boolean":
            values[s.name] = 1 - values[s.name]
        elif s.kind == "Integer":
            lo, hi = int(s.minimum), int(s.maximum)
            values[s.name] = int(rng.choice([lo, lo - 1, hi] + ([hi + 1] if hi < 2**31 - 1 else [])))
        else:
            values[s.name] = float(rng.choice([0.0, -0.0, 5e-324, -5e-324, 1e-300, 1e300, -1e300, math.inf,
                                               -math.inf, math.nan]))
    if values["delay_samples"] > 20:
        values["delay_samples"] = 20 + int(values["delay_samples"]) % 7
    return values


def random_inputs(rng, n=150):
    seq = []
    for _ in range(n):
        r = rng.random()
        f = float(rng.normal(0.0, 100.0))
        h = 1e-3
        if r < 0.04:
            f = float(rng.choice([math.nan, math.inf, -math.inf, 1e300, -1e308]))
        elif r < 0.08:
            h = float(rng.choice([0.0, -1e-3, math.nan, math.inf, 5e-324, 10.0, 1e3, 2e-3, 1e-6]))
        seq.append((f, h))
    return seq


@pytest.mark.parametrize("seed", range(40))
def test_random_parameter_sets_are_bit_identical_or_refused_alike(lib, seed):
    rng = np.random.default_rng(seed)
    for _ in range(10):
        values = random_params(rng)
        err = CError()
        refused = lib.glue_validate(ctypes.byref(c_params(values)), ctypes.byref(err))
        try:
            p = core.ExcaliburParams.from_fmu_values(
                {s.name: (bool(values[s.name]) if s.kind == "Boolean" and values[s.name] in (0, 1) else values[s.name])
                 for s in SPECS}).validate()
        except core.PlantParameterError as why:
            assert refused == 1 and message(lib, err) == str(why), values
            continue
        assert refused == 0, (values, message(lib, err))
        assert bits(lib.excalibur_max_step_size(ctypes.byref(c_params(values)))) == bits(core.max_step_size(p))
        step_both(lib, p, random_inputs(rng))


BOUNDS = [(s, s.minimum, math.nextafter(s.minimum, -math.inf) if s.kind == "Real" else s.minimum - 1,
           "min") for s in SPECS if s.minimum is not None and not s.strict_min]
BOUNDS += [(s, math.nextafter(s.minimum, math.inf), s.minimum, "strict") for s in SPECS if s.strict_min]
# noise_seed's maximum is the largest 32-bit Integer: nothing above it reaches the C model
BOUNDS += [(s, s.maximum, s.maximum + 1, "max") for s in SPECS if s.maximum is not None and s.maximum < 2**31 - 1]


@pytest.mark.parametrize("spec, valid, invalid, side", BOUNDS, ids=[f"{b[0].name}-{b[3]}" for b in BOUNDS])
def test_each_bound_is_checked_from_both_sides_with_the_cores_message(lib, spec, valid, invalid, side):
    base = core.ExcaliburParams().to_fmu_values()
    err = CError()
    assert lib.glue_validate(ctypes.byref(c_params({**base, spec.name: valid})), ctypes.byref(err)) == 0
    core.ExcaliburParams(**{**base, spec.name: valid}).validate()
    assert lib.glue_validate(ctypes.byref(c_params({**base, spec.name: invalid})), ctypes.byref(err)) == 1
    with pytest.raises(core.PlantParameterError) as why:
        core.ExcaliburParams(**{**base, spec.name: invalid}).validate()
    assert message(lib, err) == str(why.value)


def test_cross_parameter_check_and_non_finite_reals(lib):
    base = core.ExcaliburParams().to_fmu_values()
    for change in ({"obj_x_start": 0.1, "obj_x_end": 0.0999}, {"k_wall": math.nan}, {"x_wall": -math.inf}):
        err = CError()
        assert lib.glue_validate(ctypes.byref(c_params({**base, **change})), ctypes.byref(err)) == 1
        with pytest.raises(core.PlantParameterError) as why:
            core.ExcaliburParams(**{**base, **change}).validate()
        assert message(lib, err) == str(why.value)


def test_refusals_leave_the_state_and_name_the_value(lib):
    p = core.ExcaliburParams(delay_samples=2, reset_noise=0.5).validate()
    h_max = core.max_step_size(p)
    seq = [(1.0, 1e-3), (math.nan, 1e-3), (2.0, -0.0), (3.0, math.nextafter(h_max, math.inf)), (4.0, h_max),
           (5.0, 1e-3), (1e308, 1e-3), (-1e308, 1e-3), (6.0, 1e-3)]
    accepted, refused = step_both(lib, p, seq)
    assert refused == 3 and accepted == 6
    # a tiny encoder increment whose counts overflow: refused as a non-finite reading, not a crash
    p = core.ExcaliburParams(encoder_resolution=5e-324).validate()
    accepted, refused = step_both(lib, p, [(0.0, 1e-3)] * 3)
    assert refused == 3


def test_the_comparison_catches_a_model_one_ulp_off(lib):
    """The C model given a wall stiffness one ulp above the core's fails the reference case: the
    bit comparison is not blind."""
    case = build.plant_reference_case()
    p = core.ExcaliburParams().validate()
    with pytest.raises(AssertionError):
        step_both(lib, p, [(f, case["h"]) for f in case["f_cmd"]], c_changes={"k_wall": math.nextafter(90e3, 1e6)})


# ---------------------------------------------------------------------------------------------
# Every comparison of the C model at its threshold and one ulp or one encoder count either side
# ---------------------------------------------------------------------------------------------

COUNT = core.ExcaliburParams().encoder_resolution


def up(x: float) -> float:
    return math.nextafter(x, math.inf)


def down(x: float) -> float:
    return math.nextafter(x, -math.inf)


def boundary_points(p: core.ExcaliburParams) -> list[tuple[float, float]]:
    """(x_meas, v_meas) on every threshold of the outputs and one ulp / one count either side: the
    wall surface, the damper's floor k pen = -b v, both edges of the object, the dead band."""
    xs = [p.x_wall, up(p.x_wall), down(p.x_wall), p.x_wall + COUNT, p.x_wall - COUNT]
    for edge in (p.obj_x_start, p.obj_x_end):
        xs += [edge, up(edge), down(edge), edge + COUNT, edge - COUNT]
    d = p.fc_deadband
    vs = [0.0, -0.0, d, up(d), down(d), -d, -up(d), -down(d), 0.2, -0.2, 5e-324, -5e-324]
    points = [(x, v) for x in xs for v in vs]
    if p.b_wall > 0.0:
        pen = 3 * COUNT
        v_zero = -p.k_wall * pen / p.b_wall  # k pen + b v == 0 exactly for these numbers
        points += [(p.x_wall + pen, v) for v in (v_zero, up(v_zero), down(v_zero))]
    return points


OUTPUT_CASES = {
    "defaults": {},
    "wall_off_origin_damper": {"x_wall": 0.01, "b_wall": 100.0},
    "object": {"obj_enabled": True, "obj_x_start": -0.06, "obj_x_end": -0.01, "b_obj": 300.0},
    "object_inside_wall": {"obj_enabled": True, "obj_x_start": 0.0, "obj_x_end": 0.001, "b_wall": 100.0},
    "empty_object": {"obj_enabled": True, "obj_x_start": -0.02, "obj_x_end": -0.02},
    "dead_band_gravity": {"fc_gain": 1.5, "fc_deadband": 0.005, "f_gravity_comp": 0.25},
    "no_dead_band": {"fc_deadband": 0.0, "fc_gain": 2.0},
    "noise": {"reset_noise": 0.5, "noise_seed": 7},
    "noise_largest_seed": {"reset_noise": 2.0, "noise_seed": 2**31 - 1},
}


@pytest.mark.parametrize("name", list(OUTPUT_CASES))
def test_outputs_are_bit_identical_on_every_threshold_from_both_sides(lib, name):
    p = core.ExcaliburParams(**OUTPUT_CASES[name]).validate()
    cp = c_params(p.to_fmu_values())
    for k, (x_meas, v_meas) in enumerate(boundary_points(p)):
        n = [0, 1, 2, 10**6][k % 4]
        v = [-0.3, 0.3, 0.0, 1e-3][k % 4]
        s = core.PlantState(x=x_meas, v=v, x_meas=x_meas, v_meas=v_meas, n=n)
        cs, out = CState(x=x_meas, v=v, x_meas=x_meas, v_meas=v_meas, n=n), COutputs()
        lib.excalibur_outputs_of(ctypes.byref(cp), ctypes.byref(cs), ctypes.byref(out))
        want = core.outputs_of(p, s)
        for field in OUTPUT_FIELDS:
            got, expected = getattr(out, field), getattr(want, field)
            if isinstance(expected, bool):
                assert bool(got) is expected, (name, x_meas, v_meas, field)
            else:
                assert bits(got) == bits(expected), (name, x_meas, v_meas, field, got, expected)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_actuator_limit_and_the_step_size_from_both_sides(lib, sign):
    p = core.ExcaliburParams(f_max=20.0).validate()
    h_max = core.max_step_size(p)
    seq = [(sign * f, 1e-3) for f in (20.0, up(20.0), down(20.0), 1e300)]
    seq += [(1.0, h) for h in (0.0, -0.0, -5e-324, 5e-324, 1e-9)]
    accepted, refused = step_both(lib, p, seq)
    assert (accepted, refused) == (6, 3)
    # the step size's upper limit, and a computational delay whose line wraps round
    p = core.ExcaliburParams(delay_samples=2, n_substeps=1).validate()
    h_max = core.max_step_size(p)
    accepted, refused = step_both(lib, p, [(3.0, h_max), (4.0, up(h_max)), (5.0, down(h_max)), (6.0, 1e-3),
                                           (7.0, 1e-3), (8.0, 1e-3)])
    assert (accepted, refused) == (5, 1)


def test_the_encoder_at_zero_resolution_and_at_a_count_of_minus_zero(lib):
    p = core.ExcaliburParams(encoder_resolution=0.0, gap=1e-7).validate()
    accepted, refused = step_both(lib, p, [(0.0, 1e-3)] * 3)
    assert (accepted, refused) == (3, 0)
    # a device just in front of x = 0 (less than half a count): the count rounds to 0, not -0
    p = core.ExcaliburParams(gap=0.3 * COUNT, v_approach=0.0, k_hand=0.0, f_coulomb=0.0).validate()
    accepted, _ = step_both(lib, p, [(0.0, 1e-3)] * 2)
    assert accepted == 2 and bits(core.initial_state(p).x_meas) == bits(0.0)


MAX_STEP_CASES = {  # m, c, k of the linearised plant: c^2 - 4 m k at 0, either side, and lambda = 0
    # c^2 = 4 m k exactly, where c / 2m (the branch taken) and sqrt(k / m) differ in the last bit
    "critical": {"m_device": 1.8, "m_hand": 0.0, "b_device": 3.0, "b_hand": 0.0, "f_coulomb": 0.0, "k_hand": 1.25},
    "under": {"m_device": 1.0, "m_hand": 0.0, "b_device": 1.0, "b_hand": 0.0, "f_coulomb": 0.0, "k_hand": 1.0},
    "over": {"m_device": 1.0, "m_hand": 0.5, "b_device": 5.0, "b_hand": 1.0, "f_coulomb": 0.0, "k_hand": 1.0},
    "still": {"b_device": 0.0, "b_hand": 0.0, "f_coulomb": 0.0, "k_hand": 0.0},
    "friction": {"f_coulomb": 2.0, "v_coulomb_smooth": 0.004, "n_substeps": 3},
}


@pytest.mark.parametrize("name", list(MAX_STEP_CASES))
def test_the_rk4_step_limit_is_bit_identical_at_each_kind_of_damping(lib, name):
    p = core.ExcaliburParams(**MAX_STEP_CASES[name]).validate()
    got = lib.excalibur_max_step_size(ctypes.byref(c_params(p.to_fmu_values())))
    assert bits(got) == bits(core.max_step_size(p))


def test_an_object_region_of_one_point_is_valid_and_one_ulp_reversed_is_not(lib):
    base = {**core.ExcaliburParams().to_fmu_values(), "obj_x_start": -0.02}
    for end, refused in ((-0.02, 0), (down(-0.02), 1)):
        err = CError()
        assert lib.glue_validate(ctypes.byref(c_params({**base, "obj_x_end": end})), ctypes.byref(err)) == refused


def test_a_step_into_a_separate_state_carries_the_delay_line_over(lib):
    """The FMU glue steps the model from its state into another one (a copy it commits only on
    success): the delay line must reach the new state, the old one left as it was."""
    p = core.ExcaliburParams(delay_samples=3).validate()
    cp = c_params(p.to_fmu_values())
    s, want = core.initial_state(p), None
    c_old, err = CState(), CError()
    lib.excalibur_initial_state(ctypes.byref(cp), 1e-3, ctypes.byref(c_old))
    for k, f_cmd in enumerate((1.0, 2.0, 3.0, 4.0, 5.0)):
        c_new, out = CState(), COutputs()
        before = bytes(c_old)
        assert lib.excalibur_step(ctypes.byref(cp), ctypes.byref(c_old), f_cmd, 1e-3, ctypes.byref(c_new),
                                  ctypes.byref(out), ctypes.byref(err)) == 0
        assert bytes(c_old) == before, k
        s, want = core.plant_step(p, s, f_cmd=f_cmd, h=1e-3)
        assert bits(out.f_applied) == bits(want.f_applied) and bits(c_new.x) == bits(s.x), k
        pending = [c_new.f_pending[(c_new.oldest + i) % c_new.n_pending] for i in range(c_new.n_pending)]
        assert pending == s.f_pending.fifo(), k
        c_old = c_new
    assert want.f_applied == 2.0  # three samples late


def test_the_initial_state_writes_only_its_own_memory(lib):
    size = ctypes.sizeof(CState)
    guard = bytes(range(64))
    buf = ctypes.create_string_buffer(bytes(size) + guard, size + len(guard))
    state = CState.from_buffer(buf)
    lib.excalibur_initial_state(ctypes.byref(c_params(core.ExcaliburParams().to_fmu_values())), 1e-3,
                                ctypes.byref(state))
    assert buf.raw[size:size + len(guard)] == guard
    assert list(state.f_pending) == [0.0] * core.MAX_DELAY_SAMPLES


@pytest.mark.parametrize("start, f_cmd, name", [((0.0, 0.0), 1e300, "v_true"), ((0.0, 1e308), 0.0, "x_true")])
def test_a_step_whose_velocity_or_position_overflows_is_refused_by_that_name(lib, start, f_cmd, name):
    """No spring, damper or friction, one RK4 sub-step: 1e300 N on 1e-8 kg overflows the velocity
    alone, 1e308 m/s the position alone; both refuse the step naming the value, as the core does."""
    p = core.ExcaliburParams(b_device=0.0, b_hand=0.0, f_coulomb=0.0, k_hand=0.0, n_substeps=1,
                             encoder_resolution=0.0, m_device=1e-8, m_hand=0.0, f_max=1e300).validate()
    x, v = start
    c = CPlant(lib, p)
    c.state.x, c.state.v, c.state.x_meas, c.state.v_meas = x, v, x, 0.0
    with pytest.raises(core.PlantInputError) as why:
        core.plant_step(p, core.PlantState(x=x, v=v, x_meas=x, v_meas=0.0), f_cmd=f_cmd, h=1e-3)
    assert why.value.name == name
    assert c.step(f_cmd, 1e-3) == str(why.value)
