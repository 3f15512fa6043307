"""Run scenarios of :mod:`tdpa.scenarios` through the generic FMPy master on the built FMUs."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .master import FmuSpec, System, connect, simulate_system
from .metrics import RunMetrics, run_metrics
from .scenarios import CONNECTIONS, ORDER, Scenario, get_scenario, split_name

__all__ = ["FMU_FILES", "CONTROLLER_FILES", "fmu_files", "loop_fmu_files", "loop_system", "closed_loop_system",
           "ScenarioRun", "run_scenario", "x_wall_of", "PLANT_FILES"]

# instance name -> FMU file in the models folder
FMU_FILES: dict[str, str] = {"plant": "ExcaliburWall.fmu", "controller": "PassivityController.fmu"}


# --controller / --plant: the pythonfmu FMU (default) or the native C one (same variables, same numbers)
CONTROLLER_FILES: dict[str, str] = {"python": "PassivityController.fmu",
                                    "native": "PassivityControllerNative.fmu"}
PLANT_FILES: dict[str, str] = {"python": "ExcaliburWall.fmu", "native": "ExcaliburWallNative.fmu"}


def fmu_files(controller: str = "python", plant: str = "python") -> dict[str, str]:
    """:data:`FMU_FILES` with the controller and plant FMUs chosen by ``controller`` and
    ``plant`` ("python" or "native" each)."""
    for what, choice, table in (("controller", controller, CONTROLLER_FILES), ("plant", plant, PLANT_FILES)):
        if choice not in table:
            raise ValueError(f"unknown {what} {choice!r}; choose one of {', '.join(table)}")
    return {**FMU_FILES, "controller": CONTROLLER_FILES[controller], "plant": PLANT_FILES[plant]}


def loop_fmu_files(models_dir: Path | str = "models", controller: str = "python",
                   plant: str = "python") -> dict[str, Path]:
    """``{instance: FMU file}`` of the loop in ``models_dir``, in coupling order, with the
    FMUs chosen by ``controller`` and ``plant`` (:func:`fmu_files`)."""
    files = fmu_files(controller, plant)
    return {name: Path(models_dir) / files[name] for name in ORDER}


def loop_system(fmu_files: Mapping[str, Path | str],
                start_values: Mapping[str, object] | None = None) -> System:
    """The two-FMU loop of the paper on the given FMU files (``{instance: path}``), with
    ``{"instance.variable": value}`` start values.

    Every caller that builds the loop (``tdpa run``, the sweep's workers, the checks of its
    points) goes through here, so a choice of FMU files reaches them all. The instances are
    listed in the coupling order (:data:`tdpa.scenarios.ORDER`), the master's default order.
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
        controller: "python" (the pythonfmu controller) or "native" (the C one).
        plant: "python" (the pythonfmu plant) or "native" (the C one).
    """
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    changes = {}
    if coupling is not None:
        changes["coupling"] = coupling
    if stop_time is not None:
        changes["stop_time_s"] = float(stop_time)
    sc = sc.with_values(overrides or {}, **changes)
    result = simulate_system(
        closed_loop_system(models_dir, sc.start_values, controller=controller, plant=plant),
        stop_time=sc.stop_time_s,
        step_size=sc.step_size_s,
        coupling=sc.coupling,
        order=list(ORDER),
        record=list(record) if record is not None else None,
        output_file=output_file,
        # the FMUs log only refusals (bad parameter or input), so logging costs nothing per
        # step and a refusal's reason reaches the user in the error message
        debug_logging=True,
    )
    return ScenarioRun(sc, result, run_metrics(result, x_wall_m=x_wall_of(sc.start_values)))
