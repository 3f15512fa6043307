"""The 3-axis FMUs: through the generic master they are the cores' loop bit for bit; a bad plant
command on one axis is refused naming that axis's variable, and the plant goes on as if the sample
never happened; a serialised state restores the continuation in an instance of other parameters;
bad parameters are named. The controller's bad inputs on each axis are the M-port kit's
``mport_bad_input`` check (tests/fmus/test_multiaxis_kit.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi2 import fmi2Discard, fmi2OK
from multiaxis_cases import AXES, PLANT_F_CMD, H, controller_inputs
from tdpa import multiaxis
from tdpa.master import simulate_system


@pytest.fixture(scope="module")
def models(built_multiaxis_fmus):
    return built_multiaxis_fmus["PassivityController3"].parent


@pytest.mark.parametrize("scenario", ["corner/per-axis-reset", "slide/summed-reset"])
def test_the_master_runs_the_fmus_as_the_cores_bit_for_bit(models, scenario):
    sc = multiaxis.get_scenario(scenario)
    result = simulate_system(multiaxis.system(models, sc.start_values), stop_time=0.4)
    ref = multiaxis.run_reference(sc.start_values, stop_time=0.4)
    assert set(result.dtype.names) == set(ref.dtype.names)
    for name in ref.dtype.names:
        assert np.array_equal(result[name], ref[name]), name
    assert np.count_nonzero(ref["controller.f_pc_y"]) > 0 or scenario.startswith("slide")


def test_bad_plant_command_on_one_axis_is_refused_naming_it(models, open_fmu):
    inst = open_fmu(models / "ExcaliburBlocks.fmu")
    assert inst.initialize({"delay_samples": 1}) == fmi2OK
    inst.set({"f_cmd_x": 1.0, "f_cmd_y": 2.0, "f_cmd_z": 3.0})
    assert inst.step(0.0, H) == fmi2OK
    inst.set({"f_cmd_z": math.inf})
    assert inst.step(H, H) == fmi2Discard
    assert "input f_cmd_z = inf" in inst.error_messages()[0]
    inst.set({"f_cmd_z": 0.0})
    assert inst.step(H, H) == fmi2OK
    assert inst.get(["f_applied_x", "f_applied_y", "f_applied_z"]) == {"f_applied_x": 1.0, "f_applied_y": 2.0,
                                                                      "f_applied_z": 3.0}


@pytest.mark.parametrize("name, parameters", [("PassivityController3", {"po_mode": 1, "reset_enabled": True}),
                                              ("ExcaliburBlocks", {"delay_samples": 2})])
def test_serialised_state_restores_the_continuation_bit_for_bit(models, open_fmu, name, parameters):
    cols = controller_inputs() if name == "PassivityController3" else \
        {f"f_cmd_{a}": PLANT_F_CMD[a] for a in AXES}
    inst = open_fmu(models / f"{name}.fmu")
    assert inst.initialize(parameters) == fmi2OK
    outputs = [v.name for v in inst.md.modelVariables if v.causality == "output"]

    def run(instance, lo, hi):
        got = []
        for n in range(lo, hi):
            instance.set({k: cols[k][n] for k in cols})
            assert instance.step(n * H, H) == fmi2OK
            got.append(instance.get(outputs))
        return got

    run(inst, 0, 60)
    blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    first = run(inst, 60, 120)
    other = open_fmu(models / f"{name}.fmu", "other")
    assert other.initialize({}) == fmi2OK  # other parameters: the state brings its own
    restored = other.fmu.deSerializeFMUstate(blob)
    other.fmu.setFMUstate(restored)
    other.fmu.freeFMUstate(restored)
    assert run(other, 60, 120) == first


@pytest.mark.parametrize("name, parameter, value, needle", [
    ("ExcaliburBlocks", "block1_x_max", -0.01, "block1_x_max = -0.01"),
    ("ExcaliburBlocks", "m_device_y", -1.0, "m_device_y = -1.0"),
    ("PassivityController3", "po_mode", 3, "po_mode = 3"),
    ("PassivityController3", "eps", -0.5, "eps = -0.5"),
])
def test_bad_parameter_is_refused_naming_it(models, open_fmu, name, parameter, value, needle):
    inst = open_fmu(models / f"{name}.fmu")
    assert inst.initialize({parameter: value}) != fmi2OK
    # the FMU's one line, then pythonfmu 0.7.0's own "Fatal py exception" line for the raise
    errors = inst.error_messages()
    assert f"{name} refused its parameters: parameter {needle}" in errors[0], inst.messages
