"""The kit's passivity check, which judges the port with the oracle, on FMUs whose faults are
known: the controller built with one fault that makes its port active (or its PO misreported),
a variant that is passive but not the core bit for bit, and copies of the controller stripped to
the port and three parameters, as a controller exported from another tool often is.
"""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
import test_kit
import test_oracle
from tdpa.build import common, pyhost
from tdpa.build import fmus as build
from tdpa.kit import Options, run_kit
from tdpa.kit.runner import parse_assume

NAME = "PassivityController"
PORT_ONLY = ("v", "f_ve", "f_hc", "f_out", "eps", "tau", "f_max")
BUILT_IN = {"reset_enabled": True}  # the stripped controller's reset rule is always on


def _assert_names_sample_energy_and_bound(result):
    m = result.mismatch
    k = m["sample"]
    assert f"sample {k}: " in result.summary
    assert repr(m["actual"]["port energy"]) in result.summary, result.summary
    assert repr(m["expected"]["bound on the port energy"]) in result.summary, result.summary
    assert "\n" not in result.summary


@pytest.mark.parametrize("mutant", list(test_oracle.PASSIVITY_MUTANTS))
def test_passivity_check_fails_the_mutant_naming_the_sample_the_port_energy_and_the_bound(
        tmp_path, monkeypatch, mutant):
    edits, fault = test_oracle.PASSIVITY_MUTANTS[mutant]
    fmu = test_kit.build_mutant(tmp_path, monkeypatch, edits)
    report = run_kit(fmu, checks=["passivity"])
    r = report.result("passivity")
    assert r.status == "fail", f"{fault}: {r.summary}"
    _assert_names_sample_energy_and_bound(r)
    if mutant == "pc_not_applied":
        test_kit.assert_is_readme_report(report, "tdpa check PassivityController-pc_not_applied.fmu")
    if mutant in ("pc_not_applied", "pc_delayed"):
        # active at the port: the energy itself is below the bound, whatever the FMU reports
        assert r.mismatch["failed"] == "energy", r.summary
        assert r.mismatch["actual"]["port energy"] < r.mismatch["expected"]["bound on the port energy"]


def test_a_non_finite_f_out_fails_the_passivity_check_naming_it(tmp_path, monkeypatch):
    nan_at_rest = [(test_oracle.CORE, "    out = PassivityOutputs(\n        f_out=f_out,\n",
                    "    out = PassivityOutputs(\n        f_out=f_out if v != 0.0 else math.nan,  # mutant\n")]
    fmu = test_kit.build_mutant(tmp_path, monkeypatch, nan_at_rest)
    r = run_kit(fmu, checks=["passivity"]).result("passivity")
    assert r.status == "fail" and "signal f_out: sample " in r.summary and "is nan" in r.summary, r.summary


# --- a variant: passive, not the core bit for bit --------------------------------------------

OVERDAMPED = [(test_oracle.CORE, "        a = -E / den if den >= DBL_MIN else params.a_max\n",
               "        a = -1.25 * E / den if den >= DBL_MIN else params.a_max  # variant: over-damps\n")]


def test_a_passive_variant_fails_numbers_and_passes_passivity(tmp_path, monkeypatch):
    fmu = test_kit.build_mutant(tmp_path, monkeypatch, OVERDAMPED)
    report = run_kit(fmu, checks=["numbers", "passivity", "bad_input", "state"])
    assert report.failed() == ["numbers"], [(r.check, r.summary) for r in report.results]
    # its PO, PC force and E_pc are consistent with its port, which stays passive
    assert "E_obs, f_pc, E_pc, reset_active, reset_count agree" in report.result("passivity").summary


# --- stripped to the port and eps, tau, f_max ------------------------------------------------

def build_port_only(dest_dir: Path, edits=()) -> Path:
    """A copy of the pythonfmu controller with only ``PORT_ONLY`` as variables (the reset always
    on), built from fmu_src/ with ``edits`` applied to its core, into ``dest_dir``."""
    from pythonfmu.builder import FmuBuilder

    src = dest_dir / "port_src"
    src.mkdir(parents=True)
    model = "PassivityPort"
    adapter = (common.SRC_DIR / f"{NAME}.py").read_text()
    rows = tuple(r for r in common.load_adapter(NAME).VARIABLES if r[0] in PORT_ONLY)
    start = adapter.index("VARIABLES = (\n")
    end = adapter.index("\nUNITS, INPUT_NAMES", start) + 1
    adapter = adapter[:start] + f"VARIABLES = {rows!r}\n" + adapter[end:]
    built_in = ", ".join(f"{k}={v!r}" for k, v in BUILT_IN.items())
    adapter = adapter.replace("_core.PassivityParams(**values)", f"_core.PassivityParams({built_in}, **values)")
    (src / f"{model}.py").write_text(adapter.replace(NAME, model))
    core_file = src / test_oracle.CORE
    core_file.write_text(test_oracle.apply_edits(test_oracle.CORE_FILE.read_text(), edits, test_oracle.CORE))
    glue = src / "tdpa_fmi_glue.py"
    glue.write_text((common.SRC_DIR / "tdpa_fmi_glue.py").read_text())
    with common.isolated_imports(*common.adapter_module_names(model)):
        raw = FmuBuilder.build_FMU(src / f"{model}.py", dest=dest_dir / "raw", project_files=[core_file, glue],
                                   **build._BUILD_OPTIONS)
    pyhost.add_loader(raw, model)  # as the project's build does: FMI status codes, errors always logged
    dest = dest_dir / f"{model}.fmu"
    build._postprocess(Path(raw), dest, {r[0]: r[3] for r in rows if r[1] == "Real"}, "port-only")
    return dest


def _variables(fmu: Path) -> list[str]:
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return [sv.get("name") for sv in root.iter("ScalarVariable")]


@pytest.fixture(scope="module")
def port_only(tmp_path_factory) -> Path:
    return build_port_only(tmp_path_factory.mktemp("port_only"))


def test_stripped_controller_passes_with_its_built_in_reset(port_only):
    assert sorted(_variables(port_only)) == sorted(PORT_ONLY)
    report = run_kit(port_only, options=Options(assume=BUILT_IN))
    assert report.passed, [(r.check, r.summary) for r in report.results]
    p = report.result("passivity")
    assert p.status == "pass" and "agree with it" not in p.summary  # it reports nothing to compare
    # the configurations it can take: the reset and clip groups, the reset on throughout
    assert report.configs == ["defaults", "reset", "reset_eps0.5_tau5ms", "reset_eps2_tau1ms",
                              "reset_eps0.05_tau20ms", "reset_tau0", "clip_f_max20", "clip_reset"]
    md = report.result("model_description")
    assert md.summary.startswith("7 of 23 kit variables found")
    test_kit.assert_is_readme_report(report, "tdpa check PassivityPort.fmu --assume reset_enabled=true")


def test_stripped_mutant_fails_the_passivity_check_from_its_port_alone(tmp_path):
    fmu = build_port_only(tmp_path, test_oracle.PASSIVITY_MUTANTS["pc_not_applied"][0])
    r = run_kit(fmu, options=Options(assume=BUILT_IN), checks=["passivity"]).result("passivity")
    assert r.status == "fail" and r.mismatch["failed"] == "energy", r.summary
    _assert_names_sample_energy_and_bound(r)


def test_tdpa_check_on_the_stripped_controller_as_readme_shows(port_only, tmp_path):
    cmd = [sys.executable, "-m", "tdpa.cli", "check", str(port_only), "--checks", "model_description,passivity",
           "--assume", "reset_enabled=true"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    assert lines[1].startswith("PASS  model_description 7 of 23 kit variables found")
    assert lines[2].startswith("PASS  passivity ") and lines[-1].startswith("passed: 2 passed, 0 failed")
    # a parameter the FMU has cannot be assumed: it is the kit's to set
    bad = subprocess.run(cmd[:-1] + ["eps=0.3"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert bad.returncode == 1 and "--assume eps: the FMU has this parameter" in bad.stdout


def test_parse_assume_types_values_as_the_core_and_refuses_what_it_does_not_know():
    assert parse_assume("reset_enabled=true, pairing=1, f_max=50") == {"reset_enabled": True, "pairing": 1,
                                                                        "f_max": 50.0}
    assert parse_assume(None) is None and parse_assume("") is None
    for text, message in (("reset_enabled", "expected PARAMETER=VALUE"), ("speed=1", "not a parameter"),
                          ("reset_enabled=maybe", "not of type bool"), ("pairing=x", "not of type int"),
                          ("f_max=-1", "f_max = -1.0 is invalid")):
        with pytest.raises(ValueError, match=message):
            parse_assume(text)


def test_pytest_plugin_takes_the_built_in_parameters(port_only, tmp_path):
    args = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "--rootdir", str(tmp_path),
            "--tdpa-fmu", str(port_only), "--tdpa-checks", "passivity"]
    done = subprocess.run(args + ["--tdpa-assume", "reset_enabled=true"], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert done.returncode == 0 and "1 passed" in done.stdout, done.stdout[-2000:]
    # told nothing, the kit holds the FMU to the core's default (no reset), which its reset breaks
    done = subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 1 and f"FAILED tdpa_kit[{port_only}]::passivity" in done.stdout, done.stdout[-2000:]
    done = subprocess.run(args + ["--tdpa-assume", "speed=1"], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    assert done.returncode == 4 and "'speed' is not a parameter of the core" in done.stderr
