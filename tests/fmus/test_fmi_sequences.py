"""The pythonfmu FMI glue (``fmu_src/tdpa_fmi_glue.py``), which both pythonfmu FMUs share, driven
through the plant ``ExcaliburWall`` with ``fmpy.fmi2.FMU2Slave`` along the FMI 2.0 call sequences a
general importer uses. The controller's FMI behaviour (state, reset, instances, refusals and
their status codes) is the conformance kit's, which ``tests/fmus/test_kit.py`` runs on every
controller FMU; the last two tests here load both pythonfmu FMUs.

Legal sequences (parameters set before or in initialisation mode, get/set FMU state with a
rollback and re-step, serialised state restored into another instance, reset and rerun,
outputs read after terminate) give results identical to a plain run, with no error logged.

Illegal ones never crash the process and always give a non-OK status with a logged error:

- ``fmi2DoStep`` before ``fmi2ExitInitializationMode`` or after ``fmi2Terminate``:
  ``fmi2Error`` (an illegal call sequence); nothing happened, so the same instance can then be
  initialised and runs exactly like a fresh one.
- ``fmi2Set<T>`` of a fixed parameter after ``fmi2ExitInitializationMode``, or of an unknown
  value reference: the glue refuses it by raising, the only way a pythonfmu 0.7.0 setter can
  fail; the loader in front of pythonfmu returns the ``fmi2Error`` the glue names (pythonfmu
  alone would say ``fmi2Fatal``) and the glue's error message. The glue offsets pythonfmu's
  reference miscount, so freeing the refused instance is safe. They run in a subprocess all the
  same, so a fault there could never take the test process down.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi2 import fmi2Error
from tdpa.build import reference_results

HERE = Path(__file__).resolve().parent  # this file, imported by name in the probe processes
TESTS = HERE.parent  # conftest.py
REPO = TESTS.parent
H = 1e-3
ROLLBACK_AT, RESTORE_AT = 120, 150

# per FMU (the plant, for the glue every pythonfmu FMU has): non-default parameters of every type,
# one fixed parameter per type to misuse, inputs
CASES = {
    "ExcaliburWall": {
        "parameters": {"k_wall": 50e3, "delay_samples": 1, "obj_enabled": True, "obj_x_start": -0.004,
                       "obj_x_end": -0.001},
        "fixed": {"k_wall": 70e3, "n_substeps": 4, "obj_enabled": False},
        "inputs": [{"f_cmd": f} for f in reference_results.plant_reference_case()["f_cmd"]],
    },
}


def outputs_of(path) -> list[str]:
    return [v.name for v in read_model_description(str(path)).modelVariables if v.causality == "output"]


def start(inst, parameters: dict, *, in_initialization_mode: bool = False) -> None:
    """setupExperiment, parameters (in the instantiated state or in initialisation mode),
    enter and exit initialisation mode."""
    inst.fmu.setupExperiment(startTime=0.0, stopTime=1.0)
    if not in_initialization_mode:
        inst.set(parameters)
    inst.fmu.enterInitializationMode()
    if in_initialization_mode:
        inst.set(parameters)
    inst.fmu.exitInitializationMode()


def run(inst, inputs, outputs, k0: int = 0) -> list[dict]:
    """Steps k0.. with ``inputs`` (set, doStep, get); returns the outputs after each step."""
    rows = []
    for k, values in enumerate(inputs, start=k0):
        inst.set(values)
        inst.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        rows.append(inst.get(outputs))
    return rows


def plain_run(inst, case, outputs) -> list[dict]:
    """The reference: start, row 0 = outputs after initialisation, every step, terminate."""
    start(inst, case["parameters"])
    rows = [inst.get(outputs)] + run(inst, case["inputs"], outputs)
    inst.fmu.terminate()
    return rows


def perturbed(inputs) -> list[dict]:
    return [{k: v * 1.7 + 3.0 for k, v in values.items()} for values in inputs]


@pytest.fixture(params=list(CASES))
def fmu(request, built_fmus):
    return request.param, built_fmus[request.param]


@pytest.fixture
def plain(fmu, open_fmu):
    name, path = fmu
    inst = open_fmu(path, "plain")
    rows = plain_run(inst, CASES[name], outputs_of(path))
    assert inst.error_messages() == []
    return rows


# ---------------------------------------------------------------------------------------------
# legal sequences

def test_parameters_set_in_initialization_mode_give_the_same_run(fmu, plain, open_fmu):
    name, path = fmu
    outputs = outputs_of(path)
    inst = open_fmu(path)
    start(inst, CASES[name]["parameters"], in_initialization_mode=True)
    assert [inst.get(outputs)] + run(inst, CASES[name]["inputs"], outputs) == plain
    assert inst.error_messages() == []


def test_rollback_with_get_and_set_state_and_re_step(fmu, plain, open_fmu):
    name, path = fmu
    outputs, inputs = outputs_of(path), CASES[name]["inputs"]
    inst = open_fmu(path)
    start(inst, CASES[name]["parameters"])
    at_start = inst.fmu.getFMUstate()
    head = run(inst, inputs[:ROLLBACK_AT], outputs)
    state = inst.fmu.getFMUstate()
    # a tentative step with other inputs, twice, each rolled back
    for _ in range(2):
        assert run(inst, perturbed(inputs[ROLLBACK_AT:ROLLBACK_AT + 20]), outputs, ROLLBACK_AT) != \
            plain[ROLLBACK_AT + 1:ROLLBACK_AT + 21]
        inst.fmu.setFMUstate(state)
        assert inst.get(outputs) == plain[ROLLBACK_AT]
    tail = run(inst, inputs[ROLLBACK_AT:], outputs, ROLLBACK_AT)
    assert [plain[0]] + head + tail == plain
    # back to the state right after initialisation: the whole run again
    inst.fmu.setFMUstate(at_start)
    assert [inst.get(outputs)] + run(inst, inputs, outputs) == plain
    for s in (state, at_start):
        inst.fmu.freeFMUstate(s)
    assert inst.error_messages() == []


def test_serialised_state_restores_into_another_instance(fmu, plain, open_fmu):
    name, path = fmu
    outputs, inputs = outputs_of(path), CASES[name]["inputs"]
    a = open_fmu(path, "a")
    start(a, CASES[name]["parameters"])
    run(a, inputs[:RESTORE_AT], outputs)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    a.fmu.freeFMUstate(state)
    assert run(a, inputs[RESTORE_AT:], outputs, RESTORE_AT) == plain[RESTORE_AT + 1:]
    # another instance, initialised with its default parameters: the state brings everything
    b = open_fmu(path, "b")
    start(b, {})
    restored = b.fmu.deSerializeFMUstate(blob)
    assert b.fmu.serializeFMUstate(restored) == blob
    b.fmu.setFMUstate(restored)
    b.fmu.freeFMUstate(restored)
    assert b.get(list(CASES[name]["parameters"])) == CASES[name]["parameters"]
    assert b.get(outputs) == plain[RESTORE_AT]
    assert run(b, inputs[RESTORE_AT:], outputs, RESTORE_AT) == plain[RESTORE_AT + 1:]
    assert a.error_messages() == [] and b.error_messages() == []


def test_reset_and_rerun_after_terminate_and_mid_run(fmu, plain, open_fmu):
    name, path = fmu
    outputs, case = outputs_of(path), CASES[name]
    inst = open_fmu(path)
    assert plain_run(inst, case, outputs) == plain
    assert inst.get(outputs) == plain[-1]  # getters are allowed after fmi2Terminate
    inst.fmu.reset()  # terminated -> instantiated
    assert plain_run(inst, case, outputs) == plain
    inst.fmu.reset()
    start(inst, case["parameters"])
    run(inst, case["inputs"][:50], outputs)
    inst.fmu.reset()  # step mode -> instantiated, without terminate
    assert plain_run(inst, case, outputs) == plain
    assert inst.error_messages() == []


def test_inputs_may_be_set_at_every_step(fmu, plain, open_fmu):
    """The legal counterpart of the refused parameter change: inputs between steps."""
    name, path = fmu
    outputs, case = outputs_of(path), CASES[name]
    inst = open_fmu(path)
    start(inst, case["parameters"])
    inst.set(perturbed(case["inputs"][:1])[0])  # overwritten before the first step: no effect
    assert [inst.get(outputs)] + run(inst, case["inputs"], outputs) == plain


# ---------------------------------------------------------------------------------------------
# illegal sequences, in a subprocess

ILLEGAL = """
import gc, json, sys
sys.path.insert(0, sys.argv[1])
from conftest import FmuInstance
from fmpy.fmi2 import fmi2OK
import test_fmi_sequences as t

paths = json.loads(sys.argv[2])
report, references = {}, {}
for name, path in paths.items():
    case, outputs = t.CASES[name], t.outputs_of(path)
    reference = references[name] = t.plain_run(FmuInstance(path, "reference"), case, outputs)
    r = report[name] = {}

    # fmi2DoStep before initialisation, in initialisation mode, after terminate: discard
    inst = FmuInstance(path, "early")
    r["step_instantiated"] = (inst.step(0.0, t.H), inst.error_messages())
    inst.messages.clear()
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set(case["parameters"])
    inst.fmu.enterInitializationMode()
    r["step_initialization"] = (inst.step(0.0, t.H), inst.error_messages())
    inst.messages.clear()
    inst.fmu.exitInitializationMode()
    rows = [inst.get(outputs)] + t.run(inst, case["inputs"], outputs)
    r["refused_steps_changed_nothing"] = rows == reference
    inst.fmu.terminate()
    r["step_terminated"] = (inst.step(len(case["inputs"]) * t.H, t.H), inst.error_messages())
    inst.free()

    # fixed parameters after initialisation: each refused on a fresh instance
    for var, value in case["fixed"].items():
        inst = FmuInstance(path, "late_" + var)
        t.start(inst, case["parameters"])
        t.run(inst, case["inputs"][:5], outputs)
        kind = inst.variables[var].type
        setter = {"Real": inst.fmu.setReal, "Integer": inst.fmu.setInteger, "Boolean": inst.fmu.setBoolean}[kind]
        status = inst.call(setter, [inst.vr(var)], [value])
        r["set_after_init:" + var] = (kind, status, inst.error_messages())
        inst.free()

    # an unknown value reference, before initialisation
    inst = FmuInstance(path, "unknown_vr")
    r["unknown_vr"] = (inst.call(inst.fmu.setReal, [10_000], [1.0]), inst.error_messages())
    inst.free()

    # a Real written to a Boolean parameter
    inst = FmuInstance(path, "wrong_type")
    boolean = next(v for v in case["fixed"] if inst.variables[v].type == "Boolean")
    r["wrong_type"] = (boolean, inst.call(inst.fmu.setReal, [inst.vr(boolean)], [1.0]), inst.error_messages())
    inst.free()

# after all the refused and freed instances: the process is healthy, the FMUs run as before
gc.collect()
report["healthy"] = {name: t.plain_run(FmuInstance(path, "after"), t.CASES[name], t.outputs_of(path)) ==
                           references[name] for name, path in paths.items()}
gc.collect()
print(json.dumps(report))
"""


@pytest.fixture(scope="module")
def illegal(built_fmus):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(HERE), str(TESTS)]
                                        + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    paths = {name: str(built_fmus[name]) for name in CASES}
    done = subprocess.run([sys.executable, "-c", ILLEGAL, str(HERE), json.dumps(paths)], capture_output=True,
                          text=True, timeout=600, env=env, cwd=str(REPO))
    # a crash (segfault at a free or at exit) would show here as a negative return code
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("state", ["instantiated", "initialization", "terminated"])
def test_do_step_outside_step_mode_is_an_error_with_a_message(illegal, name, state):
    status, errors = illegal[name][f"step_{state}"]
    assert status == fmi2Error
    assert len(errors) == 1
    assert f"{name}: fmi2DoStep at t = " in errors[0] and f"in {state} mode" in errors[0]
    assert "allowed only after fmi2ExitInitializationMode" in errors[0]


@pytest.mark.parametrize("name", list(CASES))
def test_refused_steps_leave_the_instance_usable_and_unchanged(illegal, name):
    assert illegal[name]["refused_steps_changed_nothing"] is True


@pytest.mark.parametrize("name, var", [(n, v) for n in CASES for v in CASES[n]["fixed"]])
def test_fixed_parameter_after_initialisation_is_refused_with_a_message(illegal, name, var):
    kind, status, errors = illegal[name][f"set_after_init:{var}"]
    assert status == fmi2Error
    assert errors[0] == (f"{name}: fmi2Set{kind} refused: {var} cannot be set after "
                         "fmi2ExitInitializationMode (fixed parameter; FMI 2.0 allows only inputs and "
                         "tunable parameters then)")


def test_the_misused_parameters_cover_every_type_and_all_parameters_are_fixed(built_fmus):
    for name, case in CASES.items():
        md = read_model_description(str(built_fmus[name]))
        kinds = {v.name: v.type for v in md.modelVariables}
        assert sorted(kinds[v] for v in case["fixed"]) == ["Boolean", "Integer", "Real"]
        assert {v.variability for v in md.modelVariables if v.causality == "parameter"} == {"fixed"}


@pytest.mark.parametrize("name", list(CASES))
def test_unknown_value_reference_is_refused_with_a_message(illegal, name):
    status, errors = illegal[name]["unknown_vr"]
    assert status == fmi2Error
    assert errors[0] == f"{name}: fmi2SetReal refused: unknown value reference 10000"


@pytest.mark.parametrize("name", list(CASES))
def test_value_of_the_wrong_type_is_refused_with_a_message(illegal, name):
    var, status, errors = illegal[name]["wrong_type"]
    assert status == fmi2Error
    assert errors[0] == f"{name}: fmi2SetReal refused: {var} is not of type Real"


def test_process_is_healthy_after_all_refusals(illegal):
    assert illegal["healthy"] == {name: True for name in CASES}


REPEATED_SIMULATE = """
import json, sys
import numpy as np
from fmpy import simulate_fmu
results = {}
for path in json.loads(sys.argv[1]):
    runs = [simulate_fmu(path, stop_time=0.2, output_interval=0.001) for _ in range(4)]
    results[path] = [len(r) for r in runs] + [all(np.array_equal(r, runs[0]) for r in runs)]
print(json.dumps(results))
"""


def test_repeated_simulate_fmu_in_one_process(built_fmus):
    """fmpy's simulate_fmu extracts the FMU, runs it, unloads it and deletes the extraction; the
    next run re-instantiates in the same interpreter, where pythonfmu re-executes the adapter's
    source with ``__file__`` in the deleted folder, and each adapter keeps the core it bundled so
    that it runs on. Both pythonfmu FMUs, each with its own adapter, and the container, whose
    nested FMUs go the same way."""
    paths = [str(built_fmus[name]) for name in ("ExcaliburWall", "PassivityController")] + \
        [str(built_fmus["ExcaliburWall"].parent / "HapticLoop.fmu")]
    done = subprocess.run([sys.executable, "-c", REPEATED_SIMULATE, json.dumps(paths)], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {p: [201, 201, 201, 201, True] for p in paths}


EXIT_RUN = """
import sys
from fmpy.ssp.simulation import simulate_ssp
result = simulate_ssp(sys.argv[1], stop_time=0.02, step_size=1e-3)
names = ("ExcaliburWall", "PassivityController")
print(len(result), *(len(sys.modules[f"_{n}_glue"]._FINALIZED_BINARIES) for n in names))
"""


def test_processes_using_the_fmus_exit_cleanly(built_fmus, tmp_path):
    """pythonfmu 0.7.0 frees its interpreter handle twice at process exit (a C++ static
    destructor, then an ELF destructor writing to the freed block), which, left alone, corrupts the heap
    and aborts about one exit in five of this fmpy SSP run, after its work is done ("corrupted
    double-linked list"). The FMUs release the handle from a Python exit handler first (one
    per loaded FMU binary, registered by each FMU's own copy of the glue). A statistical check:
    16 exits, all clean."""
    package = built_fmus["ExcaliburWall"].parent / "HapticLoop.ssp"
    procs = [subprocess.Popen([sys.executable, "-c", EXIT_RUN, str(package)], cwd=tmp_path, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(16)]
    results = [(p.communicate(timeout=600), p.returncode) for p in procs]
    assert [rc for _, rc in results] == [0] * 16, [err[-300:] for (_, err), rc in results if rc]
    assert {out.strip() for (out, _), _ in results} == {"20 1 1"}
