"""Stress test of the controller: random samples through the core and through each
controller FMU, covering stiff contact, free motion, exact zeros, magnitudes of 1e-300 ... 1e300
and subnormals, with random parameters and step sizes.

On every sample, for the core and for each FMU:
- an accepted sample has finite outputs and state; a refused one (``PassivityInputError``, the
  FMU's ``fmi2Discard``) names a variable and leaves the state as it was;
- with the PC on and no clipping (``f_max`` beyond any force), the passivity guarantee holds
  whenever the PC can act (``v != 0``, ``|v| > v_min``, ``dT v^2`` not underflowing, no cap):
  ``E_obs(n) + f_pc(n) v(n) dT >= -tol``, tol a few rounding errors of the sample's energies;
- the FMU's outputs equal the core's bit for bit, refusals included.

The default run takes a short count; the full count (10^6 samples through the core, 10^4
through each FMU) is ``TDPA_STRESS=full python -m pytest -m stress tests/cores/test_stress.py``.
Adding an FMU implementation to the comparison is one line in ``CONTROLLER_FMUS``.
"""
from __future__ import annotations

import math
import os
import random
from dataclasses import asdict, fields, replace

import pytest
from fmpy.fmi2 import fmi2Discard, fmi2OK
from tdpa.fmu_src import tdpa_passivity_core as core
from test_controller_limits import _broken_core, judged

pytestmark = pytest.mark.stress

FULL = os.environ.get("TDPA_STRESS", "").lower() == "full"
CORE_SAMPLES = 10**6 if FULL else 20_000
FMU_SAMPLES = 10**4 if FULL else 2_000
CHUNK = 500  # samples per random parameter set

# name -> how to find that controller FMU among the session's built FMUs (one line per FMU)
CONTROLLER_FMUS = {
    "pythonfmu": lambda built: built["PassivityController"],
    # tdpa build writes it next to the pythonfmu one when a C compiler is there
    "native": lambda built: built["PassivityController"].with_name("PassivityControllerNative.fmu"),
}

OUTPUTS = [f.name for f in fields(core.PassivityOutputs)]
INPUTS = ("v", "f_ve", "f_hc", "f_reset_noise")
SUBNORMALS = (5e-324, -5e-324, 1e-310, -2.2250738585072014e-308 / 3, 2.2250738585072014e-308 * (1 - 2**-52))
EDGES = (1e300, -1e300, 1e-300, -1e-300, core.INPUT_LIMIT, -core.INPUT_LIMIT, core.INPUT_LIMIT * (1 + 2**-52),
         1.7976931348623157e308, 0.0, -0.0)


def _value(rng: random.Random, regime: str, scale: float) -> float:
    if regime == "zero":
        return rng.choice((0.0, -0.0))
    if regime == "huge":
        return rng.choice((-1.0, 1.0)) * 10.0 ** rng.uniform(-300.0, 300.0)
    if regime == "subnormal":
        return rng.choice(SUBNORMALS)
    if regime == "edge":
        return rng.choice(EDGES)
    return rng.gauss(0.0, scale)


def samples(seed: int, n: int):
    """``n`` samples ``(params, v, f_ve, f_hc, f_reset_noise, dt)``; the parameters change every
    ``CHUNK`` samples (``guard``: whether the guarantee applies to that parameter set)."""
    rng = random.Random(seed)
    x = 0.0
    for k in range(n):
        if k % CHUNK == 0:
            guard = rng.random() < 0.8
            params = core.PassivityParams(
                pc_enabled=guard or rng.random() < 0.5,
                reset_enabled=rng.random() < 0.5,
                eps=rng.choice((0.0, 1e-7, 0.2, 2.0)),
                tau=rng.choice((0.0, 1e-3, 0.01, 0.1)),
                pairing=rng.choice((core.PAIRING_PAPER, core.PAIRING_HELD)),
                reset_mode=rng.choice((core.RESET_ZERO, core.RESET_CREDIT_ONLY)),
                f_max=1e300 if guard else rng.choice((200.0, 1.0, 1e300)),
                v_min=rng.choice((0.0, 0.0, 1e-4)),
                a_max=core.A_MAX_NO_CAP if guard else rng.choice((core.A_MAX_NO_CAP, 50.0, 0.0)),
                reset_signal=rng.choice((0, 1)),
                reset_order=rng.choice((0, 1)),
            ).validate()
            stiffness = 10.0 ** rng.uniform(3, 6)
        regime = rng.choices(("contact", "free", "zero", "huge", "subnormal", "edge", "mixed"),
                             (30, 25, 10, 10, 10, 5, 10))[0]
        if regime == "contact":
            x = max(-1e-3, x + rng.gauss(0.0, 1e-5))
            v, f_ve, f_hc, noise = rng.gauss(0.0, 0.1), stiffness * max(x, 0.0), rng.choice((-1.0, 1.0)), 0.0
        elif regime == "free":
            v, f_ve, f_hc, noise = rng.gauss(0.0, 0.2), 0.0, rng.choice((-1.0, 0.0, 1.0)), 0.0
        elif regime == "mixed":
            v, f_ve, f_hc, noise = (_value(rng, rng.choice(("contact", "zero", "huge", "subnormal", "edge")), s)
                                    for s in (0.1, 100.0, 1.0, 0.1))
        else:
            v, f_ve, f_hc, noise = (_value(rng, regime, 1.0) for _ in range(4))
        dt = rng.choices((1e-3, rng.uniform(1e-5, 1e-2), 5e-324, 1e-300), (85, 13, 1, 1))[0]
        yield params, guard, v, f_ve, f_hc, noise, dt


def _finite_state(state: core.PassivityState) -> bool:
    return all(math.isfinite(v) for v in asdict(state).values())


def _guarantee_violation(params, guard, out, v, dt) -> float | None:
    """``-(E_obs + f_pc v dT)`` beyond the tolerance where the guarantee applies, else None."""
    if not (guard and params.pc_enabled and v != 0.0 and abs(v) > params.v_min and dt * v * v > 0.0):
        return None
    if out.alpha >= params.a_max:  # capped (only when dT v^2 is tiny): the PC gives what it may
        return None
    balance = out.E_obs + out.f_pc * v * dt
    # f_pc = f_out - f2 loses the digits of f2 when |f2| >> |alpha v|: a few ulps of f2 v dT
    f2 = out.f_out - out.f_pc
    tol = 1e-12 * (abs(out.E_obs) + abs(f2 * v * dt)) + 1e-300
    return -balance if balance < -tol else None


def test_core_random_samples_stay_finite_and_passive():
    state = core.initial_state()
    params_seen = None
    counts = {"accepted": 0, "refused": 0, "guarded": 0}
    for params, guard, v, f_ve, f_hc, noise, dt in samples(seed=12, n=CORE_SAMPLES):
        if params is not params_seen:
            state, params_seen = core.initial_state(), params
        try:
            new, out = core.passivity_step(params, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt, f_reset_noise=noise)
        except core.PassivityInputError as err:
            counts["refused"] += 1
            assert err.name in INPUTS + ("dt",) + tuple(OUTPUTS) + ("D_prev", "quiet_time"), err
            continue  # the state is the one from before: passivity_step never modifies it
        counts["accepted"] += 1
        assert all(math.isfinite(getattr(out, name)) for name in OUTPUTS), (params, v, f_ve, f_hc, dt, out)
        assert _finite_state(new)
        violation = _guarantee_violation(params, guard, out, v, dt)
        assert violation is None, (params, v, f_ve, f_hc, dt, out, violation)
        counts["guarded"] += guard and params.pc_enabled and out.alpha > 0.0
        state = new
    # the draw covers both outcomes and the PC acting many times
    assert counts["accepted"] > 0.7 * CORE_SAMPLES and counts["refused"] > 0.01 * CORE_SAMPLES
    assert counts["guarded"] > 0.05 * CORE_SAMPLES, counts


def test_the_guarantee_check_fails_on_a_broken_pc():
    """The checker is trusted only because it catches a PC that gives half the damping."""
    params = core.PassivityParams(f_max=1e300).validate()
    state, out = core.passivity_step(params, core.initial_state(), v=0.1, f_ve=-50.0, dt=1e-3)
    assert _guarantee_violation(params, True, out, 0.1, 1e-3) is None and out.alpha > 0
    broken = replace(out, f_pc=0.5 * out.f_pc)
    assert _guarantee_violation(params, True, broken, 0.1, 1e-3) > 0


# (f_max, a_max) for the limits run, in turn: clipping at 5 N without a cap, harder clipping with
# a cap, a 1 N actuator with a low cap, and a PC allowed no damping at all
LIMITS = ((5.0, core.A_MAX_NO_CAP), (20.0, 1e4), (1.0, 50.0), (200.0, 0.0))
LIMITED_SAMPLES = 8 * CHUNK if not FULL else 10**5


def _limits_run(step=core.passivity_step):
    """The random samples with each parameter set's ``f_max`` and ``a_max`` taken from
    ``LIMITS`` in turn (the PC on): ``(params, verdict)`` per parameter set, the port judged from
    its signals by the oracle (``test_controller_limits.judged``). A sample the core refuses
    changes nothing, so the port is the accepted samples in order."""
    chunks: dict[int, tuple] = {}
    for k, (params, _guard, v, f_ve, f_hc, noise, dt) in enumerate(samples(seed=56, n=LIMITED_SAMPLES)):
        chunks.setdefault(k // CHUNK, (params, []))[1].append((v, f_ve, f_hc, dt, noise))
    out = []
    for i, (base, seq) in enumerate(chunks.values()):
        f_max, a_max = LIMITS[i % len(LIMITS)]
        params = replace(base, pc_enabled=True, f_max=f_max, a_max=a_max).validate()
        state, port = core.initial_state(), []
        for v, f_ve, f_hc, dt, noise in seq:
            try:
                state, _ = core.passivity_step(params, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt, f_reset_noise=noise)
            except core.PassivityInputError:
                continue
            port.append((v, f_ve, f_hc, dt, noise))
        out.append((params, judged(params, port, step=step)[0]))
    return out


def test_core_random_samples_with_the_limits_on_keep_the_port_passive_by_the_oracle():
    """With a finite ``f_max`` and ``a_max``: the energy through the port stays above what the
    limits withheld, the withheld debt is paid where the limits leave room, and the core's
    reports (E_obs, f_pc, E_pc, the resets) agree with the oracle's account."""
    runs = _limits_run()
    for params, verdict in runs:
        assert verdict.passed, (params, verdict.message)
    assert sum(v.judged for _, v in runs) > 0.5 * LIMITED_SAMPLES
    # the limits withheld energy many times (f_max alone, f_max with a cap, a_max = 0), and resets happened
    assert sum(v.limited for _, v in runs) > 0.2 * LIMITED_SAMPLES
    assert all(sum(v.limited for p, v in runs if p.f_max == f_max) > 0 for f_max in (20.0, 1.0, 200.0))
    assert sum(v.resets for _, v in runs) > 0


def test_the_limits_run_fails_on_a_pc_credited_with_the_force_it_wanted():
    broken = _broken_core("        D_prev=delivered,\n", "        D_prev=wanted,\n")

    def step(p, state, **kw):
        bp = broken.PassivityParams(**asdict(p))
        s = broken.PassivityState(**state.to_dict()) if isinstance(state, core.PassivityState) else state
        return broken.passivity_step(bp, s, **kw)

    failed = [v for _, v in _limits_run(step) if not v.passed]
    assert failed and all(v.kind in ("energy", "E_obs", "E_pc", "f_pc") for v in failed), [v.message for v in failed]


@pytest.mark.parametrize("implementation", list(CONTROLLER_FMUS))
def test_fmu_equals_the_core_on_random_samples(implementation, built_fmus, open_fmu):
    path = CONTROLLER_FMUS[implementation](built_fmus)
    if not path.exists():
        pytest.skip(f"{path.name} was not built (no C compiler?)")
    inst = open_fmu(path, logging_on=False)
    vrs = [inst.vr(name) for name in INPUTS]
    real_out = [inst.vr(name) for name in OUTPUTS if inst.variables[name].type == "Real"]
    real_names = [name for name in OUTPUTS if inst.variables[name].type == "Real"]
    state = params_seen = None
    t = 0.0
    counts = {"accepted": 0, "refused": 0}
    for params, _guard, v, f_ve, f_hc, noise, dt in samples(seed=34, n=FMU_SAMPLES):
        if params is not params_seen:
            if params_seen is not None:
                inst.fmu.reset()
            assert inst.initialize({name: getattr(params, name) for name in
                                    (f.name for f in fields(core.PassivityParams))}) == fmi2OK
            state, params_seen, t = core.initial_state(), params, 0.0
        inst.fmu.setReal(vrs, [v, f_ve, f_hc, noise])
        status = inst.step(t, dt)
        try:
            state, out = core.passivity_step(params, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt, f_reset_noise=noise)
        except core.PassivityInputError:
            assert status == fmi2Discard, (v, f_ve, f_hc, noise, dt)
            counts["refused"] += 1
        else:
            assert status == fmi2OK, (v, f_ve, f_hc, noise, dt)
            counts["accepted"] += 1
            t += dt
        # refused or not, the FMU shows exactly the core's (kept or new) outputs
        expected = core.initial_outputs(state) if state.n == 0 else out
        got = dict(zip(real_names, inst.fmu.getReal(real_out), strict=False))
        got.update(inst.get(["reset_count", "reset_active"]))
        assert got == asdict(expected), (v, f_ve, f_hc, noise, dt)
    assert counts["accepted"] > 0.5 * FMU_SAMPLES and counts["refused"] > 0


def test_an_underflowing_damping_still_pays_the_debt():
    """Found by the stress run: with the held pairing a force of 1e-308 N held into v = 1e100 m/s
    leaves E = -1.5e-211 J, and -E / (dT v^2) = 1.5e-408 underflows to 0, so the PC did nothing
    and the guarantee failed; a damping of 1.6e-317 (subnormal) missed the debt by 1e-7 of it.
    The core now uses at least the least normal damping, which over-pays."""
    params = core.PassivityParams(pairing=core.PAIRING_HELD, f_max=1e300).validate()
    state = replace(core.initial_state(), f_out_prev=-1.483382572338134e-308)
    _, out = core.passivity_step(params, state, v=1e100, f_ve=2.225073858507201e-308, f_hc=-7.41691286169067e-309,
                                 dt=1e-3)
    assert out.E_obs == -1.483382572338134e-211
    assert out.alpha == core.DBL_MIN
    assert out.E_obs + out.f_pc * 1e100 * 1e-3 >= 0.0
    assert _guarantee_violation(params, True, out, 1e100, 1e-3) is None


def test_a_subnormal_dt_v2_takes_the_damping_cap():
    """Found by the full stress run: v = -4.8e-157 m/s gives dT v^2 = 2.3e-316, a subnormal with
    a few digits left, and -E / (dT v^2) then missed the debt by 7e-9 of it. Below the normal
    range the damping is the cap, as for dT v^2 = 0."""
    params = core.PassivityParams(pairing=core.PAIRING_HELD, f_max=1e300).validate()
    state = replace(core.initial_state(), f_out_prev=88.64646429662758)
    v = -4.7650300504619686e-157
    _, out = core.passivity_step(params, state, v=v, f_ve=-3.133437049498587e-150, f_hc=4.820589634663011e-96,
                                 dt=1e-3)
    assert out.E_obs < 0 and 0.0 < 1e-3 * v * v < core.DBL_MIN
    assert out.alpha == params.a_max
    assert out.E_obs + out.f_pc * v * 1e-3 >= 0.0
