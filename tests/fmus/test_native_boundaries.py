"""The native C controller against the core at every comparison's threshold and one ulp either
side (``tdpa.kit.cases.boundary_samples``), bit for bit, for the configurations that move each
threshold. ``benchmarks/mutation_native.py`` runs this file against one-line mutants of the C
model."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from fmpy.fmi2 import fmi2Discard, fmi2OK
from tdpa.fmu_src import tdpa_passivity_core as core
from tdpa.kit import cases

NATIVE = "PassivityControllerNative"
DT = 1e-3
CONFIGS = {
    "defaults": {},
    "v_min": {"v_min": 0.05},
    "clip": {"f_max": 20.0},
    "a_max": {"a_max": 100.0},
    "reset": {"reset_enabled": True},
    "reset_tau0_eps0": {"reset_enabled": True, "tau": 0.0, "eps": 0.0},
    "credit_only_before": {"reset_enabled": True, "reset_mode": core.RESET_CREDIT_ONLY,
                           "reset_order": core.RESET_BEFORE_UPDATE, "tau": 0.004},
    "held_reset_f_hc": {"pairing": core.PAIRING_HELD, "reset_enabled": True, "eps": 0.5,
                        "reset_signal": core.RESET_SIGNAL_F_VE_PLUS_F_HC},
    "pc_off_reset": {"pc_enabled": False, "reset_enabled": True, "v_min": 1.0},
    # the quiet time lands on the threshold itself at the second sample (see test_controller_boundaries)
    "reset_tau_at_2": {"reset_enabled": True, "tau": 0.0025000000000025002},
    "reset_tau_above_2": {"reset_enabled": True, "tau": math.nextafter(0.0025000000000025002, 1.0)},
}
EXTREMES = [  # (v, f_ve, f_hc, f_reset_noise, dt): refused by the core (and so discarded), or huge but fine
    (float("nan"), 0.0, 0.0, 0.0, DT), (0.1, float("inf"), 0.0, 0.0, DT), (0.1, 0.0, 0.0, float("nan"), DT),
    (1e100, 0.0, 0.0, 0.0, DT), (math.nextafter(1e100, 2e100), 0.0, 0.0, 0.0, DT),
    (0.1, -1e100, 0.0, 0.0, DT), (0.1, 0.0, math.nextafter(-1e100, -2e100), 0.0, DT),
    (1e100, 1e100, 0.0, 0.0, 1e300),  # v f2 dT overflows: E_obs would be inf
    (5e-324, 1.0, 0.0, 0.0, DT), (1e-170, 3.0, -1.0, 0.0, DT),
]
REALS = ("f_out", "E_obs", "alpha", "f_pc", "E_pc", "E_undelivered")


@pytest.fixture(scope="module")
def native(tmp_path_factory) -> Path:
    """The native controller alone, built from the sources of this tree (the session's full
    build is not needed, so a mutant of the C model costs one compile)."""
    from tdpa.build import native as native_build

    path = native_build.build_native(tmp_path_factory.mktemp("native"), force=True, say=lambda line: None)
    if path is None:
        pytest.skip("no C compiler on this machine: the native controller is not built")
    return path


@pytest.mark.parametrize("name", list(CONFIGS))
def test_native_equals_the_core_at_every_threshold(native, open_fmu, name):
    params = core.PassivityParams(**CONFIGS[name]).validate()
    samples = cases.boundary_samples(**cases.thresholds(params), dt=DT)
    inst = open_fmu(native, name)
    assert inst.initialize(CONFIGS[name]) == fmi2OK, inst.messages
    state = core.initial_state()
    active = 0
    for k, s in enumerate(samples):
        inst.set(s.inputs())
        assert inst.step(k * DT, DT) == fmi2OK, (k, s, inst.messages[-2:])
        state, o = core.passivity_step(params, state, v=s.v, f_ve=s.f_ve, f_hc=s.f_hc, dt=DT,
                                       f_reset_noise=s.f_reset_noise)
        want = dataclasses.asdict(o)
        got = inst.get(list(want))
        assert got == want, f"sample {k} {s}: native {got} != core {want}"
        active += o.alpha > 0
    assert active > 0 or not params.pc_enabled


def _run(inst, params, samples):
    """Both side by side; a sample the core refuses must be discarded with the outputs unchanged."""
    state = core.initial_state()
    k = 0
    before = inst.get(list(dataclasses.asdict(core.initial_outputs(state))))
    for n, (v, f_ve, f_hc, noise, dt) in enumerate(samples):
        inst.set({"v": v, "f_ve": f_ve, "f_hc": f_hc, "f_reset_noise": noise})
        status = inst.step(k * DT, dt)
        try:
            state, o = core.passivity_step(params, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt, f_reset_noise=noise)
        except core.PassivityInputError:
            assert status == fmi2Discard, (n, samples[n], status)
            assert inst.get(list(before)) == before, n
            continue
        assert status == fmi2OK, (n, samples[n], inst.messages[-2:])
        want = dataclasses.asdict(o)
        got = inst.get(list(want))
        assert got == want, f"sample {n} {samples[n]}: native {got} != core {want}"
        before = got
        if dt == DT:
            k += 1
        else:
            return  # a step of another size ends the run (the time grid moved on)


@pytest.mark.parametrize("name", ["defaults", "v_min", "clip", "reset", "credit_only_before", "held_reset_f_hc"])
def test_native_equals_the_core_on_random_and_extreme_inputs(native, open_fmu, name):
    params = core.PassivityParams(**CONFIGS[name]).validate()
    seq = cases.random_sequence(70 + len(name), 300, **cases.thresholds(params), noise=True)
    samples = [(s.v, s.f_ve, s.f_hc, s.f_reset_noise, DT) for s in seq.samples]
    for k, extreme in enumerate(EXTREMES[:-1]):
        samples.insert(25 * k + 7, extreme)
    inst = open_fmu(native, name)
    assert inst.initialize(CONFIGS[name]) == fmi2OK, inst.messages
    _run(inst, params, samples + [EXTREMES[-1]])


V_DEN_MIN = 2.0 ** -511  # with dT = 1 s: dT v^2 = 2^-1022, the least normal double


@pytest.mark.parametrize("v", [V_DEN_MIN, math.nextafter(V_DEN_MIN, 1.0), math.nextafter(V_DEN_MIN, 0.0)])
def test_native_equals_the_core_at_the_denominator_floor(native, open_fmu, v):
    params = core.PassivityParams().validate()
    # a debt of 2 v J at v around 2^-511 m/s from the start, then v = 1 m/s
    samples = [(v, 0.0, -2.0), (v, 0.0, -2.0), (1.0, 0.0, 0.0)]
    inst = open_fmu(native, "floor")
    assert inst.initialize({}) == fmi2OK, inst.messages
    state, alphas = core.initial_state(), []
    for k, (vk, f_ve, f_hc) in enumerate(samples):
        inst.set({"v": vk, "f_ve": f_ve, "f_hc": f_hc, "f_reset_noise": 0.0})
        assert inst.step(float(k), 1.0) == fmi2OK, inst.messages[-2:]
        state, o = core.passivity_step(params, state, v=vk, f_ve=f_ve, f_hc=f_hc, dt=1.0)
        want = dataclasses.asdict(o)
        assert inst.get(list(want)) == want, (k, vk)
        alphas.append(o.alpha)
    # at the floor and above it -E / den, below it (den subnormal) the cap
    assert alphas[0] == (params.a_max if v < V_DEN_MIN else 2.0 * v / (1.0 * v * v))


def test_the_saved_state_after_some_samples_restores(native, open_fmu):
    """The FMU state carries the sample count; after three samples it serialises and restores."""
    inst = open_fmu(native, "state")
    assert inst.initialize({}) == fmi2OK
    for k in range(3):
        inst.set({"v": 0.1, "f_ve": 1.0, "f_hc": 0.0, "f_reset_noise": 0.0})
        assert inst.step(k * DT, DT) == fmi2OK
    blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    state = inst.fmu.deSerializeFMUstate(blob)
    inst.fmu.setFMUstate(state)
    assert inst.step(3 * DT, DT) == fmi2OK
