"""The closed loop run on the physics cores directly, with no FMI in between.

This is the reference the FMU path is checked against (tests) and the "no FMI" row of the
benchmark. It reproduces the master's sequence exactly: row 0 holds the plant's initial outputs
and the controller's start values; in Gauss-Seidel order each step k runs the plant over
[t_k, t_k+1] holding the controller's row-k force, then the controller samples the plant's fresh
outputs at t_k+1; in Jacobi order the controller samples the plant's row-k outputs instead.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
from tdpa.fmu_src import tdpa_excalibur_core as plant_core
from tdpa.fmu_src import tdpa_passivity_core as pc_core
from tdpa.master.system import TimeGrid
from tdpa.scenarios import check_start_values, split_name

__all__ = ["REFERENCE_COLUMNS", "split_start_values", "run_reference"]

REFERENCE_COLUMNS = (
    "plant.x", "plant.v", "plant.f_ve", "plant.f_hc", "plant.x_true", "plant.v_true",
    "plant.f_applied", "plant.E_actuator", "plant.in_contact",
    "controller.f_out", "controller.E_obs", "controller.alpha", "controller.f_pc",
    "controller.E_pc", "controller.reset_count", "controller.reset_active",
)


def split_start_values(start_values: Mapping[str, object]
                       ) -> tuple[plant_core.ExcaliburParams, pc_core.PassivityParams]:
    """``{"plant.k_wall": .., "controller.eps": ..}`` -> validated core parameter objects."""
    plant_vals, ctrl_vals = {}, {}
    for key, value in check_start_values(start_values).items():
        inst, var = split_name(key)
        (plant_vals if inst == "plant" else ctrl_vals)[var] = value
    p = plant_core.ExcaliburParams.from_fmu_values(plant_vals).validate()
    c = pc_core.PassivityParams(**ctrl_vals).validate()
    return p, c


def run_reference(start_values: Mapping[str, object] | None = None, *, stop_time: float = 3.0,
                  step_size: float = 1e-3, coupling: str = "gauss-seidel") -> np.ndarray:
    """Run the closed loop on the cores; returns a structured array with ``time`` and
    :data:`REFERENCE_COLUMNS` (the same names and row convention as the master's result)."""
    if coupling not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"coupling = {coupling!r}: expected 'gauss-seidel' or 'jacobi'")
    p, c = split_start_values(start_values or {})
    n_steps = int(round(stop_time / step_size))
    dtype = [("time", "f8")] + [(n, "?" if n.endswith(("in_contact", "reset_active")) else "f8")
                                for n in REFERENCE_COLUMNS]
    out = np.zeros(n_steps + 1, dtype=dtype)
    grid = TimeGrid(0.0, step_size, n_steps)  # the master's time column
    ps = plant_core.initial_state(p, step_size)
    po = plant_core.outputs_of(p, ps)
    cs = pc_core.initial_state()
    co = pc_core.initial_outputs(cs)
    f_out = 0.0

    columns = [(col, col.partition(".")[0] == "plant", col.partition(".")[2]) for col in REFERENCE_COLUMNS]

    def record(k):
        row = out[k]
        row["time"] = grid.time(k)
        for col, of_plant, name in columns:
            row[col] = getattr(po if of_plant else co, name)

    record(0)
    for k in range(n_steps):
        if coupling == "gauss-seidel":
            ps, po = plant_core.plant_step(p, ps, f_cmd=f_out, h=step_size)
            cs, co = pc_core.passivity_step(c, cs, v=po.v, f_ve=po.f_ve, f_hc=po.f_hc, dt=step_size)
        else:  # the controller samples the row-k outputs, the plant holds the row-k force
            cs, co = pc_core.passivity_step(c, cs, v=po.v, f_ve=po.f_ve, f_hc=po.f_hc, dt=step_size)
            ps, po = plant_core.plant_step(p, ps, f_cmd=f_out, h=step_size)
        f_out = co.f_out
        record(k + 1)
    return out
