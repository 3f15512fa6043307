"""The native two-port controller's fixed call sequence for the platform tests: the same driver,
script format and comparison as the controller's (:mod:`platform_cases`), with the two-port
core's inputs and outputs.

Both sides, without and with the actuator limits, with the PC off; inputs at the floating-point
edges (signed zeros, subnormals, 1e-160, 1e100) and refused ones (NaN, inf, beyond 1e100) mixed
in; a parameter the core rejects at exit, a parameter set in step mode, a step at the wrong time.
"""
from __future__ import annotations

import dataclasses
import math
import random

from platform_cases import DISCARD, ERROR, OK, Interface, Script, bits
from tdpa.fmu_src import tdpa_twoport_core as core

DT = 1e-3
CONFIGS = ({"side": 0}, {"side": 1}, {"side": 0, "f_max": 4.0, "a_max": 30.0},
           {"side": 1, "v_max": 0.1, "b_max": 5e-3}, {"side": 0, "pc_enabled": False})
EDGES = (0.0, -0.0, 5e-324, -5e-324, 1e-160, 1e-300, 1e100, -1e100)
REFUSED = (math.nan, math.inf, -math.inf, 2e100)


def inputs(seed: int, n: int = 400) -> list[tuple[float, float, float]]:
    """``(v, f, E_peer_recv)``: Python's seeded generator (the same numbers everywhere); the peer
    energy grows, and is now and then stale (lower than before)."""
    rng = random.Random(seed)
    seq, e_peer = [], 0.0
    for _ in range(n):
        e_peer += rng.random() * 2e-5 if rng.random() < 0.4 else 0.0
        v, f = rng.uniform(-0.4, 0.4), rng.uniform(-10.0, 10.0)
        if rng.random() < 0.05:
            v = rng.choice(EDGES)
        if rng.random() < 0.05:
            f = rng.choice(EDGES)
        if rng.random() < 0.02:
            v = rng.choice(REFUSED)
        seq.append((v, f, e_peer * rng.random() if rng.random() < 0.3 else e_peer))
    return seq


def run_twoport(s: Script, label: str, parameters: dict, seq, *, instance: bool = True) -> None:
    params = core.TwoPortParams.from_fmu_values(parameters).validate()
    if instance:
        s.call(f"instantiate {label} {s.iface.token}", OK)
        for name, value in parameters.items():
            s.set(name, value)
        s.init()
        s.call("exit", OK)
    state = core.initial_state()
    outs, k = dataclasses.asdict(core.initial_outputs(state)), 0
    s.get_outputs(outs, f"{label} start")
    for n, (v, f, e) in enumerate(seq):
        where = f"{label} sample {n} (v={v!r}, f={f!r}, E_peer_recv={e!r})"
        for name, value in (("v", v), ("f", f), ("E_peer_recv", e)):
            s.set(name, value, where=where)
        try:
            state, o = core.twoport_step(params, state, v=v, f=f, E_peer_recv=e, dt=DT)
        except core.PassivityInputError as err:
            s.call(f"step {bits(k * DT)} {bits(DT)}", DISCARD, logs=[(DISCARD, f"refused: {err}")], where=where)
        else:
            s.call(f"step {bits(k * DT)} {bits(DT)}", OK, where=where)
            outs = dataclasses.asdict(o)
            k += 1
        s.get_outputs(outs, where)


def twoport_script(iface: Interface) -> Script:
    """The whole fixed sequence for the two-port FMU described by ``iface``."""
    s = Script(iface)
    for i, parameters in enumerate(CONFIGS):
        run_twoport(s, f"config{i}", parameters, inputs(seed=7 + i))
        s.call("terminate", OK)
        s.call("free", OK)
    s.call(f"instantiate refusals {iface.token}", OK)
    s.set("side", 2)
    s.init()
    try:
        core.TwoPortParams(side=2).validate()
    except core.PassivityParameterError as err:
        s.call("exit", ERROR, logs=[(ERROR, str(err))], where="exit with side = 2")
    s.set("side", 1)
    s.call("exit", OK, where="exit after side = 1")
    s.set("f_max", 5.0, ERROR, logs=[(ERROR, "")], where="a parameter set in step mode")
    s.call(f"step {bits(0.5)} {bits(DT)}", ERROR, logs=[(ERROR, "")], where="a step at t = 0.5 s, not 0")
    run_twoport(s, "refusals", {"side": 1}, inputs(seed=31, n=60), instance=False)
    s.call("terminate", OK)
    s.call("free", OK)
    return s
