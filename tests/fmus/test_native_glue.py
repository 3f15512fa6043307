"""The model-independent native FMI glue (fmu_src/native/): a second model, the gain of
tests/fmus/native_gain/, built by the same build code from its own table and model.c, behaves as its
Python reference through fmpy and fmuCheck and keeps its FMU state; and one parameter table per
core drives everything: a default and a range changed in the controller core's PARAMETER_SPECS
reach the core's validation, both model descriptions, the generated C header, the native
instance and the readme."""
from __future__ import annotations

import importlib.util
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
