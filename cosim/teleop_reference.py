"""The teleoperator run from its cores alone, in the master's Gauss-Seidel order (no FMI).

The reference the FMU system (:func:`tdpa.teleop.run_case`) is held equal to, bit for bit, and the
fast way for tests to probe the stability boundary: the same five models in the same order with
the same connections (:data:`tdpa.teleop.CONNECTIONS`), the same start values, the same columns.
"""
from __future__ import annotations

import numpy as np
from tdpa.fmu_src import tdpa_channel_core as channel_core
from tdpa.fmu_src import tdpa_excalibur_core as plant_core
from tdpa.fmu_src import tdpa_slave_core as slave_core
from tdpa.fmu_src import tdpa_twoport_core as twoport_core
from tdpa.teleop import RECORD, TeleopCase

__all__ = ["simulate_cores"]

MASTER_INITIAL_STEP = 1e-3  # the step ExcaliburWall assumes for its first measured velocity (DEFAULT_STEP)


def _split(values: dict) -> dict[str, dict]:
    per: dict[str, dict] = {n: {} for n in ("master", "master_pc", "channel", "slave_pc", "slave")}
    for key, value in values.items():
        inst, var = key.split(".", 1)
        per[inst][var] = value
    return per


def simulate_cores(case: TeleopCase, *, h: float = 1e-3, steps: int | None = None,
                   undelayed_slave_energy: bool = False) -> dict[str, np.ndarray]:
    """Run ``case`` on the cores; ``{column: array}`` with ``time`` and :data:`tdpa.teleop.RECORD`.

    ``undelayed_slave_energy`` makes the wiring mistake of :data:`tdpa.teleop.UNDELAYED_SLAVE_ENERGY`.
    """
    per = _split(case.start_values())
    pm = plant_core.ExcaliburParams.from_fmu_values(per["master"]).validate()
    mp = twoport_core.TwoPortParams.from_fmu_values(per["master_pc"]).validate()
    cp = channel_core.ChannelParams(**per["channel"]).validate()
    spc = twoport_core.TwoPortParams.from_fmu_values(per["slave_pc"]).validate()
    sp = slave_core.SlaveParams(**per["slave"]).validate()
    sm = plant_core.initial_state(pm, MASTER_INITIAL_STEP)
    om = plant_core.outputs_of(pm, sm)
    ms = twoport_core.initial_state()
    mo = twoport_core.initial_outputs(ms)
    cs = channel_core.initial_state(cp)
    co = channel_core.initial_outputs(cp, cs)
    ss = twoport_core.initial_state()
    so = twoport_core.initial_outputs(ss)
    sst = slave_core.initial_state(sp)
    sout = slave_core.outputs_of(sp, sst)
    n = int(round(case.stop_time / h)) if steps is None else steps
    rows = []

    def record() -> None:
        outs = {"master": om, "master_pc": mo, "channel": co, "slave_pc": so, "slave": sout}
        rows.append([float(getattr(outs[c.split(".")[0]], c.split(".")[1])) for c in RECORD])

    record()
    for _ in range(n):
        sm, om = plant_core.plant_step(pm, sm, f_cmd=mo.f_out, h=h)
        ms, mo = twoport_core.twoport_step(mp, ms, v=om.v, f=co.f_master, E_peer_recv=co.E_in_slave_at_master,
                                           dt=h)
        cs, co = channel_core.channel_step(cp, cs, v=mo.v_out, E_in_master=mo.E_in, f=sout.f, E_in_slave=so.E_in,
                                           h=h)
        told = mo.E_in if undelayed_slave_energy else co.E_in_master_at_slave
        ss, so = twoport_core.twoport_step(spc, ss, v=co.v_slave, f=sout.f, E_peer_recv=told, dt=h)
        sst, sout = slave_core.slave_step(sp, sst, v_cmd=so.v_out, h=h)
        record()
    data = np.asarray(rows)
    result = {"time": np.arange(n + 1) * h}
    result.update({c: data[:, j] for j, c in enumerate(RECORD)})
    return result
