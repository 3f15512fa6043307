"""Run scenarios of :mod:`tdpa.scenarios` through the generic FMPy master on the built FMUs."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from tdpa.loop import CONNECTIONS, ORDER, loop_fmu_files
from tdpa.master import FmuSpec, Master, System, connect
from tdpa.metrics import RunMetrics, run_metrics
from tdpa.scenarios import Scenario, get_scenario, split_name

__all__ = ["loop_system", "closed_loop_system", "run_arguments", "run_on", "ScenarioRun", "run_scenario",
           "x_wall_of"]

def loop_system(fmu_files: Mapping[str, Path | str],
                start_values: Mapping[str, object] | None = None) -> System:
    """The two-FMU loop of the paper on the given FMU files (``{instance: path}``), with
    ``{"instance.variable": value}`` start values.

    Every caller that builds the loop (``tdpa run``, the sweep's workers, the checks of its
    points) goes through here, so a choice of FMU files reaches them all. The instances are
    listed in the coupling order (:data:`tdpa.loop.ORDER`), the master's default order.
    """
    per_instance: dict[str, dict] = {name: {} for name in ORDER}
    for key, value in (start_values or {}).items():
        inst, var = split_name(key)
        per_instance[inst][var] = value
    fmus = [FmuSpec(path=fmu_files[name], instance_name=name, start_values=per_instance[name])
            for name in ORDER]
    return System(fmus=fmus, connections=[connect(c) for c in CONNECTIONS])


def closed_loop_system(models_dir: Path | str,
                       start_values: Mapping[str, object] | None = None, *,
                       controller: str = "python", plant: str = "python") -> System:
    """The two-FMU loop of the paper on the FMUs in ``models_dir`` with the controller and plant
    FMUs chosen by ``controller`` and ``plant`` (see :func:`loop_system`)."""
    return loop_system(loop_fmu_files(models_dir, controller, plant), start_values)


def x_wall_of(start_values: Mapping[str, object]) -> float:
    """The wall position [m] a run's metrics are measured from."""
    return float(start_values.get("plant.x_wall", 0.0))


@dataclass(frozen=True)
class ScenarioRun:
    """A finished run: the scenario as run (overrides applied), its recorded columns and metrics."""

    scenario: Scenario
    result: np.ndarray
    metrics: RunMetrics


def run_arguments(scenario: Scenario) -> dict:
    """The keyword arguments of :meth:`tdpa.master.Master.run` that run ``scenario``: its stop
    time, step, coupling, the loop's order and its start values."""
    return {"stop_time": scenario.stop_time_s, "step_size": scenario.step_size_s,
            "coupling": scenario.coupling, "order": list(ORDER), "start_values": dict(scenario.start_values)}


def run_on(master: Master, scenario: Scenario, *, record: Sequence[str] | None = None,
           output_file: Path | str | None = None) -> ScenarioRun:
    """Run ``scenario`` on a :class:`tdpa.master.Master` of the loop (:func:`loop_system`) and
    measure it: the one path from a scenario to a run (``tdpa run``, :func:`run_scenario` and the
    sweep's workers, which reuse one master for many runs)."""
    result = master.run(**run_arguments(scenario), record=list(record) if record is not None else None,
                        output_file=output_file)
    return ScenarioRun(scenario, result, run_metrics(result, x_wall_m=x_wall_of(scenario.start_values)))


def run_scenario(scenario: Scenario | str, *, models_dir: Path | str = "models",
                 overrides: Mapping[str, object] | None = None, coupling: str | None = None,
                 stop_time: float | None = None, record: Sequence[str] | None = None,
                 output_file: Path | str | None = None, controller: str = "python",
                 plant: str = "python") -> ScenarioRun:
    """Run one scenario through the master.

    Args:
        scenario: a :class:`Scenario` or its name.
        models_dir: folder holding ExcaliburWall.fmu and PassivityController.fmu.
        overrides: more start values, ``{"plant.k_wall": 70e3}``; they win over the scenario's.
        coupling: ``"gauss-seidel"`` or ``"jacobi"``; default: the scenario's.
        stop_time: run length [s]; default: the scenario's.
        record: columns to record (default: every output of both FMUs).
        output_file: also write the result as an fmpy-style CSV here.
        controller: a key of :data:`tdpa.loop.CONTROLLER_FILES` ("python": the pythonfmu
            controller, "native": the C one, "fmi3": the C one as FMI 3.0).
        plant: a key of :data:`tdpa.loop.PLANT_FILES` ("python", "native": the C one, "fmi3": the C
            one as FMI 3.0).
    """
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    changes = {}
    if coupling is not None:
        changes["coupling"] = coupling
    if stop_time is not None:
        changes["stop_time_s"] = float(stop_time)
    sc = sc.with_values(overrides or {}, **changes)
    # the FMUs log only refusals (bad parameter or input), so logging costs nothing per step and
    # a refusal's reason reaches the user in the error message
    with Master(loop_system(loop_fmu_files(models_dir, controller, plant)), debug_logging=True) as master:
        return run_on(master, sc, record=record, output_file=output_file)
