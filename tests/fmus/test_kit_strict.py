"""The kit's strict-importer checks (tdpa.kit.strict) judged on controller FMUs with one known
fault each: the real controller built from a copy of its sources (and of the C loader in front
of pythonfmu) with one deliberate change; the check that sees the fault must fail, naming it.
The real controllers pass them (tests/test_kit.py runs every check on both)."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from tdpa.build import fmus as build
from tdpa.build import pyhost
from tdpa.kit import run_kit

NAME = "PassivityController"
GLUE = "tdpa_fmi_glue.py"
SHIM = "pyhost_shim.c"
SOURCES = tuple(build._source_files(NAME))

# name: (edits (file, old, new), the check that must fail, the text its summary must hold)
MUTANTS = {
    "feedthrough": (
        [(GLUE, '        self._check_set("fmi2SetReal", "Real", vrs, values)\n        super().set_real(vrs, values)\n',
          '        self._check_set("fmi2SetReal", "Real", vrs, values)\n        super().set_real(vrs, values)\n'
          '        if self._fmi_state == "step":  # mutant: an input reaches an output at once\n'
          '            self.f_out = float(values[0])\n')],
        "structure", "without a step changed output f_out"),
    "fatal_refusals": (
        [(GLUE, "def _refusal(self, message: str, status=Fmi2Status.error)",
          "def _refusal(self, message: str, status=Fmi2Status.fatal)")],
        "status_codes", "fmi2Fatal, FMI 2.0 means fmi2Error"),
    "no_checksum": (
        [(GLUE, "    if zlib.crc32(payload) != crc:\n", "    if False:  # mutant: no checksum\n")],
        "status_codes", "flipped was accepted by fmi2SetFMUstate"),
    "guid_ignored": (
        [(SHIM, "fmuGUID == NULL || strcmp(fmuGUID, TDPA_GUID) != 0", "fmuGUID == NULL")],
        "status_codes", "fmi2Instantiate accepted the GUID"),
    "null_category": (
        [(SHIM, "? category : default_category(status)",
          "? category : (status > fmi2Pending ? default_category(status) : NULL)"),
         (GLUE, 'self.log(message, status, f"logStatus{status.name.capitalize()}")', 'self.log(message, status, "")')],
        "status_codes", "NULL category"),
    "errors_need_logging": (
        [(SHIM, "(status == fmi2OK && !w->debug_on)", "!w->debug_on")],
        "logging_off", "with logging off and sent no message"),
    "subnormal_bound": ([], "numbers_parse", "subnormal"),
}


def build_mutant(tmp_path: Path, monkeypatch, edits) -> Path:
    """The controller built from copies of its sources and the loader with ``edits`` applied."""
    src = tmp_path / "fmu_src"
    src.mkdir()
    for path in SOURCES:
        shutil.copy(path, src / path.name)
    shim = tmp_path / SHIM
    shutil.copy(pyhost.SHIM_SOURCE, shim)
    for file_name, old, new in edits:
        target = shim if file_name == SHIM else src / file_name
        text = target.read_text()
        assert text.count(old) == 1, f"the mutation no longer applies to {file_name}: {old!r}"
        target.write_text(text.replace(old, new))
    monkeypatch.setattr(build, "SRC_DIR", src)
    monkeypatch.setattr(pyhost, "SHIM_SOURCE", shim)
    dest = tmp_path / f"{NAME}.fmu"
    build._build_one(NAME, dest)
    return dest


@pytest.mark.parametrize("mutant", list(MUTANTS))
def test_strict_check_fails_the_mutant(tmp_path, monkeypatch, mutant):
    edits, check, text = MUTANTS[mutant]
    if mutant == "subnormal_bound":  # the bound f_max > 0 written as the smallest subnormal
        ranges = build.parameter_ranges
        monkeypatch.setattr(build, "parameter_ranges", lambda name: dict(ranges(name), f_max=(5e-324, None)))
    fmu = build_mutant(tmp_path, monkeypatch, edits)
    report = run_kit(fmu, checks=[check])
    r = report.result(check)
    assert r.status == "fail", (mutant, r.summary)
    assert text in r.summary and "\n" not in r.summary, r.summary
