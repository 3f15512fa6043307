"""Each model's reference results: the cores alone on fixed input sequences.

:func:`write_reference_results` runs each core alone on its reference case and writes
``<model>/reference.csv`` (fmpy CSV format, row 0 = outputs after initialisation, row k = outputs
after sample k at time k*dT). The FMU tests check both the built FMU and the core against them.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from tdpa.build.common import FMU_NAMES, load_adapter
from tdpa.fmu_src import tdpa_excalibur_core as plant_core
from tdpa.fmu_src import tdpa_passivity_core as pc_core
from tdpa.master.results import write_table
from tdpa.master.system import TimeGrid

__all__ = ["controller_reference_case", "plant_reference_case", "reference_columns", "controller_reference_rows",
           "plant_outputs", "plant_reference_rows", "write_reference_results"]


def reference_columns(name: str) -> tuple[str, ...]:
    """Columns of ``<name>/reference.csv``: ``time`` and the FMU's outputs in registration order."""
    return ("time", *load_adapter(name).OUTPUT_NAMES)


def controller_reference_case() -> dict:
    """The fixed controller test sequence: 200 samples at 1 kHz, reset on, f_max = 30 N.

    - n = 0..29, free-space approach: v = 0.2 m/s, f_ve = 0, f_hc = -1 N (friction compensation
      opposes v, so the network generates energy): the PC fires until the reset rule (10 quiet
      samples) zeroes the PO.
    - n = 30..129, contact: position x = 1.5 mm + 1 mm sin(2 pi 20 t'), v by backward difference,
      f_ve = 20 kN/m x two samples late (a delayed spring generates energy; f_ve >= 10 N, so no
      reset). The PC fires; where f_ve > f_max its force is clipped (n = 55, 56) and the debt left
      is still there while the device stops (t' frozen, v = 0 for n = 57..59).
    - n = 130..199, release: f_ve = 0, v = -0.1 m/s with f_hc = +1 N until n = 179, then v = 0,
      f_hc = 0; the reset fires again.
    """
    dt = 1e-3
    k_wall = 20e3
    hold = (56, 59)  # t' frozen over [56, 59): v = 0 for n = 57..59
    v, f_ve, f_hc = [], [], []

    def x_contact(n):
        m = n - 30
        h0, h1 = hold[0] - 30, hold[1] - 30
        m = m if m < h0 else (h0 if m < h1 else m - (h1 - h0))
        return 1.5e-3 + 1e-3 * math.sin(2.0 * math.pi * 20.0 * m * dt)

    for n in range(200):
        if n < 30:
            v.append(0.2)
            f_ve.append(0.0)
            f_hc.append(-1.0)
        elif n < 130:
            v.append((x_contact(n) - x_contact(n - 1)) / dt)
            f_ve.append(k_wall * x_contact(n - 2))
            f_hc.append(0.0)
        else:
            moving = n < 180
            v.append(-0.1 if moving else 0.0)
            f_ve.append(0.0)
            f_hc.append(1.0 if moving else 0.0)
    return {"parameters": {"reset_enabled": True, "f_max": 30.0}, "dt": dt, "v": v, "f_ve": f_ve,
            "f_hc": f_hc}


def plant_reference_case() -> dict:
    """The fixed plant test sequence: default parameters, 300 steps of 1 ms.

    f_cmd = 30 N sin(2 pi 8 t) for k < 150, 250 N (beyond the 200 N limit) for 150 <= k < 170,
    -40 N for 170 <= k < 220, then 0.
    """
    h = 1e-3
    f_cmd = []
    for k in range(300):
        if k < 150:
            f_cmd.append(30.0 * math.sin(2.0 * math.pi * 8.0 * k * h))
        elif k < 170:
            f_cmd.append(250.0)
        elif k < 220:
            f_cmd.append(-40.0)
        else:
            f_cmd.append(0.0)
    return {"parameters": {}, "h": h, "f_cmd": f_cmd}


def controller_reference_rows(case: dict | None = None) -> list[dict]:
    """``{time, output: value}`` rows of the core on ``case`` (default: the reference case)."""
    case = controller_reference_case() if case is None else case
    params = pc_core.PassivityParams(**case["parameters"]).validate()
    dt = case["dt"]
    state = pc_core.initial_state()
    grid = TimeGrid(0.0, dt, len(case["v"]))
    rows = [dict(time=0.0, **dataclasses.asdict(pc_core.initial_outputs(state)))]
    for k, (v, f_ve, f_hc) in enumerate(zip(case["v"], case["f_ve"], case["f_hc"], strict=True), start=1):
        state, out = pc_core.passivity_step(params, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt)
        rows.append(dict(time=grid.time(k), **dataclasses.asdict(out)))
    return rows


def plant_outputs(p, s) -> dict:
    """The ExcaliburWall FMU's outputs for parameters ``p`` and plant state ``s``."""
    return dataclasses.asdict(plant_core.outputs_of(p, s))


def plant_reference_rows(case: dict | None = None, initial_step: float = 1e-3) -> list[dict]:
    """``{time, output: value}`` rows of the core on ``case`` (default: the reference case)."""
    case = plant_reference_case() if case is None else case
    p = plant_core.ExcaliburParams.from_fmu_values(case["parameters"]).validate()
    h = case["h"]
    s = plant_core.initial_state(p, initial_step)
    grid = TimeGrid(0.0, h, len(case["f_cmd"]))
    rows = [dict(time=0.0, **plant_outputs(p, s))]
    for k, f in enumerate(case["f_cmd"], start=1):
        s, _ = plant_core.plant_step(p, s, f_cmd=f, h=h)
        rows.append(dict(time=grid.time(k), **plant_outputs(p, s)))
    return rows


def write_reference_results(out_dir: Path | str = "models") -> dict[str, Path]:
    """Write ``out_dir/<name>/reference.csv`` from the cores alone; returns ``{name: path}``."""
    out_dir = Path(out_dir)
    rows = {"PassivityController": controller_reference_rows(), "ExcaliburWall": plant_reference_rows()}
    written = {}
    for name in FMU_NAMES:
        path = out_dir / name / "reference.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        written[name] = write_table(path, reference_columns(name), rows[name])
    return written
