"""The passivity oracle (tdpa.kit.oracle) judged on the reference core and on cores with known
faults, without any FMU.

The faulty cores are the core's source with one deliberate fault (``PASSIVITY_MUTANTS``, the same
edits tests/test_kit_oracle.py builds into FMUs), loaded as a module of their own.
"""
from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tdpa.fmu_src import tdpa_passivity_core as core
from tdpa.kit import cases
from tdpa.kit.oracle import PortSignalError, judge_port, port_energy, reset_schedule

CORE_FILE = Path(core.__file__)
CORE = CORE_FILE.name

# name: (edits (file, old text, new text), what the fault is). Each makes the controller active
# at its port (or misreport its PO) while the old self-reported check could not see it.
PASSIVITY_MUTANTS = {
    "pc_not_applied": (
        [(CORE, "    f_out = _clip(f2 + a * v, params.f_max)\n    f_pc = f_out - f2_clipped\n",
          "    f_out = _clip(f2, params.f_max)  # mutant: the PC is computed, not applied\n"
          "    f_pc = _clip(f2 + a * v, params.f_max) - f2_clipped\n")],
        "the PC computed, reported and credited, but not applied to f_out"),
    "wanted_credited": (
        [(CORE, "        D_prev=delivered,\n", "        D_prev=wanted,  # mutant: credits what it asked for\n")],
        "the PO credited with the dissipation the PC wanted, not what the actuator limit let through"),
    "e_obs_max0": (
        [(CORE, "    out = PassivityOutputs(\n        f_out=f_out,\n        E_obs=E,\n",
          "    out = PassivityOutputs(\n        f_out=f_out,\n        E_obs=max(E, 0.0),  # mutant\n")],
        "E_obs reported as max(E, 0)"),
    "pc_delayed": (
        [(CORE, "    n: int = 0  # samples taken\n",
          "    n: int = 0  # samples taken\n    a_prev: float = 0.0  # mutant: the damping of the last sample\n"),
         (CORE, "    f_out = _clip(f2 + a * v, params.f_max)\n",
          "    f_out = _clip(f2 + state.a_prev * v, params.f_max)  # mutant: applied one sample late\n"),
         (CORE, "        n=state.n + 1,\n", "        n=state.n + 1,\n        a_prev=a,\n")],
        "the PC damping applied one sample late"),
}


def apply_edits(text: str, edits, file_name: str) -> str:
    for name, old, new in edits:
        if name != file_name:
            continue
        assert text.count(old) == 1, f"the mutation no longer applies to {name}: {old!r}"
        text = text.replace(old, new)
    return text


def mutant_core(name: str):
    """The core module with the mutant's edits, loaded under a name of its own."""
    source = apply_edits(CORE_FILE.read_text(), PASSIVITY_MUTANTS[name][0], CORE)
    spec = importlib.util.spec_from_loader(f"_mutant_core_{name}", loader=None)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    exec(compile(source, f"<{name} core>", "exec"), module.__dict__)
    return module


def run(module, params, samples) -> dict:
    """The signals and reports of ``module``'s PO/PC over ``samples``, as judge_port takes them."""
    p = module.PassivityParams(**dataclasses.asdict(params)).validate()
    state, outs = module.initial_state(), []
    for s in samples:
        state, o = module.passivity_step(p, state, v=s.v, f_ve=s.f_ve, f_hc=s.f_hc, dt=s.dt,
                                         f_reset_noise=s.f_reset_noise)
        outs.append(o)
    return dict(v=[s.v for s in samples], f_ve=[s.f_ve for s in samples], f_hc=[s.f_hc for s in samples],
                f_reset_noise=[s.f_reset_noise for s in samples], dt=[s.dt for s in samples],
                f_out=[o.f_out for o in outs],
                reported={k: [getattr(o, k) for o in outs] for k in ("E_obs", "f_pc", "E_pc", "reset_active",
                                                                      "reset_count")})


def sequences(cfg, seed: int):
    p = cfg.params()
    return [cases.random_sequence(seed, 400, **cases.thresholds(p), noise=cfg.noise),
            *cases.scenario_sequences(0.8)]


# --- the reference core passes ----------------------------------------------------------------

@pytest.mark.parametrize("cfg", cases.CONFIGS, ids=lambda c: c.name)
def test_reference_core_passes_and_its_po_is_the_ports(cfg):
    for seq in sequences(cfg, 7):
        signals = run(core, cfg.params(), seq.samples)
        verdict = judge_port(params=cfg.params(), **signals)
        assert verdict.passed, (seq.name, verdict.message)
        # the PO the port's signals give is the core's E_obs bit for bit
        assert list(verdict.trace.po_J) == signals["reported"]["E_obs"]
        assert verdict.samples == len(seq.samples)
        if cfg.params().pc_enabled:
            assert verdict.judged + verdict.excused == len(seq.samples)


def test_limits_are_met_and_excused_only_where_the_pc_paid_what_they_let_through():
    # f_max = 20 N and a_max = 500 N.s/m stop the reference PC on the random contact blocks
    for name in ("clip_f_max20", "a_max"):
        cfg = next(c for c in cases.CONFIGS if c.name == name)
        signals = run(core, cfg.params(), cases.random_sequence(11, 400, eps=0.2).samples)
        verdict = judge_port(params=cfg.params(), **signals)
        assert verdict.passed, verdict.message
        assert verdict.limited > 0, name
        # where the limit withheld energy the account is exactly that far in deficit
        for b, w in zip(verdict.trace.account_J, verdict.trace.withheld_J, strict=True):
            if w > 1e-12:
                assert b == pytest.approx(-w, rel=1e-9, abs=1e-15)


# --- each mutant fails, from the signals where its fault is in the signals ---------------------

MUTANT_CONFIGS = ("defaults", "clip_f_max20", "a_max", "held", "clip_reset")


@pytest.mark.parametrize("mutant", list(PASSIVITY_MUTANTS))
def test_mutant_fails_naming_the_sample_the_port_energy_and_the_bound(mutant):
    module = mutant_core(mutant)
    failed, active = set(), set()  # configurations failed; of those, failed on the energy alone
    for name in MUTANT_CONFIGS:
        cfg = next(c for c in cases.CONFIGS if c.name == name)
        signals = run(module, cfg.params(), cases.random_sequence(13, 400, **cases.thresholds(cfg.params())).samples)
        bare = judge_port(params=cfg.params(), **{**signals, "reported": None})
        verdict = judge_port(params=cfg.params(), **signals)
        for v in (verdict, bare):
            if not v.passed:
                assert v.message.startswith(f"sample {v.sample}: ")
                assert repr(v.port_energy_J) in v.message and repr(v.bound_J) in v.message, v.message
                assert v.port_energy_J == v.trace.port_energy_J[v.sample]
        if not bare.passed:
            assert bare.kind == "energy" and bare.port_energy_J < bare.bound_J, bare.message
            assert not verdict.passed and verdict.sample <= bare.sample
            active.add(name)
        if not verdict.passed:
            failed.add(name)
    everywhere = set(MUTANT_CONFIGS)
    if mutant in ("pc_not_applied", "pc_delayed"):
        assert failed == active == everywhere  # the port is active in every configuration
    elif mutant == "wanted_credited":
        # wanted and delivered differ only where f_max clips the output; the held pairing's PO is
        # the port's energy itself and has no PC credit to confuse
        assert failed == everywhere - {"held"}
        assert active  # and where the debt was real, the port went active
    else:
        assert failed == everywhere and not active  # the port is fine, the reported PO is not


def test_a_check_of_the_reported_values_passes_the_pc_not_applied_mutant():
    # E_obs + f_pc v dT >= 0 from the controller's own reports (no clipping, v != 0) holds for
    # this mutant, whose port is active: only the port's signals show the fault
    p = core.PassivityParams(f_max=1e6)
    signals = run(mutant_core("pc_not_applied"), p, cases.random_sequence(13, 400, eps=0.2, v_nonzero=True).samples)
    rep = signals["reported"]
    assert all(e + f * v * h >= -1e-12 for e, f, v, h in zip(rep["E_obs"], rep["f_pc"], signals["v"], signals["dt"],
                                                              strict=True))
    verdict = judge_port(params=p, **{**signals, "reported": None})
    assert not verdict.passed and verdict.kind == "energy"
    assert min(port_energy(signals["v"], signals["f_out"], signals["dt"])) < -0.01  # J: active by far


# --- exact boundaries -------------------------------------------------------------------------

def _one_debt(delta_J: float, *, f_max: float = 200.0) -> dict:
    """Sample 0 generates 1 mJ (v = 0.1 m/s, f_ve = -10 N); the output pays it less ``delta_J``."""
    v, f_ve, dt = 0.1, -10.0, 1e-3
    need = -(v * f_ve * dt)
    f_out = f_ve + (need - delta_J) / (v * dt)
    return dict(v=[v], f_ve=[f_ve], f_out=[f_out], dt=dt, params=core.PassivityParams(f_max=f_max))


def test_energy_bound_from_both_sides_of_the_tolerance():
    tol = 1e-12 + 1e-9 * (1e-3 + 1e-3 + 0.0)  # the sample's |v f2 dT| + |v clip(f2) dT| + |f_out v dT|
    inside, outside = judge_port(**_one_debt(0.5 * tol)), judge_port(**_one_debt(2.0 * tol))
    assert inside.passed, inside.message
    assert not outside.passed and outside.sample == 0 and outside.kind == "energy"
    assert outside.port_energy_J == pytest.approx(-2.0 * tol, rel=1e-6)
    assert outside.bound_J == pytest.approx(-tol, rel=1e-3)


def test_a_deficit_the_limit_excused_must_be_paid_once_the_pc_can_act():
    # sample 0: f_ve = -10 N at v = 0.1 m/s generates 1 mJ; the damping cap a_max = 50 N.s/m lets
    # the PC add only 5 N (0.5 mJ): the account is 0.5 mJ in deficit, excused by the cap
    p = core.PassivityParams(a_max=50.0)
    v, dt = 0.1, 1e-3
    limited = judge_port(v=[v], f_ve=[-10.0], f_out=[-5.0], dt=dt, params=p)
    assert limited.passed and limited.limited == 1, limited.message
    assert limited.port_energy_J == pytest.approx(-5e-4) and limited.trace.withheld_J[0] == pytest.approx(5e-4)
    # a PC short of what the cap lets through is not excused
    short = judge_port(v=[v], f_ve=[-10.0], f_out=[-5.1], dt=dt, params=p)
    assert not short.passed and short.kind == "energy"
    # sample 1: no force from the environment, room for the 5 N that pay the rest: paid ...
    paid = judge_port(v=[v, v], f_ve=[-10.0, 0.0], f_out=[-5.0, 5.0], dt=dt, params=p)
    assert paid.passed, paid.message
    assert paid.port_energy_J == pytest.approx(0.0, abs=1e-15)
    # ... or the deficit persists, and the controller fails at sample 1, naming it
    kept = judge_port(v=[v, v], f_ve=[-10.0, 0.0], f_out=[-5.0, 0.0], dt=dt, params=p)
    assert not kept.passed and kept.sample == 1 and kept.kind == "energy", kept.message
    # the bound: -(1e-12 J + 1e-9 of the 1 mJ and 0.5 mJ that went through the account)
    assert kept.port_energy_J == pytest.approx(-5e-4) and kept.bound_J == pytest.approx(-2.5e-12, rel=1e-6)


def test_f_out_beyond_the_actuator_limit_fails():
    p = core.PassivityParams(f_max=20.0)
    assert judge_port(v=[0.1], f_ve=[20.0], f_out=[20.0], params=p).passed
    bad = judge_port(v=[0.1], f_ve=[20.0], f_out=[20.001], params=p)
    assert not bad.passed and bad.kind == "f_out" and "f_max = 20.0 N" in bad.message


def test_pc_off_means_f_out_is_the_clipped_computed_force():
    p = core.PassivityParams(pc_enabled=False, f_max=20.0)
    assert judge_port(v=[0.1, -0.1], f_ve=[30.0, -5.0], f_out=[20.0, -5.0], params=p).passed
    bad = judge_port(v=[0.1, -0.1], f_ve=[30.0, -5.0], f_out=[20.0, -6.0], params=p)
    assert not bad.passed and bad.sample == 1 and bad.kind == "pc_off"


# --- resets, pairings, v = 0 ------------------------------------------------------------------

def test_resets_come_from_the_rule_applied_to_the_inputs_not_from_the_reports():
    cfg = next(c for c in cases.CONFIGS if c.name == "reset")
    samples = cases.random_sequence(5, 300, eps=0.2).samples
    signals = run(core, cfg.params(), samples)
    fired = reset_schedule(cfg.params(), signals["f_ve"], signals["f_hc"], signals["f_reset_noise"], signals["dt"])
    assert fired == signals["reported"]["reset_active"] and any(fired)
    k = fired.index(True)
    wrong = dict(signals["reported"], reset_active=[r if n != k else False for n, r in enumerate(fired)])
    verdict = judge_port(params=cfg.params(), **{**signals, "reported": wrong})
    assert not verdict.passed and verdict.sample == k and verdict.kind == "reset_active"


def test_a_reset_forgives_a_debt_only_where_the_rule_fires():
    # three quiet samples below v_min generate 1 uJ each (the PC is off there); the third fires
    # the reset (tau = 3 ms), which zeroes the debt; sample 3 (contact, 30 uJ generated) the PC
    # pays, and owes nothing more
    p = core.PassivityParams(reset_enabled=True, eps=0.2, tau=0.003, v_min=0.05)
    samples = [cases.Sample(0.01, -0.1, 0.0, 0.0, 1e-3)] * 3 + [cases.Sample(0.1, -0.3, 0.0, 0.0, 1e-3)]
    signals = run(core, p, samples)
    assert signals["f_out"][3] == pytest.approx(0.0, abs=1e-12)
    assert signals["reported"]["reset_active"] == [False, False, True, False]
    verdict = judge_port(params=p, **signals)
    assert verdict.passed and verdict.excused == 3 and verdict.resets == 1, verdict.message
    # without the reset the 3 uJ are owed at sample 3, where the PC could have paid them
    no_rule = judge_port(params=dataclasses.replace(p, reset_enabled=False), **{**signals, "reported": None})
    assert not no_rule.passed and no_rule.sample == 3 and no_rule.kind == "energy"
    assert no_rule.port_energy_J == pytest.approx(-3e-6)
    # a reset one sample later than the rule (tau = 4 ms) does not forgive it either
    late = judge_port(params=dataclasses.replace(p, tau=0.004), **{**signals, "reported": None})
    assert not late.passed and late.sample == 3


def test_held_pairing_energy_from_x_equals_that_from_v():
    p = core.PassivityParams(pairing=core.PAIRING_HELD)
    samples = cases.random_sequence(9, 300, eps=0.2).samples
    signals = run(core, p, samples)
    x, pos = [], 0.0
    for s in samples:
        pos += s.v * s.dt
        x.append(pos)
    a, b = judge_port(params=p, **signals), judge_port(params=p, x=x, **signals)
    assert a.passed and b.passed, (a.message, b.message)
    assert b.trace.port_energy_J == pytest.approx(a.trace.port_energy_J, rel=1e-9, abs=1e-15)
    assert list(a.trace.port_energy_J) == port_energy(signals["v"], signals["f_out"], signals["dt"],
                                                      pairing=core.PAIRING_HELD)


def test_paper_port_energy_is_the_sum_of_v_f_out_dt_without_resets_or_clipping():
    p = core.PassivityParams(f_max=1e6)
    signals = run(core, p, cases.random_sequence(3, 300, eps=0.2).samples)
    verdict = judge_port(params=p, **signals)
    assert verdict.trace.port_energy_J == pytest.approx(port_energy(signals["v"], signals["f_out"], signals["dt"]),
                                                        rel=1e-9, abs=1e-12)


def test_v_zero_is_judged_with_the_paper_pairing_and_excused_with_the_held():
    samples = cases.random_sequence(17, 400, eps=0.2).samples
    assert any(s.v == 0.0 for s in samples)
    zeros = sum(s.v == 0.0 for s in samples)
    paper = judge_port(params=core.PassivityParams(), **run(core, core.PassivityParams(), samples))
    held_p = core.PassivityParams(pairing=core.PAIRING_HELD)
    held = judge_port(params=held_p, **run(core, held_p, samples))
    assert paper.passed and held.passed
    assert paper.judged == len(samples) and paper.excused == 0
    assert held.excused == zeros and held.judged == len(samples) - zeros


# --- bad input --------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, name", [
    (dict(v=[0.1, 0.2], f_ve=[1.0], f_out=[1.0, 1.0]), "f_ve"),
    (dict(v=[0.1], f_ve=[math.nan], f_out=[1.0]), "f_ve"),
    (dict(v=[0.1], f_ve=[1.0], f_out=["x"]), "f_out"),
    (dict(v=[0.1], f_ve=[1.0], f_out=[1.0], dt=0.0), "dt"),
    (dict(v=[0.1], f_ve=[1.0], f_out=[1.0], reported={"alpha": [0.0]}), "alpha"),
    (dict(v=[0.1], f_ve=[1.0], f_out=[1.0], reported={"E_obs": []}), "E_obs"),
    (dict(v=[0.1], f_ve=[2e100], f_out=[1.0]), "f_ve"),  # beyond the core's input limit
])
def test_bad_signals_are_refused_naming_the_signal(kwargs, name):
    with pytest.raises(PortSignalError) as err:
        judge_port(**kwargs)
    assert err.value.name == name and "\n" not in str(err.value)


def test_bad_parameters_are_the_cores_error():
    with pytest.raises(core.PassivityParameterError):
        judge_port(v=[0.1], f_ve=[1.0], f_out=[1.0], params=core.PassivityParams(f_max=-1.0))


# --- any limits: the reference core always passes --------------------------------------------

@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), f_max=st.floats(0.5, 300.0), a_max=st.floats(0.0, 5000.0),
       pairing=st.sampled_from([core.PAIRING_PAPER, core.PAIRING_HELD]),
       reset_mode=st.sampled_from([core.RESET_ZERO, core.RESET_CREDIT_ONLY]),
       reset_order=st.sampled_from([core.RESET_AFTER_UPDATE, core.RESET_BEFORE_UPDATE]),
       v_min=st.sampled_from([0.0, 0.05]))
def test_reference_core_passes_with_any_finite_limits(seed, f_max, a_max, pairing, reset_mode, reset_order, v_min):
    p = core.PassivityParams(reset_enabled=True, f_max=f_max, a_max=a_max, pairing=pairing, reset_mode=reset_mode,
                             reset_order=reset_order, v_min=v_min)
    signals = run(core, p, cases.random_sequence(seed, 150, eps=p.eps).samples)
    verdict = judge_port(params=p, **signals)
    assert verdict.passed, verdict.message
