"""Every probe of the hostile-user table, each in its own process (a crash shows as a
non-zero exit code), through ``fmpy.fmi2.FMU2Slave`` and the pythonfmu FMUs.

Each probe below is a function of ``paths`` (``{name: fmu path}``) returning JSON-able facts; the
test runs it in a fresh interpreter, asserts exit code 0 (no segfault, no abort at a free or at
exit) and then the facts. What the pythonfmu FMI glue (``fmu_src/tdpa_fmi_glue.py``) does for
every model is probed on the plant ``ExcaliburWall``; the controller's refusals, state and
communication-time rule are the conformance kit's (``tests/fmus/test_kit.py``). The rows:

- deserialising a corrupt blob twice on one instance: refused by fmi2SetFMUstate, no crash;
- fmi2SetFMUstate failing twice, with another model's state or one bad field: refused whole;
- an exception escaping ``do_step`` (OverflowError, MemoryError, KeyboardInterrupt): discarded,
  nothing changed;
- an exception while the instance stores a result, or while it is instantiated: fatal exactly
  once, then every call refused, and fmi2Reset gives a working instance;
- controller inputs of +-1e308: fmi2Discard naming the input, the state kept;
- plant ``delay_samples`` / ``n_substeps`` of 1e9, and a plant step of h = 100 s: refused at
  once, naming the value;
- ``currentCommunicationPoint`` backwards, NaN or 1e9: refused, with the time of a restored
  state and of fmi2SetupExperiment honoured;
- the step sizes each FMU warns about, once;
- instantiate/free 500 times: one model class alive, no growth per cycle (both FMUs).
"""
from __future__ import annotations

import inspect
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy.fmi2 import fmi2Discard, fmi2Error, fmi2Fatal, fmi2OK, fmi2Warning
from tdpa.fmu_src import tdpa_fmi_glue as glue

HERE = Path(__file__).resolve().parent  # this file, imported by name in the probe processes
TESTS = HERE.parent  # conftest.py
REPO = TESTS.parent
H = 1e-3
CONTROLLER, PLANT = "PassivityController", "ExcaliburWall"
# inputs of a short run of each FMU (the controller in contact, the plant pushed)
INPUTS = {
    CONTROLLER: [{"v": 0.05 * (k % 7 - 3), "f_ve": 10.0 + k, "f_hc": -1.0} for k in range(30)],
    PLANT: [{"f_cmd": 2.0 * (k % 5)} for k in range(30)],
}
OUTPUT_NAMES = {
    CONTROLLER: ["f_out", "E_obs", "alpha", "f_pc", "E_pc", "E_undelivered", "reset_count", "reset_active"],
    PLANT: ["x", "v", "f_ve", "f_hc", "x_true", "v_true", "f_applied", "E_actuator", "in_contact", "W_hand",
            "D_damping", "D_friction", "E_kinetic", "f_reset_noise"],
}


# ---------------------------------------------------------------------------------------------
# helpers the probes use (in the subprocess)

def _open(path, name="probe"):
    from conftest import FmuInstance
    return FmuInstance(path, name)


def _started(path, parameters=None, name="probe"):
    inst = _open(path, name)
    assert inst.initialize(parameters or {}) == fmi2OK
    return inst


def _run(inst, model, k0=0, n=None):
    """Steps k0.. of the model's inputs; returns the outputs after each, or the failing status."""
    rows = []
    for k, values in enumerate(INPUTS[model][k0:n], start=k0):
        inst.set(values)
        status = inst.step(k * H, H)
        if status != fmi2OK:
            return rows + [status]
        rows.append(inst.get(OUTPUT_NAMES[model]))
    return rows


def _plain(path, model):
    inst = _started(path, name="plain")
    rows = _run(inst, model)
    inst.free()
    return rows


def _glue_models(paths):
    """The FMUs the glue's own behaviour is probed on: the plant."""
    return [(PLANT, paths[PLANT])]


def _last_error(inst):
    """The errors logged since the last call, without pythonfmu's own line that follows ours when
    a call fails by raising ("Fatal py exception encountered: ..."; ours always comes first)."""
    errors = inst.error_messages()
    inst.messages.clear()
    pythonfmu = [e.startswith("Fatal py exception encountered") for e in errors]
    assert all(i > 0 and not pythonfmu[i - 1] for i, p in enumerate(pythonfmu) if p), errors
    return [e for e, p in zip(errors, pythonfmu, strict=False) if not p]


# ---------------------------------------------------------------------------------------------
# the probes

def probe_corrupt_blob_twice(paths):
    out = {}
    for model, path in _glue_models(paths):
        plain = _plain(path, model)
        inst = _started(path)
        first = _run(inst, model, 0, 10)
        statuses, errors = [], []
        for blob in (b"garbage", b"{\"kind\": 1"):
            for _ in range(2):
                state = inst.fmu.deSerializeFMUstate(blob)
                statuses.append(inst.call(inst.fmu.setFMUstate, state))
                errors += _last_error(inst)
                inst.fmu.freeFMUstate(state)
        rest = _run(inst, model, 10)
        inst.free()
        out[model] = dict(statuses=statuses, errors=errors, same=first + rest == plain)
    return out


def probe_set_state_fails_twice_and_foreign_state(paths):
    # one live instance at a time: fmpy's logger proxy (conftest) sends every message to the
    # logger of the instance instantiated last
    out = {}
    # the controller's state, foreign to the plant
    inst = _started(paths[CONTROLLER], name=CONTROLLER)
    _run(inst, CONTROLLER, 0, 10)
    foreign = {PLANT: inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())}
    inst.free()
    plains = {model: _plain(path, model) for model, path in _glue_models(paths)}
    for model, path in _glue_models(paths):
        inst = _started(path, name=model)
        _run(inst, model, 0, 10)
        before = inst.get(list(inst.variables))
        statuses, errors = [], []
        for _ in range(2):
            state = inst.fmu.deSerializeFMUstate(foreign[model])
            statuses.append(inst.call(inst.fmu.setFMUstate, state))
            errors += _last_error(inst)
            inst.fmu.freeFMUstate(state)
        # a blob of this model with one bad field: refused, nothing written
        good = glue.unpack_state(inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()))
        bad = dict(good, variables=dict(good["variables"], **{OUTPUT_NAMES[model][0]: 123.0}),
                   core=dict(good["core"], n="many"))
        state = inst.fmu.deSerializeFMUstate(glue.pack_state(bad))
        statuses.append(inst.call(inst.fmu.setFMUstate, state))
        errors += _last_error(inst)
        inst.fmu.freeFMUstate(state)
        unchanged = inst.get(list(inst.variables)) == before
        rest = _run(inst, model, 10)
        inst.free()
        out[model] = dict(statuses=statuses, errors=errors, unchanged=unchanged,
                          same=rest == plains[model][10:])
    return out


def probe_exceptions_escaping_the_core(paths):
    """The core raises OverflowError, MemoryError, KeyboardInterrupt: fmi2Discard naming the
    exception, nothing changed, the instance runs on exactly as a plain run."""
    out = {}
    for model, path in _glue_models(paths):
        plain = _plain(path, model)
        inst = _started(path)
        core = sys.modules[f"_{model}_core"]
        step_name = "passivity_step" if model == CONTROLLER else "plant_step"
        real = getattr(core, step_name)
        rows = _run(inst, model, 0, 10)
        results = []
        for exc in (OverflowError("math range error"), MemoryError(), KeyboardInterrupt()):
            def boom(*args, exc=exc, **kwargs):
                raise exc
            setattr(core, step_name, boom)
            inst.set(INPUTS[model][10])
            status = inst.step(10 * H, H)
            setattr(core, step_name, real)
            results.append((status, _last_error(inst)))
        rows += _run(inst, model, 10)
        inst.free()
        out[model] = dict(results=results, same=rows == plain)
    return out


def probe_exception_while_storing_a_result(paths):
    """An exception while the instance writes a step's result: fatal exactly once, every later
    call refused, the instance freed or reset safely (and then as good as new)."""
    out = {}
    for model, path in _glue_models(paths):
        plain = _plain(path, model)
        inst = _started(path)
        core = sys.modules[f"_{model}_core"]
        step_name = "passivity_step" if model == CONTROLLER else "plant_step"
        real = getattr(core, step_name)

        class Unreadable:
            def __getattr__(self, name):
                raise RuntimeError(f"output {name} unreadable")

        def half(*args, real=real, **kwargs):
            state, _ = real(*args, **kwargs)
            return state, Unreadable()

        _run(inst, model, 0, 5)
        setattr(core, step_name, half)
        inst.set(INPUTS[model][5])
        first = inst.step(5 * H, H)
        setattr(core, step_name, real)
        fatal = [text for status, _, text in inst.messages if status == fmi2Fatal
                 and not text.startswith("Fatal py exception encountered")]
        inst.messages.clear()
        later = [inst.step(5 * H, H), inst.call(inst.fmu.getReal, [0]), inst.call(inst.fmu.setReal, [0], [1.0]),
                 inst.call(inst.fmu.getFMUstate), inst.call(inst.fmu.terminate)]
        refusals = _last_error(inst)
        inst.fmu.reset()
        again = inst
        again.fmu.setupExperiment(startTime=0.0)
        again.fmu.enterInitializationMode()
        again.fmu.exitInitializationMode()
        rows = _run(again, model)
        inst.free()
        out[model] = dict(first=first, fatal=fatal, later=later, refusals=refusals, after_reset=rows == plain)
    return out


def probe_exception_while_instantiating(paths):
    """An exception inside fmi2Instantiate (here from the core's initial state): the instance
    exists, reports fatal once and refuses every call; fmi2Reset (once the cause is gone) and
    fmi2FreeInstance are safe."""
    out = {}
    for model, path in _glue_models(paths):
        plain = _plain(path, model)
        core = sys.modules[f"_{model}_core"]
        real = core.initial_state

        def broken(*args, **kwargs):
            raise MemoryError("no memory for the initial state")

        core.initial_state = broken
        inst = _open(path)
        core.initial_state = real
        statuses = [inst.call(inst.fmu.setupExperiment, startTime=0.0), inst.call(inst.fmu.getReal, [0])]
        fatal = [text for status, _, text in inst.messages if status == fmi2Fatal
                 and not text.startswith("Fatal py exception encountered")]
        refusals = _last_error(inst)
        inst.fmu.reset()
        assert inst.initialize() == fmi2OK
        rows = _run(inst, model)
        inst.free()
        out[model] = dict(statuses=statuses, fatal=fatal, refusals=refusals, after_reset=rows == plain)
    return out


def probe_huge_controller_inputs(paths):
    path = paths[CONTROLLER]
    out = {}
    for name, value in (("v", -1e308), ("v", 1e308), ("f_ve", -1e308), ("f_hc", -1e308), ("f_ve", 1e101),
                        ("f_reset_noise", -1e308)):
        plain = _plain(path, CONTROLLER)
        inst = _started(path)
        rows = _run(inst, CONTROLLER, 0, 10)
        before = inst.get(OUTPUT_NAMES[CONTROLLER])
        inst.set(dict(INPUTS[CONTROLLER][10], **{name: value}))
        status = inst.step(10 * H, H)
        errors = _last_error(inst)
        unchanged = inst.get(OUTPUT_NAMES[CONTROLLER]) == before
        inst.set({"f_reset_noise": 0.0})  # the run's inputs do not set it
        rows += _run(inst, CONTROLLER, 10)
        inst.free()
        out[f"{name}={value!r}"] = dict(status=status, errors=errors, unchanged=unchanged, same=rows == plain)
    return out


def probe_huge_integer_parameters(paths):
    path = paths[PLANT]
    out = {}
    for name, value, fine in (("delay_samples", 10**9, 1000), ("n_substeps", 10**9, 1000),
                              ("delay_samples", 1001, 1000), ("noise_seed", -1, 0)):
        inst = _open(path)
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        inst.set({name: value})
        refused = inst.call(inst.fmu.exitInitializationMode)
        errors = _last_error(inst)
        # still in initialisation mode: a good value is accepted and the plant runs
        inst.set({name: fine})
        accepted = inst.call(inst.fmu.exitInitializationMode)
        rows = _run(inst, PLANT, 0, 3)
        inst.free()
        out[f"{name}={value}"] = dict(refused=refused, errors=errors, accepted=accepted, ran=len(rows) == 3)
    return out


def probe_absurd_plant_step(paths):
    path = paths[PLANT]
    plain = _plain(path, PLANT)
    inst = _started(path)
    rows = _run(inst, PLANT, 0, 10)
    before = inst.get(OUTPUT_NAMES[PLANT])
    results = []
    for h in (100.0, 1.0, 1e300):
        inst.set(INPUTS[PLANT][10])
        results.append((inst.step(10 * H, h), _last_error(inst)))
    unchanged = inst.get(OUTPUT_NAMES[PLANT]) == before
    rows += _run(inst, PLANT, 10)
    inst.free()
    return dict(results=results, unchanged=unchanged, same=rows == plain)


def probe_communication_time(paths):
    out = {}
    for model, path in _glue_models(paths):
        plain = _plain(path, model)
        inst = _started(path)
        rows = _run(inst, model, 0, 10)
        results = []
        for t in (9 * H, float("nan"), 1e9, 10 * H + 1e-6, -10 * H):
            inst.set(INPUTS[model][10])
            results.append((t if t == t else "nan", inst.step(t, H), _last_error(inst)))
        # within the relative tolerance (a host computing t from integer nanoseconds): accepted
        state = inst.fmu.getFMUstate()
        inst.set(INPUTS[model][10])
        nudged = inst.step(10 * H * (1 + 4e-16), H)
        # setFMUstate restores the time too: the step at 10 ms is accepted again, 11 ms refused
        inst.fmu.setFMUstate(state)
        inst.fmu.freeFMUstate(state)
        inst.set(INPUTS[model][10])
        after_restore_late = inst.step(11 * H, H)
        _last_error(inst)
        rows += _run(inst, model, 10)
        # a start time from fmi2SetupExperiment
        late = _open(path, "late")
        late.initialize({}, start_time=2.5)
        late.set(INPUTS[model][0])
        from_zero, from_start = late.step(0.0, H), late.step(2.5, H)
        late.free()
        inst.free()
        out[model] = dict(results=results, nudged=nudged, after_restore_late=after_restore_late,
                          same=rows == plain, from_zero=from_zero, from_start=from_start)
    return out


def probe_step_size_warnings(paths):
    out = {}
    for model, path in paths.items():
        counts = {}
        for h in (1e-3, 4e-3, 2e-2):
            inst = _started(path, name=f"h{h}")
            statuses = []
            for k in range(5):
                inst.set(INPUTS[model][k])
                statuses.append(inst.step(k * h, h))
            counts[repr(h)] = (statuses, [text for status, _, text in inst.messages if status == fmi2Warning])
            inst.free()
        out[model] = counts
    return out


def probe_instantiate_free_cycles(paths, n: int = 100):
    """The per-cycle leak: a class re-created at each fmi2Instantiate and kept alive by pythonfmu.
    Counted in Python objects over ``n`` cycles (deterministic: a leak of one class a cycle leaves
    n + 1 classes), with the RSS growth as a measurement."""
    import gc
    out = {}
    for model, path in paths.items():
        for _ in range(20):
            _open(path).free()
        module = sys.modules[model]
        gc.collect()
        objects0, dict_refs0, path0 = len(gc.get_objects()), sys.getrefcount(module.__dict__), len(sys.path)
        rss0 = int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
        for _ in range(n):
            _open(path).free()
        gc.collect()
        rss1 = int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
        classes = [o for o in gc.get_objects() if isinstance(o, type) and o.__name__ == model]
        out[model] = dict(objects_per_cycle=(len(gc.get_objects()) - objects0) / n, classes=len(classes),
                          dict_refs=sys.getrefcount(module.__dict__) - dict_refs0, path=len(sys.path) - path0,
                          rss_kB_per_cycle=(rss1 - rss0) / n / 1024, runs=_plain(path, model) == _plain(path, model))
    return out


PROBES = {name[len("probe_"):]: f for name, f in dict(globals()).items() if name.startswith("probe_")}

RUNNER = """
import json, sys
sys.path.insert(0, sys.argv[1])
import test_hardening as t
print(json.dumps(t.PROBES[sys.argv[2]](json.loads(sys.argv[3]))))
"""


@pytest.fixture(scope="module")
def probe(built_fmus):
    paths = json.dumps({name: str(built_fmus[name]) for name in (CONTROLLER, PLANT)})
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(TESTS)]
                                        + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    results = {}

    def run(name):
        if name not in results:
            done = subprocess.run([sys.executable, "-c", RUNNER, str(HERE), name, paths], capture_output=True,
                                  text=True, timeout=900, env=env, cwd=str(REPO))
            # a crash (segfault at a call, a free or at exit) shows here as a negative return code
            assert done.returncode == 0, (name, done.returncode, done.stderr[-3000:])
            results[name] = json.loads(done.stdout.strip().splitlines()[-1])
        return results[name]

    return run


def test_corrupt_blob_deserialised_twice_is_refused_when_set_and_never_crashes(probe):
    model = PLANT
    r = probe("corrupt_blob_twice")[model]
    # the deserialiser runs on the class, where pythonfmu cannot fail a call safely: the blob is
    # refused by fmi2SetFMUstate, naming why, and the instance runs on as if nothing happened
    assert r["statuses"] == [fmi2Error] * 4
    assert len(r["errors"]) == 4
    assert all(f"{model}: fmi2SetFMUstate refused: the serialised state is not one of {model}" in e
               and "nothing was changed" in e for e in r["errors"]), r["errors"]
    assert r["same"] is True


def test_a_foreign_or_bad_state_is_refused_whole_and_twice_safely(probe):
    model = PLANT
    r = probe("set_state_fails_twice_and_foreign_state")[model]
    other = CONTROLLER
    assert r["statuses"] == [fmi2Error] * 3
    assert r["errors"][:2] == [f"{model}: fmi2SetFMUstate refused: the state is of kind {other!r}, not "
                               f"{model!r}; nothing was changed"] * 2
    assert "core state field n = 'many'" in r["errors"][2]
    assert r["unchanged"] is True and r["same"] is True


def test_exceptions_escaping_the_core_are_discarded_and_change_nothing(probe):
    model = PLANT
    r = probe("exceptions_escaping_the_core")[model]
    names = ("OverflowError", "MemoryError", "KeyboardInterrupt")
    for (status, errors), name in zip(r["results"], names, strict=False):
        assert status == fmi2Discard
        assert len(errors) == 1 and f"{model}: fmi2DoStep failed: {name}" in errors[0], errors
        assert "nothing was changed" in errors[0]
    assert r["same"] is True


def test_an_exception_while_storing_is_fatal_once_then_everything_is_refused(probe):
    model = PLANT
    r = probe("exception_while_storing_a_result")[model]
    assert r["first"] == fmi2Fatal
    assert len(r["fatal"]) == 1 and "RuntimeError: output" in r["fatal"][0]
    assert "refuses every further call" in r["fatal"][0]
    assert r["later"] == [fmi2Error] * 5
    assert len(r["refusals"]) == 5
    assert all("the instance is unusable after the fatal error in fmi2DoStep" in e for e in r["refusals"])
    assert r["after_reset"] is True


def test_an_exception_while_instantiating_is_fatal_once_and_reset_is_safe(probe):
    model = PLANT
    r = probe("exception_while_instantiating")[model]
    assert r["statuses"] == [fmi2Error, fmi2Error]
    assert r["fatal"][0] == (f"{model}: fmi2Instantiate failed: MemoryError: no memory for the initial state; "
                             "the instance refuses every further call")
    assert all("unusable after the fatal error in fmi2Instantiate" in e for e in r["refusals"][1:])
    assert r["refusals"][0] == r["fatal"][0] and len(r["refusals"]) == 3  # the fatal line, two refusals
    assert r["after_reset"] is True


@pytest.mark.parametrize("case, name", [("v=-1e+308", "v"), ("v=1e+308", "v"), ("f_ve=-1e+308", "f_ve"),
                                        ("f_hc=-1e+308", "f_hc"), ("f_ve=1e+101", "f_ve"),
                                        ("f_reset_noise=-1e+308", "f_reset_noise")])
def test_huge_controller_inputs_are_discarded_by_name_with_the_state_kept(probe, case, name):
    r = probe("huge_controller_inputs")[case]
    assert r["status"] == fmi2Discard
    assert len(r["errors"]) == 1 and f"input {name} = " in r["errors"][0] and "input limit" in r["errors"][0]
    assert r["unchanged"] is True and r["same"] is True


@pytest.mark.parametrize("case, limit", [("delay_samples=1000000000", "must be <= 1000"),
                                         ("n_substeps=1000000000", "must be <= 1000"),
                                         ("delay_samples=1001", "must be <= 1000"),
                                         ("noise_seed=-1", "must be >= 0")])
def test_integer_parameters_beyond_their_range_are_refused_at_once(probe, case, limit):
    r = probe("huge_integer_parameters")[case]
    name, value = case.split("=")
    assert r["refused"] == fmi2Error  # recoverable: the good value is accepted next
    assert r["errors"] == [f"ExcaliburWall refused its parameters: parameter {name} = {value} is invalid: {limit}"]
    assert r["accepted"] == fmi2OK and r["ran"] is True


def test_a_100_s_plant_step_is_discarded_by_name_with_the_state_kept(probe):
    r = probe("absurd_plant_step")
    for status, errors in r["results"]:
        assert status == fmi2Discard
        assert len(errors) == 1 and "input step_size = " in errors[0] and "RK4" in errors[0], errors
    assert r["unchanged"] is True and r["same"] is True


def test_the_communication_time_is_checked(probe):
    model = PLANT
    r = probe("communication_time")[model]
    for t, status, errors in r["results"]:
        assert status == fmi2Error, t
        assert len(errors) == 1 and "is not the instance's time 0.01" in errors[0], errors
        assert f"currentCommunicationPoint = {t!r} s" in errors[0] if t != "nan" else "= nan s" in errors[0]
    assert r["nudged"] == fmi2OK
    assert r["after_restore_late"] == fmi2Error
    assert r["same"] is True
    assert (r["from_zero"], r["from_start"]) == (fmi2Error, fmi2OK)


@pytest.mark.parametrize("model, h, warned", [
    (CONTROLLER, "0.001", False), (CONTROLLER, "0.004", True), (CONTROLLER, "0.02", True),
    (PLANT, "0.001", False), (PLANT, "0.004", False), (PLANT, "0.02", True),
])
def test_step_size_warnings(probe, model, h, warned):
    statuses, warnings = probe("step_size_warnings")[model][h]
    assert statuses == [fmi2OK] * 5
    assert len(warnings) == (1 if warned else 0), warnings  # one warning, not one per step
    if warned:
        assert f"communication step size {h} s" in warnings[0]
        assert ("tau and the PO's dT follow the step size" if model == CONTROLLER else "above 0.01 s") in warnings[0]


@pytest.mark.parametrize("model", [CONTROLLER, PLANT])
def test_instantiate_and_free_keep_one_model_class_whatever_the_cycles(probe, model):
    r = probe("instantiate_free_cycles")[model]
    assert r["classes"] == 1  # not one new model class (and its methods) per fmi2Instantiate
    assert r["dict_refs"] == 0  # pythonfmu's release of the module dict is given back
    assert r["path"] == 0  # pythonfmu's sys.path entry per instantiation is dropped
    # what remains is pythonfmu's own MRO list per instantiation (see the glue's docstring)
    assert r["objects_per_cycle"] <= 1.5
    assert r["runs"] is True


def test_every_probe_is_tested():
    source = inspect.getsource(sys.modules[__name__])
    assert all(f'probe("{name}")' in source for name in PROBES)


if __name__ == "__main__":
    # the measurement README quotes: python tests/fmus/test_hardening.py
    import tempfile

    from tdpa.build import build_fmus

    with tempfile.TemporaryDirectory() as tmp:
        built = build_fmus(tmp, force=True)
        sys.path[:0] = [str(HERE), str(TESTS)]
        for model, r in probe_instantiate_free_cycles({m: str(built[m]) for m in (CONTROLLER, PLANT)}, n=500).items():
            print(f"{model}: {r['rss_kB_per_cycle']:.1f} kB RSS and {r['objects_per_cycle']:.2f} Python objects "
                  f"a cycle over 500 instantiate/free cycles; {r['classes']} model class alive")
