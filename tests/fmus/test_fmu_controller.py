"""The PassivityController FMU through fmpy: its interface, its bundled core, equality with the
core at variable steps, refused instances freed or reset safely, fmpy simulate, the reference
result, and the build itself. Its FMI behaviour (numbers at fixed steps, state, reset,
instances, bad inputs and parameters, call order, status codes) is the conformance kit's, which
tests/fmus/test_kit.py runs on every controller FMU."""
from __future__ import annotations

import ast
import csv
import dataclasses
import gc
import inspect
import math
import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
import pythonfmu
from fmpy import read_model_description
from fmpy.fmi2 import fmi2Error, fmi2OK
from fmpy.util import read_csv
from fmpy.validation import validate_fmu
from tdpa.build import common, project, readmes, reference_results
from tdpa.build import fmus as build
from tdpa.build.model_structure import SMALLEST_POSITIVE
from tdpa.fmu_src import tdpa_excalibur_core as plant_core
from tdpa.fmu_src import tdpa_passivity_core as core
from tdpa.kit import oracle

NAME = "PassivityController"
REPO = Path(__file__).resolve().parents[2]
SRC = REPO / "fmu_src"
REFERENCE_CSV = REPO / "models" / NAME / "reference.csv"
OUTPUTS = tuple(f.name for f in dataclasses.fields(core.PassivityOutputs))
INPUTS = ("v", "f_ve", "f_hc")

# the FMU's public API (name: causality, type, unit)
EXPECTED_INTERFACE = {
    "v": ("input", "Real", "m/s"),
    "f_ve": ("input", "Real", "N"),
    "f_hc": ("input", "Real", "N"),
    "f_reset_noise": ("input", "Real", "N"),
    "f_out": ("output", "Real", "N"),
    "E_obs": ("output", "Real", "J"),
    "alpha": ("output", "Real", "N.s/m"),
    "f_pc": ("output", "Real", "N"),
    "E_pc": ("output", "Real", "J"),
    "E_undelivered": ("output", "Real", "J"),
    "reset_count": ("output", "Integer", None),
    "reset_active": ("output", "Boolean", None),
    "pc_enabled": ("parameter", "Boolean", None),
    "reset_enabled": ("parameter", "Boolean", None),
    "eps": ("parameter", "Real", "N"),
    "tau": ("parameter", "Real", "s"),
    "pairing": ("parameter", "Integer", None),
    "reset_mode": ("parameter", "Integer", None),
    "f_max": ("parameter", "Real", "N"),
    "v_min": ("parameter", "Real", "m/s"),
    "a_max": ("parameter", "Real", "N.s/m"),
    "reset_signal": ("parameter", "Integer", None),
    "reset_order": ("parameter", "Integer", None),
}

PARAMETER_SETS = [
    {},
    {"reset_enabled": True},
    {"reset_enabled": True, "reset_mode": core.RESET_CREDIT_ONLY, "pairing": core.PAIRING_HELD,
     "eps": 0.5, "tau": 0.005},
    {"f_max": 20.0, "v_min": 0.01, "a_max": 500.0},
    {"pc_enabled": False, "reset_enabled": True},
]


@pytest.fixture(scope="module")
def fmu(built_fmus) -> Path:
    return built_fmus[NAME]


def random_inputs(seed: int, n: int = 300, variable_dt: bool = False) -> list[tuple]:
    """(v, f_ve, f_hc, dt) samples: alternating quiet and contact blocks, some v = 0, forces
    beyond 200 N now and then."""
    rng = np.random.default_rng(seed)
    seq = []
    quiet = bool(rng.integers(2))
    while len(seq) < n:
        for _ in range(int(rng.integers(3, 30))):
            v = 0.0 if rng.random() < 0.05 else float(rng.normal(0.0, 0.2))
            f_ve = float(rng.uniform(0.0, 0.1)) if quiet else float(abs(rng.normal(0.0, 90.0)))
            f_hc = -math.copysign(1.0, v) if (v != 0.0 and rng.random() < 0.7) else 0.0
            dt = float(rng.uniform(0.5e-3, 2e-3)) if variable_dt else 1e-3
            seq.append((v, f_ve, f_hc, dt))
        quiet = not quiet
    return seq[:n]


def core_outputs(parameters: dict, seq, state=None) -> list[dict]:
    p = core.PassivityParams(**parameters).validate()
    state = core.initial_state() if state is None else state
    outs = []
    for v, f_ve, f_hc, dt in seq:
        state, o = core.passivity_step(p, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt)
        outs.append(dataclasses.asdict(o))
    return outs


def fmu_outputs(inst, seq, t0: float = 0.0) -> list[dict]:
    t = t0
    outs = []
    for v, f_ve, f_hc, dt in seq:
        inst.set({"v": v, "f_ve": f_ve, "f_hc": f_hc})
        assert inst.step(t, dt) == fmi2OK, inst.messages
        t += dt
        outs.append(inst.get(OUTPUTS))
    return outs


def assert_same(got: list[dict], expected: list[dict]) -> None:
    assert len(got) == len(expected)
    for n, (g, e) in enumerate(zip(got, expected, strict=False)):
        assert g == e, f"sample {n}: FMU {g} != core {e}"


# --- interface ------------------------------------------------------------------------------

def test_validation_is_clean(fmu):
    assert validate_fmu(str(fmu)) == []


def test_interface_is_the_documented_one(fmu):
    md = read_model_description(str(fmu))
    got = {v.name: (v.causality, v.type, v.unit) for v in md.modelVariables}
    assert got == EXPECTED_INTERFACE
    defined = {u.name for u in md.unitDefinitions}
    defaults = core.PassivityParams()
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in defined, v.name
        if v.causality == "output":
            assert v.initial == "exact", v.name
        if v.causality == "parameter":
            assert v.variability == "fixed", v.name
            expected = getattr(defaults, v.name)
            start = {"Real": float, "Integer": int, "Boolean": lambda s: s == "true"}[v.type](v.start)
            assert start == expected, v.name
    assert {n for n, (c, _, _) in got.items() if c == "output"} == set(OUTPUTS)
    assert float({v.name: v for v in md.modelVariables}["f_hc"].start) == 0.0
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 0.5, 0.001)
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.coSimulation.canHandleVariableCommunicationStepSize


def test_fmu_code_imports_only_stdlib_and_its_core():
    allowed = set(sys.stdlib_module_names)
    for path, extra in ((SRC / f"{NAME}.py", {"pythonfmu"}), (SRC / "tdpa_fmi_glue.py", {"pythonfmu"}),
                        (SRC / "tdpa_passivity_core.py", set())):
        tree = ast.parse(path.read_text())
        imported = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                imported |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                imported.add(node.module.split(".")[0])
        assert imported - allowed - {"__future__"} <= extra, (path.name, imported - allowed)


def test_fmu_runs_its_bundled_core(fmu, open_fmu):
    inst = open_fmu(fmu)
    assert inst.initialize() == fmi2OK
    adapter = Path(sys.modules[NAME].__file__)
    assert adapter.parent.name == "resources"
    for module, source in (("_PassivityController_core", "tdpa_passivity_core.py"),
                           ("_PassivityController_glue", "tdpa_fmi_glue.py")):
        bundled = Path(sys.modules[module].__file__)
        assert bundled.parent == adapter.parent and bundled.name == source
        assert bundled.resolve() != (SRC / source).resolve()


# --- equality with the core -----------------------------------------------------------------

# The FMI behaviours every controller FMU must have (outputs equal to the core at fixed steps,
# state round trips, reset, two instances, bad inputs and parameters, call order, status codes)
# are the conformance kit's: tests/fmus/test_kit.py runs it on every controller FMU. Here: what
# only this FMU claims.

@pytest.mark.parametrize("index", range(len(PARAMETER_SETS)))
def test_fmu_equals_core_sample_by_sample_at_variable_steps(fmu, open_fmu, index):
    """Each step is one sample with dT = the communication step, whatever it is."""
    parameters = PARAMETER_SETS[index]
    seq = random_inputs(seed=100 + index, variable_dt=True)
    inst = open_fmu(fmu)
    assert inst.initialize(parameters) == fmi2OK
    assert inst.get(OUTPUTS) == dict(f_out=0.0, E_obs=0.0, alpha=0.0, f_pc=0.0, E_pc=0.0, E_undelivered=0.0,
                                     reset_count=0, reset_active=False)
    assert_same(fmu_outputs(inst, seq), core_outputs(parameters, seq))


# --- refusals ------------------------------------------------------------------------------

def test_refused_instances_can_be_freed_or_reset(fmu, open_fmu):
    # pythonfmu 0.7.0 mis-counts references after an exception; without the glue's offset,
    # freeing refused instances crashes the process (a few of these are enough)
    for k in range(10):
        inst = open_fmu(fmu, f"refused{k}")
        assert inst.initialize({"eps": -1.0}) >= fmi2Error
        inst.free()
    gc.collect()
    inst = open_fmu(fmu, "retried")
    assert inst.initialize({"tau": -1.0}) >= fmi2Error
    assert inst.call(inst.fmu.reset) == fmi2OK
    seq = random_inputs(seed=41, n=50)
    assert inst.initialize({"reset_enabled": True}) == fmi2OK
    assert_same(fmu_outputs(inst, seq), core_outputs({"reset_enabled": True}, seq))


# --- fmpy simulate --------------------------------------------------------------------------

def _read_result_csv(path: Path) -> list[dict]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    literal = {"True": 1.0, "False": 0.0}
    return [{k: literal[x] if x in literal else float(x) for k, x in r.items()} for r in rows]


def test_fmpy_simulate_command_equals_core(fmu, tmp_path):
    case = reference_results.controller_reference_case()
    n, h = len(case["v"]), 0.001
    inputs = tmp_path / "inputs.csv"
    with open(inputs, "w") as f:
        f.write('"time","v","f_ve","f_hc"\n')
        for k in range(n):
            f.write(f"{k * h!r},{case['v'][k]!r},{case['f_ve'][k]!r},{case['f_hc'][k]!r}\n")
    result = tmp_path / "result.csv"
    cmd = [sys.executable, "-m", "fmpy.cli", "simulate", str(fmu), "--output-interval", "0.001",
           "--stop-time", f"{n * h!r}", "--input-file", str(inputs), "--output-file", str(result),
           "--start-values", "reset_enabled", "true", "f_max", "30"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    got = _read_result_csv(result)
    # fmpy's communication points are k * interval, so its steps differ from 1 ms in the last bits
    times = [k * h for k in range(n + 1)]
    seq = [(case["v"][k], case["f_ve"][k], case["f_hc"][k], times[k + 1] - times[k]) for k in range(n)]
    expected = core_outputs({"reset_enabled": True, "f_max": 30.0}, seq)
    assert len(got) == n + 1
    assert [r["time"] for r in got] == times
    for k, e in enumerate(expected):
        assert got[k + 1] == {"time": times[k + 1], **{key: float(x) for key, x in e.items()}}, k


def test_fresh_process_needs_no_project_module(fmu):
    script = textwrap.dedent(f"""
        import sys
        from fmpy import read_model_description, extract
        from fmpy.fmi2 import FMU2Slave
        md = read_model_description({str(fmu)!r})
        vr = {{v.name: v.valueReference for v in md.modelVariables}}
        f = FMU2Slave(guid=md.guid, unzipDirectory=extract({str(fmu)!r}),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="i")
        f.instantiate(); f.setupExperiment(startTime=0.0); f.enterInitializationMode(); f.exitInitializationMode()
        f.setReal([vr["v"], vr["f_ve"], vr["f_hc"]], [0.2, 0.0, -1.0]); f.doStep(0.0, 0.001)
        print(f.getReal([vr["alpha"]])[0], "fmu_src" in sys.modules, sys.modules["_PassivityController_core"].__file__,
              sys.modules["_PassivityController_glue"].__file__)
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600, cwd="/")
    assert done.returncode == 0, done.stderr
    alpha, imported_project, core_file, glue_file = done.stdout.split()
    assert float(alpha) == 5.0  # -(0.2 * -1 * 1e-3) / (1e-3 * 0.2**2)
    assert imported_project == "False"
    assert Path(core_file).parent.name == "resources" and Path(glue_file).parent.name == "resources"


# --- reference result -----------------------------------------------------------------------

def _assert_rows_match_csv(rows: list[dict], path: Path) -> None:
    ref = read_csv(path)
    assert list(ref.dtype.names) == list(reference_results.reference_columns(NAME))
    assert len(ref) == len(rows)
    for col in ref.dtype.names:
        got = np.array([float(r[col]) for r in rows])
        scale = max(1.0, float(np.max(np.abs(ref[col]))))
        np.testing.assert_allclose(got, ref[col], rtol=1e-12, atol=1e-12 * scale, err_msg=col)


def test_regression_reference_csv_is_what_the_core_computes():
    """Regression (golden file): the core still computes the committed reference.csv (paired with
    the independent check test_reference_case_exercises_pc_clipping_and_reset)."""
    _assert_rows_match_csv(reference_results.controller_reference_rows(), REFERENCE_CSV)


def test_regression_fmu_reproduces_the_reference_csv(fmu, open_fmu):
    """Regression (golden file): the built FMU reproduces the committed reference.csv."""
    case = reference_results.controller_reference_case()
    inst = open_fmu(fmu)
    assert inst.initialize(case["parameters"]) == fmi2OK
    rows = [{"time": 0.0, **inst.get(OUTPUTS)}]
    for k, (v, f_ve, f_hc) in enumerate(zip(case["v"], case["f_ve"], case["f_hc"], strict=False)):
        inst.set({"v": v, "f_ve": f_ve, "f_hc": f_hc})
        assert inst.step(k * case["dt"], case["dt"]) == fmi2OK
        rows.append({"time": (k + 1) * case["dt"], **inst.get(OUTPUTS)})
    _assert_rows_match_csv(rows, REFERENCE_CSV)


def test_reference_case_exercises_pc_clipping_and_reset():
    """The reference case, computed here by the core (not read from the committed CSV), does what
    controller_reference_case says; and, independently of the core's own bookkeeping, the kit's
    oracle finds the port passive from v, f_ve, f_hc and f_out alone, with the limit withholding
    energy and the resets where the rule puts them. This is the independent check that the
    golden-file regression tests above are paired with."""
    case = reference_results.controller_reference_case()
    rows = reference_results.controller_reference_rows(case)[1:]  # rows[n]: after sample n
    params = core.PassivityParams(**case["parameters"]).validate()
    col = {k: np.array([float(r[k]) for r in rows]) for k in ("alpha", "E_obs", "E_undelivered", "f_out")}
    v, f_ve = np.array(case["v"]), np.array(case["f_ve"])
    assert np.any(col["alpha"][:30] > 0) and np.any(col["alpha"][30:130] > 0)  # the PC fires in both phases
    # the actuator limit eats PC force exactly where f_ve is beyond f_max with a debt to pay
    grew = np.flatnonzero(np.diff(np.concatenate(([0.0], col["E_undelivered"]))) > 0)
    assert list(grew) == [55, 56] and np.all(f_ve[grew] > params.f_max)
    # a debt while the device stands still (n = 57..59), not paid until it moves
    assert np.all(v[57:60] == 0.0) and np.all(col["E_obs"][57:60] < 0) and np.all(col["alpha"][57:60] == 0)
    fired = [n for n, r in enumerate(rows) if r["reset_active"]]
    assert fired[0] == 9 and any(n >= 130 for n in fired) and rows[-1]["reset_count"] == 2
    verdict = oracle.judge_port(v=case["v"], f_ve=case["f_ve"], f_hc=case["f_hc"], f_out=list(col["f_out"]),
                                dt=case["dt"], params=params,
                                reported={k: [r[k] for r in rows] for k in oracle.REPORTED})
    assert verdict.passed, verdict.message
    assert verdict.limited > 0 and verdict.resets == len(fired)


# --- the build ------------------------------------------------------------------------------

def test_up_to_date_fmus_are_not_rebuilt(built_fmus):
    out_dir = built_fmus[NAME].parent
    stamps = {n: p.stat().st_mtime_ns for n, p in built_fmus.items()}
    assert not any(build.is_stale(out_dir, n) for n in common.FMU_NAMES)
    assert project.build_fmus(out_dir) == built_fmus
    assert {n: p.stat().st_mtime_ns for n, p in built_fmus.items()} == stamps


def test_a_loops_build_names_its_fmus_and_keeps_up_to_date_ones(built_fmus):
    from tdpa.loop import CONTROLLER_FILES, PLANT_FILES

    out_dir = built_fmus[NAME].parent
    files = [*CONTROLLER_FILES.values(), *PLANT_FILES.values()]
    stamps = {f: (out_dir / f).stat().st_mtime_ns for f in files}
    assert project.build_loop_fmus(out_dir, files) == {f: out_dir / f for f in files}
    assert {f: (out_dir / f).stat().st_mtime_ns for f in files} == stamps
    with pytest.raises(ValueError, match=r"^no loop FMU named 'HapticLoop.fmu'; known: PassivityController.fmu"):
        project.build_loop_fmus(out_dir, ["HapticLoop.fmu"])


def test_stale_check_reads_the_stored_source_hash(built_fmus, tmp_path):
    assert build.is_stale(tmp_path, NAME)  # missing
    copy = tmp_path / f"{NAME}.fmu"
    with zipfile.ZipFile(built_fmus[NAME]) as zin, zipfile.ZipFile(copy, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(item, b"0" * 64 + b"\n" if item.filename == build.HASH_ENTRY else data)
    assert build.is_stale(tmp_path, NAME)
    with zipfile.ZipFile(built_fmus[NAME]) as zf:
        assert zf.read(build.HASH_ENTRY).decode().strip() == build.source_hash(NAME)


def test_rebuilding_in_one_process_leaves_imports_clean(tmp_path, open_fmu):
    path_before = list(sys.path)
    for _ in range(2):  # the pythonfmu build is the one that imports the adapter and its core
        built = build.build_pythonfmu(tmp_path, names=[NAME], force=True)
        assert validate_fmu(str(built[NAME])) == []
    assert sys.path == path_before
    for mod in (NAME, "_PassivityController_core", "_PassivityController_glue"):
        if mod in sys.modules:  # left by an FMU instance of this session, never by the build
            assert Path(sys.modules[mod].__file__).parent.name == "resources", mod
    inst = open_fmu(built[NAME])
    assert inst.initialize() == fmi2OK
    inst.set({"v": 0.2, "f_ve": 0.0, "f_hc": -1.0})
    assert inst.step(0.0, 0.001) == fmi2OK and inst.get(["alpha"]) == {"alpha": 5.0}


def test_the_glue_is_bundled_into_both_fmus_and_part_of_their_hash(built_fmus, tmp_path, monkeypatch):
    for name in common.FMU_NAMES:
        with zipfile.ZipFile(built_fmus[name]) as zf:
            assert zf.read("resources/tdpa_fmi_glue.py") == (SRC / "tdpa_fmi_glue.py").read_bytes(), name
    src = tmp_path / "fmu_src"
    shutil.copytree(SRC, src, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(build, "SRC_DIR", src)
    before = {name: build.source_hash(name) for name in common.FMU_NAMES}
    with open(src / "tdpa_fmi_glue.py", "a") as f:
        f.write("# a change to the glue\n")
    assert all(build.source_hash(name) != before[name] for name in common.FMU_NAMES)


@pytest.mark.parametrize("name", common.FMU_NAMES)
def test_pythonfmu_finds_the_adapter_class(name):
    """Older pythonfmu wrappers take the first match of this regex in the script's source as the
    model class, 0.7.0's the class deepest below Fmi2Slave in the re-executed source, and its
    builder the non-abstract Fmi2Slave subclass with the longest MRO: the glue's CheckedSlave
    (bound to the name Fmi2Slave, abstract) must compete in none of them."""
    source = (SRC / f"{name}.py").read_text()
    assert re.findall(r"^class (\w+)\(\s*Fmi2Slave\s*\)\s*:", source, re.MULTILINE) == [name]
    adapter = common.load_adapter(name)
    candidates = [c for _, c in inspect.getmembers(adapter, inspect.isclass)
                  if issubclass(c, pythonfmu.Fmi2Slave) and not inspect.isabstract(c)]
    assert [c.__name__ for c in candidates] == [name]
    assert inspect.isabstract(adapter.Fmi2Slave)


def test_readmes_are_generated_from_the_sources():
    assert (REPO / "models" / NAME / "readme.md").read_text() == readmes.controller_readme_text()
    assert (REPO / "models" / "ExcaliburWall" / "readme.md").read_text() == readmes.plant_readme_text()


def test_the_build_hash_covers_the_build_options_and_units(monkeypatch):
    """What shapes the FMU besides its sources is hashed: the build options, the units and the
    readme it carries as documentation/index.html."""
    before = build.source_hash(NAME)
    monkeypatch.setattr(build, "UNIT_DEFINITIONS", {**build.UNIT_DEFINITIONS, "W": {"kg": 1}})
    assert build.source_hash(NAME) != before
    monkeypatch.undo()
    monkeypatch.setattr(build, "_BUILD_OPTIONS", {**build._BUILD_OPTIONS, "canGetAndSetFMUstate": False})
    assert build.source_hash(NAME) != before
    monkeypatch.undo()
    monkeypatch.setattr(readmes, "controller_readme_text", lambda: "# PassivityController\n\nedited\n")
    assert build.source_hash(NAME) != before
    monkeypatch.undo()
    assert build.source_hash(NAME) == before
    assert all(f.__module__ in ("tdpa.build.fmus", "tdpa.build.model_structure") for f in build._FMU_SHAPING)


def test_parameter_ranges_are_declared_like_the_native_controllers(built_fmus):
    """Both controller FMUs declare the same min/max (the bounds the core's validate() checks);
    the plant declares its PARAMETER_SPECS bounds. pythonfmu writes none: tdpa build adds them."""
    ranges = build.parameter_ranges("PassivityController")
    assert ranges["eps"] == (0.0, None) and ranges["reset_order"] == (0, 1)

    def declared(path):
        return {v.name: (v.min, v.max) for v in read_model_description(str(path)).modelVariables
                if v.causality == "parameter" and v.type != "Boolean"}

    def as_text(bounds):
        lo, hi = bounds
        return (None if lo is None else repr(lo) if isinstance(lo, float) else str(lo),
                None if hi is None else repr(hi) if isinstance(hi, float) else str(hi))

    python_side = declared(built_fmus["PassivityController"])
    assert python_side == {name: as_text(b) for name, b in ranges.items()}
    native = built_fmus["PassivityController"].with_name("PassivityControllerNative.fmu")
    if native.exists():
        assert declared(native) == python_side
    plant = declared(built_fmus["ExcaliburWall"])
    assert plant["delay_samples"] == ("0", "1000") and plant["n_substeps"] == ("1", "1000")
    assert plant["k_wall"] == ("0.0", None) and plant["m_device"] == (repr(SMALLEST_POSITIVE), None)  # m_device > 0
    # each declared lower bound is the core's own: the bound is accepted, just below it refused
    for name, (lo, _hi) in build.parameter_ranges("ExcaliburWall").items():
        spec = plant_core.SPEC_BY_NAME[name]
        if lo is None or spec.strict_min:
            continue
        plant_core.validate_parameter(name, int(lo) if spec.kind == "Integer" else lo)
        below = lo - 1 if spec.kind == "Integer" else -1e-9 if lo == 0 else lo * (1 - 1e-9)
        with pytest.raises(plant_core.PlantParameterError):
            plant_core.validate_parameter(name, below)
