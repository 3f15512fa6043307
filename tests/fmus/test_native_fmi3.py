"""The native controller as an FMI 3.0 co-simulation FMU (PassivityControllerFMI3.fmu), from the
same model.c as the FMI 2.0 one: the same interface in FMI 3 types, the same doubles as the Python
core, the stated semantics of communication steps other than the fixed internal step, a
serialised state restored into an instance that was only instantiated, another FMU's state and
the FMI 3.0 glue's refusals with their words, the closed loop and the CLI equal to FMI 2.0 bit for
bit, fmusim and fmpy's validation clean, the pytest plugin, and a broken step rule caught by the
kit. Its FMI behaviour as every controller must have it is the conformance kit's
(tests/fmus/test_kit.py runs every check on it)."""
from __future__ import annotations

import csv
import dataclasses
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import fmi3Discard, fmi3Error, fmi3OK, fmi3Warning
from fmpy.validation import validate_fmu
from tdpa.build import native as native_build
from tdpa.build import native_facts, native_fmi3
from tdpa.fmu_src import tdpa_passivity_core as core

FMI3 = "PassivityControllerFMI3"
FMI2 = "PassivityControllerNative"
REALS = ("f_out", "E_obs", "alpha", "f_pc", "E_pc", "E_undelivered")
OUTPUTS = tuple(f.name for f in dataclasses.fields(core.PassivityOutputs))
CLEAN_ENV = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp")}
DT = 1e-3


@pytest.fixture(scope="module")
def fmi3(built_fmus) -> Path:
    path = built_fmus["PassivityController"].parent / f"{FMI3}.fmu"
    if not path.exists():
        pytest.skip("no C compiler on this machine: tdpa build did not build the FMI 3 controller")
    return path


def outputs(inst) -> dict:
    got = inst.get(OUTPUTS)
    return {n: got[n] for n in OUTPUTS}


def random_inputs(seed: int, n: int = 300) -> list[tuple]:
    """(v, f_ve, f_hc, f_reset_noise): quiet and contact blocks, v = 0 now and then, and a few
    refused samples (NaN, beyond the input limit, overflowing results)."""
    rng = np.random.default_rng(seed)
    seq, quiet = [], False
    while len(seq) < n:
        for _ in range(int(rng.integers(3, 30))):
            v = 0.0 if rng.random() < 0.08 else float(rng.normal(0.0, 0.2))
            f_ve = float(rng.uniform(-0.15, 0.15)) if quiet else float(rng.normal(0.0, 120.0))
            seq.append((v, f_ve, -math.copysign(0.5, v) if v else 0.0, float(rng.normal(0.0, 0.03))))
        quiet = not quiet
    seq = seq[:n]
    bad = ((40, (float("nan"), 0.0, 0.0, 0.0)), (90, (2e100, 0.0, 0.0, 0.0)), (150, (1e100, 1e100, 1e100, 0.0)))
    for k, sample in bad:
        seq.insert(k, sample)
    return seq


def run_both(inst, parameters: dict, seq, *, t0: float = 0.0, samples_per_step: int = 1, state=None):
    """Step the FMU and the core side by side; a communication step of n fixed steps is n core
    samples of 1 ms with the inputs held. A step the core refuses (in any of its samples) must be
    fmi3Discard with nothing changed. Returns (core state, refused steps, outputs per step)."""
    p = core.PassivityParams(**parameters).validate()
    state = core.initial_state() if state is None else state
    h = samples_per_step * DT
    k, refused, outs = 0, 0, []
    before = outputs(inst)
    for v, f_ve, f_hc, noise in seq:
        inst.set({"v": v, "f_ve": f_ve, "f_hc": f_hc, "f_reset_noise": noise})
        status = inst.step(t0 + k * h, h)
        try:
            new = state
            for _ in range(samples_per_step):
                new, o = core.passivity_step(p, new, v=v, f_ve=f_ve, f_hc=f_hc, dt=DT, f_reset_noise=noise)
        except core.PassivityInputError as err:
            assert status == fmi3Discard
            assert str(err) in inst.messages[-1][2]
            assert outputs(inst) == before
            refused += 1
            continue
        assert status in (fmi3OK, fmi3Warning), inst.messages[-3:]
        state = new
        got = outputs(inst)
        assert got == dataclasses.asdict(o)
        before = got
        outs.append(got)
        k += 1
    return state, refused, outs


# --- interface ---------------------------------------------------------------------------------

def test_the_interface_is_the_fmi2_controllers_in_fmi3_types(fmi3, built_fmus):
    md3 = read_model_description(str(fmi3))
    md2 = read_model_description(str(fmi3.parent / f"{FMI2}.fmu"))
    assert md3.fmiVersion == "3.0" and md3.coSimulation.modelIdentifier == FMI3
    assert md3.coSimulation.fixedInternalStepSize == "0.001"
    assert md3.coSimulation.canGetAndSetFMUstate and md3.coSimulation.canSerializeFMUstate
    assert md3.guid == native_build.model_token(native_build.controller_model(), 3) != md2.guid
    time, *variables = md3.modelVariables
    assert (time.name, time.causality, time.valueReference) == ("time", "independent", 23)
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
    assert len(variables) == len(md2.modelVariables) == 23
    for a, b in zip(variables, md2.modelVariables, strict=True):
        assert (a.name, a.valueReference, a.causality, a.type, a.unit, a.description, a.start, a.min, a.max) == \
               (b.name, b.valueReference, b.causality, types[b.type], b.unit, b.description, b.start, b.min, b.max)
    assert [o.variable.name for o in md3.outputs] == [o.variable.name for o in md2.outputs]
    assert validate_fmu(str(fmi3)) == []


def test_the_fmu_carries_the_same_model_files_as_the_fmi2_one(fmi3):
    import zipfile

    with zipfile.ZipFile(fmi3) as a, zipfile.ZipFile(fmi3.parent / f"{FMI2}.fmu") as b:
        for name in ("model.c", "model.h", "glue_core.c", "fmu_state.c", "native_model.h", "fmu_state.h"):
            assert a.read(f"sources/{name}") == b.read(f"sources/{name}"), name
        assert "sources/fmi3_glue.c" in a.namelist() and "sources/fmi2_glue.c" not in a.namelist()
        assert f"binaries/x86_64-linux/{FMI3}.so" in a.namelist()
        header = a.read("sources/model_table.h").decode()
    assert f'#define MODEL_IDENTIFIER "{FMI3}"' in header and "#define MODEL_FIXED_STEP 0.001" in header


# --- numbers and step sizes ---------------------------------------------------------------------

CONFIGS = [{}, {"reset_enabled": True, "f_max": 40.0}, {"reset_enabled": True, "pairing": 1, "reset_mode": 1,
                                                      "reset_signal": 1, "reset_order": 1, "a_max": 300.0},
           {"pc_enabled": False, "reset_enabled": True, "v_min": 0.02, "eps": 0.5, "tau": 0.004}]


@pytest.mark.parametrize("config", CONFIGS, ids=[str(i) for i in range(len(CONFIGS))])
def test_outputs_equal_the_core_bit_for_bit(fmi3, open_fmu, config):
    inst = open_fmu(fmi3)
    assert inst.initialize(config) == fmi3OK
    assert outputs(inst) == dataclasses.asdict(core.initial_outputs(core.initial_state()))
    _, refused, outs = run_both(inst, config, random_inputs(CONFIGS.index(config)))
    assert refused >= 2 and len(outs) + refused == 303
    assert not [m for s, _, m in inst.messages if s == fmi3Warning]  # 1 ms steps: no warning


@pytest.mark.parametrize("n", [2, 5])
def test_a_step_of_n_fixed_steps_is_n_samples_with_the_inputs_held(fmi3, open_fmu, n):
    config = {"reset_enabled": True, "tau": 0.004}
    inst = open_fmu(fmi3)
    assert inst.initialize(config, start_time=0.25) == fmi3OK
    state, refused, outs = run_both(inst, config, random_inputs(7, 120), t0=0.25, samples_per_step=n)
    assert refused >= 2 and outs[-1]["reset_count"] > 0
    assert state.n == n * len(outs)
    warnings = [m for s, _, m in inst.messages if s == fmi3Warning]
    assert warnings == [f"{FMI3}: communication step size {n * DT!r} s is {n} fixed internal steps of 0.001 s: "
                        "each takes one sample with the inputs held (warned once)"]
    assert inst.get(["time"])["time"] == pytest.approx(0.25 + n * DT * len(outs))


@pytest.mark.parametrize("h", [0.0015, 0.0005, 0.0, -0.001, float("nan"), 0.001 * (1 + 2e-9)])
def test_a_step_that_is_not_whole_fixed_steps_is_refused_and_changes_nothing(fmi3, open_fmu, h):
    inst = open_fmu(fmi3)
    assert inst.initialize({"reset_enabled": True}) == fmi3OK
    _, _, outs = run_both(inst, {"reset_enabled": True}, random_inputs(3, 30))
    assert inst.step(len(outs) * DT, h) == fmi3Error
    assert "is not a whole number of fixed internal steps of 0.001 s; nothing was changed" in inst.error_messages()[-1]
    assert outputs(inst) == outs[-1]
    assert inst.step(len(outs) * DT, DT * (1 + 5e-10)) == fmi3OK  # within 1e-9 relative: one step


def test_the_boundary_of_whole_fixed_steps_from_both_sides(fmi3, open_fmu):
    inst = open_fmu(fmi3)
    assert inst.initialize({}) == fmi3OK
    assert inst.step(0.0, 0.003 * (1 - 0.9e-9)) == fmi3OK  # 3 fixed steps, within the tolerance
    assert "is 3 fixed internal steps of 0.001 s" in inst.messages[-1][2]
    assert inst.get(["reset_count", "time"])["time"] == 0.003 * (1 - 0.9e-9)
    assert inst.step(0.003 * (1 - 0.9e-9), 0.003 * (1 - 1.1e-9)) == fmi3Error  # just beyond it
    assert "not a whole number of fixed internal steps" in inst.error_messages()[-1]


# --- FMU state and refusals --------------------------------------------------------------------

def test_serialised_state_continues_in_a_fresh_instance_and_fmi2_blobs_are_refused(fmi3, open_fmu):
    config = CONFIGS[2]
    head, tail = random_inputs(11, 80), random_inputs(12, 80)
    fmi2 = open_fmu(fmi3.parent / f"{FMI2}.fmu", "fmi2")
    assert fmi2.initialize(config) == 0
    blob2 = fmi2.fmu.serializeFMUstate(fmi2.fmu.getFMUstate())
    a = open_fmu(fmi3, "a")
    assert a.initialize(config, start_time=2.0) == fmi3OK
    state, _, done = run_both(a, config, head, t0=2.0)
    t1 = 2.0 + len(done) * DT
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    _, _, first = run_both(a, config, tail, t0=t1, state=state)
    b = open_fmu(fmi3, "b")
    st = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(st)
    b.fmu.freeFMUstate(st)
    _, _, again = run_both(b, config, tail, t0=t1, state=state)
    assert again == first
    with pytest.raises(FMICallException):
        b.fmu.deSerializeFMUstate(blob2)  # the FMI 2 FMU's state: same layout, another token
    assert "another GUID" in b.error_messages()[-1]


def test_refusals_carry_the_fmi3_glues_messages(fmi3, open_fmu):
    """The refusals' status codes, and that they change nothing, are the kit's (lifecycle,
    status_codes, bad_parameters); here the words of the FMI 3.0 glue, and an output refused."""
    inst = open_fmu(fmi3)
    assert inst.step(0.0, DT) == fmi3Error  # before initialisation
    assert "fmi3DoStep refused: the instance is in instantiated mode" in inst.error_messages()[-1]
    assert inst.initialize({"eps": -1.0}) == fmi3Error
    assert inst.error_messages()[-1] == \
        f"{FMI3} refused its parameters: parameter eps = -1.0 is invalid: must be >= 0 N"
    inst.set({"eps": 0.2})
    assert inst.call(inst.fmu.exitInitializationMode) == fmi3OK
    with pytest.raises(FMICallException):
        inst.set({"f_out": 1.0})


# --- the closed loop, the CLI, the hosts --------------------------------------------------------

@pytest.mark.parametrize("scenario", ["fig4", "fig5", "fig6"])
def test_closed_loop_trajectories_equal_fmi2_and_python(fmi3, scenario):
    from tdpa.experiments import run_scenario

    models = fmi3.parent
    f2 = run_scenario(scenario, models_dir=models, controller="native").result
    f3 = run_scenario(scenario, models_dir=models, controller="fmi3").result
    assert f2.dtype.names == f3.dtype.names
    for name in f2.dtype.names:
        assert np.array_equal(f2[name], f3[name]), name


def test_tdpa_run_fig6_fmi3_equals_fmi2_and_the_default(fmi3, tmp_path):
    # the three controller choices of `tdpa run` write the same CSV, byte for byte, over the
    # contact transient (bounces, PC activity and resets: fig6 is stable from 0.72 s)
    from tdpa.cli import main

    models = str(fmi3.parent)
    for c in ("python", "native", "fmi3"):
        assert main(["--models", models, "run", "fig6", "--controller", c, "--stop-time", "1.2",
                     "--out", str(tmp_path / c)]) == 0
    runs = {c: (tmp_path / c / "fig6.csv").read_bytes() for c in ("python", "native", "fmi3")}
    assert runs["fmi3"] == runs["native"] == runs["python"] and len(runs["fmi3"]) > 100_000


def test_tdpa_sweep_and_paper_take_the_fmi3_choice(fmi3, tmp_path, monkeypatch):
    from tdpa import paper, sweep
    from tdpa.cli import main
    from tdpa.sweep import read_table

    tables = {}
    for c in ("native", "fmi3"):
        out = tmp_path / f"{c}.csv"
        assert main(["--models", str(fmi3.parent), "sweep", "fig6", "--point", "controller.eps=0.02", "--point",
                     "controller.eps=2", "--stop-time", "0.5", "--workers", "0", "--quiet", "--controller", c,
                     "--out", str(out)]) == 0
        tables[c] = [{k: v for k, v in r.items() if k not in ("run_s", "worker")} for r in read_table(out)[1]]
    assert tables["fmi3"] == tables["native"] and len(tables["fmi3"]) == 2
    seen = []

    class Stop(Exception):
        pass

    def record(*args, **kwargs):
        seen.append(kwargs.get("controller"))
        raise Stop

    monkeypatch.setattr(paper, "run_scenario", record)
    monkeypatch.setattr(sweep, "dask_available", lambda: False)  # no cluster started for a run that stops
    with pytest.raises(Stop):
        main(["--models", str(fmi3.parent), "paper", "--controller", "fmi3", "--out", str(tmp_path)])
    assert seen == ["fmi3"]


def host_tool(env_var: str, name: str) -> str:
    path = os.environ.get(env_var) or shutil.which(name)
    if not path or not os.access(path, os.X_OK):
        pytest.skip(f"{name} not found (set {env_var} or put it on PATH, e.g. ../shared/tools/fmi-hosts/bin)")
    return path


def test_fmusim_runs_it_clean_and_its_csv_is_the_cores(fmi3, tmp_path):
    fmusim = host_tool("FMUSIM", "fmusim")
    config = {"reset_enabled": True, "f_max": 40.0, "pairing": 1, "reset_order": 1}
    n = 300
    seq = [tuple(0.0 if x == 0 else x for x in s) for s in random_inputs(71, n + 1) if all(map(math.isfinite, s))
           and max(map(abs, s)) < 1e99][:n + 1]
    inputs = tmp_path / "inputs.csv"
    with inputs.open("w") as fh:
        fh.write('"time","v","f_ve","f_hc","f_reset_noise"\n')
        for k, s in enumerate(seq):
            fh.write(",".join(repr(x) for x in (k * DT, *s)) + "\n")
    out = tmp_path / "out.csv"
    starts = [a for k, v in config.items() for a in ("--start-value", k, str(v).lower())]
    done = subprocess.run([fmusim, "--interface-type", "cs", "--output-interval", "0.001", "--stop-time",
                           repr(n * DT), "--log-level", "warning", *starts, "--input-file", str(inputs),
                           "--output-file", str(out), str(fmi3)], env=CLEAN_ENV, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and done.stdout + done.stderr == "", done.stdout + done.stderr
    rows = list(csv.reader(out.open()))
    columns = [*REALS, "reset_count", "reset_active"]
    assert rows[0] == ["time", *columns]
    p = core.PassivityParams(**config).validate()
    state, expected = core.initial_state(), [core.initial_outputs(core.initial_state())]
    for k in range(n):  # every sample at the fixed internal step, exactly 1 ms
        v, f_ve, f_hc, noise = seq[k]
        state, o = core.passivity_step(p, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=DT, f_reset_noise=noise)
        expected.append(o)
    assert len(rows) - 1 == len(expected)
    for k, (row, o) in enumerate(zip(rows[1:], expected, strict=True)):
        want = ["%.16g" % getattr(o, c) if c in REALS else str(int(getattr(o, c))) for c in columns]
        assert row[1:] == want, k
    assert expected[-1].reset_count > 0


def test_fmusim_sees_whole_fixed_steps_held_and_other_intervals_refused(fmi3, tmp_path):
    fmusim = host_tool("FMUSIM", "fmusim")
    runs = {}
    for interval in ("0.0015", "0.002"):
        runs[interval] = subprocess.run(
            [fmusim, "--interface-type", "cs", "--output-interval", interval, "--stop-time", "0.01", "--logging-on",
             "--log-level", "warning", "--output-file", str(tmp_path / "out.csv"), str(fmi3)], env=CLEAN_ENV,
            capture_output=True, text=True, timeout=120)
    refused, held = runs["0.0015"], runs["0.002"]
    assert refused.returncode != 0
    assert "communicationStepSize = 0.0015 s is not a whole number of fixed internal steps of 0.001 s" in \
        refused.stdout + refused.stderr
    assert "is 2 fixed internal steps of 0.001 s: each takes one sample with the inputs held" in held.stdout
    assert held.returncode == 1  # fmusim ends a run at any status above OK, a warning too


# --- the kit --------------------------------------------------------------------------------------

def test_the_pytest_plugin_takes_it(fmi3, tmp_path):
    """The kit's pytest plugin on the FMI 3 FMU (every check passes: tests/fmus/test_kit.py)."""
    done = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "--rootdir", str(tmp_path),
                           "--tdpa-fmu", str(fmi3), "--tdpa-checks", "model_description,state,step_sizes", "-v"],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stdout[-3000:]
    for check in ("model_description", "state", "step_sizes"):
        assert f"tdpa_kit[{fmi3}]::{check} PASSED" in done.stdout


def test_the_kit_fails_an_fmi3_step_rule_that_ignores_the_fixed_step(fmi3, tmp_path, monkeypatch):
    """A broken glue that takes a 2 ms communication step as one 2 ms sample (the FMI 2 rule)
    instead of two 1 ms samples with the inputs held: the kit's step_sizes check fails it, and
    only that check of those run."""
    from tdpa.build import common

    copy = tmp_path / "fmu_src"
    shutil.copytree(common.SRC_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    glue = copy / "native" / "fmi3_glue.c"
    text = glue.read_text()
    old = "model_step(&inst->s.active, &next, &inst->s.d.in, MODEL_FIXED_STEP, &next, &out, &err)"
    assert text.count(old) == 1 and text.count("for (j = 0; j < n; j++)") == 1
    glue.write_text(text.replace(old, old.replace("MODEL_FIXED_STEP", "h")).replace("for (j = 0; j < n; j++)",
                                                                                    "for (j = 0; j < 1; j++)"))
    monkeypatch.setattr(native_facts, "NATIVE_DIR", copy / "native")
    broken = native_fmi3.build_native3(tmp_path / "models", force=True)
    done = subprocess.run([sys.executable, "-m", "tdpa.cli", "check", str(broken), "--checks",
                           "numbers,step_sizes,state"], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert done.returncode == 1, done.stdout
    lines = {ln.split()[1]: ln.split()[0] for ln in done.stdout.splitlines() if ln.startswith(("PASS ", "FAIL "))}
    assert lines == {"numbers": "PASS", "step_sizes": "FAIL", "state": "PASS"}, done.stdout
