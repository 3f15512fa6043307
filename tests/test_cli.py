"""The ``tdpa`` command line and the scenario data it works on."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tdpa import cli
from tdpa.master import read_csv
from tdpa.scenarios import SCENARIOS, TABLE1_CELLS, get_scenario, parse_set, parse_value


@pytest.fixture(scope="module")
def models_dir(built_fmus) -> Path:
    return Path(built_fmus["PassivityController"]).parent


def test_parse_set_types_and_errors():
    assert parse_set(["controller.eps=0.1", "plant.k_wall=70e3", "controller.reset_enabled=true",
                      "controller.pairing=1"]) == {
        "controller.eps": 0.1, "plant.k_wall": 70e3, "controller.reset_enabled": True, "controller.pairing": 1}
    assert parse_value("False") is False and isinstance(parse_value("3"), int)
    with pytest.raises(ValueError, match="instance.variable=value"):
        parse_set(["controller.eps"])
    with pytest.raises(ValueError, match="instance.variable"):
        parse_set(["eps=0.1"])
    with pytest.raises(ValueError, match="'abc' is not a number"):
        parse_set(["plant.k_wall=abc"])


def test_table1_cells_are_the_papers_five():
    cells = {(eps, tau) for _, eps, tau, _ in TABLE1_CELLS}
    assert cells == {(1e-7, 1), (1e-7, 100), (1e-3, 10), (1e-1, 100), (1e-1, 1)}
    good = get_scenario("table1-good").start_values
    assert good["controller.eps"] == pytest.approx(0.2) and good["controller.tau"] == pytest.approx(0.01)
    assert SCENARIOS["fig6"].start_values == {"controller.reset_enabled": True, "controller.eps": 0.2,
                                              "controller.tau": 0.01}


def test_unknown_scenario_lists_known_names():
    with pytest.raises(KeyError, match="fig6"):
        get_scenario("fig7")


def test_run_with_set_writes_csv_with_the_override(models_dir, tmp_path, capsys):
    rc = cli.main(["--models", str(models_dir), "run", "fig4", "--set", "plant.k_wall=50e3",
                   "--stop-time", "4", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "settled                    True" in out  # 50 kN/m is below the 70 kN/m limit
    res = read_csv(tmp_path / "fig4.csv")
    assert res["time"][-1] == pytest.approx(4.0)
    # the wall force in the settled contact is the 50 kN/m spring: f_ve / penetration
    inside = res["plant.x"] > 0
    np.testing.assert_allclose(res["plant.f_ve"][inside] / res["plant.x"][inside], 50e3, rtol=1e-9)


def test_run_refuses_unknown_variable_and_bad_value(models_dir, tmp_path, capsys):
    rc = cli.main(["--models", str(models_dir), "run", "fig5", "--set", "plant.k_wal=1", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "'k_wal'" in err and "k_wall" in err
    rc = cli.main(["--models", str(models_dir), "run", "fig5", "--set", "controller.eps=-1", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "eps = -1.0 is invalid" in err


def test_help_has_examples(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert "tdpa paper" in out and "tdpa run fig6 --plot" in out


def test_metrics_print_with_units_and_sensible_digits():
    assert cli.format_metric("pc_onset_s", 0.6510000000000001) == "0.651 s"  # the 1 ms sample
    assert cli.format_metric("peak_force_N", 79.48123456) == "79.48 N"
    assert cli.format_metric("free_motion_pc_energy_J", 0.0022441234) == "0.002244 J"
    assert cli.format_metric("stable_contact_s", None) == "n/a"
    assert cli.format_metric("settled", True) == "True" and cli.format_metric("bounces", 16) == "16"


def test_an_fmu_refusal_is_reported_by_its_first_error_line(models_dir, tmp_path, capsys):
    rc = cli.main(["--models", str(models_dir), "run", "fig5", "--set", "controller.eps=-1",
                   "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "eps = -1.0 is invalid" in err
    # pythonfmu's own report ("Fatal py exception ... PyObject_CallMethod", "unknown error") is left out
    assert "PyObject_CallMethod" not in err and "unknown error" not in err
    assert len(err.strip().splitlines()) == 1
