"""The 3-axis closed loop: the ExcaliburBlocks plant and the PassivityController3 M-port PO/PC.

Its wiring as data (connections, coupling order), the scenarios of the multi-axis study (hits on a
block's face, edge and corner, and sliding along a face, each with the summed and the per-axis PO,
with and without the reset), the system for the generic master, and the same loop run on the
cores directly (the reference the FMU path is checked against). Nothing here knows the master's
internals; the study is :mod:`tdpa.multiaxis_study`.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import numpy as np
from tdpa.fmu_src import tdpa_excalibur3_core as plant3
from tdpa.fmu_src import tdpa_multiaxis_core as ma
from tdpa.master import FmuSpec, System, connect
from tdpa.master.system import TimeGrid
from tdpa.scenarios import PAPER_RESET, Scenario
from tdpa.variables import split_name

__all__ = [
    "AXES",
    "PLANT_FMU",
    "CONTROLLER_FMU",
    "CONTROLLER_FMUS",
    "PLANT_FMUS",
    "CONNECTIONS",
    "ORDER",
    "GEOMETRIES",
    "VARIANTS",
    "SCENARIOS",
    "get_scenario",
    "system",
    "split_start_values",
    "reference_columns",
    "run_reference",
]

AXES = plant3.AXES
PLANT_FMU = "ExcaliburBlocks.fmu"
CONTROLLER_FMU = "PassivityController3.fmu"
# the controller FMU of each kind: pythonfmu, or the native C twin (same numbers bit for bit)
CONTROLLER_FMUS = {"python": CONTROLLER_FMU, "native": "PassivityController3Native.fmu"}
# the plant FMU of each kind: pythonfmu, or the native C twin (same numbers bit for bit)
PLANT_FMUS = {"python": PLANT_FMU, "native": "ExcaliburBlocksNative.fmu"}
# per axis, the one-axis loop's wiring: the PO observes VE + HC + PC on every axis
CONNECTIONS: tuple[str, ...] = tuple(
    c for a in AXES for c in (f"plant.v_{a} -> controller.v_{a}", f"plant.f_ve_{a} -> controller.f_ve_{a}",
                              f"plant.f_hc_{a} -> controller.f_hc_{a}",
                              f"plant.f_reset_noise_{a} -> controller.f_reset_noise_{a}",
                              f"controller.f_out_{a} -> plant.f_cmd_{a}"))
ORDER: tuple[str, ...] = ("plant", "controller")
SPEED_M_S = 0.2  # the paper's approach speed
GAP_M = 0.003  # start distance from the surface along each axis the hit crosses
PUSH_M = 0.025  # operator's equilibrium behind the surface along those axes (5 N per axis)


def _hit(direction: tuple, corner: tuple) -> dict:
    """Start values of a hit at :data:`SPEED_M_S` along ``direction`` (unit vector, x y z) on the
    point ``corner`` of the block surface: start :data:`GAP_M` outside it along each axis the hit
    crosses, equilibrium :data:`PUSH_M` inside."""
    values = {}
    for i, a in enumerate(AXES):
        d = direction[i]
        sign = 0.0 if d == 0.0 else math.copysign(1.0, d)
        values[f"plant.v0_{a}"] = SPEED_M_S * d
        values[f"plant.x0_{a}"] = corner[i] - sign * GAP_M
        values[f"plant.x_eq_{a}"] = corner[i] + sign * PUSH_M
    return values


_S2, _S3 = 1.0 / math.sqrt(2.0), 1.0 / math.sqrt(3.0)
# geometry name -> (description, start values); block 1 is the default 40 mm cube, its x_min face at x = 0
GEOMETRIES: dict[str, tuple[str, dict]] = {
    "face": ("straight hit on the x_min face at 200 mm/s (the one-axis experiment)", {}),
    "oblique": ("hit on the x_min face at 45 deg in the x-y plane, 200 mm/s",
                {**_hit((_S2, _S2, 0.0), (0.0, -0.01, 0.0)), "plant.x_eq_y": 0.0}),
    "edge": ("hit on the edge x_min/y_max along its bisector, 200 mm/s", _hit((_S2, -_S2, 0.0), (0.0, 0.02, 0.0))),
    "corner": ("hit on the corner x_min/y_max/z_max along its diagonal, 200 mm/s",
               _hit((_S3, -_S3, -_S3), (0.0, 0.02, 0.02))),
    "slide": ("50 mm/s onto the x_min face, then the hand drags the handle 30 mm along y across it",
              {"plant.v0_x": 0.05, "plant.x0_y": -0.015, "plant.x_eq_y": 0.015}),
}
# variant name -> (description, controller start values)
VARIANTS: dict[str, tuple[str, dict]] = {
    "summed": ("one PO over the sum of the ports, PC along v; no reset", {"controller.po_mode": ma.PO_SUMMED}),
    "summed-reset": ("summed PO with the reset (eps = 0.2 N on |f_ve|, tau = 10 ms)",
                     {"controller.po_mode": ma.PO_SUMMED, **PAPER_RESET}),
    "per-axis": ("one PO/PC per axis; no reset", {"controller.po_mode": ma.PO_PER_AXIS}),
    "per-axis-reset": ("one PO/PC per axis with the reset on each axis's force",
                       {"controller.po_mode": ma.PO_PER_AXIS, **PAPER_RESET}),
}
SCENARIOS: dict[str, Scenario] = {
    f"{g}/{v}": Scenario(f"{g}/{v}", f"{gd}; {vd}", {**gv, **vv})
    for g, (gd, gv) in GEOMETRIES.items() for v, (vd, vv) in VARIANTS.items()
}


def get_scenario(name: str) -> Scenario:
    """The named multi-axis scenario (``geometry/variant``); a clear error lists the known names."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise KeyError(f"unknown multi-axis scenario {name!r}; known: {', '.join(SCENARIOS)}") from None


def _per_instance(start_values: Mapping[str, object] | None) -> dict[str, dict]:
    out: dict[str, dict] = {name: {} for name in ORDER}
    for key, value in (start_values or {}).items():
        inst, var = split_name(key)
        if inst not in out:
            raise KeyError(f"start value {key!r}: no instance {inst!r} (known: {', '.join(ORDER)})")
        out[inst][var] = value
    return out


def system(models_dir: Path | str = "models", start_values: Mapping[str, object] | None = None, *,
           controller: str = "python", plant: str = "python") -> System:
    """The 3-axis loop on the FMUs in ``models_dir`` with ``{"instance.variable": value}`` start
    values, instances in coupling order; ``controller`` is a key of :data:`CONTROLLER_FMUS`,
    ``plant`` one of :data:`PLANT_FMUS`."""
    if controller not in CONTROLLER_FMUS:
        raise KeyError(f"unknown controller {controller!r}; known: {', '.join(CONTROLLER_FMUS)}")
    if plant not in PLANT_FMUS:
        raise KeyError(f"unknown plant {plant!r}; known: {', '.join(PLANT_FMUS)}")
    files = {"plant": PLANT_FMUS[plant], "controller": CONTROLLER_FMUS[controller]}
    per = _per_instance(start_values)
    return System(fmus=[FmuSpec(Path(models_dir) / files[n], n, per[n]) for n in ORDER],
                  connections=[connect(c) for c in CONNECTIONS])


def split_start_values(start_values: Mapping[str, object] | None) -> tuple:
    """``(plant params, controller params)``, validated, from ``{"instance.variable": value}``."""
    per = _per_instance(start_values)
    p = plant3.Excalibur3Params.from_fmu_values(per["plant"]).validate()
    unknown = [k for k in per["controller"] if k not in {s.name for s in ma.PARAMETER_SPECS}]
    if unknown:
        raise ma.PassivityParameterError(unknown[0], per["controller"][unknown[0]], "is not a controller parameter")
    c = ma.MultiAxisParams(**per["controller"]).validate()
    return p, c


def reference_columns() -> tuple[str, ...]:
    """``plant.*`` and ``controller.*`` output columns of the loop, in the FMUs' output order."""
    p = plant3.Excalibur3Params()
    po = plant3.outputs_of(p, plant3.initial_state(p)).as_fmu_outputs()
    c = ma.MultiAxisParams()
    co = ma.initial_outputs(ma.initial_state(c)).as_fmu_outputs()
    return tuple(f"plant.{k}" for k in po) + tuple(f"controller.{k}" for k in co)


def run_reference(start_values: Mapping[str, object] | None = None, *, stop_time: float = 3.0,
                  step_size: float = 1e-3) -> np.ndarray:
    """The 3-axis loop on the cores, Gauss-Seidel as the master runs it (row 0: the plant's
    initial outputs and the controller's initial outputs; step k: the plant over [t_k, t_k+1]
    holding the controller's row-k force, then the controller on the plant's fresh outputs).
    Returns a structured array with ``time`` and :func:`reference_columns`."""
    p, c = split_start_values(start_values)
    n_steps = int(round(stop_time / step_size))
    columns = reference_columns()
    dtype = [("time", "f8")] + [(n, "?" if n.endswith(("in_contact", "reset_active")) else "f8") for n in columns]
    out = np.zeros(n_steps + 1, dtype=dtype)
    grid = TimeGrid(0.0, step_size, n_steps)
    ps = plant3.initial_state(p, step_size)
    po = plant3.outputs_of(p, ps)
    cs = ma.initial_state(c, 3)
    co = ma.initial_outputs(cs)

    def record(k):
        row = out[k]
        row["time"] = grid.time(k)
        for prefix, values in (("plant", po.as_fmu_outputs()), ("controller", co.as_fmu_outputs())):
            for name, value in values.items():
                row[f"{prefix}.{name}"] = value

    record(0)
    for k in range(n_steps):
        ps, po = plant3.plant3_step(p, ps, f_cmd=co.f_out, h=step_size)
        cs, co = ma.multiaxis_step(c, cs, v=po.v, f_ve=po.f_ve, f_hc=po.f_hc, f_reset_noise=po.f_reset_noise,
                                   dt=step_size)
        record(k + 1)
    return out
