"""The kit's sequences begin with the boundary samples of the configuration being run (its own
eps, v_min, f_max, tau), so a comparison moved by one ulp at a threshold other than the default's
fails the kit: here the PC's velocity threshold ``abs(v) > v_min`` made ``>=``, which sequences
with the boundaries at the default v_min = 0 (where ``v != 0`` decides) cannot see.
"""
from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import test_kit
from tdpa.fmu_src import tdpa_passivity_core as core
from tdpa.kit import Options, cases, run_kit

V_MIN_MUTANT = [(test_kit.CORE, "and abs(v) > params.v_min:", "and abs(v) >= params.v_min:")]
V_MIN_CONFIG = next(c for c in cases.CONFIGS if c.name == "v_min")


def mutant_core(edits):
    """The core module with ``edits`` applied, loaded under a name of its own."""
    text = Path(core.__file__).read_text()
    for _, old, new in edits:
        assert text.count(old) == 1, f"the mutation no longer applies to the core: {old!r}"
        text = text.replace(old, new)
    spec = importlib.util.spec_from_loader("_mutant_core_v_min_ge", loader=None)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    exec(compile(text, "<v_min >= core>", "exec"), module.__dict__)
    return module


def outputs(module, params, samples) -> list[dict]:
    p = module.PassivityParams(**dataclasses.asdict(params)).validate()
    state, outs = module.initial_state(), []
    for s in samples:
        state, o = module.passivity_step(p, state, v=s.v, f_ve=s.f_ve, f_hc=s.f_hc, dt=s.dt,
                                         f_reset_noise=s.f_reset_noise)
        outs.append(dataclasses.asdict(o))
    return outs


def first_difference(a: list[dict], b: list[dict]) -> int | None:
    return next((k for k, (x, y) in enumerate(zip(a, b, strict=True)) if x != y), None)


def test_thresholds_are_the_configurations_own():
    p = core.PassivityParams(eps=0.3, v_min=0.02, f_max=35.0, tau=0.004)
    assert cases.thresholds(p) == {"eps": 0.3, "v_min": 0.02, "f_max": 35.0, "tau": 0.004}
    seq = cases.random_sequence(3, 300, **cases.thresholds(p)).samples
    edge = cases.boundary_samples(eps=0.3, v_min=0.02, f_max=35.0, tau=0.004)
    assert list(seq[:len(edge)]) == edge
    # every configuration's sequences of the kit's length begin with its own boundary samples
    for cfg in cases.CONFIGS:
        params = cfg.params()
        edge = cases.boundary_samples(**cases.thresholds(params))
        assert list(cases.random_sequence(1, 300, **cases.thresholds(params)).samples[:len(edge)]) == edge, cfg.name


def test_the_v_min_mutant_is_seen_only_by_sequences_with_the_configurations_v_min():
    params = V_MIN_CONFIG.params()
    assert params.v_min != core.PassivityParams().v_min
    mutant = mutant_core(V_MIN_MUTANT)
    for seed in range(1000, 1006):
        # the boundaries at the default v_min: the mutant is the core, sample for sample
        old = cases.random_sequence(seed, 300, eps=params.eps).samples
        assert first_difference(outputs(core, params, old), outputs(mutant, params, old)) is None
        # at the configuration's own v_min it is not: the PC acts at |v| == v_min after a debt
        new = cases.random_sequence(seed, 300, **cases.thresholds(params)).samples
        k = first_difference(outputs(core, params, new), outputs(mutant, params, new))
        assert k is not None and abs(new[k].v) == params.v_min, seed


def test_the_kit_fails_the_v_min_mutant_fmu_at_the_configured_v_min(tmp_path, monkeypatch):
    fmu = test_kit.build_mutant(tmp_path, monkeypatch, V_MIN_MUTANT)
    report = run_kit(fmu, checks=["numbers"], options=Options(configs=("v_min",)))
    r = report.result("numbers")
    assert r.status == "fail", r.summary
    m = r.mismatch
    assert m["config"].startswith("v_min "), m["config"]
    assert abs(m["inputs"]["v"]) == V_MIN_CONFIG.params().v_min
    assert "alpha" in m["differs"] or "f_out" in m["differs"]
