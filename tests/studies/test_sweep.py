"""Parameter sweeps: the Dask path gives the metrics of one-by-one runs, resume skips
finished rows, bad parameter names fail before any run, and ``tdpa sweep --scheduler`` works
against a Dask cluster started here."""
from __future__ import annotations

import csv
import os
import socket
from pathlib import Path

import pytest

pytest.importorskip("dask.distributed")

from tdpa.cli import main as tdpa_main
from tdpa.experiments import run_scenario
from tdpa.sweep import (
    METRIC_COLUMNS,
    SerialExecutor,
    SweepDefinitionError,
    grid_points,
    parse_grid,
    read_table,
    run_job,
    run_sweep,
)

STOP = 1.2  # s: long enough to reach the wall, bounce and (with reset) see the PC start


@pytest.fixture(scope="module")
def models_dir(built_fmus) -> Path:
    return Path(built_fmus["PassivityController"]).parent


def _one_by_one(models_dir, point, stop=STOP, scenario="fig6") -> dict:
    return run_scenario(scenario, models_dir=models_dir, overrides=point, stop_time=stop).metrics.scalars()


def _metrics(row) -> dict:
    return {k: row[k] for k in METRIC_COLUMNS}


class CountingRunner:
    """Wraps run_job; records the parameters of every run it is asked to do."""

    def __init__(self, interrupt_after: int | None = None):
        self.calls: list[dict] = []
        self.interrupt_after = interrupt_after

    def __call__(self, job, blobs):
        if self.interrupt_after is not None and len(self.calls) == self.interrupt_after:
            raise KeyboardInterrupt  # what Ctrl-C does in the middle of a serial sweep
        self.calls.append(dict(job.start_values))
        return run_job(job, blobs)


def test_dask_sweep_equals_one_by_one_runs_and_reuses_each_workers_fmus(models_dir, tmp_path):
    points = grid_points(parse_grid(["controller.eps=0.2,20", "controller.tau=0.001,0.01"]))
    out = tmp_path / "grid.csv"
    res = run_sweep(points, out=out, scenario="fig6", models_dir=models_dir, workers=2, stop_time=STOP,
                    progress=False)
    assert res.executor == "on 2 local Dask worker processes"
    assert (res.total, res.ran, res.skipped, res.failed, res.interrupted) == (4, 4, 0, 0, False)
    for point, row in zip(points, res.rows, strict=True):
        assert {k: row[k] for k in point} == point
        assert row["error"] is None
        assert _metrics(row) == _one_by_one(models_dir, point), point
    # the four cells are not all alike (so the comparison above can tell runs apart)
    assert len({(r["bounces"], r["pc_onset_s"], r["resets"]) for r in res.rows}) >= 3
    # the runs ran in worker processes, each of which loaded the FMUs exactly once
    me = f"{socket.gethostname()}:{os.getpid()}"
    assert me not in res.runs_per_worker and sum(res.runs_per_worker.values()) == 4
    assert res.fresh_masters == {w: 1 for w in res.runs_per_worker}
    # the table on disk holds the same rows
    header, rows = read_table(out)
    assert header[:5] == ["scenario", "stop_time_s", "coupling", "controller.eps", "controller.tau"]
    assert [_metrics(r) for r in rows] == [_metrics(r) for r in res.rows]
    # same command again: everything is resumed from the table, no cluster work
    again = run_sweep(points, out=out, scenario="fig6", models_dir=models_dir, workers=2, stop_time=STOP,
                      progress=False)
    assert (again.ran, again.skipped) == (0, 4)
    assert [_metrics(r) for r in again.rows] == [_metrics(r) for r in res.rows]


def test_reused_master_does_not_leak_parameters_between_runs(models_dir, tmp_path):
    # one in-process Master runs both points: the second must see the default k_wall again
    points = [{"plant.k_wall": 40e3}, {"controller.tau": 0.001}]
    runner = CountingRunner()
    res = run_sweep(points, out=tmp_path / "leak.csv", scenario="fig6", models_dir=models_dir,
                    executor=SerialExecutor(runner), stop_time=STOP, progress=False)
    assert len(runner.calls) == 2
    soft, tau = res.rows
    assert tau["plant.k_wall"] is None and soft["controller.tau"] is None
    assert _metrics(soft) == _one_by_one(models_dir, {"plant.k_wall": 40e3})
    assert _metrics(tau) == _one_by_one(models_dir, {"controller.tau": 0.001})
    assert _metrics(soft) != _metrics(tau)


def test_resume_skips_finished_rows_also_after_an_interrupt(models_dir, tmp_path):
    out = tmp_path / "resume.csv"
    points = grid_points(parse_grid(["controller.eps=0.2,2", "controller.tau=0.001,0.01,0.1"]))
    # Ctrl-C after two runs: the two finished rows are kept
    first = CountingRunner(interrupt_after=2)
    res = run_sweep(points, out=out, scenario="fig6", models_dir=models_dir, executor=SerialExecutor(first),
                    stop_time=STOP, progress=False)
    assert res.interrupted and res.ran == 2 and len(first.calls) == 2
    _, kept = read_table(out)
    assert [(r["controller.eps"], r["controller.tau"]) for r in kept] == [(0.2, 0.001), (0.2, 0.01)]
    # rerun: only the four missing points run, the kept rows are not recomputed
    second = CountingRunner()
    res = run_sweep(points, out=out, scenario="fig6", models_dir=models_dir, executor=SerialExecutor(second),
                    stop_time=STOP, progress=False)
    assert not res.interrupted and (res.ran, res.skipped) == (4, 2)
    ran = [(c["controller.eps"], c["controller.tau"]) for c in second.calls]
    assert sorted(ran) == [(0.2, 0.1), (2, 0.001), (2, 0.01), (2, 0.1)]
    _, rows = read_table(out)
    assert [(r["controller.eps"], r["controller.tau"]) for r in rows] == [
        (p["controller.eps"], p["controller.tau"]) for p in points]
    assert rows[:2] == kept  # byte-for-byte the same values, run_s included
    # a third run does nothing
    third = CountingRunner()
    res = run_sweep(points, out=out, scenario="fig6", models_dir=models_dir, executor=SerialExecutor(third),
                    stop_time=STOP, progress=False)
    assert third.calls == [] and res.skipped == 6
    # another stop time is another row key: nothing is skipped
    fourth = CountingRunner()
    res = run_sweep(points[:1], out=out, scenario="fig6", models_dir=models_dir,
                    executor=SerialExecutor(fourth), stop_time=1.0, progress=False)
    assert len(fourth.calls) == 1 and res.skipped == 0
    assert len(read_table(out)[1]) == 7


def test_invalid_parameter_name_fails_before_any_run(models_dir, tmp_path, capsys):
    runner = CountingRunner()
    out = tmp_path / "bad.csv"
    points = [{"controller.eps": 0.2}, {"controller.epsilon": 0.2}]
    with pytest.raises(SweepDefinitionError, match="controller.epsilon") as err:
        run_sweep(points, out=out, scenario="fig6", models_dir=models_dir, executor=SerialExecutor(runner),
                  progress=False)
    assert "'eps'" in str(err.value)  # the close match is offered
    assert runner.calls == [] and not out.exists()
    # an output is not settable, an input is driven by the loop: both refused up front
    for name in ("controller.E_obs", "plant.f_cmd"):
        with pytest.raises(SweepDefinitionError, match=name):
            run_sweep([{name: 1.0}], out=out, scenario="fig6", models_dir=models_dir,
                      executor=SerialExecutor(runner), progress=False)
    assert runner.calls == [] and not out.exists()
    # the command line: exit status 2, the name in the message, no table written
    rc = tdpa_main(["--models", str(models_dir), "sweep", "fig6", "--grid", "plant.k_wal=5e4,9e4",
                    "--grid", "controller.tau=0.001,0.01", "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "'plant.k_wal'" in err and "'k_wall'" in err  # names it and suggests the right one
    assert not out.exists()


def test_cli_sweep_on_an_external_dask_scheduler(models_dir, tmp_path, capsys):
    from dask.distributed import Client, LocalCluster

    out = tmp_path / "remote.csv"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster:
        rc = tdpa_main(["--models", str(models_dir), "sweep", "fig6",
                        "--grid", "controller.eps=0.2,20", "--grid", "controller.tau=0.001,0.01",
                        "--stop-time", str(STOP), "--scheduler", cluster.scheduler_address,
                        "--out", str(out), "--plot", "--quiet"])
        printed = capsys.readouterr().out
        assert rc == 0, printed
        with Client(cluster) as client:
            worker_pids = set(client.run(os.getpid).values())
    assert f"on the Dask cluster at {cluster.scheduler_address} (2 workers)" in printed
    with out.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and all(r["error"] == "" for r in rows)
    pids = {int(r["worker"].rsplit(":", 1)[1]) for r in rows}
    assert len(worker_pids) == 2 and pids <= worker_pids  # run by the cluster's own workers
    _, parsed = read_table(out)
    for r in parsed:
        point = {"controller.eps": r["controller.eps"], "controller.tau": r["controller.tau"]}
        assert _metrics(r) == _one_by_one(models_dir, point), point
    for stem in ("bounces", "pc_onset", "free_motion_pc", "settled"):
        png = tmp_path / f"remote-{stem}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png


def test_ctrl_c_stops_a_serial_sweep_keeps_finished_rows_and_a_rerun_runs_the_rest(
        models_dir, tmp_path, monkeypatch, capsys):
    """A SIGINT that arrives while the plant's doStep runs (``--workers 0``: the FMUs'
    Python runs in this process) stops the sweep with exit 130 (not a fatal FMU status and an
    error row): the finished rows are kept, the interrupted point is not recorded, and the rerun
    runs exactly the points that are missing."""
    import signal
    import sys

    import tdpa.sweep.executors as executors

    calls, fired = [], []

    def runner(job, blobs):
        calls.append(job.index)
        if len(calls) == 2 and not fired:  # the first run loaded the plant's module
            plant = sys.modules["ExcaliburWall"].ExcaliburWall
            original = plant.do_step

            def interrupting_do_step(self, current_time, step_size):
                if current_time >= 0.1 and not fired:
                    fired.append(current_time)
                    os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C, handled inside this doStep
                    sum(range(1000))
                return original(self, current_time, step_size)

            monkeypatch.setattr(plant, "do_step", interrupting_do_step)
        return run_job(job, blobs)

    monkeypatch.setattr(executors, "run_job", runner)
    out = tmp_path / "serial.csv"
    argv = ["--models", str(models_dir), "sweep", "fig6", "--grid", "controller.eps=0.02,0.2,2",
            "--stop-time", str(STOP), "--workers", "0", "--out", str(out), "--quiet"]
    assert tdpa_main(argv) == 130
    assert fired and "interrupted" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored
    _, kept = read_table(out)
    assert calls == [0, 1]  # stopped: the third point never started
    assert [r["controller.eps"] for r in kept] == [0.02]  # the interrupted point is not there
    assert all(r["error"] is None for r in kept)
    calls.clear()
    assert tdpa_main(argv) == 0
    assert sorted(calls) == [1, 2]  # only the missing points ran
    _, rows = read_table(out)
    assert [r["controller.eps"] for r in rows] == [0.02, 0.2, 2] and rows[0] == kept[0]
    assert all(r["error"] is None for r in rows)
    for point in ({"controller.eps": 0.2}, {"controller.eps": 2}):  # and they are real runs
        assert _metrics(next(r for r in rows if r["controller.eps"] == point["controller.eps"])) == \
            _one_by_one(models_dir, point)


def test_out_folder_gets_the_default_table_name_and_units_come_from_the_fmus(models_dir, tmp_path):
    res = run_sweep([{"controller.eps": 0.2, "plant.k_wall": 9e4}], out=tmp_path, scenario="fig6",
                    models_dir=models_dir, executor=SerialExecutor(), stop_time=0.1, progress=False)
    assert res.table_path == tmp_path / "sweep-fig6.csv" and res.table_path.is_file()
    # the units of the model descriptions (modelDescription.xml unit=), not a table in the sweep
    assert res.units == {"controller.eps": "N", "plant.k_wall": "N/m"}


def test_generated_grid_values_are_rounded_to_12_digits_in_the_table(models_dir, tmp_path):
    axes = parse_grid(["controller.tau=lin:0.001:0.003:3"])
    assert axes["controller.tau"] == [0.001, 0.002, 0.003]  # linspace gives 0.0030000000000000001
    # a product such as eps = f * F_MAX (1e-7 * 200 = 2.0000000000000002e-05) is rounded when run
    res = run_sweep([{"controller.eps": 1e-7 * 200}], out=tmp_path / "r.csv", scenario="fig6",
                    models_dir=models_dir, executor=SerialExecutor(), stop_time=0.1, progress=False)
    assert res.rows[0]["controller.eps"] == 2e-05
    line = (tmp_path / "r.csv").read_text().splitlines()[1]
    assert line.split(",")[:4] == ["fig6", "0.1", "gauss-seidel", "2e-05"]


def test_points_csv_is_read_with_the_one_table_reader(tmp_path, monkeypatch):
    """--list files are read by tdpa.master.results.read_table (the one CSV format: a table written by
    results.write_table reads back bit-exactly, Booleans 1/0); blank rows are skipped, a short
    row, a missing value or a bad value is an error naming the file (and the line)."""
    import tdpa.sweep.points as sweep_points
    from tdpa.master.results import read_table as real_read_table
    from tdpa.master.results import write_table
    from tdpa.sweep import read_points_csv

    calls = []
    monkeypatch.setattr(sweep_points, "read_table", lambda *a, **k: calls.append(a) or real_read_table(*a, **k))
    path = tmp_path / "points.csv"
    points = [{"scenario": "fig6", "controller.eps": 0.1 + 0.2, "controller.reset_enabled": True,
               "plant.delay_samples": 3},
              {"scenario": "fig5", "controller.eps": 2e-05, "controller.reset_enabled": False,
               "plant.delay_samples": 0}]
    write_table(path, list(points[0]), points)
    assert path.read_text().startswith('"scenario","controller.eps"')  # the one format's quoted header
    got = read_points_csv(path)
    assert calls and got == [{**p, "controller.reset_enabled": int(p["controller.reset_enabled"])} for p in points]
    assert got[0]["controller.eps"] == 0.30000000000000004 and type(got[0]["plant.delay_samples"]) is int
    # hand-written: unquoted header with blanks, true/false, blank lines skipped
    path.write_text(" controller.eps , controller.reset_enabled\n0.2, true\n\n,\n1e-3,False\n")
    assert read_points_csv(path) == [{"controller.eps": 0.2, "controller.reset_enabled": True},
                                     {"controller.eps": 0.001, "controller.reset_enabled": False}]
    for text, message in [
        ("", "the file is empty"),
        ("controller.eps\n", "no rows"),
        ("eps\n0.1\n", "parameter 'eps' must be instance.variable"),
        ("controller.eps,controller.eps\n1,2\n", "repeated column names"),
        ("controller.eps,controller.tau\n0.1,0.01\n0.2\n", "1 of 2 rows do not have 2 values"),
        ("controller.eps,controller.tau\n0.1,0.01\n\n0.2,abc\n", "line 4: value 'abc' is not a number"),
        ("controller.eps,controller.tau\n0.1,\n", "line 2: value '' is not a number"),
    ]:
        path.write_text(text)
        with pytest.raises(SweepDefinitionError, match=message):
            read_points_csv(path)


def test_a_sweep_too_long_to_keep_in_memory_records_the_error_without_a_traceback(models_dir, tmp_path,
                                                                                capsys):
    """`tdpa sweep ... --stop-time 1e9` would not fit in memory: the master refuses the run before
    NumPy's allocator is reached, and the sweep records that in the row, as for an off-grid
    --stop-time."""
    out = tmp_path / "long.csv"
    rc = tdpa_main(["--models", str(models_dir), "sweep", "fig6", "--grid", "controller.eps=0.1", "--workers",
                    "0", "--stop-time", "1e9", "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert rc == 0 and "Traceback" not in captured.err + captured.out
    (row,) = read_table(out)[1]
    assert row["error"].startswith("SystemDefinitionError: stop_time=1000000000.0: 1000000000000 steps")
    assert "keep_in_memory=False" in row["error"]
