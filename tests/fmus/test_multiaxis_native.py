"""The native C 3-axis controller equals the M-port core bit for bit (summed and per-axis PO,
reset, clipping, both pairings, floating-point edges, refused samples), refuses the parameters
the core refuses with the core's words, restores a serialised state, and passes the kit's M-port
checks (bad inputs on each axis among them), which fail a native mutant whose PO leaves out the
z axis."""
from __future__ import annotations

import dataclasses
import math
import shutil

import numpy as np
import pytest
from fmpy.fmi2 import fmi2Discard, fmi2OK
from multiaxis_cases import random_samples
from tdpa import multiaxis
from tdpa.build import native as native_build
from tdpa.build import targets
from tdpa.build.multiaxis import MULTIAXIS_NATIVE_NAME, multiaxis_native_model
from tdpa.fmu_src import tdpa_multiaxis_core as ma
from tdpa.kit.multiport import run_multiport_kit
from tdpa.master import simulate_system

AXES = ("x", "y", "z")
INPUTS = ("v", "f_ve", "f_hc", "f_reset_noise")
H = 1e-3


@pytest.fixture(scope="module")
def native(built_multiaxis_fmus):
    if MULTIAXIS_NATIVE_NAME not in built_multiaxis_fmus:
        pytest.skip("no C compiler: tdpa build did not build the native 3-axis controller")
    return built_multiaxis_fmus[MULTIAXIS_NATIVE_NAME]


def _outputs(fmu) -> list[str]:
    return [v.name for v in fmu.md.modelVariables if v.causality == "output"]


def _same(got, want) -> bool:
    return got == want and math.copysign(1.0, got) == math.copysign(1.0, want)


CONFIGS = [
    {},
    {"po_mode": 1},
    {"reset_enabled": True, "eps": 0.5, "tau": 0.003},
    {"po_mode": 1, "reset_enabled": True, "eps": 0.5, "tau": 0.003, "reset_mode": 1, "reset_order": 1},
    {"f_max": 20.0, "reset_enabled": True, "reset_signal": 1, "eps": 0.5},
    {"po_mode": 1, "f_max": 20.0, "pairing": 1, "v_min": 0.05},
    {"pairing": 1, "a_max": 30.0, "v_min": 0.1, "reset_enabled": True, "eps": 1e-160},
    {"pc_enabled": False, "po_mode": 1, "reset_enabled": True, "tau": 0.0},
]


@pytest.mark.parametrize("parameters", CONFIGS, ids=lambda p: ",".join(f"{k}={v}" for k, v in p.items()) or "defaults")
def test_native_equals_the_core_bit_for_bit(native, open_fmu, parameters):
    fmu = open_fmu(native)
    assert fmu.initialize(parameters) == fmi2OK
    outputs = _outputs(fmu)
    params = ma.MultiAxisParams(**parameters).validate()
    state = ma.initial_state(params, 3)
    assert fmu.get(outputs) == ma.initial_outputs(state).as_fmu_outputs()
    refused = resets = clipped = active = 0
    k = 0
    for sample in random_samples(len(parameters) + 11 * parameters.get("po_mode", 0), 1200):
        fmu.set(sample)
        vectors = {n: [sample[f"{n}_{a}"] for a in AXES] for n in INPUTS}
        try:
            state, out = ma.multiaxis_step(params, state, dt=H, **vectors)
        except ma.PassivityInputError as err:
            assert fmu.step(k * H, H) == fmi2Discard
            assert str(err) in fmu.messages[-1][2], (str(err), fmu.messages[-1])
            refused += 1
            continue
        assert fmu.step(k * H, H) == fmi2OK, fmu.messages[-3:]
        k += 1
        got, want = fmu.get(outputs), out.as_fmu_outputs()
        assert all(_same(float(got[n]), float(want[n])) for n in outputs), (k, got, want)
        resets += out.reset_active
        clipped += any(abs(f) == params.f_max for f in out.f_out)
        active += any(a != 0.0 for a in out.alpha)
    assert refused > 3
    assert active > 50 or not params.pc_enabled
    assert resets > 0 or not params.reset_enabled
    assert clipped > 10 or params.f_max == 200.0


# vectors whose scaled norm differs from a plain sqrt(x^2 + y^2 + z^2) in the last bit, one whose
# squares underflow, and one along an axis (the norm is then that component's magnitude)
NORM_CASES = [(-0.7312715117751976, 0.6948674738744653, 0.5275492379532281),
              (-0.4898619485211566, -0.009129825816118098, -0.10101787042252375),
              (0.3031859454455259, 0.5774467022710263, -0.8122808264515302),
              (3e-170, -4e-170, 1e-170), (0.0, -0.25, 0.0)]


def _one_sample(open_fmu, native, parameters, sample) -> dict:
    fmu = open_fmu(native)
    assert fmu.initialize(parameters) == fmi2OK
    fmu.set(sample)
    assert fmu.step(0.0, H) == fmi2OK
    return fmu.get(_outputs(fmu))


@pytest.mark.parametrize("vector", NORM_CASES)
def test_the_reset_tests_the_cores_force_norm_at_its_exact_boundary(native, open_fmu, vector):
    """eps at the core's norm of f_ve: not quiet; one ulp above: quiet (tau = 0: the reset fires)."""
    norm = ma._norm(vector)
    for eps, quiet in ((norm, False), (math.nextafter(norm, math.inf), True)):
        got = _one_sample(open_fmu, native, {"reset_enabled": True, "tau": 0.0, "eps": eps},
                          {f"f_ve_{a}": f for a, f in zip(AXES, vector, strict=True)})
        assert got["reset_active"] is quiet, (vector, eps)


@pytest.mark.parametrize("vector", [c for c in NORM_CASES if abs(c[0]) > 1e-100])
def test_the_pc_tests_the_cores_speed_at_its_exact_boundary(native, open_fmu, vector):
    """v_min at the core's norm of v: the PC is off; one ulp below: it acts (the environment
    generates energy, f_ve against v)."""
    speed = ma._norm(vector)
    sample = {**{f"v_{a}": v for a, v in zip(AXES, vector, strict=True)},
              **{f"f_ve_{a}": -100.0 * v for a, v in zip(AXES, vector, strict=True)}}
    for v_min, acts in ((speed, False), (math.nextafter(speed, -math.inf), True)):
        got = _one_sample(open_fmu, native, {"v_min": v_min}, sample)
        assert (got["alpha_x"] > 0.0) is acts, (vector, v_min)


@pytest.mark.parametrize("name, value", [("po_mode", 2), ("pairing", -1), ("eps", -0.1), ("f_max", 0.0),
                                         ("tau", math.inf)])
def test_native_refuses_parameters_with_the_cores_words(native, open_fmu, name, value):
    fmu = open_fmu(native)
    assert fmu.initialize({name: value}) != fmi2OK
    with pytest.raises(ma.PassivityParameterError) as err:
        ma.MultiAxisParams(**{name: value}).validate()
    assert any(str(err.value) in m for m in fmu.error_messages()), (str(err.value), fmu.error_messages())


def test_a_serialised_state_restores_the_continuation_bit_for_bit(native, open_fmu):
    samples = [{n: (x if math.isfinite(x) and abs(x) <= 1e100 else 0.0) for n, x in s.items()}
               for s in random_samples(5, 120)]
    parameters = {"po_mode": 1, "reset_enabled": True, "eps": 0.5}

    def run(fmu, lo, hi):
        rows = []
        for k in range(lo, hi):
            fmu.set(samples[k])
            assert fmu.step(k * H, H) == fmi2OK
            rows.append(fmu.get(_outputs(fmu)))
        return rows

    first = open_fmu(native, "first")
    assert first.initialize(parameters) == fmi2OK
    run(first, 0, 60)
    blob = first.fmu.serializeFMUstate(first.fmu.getFMUstate())
    want = run(first, 60, 120)
    second = open_fmu(native, "second")
    assert second.initialize(parameters) == fmi2OK
    second.fmu.setFMUstate(second.fmu.deSerializeFMUstate(blob))
    assert run(second, 60, 120) == want


@pytest.mark.parametrize("scenario", ["corner/summed-reset", "oblique/per-axis"])
def test_the_loop_with_the_native_controller_is_the_cores_loop_bit_for_bit(native, scenario):
    sc = multiaxis.get_scenario(scenario)
    result = simulate_system(multiaxis.system(native.parent, sc.start_values, controller="native"), stop_time=0.3)
    ref = multiaxis.run_reference(sc.start_values, stop_time=0.3)
    assert set(result.dtype.names) == set(ref.dtype.names)
    assert all(np.array_equal(result[n], ref[n]) for n in ref.dtype.names)
    assert np.count_nonzero(ref["controller.f_pc_y"]) > 0


def test_native_passes_the_kits_m_port_checks(native):
    report = run_multiport_kit(native, samples=40)
    assert report.passed, [(r.check, r.summary) for r in report.results]
    assert set(report.configs) >= {"summed", "per-axis", "per-axis-reset", "summed-clip"}


# the summed PO's power leaves out the last axis (z); the PC still acts along all three
PO_DROPS_Z = ("        E = E + sum_of(terms, m) * dt + s->D_prev[j];",
              "        E = E + sum_of(terms, m > 1 ? m - 1 : m) * dt + s->D_prev[j]; /* mutant */")


def test_the_kit_fails_a_native_mutant_whose_po_drops_an_axis(native, tmp_path, monkeypatch):
    # the host's binary is all the kit loads
    monkeypatch.setattr(native_build, "compilers_here", lambda cc, platforms=None: [(targets.HOST, cc)])
    model = multiaxis_native_model()
    src = tmp_path / "multiaxis"
    shutil.copytree(model.source_dir, src)
    text = (src / "model.c").read_text()
    assert text.count(PO_DROPS_Z[0]) == 1, "the mutation no longer applies"
    (src / "model.c").write_text(text.replace(*PO_DROPS_Z))
    fmu = native_build.build_native_model(dataclasses.replace(model, source_dir=src), tmp_path, say=lambda line: None)
    report = run_multiport_kit(fmu, samples=40, checks=("mport_model_description", "mport_numbers",
                                                        "mport_passivity"))
    assert set(report.failed()) == {"mport_numbers", "mport_passivity"}, [(r.check, r.summary)
                                                                           for r in report.results]
    assert "sum of the ports" in report.result("mport_passivity").summary
