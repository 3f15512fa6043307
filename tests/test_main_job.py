"""The README's main job, run as a user runs it: ``tdpa paper`` in an empty folder.

It must build the FMUs it is missing, and its comparison table and figures must exist and agree
with the metrics it wrote.
"""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest


def _tdpa() -> list[str]:
    # this interpreter's package (the working tree under README's editable install), never
    # whichever `tdpa` happens to be first on PATH
    return [sys.executable, "-m", "tdpa.cli"]


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    work = tmp_path_factory.mktemp("main_job")
    proc = subprocess.run(_tdpa() + ["paper"], cwd=work, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return work, proc.stdout


def test_builds_missing_fmus_and_writes_figures(main_job):
    work, _ = main_job
    for name in ("PassivityController", "ExcaliburWall"):
        assert (work / "models" / f"{name}.fmu").stat().st_size > 10_000
    for fig in ("fig4", "fig5", "fig6"):
        for ext in ("png", "svg"):
            p = work / "results" / f"{fig}.{ext}"
            assert p.stat().st_size > 10_000, p
        assert (work / "results" / f"{fig}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_table_agrees_with_metrics_and_is_printed(main_job):
    work, stdout = main_job
    metrics = json.loads((work / "results" / "metrics.json").read_text())
    with (work / "results" / "comparison.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    by_key = {(r["experiment"], r["quantity"]): r for r in rows}
    assert by_key[("fig5", "bounces")]["measured"] == str(metrics["fig5"]["bounces"])
    assert by_key[("fig6", "bounces")]["measured"] == str(metrics["fig6"]["bounces"])
    assert by_key[("fig4", "contact settles")]["measured"] == ("yes" if metrics["fig4"]["settled"] else "no")
    adv = metrics["fig5"]["pc_onset_s"] - metrics["fig6"]["pc_onset_s"]
    assert by_key[("fig6 vs fig5", "PC onset advance by the reset")]["measured"] == f"{adv:.3f} s"
    assert all(r["verdict"] in ("matches", "same trend", "differs", "n/a") for r in rows)
    # the Markdown table is what the job printed
    md = (work / "results" / "comparison.md").read_text()
    assert md.strip() in stdout
    # the per-run CSVs hold the runs the metrics came from
    for name in metrics:
        assert (work / "results" / f"{name}.csv").exists()


def test_second_run_does_not_rebuild(main_job):
    work, _ = main_job
    fmu = work / "models" / "PassivityController.fmu"
    before = fmu.stat().st_mtime_ns
    proc = subprocess.run(_tdpa() + ["build"], cwd=work, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert fmu.stat().st_mtime_ns == before


REPO = Path(__file__).resolve().parents[1]


def test_readme_table_is_the_one_the_main_job_writes(main_job):
    """Every number in README's comparison table comes from `tdpa paper` (no hand edits)."""
    work, _ = main_job
    readme = (REPO / "README.md").read_text()
    table = (work / "results" / "comparison.md").read_text().strip()
    assert table in readme


def test_readme_commands_are_the_tested_ones():
    """The other-tools commands in README are, block for block, those tests/test_interop.py runs
    from docs/using-in-other-tools.md."""
    import re

    pattern = r"<!-- tested: (\S+) -->\n(```\w+\n.*?\n```)"
    readme = dict(re.findall(pattern, (REPO / "README.md").read_text(), re.S))
    docs = dict(re.findall(pattern, (REPO / "docs" / "using-in-other-tools.md").read_text(), re.S))
    assert {"fmpy-one-fmu", "container", "fmpy-ssp", "libcosim", "fmucheck", "fmusim"} <= set(readme)
    for name, block in readme.items():
        assert block == docs[name], name


def test_readme_documents_every_fmu_variable_with_its_unit(built_fmus):
    from fmpy import read_model_description

    readme = (REPO / "README.md").read_text()
    for name, path in built_fmus.items():
        md = read_model_description(str(path))
        declared = {u.name for u in md.unitDefinitions}
        for v in md.modelVariables:
            assert f"`{v.name}`" in readme, (name, v.name)
            if v.type == "Real" and v.unit:
                assert v.unit in declared and v.unit in readme, (name, v.name, v.unit)
