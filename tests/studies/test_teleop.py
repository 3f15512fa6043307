"""The teleoperator: stability with and without two-port TDPA, the FMU system equal to its cores bit
for bit, and the two-port invariant checker failing every mutant (PC removed on one side, peer
energy used without delay, input and output energy not split)."""
from __future__ import annotations

import shutil
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from tdpa import cli
from tdpa import teleop as T
from tdpa.build import fmus as build
from tdpa.fmu_src import tdpa_twoport_core as core
from tdpa.kit import twoport as kit
from tdpa.teleop_reference import simulate_cores

NOT_SPLIT = ("W = E_peer - state.E_out - out_raw", "W = E_peer - (state.E_out - state.E_in) - out_raw")


@pytest.fixture(scope="module")
def teleop_models(teleop_fmus) -> Path:
    return teleop_fmus


def metrics(case, **kw):
    return T.case_metrics(case, simulate_cores(case, **kw))


def test_without_tdpa_contact_goes_unstable_beyond_a_delay_with_it_it_is_stable():
    # the boundary from both sides: 15 ms settles, 20 ms does not
    off_15, off_20 = (metrics(T.TeleopCase(f"{d}", d, False, stop_time=3.0)) for d in (0.015, 0.02))
    assert off_15["settles"] == "yes" and off_15["force_swing_N"] < 0.5 and off_15["peak_force_N"] < 30.0
    assert off_20["settles"] == "NO" and off_20["force_swing_N"] > 20.0 and off_20["channel_energy_J"] > 1.0
    assert off_20["invariant"].startswith("violated")  # the check sees the channel generate energy
    for delay, stop in ((0.05, 2.5), (0.2, 4.0)):
        on = metrics(T.TeleopCase(f"{delay}", delay, True, stop_time=stop))
        assert on["settles"] == "yes" and on["contact"] == "yes" and on["invariant"] == "holds", on
        assert on["channel_energy_J"] < 1e-15 and on["peak_force_N"] < 20.0


@pytest.mark.parametrize("controller", ["python", "native"])
def test_fmu_system_equals_its_cores_bit_for_bit(teleop_models, controller):
    if not (teleop_models / T.CONTROLLER_FILES[controller]).exists():
        pytest.skip("no C compiler: the native two-port controller was not built")
    case = T.TeleopCase("jitter+loss", 0.05, True, jitter=0.02, loss=0.1, stop_time=0.6)
    fmus, cores = T.run_case(case, teleop_models, controller=controller), simulate_cores(case)
    assert fmus.shape[0] == 601
    for column in T.RECORD:
        assert np.array_equal(np.asarray(fmus[column], dtype=float), cores[column]), column
    assert cores["slave_pc.pc_active"].any() and cores["channel.lost_forward"][-1] > 30


def test_a_run_with_the_peer_energy_undelayed_fails_the_invariant(teleop_models):
    case = T.TeleopCase("50 ms", 0.05, True, stop_time=0.6)
    wrong = [c for c in T.CONNECTIONS if not c.endswith("slave_pc.E_peer_recv")] + [T.UNDELAYED_SLAVE_ENERGY]
    bad = kit.invariant_report(T.port_signals(T.run_case(case, teleop_models, connections=wrong)), dt=1e-3)
    assert not bad.passed and bad.side == "slave_pc", bad.summary
    cores_bad = simulate_cores(case, undelayed_slave_energy=True)
    assert kit.invariant_report(T.port_signals(cores_bad), dt=1e-3).sample == bad.sample
    good = kit.invariant_report(T.port_signals(simulate_cores(case)), dt=1e-3)
    assert good.passed, good.summary


def mutant_core(old: str, new: str):
    """An edited copy of the two-port core, as a module."""
    text = Path(core.__file__).read_text()
    assert text.count(old) == 1
    module = types.ModuleType("tdpa.fmu_src._twoport_mutant")
    module.__dict__.update(__package__="tdpa.fmu_src", __file__=core.__file__)
    sys.modules[module.__name__] = module
    exec(compile(text.replace(old, new), module.__name__, "exec"), module.__dict__)
    return module


@pytest.mark.parametrize("mutant, failing_side", [
    ("none", None), ("slave PC removed", "slave"), ("master PC removed", "master"),
    ("peer energy undelayed", "slave"), ("in and out not split", "master"), ("limits", None)])
def test_invariant_check_fails_each_mutant(mutant, failing_side):
    module = mutant_core(*NOT_SPLIT) if mutant == "in and out not split" else core
    pm = {"pc_enabled": mutant != "master PC removed", **(kit.LIMITED[0] if mutant == "limits" else {})}
    ps = {"pc_enabled": mutant != "slave PC removed", **(kit.LIMITED[1] if mutant == "limits" else {})}
    master, slave = kit.CoreSide(module, {"side": 0, **pm}, 1e-3), kit.CoreSide(module, {"side": 1, **ps}, 1e-3)
    wiring = "undelayed" if mutant == "peer energy undelayed" else "delayed"
    signals = kit.drive_pair(master, slave, delay=20, wiring=wiring)
    report = kit.invariant_report(signals, dt=1e-3)
    if failing_side is None:
        assert report.passed, report.summary
        if mutant == "limits":  # the limits did leave dissipation undelivered, and it is reported
            assert signals["slave"]["E_undelivered"][-1] > 1e-3
    else:
        assert not report.passed and report.side == failing_side, report.summary


def test_kit_passes_the_fmu_found_by_its_variables_and_fails_a_mutant_fmu(teleop_models, tmp_path, monkeypatch,
                                                                           capsys):
    fmu = teleop_models / "TwoPortController.fmu"
    assert kit.is_two_port(fmu) and not kit.is_two_port(teleop_models / "PassivityController.fmu")
    assert cli.main(["check", str(fmu)]) == 0  # found by its variables, no --two-port needed
    assert "5 of 5 two-port checks passed" in capsys.readouterr().out
    src = tmp_path / "fmu_src"
    src.mkdir()
    for path in build._source_files("TwoPortController"):
        shutil.copy(path, src / path.name)
    text = (src / "tdpa_twoport_core.py").read_text()
    (src / "tdpa_twoport_core.py").write_text(text.replace(*NOT_SPLIT))
    monkeypatch.setattr(build, "SRC_DIR", src)
    mutant = tmp_path / "TwoPortController.fmu"
    build._build_one("TwoPortController", mutant)
    report = kit.run_twoport_kit(mutant, steps=300)
    failed = {check for check, ok, _ in report.results if not ok}
    assert failed == {"invariant", "invariant_limits", "invariant_no_delay"}, report.results


def test_teleop_fmus_refuse_bad_parameters_naming_them(teleop_models, open_fmu):
    for name, parameter, value in (("DelayChannel", "delay", 3.0), ("SlaveWall", "k_env", -1.0),
                                   ("TwoPortController", "side", 5)):
        fmu = open_fmu(teleop_models / f"{name}.fmu")
        assert fmu.initialize({parameter: value}) != 0
        assert any(f"parameter {parameter} = {value!r}" in m for m in fmu.error_messages()), fmu.error_messages()


def test_channel_and_slave_fmus_refuse_bad_input_and_restore_their_state(teleop_models, open_fmu):
    for name, inputs, bad in (("DelayChannel", {"v": 0.1, "E_in_master": 1e-3, "f": 2.0, "E_in_slave": 0.0}, "f"),
                              ("SlaveWall", {"v_cmd": 0.1}, "v_cmd")):
        fmu = open_fmu(teleop_models / f"{name}.fmu")
        assert fmu.initialize({"delay": 0.005, "loss": 0.3} if name == "DelayChannel" else {}) == 0
        outputs = [v.name for v in fmu.md.modelVariables if v.causality == "output"]
        for k in range(5):
            fmu.set(inputs)
            assert fmu.step(k * 1e-3, 1e-3) == 0
        saved, before = fmu.fmu.getFMUstate(), fmu.get(outputs)
        fmu.set({**inputs, bad: float("nan")})
        assert fmu.step(5e-3, 1e-3) == 2  # fmi2Discard, naming the input
        assert any(f"input {bad} = nan" in m for m in fmu.error_messages()) and fmu.get(outputs) == before
        run = []
        for _ in range(2):  # the same 10 steps twice from the saved state: the same numbers
            fmu.fmu.setFMUstate(saved)
            for k in range(5, 15):
                fmu.set({key: value * (k % 3) for key, value in inputs.items()})
                assert fmu.step(k * 1e-3, 1e-3) == 0
            run.append(fmu.get(outputs))
        assert run[0] == run[1] and run[0] != before
        if name == "DelayChannel":  # a step other than dt is refused naming it
            assert fmu.step(15e-3, 2e-3) == 2
            assert any("input step_size = 0.002" in m for m in fmu.error_messages())


def test_study_writes_its_table_and_figure(teleop_models, tmp_path):
    cases = [T.TeleopCase("50 ms", 0.05, tdpa, stop_time=0.4) for tdpa in (False, True)]
    rows, written = T.study(teleop_models, tmp_path, cases=cases)
    assert [r["tdpa"] for r in rows] == ["off", "on"] and rows[1]["invariant"] == "holds"
    assert {p.name for p in written} == {"teleop.csv", "teleop.md", "teleop-50ms.png"}
    table = (tmp_path / "teleop.md").read_text().splitlines()
    assert len(table) == 4 and table[3].startswith("| 50 ms | on |")
