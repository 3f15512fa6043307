"""The 3-axis FMUs' input cases and the cores' rows on them, shared by the tests that drive the
FMUs through fmpy (tests/fmus) and through the C hosts (tests/hosts)."""
from __future__ import annotations

import math
import random

import numpy as np
from tdpa.build.reference_results import controller_reference_case
from tdpa.fmu_src import tdpa_excalibur3_core as p3
from tdpa.fmu_src import tdpa_multiaxis_core as ma

AXES = ("x", "y", "z")
H = 1e-3
CASE = controller_reference_case()
N = len(CASE["v"])


def controller_inputs() -> dict[str, list[float]]:
    """Three different axis signals: the one-port reference case, reversed, and scaled."""
    seqs = {"x": (CASE["v"], CASE["f_ve"], CASE["f_hc"]),
            "y": (CASE["v"][::-1], CASE["f_ve"][::-1], CASE["f_hc"][::-1]),
            "z": ([0.5 * x for x in CASE["v"]], [0.5 * x for x in CASE["f_ve"]], CASE["f_hc"])}
    return {f"{n}_{a}": seqs[a][j] for a in AXES for j, n in enumerate(("v", "f_ve", "f_hc"))}


def controller_core_rows(parameters: dict) -> dict[str, np.ndarray]:
    params = ma.MultiAxisParams(**parameters).validate()
    state = ma.initial_state(params, 3)
    rows = [ma.initial_outputs(state).as_fmu_outputs()]
    cols = controller_inputs()
    for n in range(N):
        state, out = ma.multiaxis_step(params, state, dt=H, **{k: [cols[f"{k}_{a}"][n] for a in AXES]
                                                               for k in ("v", "f_ve", "f_hc")})
        rows.append(out.as_fmu_outputs())
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


PLANT_F_CMD = {a: [s * 30.0 * math.sin(2.0 * math.pi * 8.0 * k * H) for k in range(300)]
               for a, s in zip(AXES, (1.0, -0.5, 7.0), strict=True)}  # z beyond f_max


def plant_core_rows(parameters: dict) -> dict[str, np.ndarray]:
    p = p3.Excalibur3Params(**parameters).validate()
    s = p3.initial_state(p, H)
    rows = [p3.outputs_of(p, s).as_fmu_outputs()]
    for k in range(300):
        s, out = p3.plant3_step(p, s, f_cmd=[PLANT_F_CMD[a][k] for a in AXES], h=H)
        rows.append(out.as_fmu_outputs())
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def random_samples(seed: int, n: int):
    """Random 3-axis samples: mostly moderate, with zeros, signed zeros, subnormals, tiny and
    limit-sized values, some refused (NaN, inf, beyond 1e100), quiet stretches for the reset,
    motion along one axis, and stretches where the environment generates energy (f_ve against
    v) so that the PC acts."""
    rng = random.Random(seed)
    generating = False
    v_prev = {a: 0.0 for a in AXES}
    quiet_scale = 1e-3
    edges = [0.0, -0.0, 5e-324, -5e-324, 1e-160, -1e-300, 1e100, -1e100]
    bad = [math.nan, math.inf, -math.inf, 1.0000000000000002e100]
    quiet = 0
    for _ in range(n):
        if quiet == 0 and rng.random() < 0.03:
            quiet = rng.randint(5, 30)
            quiet_scale = rng.choice([1e-3, 1e-163])  # the latter's squares underflow
        if rng.random() < 0.02:
            generating = not generating
        sample = {}
        for name in ("v", "f_ve", "f_hc", "f_reset_noise"):
            scale = {"v": 0.4, "f_ve": 60.0, "f_hc": 2.0, "f_reset_noise": 0.1}[name]
            for a in AXES:
                x = rng.uniform(-scale, scale)
                if name == "v":  # a velocity varies smoothly, so the held pairing sees the work
                    x = v_prev[a] = max(-scale, min(scale, v_prev[a] + 0.1 * x))
                elif quiet:
                    x *= quiet_scale
                if rng.random() < 0.03:
                    x = rng.choice(edges)
                if generating and name == "f_ve":
                    x += -150.0 * sample[f"v_{a}"]
                sample[f"{name}_{a}"] = x
        if rng.random() < 0.05:  # along x only
            sample.update({f"{n}_{a}": 0.0 for n in ("v", "f_ve", "f_hc", "f_reset_noise") for a in ("y", "z")})
        if rng.random() < 0.01:
            sample[rng.choice(list(sample))] = rng.choice(bad)
        quiet = max(0, quiet - 1)
        yield sample
