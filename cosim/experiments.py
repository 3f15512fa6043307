"""Run scenarios of :mod:`tdpa.scenarios` through the generic FMPy master on the built FMUs."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .master import FmuSpec, System, connect, simulate_system
from .metrics import RunMetrics, run_metrics
from .scenarios import CONNECTIONS, ORDER, Scenario, get_scenario, split_name

__all__ = ["FMU_FILES", "closed_loop_system", "ScenarioRun", "run_scenario", "x_wall_of"]

# instance name -> FMU file in the models folder
FMU_FILES: dict[str, str] = {"plant": "ExcaliburWall.fmu", "controller": "PassivityController.fmu"}


def closed_loop_system(models_dir: Path | str, start_values: Mapping[str, object] | None = None) -> System:
    """The two-FMU loop of the paper with ``{"instance.variable": value}`` start values."""
    models_dir = Path(models_dir)
    per_instance: dict[str, dict] = {name: {} for name in FMU_FILES}
    for key, value in (start_values or {}).items():
        inst, var = split_name(key)
        per_instance[inst][var] = value
    fmus = [FmuSpec(path=models_dir / FMU_FILES[name], instance_name=name, start_values=per_instance[name])
            for name in ORDER]
    return System(fmus=fmus, connections=[connect(c) for c in CONNECTIONS])


def x_wall_of(start_values: Mapping[str, object]) -> float:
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
                 output_file: Path | str | None = None) -> ScenarioRun:
    """Run one scenario through the master.

    Args:
        scenario: a :class:`Scenario` or its name.
        models_dir: folder holding ExcaliburWall.fmu and PassivityController.fmu.
        overrides: more start values, ``{"plant.k_wall": 70e3}``; they win over the scenario's.
        coupling: ``"gauss-seidel"`` or ``"jacobi"``; default: the scenario's.
        stop_time: run length [s]; default: the scenario's.
        record: columns to record (default: every output of both FMUs).
        output_file: also write the result as an fmpy-style CSV here.
    """
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    changes = {}
    if coupling is not None:
        changes["coupling"] = coupling
    if stop_time is not None:
        changes["stop_time_s"] = float(stop_time)
    sc = sc.with_values(overrides or {}, **changes)
    result = simulate_system(
        closed_loop_system(models_dir, sc.start_values),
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
