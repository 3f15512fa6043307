"""The paper's closed loop as data: instances, FMU files, connections, coupling order, and the
columns the metrics read.

Everything that builds or packs the loop reads it here: the runs and sweeps
(:func:`tdpa.experiments.loop_system`), the SSP package and the FMI 3 container
(:mod:`tdpa.build.ssp`, :mod:`tdpa.build.container`). No import of the master or of the FMUs'
code, so packaging never loads the co-simulation.
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["INSTANCES", "CONNECTIONS", "ORDER", "FMU_FILES", "CONTROLLER_FILES", "PLANT_FILES", "fmu_files",
           "loop_fmu_files", "METRIC_INPUTS"]

# the instances, named as in the start values ("controller.eps", "plant.k_wall")
INSTANCES: tuple[str, ...] = ("controller", "plant")

# The closed loop of Fig. 2 / Section IV: the PO observes VE + HC + PC.
CONNECTIONS: tuple[str, ...] = (
    "plant.v -> controller.v",
    "plant.f_ve -> controller.f_ve",
    "plant.f_hc -> controller.f_hc",
    # 0.0 unless the plant's reset_noise is set (Table 1 reading I3); always connected, because an
    # unconnected input would be mis-wired by fmpy 0.3.32's SSP reader
    "plant.f_reset_noise -> controller.f_reset_noise",
    "controller.f_out -> plant.f_cmd",
)
# Gauss-Seidel order: the plant steps, then the controller samples its fresh outputs and its
# force is held by the plant over the next step (the real read-compute-write 1 kHz loop).
ORDER: tuple[str, ...] = ("plant", "controller")

# instance name -> FMU file in the models folder
FMU_FILES: dict[str, str] = {"plant": "ExcaliburWall.fmu", "controller": "PassivityController.fmu"}

# --controller: the pythonfmu controller (default), the native C one as FMI 2.0 or as FMI 3.0
# (same variables, same numbers)
CONTROLLER_FILES: dict[str, str] = {"python": "PassivityController.fmu",
                                    "native": "PassivityControllerNative.fmu",
                                    "fmi3": "PassivityControllerFMI3.fmu"}
# --plant: the pythonfmu plant (default), the native C one as FMI 2.0 or as FMI 3.0
PLANT_FILES: dict[str, str] = {"python": "ExcaliburWall.fmu", "native": "ExcaliburWallNative.fmu",
                               "fmi3": "ExcaliburWallFMI3.fmu"}

# what tdpa.metrics.run_metrics reads; recording only these keeps a sweep run cheap (the metrics
# are the same)
METRIC_INPUTS: tuple[str, ...] = (
    "plant.in_contact", "plant.f_ve", "plant.f_applied", "plant.x_true",
    "controller.f_pc", "controller.E_obs", "controller.E_pc", "controller.reset_count",
)


def fmu_files(controller: str = "python", plant: str = "python") -> dict[str, str]:
    """:data:`FMU_FILES` with the controller and plant FMUs chosen by ``controller`` (a key of
    :data:`CONTROLLER_FILES`) and ``plant`` (a key of :data:`PLANT_FILES`)."""
    for what, choice, table in (("controller", controller, CONTROLLER_FILES), ("plant", plant, PLANT_FILES)):
        if choice not in table:
            raise ValueError(f"unknown {what} {choice!r}; choose one of {', '.join(table)}")
    return {**FMU_FILES, "controller": CONTROLLER_FILES[controller], "plant": PLANT_FILES[plant]}


def loop_fmu_files(models_dir: Path | str = "models", controller: str = "python",
                   plant: str = "python") -> dict[str, Path]:
    """``{instance: FMU file}`` of the loop in ``models_dir``, in coupling order, with the FMUs
    chosen by ``controller`` and ``plant`` (:func:`fmu_files`)."""
    files = fmu_files(controller, plant)
    return {name: Path(models_dir) / files[name] for name in ORDER}
