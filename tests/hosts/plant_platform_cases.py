"""The native plant's fixed call sequence for the platform tests: the same driver
(``tests/hosts/drivers/fmu_driver.c``), script format and comparison as the controller's
(:mod:`platform_cases`), with the plant's inputs, outputs and core.

The script holds the plant's reference case (:func:`tdpa.build.reference_results.plant_reference_case`),
two parameter sets (a delay line, the velocity filter, the object, hand noise; no encoder
quantisation, few sub-steps, a lower force limit) stepped with f_cmd blocks on a variable step
that reach contact and saturation, with special values mixed in: subnormal and huge commands
(clipped), NaN and inf (refused), a step above 10 ms (warned once), a step too long for the RK4
sub-steps, a zero and a negative step (refused); and refused calls: a parameter the core rejects
at exit, a parameter set in step mode, a step at the wrong time; then terminate, reset and a run
again. The plant takes any step as one step in FMI 2.0 and 3.0 alike, so one script serves both.
"""
from __future__ import annotations

import math

import numpy as np
from platform_cases import DISCARD, ERROR, OK, WARNING, Interface, Script, bits
from tdpa.build.reference_results import plant_outputs, plant_reference_case
from tdpa.fmu_src import tdpa_excalibur_core as core

H0 = 1e-3  # the default experiment step: the initial measured velocity uses it
WARN_ABOVE = 0.01  # s: the plant warns once for a longer step

CONFIGS = (
    {"delay_samples": 3, "v_filter_cutoff": 150.0, "obj_enabled": True, "obj_x_start": -0.004,
     "obj_x_end": -0.001, "reset_noise": 0.05, "noise_seed": 7},
    {"encoder_resolution": 0.0, "b_wall": 50.0, "k_wall": 30e3, "n_substeps": 3, "f_gravity_comp": 0.5,
     "gap": 0.001, "f_max": 50.0, "fc_deadband": 0.0},
)
SPECIALS = (
    (5e-324, H0), (-1e-310, H0), (1e300, H0), (-1.7e308, H0),  # clipped by f_max
    (math.nan, H0), (math.inf, H0), (-math.inf, H0),  # refused
    (20.0, 0.02), (20.0, 0.03),  # above 10 ms: warned once
    (20.0, 0.09), (20.0, 0.0), (20.0, -1e-3),  # too long for the sub-steps, zero, negative: refused
)


def steps(seed: int, n: int = 260) -> list[tuple[float, float]]:
    """``(f_cmd, h)``: noisy holds, some beyond the force limit, on a step of 0.5 to 2 ms
    (numpy's seeded generator: the same numbers on every machine), :data:`SPECIALS` inserted."""
    rng = np.random.default_rng(seed)
    seq = []
    while len(seq) < n:
        level = float(rng.choice([0.0, rng.normal(0.0, 30.0), rng.uniform(150.0, 260.0) * rng.choice([-1, 1])]))
        for _ in range(int(rng.integers(3, 25))):
            seq.append((level + float(rng.normal(0.0, 2.0)), float(rng.uniform(0.5e-3, 2e-3))))
    seq = seq[:n]
    for i, special in enumerate(SPECIALS):
        seq.insert(11 + i * (n // len(SPECIALS)), special)
    return seq


def run_plant(s: Script, label: str, parameters: dict, seq, *, instance: bool = True, after=None) -> tuple:
    """An instance with ``parameters`` stepped through ``seq`` (f_cmd, h); every output after every
    step is the core's, a refused step is discarded with the core's message and changes nothing.
    Returns ``(state, outputs, t, warned)`` for ``after`` (go on without a new instance)."""
    p = core.ExcaliburParams.from_fmu_values(parameters).validate()
    if instance:
        s.call(f"instantiate {label} {s.iface.token}", OK)
        for name, value in parameters.items():
            s.set(name, value)
        s.init(0.0)
        s.call("exit", OK)
    if after is None:
        state = core.initial_state(p, H0)
        outs, t, warned = plant_outputs(p, state), 0.0, False
    else:
        state, outs, t, warned = after
    s.get_outputs(outs, f"{label} start")
    for n, (f_cmd, h) in enumerate(seq):
        where = f"{label} step {n} (f_cmd={f_cmd!r}, h={h!r})"
        s.set("f_cmd", f_cmd, where=where)
        try:
            state, _ = core.plant_step(p, state, f_cmd=f_cmd, h=h)
        except core.PlantInputError as err:
            s.call(f"step {bits(t)} {bits(h)}", DISCARD, logs=[(DISCARD, f"refused: {err}")], where=where)
        else:
            warn = h > WARN_ABOVE and not warned
            warned = warned or warn
            s.call(f"step {bits(t)} {bits(h)}", WARNING if warn else OK,
                   logs=[(WARNING, "(warned once)")] if warn else [], where=where)
            outs = plant_outputs(p, state)
            t = t + h  # the instance's time: currentCommunicationPoint + h
        s.get_outputs(outs, where)
    return state, outs, t, warned


def refused_calls(s: Script) -> None:
    """Calls the FMU must refuse without changing anything, then a run that shows it did not."""
    seq = steps(seed=41, n=40)
    s.call(f"instantiate refusals {s.iface.token}", OK)
    s.set("m_device", 0.0)
    s.init()
    err = core.PlantParameterError("m_device", 0.0, "must be > 0 kg")
    s.call("exit", ERROR, logs=[(ERROR, str(err))], where="exit with m_device = 0")
    s.set("m_device", 1.0)
    s.set("delay_samples", 1)
    s.call("exit", OK, where="exit after m_device = 1")
    s.set("k_wall", 5e4, ERROR, logs=[(ERROR, "")], where="a parameter set in step mode")
    s.call(f"step {bits(0.5)} {bits(H0)}", ERROR, logs=[(ERROR, "")], where="a step at t = 0.5 s, not 0")
    run_plant(s, "refusals", {"delay_samples": 1}, seq, instance=False)
    s.call("terminate", OK)
    s.call("reset", OK)  # back to the instantiated state: the same instance runs afresh
    s.set("delay_samples", 1)
    s.init()
    s.call("exit", OK)
    run_plant(s, "refusals after reset", {"delay_samples": 1}, seq[:20], instance=False)
    s.call("terminate", OK)
    s.call("free", OK)


def plant_script(iface: Interface) -> Script:
    """The whole fixed sequence for the plant FMU described by ``iface``."""
    s = Script(iface)
    case = plant_reference_case()
    run_plant(s, "reference", case["parameters"], [(f, case["h"]) for f in case["f_cmd"]])
    s.call("terminate", OK)
    s.call("free", OK)
    for i, parameters in enumerate(CONFIGS):
        run_plant(s, f"mixed{i}", parameters, steps(seed=29 + i))
        s.call("terminate", OK)
        s.call("free", OK)
    refused_calls(s)
    return s
