"""The kit's M-port checks pass the real 3-axis controller and fail mutants of it: one whose PO
leaves out an axis, one that lets a bad input through on one axis."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from tdpa.build import fmus as build
from tdpa.kit.multiport import MPORT_CHECKS, run_multiport_kit

NAME = "PassivityController3"
SOURCES = [build.SRC_DIR / f for f in (f"{NAME}.py", "tdpa_multiaxis_core.py", "tdpa_passivity_core.py",
                                       "tdpa_fmi_glue.py")]
CORE = "tdpa_multiaxis_core.py"
MUTANTS = {
    # the summed PO's power leaves out the last axis (z)
    "po_drops_z": ((CORE, "E = E + _sum([vi * fi for vi, fi in zip(v, f2, strict=True)]) * dt",
                    "E = E + _sum([vi * fi for vi, fi in zip(v[:-1], f2[:-1], strict=True)]) * dt  # mutant"),
                   {"mport_numbers", "mport_passivity"}),
    # the z component of every input goes unchecked
    "z_unchecked": ((CORE, "        for x in out:\n            if not abs(x) <= one_port.INPUT_LIMIT:  # also NaN",
                     "        for x in out[:-1]:  # mutant: z unchecked\n"
                     "            if not abs(x) <= one_port.INPUT_LIMIT:"),
                    {"mport_bad_input"}),
}


def build_mutant(tmp_path: Path, monkeypatch, edit) -> Path:
    src = tmp_path / "fmu_src"
    src.mkdir()
    for path in SOURCES:
        shutil.copy(path, src / path.name)
    file_name, old, new = edit
    text = (src / file_name).read_text()
    assert text.count(old) == 1, f"the mutation no longer applies: {old!r}"
    (src / file_name).write_text(text.replace(old, new))
    monkeypatch.setattr(build, "SRC_DIR", src)
    dest = tmp_path / f"{NAME}.fmu"
    build._build_one(NAME, dest)
    return dest


def test_the_real_3_axis_controller_passes(built_multiaxis_fmus):
    report = run_multiport_kit(built_multiaxis_fmus[NAME], samples=40)
    assert [r.check for r in report.results] == list(MPORT_CHECKS)
    assert report.passed, [(r.check, r.summary) for r in report.results]
    assert set(report.configs) >= {"summed", "per-axis", "per-axis-reset", "summed-clip"}


@pytest.mark.parametrize("mutant", list(MUTANTS))
def test_the_kit_fails_the_mutant_naming_the_check(tmp_path, monkeypatch, mutant):
    edit, failing = MUTANTS[mutant]
    fmu = build_mutant(tmp_path, monkeypatch, edit)
    report = run_multiport_kit(fmu, samples=40, checks=("mport_model_description", *sorted(failing)))
    assert set(report.failed()) == failing, [(r.check, r.summary) for r in report.results]
    if mutant == "po_drops_z":
        assert "sum of the ports" in report.result("mport_passivity").summary
    else:
        assert "_z = " in report.result("mport_bad_input").summary
