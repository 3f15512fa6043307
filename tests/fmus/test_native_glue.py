"""The model-independent native FMI glue (fmu_src/native/): a second model, the gain of
tests/fmus/native_gain/, built by the same build code from its own table and model.c, behaves as its
Python reference through fmpy and fmuCheck, keeps its FMU state, checks the communication time,
logs its refusals with logging off, and refuses every illegal call with a message and no change
(the glue's own facts, here for every native model; the controllers' FMI behaviour is the
conformance kit's, tests/fmus/test_kit.py); and one parameter table per core drives everything: a
default and a range changed in the controller core's PARAMETER_SPECS reach the core's validation,
both model descriptions, the generated C header, the native instance and the readme."""
from __future__ import annotations

import ctypes
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Discard, fmi2Error, fmi2OK
from fmpy.validation import validate_fmu
from tdpa.build import common, fmus, native_facts
from tdpa.build import native as native_build
from tdpa.build.native_model import NativeModelError, header_text, model_token

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS / "native_gain"))
import gain_table  # noqa: E402

CLEAN_ENV = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp")}
OUTPUTS = ("y", "y_integral", "steps", "saturated")


def host_tool(env_var: str, name: str) -> str:
    """The C FMI host from ``$env_var`` or PATH; skips the test when it is absent."""
    path = os.environ.get(env_var) or shutil.which(name)
    if not path or not os.access(path, os.X_OK):
        pytest.skip(f"{name} not found (set {env_var} or put it on PATH, e.g. ../shared/tools/fmi-hosts/bin)")
    return path


@pytest.fixture(scope="module")
def gain(tmp_path_factory) -> Path:
    path = native_build.build_native_model(gain_table.native_model(), tmp_path_factory.mktemp("gain"), force=True)
    if path is None:
        pytest.skip("no C compiler on this machine")
    return path


def outputs(inst) -> dict:
    got = inst.get(OUTPUTS)
    return {"y": got["y"], "y_integral": got["y_integral"], "steps": got["steps"], "saturated": got["saturated"]}


def run_both(inst, params: dict, us, *, dt: float = 0.01, t0: float = 0.0, state=None):
    """Step the FMU and gain_step side by side; every output compared with ``==``; a refused
    step is fmi2Discard with the reference's message and changes nothing."""
    state = state or {"y_integral": 0.0, "steps": 0, "saturated": False}
    k = 0
    for u in us:
        inst.set({"u": u})
        before = outputs(inst)
        status = inst.step(t0 + k * dt, dt)
        try:
            state, want = gain_table.gain_step(params, state, u, dt)
        except ValueError as err:
            assert status == fmi2Discard
            assert inst.messages[-1][2] == f"NativeGain step at t = {t0 + k * dt!r} s refused: {err}"
            assert outputs(inst) == before
            continue
        assert status == fmi2OK, inst.messages[-3:]
        assert outputs(inst) == want
        k += 1
    return state


CONFIGS = [{}, {"k": -3.5, "y_max": 4.0}, {"exponent": -8, "invert": True}, {"exponent": 8, "k": 1e-3, "y_max": 1e300}]


@pytest.mark.parametrize("params", CONFIGS, ids=[str(i) for i in range(len(CONFIGS))])
def test_the_gain_equals_its_python_reference(gain, open_fmu, params):
    inst = open_fmu(gain)
    assert inst.initialize(params) == fmi2OK
    us = list(np.random.default_rng(5).normal(0.0, 3.0, 200)) + [float("nan"), 1e308, float("inf"), 0.5]
    state = run_both(inst, params, us)
    assert state["steps"] == 202 and (params.get("y_max", 10.0) > 1e299 or state["saturated"] in (True, False))


def test_the_gain_interface_is_its_table(gain):
    md = read_model_description(str(gain))
    assert [v.name for v in md.modelVariables] == [v[0] for v in gain_table.VARIABLES]
    assert [v.valueReference for v in md.modelVariables] == list(range(len(gain_table.VARIABLES)))
    var = {v.name: v for v in md.modelVariables}
    assert (var["k"].start, var["y_max"].min, var["exponent"].min, var["exponent"].max) == \
           ("2.0", "2.2250738585072014e-308", "-8", "8")
    assert md.guid == model_token(gain_table.native_model())
    assert validate_fmu(str(gain)) == []


@pytest.mark.parametrize("name, bad, good", [("y_max", 0.0, 5e-324), ("exponent", 9, 8), ("exponent", -9, -8),
                                             ("k", float("nan"), -1e300)])
def test_gain_parameter_ranges_are_the_tables_from_both_sides(gain, open_fmu, name, bad, good):
    gain_table.validate({name: good})
    with pytest.raises(ValueError) as err:
        gain_table.validate({name: bad})
    inst = open_fmu(gain)
    assert inst.initialize({name: bad}) == fmi2Error
    assert inst.error_messages()[-1] == f"NativeGain refused its parameters: {err.value}"
    inst.set({name: good})
    assert inst.call(inst.fmu.exitInitializationMode) == fmi2OK
    assert inst.get([name])[name] == good


def test_gain_state_round_trip_and_refused_blobs(gain, open_fmu, built_fmus):
    params = {"k": 1.5, "y_max": 3.0}
    us = list(np.random.default_rng(9).normal(0.0, 2.0, 120))
    ctl = open_fmu(built_fmus["PassivityController"].parent / "PassivityControllerNative.fmu", "controller")
    foreign = ctl.fmu.serializeFMUstate(ctl.fmu.getFMUstate())
    a = open_fmu(gain, "a")
    assert a.initialize(params, start_time=1.0) == fmi2OK
    state = run_both(a, params, us[:60], t0=1.0)
    saved = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(saved)
    run_both(a, params, us[60:], t0=1.6, state=dict(state))
    end = outputs(a)
    a.fmu.setFMUstate(saved)  # back to step 60, and on again: the same outputs
    run_both(a, params, us[60:], t0=1.6, state=dict(state))
    assert outputs(a) == end
    a.fmu.freeFMUstate(saved)
    b = open_fmu(gain, "b")  # only instantiated: parameters, mode and time come with the state
    st = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(st)
    b.fmu.freeFMUstate(st)
    run_both(b, params, us[60:], t0=1.6, state=dict(state))
    assert outputs(b) == end
    # another model's state, a corrupt and a truncated one: refused, nothing changed (b was opened
    # last: fmpy's logger proxy, one per process, delivers to its list)
    corrupt = bytearray(blob)
    corrupt[70] ^= 1
    for data, reason in ((foreign, "wrong magic bytes"), (bytes(corrupt), "checksum"), (blob[:-3], "truncated")):
        with pytest.raises(FMICallException):
            b.fmu.deSerializeFMUstate(data)
        assert reason in b.error_messages()[-1] and "nothing was changed" in b.error_messages()[-1]
    assert outputs(b) == end


def test_set_state_refuses_a_pointer_that_is_not_a_state(gain, open_fmu):
    inst = open_fmu(gain)
    assert inst.initialize({}) == fmi2OK
    raw = inst.fmu._functions
    junk = ctypes.create_string_buffer(512)
    assert raw["fmi2SetFMUstate"](inst.fmu.component, ctypes.cast(junk, ctypes.c_void_p)) == fmi2Error
    assert "not a state of this FMU" in inst.messages[-1][2]
    ptr = ctypes.c_void_p(ctypes.addressof(junk))
    assert raw["fmi2FreeFMUstate"](inst.fmu.component, ctypes.byref(ptr)) == fmi2Error


def test_the_communication_time_is_the_instances_own_with_both_times_in_the_message(gain, open_fmu):
    us = list(np.random.default_rng(41).normal(0.0, 2.0, 60))
    inst = open_fmu(gain)
    assert inst.initialize({}, start_time=0.5) == fmi2OK
    assert inst.step(0.0, 0.01) == fmi2Error
    assert "currentCommunicationPoint = 0.0 s but the instance's time is 0.5 s" in inst.messages[-1][2]
    state = run_both(inst, {}, us[:30], t0=0.5)
    t_last, t_own = 0.5 + 29 * 0.01, 0.5 + 29 * 0.01 + 0.01
    assert inst.step(t_last, 0.01) == fmi2Error  # the last step's time again
    assert f"currentCommunicationPoint = {t_last!r} s but the instance's time is {t_own!r} s" in inst.messages[-1][2]
    assert inst.step(float("nan"), 0.01) == fmi2Error
    # within 1e-9 relative the step is taken; the run continues as if never disturbed
    run_both(inst, {}, us[30:], t0=0.5 + 30 * 0.01 + 1e-13, state=state)


def test_refusals_are_logged_with_logging_off_and_categories_filter_the_rest(gain, open_fmu):
    inst = open_fmu(gain, logging_on=False)
    assert inst.initialize({}) == fmi2OK
    raw = inst.fmu._functions
    inst.set({"u": float("nan")})
    assert inst.step(0.0, 0.01) == fmi2Discard
    assert inst.step(1.0, 0.01) == fmi2Error
    # errors, discards and warnings reach the host whatever fmi2SetDebugLogging says
    assert [(s, c, m.split(":")[0]) for s, c, m in inst.messages] == [
        (fmi2Discard, "logStatusDiscard", "NativeGain step at t = 0.0 s refused"),
        (fmi2Error, "logStatusError", "NativeGain")]
    assert "input u = nan is not a finite number" in inst.messages[0][2]
    assert "currentCommunicationPoint = 1.0 s" in inst.messages[-1][2]
    cats = (ctypes.c_char_p * 1)(b"logStatusDiscard")
    assert raw["fmi2SetDebugLogging"](inst.fmu.component, 0, 1, cats) == fmi2OK
    assert inst.step(0.0, 0.01) == fmi2Discard
    assert len(inst.messages) == 3
    bad = (ctypes.c_char_p * 1)(b"logNoSuchThing")
    assert raw["fmi2SetDebugLogging"](inst.fmu.component, 1, 0, None) == fmi2OK
    assert raw["fmi2SetDebugLogging"](inst.fmu.component, 1, 1, bad) == fmi2Error
    assert "unknown log category logNoSuchThing" in inst.messages[-1][2]


# --- illegal call sequences, in a subprocess --------------------------------------------------

ILLEGAL = r"""
import ctypes, json, sys
sys.path.insert(0, sys.argv[1])
from conftest import FmuInstance
from fmpy.fmi2 import fmi2OK

out = {}
inst = FmuInstance(sys.argv[2], "probe")
fmu, f = inst.fmu, inst.fmu._functions
c = fmu.component
vr = {v.name: v.valueReference for v in inst.md.modelVariables}
R, I, B = ctypes.c_double, ctypes.c_int, ctypes.c_int
def arr(t, *xs): return (t * len(xs))(*xs)
def vrs(*xs): return arr(ctypes.c_uint, *xs)
def probe(name, call):
    n = len(inst.messages)
    status = call()
    out[name] = [status, [m for _, _, m in inst.messages[n:]]]

probe("doStep before init", lambda: f["fmi2DoStep"](c, 0.0, 0.01, 1))
probe("exit without enter", lambda: f["fmi2ExitInitializationMode"](c))
probe("terminate before init", lambda: f["fmi2Terminate"](c))
probe("set output", lambda: f["fmi2SetReal"](c, vrs(vr["y"]), 1, arr(R, 1.0)))
probe("unknown vr", lambda: f["fmi2GetReal"](c, vrs(99), 1, arr(R, 0.0)))
probe("wrong type", lambda: f["fmi2GetInteger"](c, vrs(vr["u"]), 1, arr(I, 0)))
probe("null arrays", lambda: f["fmi2GetReal"](c, None, 2, None))
probe("null component", lambda: f["fmi2DoStep"](None, 0.0, 0.01, 1))
probe("null component get", lambda: f["fmi2GetReal"](None, vrs(0), 1, arr(R, 0.0)))
probe("bad start time", lambda: f["fmi2SetupExperiment"](c, 0, 0.0, float("inf"), 0, 0.0))
probe("stop before start", lambda: f["fmi2SetupExperiment"](c, 0, 0.0, 1.0, 1, 0.5))
assert f["fmi2EnterInitializationMode"](c) == fmi2OK
probe("enter twice", lambda: f["fmi2EnterInitializationMode"](c))
probe("setup after enter", lambda: f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0))
assert f["fmi2ExitInitializationMode"](c) == fmi2OK
probe("exit twice", lambda: f["fmi2ExitInitializationMode"](c))
probe("parameter after init", lambda: f["fmi2SetReal"](c, vrs(vr["k"]), 1, arr(R, 0.5)))
probe("integer parameter after init", lambda: f["fmi2SetInteger"](c, vrs(vr["exponent"]), 1, arr(I, 1)))
probe("boolean parameter after init", lambda: f["fmi2SetBoolean"](c, vrs(vr["invert"]), 1, arr(B, 1)))
probe("cancel step", lambda: f["fmi2CancelStep"](c))
probe("derivatives", lambda: f["fmi2GetDirectionalDerivative"](c, vrs(1), 1, vrs(0), 1, arr(R, 1.0), arr(R, 0.0)))
probe("string", lambda: f["fmi2GetString"](c, vrs(0), 1, (ctypes.c_char_p * 1)()))
# the refusals changed nothing: the instance steps from time 0 with its parameters
ok = f["fmi2SetReal"](c, vrs(vr["u"]), 1, arr(R, 0.2))
out["step after refusals"] = [f["fmi2DoStep"](c, 0.0, 0.01, 1), ok]
value = arr(R, 0.0)
f["fmi2GetReal"](c, vrs(vr["y"]), 1, value)
out["y"] = value[0]
assert f["fmi2Terminate"](c) == fmi2OK
probe("doStep after terminate", lambda: f["fmi2DoStep"](c, 0.01, 0.01, 1))
probe("terminate twice", lambda: f["fmi2Terminate"](c))
probe("set input after terminate", lambda: f["fmi2SetReal"](c, vrs(vr["u"]), 1, arr(R, 1.0)))
# instantiate refusals: NULL, with the reason logged
from fmpy.fmi2 import fmi2CoSimulation, fmi2ModelExchange
n = len(inst.messages)
bad_guid = f["fmi2Instantiate"](b"x", fmi2CoSimulation, b"{not-the-guid}", b"", ctypes.byref(inst._callbacks), 0, 1)
me = f["fmi2Instantiate"](b"x", fmi2ModelExchange, inst.md.guid.encode(), b"", ctypes.byref(inst._callbacks), 0, 1)
empty = f["fmi2Instantiate"](b"", fmi2CoSimulation, inst.md.guid.encode(), b"", ctypes.byref(inst._callbacks), 0, 1)
out["instantiate"] = [[bad_guid, me, empty], [m for _, _, m in inst.messages[n:]]]
f["fmi2FreeInstance"](c)
f["fmi2FreeInstance"](None)
print("RESULT " + json.dumps(out))
"""


@pytest.fixture(scope="module")
def illegal(gain):
    done = subprocess.run([sys.executable, "-c", ILLEGAL, str(TESTS.parent), str(gain)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    line = next(x for x in done.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


EXPECTED_REFUSALS = {
    "doStep before init": "fmi2DoStep refused: the instance is in instantiated mode",
    "exit without enter": "fmi2ExitInitializationMode refused: the instance is in instantiated mode",
    "terminate before init": "fmi2Terminate refused",
    "set output": "y is an output",
    "unknown vr": "unknown value reference 99",
    "wrong type": "u (value reference 0) is not of type Integer",
    "null arrays": "2 value references but a NULL array",
    "bad start time": "startTime = inf s is not a finite number",
    "stop before start": "stopTime = 0.5 s is before startTime = 1.0 s",
    "enter twice": "fmi2EnterInitializationMode refused: the instance is in initialization mode",
    "setup after enter": "fmi2SetupExperiment refused",
    "exit twice": "fmi2ExitInitializationMode refused: the instance is in step mode",
    "parameter after init": "k cannot be set after fmi2ExitInitializationMode",
    "integer parameter after init": "exponent cannot be set after fmi2ExitInitializationMode",
    "boolean parameter after init": "invert cannot be set after fmi2ExitInitializationMode",
    "cancel step": "fmi2CancelStep refused",
    "derivatives": "providesDirectionalDerivative is false",
    "string": "is not of type String",
    "doStep after terminate": "fmi2DoStep refused: the instance is in terminated mode",
    "terminate twice": "fmi2Terminate refused: the instance is in terminated mode",
    "set input after terminate": "fmi2SetReal refused: the instance is in terminated mode",
}


@pytest.mark.parametrize("case", sorted(EXPECTED_REFUSALS))
def test_illegal_calls_are_errors_with_a_message(illegal, case):
    status, messages = illegal[case]
    assert status == fmi2Error
    assert len(messages) == 1 and EXPECTED_REFUSALS[case] in messages[0], messages


def test_calls_on_a_null_instance_are_errors_without_a_crash(illegal):
    assert illegal["null component"] == [fmi2Error, []]
    assert illegal["null component get"] == [fmi2Error, []]


def test_refusals_leave_the_instance_as_it_was(illegal):
    assert illegal["step after refusals"] == [fmi2OK, fmi2OK]
    _, want = gain_table.gain_step({}, {"y_integral": 0.0, "steps": 0, "saturated": False}, 0.2, 0.01)
    assert illegal["y"] == want["y"]


def test_instantiate_refuses_a_wrong_guid_model_exchange_and_no_name(illegal):
    handles, messages = illegal["instantiate"]
    assert handles == [None, None, None]
    assert "GUID {not-the-guid} is not this FMU's" in messages[0]
    assert "co-simulation only" in messages[1]
    assert "instance name is empty" in messages[2]


def test_the_gain_passes_fmucheck_in_a_clean_environment(gain, tmp_path):
    checker = host_tool("FMUCHECK", "fmuCheck.linux64")
    done = subprocess.run([checker, "-h", "0.01", "-s", "1", "-l", "3", "-o", str(tmp_path / "out.csv"),
                           "-t", str(tmp_path), str(gain)], env=CLEAN_ENV, capture_output=True, text=True,
                          timeout=120)
    text = done.stdout + done.stderr
    assert done.returncode == 0 and "0 Warning(s)" in text and "0 Error(s)" in text, text[-2000:]
    rows = (tmp_path / "out.csv").read_text().splitlines()
    assert rows[0] == '"time","y","y_integral","steps","saturated"' and len(rows) == 102
    assert rows[-1].split(",")[3] == "100"  # the steps count, through the Integer output


def test_the_glue_is_the_same_files_for_both_models(gain, built_fmus):
    controller = built_fmus["PassivityController"].parent / "PassivityControllerNative.fmu"
    with zipfile.ZipFile(gain) as g, zipfile.ZipFile(controller) as c:
        glue = [f"sources/{p.name}" for p in native_build.glue_files(2)]
        assert all(g.read(n) == c.read(n) for n in glue)
        assert "sources/model.h" not in g.namelist() and "sources/model.h" in c.namelist()
        assert g.read("sources/model.c") != c.read("sources/model.c")
        assert g.read("sources/model_table.h").decode() == header_text(gain_table.native_model())


def test_an_inconsistent_table_is_refused_naming_the_variable():
    import dataclasses

    model = gain_table.native_model()
    swapped = (*model.variables[:5], model.variables[6], model.variables[5], *model.variables[7:])
    with pytest.raises(NativeModelError, match="parameter variables"):
        dataclasses.replace(model, variables=swapped).check()
    retyped = tuple((n, "Integer", c, u, d) if n == "y" else (n, k, c, u, d) for n, k, c, u, d in model.variables)
    with pytest.raises(NativeModelError, match="output y"):
        dataclasses.replace(model, variables=retyped).check()


# --- one parameter table: a changed default and range reach every place ----------------------

def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = sys.modules[name] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_changed_default_and_range_in_the_table_reach_every_place(tmp_path, monkeypatch, open_fmu):
    copy = tmp_path / "fmu_src"
    shutil.copytree(common.SRC_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    core_file = copy / "tdpa_passivity_core.py"
    text = core_file.read_text()
    old_eps = 'ParamSpec("eps", "N", 0.2, "Real"'
    old_tau = 'Sec. III: 10 samples at 1 kHz", 0.0)'
    assert text.count(old_eps) == 1 and text.count(old_tau) == 1
    core_file.write_text(text.replace(old_eps, 'ParamSpec("eps", "N", 0.35, "Real"')
                         .replace(old_tau, 'Sec. III: 10 samples at 1 kHz", 0.002)'))
    monkeypatch.setattr(common, "SRC_DIR", copy)
    monkeypatch.setattr(fmus, "SRC_DIR", copy)
    monkeypatch.setattr(native_facts, "NATIVE_DIR", copy / "native")
    # the core's validation
    core = _load(core_file, "_edited_passivity_core")
    try:
        assert core.PassivityParams().eps == 0.35
        core.PassivityParams(tau=0.002).validate()
        with pytest.raises(core.PassivityParameterError) as err:
            core.PassivityParams(tau=0.001).validate()
    finally:
        sys.modules.pop("_edited_passivity_core")
    assert str(err.value) == "parameter tau = 0.001 is invalid: must be >= 0.002 s"
    # both FMUs' model descriptions
    out = tmp_path / "models"
    from tdpa.build.project import build_loop_fmus

    paths = build_loop_fmus(out, ["PassivityController.fmu", "PassivityControllerNative.fmu"], force=True)
    native = paths["PassivityControllerNative.fmu"]
    for fmu in (paths["PassivityController.fmu"], native):
        var = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
        assert (var["eps"].start, var["tau"].min, var["tau"].start) == ("0.35", "0.002", "0.01"), fmu.name
    # the generated C header, in the FMU's sources
    with zipfile.ZipFile(native) as zf:
        header = zf.read("sources/model_table.h").decode()
    assert "#define MODEL_DEFAULT_PARAMS {1, 0, 0.35, 0.01," in header
    assert '{"tau", \'R\', offsetof(ModelParams, tau), 1, 0, 0, 0.002, 0.0, "must be a finite number", ' \
           '"must be >= 0.002 s", ""}' in header
    # the native instance: the new default, the new range with the core's message
    inst = open_fmu(native)
    assert inst.get(["eps"])["eps"] == 0.35
    assert inst.initialize({"tau": 0.001}) == fmi2Error
    assert inst.error_messages()[-1] == f"PassivityControllerNative refused its parameters: {err.value}"
    # and the readme's parameter table
    readme = (out / "PassivityController" / "readme.md").read_text()
    assert "| `eps` | N | 0.35 | >= 0 |" in readme and "| `tau` | s | 0.01 | >= 0.002 |" in readme
