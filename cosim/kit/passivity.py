"""The kit's ``passivity`` check: the FMU's port judged by the oracle (:mod:`tdpa.kit.oracle`).

The kit drives the FMU with its input sequences in every configuration covered, reads ``f_out``
and hands the port's signals (``v``, ``f_ve``, ``f_hc``, ``f_reset_noise``, ``dT``, ``f_out``)
to :func:`tdpa.kit.oracle.judge_port` with the configuration's parameters. The energy is judged
from those signals alone; ``E_obs``, ``f_pc``, ``E_pc``, ``reset_active`` and ``reset_count``,
where the FMU has them, are checked against the oracle's numbers, never used to judge it.

Tolerance: ``Options.passivity_tol_J`` (1e-12 J) plus ``Options.passivity_rtol`` (1e-9) of the
energy that went through the account since the last reset; the same ``rtol`` of the forces for
``f_pc`` and ``|f_out| <= f_max``. Limits: a deficit is excused only where ``f_max``, ``a_max``
or ``v_min`` kept a PC asking for the whole debt from paying it, and only by the energy they
withheld; it must be paid where they leave room. Resets: where the rule, applied to the inputs,
fires (the core's rule), never where the FMU says it reset. With the PC off: ``f_out =
clip(f_ve + f_hc)``. See :mod:`tdpa.kit.oracle` for the exact rule.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from . import cases
from .driver import status_name
from .oracle import REPORTED, PortSignalError, judge_port

__all__ = ["Outcome", "judge_kit_runs"]


@dataclass
class Outcome:
    """What the check found: ``status`` pass, fail or skip, one summary line, details, and for a
    failure the first failing sample (``tdpa.kit.checks`` turns it into the check's result)."""

    status: str
    summary: str
    details: list = field(default_factory=list)
    mismatch: dict | None = None


def judge_kit_runs(kit, probe) -> Outcome:
    """Run ``kit`` (a :class:`tdpa.kit.checks.Kit`) in its configurations and judge each run's
    port with :func:`tdpa.kit.oracle.judge_port`; ``probe(text)`` announces each run."""
    configs = list(kit.configs)
    if not configs:
        return Outcome("skip", "no configuration to run")
    opt = kit.options
    judged = limited = excused = resets = 0
    reported = [n for n in REPORTED if n in kit.has]
    for i, cfg in enumerate(configs):
        params = kit.params(cfg)
        seqs = [cases.random_sequence(3000 + 11 * i, opt.random_samples, **cases.thresholds(params), noise=cfg.noise,
                                      with_hc="f_hc" in kit.has),
                cases.scenario_sequences(opt.scenario_time_s)[i % 3]]
        for seq in seqs:
            samples = kit.adapt(seq.samples)
            probe(f"passivity: {cfg.name} on {seq.name}")
            inst = kit.start(cfg)
            outs = kit.run(inst, samples)
            for n, o in enumerate(outs):
                if isinstance(o, int):
                    return Outcome("fail", f"{cfg.name}, {seq.name}, sample {n}: fmi2DoStep gave {status_name(o)}: "
                                   f"{inst.last_error() or 'no message'}",
                                   mismatch=dict(config=kit.describe(cfg), sequence=seq.name, sample=n,
                                                 inputs=kit.inputs(samples[n]) | {"dT": samples[n].dt},
                                                 actual=status_name(o)))
            inst.free()
            try:
                verdict = judge_port(
                    v=[s.v for s in samples], f_ve=[s.f_ve for s in samples], f_hc=[s.f_hc for s in samples],
                    f_reset_noise=[s.f_reset_noise for s in samples], dt=[s.dt for s in samples],
                    f_out=[o["f_out"] for o in outs], params=params,
                    reported={name: [o[name] for o in outs] for name in reported},
                    tol_J=opt.passivity_tol_J, rtol=opt.passivity_rtol)
            except PortSignalError as err:  # the kit's inputs are finite: a non-finite f_out is the FMU's
                return Outcome("fail", f"{cfg.name}, {seq.name}: {err}",
                               mismatch=dict(config=kit.describe(cfg), sequence=seq.name))
            if not verdict.passed:
                k, t = verdict.sample, verdict.trace
                return Outcome(
                    "fail", f"{cfg.name}, {seq.name}, {verdict.message}",
                    mismatch=dict(config=kit.describe(cfg), sequence=seq.name, sample=k,
                         inputs=kit.inputs(samples[k]) | {"dT": samples[k].dt},
                         expected={"bound on the port energy": verdict.bound_J, "PO from the signals": t.po_J[k],
                                   "f_pc = f_out - clip(f_ve + f_hc)": t.f_pc_N[k], "reset rule fires": t.reset[k],
                                   "withheld by the limits": t.withheld_J[k]},
                         actual={"port energy": verdict.port_energy_J} | outs[k], failed=verdict.kind))
            judged += verdict.judged
            limited += verdict.limited
            excused += verdict.excused
            resets += verdict.resets
    checked = f"; {', '.join(reported)} agree with it" if reported else ""
    return Outcome(
        "pass",
        f"{judged} samples in {len(configs)} configurations judged from v, f_ve, f_hc and f_out: the port's "
        f"energy since the last reset never below -({opt.passivity_tol_J:g} J + {opt.passivity_rtol:g} of the "
        f"energy through it) less what the limits withheld{checked}",
        details=[f"{limited} samples where f_max or a_max withheld energy from the PC, {excused} where it could "
                 f"not act (|v| <= v_min, or v = 0 with the held pairing), {resets} samples where the reset "
                 f"rule fired", "configurations: " + ", ".join(c.name for c in configs)])
