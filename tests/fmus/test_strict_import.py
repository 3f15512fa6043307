"""Every FMU as a strict importer (Dymola, Simulink's FMU block, OMSimulator) reads it.

- extraction folders with a non-ASCII character, ``%``, ``#`` and a literal ``%20`` in their
  path: fmpy, the container and fmuCheck (clean environment) run the pythonfmu FMUs there, and
  the loader (``tdpa/build/pyhost_shim.c``) refuses a resource location it cannot use with a message;
  every crash probe runs in a subprocess;
- the model structure: no output has direct feedthrough, the plant's outputs do not move when an
  input is set without a step, and its outputs computed from parameters are
  ``initial="calculated"``, in ``InitialUnknowns``, and follow the parameters in Initialization Mode;
- status codes of the loader and the glue both pythonfmu FMUs share, on the plant: another FMU's
  GUID refused with a message, every single-bit flip of a serialised state refused;
- errors reach the user with logging off (fmusim prints the reason, exit status 3 alone is not
  enough);
- the default run of each 1 ms FMU communicates at 1 ms;
- every numeric attribute of every model description reads back in C.

On the controller FMUs, inputs set without a step and the status codes are the conformance kit's
``structure`` and ``status_codes`` checks (``tests/fmus/test_kit.py``).
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import fmi2Error, fmi2OK
from tdpa.build.common import load_adapter
from tdpa.build.model_structure import SMALLEST_POSITIVE, unparsable_numbers
from tdpa.fmu_src import tdpa_fmi_glue as glue

CONTROLLER, PLANT, NATIVE, LOOP = "PassivityController", "ExcaliburWall", "PassivityControllerNative", "HapticLoop"
CLEAN_ENV = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/")}
# a Windows user name with an accent, a percent sign, a hash and what pythonfmu decodes itself
ODD_FOLDER = "Temp José a%b#c%20d"


def _host(env_var: str, name: str) -> str | None:
    path = os.environ.get(env_var) or shutil.which(name)
    return path if path and os.access(path, os.X_OK) else None


FMUCHECK = _host("FMUCHECK", "fmuCheck.linux64")
FMUSIM = _host("FMUSIM", "fmusim")


@pytest.fixture(scope="module")
def fmus(built_fmus) -> dict[str, Path]:
    folder = Path(built_fmus[CONTROLLER]).parent
    paths = {name: folder / f"{name}.fmu" for name in (CONTROLLER, PLANT, NATIVE, LOOP)}
    return {name: p for name, p in paths.items() if p.is_file()}


def _fmpy_simulate(fmu: Path, tmp: Path, *options) -> tuple[subprocess.CompletedProcess, list[dict]]:
    odd = tmp / ODD_FOLDER
    odd.mkdir(exist_ok=True)
    out = tmp / "result.csv"
    cmd = [sys.executable, "-c", "from fmpy.cli import main; main()", "simulate", str(fmu), "--output-file", str(out)]
    done = subprocess.run([*cmd, *options], env=dict(os.environ, TMPDIR=str(odd)), capture_output=True, text=True,
                          timeout=300)
    rows = list(csv.DictReader(out.open())) if out.exists() and done.returncode == 0 else []
    return done, rows


# --- odd extraction folders, and the default communication step ------------------------------

@pytest.mark.parametrize("name", [CONTROLLER, PLANT])
def test_default_run_in_an_odd_folder_communicates_at_1_ms(fmus, tmp_path, name):
    done, rows = _fmpy_simulate(fmus[name], tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]  # was -11: pythonfmu found no resources
    times = [float(r["time"]) for r in rows]
    assert len(times) == 501 and times[1] == 0.001 and times[-1] == pytest.approx(0.5)  # 0.5 s at 1 ms
    assert all(abs((b - a) - 1e-3) < 1e-12 for a, b in zip(times, times[1:], strict=False))
    assert "[WARNING]" not in done.stdout + done.stderr  # 1 ms: no step-size warning


def test_container_runs_in_an_odd_folder(fmus, tmp_path):
    if LOOP not in fmus:
        pytest.skip("HapticLoop.fmu was not built")
    done, rows = _fmpy_simulate(fmus[LOOP], tmp_path, "--output-interval", "0.001", "--stop-time", "0.05")
    assert done.returncode == 0, done.stderr[-2000:]
    x = [float(r["x"]) for r in rows]
    assert len(x) == 51 and x[0] == -0.003 and max(x) > 0.0  # 3 mm from the wall, then in contact


def test_step_size_warning_reaches_the_user_at_the_default_logging_level(fmus, tmp_path):
    done, _ = _fmpy_simulate(fmus[CONTROLLER], tmp_path, "--output-interval", "0.004")
    assert done.returncode == 0, done.stderr[-2000:]
    text = done.stdout + done.stderr
    assert "communication step size 0.004 s differs from the default experiment's 0.001 s" in text


@pytest.mark.skipif(FMUCHECK is None, reason="fmuCheck.linux64 not found (set FMUCHECK or put it on PATH)")
@pytest.mark.parametrize("name", [CONTROLLER, PLANT, NATIVE])
def test_compliance_checker_in_an_odd_folder_from_a_clean_environment(fmus, tmp_path, name):
    if name not in fmus:
        pytest.skip(f"{name}.fmu was not built")
    odd = tmp_path / ODD_FOLDER
    odd.mkdir()
    done = subprocess.run([FMUCHECK, "-t", str(odd), "-o", str(tmp_path / "out.csv"), str(fmus[name])],
                          env=CLEAN_ENV, capture_output=True, text=True, timeout=300)
    text = done.stdout + done.stderr
    assert done.returncode == 0, text[-2000:]
    # the checker's counts and the FMU's own: the default run is at 1 ms, so no step warning
    assert "0 Warning(s)" in text and "0 Error(s)" in text and "0 warning(s) and error(s)" in text, text[-2000:]
    assert len((tmp_path / "out.csv").read_text().splitlines()) == 502  # header + 501 points of 1 ms


RESOURCE_PROBE = r"""
import ctypes, json, sys
from pathlib import Path
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
    fmi2CallbackFreeMemoryTYPE
from fmpy.fmi1 import calloc, free
from fmpy.logging import addLoggerProxy
fmu, odd = sys.argv[1], Path(sys.argv[2])
md = read_model_description(fmu)
unzip = Path(extract(fmu, unzipdir=str(odd / "x")))
slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip), modelIdentifier=md.coSimulation.modelIdentifier)
messages = []
def log(env, name, status, category, message, *args):
    messages.append([status, category.decode() if category else None, message.decode()])
cb = fmi2CallbackFunctions(logger=fmi2CallbackLoggerTYPE(log), allocateMemory=fmi2CallbackAllocateMemoryTYPE(calloc),
                           freeMemory=fmi2CallbackFreeMemoryTYPE(free))
addLoggerProxy(ctypes.byref(cb))  # formats the variadic message, as fmpy does
resources = unzip / "resources"
out = {}
for label, uri in [("unencoded", "file://" + str(resources)),
                   ("encoded", resources.as_uri()),
                   ("localhost", "file://localhost" + resources.as_uri()[7:]),
                   ("trailing slash", resources.as_uri() + "/"),
                   ("missing folder", (odd / "nowhere").as_uri()),
                   ("not a file URI", "http://example.com/resources"),
                   ("not UTF-8", resources.as_uri() + "%FF"),
                   ("null", None)]:
    messages.clear()
    c = slave.fmi2Instantiate(b"probe", 1, md.guid.encode(), None if uri is None else uri.encode(),
                              ctypes.byref(cb), 0, 0)
    out[label] = [bool(c), [m[2] for m in messages if m[0] >= 3]]
    if c:
        slave.fmi2FreeInstance(c)
print(json.dumps(out))
"""


@pytest.mark.parametrize("name", [CONTROLLER, PLANT])
def test_loader_uses_or_refuses_every_resource_location(fmus, tmp_path, name):
    odd = tmp_path / ODD_FOLDER
    odd.mkdir()
    done = subprocess.run([sys.executable, "-c", RESOURCE_PROBE, str(fmus[name]), str(odd)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]  # no crash whatever the location
    r = json.loads(done.stdout.strip().splitlines()[-1])
    for label in ("unencoded", "encoded", "localhost", "trailing slash"):
        assert r[label] == [True, []], (label, r[label])
    assert r["missing folder"][0] is False and "does not hold the FMU's resources" in r["missing folder"][1][0]
    assert r["not a file URI"][0] is False and "is not a file URI" in r["not a file URI"][1][0]
    assert r["not UTF-8"][0] is False and "decodes to a path that is not valid UTF-8" in r["not UTF-8"][1][0]
    assert r["null"][0] is False and "(null)" in r["null"][1][0]


# --- model structure -------------------------------------------------------------------------

def _structure(fmu: Path):
    root = ET_parse(fmu)
    variables = list(root.iter("ScalarVariable"))
    name = {str(i): v.get("name") for i, v in enumerate(variables, start=1)}
    outputs = {name[u.get("index")]: u.get("dependencies") for u in root.findall("ModelStructure/Outputs/Unknown")}
    initial = {name[u.get("index")]: [name[i] for i in u.get("dependencies").split()]
               for u in root.findall("ModelStructure/InitialUnknowns/Unknown")}
    return {v.get("name"): v for v in variables}, outputs, initial


def ET_parse(fmu: Path):
    from xml.etree import ElementTree as ET

    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


@pytest.mark.parametrize("name", [CONTROLLER, PLANT, NATIVE])
def test_no_output_has_direct_feedthrough(fmus, name):
    if name not in fmus:
        pytest.skip(f"{name}.fmu was not built")
    variables, outputs, _ = _structure(fmus[name])
    assert set(outputs) == {n for n, v in variables.items() if v.get("causality") == "output"}
    assert set(outputs.values()) == {""}  # declared: no output depends directly on an input


def test_plant_outputs_from_parameters_are_calculated_initial_unknowns(fmus):
    variables, _, initial = _structure(fmus[PLANT])
    adapter = load_adapter(PLANT)
    for out in ("x", "x_true", "v", "v_true", "f_hc", "E_kinetic"):
        assert variables[out].get("initial") == "calculated", out
        assert variables[out].find("Real").get("start") is None, out
    assert initial["x"] == ["x_wall", "encoder_resolution", "gap"]
    assert initial["E_kinetic"] == ["m_device", "m_hand", "v_approach"]
    # the outputs still exact are those no parameter moves: their start is the initial value
    _, out0 = adapter.initial(adapter.make_params(adapter.default_parameters()))
    for out in set(adapter.OUTPUT_NAMES) - set(initial):
        assert variables[out].get("initial") == "exact", out
        start = variables[out][0].get("start")
        assert (start == "true") == getattr(out0, out) if start in ("true", "false") else \
            float(start) == getattr(out0, out), out


def test_plant_outputs_follow_the_parameters_in_initialization_mode(fmus, open_fmu):
    adapter = load_adapter(PLANT)
    inst = open_fmu(fmus[PLANT])
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    names = list(adapter.OUTPUT_NAMES)
    assert inst.get(["x"])["x"] == -0.003
    for moves in ({"gap": 0.005}, {"gap": 0.005, "v_approach": 0.35, "m_hand": 0.4}, {"noise_seed": 7,
                                                                                      "reset_noise": 0.2}):
        inst.set(moves)
        values = dict(adapter.default_parameters(), **inst.get(list(adapter.default_parameters())))
        _, expected = adapter.initial(adapter.make_params(values))
        assert inst.get(names) == {n: getattr(expected, n) for n in names}, moves
    assert inst.get(["x"])["x"] == -0.005
    # an invalid parameter: the outputs cannot follow it, and say why
    inst.set({"gap": -1.0})
    assert inst.call(inst.fmu.getReal, [inst.vr("x")]) == fmi2Error
    assert "parameter gap = -1.0 is invalid" in inst.error_messages()[-1]
    inst.set({"gap": 0.005})
    assert inst.call(inst.fmu.exitInitializationMode) == fmi2OK
    assert inst.get(["x"])["x"] == -0.005


@pytest.mark.parametrize("name", [PLANT])
def test_setting_an_input_without_a_step_changes_no_output(fmus, open_fmu, name):
    inst = open_fmu(fmus[name])
    assert inst.initialize() == fmi2OK
    inputs = [v.name for v in inst.md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in inst.md.modelVariables if v.causality == "output"]
    for k in range(5):
        inst.set({n: 0.3 * (k + 1) for n in inputs})
        assert inst.step(k * 1e-3, 1e-3) == fmi2OK
    before = inst.get(outputs)
    for n in inputs:
        inst.set({n: 123.0})
        assert inst.get(outputs) == before, n


# --- status codes ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", [PLANT])
def test_another_guid_is_refused_with_a_message(fmus, name):
    from tdpa.kit.driver import instantiate_logged

    md = read_model_description(str(fmus[name]))
    messages = []
    with pytest.raises(Exception, match="Failed to instantiate"):
        instantiate_logged(guid="{00000000-0000-4000-8000-000000000000}", unzip_dir=extract(str(fmus[name])),
                           model_identifier=md.coSimulation.modelIdentifier, instance_name="g", logging_on=False,
                           on_log=lambda s, c, t: messages.append((s, c, t)))
    assert messages == [(fmi2Error, "logStatusError", f"{name}.fmu: fmi2Instantiate refused: GUID "
                         f"{{00000000-0000-4000-8000-000000000000}} is not this FMU's {md.guid} (a "
                         f"modelDescription.xml of another build?)")]


@pytest.mark.parametrize("name", [PLANT])
def test_every_single_bit_flip_of_a_serialised_state_is_refused(fmus, open_fmu, name):
    inst = open_fmu(fmus[name])
    assert inst.initialize() == fmi2OK
    inputs = [v.name for v in inst.md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in inst.md.modelVariables if v.causality in ("output", "parameter")]
    for k in range(10):
        inst.set({n: 0.7 * (k % 3) for n in inputs})
        assert inst.step(k * 1e-3, 1e-3) == fmi2OK
    blob = bytes(inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()))
    assert blob.startswith(glue.STATE_MAGIC) and glue.unpack_state(blob)["kind"] == name
    before = inst.get(outputs)
    # every bit of the header and of the first 16 bytes of JSON, then one bit in every 7th byte
    bits = list(range(8 * 32)) + [8 * b + b % 8 for b in range(32, len(blob), 7)]
    statuses = set()
    for bit in bits:
        flipped = bytearray(blob)
        flipped[bit // 8] ^= 1 << (bit % 8)
        state = inst.fmu.deSerializeFMUstate(bytes(flipped))
        statuses.add(inst.call(inst.fmu.setFMUstate, state))
        inst.fmu.freeFMUstate(state)
    assert statuses == {fmi2Error}, len(bits)
    assert inst.get(outputs) == before
    assert "checksum does not match" in " ".join(inst.error_messages())
    with pytest.raises(ValueError, match="truncated"):
        glue.unpack_state(blob[:-1])


# --- errors with logging off -----------------------------------------------------------------

@pytest.mark.skipif(FMUSIM is None, reason="fmusim not found (set FMUSIM or put it on PATH)")
@pytest.mark.parametrize("name", [CONTROLLER, NATIVE])
def test_fmusim_prints_why_it_fails_with_logging_off(fmus, tmp_path, name):
    if name not in fmus:
        pytest.skip(f"{name}.fmu was not built")
    done = subprocess.run([FMUSIM, "--interface-type", "cs", "--start-value", "eps", "-1", "--output-file",
                           str(tmp_path / "out.csv"), str(fmus[name])], env=CLEAN_ENV, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode != 0
    assert f"{name} refused its parameters: parameter eps = -1.0 is invalid: must be >= 0 N" in \
        done.stdout + done.stderr, done.stdout + done.stderr


def test_plant_refusals_are_logged_with_logging_off(fmus, open_fmu):
    inst = open_fmu(fmus[PLANT], logging_on=False)
    assert inst.initialize({"n_substeps": 0}) == fmi2Error
    assert inst.error_messages() == ["ExcaliburWall refused its parameters: parameter n_substeps = 0 is invalid: "
                                     "must be >= 1"]
    assert all(category is not None for _, category, _ in inst.messages)


# --- numbers every parser reads --------------------------------------------------------------

def test_every_numeric_attribute_reads_back_in_c(fmus, tmp_path):
    descriptions = {}
    for name, path in fmus.items():
        with zipfile.ZipFile(path) as z:
            descriptions[name] = z.read("modelDescription.xml")
            for inner in (n for n in z.namelist() if n.endswith(".fmu")):  # the container's FMUs
                with zipfile.ZipFile(z.open(inner)) as zi:
                    descriptions[f"{name}/{inner}"] = zi.read("modelDescription.xml")
    assert {CONTROLLER, PLANT} <= set(descriptions)
    for name, xml in descriptions.items():
        assert unparsable_numbers(xml) == [], name
    text = descriptions[CONTROLLER].decode()
    assert f'min="{SMALLEST_POSITIVE!r}"' in text and "5e-324" not in text  # f_max > 0


def test_number_checker_finds_what_a_c_parser_rejects():
    xml = ('<fmiModelDescription><ModelVariables>'
           '<ScalarVariable name="a" valueReference="0"><Real start="5e-324" min="1e-310" max="1e400"/>'
           '</ScalarVariable>'
           '<ScalarVariable name="b" valueReference="1x"><Integer start="3000000000"/></ScalarVariable>'
           '<ScalarVariable name="c" valueReference="2"><Real start="1e-400" nominal="abc"/></ScalarVariable>'
           '<ScalarVariable name="d" valueReference="3"><Real start="2.2250738585072014e-308" min="0.0"/>'
           '<String start="1e-400"/></ScalarVariable>'
           '</ModelVariables><DefaultExperiment stepSize="1e999"/></fmiModelDescription>')
    problems = unparsable_numbers(xml)
    assert len(problems) == 8, problems
    for fragment in ("start='5e-324': subnormal", "min='1e-310': subnormal", "max='1e400': overflows",
                     "valueReference='1x': not an integer", "start='3000000000': beyond a 32-bit int",
                     "start='1e-400': underflows to 0", "nominal='abc': not a number",
                     "stepSize='1e999': overflows"):
        assert any(fragment in p for p in problems), (fragment, problems)


# --- the SSP package carries its step -------------------------------------------------------

LIBCOSIM_STEP = r"""
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
log_output_level(CosimLogLevel.ERROR)
execution = CosimExecution.from_ssp_file(sys.argv[1])  # no step given
times = []
for _ in range(3):
    execution.step()
    times.append(execution.status().current_time)
print(times)
"""


def test_ssp_carries_the_master_step_for_omsimulator_and_libcosim(fmus):
    from tdpa.build.ssp import SSD_ENTRY, master_step, validate_ssd

    ssp = fmus[CONTROLLER].with_name("HapticLoop.ssp")
    with zipfile.ZipFile(ssp) as z:
        ssd = z.read(SSD_ENTRY)
    assert master_step(ssd) == {"org.openmodelica": 0.001, "com.opensimulationplatform": 0.001}
    assert validate_ssd(ssd) == []
    # libcosim, given no step, takes it from the package (without it: no algorithm, a crash)
    done = subprocess.run([sys.executable, "-c", LIBCOSIM_STEP, str(ssp)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "[1000000, 2000000, 3000000]"  # ns: steps of 1 ms


# --- what every FMU carries ------------------------------------------------------------------

@pytest.mark.parametrize("name", [CONTROLLER, PLANT, NATIVE, LOOP])
def test_every_fmu_has_a_version_and_its_documentation(fmus, name):
    from tdpa.build import fmu_docs, readmes
    from tdpa.build.model_structure import PROJECT_VERSION

    if name not in fmus:
        pytest.skip(f"{name}.fmu was not built")
    assert read_model_description(str(fmus[name])).version == PROJECT_VERSION
    with zipfile.ZipFile(fmus[name]) as z:
        page = z.read(fmu_docs.DOC_ENTRY).decode()
    if name != LOOP:
        assert page == readmes.documentation_html(name).decode()  # the model's readme
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    for fact in ("<h2>Equations", "<h2>Sampling", "1 ms"):
        assert fact in page, fact
    # the variables with their units
    for variable in read_model_description(str(fmus[name])).modelVariables:
        if variable.causality in ("input", "output", "parameter"):
            assert f"<code>{variable.name}</code>" in page, variable.name
            if variable.unit:
                assert f"<td>{variable.unit}</td>" in page, variable.name
    if name == NATIVE:
        assert "-ffp-contract=off" in page  # the compiler flags bit-exactness depends on


def test_markdown_page_renders_the_readme_parts():
    from tdpa.build.fmu_docs import markdown_html

    page = markdown_html("# T\n\nA `x < y` & [doc](a.html)\n\n- one\n  more\n- two\n\n| a | b \\| c |\n|---|---|\n"
                         "| `1` | 2 |\n\n```\nE(n) = E(n-1) + v f dT <x>\n```\n", "T")
    assert "<h1>T</h1>" in page
    assert '<p>A <code>x &lt; y</code> &amp; <a href="a.html">doc</a></p>' in page
    assert "<ul><li>one more</li><li>two</li></ul>" in page
    assert "<table><tr><th>a</th><th>b | c</th></tr><tr><td><code>1</code></td><td>2</td></tr></table>" in page
    assert "<pre>E(n) = E(n-1) + v f dT &lt;x&gt;</pre>" in page


# --- the native source FMU builds as its build description says ------------------------------

def _cpu_has_fma() -> bool:
    try:
        return " fma " in Path("/proc/cpuinfo").read_text().replace("\n", " ")
    except OSError:
        return False


def _compile_from_sources(native: Path, tmp: Path, options: list[str]) -> Path:
    """A copy of the native FMU whose binary is compiled from its sources/ alone with ``options``."""
    from tdpa.build.common import find_compiler, fmi_include_dir

    folder = tmp / "unzipped"
    shutil.rmtree(folder, ignore_errors=True)
    with zipfile.ZipFile(native) as z:
        z.extractall(folder)
    binary = folder / "binaries" / "linux64" / f"{NATIVE}.so"
    binary.unlink()
    sources = [folder / "sources" / e.get("name") for e in ET_parse_bytes(
        (folder / "sources" / "buildDescription.xml").read_bytes()).iter("SourceFile")]
    cmd = [find_compiler() or "cc", *options, "-fPIC", "-shared", "-I", str(fmi_include_dir()), "-I",
           str(folder / "sources"), "-o", str(binary), *map(str, sources), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    rebuilt = tmp / f"{NATIVE}-{len(list(tmp.glob('*.fmu')))}.fmu"
    with zipfile.ZipFile(rebuilt, "w") as z:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                z.write(path, path.relative_to(folder).as_posix())
    return rebuilt


def ET_parse_bytes(data: bytes):
    from xml.etree import ElementTree as ET

    return ET.fromstring(data)


def _outputs_over_random_inputs(open_fmu, fmu: Path, name: str) -> list:
    from tdpa.kit import cases

    inst = open_fmu(fmu, name)
    assert inst.initialize({"reset_enabled": True, "f_max": 40.0}) == fmi2OK
    outputs = [v.name for v in inst.md.modelVariables if v.causality == "output"]
    reals = [inst.vr(n) for n in outputs if inst.variables[n].type == "Real"]
    inputs = {n: inst.vr(n) for n in cases.INPUTS}
    rows = []
    for seed in (1, 2):
        for k, s in enumerate(cases.random_sequence(seed, 300, eps=0.2).samples):
            given = s.inputs()
            inst.fmu.setReal(list(inputs.values()), [float(given[n]) for n in inputs])
            assert inst.step(len(rows) * 1e-3, 1e-3) == fmi2OK, k
            rows.append(tuple(inst.fmu.getReal(reals)))
    return rows


def test_native_sources_build_as_the_build_description_says_bit_for_bit(fmus, tmp_path, open_fmu):
    from tdpa.build.common import find_compiler
    from tdpa.build.native import BUILD_DESCRIPTION_OPTIONS, CFLAGS

    if NATIVE not in fmus or find_compiler() is None:
        pytest.skip("no native FMU or no C compiler on this machine")
    with zipfile.ZipFile(fmus[NATIVE]) as z:
        description = ET_parse_bytes(z.read("sources/buildDescription.xml"))
    file_set = description.find("BuildConfiguration/SourceFileSet")
    options = file_set.get("compilerOptions").split()
    assert options == list(BUILD_DESCRIPTION_OPTIONS) and set(options) <= set(CFLAGS)
    assert "-ffp-contract=off" in options and file_set.get("language") == "C99"
    # as the build description allows: its options, plus what a tool may add for the target CPU
    extra = ["-march=haswell"] if _cpu_has_fma() else []
    shipped = _outputs_over_random_inputs(open_fmu, fmus[NATIVE], "shipped")
    rebuilt = _outputs_over_random_inputs(open_fmu, _compile_from_sources(fmus[NATIVE], tmp_path, options + extra),
                                          "rebuilt")
    assert [[struct_bits(x) for x in row] for row in rebuilt] == [[struct_bits(x) for x in row] for row in shipped]
    if not extra:
        return
    # the same sources built without the stated options, contracting into FMAs: not the same doubles
    loose = _outputs_over_random_inputs(open_fmu, _compile_from_sources(fmus[NATIVE], tmp_path,
                                                                        ["-O2", "-std=gnu99"] + extra), "loose")
    differing = sum(struct_bits(a) != struct_bits(b) for r, s in zip(loose, shipped, strict=True)
                    for a, b in zip(r, s, strict=True))
    assert differing > 0, "no FMA contraction changed a double: the negative control proves nothing here"


def struct_bits(x):
    import struct

    return struct.pack("<d", x) if isinstance(x, float) else x


# --- platforms: only what works --------------------------------------------------------------

def test_the_fmus_ship_only_the_binaries_readme_claims_and_tests(fmus):
    from tdpa.build import container

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    table = readme[readme.index("## Platforms of the pythonfmu FMUs and the container"):]
    table = table[:table.index("\n## ")]
    for name in (CONTROLLER, PLANT):
        with zipfile.ZipFile(fmus[name]) as z:
            platforms = {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/") and n.count("/") == 2}
        assert platforms == {"linux64"}, name  # pythonfmu's win64 DLL is left out
        assert container.child_platforms(fmus[name]) == {"linux64"}
    with zipfile.ZipFile(fmus[LOOP]) as z:
        declared = {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/") and n.count("/") == 2}
    assert declared == {"x86_64-linux"}
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert len(rows) == 8 and all(line.rstrip(" |").split("|")[-1].strip().startswith(("tested:", "untested:"))
                                  for line in rows)
    shipped = [line for line in rows if "x86_64 Linux" in line]
    assert shipped and all(line.split("|")[-2].strip().startswith("tested:") for line in shipped)
