"""Properties of the PO/PC with its limits on (finite ``f_max`` and ``a_max``, a ``v_min`` dead
band), judged from the port's signals by the kit's oracle (``tdpa.kit.oracle.judge_port``): the
energy through the port, the debt the limits withheld and its payment later, and what the
controller reports (E_obs, f_pc, E_pc, the resets) against the oracle's own account.

A Hypothesis property over short sequences and parameter sets, a seeded stress run over many
parameter sets, and a broken core (the PC credited with the force it wanted rather than the
force it delivered) on which the same check fails.
"""
from __future__ import annotations

import importlib.util
import random
import sys

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tdpa.fmu_src import tdpa_passivity_core as core
from tdpa.kit import oracle

DT = 1e-3
REPORTED = ("E_obs", "f_pc", "E_pc", "reset_active", "reset_count")


def judged(params, samples, step=core.passivity_step):
    """Run ``samples`` (v, f_ve, f_hc, dt, and optionally f_reset_noise) through ``step``; the
    oracle's verdict on the port."""
    state = core.initial_state()
    outs = []
    noise = [s[4] if len(s) > 4 else 0.0 for s in samples]
    for (v, f_ve, f_hc, dt, *_), f_noise in zip(samples, noise, strict=True):
        state, o = step(params, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt, f_reset_noise=f_noise)
        outs.append(o)
    return oracle.judge_port(v=[s[0] for s in samples], f_ve=[s[1] for s in samples], f_hc=[s[2] for s in samples],
                             dt=[s[3] for s in samples], f_reset_noise=noise, f_out=[o.f_out for o in outs],
                             params=params, reported={k: [getattr(o, k) for o in outs] for k in REPORTED}), outs


velocity = st.one_of(st.sampled_from([0.0, 1e-3, -1e-3, 0.01, -0.01]), st.floats(-0.5, 0.5))
force = st.one_of(st.floats(-300.0, 300.0), st.floats(-0.3, 0.3))
limits = st.builds(
    core.PassivityParams,
    f_max=st.sampled_from([5.0, 30.0, 200.0]),
    a_max=st.sampled_from([20.0, 300.0, 1e4, core.A_MAX_NO_CAP]),
    v_min=st.sampled_from([0.0, 0.01]),
    reset_enabled=st.booleans(),
    eps=st.sampled_from([0.2, 1.0]),
    tau=st.sampled_from([0.0, 0.003, 0.01]),
    reset_mode=st.sampled_from([core.RESET_ZERO, core.RESET_CREDIT_ONLY]),
    reset_order=st.sampled_from([core.RESET_AFTER_UPDATE, core.RESET_BEFORE_UPDATE]),
    reset_signal=st.sampled_from([core.RESET_SIGNAL_F_VE, core.RESET_SIGNAL_F_VE_PLUS_F_HC]),
    pairing=st.sampled_from([core.PAIRING_PAPER, core.PAIRING_HELD]),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(velocity, force, st.floats(-2.0, 2.0), st.sampled_from([DT, 5e-4, 2e-3])),
                min_size=1, max_size=60), limits)
def test_with_limits_the_port_stays_passive_up_to_what_the_limits_withheld(seq, params):
    verdict, _ = judged(params.validate(), seq)
    assert verdict.passed, verdict.message


def _stress_samples(rng: random.Random, n: int):
    x, out = 0.0, []
    stiffness = 10.0 ** rng.uniform(3.5, 5.5)
    for _ in range(n):
        regime = rng.choices(("contact", "free", "stop"), (55, 35, 10))[0]
        if regime == "contact":
            x = max(-1e-3, x + rng.gauss(0.0, 2e-5))
            out.append((rng.gauss(0.0, 0.1), stiffness * max(x, 0.0), rng.choice((-1.0, 1.0)), DT))
        elif regime == "free":
            out.append((rng.gauss(0.0, 0.2), rng.uniform(-0.1, 0.1), rng.choice((-1.0, 0.0, 1.0)), DT))
        else:
            out.append((0.0, stiffness * max(x, 0.0), 0.0, rng.uniform(5e-4, 2e-3)))
    return out


def test_stress_with_limits_on_many_parameter_sets():
    rng = random.Random(24)
    limited = 0
    for _ in range(24):
        params = core.PassivityParams(
            f_max=rng.choice((10.0, 50.0, 200.0)), a_max=rng.choice((50.0, 500.0, 5e3, core.A_MAX_NO_CAP)),
            v_min=rng.choice((0.0, 1e-3, 0.02)), reset_enabled=rng.random() < 0.5, eps=rng.choice((0.2, 2.0)),
            tau=rng.choice((0.0, 0.002, 0.01)), reset_mode=rng.choice((0, 1)), reset_order=rng.choice((0, 1)),
            reset_signal=rng.choice((0, 1)), pairing=rng.choice((0, 1))).validate()
        verdict, outs = judged(params, _stress_samples(rng, 300))
        assert verdict.passed, (params, verdict.message)
        limited += verdict.limited
    assert limited > 50  # the limits did withhold energy, many times


def _broken_core(old: str, new: str):
    """A copy of the core with one line changed, loaded under its own name."""
    with open(core.__file__) as fh:
        text = fh.read()
    assert old in text
    spec = importlib.util.spec_from_loader("_broken_passivity_core", loader=None)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses looks the module up
    try:
        exec(compile(text.replace(old, new, 1), "<broken core>", "exec"), module.__dict__)
    finally:
        del sys.modules[spec.name]
    return module


# inside the dead band (|v| <= v_min = 0.2 m/s) a debt of 2 x 0.015 J builds up; then the PC pays
# it at v = 0.25 m/s against the actuator limit of 30 N, over several samples
CLIPPED = [(0.15, -100.0, 0.0, DT)] * 2 + [(0.25, -10.0, 0.0, DT)] * 6


def test_the_check_fails_on_a_pc_credited_with_the_force_it_wanted():
    params = core.PassivityParams(f_max=30.0, v_min=0.2).validate()
    verdict, outs = judged(params, CLIPPED)
    assert verdict.passed and verdict.limited > 0 and outs[-1].E_undelivered > 0
    broken = _broken_core("        D_prev=delivered,\n", "        D_prev=wanted,\n")
    bad_params = broken.PassivityParams(f_max=30.0, v_min=0.2)

    def step(p, state, **kw):
        s = broken.PassivityState(**state.to_dict()) if isinstance(state, core.PassivityState) else state
        return broken.passivity_step(bad_params, s, **kw)

    verdict, _ = judged(params, CLIPPED, step=step)
    assert not verdict.passed
    assert verdict.kind in ("energy", "E_obs"), verdict.message
