"""The conformance kit (tdpa.kit, ``tdpa check``, ``pytest --tdpa-fmu``) judged on FMUs whose
faults are known.

Each mutant is the real PassivityController FMU built (``tdpa.build.fmus``) from a copy of
``fmu_src/`` with one deliberate fault in its source text, into ``tmp_path``; the kit must fail
it and name the check that sees the fault. The real controller FMUs must pass every check.
The kit runs every FMU-loading check in a process of its own, so no FMU is loaded here.
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from tdpa.build import fmus as build
from tdpa.fmu_src import tdpa_passivity_core as core
from tdpa.kit import CHECK_NAMES, Options, cases, format_report, run_kit
from tdpa.kit.runner import parse_configs, parse_map

NAME = "PassivityController"
REPO = Path(__file__).resolve().parents[2]
CORE = "tdpa_passivity_core.py"
ADAPTER = f"{NAME}.py"
GLUE = "tdpa_fmi_glue.py"
SOURCES = tuple(build._source_files(NAME))  # the real ones, taken before any test redirects build.SRC_DIR

# name: (edits (file, old text, new text), the check that must fail, what the fault is)
MUTANTS = {
    "credit_missing": (
        [(CORE, "E = E + v * f2 * dt + state.D_prev", "E = E + v * f2 * dt")],
        "numbers", "the PC credit of the previous sample missing from the PO update"),
    "reset_late": (
        [(CORE, "quiet_time >= params.tau - 0.5 * dt", "quiet_time >= params.tau + 0.5 * dt")],
        "numbers", "the reset firing one sample late"),
    "reset_le_eps": (
        [(CORE, "quiet = abs(f_r + f_reset_noise) < params.eps", "quiet = abs(f_r + f_reset_noise) <= params.eps")],
        "numbers", "the reset testing |f_ve| <= eps instead of < eps"),
    "pc_sign_flipped": (
        [(CORE, "f_out = _clip(f2 + a * v, params.f_max)", "f_out = _clip(f2 - a * v, params.f_max)")],
        "passivity", "the sign of the PC force flipped"),
    "state_not_restored": (
        [[(ADAPTER, "self._state = _core.PassivityState.from_dict(saved)", "saved = None  # mutant: not restored"),
          (GLUE, "self._params, self._state, self._time = params, core_state, time",
           "self._params, self._time = params, time  # mutant: the core's state not restored")]],
        "state", "the core's state not restored by fmi2SetFMUstate"),
    "state_parameters_not_restored": (
        [(GLUE, "self._params, self._state, self._time = params, core_state, time",
          "self._state, self._time = core_state, time  # mutant: the parameters not restored")],
        "state", "fmi2SetFMUstate restoring the variables and the core's state but not the parameters"),
    "nan_accepted": (
        [(CORE, "    if not math.isfinite(x):\n        raise PassivityInputError(name, value)\n",
          "    if False:  # mutant: non-finite inputs pass\n        raise PassivityInputError(name, value)\n"),
         (CORE, "        if not math.isfinite(value):\n            raise PassivityInputError(name, value, \"would",
          "        if False:  # mutant\n            raise PassivityInputError(name, value, \"would")],
        "bad_input", "NaN (and inf) inputs accepted"),
    "parameter_error_not_refused": (
        [(CORE, "        for s in PARAMETER_SPECS:\n            s.check(getattr(self, s.name))",
          "        return self  # mutant: nothing is refused\n"
          "        for s in PARAMETER_SPECS:\n            s.check(getattr(self, s.name))")],
        "bad_parameters", "invalid parameters not refused"),
    # beyond the list: faults only one check can see
    "reset_counts_samples": (
        [(CORE, "quiet_time = state.quiet_time + dt if quiet else 0.0",
          "quiet_time = state.quiet_time + 1e-3 if quiet else 0.0")],
        "step_sizes", "the reset counting samples of 1 ms whatever the step"),
    "no_call_sequence_checks": (
        [[(GLUE, "    def _may_step(self, current_time) -> bool:\n",
           "    def _may_step(self, current_time) -> bool:\n        return True  # mutant\n"),
          (GLUE, 'if self._fmi_state != "step":', "if False:  # mutant")]],
        "lifecycle", "fmi2DoStep allowed before initialisation and after fmi2Terminate"),
    "crash_on_nan": (
        [(CORE, "def _finite(name: str, value) -> float:\n",
          "def _finite(name: str, value) -> float:\n"
          "    if value != value:  # mutant: a NaN input kills the process\n"
          "        import ctypes\n        ctypes.string_at(0)\n")],
        "bad_input", "a segmentation fault on a NaN input"),
}


# every check that fails on each mutant: the named one, and others only where the fault is
# theirs too (a reset-rule fault changes the reset timing the step_sizes check follows; a
# flipped PC force changes the numbers; a wrong PO or reset makes the reported E_obs and
# reset_active disagree with the port's signals and the rule, which the passivity check compares)
ALSO_FAILS = {"credit_missing": {"passivity"}, "reset_late": {"step_sizes", "passivity"},
              "reset_le_eps": {"step_sizes", "passivity"}, "pc_sign_flipped": {"numbers"},
              # the strict-importer checks refuse an invalid parameter and step out of sequence too
              "parameter_error_not_refused": {"status_codes", "logging_off"},
              "no_call_sequence_checks": {"status_codes"}}


def build_mutant(tmp_path: Path, monkeypatch, edits) -> Path:
    """The controller FMU built from a copy of fmu_src/ with ``edits`` applied, into tmp_path.

    An edit is ``(file, old, new)`` or a list of such alternatives (the sources the FMI glue is
    written in have changed over time): the first whose ``old`` text occurs exactly once is
    applied; a ``None`` alternative lets the edit apply to nothing.
    """
    src = tmp_path / "fmu_src"
    src.mkdir()
    for path in SOURCES:
        shutil.copy(path, src / path.name)
    for edit in edits:
        options = [edit] if isinstance(edit, tuple) else edit
        for option in options:
            if option is None:
                break
            file_name, old, new = option
            text = (src / file_name).read_text()
            if text.count(old) == 1:
                (src / file_name).write_text(text.replace(old, new))
                break
        else:
            raise AssertionError(f"the mutation no longer applies to fmu_src/: {options!r}")
    monkeypatch.setattr(build, "SRC_DIR", src)
    dest = tmp_path / f"{NAME}.fmu"
    build._build_one(NAME, dest)
    return dest


# --- the real controllers pass ---------------------------------------------------------------

def readme_report(first_line: str) -> list[str]:
    """The lines of README's example report that begins with ``first_line``."""
    text = (REPO / "README.md").read_text()
    start = text.index("```text\n" + first_line + "\n") + len("```text\n")
    return text[start:text.index("```", start)].rstrip("\n").splitlines()


def assert_is_readme_report(report, first_line: str) -> None:
    """README's example is this run's report, line for line (the header names another path;
    the duration in the summary line is the machine's)."""
    readme, got = readme_report(first_line), format_report(report).splitlines()
    hint = "README's example report is not this run's; the run printed:\n" + "\n".join([first_line] + got[1:])
    assert readme[1:-1] == got[1:-1], hint
    assert readme[-1].rsplit(" in ", 1)[0] == got[-1].rsplit(" in ", 1)[0], hint


def _native_fmu(built_fmus, name: str = "PassivityControllerNative") -> Path | None:
    # tdpa build writes it next to the pythonfmu FMUs when a C compiler is there
    path = Path(built_fmus[NAME]).with_name(f"{name}.fmu")
    return path if path.is_file() else None


@pytest.mark.parametrize("which", ["pythonfmu", "native", "fmi3"])
def test_real_controller_passes_every_check(built_fmus, which):
    if which == "pythonfmu":
        fmu = built_fmus[NAME]
    else:
        name = {"native": "PassivityControllerNative", "fmi3": "PassivityControllerFMI3"}[which]
        fmu = _native_fmu(built_fmus, name)
        if fmu is None:
            pytest.skip(f"models/{name}.fmu is not built (it needs a C compiler)")
    # the native controllers (FMI 2.0 and 3.0) claim the time rule too; the pythonfmu one is
    # judged as README's example shows
    report = run_kit(fmu, options=Options(configs=("auto", "time")) if which != "pythonfmu" else None)
    assert report.passed, "\n".join(f"{r.check}: {r.status}: {r.summary}" for r in report.results)
    assert [r.check for r in report.results] == list(CHECK_NAMES)
    assert all(r.status == "pass" for r in report.results), [(r.check, r.summary) for r in report.results]
    # every configuration group the core has was covered (both FMUs have all the variables)
    assert report.configs == [c.name for c in cases.CONFIGS]
    if which == "pythonfmu":
        assert_is_readme_report(report, "tdpa check models/PassivityController.fmu")


def test_pythonfmu_controller_also_keeps_the_time_rule(built_fmus):
    # both real controllers check currentCommunicationPoint against their own time (the opt-in
    # time group adds its probe to the lifecycle check only)
    report = run_kit(built_fmus[NAME], options=Options(configs=("auto", "time")), checks=["lifecycle"])
    r = report.result("lifecycle")
    assert r.status == "pass", r.summary
    assert any("currentCommunicationPoint = own time + 0.5 s: fmi2" in d for d in r.details), r.details


# --- each mutant fails, naming the check -----------------------------------------------------

# faults outside the PO/PC equations: the FMI glue, the adapter, the input and parameter checks
OUTSIDE_THE_EQUATIONS = {"state_not_restored", "state_parameters_not_restored", "nan_accepted",
                         "parameter_error_not_refused", "no_call_sequence_checks", "crash_on_nan"}
# the kit's costliest checks, which judge the outputs over valid samples only
NUMERIC_CHECKS = {"numbers", "passivity"}


@pytest.mark.parametrize("mutant", list(MUTANTS))
def test_kit_fails_the_mutant_naming_the_check(tmp_path, monkeypatch, mutant):
    """Every check runs on a mutant of the equations; on a fault outside them, every check but the
    numeric ones (which drive valid samples through the same equations, and pass on the real
    FMUs above), so the fault is named by its check and by no other."""
    edits, check, fault = MUTANTS[mutant]
    fmu = build_mutant(tmp_path, monkeypatch, edits)
    outside = mutant in OUTSIDE_THE_EQUATIONS
    report = run_kit(fmu, checks=[c for c in CHECK_NAMES if not (outside and c in NUMERIC_CHECKS)])
    failed = report.failed()
    assert check in failed, f"{fault}: the kit failed {failed}, not {check}"
    assert set(failed) == {check} | ALSO_FAILS.get(mutant, set()), [(c, report.result(c).summary) for c in failed]
    assert report.result("model_description").status == "pass"
    r = report.result(check)
    assert r.summary and "\n" not in r.summary
    if mutant == "crash_on_nan":  # a failure of that check only, naming the signal and the probe
        assert "crashed (SIGSEGV)" in r.summary and "bad_input: v = nan" in r.summary, r.summary


def test_mutant_reports_the_first_failing_sample(tmp_path, monkeypatch):
    # the reset one sample late: the first difference is the sample where the real rule fires
    fmu = build_mutant(tmp_path, monkeypatch, MUTANTS["reset_late"][0])
    report = run_kit(fmu, checks=["numbers", "step_sizes"])
    assert_is_readme_report(report, "tdpa check PassivityController-reset_late.fmu")
    r = report.result("numbers")
    m = r.mismatch
    assert r.status == "fail" and m["config"].startswith("reset ")
    cfg = next(c for c in cases.CONFIGS if m["config"].startswith(c.name + " "))
    assert "reset_active" in m["differs"] or "E_obs" in m["differs"]
    assert m["expected"]["reset_active"] is True and m["actual"]["reset_active"] is False
    # the same inputs through the core alone: the sample is the first of the run where it fires
    seq = next(s for s in (cases.random_sequence(1000 + 17 * i + k, 300, eps=cfg.params().eps, noise=cfg.noise)
                           for i, c in enumerate(cases.CONFIGS) if c is cfg for k in range(2))
               if s.name == m["sequence"])
    expected = cases.core_run(cfg.params(), seq.samples)
    n = m["sample"]
    assert [o["reset_active"] for o in expected[:n + 1]].index(True) == n
    assert m["inputs"] == seq.samples[n].inputs() | {"dT": seq.samples[n].dt}


def test_time_rule_is_checked_when_asked(tmp_path, monkeypatch):
    # the opt-in time probe: an FMU that accepts any currentCommunicationPoint fails it, one
    # that refuses a wrong time passes, and must then continue exactly
    added_check = (ADAPTER, "    def do_step(self, current_time, step_size):\n",
                   "    def do_step(self, current_time, step_size):\n"
                   "        if abs(current_time - getattr(self, '_kit_t', 0.0)) > 1e-9 * max(1.0, abs(current_time)):\n"
                   "            return self._discard(f'time {current_time!r} is not {self._kit_t!r}')\n"
                   "        if self._fmi_state == 'step':\n"
                   "            self._kit_t = current_time + step_size\n")
    removed_check = (GLUE, "if time_mismatch(self._time, current_time):", "if False:  # mutant")
    # the glue checks the time itself (tdpa_fmi_glue's time_mismatch), or the adapter gets a check
    checked = [[(GLUE, "if time_mismatch(self._time, current_time):", "if time_mismatch(self._time, current_time):"),
                added_check]]
    unchecked = [[removed_check, None]]  # a glue without a time check needs no edit
    options = Options(configs=("auto", "time"))
    (tmp_path / "good").mkdir()
    good = build_mutant(tmp_path / "good", monkeypatch, checked)
    r = run_kit(good, options=options, checks=["lifecycle"]).result("lifecycle")
    assert r.status == "pass", r.summary
    assert any("currentCommunicationPoint = own time + 0.5 s: fmi2" in d for d in r.details)
    (tmp_path / "bad").mkdir()
    bad = build_mutant(tmp_path / "bad", monkeypatch, unchecked)
    r = run_kit(bad, options=options, checks=["lifecycle"]).result("lifecycle")
    assert r.status == "fail"
    assert r.mismatch["accepted"] == ["fmi2DoStep at currentCommunicationPoint = own time + 0.5 s: fmi2OK"]
    # without the opt-in the same FMU passes: the kit asks for the time rule only when told
    assert run_kit(bad, checks=["lifecycle"]).result("lifecycle").status == "pass"


# --- name mapping and configuration groups ---------------------------------------------------

RENAMED = {"v": "velocity", "f_ve": "F_env", "f_hc": "F_hc", "f_out": "F_cmd"}


def renamed_copy(fmu: Path, dest: Path, renames: dict) -> Path:
    """``fmu`` with variables renamed in its modelDescription.xml (the binary works by value
    reference, so the FMU runs as before under the new names)."""
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                for sv in root.iter("ScalarVariable"):
                    sv.set("name", renames.get(sv.get("name"), sv.get("name")))
                data = ET.tostring(root, encoding="unicode").encode()
            zout.writestr(item, data)
    return dest


def test_map_lets_the_kit_drive_an_fmu_with_other_names(built_fmus, tmp_path):
    fmu = renamed_copy(built_fmus[NAME], tmp_path / "Renamed.fmu", RENAMED)
    unmapped = run_kit(fmu)
    md = unmapped.result("model_description")
    assert md.status == "fail" and md.summary == "required variable v is missing"
    assert "required variable f_ve is missing" in md.details
    assert all(unmapped.result(c).status == "skip" for c in CHECK_NAMES[1:])
    # the checks that drive the FMU through every mapped name: numbers, refusals, state, lifecycle
    driven = ["model_description", "numbers", "bad_input", "state", "lifecycle"]
    mapped = run_kit(fmu, names=parse_map("v=velocity, f_ve=F_env, f_hc=F_hc, f_out=F_cmd"), checks=driven)
    assert [r.check for r in mapped.results] == driven
    assert mapped.passed and all(r.status == "pass" for r in mapped.results), mapped.to_dict()


def test_parse_map_and_configs_refuse_what_they_do_not_know():
    assert parse_map("v=velocity,f_ve=F_env") == {"v": "velocity", "f_ve": "F_env"}
    for text in ("v", "v=", "speed=velocity"):
        with pytest.raises(ValueError, match="--map item"):
            parse_map(text)
    assert parse_configs("auto") is None and parse_configs("pc,reset") == ("pc", "reset")
    with pytest.raises(ValueError, match="unknown group"):
        parse_configs("pc,bogus")


def test_configs_restrict_what_is_covered_and_asking_for_a_missing_group_fails(built_fmus):
    fmu = built_fmus[NAME]
    report = run_kit(fmu, options=Options(configs=("pc", "reset")), checks=["model_description", "numbers"])
    assert report.passed
    assert report.configs == [c.name for c in cases.CONFIGS if set(c.groups) <= {"base", "pc", "reset"}]
    assert "pc_off_reset" in report.configs and "held" not in report.configs


def test_asked_group_without_its_variables_fails_the_model_description(tmp_path, monkeypatch):
    no_noise = [(ADAPTER, '    ("f_reset_noise", "Real", "input", "N",\n     "Noise added',
                 '    # ("f_reset_noise", "Real", "input", "N",\n     # "Noise added')]
    fmu = build_mutant(tmp_path, monkeypatch, no_noise)
    auto = run_kit(fmu, checks=["model_description", "numbers"])
    assert auto.passed and "reset_noise" not in auto.configs  # auto: the group is left out
    asked = run_kit(fmu, options=Options(configs=("reset", "noise")), checks=["model_description"])
    md = asked.result("model_description")
    assert md.status == "fail" and "noise needs variable(s) f_reset_noise" in md.summary


# --- the reference data the kit uses ---------------------------------------------------------

def test_scenario_recordings_replay_the_closed_loop_controller():
    # the recorded inputs, fed to the core with the scenario's parameters, give the controller
    # outputs of the closed loop itself: the recording is aligned sample for sample
    from tdpa.build.reference import run_reference, split_start_values
    from tdpa.scenarios import get_scenario

    for seq, name in zip(cases.scenario_sequences(0.8), ("fig5", "fig4", "fig6"), strict=True):
        sc = get_scenario(name)
        rec = run_reference(sc.start_values, stop_time=0.8)
        _, params = split_start_values(sc.start_values)
        outs = cases.core_run(params, seq.samples)
        assert [o["f_out"] for o in outs] == list(rec["controller.f_out"][1:])
        assert [o["E_obs"] for o in outs] == list(rec["controller.E_obs"][1:])
        assert sum(o["alpha"] > 0 for o in outs) > 0 or name == "fig4"


def test_random_sequences_hold_the_reset_boundary_and_v_zero():
    seq = cases.random_sequence(5, 300, eps=0.2)
    assert sum(abs(s.f_ve) == 0.2 and s.f_hc == 0.0 for s in seq.samples) >= 5
    assert sum(s.v == 0.0 for s in seq.samples) >= 3
    assert max(s.f_ve for s in seq.samples) > 200.0  # beyond the default f_max: clipping
    assert all(s.v != 0.0 for s in cases.random_sequence(5, 300, eps=0.2, v_nonzero=True).samples)


def test_kit_interface_is_the_cores():
    # the types the kit expects come from the core's own dataclasses
    assert cases.INTERFACE["reset_count"] == ("output", "Integer", None)
    assert cases.INTERFACE["reset_active"] == ("output", "Boolean", None)
    assert cases.INTERFACE["eps"] == ("parameter", "Real", "N")
    assert set(cases.PARAMETERS) == set(core.PassivityParams.__dataclass_fields__)


# --- the command and the plugin --------------------------------------------------------------

def _run(cmd, cwd, timeout=300):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd)


def test_tdpa_check_command_text_json_and_exit_status(built_fmus, tmp_path, monkeypatch):
    # the whole report's text is README's example (test_real_controller_passes_every_check);
    # here the command's own output, JSON and exit status, on the checks the faults are in
    fmu = built_fmus[NAME]
    some = ["model_description", "bad_parameters", "state", "structure"]
    done = _run([sys.executable, "-m", "tdpa.cli", "check", str(fmu), "--checks", ",".join(some)], tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == f"tdpa check {fmu}"
    assert [ln.split()[:2] for ln in lines[1:-1]] == [["PASS", c] for c in CHECK_NAMES if c in some]
    n = len(some)
    assert lines[-1].startswith(f"passed: {n} passed, 0 failed, 0 skipped ({n} checks)")

    bad = build_mutant(tmp_path, monkeypatch, MUTANTS["parameter_error_not_refused"][0])
    done = _run([sys.executable, "-m", "tdpa.cli", "check", str(bad), "--json", "--checks", ",".join(some)], tmp_path)
    assert done.returncode == 1, done.stderr

    def no_constants(name):
        raise AssertionError(f"not standard JSON: {name}")

    report = json.loads(done.stdout, parse_constant=no_constants)
    status = {c["check"]: c["status"] for c in report["checks"]}
    assert status["bad_parameters"] == "fail" and report["passed"] is False
    bad_parameters = next(c for c in report["checks"] if c["check"] == "bad_parameters")
    assert "invalid eps = -0.1 accepted" in bad_parameters["summary"]

    done = _run([sys.executable, "-m", "tdpa.cli", "check", str(tmp_path / "missing.fmu")], tmp_path)
    assert done.returncode == 2
    assert done.stderr.strip() == f"tdpa check: error: no FMU file at {tmp_path / 'missing.fmu'}"
    assert "Traceback" not in done.stderr


def test_pytest_plugin_runs_the_kit_one_test_per_check(built_fmus, tmp_path, monkeypatch):
    fmu = built_fmus[NAME]
    args = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "--rootdir", str(tmp_path)]
    done = _run(args + ["--tdpa-fmu", str(fmu), "--collect-only", "-q"], tmp_path)
    assert done.returncode == 0, done.stdout[-3000:]
    assert done.stdout.splitlines()[:len(CHECK_NAMES)] == [f"tdpa_kit[{fmu}]::{c}" for c in CHECK_NAMES]
    some = ["model_description", "bad_parameters", "bad_input"]
    done = _run(args + ["--tdpa-fmu", str(fmu), "--tdpa-checks", ",".join(some), "-v"], tmp_path)
    assert done.returncode == 0, done.stdout[-3000:]
    for check in some:
        assert f"tdpa_kit[{fmu}]::{check} PASSED" in done.stdout
    assert f"{len(some)} passed" in done.stdout

    (tmp_path / "m").mkdir()
    bad = build_mutant(tmp_path / "m", monkeypatch, MUTANTS["state_not_restored"][0])
    done = _run(args + ["--tdpa-fmu", str(fmu), "--tdpa-fmu", str(bad), "--tdpa-checks", "state,lifecycle"], tmp_path)
    assert done.returncode == 1
    assert f"FAILED tdpa_kit[{bad}]::state" in done.stdout
    assert "3 passed" in done.stdout and "1 failed" in done.stdout
    assert "FAIL  state" in done.stdout  # the kit's own report in the failure

    # --tdpa-only: the collected tests are deselected, the kit's run
    (tmp_path / "test_other.py").write_text("def test_other():\n    assert 2 * 2 == 4\n")
    done = _run(args + ["--tdpa-fmu", str(fmu), "--tdpa-checks", "model_description"], tmp_path)
    assert done.returncode == 0 and "2 passed" in done.stdout, done.stdout[-2000:]
    done = _run(args + ["--tdpa-fmu", str(fmu), "--tdpa-checks", "model_description", "--tdpa-only"], tmp_path)
    assert done.returncode == 0 and "1 passed, 1 deselected" in done.stdout, done.stdout[-2000:]

    done = _run(args + ["--tdpa-fmu", str(fmu), "--tdpa-map", "speed=velocity"], tmp_path)
    assert done.returncode == 4 and "'speed' is not a kit name" in done.stderr


def test_plugin_is_inert_without_its_option(tmp_path):
    # loaded through the pytest11 entry point in every pytest run: it must add no test and
    # import nothing of the kit's until --tdpa-fmu is given
    (tmp_path / "test_one.py").write_text("def test_one():\n    assert 1 + 1 == 2\n")
    script = textwrap.dedent(f"""
        import sys, pytest
        class Probe:
            def pytest_collection_finish(self, session):
                print("ITEMS", [i.nodeid for i in session.items])
        code = pytest.main(["-q", "-p", "no:cacheprovider", "--rootdir", {str(tmp_path)!r}, {str(tmp_path)!r}],
                           plugins=[Probe()])
        print("CODE", int(code))
        print("PLUGIN", "tdpa.kit.pytest_plugin" in sys.modules)
        print("HEAVY", sorted(m for m in ("tdpa.kit.runner", "tdpa.kit.checks", "fmpy", "numpy") if m in sys.modules))
    """)
    done = _run([sys.executable, "-c", script], tmp_path)
    out = done.stdout
    assert "CODE 0" in out and "ITEMS ['test_one.py::test_one']" in out, out
    assert "PLUGIN True" in out  # registered, so it loaded...
    assert "HEAVY []" in out  # ...and cost nothing


def test_json_report_is_standard_json_with_non_finite_inputs():
    from tdpa.kit.checks import Result
    from tdpa.kit.report import report_json
    from tdpa.kit.runner import Report

    report = Report(fmu="x.fmu", results=[Result("bad_input", "fail", "v = nan at sample 40 was accepted",
                                                 mismatch={"inputs": {"v": math.nan, "f_ve": -math.inf}})])

    def no_constants(name):
        raise AssertionError(f"not standard JSON: {name}")

    d = json.loads(report_json(report), parse_constant=no_constants)
    assert d["passed"] is False and d["counts"] == {"pass": 0, "fail": 1, "skip": 0}
    assert d["checks"][0]["mismatch"]["inputs"] == {"v": "nan", "f_ve": "-inf"}


# --- the probe processes ---------------------------------------------------------------------

def test_a_probe_that_answers_hangs_crashes_or_exits_is_reported_as_such():
    import os
    import signal

    from tdpa.kit.probe import run_probe

    ok = run_probe("probe_workers:answer", {"x": 21}, timeout_s=60)
    assert ok.exitcode == 0 and ok.result["twice"] == 42 and ok.log == ["kit-probe: answering"]
    assert ok.result["pid"] != os.getpid()  # a process of its own
    hung = run_probe("probe_workers:hang", {}, timeout_s=1.0)
    assert hung.exitcode is None and hung.result is None and hung.log == ["kit-probe: waiting for nothing"]
    assert 1.0 <= hung.elapsed_s < 30
    crashed = run_probe("probe_workers:segfault", {}, timeout_s=60)
    assert crashed.exitcode == -signal.SIGSEGV and crashed.result is None
    assert crashed.log[0] == "kit-probe: reading address 0"
    exited = run_probe("probe_workers:exit_3", {}, timeout_s=60)
    assert exited.exitcode == 3 and exited.result is None and "the last words" in exited.log
