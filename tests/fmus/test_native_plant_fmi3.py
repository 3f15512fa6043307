"""The native plant as an FMI 3.0 co-simulation FMU (ExcaliburWallFMI3.fmu), from the same model.c
and table as the FMI 2.0 one: the FMI 2.0 interface in FMI 3 types, the reference case and every
scenario's closed loop equal to the Python core bit for bit, any communication step taken as one
step of the plant (a warning once above 10 ms, a step too long for the RK4 sub-steps refused with
nothing changed, both boundaries from both sides). fmusim runs it from a clean environment in
tests/loop/test_native_loop.py, with the FMI 2.0 plant. The plant FMU
tests (tests/fmus/test_fmu_plant.py: validation, equality step by step, state, reset, refused
inputs and parameters) run on it too."""
from __future__ import annotations

import math
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi3 import fmi3Discard, fmi3Error, fmi3OK, fmi3Warning
from tdpa.build import reference_results
from tdpa.build.reference import REFERENCE_COLUMNS, run_reference
from tdpa.experiments import closed_loop_system
from tdpa.fmu_src import tdpa_excalibur_core as core
from tdpa.loop import ORDER, fmu_files
from tdpa.master import Master
from tdpa.master.fmi3 import as_fmi2_types
from tdpa.scenarios import SCENARIOS

FMI3 = "ExcaliburWallFMI3"
FMI2 = "ExcaliburWallNative"
H0 = 1e-3
OUTPUTS = ("x", "v", "f_ve", "f_hc", "x_true", "v_true", "f_applied", "E_actuator", "in_contact", "W_hand",
           "D_damping", "D_friction", "E_kinetic", "f_reset_noise")


@pytest.fixture(scope="module")
def models(built_fmus) -> Path:
    folder = built_fmus["ExcaliburWall"].parent
    if not all((folder / f).exists() for f in fmu_files(controller="fmi3", plant="fmi3").values()):
        pytest.skip("no C compiler on this machine: tdpa build did not build the FMI 3 FMUs")
    return folder


@pytest.fixture(scope="module")
def fmi3(models) -> Path:
    return models / f"{FMI3}.fmu"


def core_step(p, s, f_cmd: float, h: float):
    s, _ = core.plant_step(p, s, f_cmd=f_cmd, h=h)
    return s, reference_results.plant_outputs(p, s)


# --- interface ------------------------------------------------------------------------------------

def test_the_interface_is_the_fmi2_plants_in_fmi3_types(models):
    """Same variables, value references, starts, ranges and initial values as the FMI 2.0 plant,
    Float64 / Int32 for Real / Integer, the independent time after them, no fixed internal step,
    and the outputs set at initialisation depend on the same parameters."""
    md3 = read_model_description(str(models / f"{FMI3}.fmu"))
    md2 = read_model_description(str(models / f"{FMI2}.fmu"))
    assert md3.fmiVersion == "3.0" and md3.coSimulation.fixedInternalStepSize is None
    kinds = {v.name: v.type for v in md3.modelVariables}
    as_fmi2_types(md3)
    time_, *variables = md3.modelVariables  # time is written first
    assert (time_.name, time_.causality, time_.valueReference) == ("time", "independent", len(md2.modelVariables))
    assert len(variables) == len(md2.modelVariables) == 42
    for a, b in zip(variables, md2.modelVariables, strict=True):
        assert (a.name, a.valueReference, a.causality, a.variability, a.type, a.unit, a.description, a.start,
                a.min, a.max, a.initial) == \
               (b.name, b.valueReference, b.causality, b.variability, b.type, b.unit, b.description, b.start,
                b.min, b.max, b.initial), a.name
        assert kinds[a.name] == {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}[b.type]

    def deps(md):
        return {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.initialUnknowns}

    assert deps(md3) == deps(md2) and set(deps(md3)) == {"x", "v", "f_ve", "f_hc", "x_true", "v_true",
                                                         "E_kinetic", "f_reset_noise"}
    assert md3.instantiationToken != md2.guid


# --- the core, bit for bit ------------------------------------------------------------------------

def test_the_reference_case_equals_the_core_bit_for_bit(fmi3, open_fmu):
    case = reference_results.plant_reference_case()
    inst = open_fmu(fmi3)
    assert inst.initialize(case["parameters"]) == fmi3OK
    rows = [{"time": 0.0, **inst.get(OUTPUTS)}]
    for k, f_cmd in enumerate(case["f_cmd"]):
        inst.set({"f_cmd": f_cmd})
        assert inst.step(k * case["h"], case["h"]) == fmi3OK
        rows.append({"time": (k + 1) * case["h"], **inst.get(OUTPUTS)})
    want = reference_results.plant_reference_rows(case)
    assert len(rows) == len(want) > 100
    for k, (got, row) in enumerate(zip(rows, want, strict=True)):
        assert {n: got[n] for n in OUTPUTS} == {n: row[n] for n in OUTPUTS}, k
    assert any(r["in_contact"] for r in rows) and any(abs(r["f_applied"]) == 200.0 for r in rows)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_scenario_on_the_fmi3_fmus_equals_the_cores_bit_for_bit(models, name):
    """Both FMUs FMI 3.0 (plant and controller), the scenario's own coupling and length, through
    our master (its Python loop: the C kernel calls FMI 2.0 functions); the FMI 2.0 loop equals
    the same cores (tests/loop/test_native_loop.py), so the two loops are equal bit for bit."""
    sc = SCENARIOS[name]
    with Master(closed_loop_system(models, controller="fmi3", plant="fmi3")) as master:
        got = master.run(stop_time=sc.stop_time_s, step_size=sc.step_size_s, coupling=sc.coupling,
                         order=list(ORDER), start_values=sc.start_values, record=list(REFERENCE_COLUMNS))
        assert master.last_stepping == "python"
    want = run_reference(sc.start_values, stop_time=sc.stop_time_s, step_size=sc.step_size_s, coupling=sc.coupling)
    assert got.dtype.names == want.dtype.names
    for c in want.dtype.names:
        assert got[c].tobytes() == want[c].tobytes(), (name, c)


# --- communication steps --------------------------------------------------------------------------

def test_any_step_is_one_plant_step_and_one_above_10_ms_is_warned_about_once(fmi3, open_fmu):
    """10 ms (the limit) without a warning, the next double above it with one, later long steps
    silent; every step is the core's step of that length (no fixed internal step)."""
    inst = open_fmu(fmi3)
    assert inst.initialize() == fmi3OK
    p = core.ExcaliburParams().validate()
    s = core.initial_state(p, H0)
    t = 0.0
    above = math.nextafter(0.01, 1.0)
    for h, warned in ((1e-3, 0), (0.5e-3, 0), (0.01, 0), (above, 1), (0.02, 1), (3e-3, 1)):
        inst.set({"f_cmd": 60.0})
        assert inst.step(t, h) == fmi3OK, (h, inst.messages)  # (a warning is not an exception in fmpy)
        warnings = [text for st, _, text in inst.messages if st == fmi3Warning]
        assert len(warnings) == warned, (h, warnings)
        t += h
        s, want = core_step(p, s, 60.0, h)
        assert inst.get(OUTPUTS) == want, h
    assert warnings == [f"{FMI3}: communication step size {above!r} s is above 0.01 s, where the sampled loop "
                        "no longer stands for the device's 100 Hz controller (warned once)"]


def test_a_step_too_long_for_the_substeps_is_refused_and_changes_nothing(fmi3, open_fmu):
    """The core's limit from both sides: the longest step it takes is taken, the next double is
    fmi3Discard with the core's message, the outputs and the time unchanged, and the instance goes
    on as the core does."""
    p = core.ExcaliburParams().validate()
    h_max = core.max_step_size(p)
    inst = open_fmu(fmi3)
    assert inst.initialize() == fmi3OK
    s = core.initial_state(p, H0)
    inst.set({"f_cmd": 20.0})
    assert inst.step(0.0, H0) == fmi3OK
    s, _ = core_step(p, s, 20.0, H0)
    before = inst.get(OUTPUTS)
    too_long = math.nextafter(h_max, 1.0)
    with pytest.raises(core.PlantInputError) as why:
        core.plant_step(p, s, f_cmd=20.0, h=too_long)
    assert inst.step(H0, too_long) == fmi3Discard
    assert inst.error_messages() == [f"{FMI3} step at t = {H0!r} s refused: {why.value}"]
    assert inst.get(OUTPUTS) == before
    assert inst.step(H0 + too_long, H0) == fmi3Error  # the instance's time did not move on
    status = inst.step(H0, h_max)
    assert status in (fmi3OK, fmi3Warning)
    s, want = core_step(p, s, 20.0, h_max)
    assert inst.get(OUTPUTS) == want
