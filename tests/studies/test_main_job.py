"""The README's main job, run as a user runs it: ``tdpa paper --quick`` in an empty folder.

It must build the FMUs it is missing, and its tables and figures must exist and agree with the
metrics it wrote. ``--quick`` runs every run of the tables (so README's tables are checked against
it) and the parameter maps on a subset of their grids; the full maps' rows are in
``docs/figures/*.csv`` (copied from a full ``tdpa paper``), which the quick maps must agree with
at every point they share, and README's map text is computed from them.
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
    proc = subprocess.run(_tdpa() + ["paper", "--quick"], cwd=work, capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return work, proc.stdout


def test_builds_the_loops_missing_fmus_and_writes_figures(main_job):
    """It builds the two FMUs of its loop, and only those (``tdpa build`` builds the rest)."""
    work, _ = main_job
    assert sorted(p.name for p in (work / "models").glob("*.fmu")) == ["ExcaliburWall.fmu", "PassivityController.fmu"]
    for name in ("PassivityController", "ExcaliburWall"):
        assert (work / "models" / f"{name}.fmu").stat().st_size > 10_000
    for fig in ("fig4", "fig5", "fig6", "fig5_vs_fig6", "eps_tau_map-bounces",
                "approach_map-pc_onset_advance"):
        p = work / "results" / f"{fig}.png"
        assert p.stat().st_size > 10_000, p
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_table_agrees_with_metrics_and_is_printed(main_job):
    work, stdout = main_job
    metrics = json.loads((work / "results" / "metrics.json").read_text())
    with (work / "results" / "comparison.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    by_key = {(r["experiment"], r["quantity"]): r for r in rows}
    assert by_key[("fig5", "bounces (force pulses)")]["measured"] == str(metrics["fig5"]["bounces"])
    assert by_key[("fig6", "bounces (force pulses)")]["measured"] == str(metrics["fig6"]["bounces"])
    assert by_key[("fig4", "passive bounces (PO rise over the bounce)")]["measured"] == \
        str(metrics["fig4"]["passive_bounces"])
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


def test_sensitivity_and_readings_tables_agree_with_the_runs(main_job):
    work, _ = main_job
    res = work / "results"
    metrics = json.loads((res / "metrics.json").read_text())
    with (res / "metric_sensitivity.csv").open() as fh:
        sens = list(csv.DictReader(fh))
    primary = {(r["quantity"], r["run"]): r["value"] for r in sens if r["primary"] == "yes"}
    for run in ("fig4", "fig5", "fig6"):
        assert primary[("bounces", run)] == str(metrics[run]["bounces"])
        assert primary[("passive bounces", run)] == str(metrics[run]["passive_bounces"])
        onset = metrics[run]["pc_onset_s"]
        assert primary[("PC onset", run)] == ("" if onset is None else repr(onset))
    # every definition of every quantity, for each of the three runs
    assert {r["run"] for r in sens} == {"fig4", "fig5", "fig6"}
    assert len({(r["quantity"], r["definition"]) for r in sens}) >= 7
    with (res / "table1_readings.csv").open() as fh:
        readings = list(csv.DictReader(fh))
    assert {r["reading"] for r in readings} == {"literal", "I1", "I2", "I3"}
    assert len(readings) == 4 * 8
    lit = {r["cell"]: r for r in readings if r["reading"] == "literal"}
    for cell in ("fig5", "fig6", "table1-case1", "table1-case4"):
        assert lit[cell]["bounces"] == str(metrics[cell]["bounces"])
        assert lit[cell]["resets"] == str(metrics[cell]["resets"])
    with (res / "table1_readings_runs.csv").open() as fh:
        runs = list(csv.DictReader(fh))
    assert len(runs) == 3 * 6 and not any(r["error"] for r in runs)  # I1..I3 x the reset cells


def _rows(path: Path) -> dict:
    from tdpa.sweep import METRIC_COLUMNS, read_table

    _header, rows = read_table(path)
    keys = [c for c in ("scenario", "controller.eps", "controller.tau", "plant.v_approach", "plant.gap")
            if c in rows[0]]
    return {tuple(r[k] for k in keys): {m: r[m] for m in METRIC_COLUMNS} for r in rows}


def test_quick_maps_agree_with_the_full_maps_readme_shows(main_job):
    """The full maps behind README's map text and figures (docs/figures/*.csv) hold the same
    metrics as this job's runs at every point both have; README's map text is computed from them."""
    from tdpa.paper import (
        APPROACH_GAP_M,
        APPROACH_V_MPS,
        EPS_MAP_FRACTIONS,
        TAU_MAP_S,
        map_grids,
        maps_summary,
    )
    from tdpa.scenarios import eps_of
    from tdpa.sweep import read_table

    work, _ = main_job
    for name in ("eps_tau_map.csv", "approach_map.csv"):
        full, quick = _rows(REPO / "docs" / "figures" / name), _rows(work / "results" / name)
        assert quick and set(quick) <= set(full), name
        for key, metrics in quick.items():
            assert metrics == full[key], (name, key)
    eps_rows = read_table(REPO / "docs" / "figures" / "eps_tau_map.csv")[1]
    app_rows = read_table(REPO / "docs" / "figures" / "approach_map.csv")[1]
    grids = map_grids(eps_rows, app_rows, [eps_of(f) for f in EPS_MAP_FRACTIONS], TAU_MAP_S,
                      APPROACH_V_MPS, APPROACH_GAP_M)
    text = maps_summary(*grids).strip()
    assert len(eps_rows) == len(EPS_MAP_FRACTIONS) * len(TAU_MAP_S)
    assert len(app_rows) == 2 * len(APPROACH_V_MPS) * len(APPROACH_GAP_M)
    assert text in (REPO / "README.md").read_text()


def test_second_run_does_not_rebuild(main_job):
    # `tdpa run` takes the paper's path to its FMUs (build what is missing or stale): the FMUs
    # the first run built are up to date, so none is written again
    work, _ = main_job
    before = {p.name: p.stat().st_mtime_ns for p in (work / "models").glob("*.fmu")}
    assert {"PassivityController.fmu", "ExcaliburWall.fmu"} <= set(before)
    proc = subprocess.run(_tdpa() + ["run", "fig6", "--stop-time", "0.01", "--out", "again"], cwd=work,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert {p.name: p.stat().st_mtime_ns for p in (work / "models").glob("*.fmu")} == before


REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("table", ["comparison.md", "metric_sensitivity.md", "table1_readings.md"])
def test_readme_table_is_the_one_the_main_job_writes(main_job, table):
    """Every number in README's tables comes from `tdpa paper` (no hand edits)."""
    work, _ = main_job
    readme = (REPO / "README.md").read_text()
    text = (work / "results" / table).read_text().strip()
    assert text in readme


def test_readme_commands_are_the_tested_ones():
    """The other-tools commands in README are, block for block, those tests/loop/test_interop.py runs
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


def test_update_readme_pastes_every_block_and_refuses_a_quick_run(main_job, tmp_path):
    import shutil

    from tdpa.paper import README_BLOCKS, README_FIGURES, update_readme

    work, _ = main_job
    with pytest.raises(ValueError, match="without --quick"):
        update_readme(work / "results", REPO / "README.md")
    # a full run's results: the quick job's files with the full maps' tables
    res = tmp_path / "results"
    shutil.copytree(work / "results", res)
    for name in ("eps_tau_map.csv", "approach_map.csv"):
        shutil.copyfile(REPO / "docs" / "figures" / name, res / name)
    readme = tmp_path / "README.md"
    blocks = "".join(f"text\n<!-- {n}: generated by `tdpa paper` -->\nSTALE-BLOCK\n<!-- end of {n} -->\n"
                     for n in README_BLOCKS)
    readme.write_text(blocks)
    written = update_readme(res, readme)
    text = readme.read_text()
    assert "STALE-BLOCK" not in text
    for name, file in README_BLOCKS.items():
        assert f"-->\n{(res / file).read_text().strip()}\n<!-- end of {name} -->" in text
    for dst in README_FIGURES.values():
        assert (tmp_path / "docs" / "figures" / dst).stat().st_size > 0
    assert len(written) == 1 + len(README_FIGURES)
    readme.write_text(blocks.replace("<!-- end of readings -->", ""))
    with pytest.raises(ValueError, match="'readings'"):
        update_readme(res, readme)


def test_native_main_job_writes_the_same_tables(main_job, tmp_path):
    """``tdpa paper --quick --native --no-figures`` in another empty folder builds only the C FMUs
    and writes every table of the pythonfmu run, byte for byte (but the sweeps' run time and
    worker), and no figure."""
    from tdpa.build.native import find_compiler
    from tdpa.results_compare import differing_tables

    if find_compiler() is None:
        pytest.skip("no C compiler on this machine: no native FMUs")
    work, _ = main_job
    proc = subprocess.run(_tdpa() + ["paper", "--quick", "--native", "--no-figures"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert sorted(p.name for p in (tmp_path / "models").glob("*.fmu")) == \
        ["ExcaliburWallNative.fmu", "PassivityControllerNative.fmu"]
    assert differing_tables(tmp_path / "results", work / "results") == []
    written = list((tmp_path / "results").iterdir())
    assert len([p for p in written if p.suffix in (".csv", ".md", ".json")]) >= 20
    assert [p.name for p in written if p.suffix in (".png", ".svg")] == []


def test_table_comparison_finds_a_changed_cell_and_ignores_run_times(main_job, tmp_path):
    import shutil

    from tdpa.results_compare import differing_tables

    work, _ = main_job
    copy = tmp_path / "copy"
    shutil.copytree(work / "results", copy)
    assert differing_tables(copy, work / "results") == []
    with (copy / "eps_tau_map.csv").open() as fh:
        rows = list(csv.reader(fh))
    run_s = rows[0].index("run_s")
    rows[1][run_s] = "99.0"  # how long a run took is not a result
    with (copy / "eps_tau_map.csv").open("w", newline="") as fh:
        csv.writer(fh, quoting=csv.QUOTE_MINIMAL).writerows(rows)
    assert differing_tables(copy, work / "results") == []
    rows[1][rows[0].index("bounces")] = str(int(rows[1][rows[0].index("bounces")]) + 1)
    with (copy / "eps_tau_map.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    (copy / "metrics.json").write_text((copy / "metrics.json").read_text() + " ")
    assert differing_tables(copy, work / "results") == ["eps_tau_map.csv", "metrics.json"]
