"""The ``tdpa`` command line and the scenario data it works on."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tdpa import cli
from tdpa.master import read_csv
from tdpa.scenarios import (
    SCENARIOS,
    TABLE1_CELLS,
    StartValueError,
    check_start_values,
    get_scenario,
    parse_assignment,
    parse_set,
    parse_value,
    split_name,
)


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
    with pytest.raises(ValueError, match=r"^--set plant.k_wall=abc: value 'abc' is not a number"):
        parse_set(["plant.k_wall=abc"])
    with pytest.raises(StartValueError, match="given twice"):
        parse_set(["plant.k_wall=1", "plant.k_wall=2"])


@pytest.mark.parametrize("name, message", [
    ("eps", "is not instance.variable"), ("plant.", "is not instance.variable"),
    ("plant.a.b", "is not instance.variable"), ("robot.eps", "unknown instance 'robot'"),
])
def test_split_name_refuses_what_is_not_instance_variable(name, message):
    with pytest.raises(StartValueError, match=message):
        split_name(name)
    assert split_name(" plant.k_wall ") == ("plant", "k_wall")
    assert parse_assignment("controller.eps=log:1:2:3", "--grid") == ("controller.eps", "log:1:2:3")


@pytest.mark.parametrize("values, message", [
    ({"controller.eps": -1}, "controller.eps=-1: parameter eps = -1.0 is invalid: must be >= 0 N"),
    ({"controller.eps": float("nan")}, "parameter eps = nan is invalid"),
    ({"plant.k_wal": 1.0}, "the plant has no parameter 'k_wal'"),
    ({"plant.delay_samples": 1001}, "parameter delay_samples = 1001 is invalid: must be <= 1000"),
    ({"plant.delay_samples": 2.5}, "plant.delay_samples = 2.5: not a valid Integer value"),
    ({"controller.pairing": True}, "controller.pairing = True: not a valid Integer value"),
    ({"controller.pc_enabled": 0.5}, "not a valid Boolean value"),
    ({"plant.obj_x_start": 0.5}, "parameter obj_x_end = -0.01 is invalid: must be >= obj_x_start = 0.5 m"),
])
def test_start_values_are_checked_by_the_cores_validate(values, message):
    with pytest.raises(StartValueError) as ei:
        check_start_values(values)
    assert message in str(ei.value)


def test_start_values_at_the_boundary_pass_and_are_converted():
    ok = check_start_values({"controller.eps": 0, "plant.delay_samples": 1000.0, "plant.n_substeps": 1000,
                             "controller.reset_enabled": 1, "plant.k_wall": 0})
    assert ok == {"controller.eps": 0.0, "plant.delay_samples": 1000, "plant.n_substeps": 1000,
                  "controller.reset_enabled": True, "plant.k_wall": 0.0}
    assert type(ok["plant.delay_samples"]) is int and type(ok["controller.eps"]) is float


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


# every user error is one line naming the argument and the value, exit status 2
@pytest.mark.parametrize("argv, line", [
    (["paper", "--out", "/proc/x"], "tdpa paper: error: --out /proc/x: cannot create or write this folder"),
    (["paper", "--update-readme", "README.md", "--quick"], "tdpa paper: error: --update-readme needs the full maps"),
    (["paper", "--update-readme", "README.md", "--no-figures"],
     "tdpa paper: error: --update-readme copies the figures: drop --no-figures"),
    (["run", "fig6", "--out", "/proc/x"], "tdpa run: error: --out /proc/x: cannot create or write this folder"),
    (["build", "--models", "/proc/m"], "tdpa build: error: --models /proc/m: cannot create or write this folder"),
    (["--models", "/proc/m", "build"], "tdpa build: error: --models /proc/m: cannot create or write this folder"),
    (["run", "fig6", "--set", "plant.k_wall=abc"],
     "tdpa run: error: --set plant.k_wall=abc: value 'abc' is not a number or true/false"),
    (["run", "fig6", "--set", "controller.eps=-1"],
     "tdpa run: error: --set controller.eps=-1: parameter eps = -1.0 is invalid: must be >= 0 N"),
    (["run", "fig6", "--set", "plant.delay_samples=1000000000"],
     "tdpa run: error: --set plant.delay_samples=1000000000: parameter delay_samples = 1000000000 is invalid: "
     "must be <= 1000"),
    (["sweep", "fig6", "--grid", "controller.eps=0.1,-1", "--workers", "0"],
     "tdpa sweep: error: point controller.eps=-1: parameter eps = -1.0 is invalid: must be >= 0 N"),
    (["sweep", "fig6", "--grid", "controller.eps=0.1", "--set", "plant.n_substeps=0", "--workers", "0"],
     "tdpa sweep: error: --set plant.n_substeps=0: parameter n_substeps = 0 is invalid: must be >= 1"),
    # a result too large to keep in memory (1e12 rows), refused by the master before any FMU is
    # instantiated (MODELS: the built FMUs; the check needs their model descriptions)
    (["--models", "MODELS", "run", "fig6", "--stop-time", "1e9"],
     "tdpa run: error: stop_time=1000000000.0: 1000000000000 steps of 0.001 s would keep a result of "
     "1000000000001 rows x "),
])
def test_user_errors_are_one_line_with_exit_status_2_and_nothing_is_built(argv, line, tmp_path, capsys,
                                                                          monkeypatch, request):
    if "MODELS" in argv:
        built = str(request.getfixturevalue("models_dir"))
        argv = [built if a == "MODELS" else a for a in argv]
    monkeypatch.chdir(tmp_path)
    models = tmp_path / "models"
    full = argv if "--models" in argv else ["--models", str(models)] + argv
    if "--out" not in full and full[full.index(argv[0])] in ("run", "paper"):
        full += ["--out", str(tmp_path / "out")]
    assert cli.main(full) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [captured.err.strip()] and captured.err.startswith(line), captured.err
    assert "Traceback" not in captured.err and "Fatal py exception" not in captured.err
    # refused before anything was built
    assert not models.exists() or not any(models.glob("*.fmu"))


def test_an_out_of_memory_error_is_one_line_with_exit_status_2(monkeypatch, tmp_path, capsys):
    def cmd_run(args):
        raise MemoryError("Unable to allocate 7.28 TiB for an array with shape (1000000000001,) and "
                          "data type [('time', '<f8')]")

    monkeypatch.setattr(cli, "cmd_run", cmd_run)
    assert cli.main(["--models", str(tmp_path / "m"), "run", "fig6", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [err.strip()] and "Traceback" not in err
    assert err.startswith("tdpa run: error: out of memory: Unable to allocate 7.28 TiB"), err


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


def test_every_scenario_passes_the_start_value_check():
    for name, sc in SCENARIOS.items():
        assert set(check_start_values(sc.start_values)) == set(sc.start_values), name
