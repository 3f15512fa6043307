"""The conformance checks, each a function ``check(kit) -> Result``.

Every check drives fresh instances through :class:`tdpa.kit.driver.Instance` and judges what it
sees against the reference core (:mod:`tdpa.kit.cases`), against the FMU's own undisturbed runs
(bad input, state, lifecycle: so a wrong equation fails ``numbers`` alone) or against a fact of
the FMI standard.
``model_description`` (:mod:`tdpa.kit.interface`) reads the FMU's XML only; the others load the
FMU and run, one check per process (:mod:`tdpa.kit.runner`), so an FMU that crashes fails that
check and nothing else.
"""
from __future__ import annotations

import dataclasses
import math
import operator
import struct
import sys
from dataclasses import dataclass, field

from fmpy.fmi2 import fmi2OK
from tdpa.fmu_src import tdpa_passivity_core as core

from . import cases
from .cases import PARAMETERS, Config, Sample
from .driver import FmuFacts, Instance, status_name

__all__ = ["CHECK_NAMES", "DESCRIPTIONS", "Result", "Options", "Kit", "CHECKS"]

PASS, FAIL, SKIP = "pass", "fail", "skip"

DESCRIPTIONS = {
    "model_description": "the required variables exist with the core's causality, variability, type and unit",
    "numbers": "outputs equal the reference core sample by sample, in every supported configuration",
    "passivity": "the port's energy, from v, f_ve, f_hc and f_out alone, stays above its bound: the PC pays the "
                 "debt since the last reset up to what f_max/a_max let through; reported values agree with it",
    "bad_input": "NaN, inf and overflowing inputs are refused (non-OK) and a good retry continues undisturbed",
    "bad_parameters": "invalid parameters are refused at initialisation; the valid limits are accepted",
    "state": "get/set and serialise/deserialise FMU state reproduce the continuation bit for bit, also in a "
             "second instance of other parameters",
    "lifecycle": "fmi2Reset gives a fresh run, two instances do not interact, illegal calls give non-OK",
    "step_sizes": "at dT = 1 ms and 2 ms the reset waits round(tau/dT) samples, and outputs equal the core "
                  "(FMI 3 with a fixedInternalStepSize: whole fixed steps with the inputs held)",
}
CHECK_NAMES = tuple(DESCRIPTIONS)


@dataclass
class Result:
    check: str
    status: str  # pass | fail | skip
    summary: str  # one line: what was checked, or why it failed / was skipped
    details: list = field(default_factory=list)  # more lines (failures beyond the first, notes)
    mismatch: dict | None = None  # the first failing sample, when there is one
    duration_s: float = 0.0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Options:
    """How strict the kit is. ``rtol = atol = 0``: outputs must be equal (``==``) to the core's,
    for FMUs that claim bit-exactness (the default)."""

    rtol: float = 0.0
    atol: float = 0.0
    passivity_tol_J: float = 1e-12  # J, absolute tolerance of the port's energy bound (tdpa.kit.oracle)
    passivity_rtol: float = 1e-9  # of the energy through the account since the last reset, and of the forces
    # parameters the FMU does not expose, with the values it has built in (e.g. reset_enabled=True
    # for an FMU whose reset rule is always on); the core and the oracle use them
    assume: dict | None = None
    configs: tuple | None = None  # group names asked for; None: every group the FMU has variables for
    random_samples: int = 300  # per random sequence
    scenario_time_s: float = 0.8  # of each fig4/5/6 recording: the approach and the first bounces


class _Failure(Exception):
    """Raised inside a check to end it with a failure (``summary``, ``mismatch``)."""

    def __init__(self, summary: str, mismatch: dict | None = None):
        super().__init__(summary)
        self.summary = summary
        self.mismatch = mismatch


CheckFailure = _Failure  # its public name, for the checks of other modules (tdpa.kit.strict)


# ---------------------------------------------------------------------------------------------
# the context the checks run in


def _fmt(x) -> str:
    return repr(x) if isinstance(x, float) else str(x)


def _bits_equal(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return struct.pack("<d", float(a)) == struct.pack("<d", float(b))
    return a == b


class Kit:
    """One FMU under test, seen by the checks: its facts, the configurations to cover, options."""

    def __init__(self, facts: FmuFacts, options: Options, configs: list[Config], groups: set):
        self.facts = facts
        self.options = options
        self.configs = configs
        self.groups = groups  # groups covered (incl. opt-in ones asked for)
        self.has = set(facts.names)
        self._instances: list[Instance] = []
        self._count = 0

    # --- instances, parameters, inputs

    def open(self, label: str = "kit") -> Instance:
        self._count += 1
        inst = Instance(self.facts, f"{label}{self._count}")
        self._instances.append(inst)
        return inst

    def close_all(self) -> None:
        for inst in self._instances:
            inst.free()
        self._instances.clear()

    def params(self, config: Config) -> core.PassivityParams:
        """The configuration's parameters as the FMU has them: its overrides over the core's
        defaults, and the values the FMU has built in (``Options.assume``)."""
        return dataclasses.replace(config.params(), **(self.options.assume or {})).validate()

    def describe(self, config: Config) -> str:
        built_in = ", ".join(f"{k}={v}" for k, v in (self.options.assume or {}).items() if k not in config.overrides)
        return config.describe() + (f" with built-in {built_in}" if built_in else "")

    def parameters(self, config: Config | core.PassivityParams) -> dict:
        """Values of every parameter the FMU has, from the configuration (core defaults elsewhere)."""
        params = self.params(config) if isinstance(config, Config) else config
        return {n: getattr(params, n) for n in PARAMETERS if n in self.has}

    def adapt(self, samples) -> tuple[Sample, ...]:
        """The samples as the FMU can receive them: an input it lacks is 0 for the core too."""
        zero = {n: 0.0 for n in ("f_hc", "f_reset_noise") if n not in self.has}
        return tuple(dataclasses.replace(s, **zero) for s in samples) if zero else tuple(samples)

    def inputs(self, s: Sample) -> dict:
        return {k: v for k, v in s.inputs().items() if k in self.has}

    def reference(self, params, samples) -> list:
        """The core over ``samples`` as this FMU steps (:func:`tdpa.kit.cases.core_run`; an FMI 3
        FMU with a fixedInternalStepSize takes whole fixed steps with the inputs held)."""
        return cases.core_run(params, samples, fixed_step=self.facts.fixed_step)

    def start(self, config, label: str = "kit") -> Instance:
        inst = self.open(label)
        status, stage = inst.initialize(self.parameters(config))
        if status != fmi2OK:
            raise _Failure(f"{stage} gave {status_name(status)} for valid parameters "
                           f"{_describe(config)}: {inst.last_error() or 'no message'}")
        return inst

    # --- running and comparing

    def run(self, inst: Instance, samples) -> list:
        """Step through ``samples``; a list of output dicts, or an int status where a step failed."""
        outs = []
        for s in samples:
            status = inst.step(self.inputs(s), s.dt)
            outs.append(inst.outputs() if status == fmi2OK else status)
        return outs

    def equal(self, expected, actual) -> bool:
        if isinstance(expected, float) and isinstance(actual, float) and (self.options.rtol or self.options.atol):
            return abs(actual - expected) <= self.options.atol + self.options.rtol * abs(expected)
        return expected == actual

    def compare(self, expected: list, actual: list, samples, *, config, sequence: str, first: int = 0,
                bitwise: bool = False, inst: Instance | None = None) -> None:
        """Raise :class:`_Failure` at the first sample where ``actual`` differs from ``expected``."""
        tolerant = self.options.rtol or self.options.atol
        same = _bits_equal if bitwise else self.equal if tolerant else operator.eq

        def where(n: int, s) -> dict:  # the report of a difference, built only for one
            return dict(config=_describe(config), sequence=sequence, sample=n, inputs=self.inputs(s) | {"dT": s.dt})

        for n, (e, a, s) in enumerate(zip(expected, actual, samples, strict=True), start=first):
            if isinstance(e, Exception):
                if isinstance(a, int):
                    continue  # both refuse this sample
                raise _Failure(f"{sequence}, sample {n}: the core refuses it ({e}) but the FMU accepted it",
                               dict(where(n, s), expected=f"refused: {e}", actual=a))
            if isinstance(a, int):
                msg = inst.last_error() if inst is not None else ""
                raise _Failure(f"{sequence}, sample {n}: fmi2DoStep gave {status_name(a)}"
                               f"{': ' + msg if msg else ''} where the core accepts the sample",
                               dict(where(n, s), expected=_subset(e, self.has), actual=status_name(a)))
            differs = [k for k in a if not same(e[k], a[k])]
            if differs:
                shown = ", ".join(f"{k} = {_fmt(a[k])}, core {_fmt(e[k])}" for k in differs[:3])
                raise _Failure(f"{sequence}, sample {n}: " + shown,
                               dict(where(n, s), expected=_subset(e, a), actual=a, differs=differs))


def _subset(d: dict, keys) -> dict:
    return {k: d[k] for k in d if k in keys}


def _describe(config) -> str:
    if isinstance(config, Config):
        return config.describe()
    return str(config)


_PROBE_OUT = [sys.stderr]


def probe(text: str) -> None:
    """Say what the check is about to do (the runner reports the last one if the process dies)."""
    print(f"kit-probe: {text}", file=_PROBE_OUT[0], flush=True)


def _pick(kit: Kit, *preferred: str) -> Config:
    by_name = {c.name: c for c in kit.configs}
    for name in preferred:
        if name in by_name:
            return by_name[name]
    return kit.configs[0]


# ---------------------------------------------------------------------------------------------
# the checks that run the FMU


def numbers(kit: Kit) -> Result:
    opt = kit.options
    total = 0
    seqs_per_config = 0
    for i, cfg in enumerate(kit.configs):
        params = kit.params(cfg)
        seqs = [cases.random_sequence(1000 + 17 * i + k, opt.random_samples, **cases.thresholds(params),
                                      noise=cfg.noise, with_hc="f_hc" in kit.has) for k in range(2)]
        # one closed-loop recording each, in turn; fig5, fig4, fig6 first meet their own
        # configurations (defaults, pc_off, reset)
        seqs.append(cases.scenario_sequences(opt.scenario_time_s)[i % 3])
        seqs_per_config = len(seqs)
        for seq in seqs:
            samples = kit.adapt(seq.samples)
            probe(f"numbers: {cfg.name} on {seq.name}")
            inst = kit.start(cfg)
            initial, got = dataclasses.asdict(core.initial_outputs(core.initial_state())), inst.outputs()
            differs = [k for k in got if not kit.equal(initial[k], got[k])]
            if differs:
                raise _Failure("after initialisation: " + ", ".join(
                    f"{k} = {_fmt(got[k])}, core {_fmt(initial[k])}" for k in differs[:3]),
                    dict(config=cfg.describe(), sequence="outputs after fmi2ExitInitializationMode",
                         expected=_subset(initial, got), actual=got, differs=differs))
            kit.compare(kit.reference(params, samples), kit.run(inst, samples), samples,
                        config=cfg, sequence=seq.name, inst=inst)
            inst.free()
            total += len(samples)
    tol = "exact (==)" if not (opt.rtol or opt.atol) else f"rtol {opt.rtol:g}, atol {opt.atol:g}"
    return Result("numbers", PASS, f"{len(kit.configs)} configurations x {seqs_per_config} sequences "
                  f"(2 random, 1 of the fig4/fig5/fig6 closed-loop recordings), {total} samples equal to the "
                  f"core, {tol}",
                  details=["configurations: " + ", ".join(c.name for c in kit.configs)])


def passivity(kit: Kit) -> Result:
    """The port judged by the oracle (:mod:`tdpa.kit.passivity`)."""
    from .passivity import judge_kit_runs

    outcome = judge_kit_runs(kit, probe)
    if outcome.status == FAIL:
        raise _Failure(outcome.summary, outcome.mismatch)
    return Result("passivity", outcome.status, outcome.summary, details=outcome.details)


def _bad_input_probes(kit: Kit) -> list[tuple[str, dict]]:
    probes = []
    for name in cases.INPUTS:
        if name not in kit.has:
            continue
        for bad in (math.nan, math.inf, -math.inf, 2.0 * core.INPUT_LIMIT):
            probes.append((f"{name} = {bad!r}", {name: bad}))
    # finite, each within double range, but their product overflows
    probes.append(("v = 1e300, f_ve = 1e300", {"v": 1e300, "f_ve": 1e300}))
    probes.append(("v = -1e300, f_ve = 1e300", {"v": -1e300, "f_ve": 1e300}))
    return probes


def bad_input(kit: Kit) -> Result:
    cfg = _pick(kit, "reset", "defaults")
    params = kit.params(cfg)
    seq = cases.random_sequence(41, 80, eps=params.eps, with_hc="f_hc" in kit.has)
    samples = kit.adapt(seq.samples)
    head, tail = samples[:40], samples[40:]
    # the yardstick is the FMU's own undisturbed run (its numbers are the numbers check's business)
    probe("bad_input: undisturbed run")
    inst = kit.start(cfg)
    undisturbed = kit.run(inst, samples)
    inst.free()
    _all_ok(undisturbed, inst, "the undisturbed run")
    tried = []
    for label, bad in _bad_input_probes(kit):
        bad_sample = dataclasses.replace(tail[0], **bad)
        refused = kit.reference(params, head + (bad_sample,))[-1]
        if not isinstance(refused, core.PassivityInputError):
            continue  # the core takes it: not a bad input
        probe(f"bad_input: {label}")
        inst = kit.start(cfg)
        kit.run(inst, head)
        status = inst.step(kit.inputs(bad_sample), bad_sample.dt)
        where = dict(config=cfg.describe(), sequence=seq.name, sample=40, inputs=kit.inputs(bad_sample))
        if status == fmi2OK:
            raise _Failure(f"{label} at sample 40 was accepted (fmi2OK); the core refuses it: {refused}",
                           dict(where, expected="a non-OK status", actual=status_name(status) + ", outputs "
                                + str(inst.outputs())))
        kit.compare(undisturbed[40:], kit.run(inst, tail), tail, config=cfg, bitwise=True,
                    sequence=f"{seq.name}, retried after {label} was refused, against the undisturbed run",
                    first=40, inst=inst)
        message = inst.last_error()
        tried.append(f"{label}: {status_name(status)}" + (f" ({message})" if message else ""))
        inst.free()
    return Result("bad_input", PASS, f"{len(tried)} bad inputs refused with a non-OK status, each good retry "
                  f"continued exactly like the undisturbed run", details=tried)


def _all_ok(outs, inst: Instance, what: str) -> None:
    for n, o in enumerate(outs):
        if isinstance(o, int):
            raise _Failure(f"{what}: fmi2DoStep gave {status_name(o)} at sample {n}: "
                           f"{inst.last_error() or 'no message'}")


# value candidates per parameter, valid and invalid; which is which the core decides
_PARAMETER_PROBES = {
    "eps": (-0.1, -1e-300, math.nan, math.inf, -math.inf, 0.0),
    "tau": (-0.001, math.nan, math.inf, -math.inf, 0.0),
    "f_max": (0.0, -5.0, math.nan, math.inf, -math.inf, 1e-9),
    "v_min": (-1.0, math.nan, math.inf, -math.inf, 0.0),
    "a_max": (-1.0, math.nan, math.inf, -math.inf, 0.0),
    "pairing": (2, -1, 7),
    "reset_mode": (2, -1),
    "reset_signal": (2, -1),
    "reset_order": (2, -1),
}


def bad_parameters(kit: Kit) -> Result:
    refused, accepted, problems = [], [], []
    base = core.PassivityParams(reset_enabled=True)
    for name, values in _PARAMETER_PROBES.items():
        if name not in kit.has:
            continue
        for value in values:
            label = f"{name} = {value!r}"
            try:
                dataclasses.replace(base, **{name: value}).validate()
                valid = True
            except core.PassivityParameterError:
                valid = False
            probe(f"bad_parameters: {label}")
            inst = kit.open()
            status, stage = inst.initialize(kit.parameters(base) | {name: value})
            if valid and status != fmi2OK:
                problems.append(f"valid {label} refused: {stage} gave {status_name(status)}: "
                                f"{inst.last_error() or 'no message'}")
            elif not valid and status == fmi2OK:
                problems.append(f"invalid {label} accepted (fmi2ExitInitializationMode gave fmi2OK)")
            elif valid:
                accepted.append(label)
            else:
                refused.append(f"{label}: {stage} {status_name(status)}")
            inst.free()
    if problems:
        raise _Failure(problems[0] + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""),
                       {"config": "reset on, otherwise core defaults", "problems": problems})
    if not refused:
        return Result("bad_parameters", SKIP, "the FMU has none of the parameters the kit can probe")
    return Result("bad_parameters", PASS, f"{len(refused)} invalid parameter values refused at initialisation, "
                  f"{len(accepted)} valid limits ({', '.join(accepted)}) accepted", details=refused)


def state(kit: Kit) -> Result:
    f = kit.facts
    if not (f.can_get_set_state or f.can_serialize_state):
        return Result("state", SKIP, "the FMU declares neither canGetAndSetFMUstate nor canSerializeFMUstate")
    if not f.can_get_set_state:
        return Result("state", SKIP, "the FMU does not declare canGetAndSetFMUstate")
    cfg = _pick(kit, "clip_reset", "held_reset", "reset", "defaults")
    params = kit.params(cfg)
    seq = cases.random_sequence(77, 160, eps=params.eps, with_hc="f_hc" in kit.has)
    samples = kit.adapt(seq.samples)
    head, tail = samples[:80], samples[80:]
    probe("state: get, run on, set, run again")
    inst = kit.start(cfg)
    kit.run(inst, head)
    t_snap, at_snap = inst.time, inst.outputs()
    snap = inst.fmu.getFMUstate()
    first = kit.run(inst, tail)
    _all_ok(first, inst, "the run on from the saved state")
    done = ["getFMUstate/setFMUstate"]

    def again(target: Instance, what: str):
        target.time = t_snap
        restored = target.outputs()
        differs = [k for k in at_snap if not _bits_equal(at_snap[k], restored[k])]
        if differs:
            raise _Failure(f"after {what} the outputs are not those of the saved state: "
                           + ", ".join(f"{k} = {_fmt(restored[k])}, saved {_fmt(at_snap[k])}" for k in differs[:3]),
                           dict(config=cfg.describe(), sequence=seq.name, sample=79, expected=at_snap, actual=restored))
        kit.compare(first, kit.run(target, tail), tail, config=cfg,
                    sequence=f"{seq.name}, continued after {what}", first=80, bitwise=True, inst=target)

    status = inst.call(inst.fmu.setFMUstate, snap)
    if status != fmi2OK:
        raise _Failure(f"fmi2SetFMUstate gave {status_name(status)}: {inst.last_error() or 'no message'}")
    again(inst, "fmi2SetFMUstate")
    if f.can_serialize_state:
        probe("state: serialise, deserialise into this and a fresh instance")
        blob = inst.fmu.serializeFMUstate(snap)
        # the second instance runs another configuration: the state must bring the parameters
        other = next((c for c in kit.configs if c.name != cfg.name), cfg)
        for target, what in ((inst, "fmi2DeSerializeFMUstate into the same instance"),
                             (kit.start(other, "other"), f"fmi2DeSerializeFMUstate into a second instance "
                                                         f"initialised with {other.name}")):
            restored = target.fmu.deSerializeFMUstate(blob)
            status = target.call(target.fmu.setFMUstate, restored)
            if status != fmi2OK:
                raise _Failure(f"fmi2SetFMUstate of a deserialised state gave {status_name(status)}: "
                               f"{target.last_error() or 'no message'}")
            again(target, what)
            target.fmu.freeFMUstate(restored)
        done.append(f"serialise/deserialise into the same and a second instance ({other.name})")
    inst.fmu.freeFMUstate(snap)
    return Result("state", PASS, f"state saved at sample 80 of {len(samples)} ({cfg.name}); "
                  f"{' and '.join(done)} reproduce the {len(tail)}-sample continuation bit for bit")


def lifecycle(kit: Kit) -> Result:
    done = []
    cfg_a = _pick(kit, "reset_eps0.5_tau5ms", "reset", "defaults")
    cfg_b = _pick(kit, "held", "clip_f_max20", "pc_off", "defaults")
    pa, pb = kit.params(cfg_a), kit.params(cfg_b)
    sa = kit.adapt(cases.random_sequence(51, 120, eps=pa.eps, with_hc="f_hc" in kit.has).samples)
    sb = kit.adapt(cases.random_sequence(52, 120, eps=pb.eps, with_hc="f_hc" in kit.has).samples)

    probe("lifecycle: run, fmi2Reset, run again")
    inst = kit.start(cfg_a)
    ea = kit.run(inst, sa)  # the yardsticks here are the FMU's own runs; the core is the numbers check's
    _all_ok(ea, inst, "the first run")
    status = inst.call(inst.fmu.reset)
    if status != fmi2OK:
        raise _Failure(f"fmi2Reset gave {status_name(status)}: {inst.last_error() or 'no message'}")
    status, stage = inst.initialize(kit.parameters(cfg_a))
    if status != fmi2OK:
        raise _Failure(f"after fmi2Reset, {stage} gave {status_name(status)}: {inst.last_error() or 'no message'}")
    kit.compare(ea, kit.run(inst, sa), sa, config=cfg_a, sequence="run after fmi2Reset, against the first run",
                bitwise=True, inst=inst)
    inst.free()
    done.append("fmi2Reset then the same run: equal to the first")

    probe("lifecycle: two interleaved instances")
    alone = kit.start(cfg_b, "b_alone")
    eb = kit.run(alone, sb)
    _all_ok(eb, alone, "instance b alone")
    alone.free()
    a, b = kit.start(cfg_a, "a"), kit.start(cfg_b, "b")
    oa, ob = [], []
    for s, r in zip(sa, sb, strict=True):
        oa += kit.run(a, (s,))
        ob += kit.run(b, (r,))
    kit.compare(ea, oa, sa, config=cfg_a, sequence="instance a interleaved with b, against a alone",
                bitwise=True, inst=a)
    kit.compare(eb, ob, sb, config=cfg_b, sequence="instance b interleaved with a, against b alone",
                bitwise=True, inst=b)
    a.free()
    b.free()
    done.append(f"two instances ({cfg_a.name}, {cfg_b.name}) stepped in turn: each as when run alone")

    illegal = []

    def expect_refusal(label: str, action):
        probe(f"lifecycle: {label}")
        status = action()
        if status == fmi2OK:
            illegal.append(f"{label}: fmi2OK")
        else:
            done.append(f"{label}: {status_name(status)}")

    first = kit.inputs(sa[0])

    def step_before_init():
        i = kit.open()
        i.set(first)
        return i.call(i.fmu.doStep, currentCommunicationPoint=0.0, communicationStepSize=1e-3)

    def step_in_init_mode():
        i = kit.open()
        i.call(i.fmu.setupExperiment, startTime=0.0)
        i.call(i.fmu.enterInitializationMode)
        return i.call(i.fmu.doStep, currentCommunicationPoint=0.0, communicationStepSize=1e-3)

    def step_after_terminate():
        i = kit.start(cfg_a)
        kit.run(i, sa[:5])
        i.call(i.fmu.terminate)
        return i.call(i.fmu.doStep, currentCommunicationPoint=i.time, communicationStepSize=1e-3)

    expect_refusal("fmi2DoStep before initialisation", step_before_init)
    expect_refusal("fmi2DoStep in initialisation mode", step_in_init_mode)
    expect_refusal("fmi2DoStep after fmi2Terminate", step_after_terminate)
    fixed = [n for n in PARAMETERS if n in kit.has and n in kit.facts.fixed]
    if fixed:
        name = fixed[0]

        def set_fixed_after_init():
            i = kit.start(cfg_a)
            value = getattr(pa, name)
            other = (not value) if isinstance(value, bool) else (value + 1 if isinstance(value, int) else value * 2 + 1)
            return i.set({name: other})

        expect_refusal(f"fmi2Set of the fixed parameter {name} after initialisation", set_fixed_after_init)
    if "time" in kit.groups:
        def wrong_time():
            i = kit.start(cfg_a)
            kit.run(i, sa[:5])
            i.set(kit.inputs(sa[5]))
            status = i.call(i.fmu.doStep, currentCommunicationPoint=i.time + 0.5, communicationStepSize=1e-3)
            if status != fmi2OK:  # refused: the right time must then continue undisturbed
                kit.compare(ea[5:], kit.run(i, sa[5:]), sa[5:], config=cfg_a, bitwise=True, inst=i, first=5,
                            sequence="continued after a refused wrong currentCommunicationPoint")
            return status

        expect_refusal("fmi2DoStep at currentCommunicationPoint = own time + 0.5 s", wrong_time)
    if illegal:
        raise _Failure(f"illegal call accepted: {illegal[0]}", {"accepted": illegal})
    return Result("lifecycle", PASS, f"fmi2Reset gives a fresh run; two instances do not interact; "
                  f"{len(done) - 2} illegal calls refused", details=done)


def step_sizes(kit: Kit) -> Result:
    built_in = kit.options.assume or {}
    if "reset" not in kit.groups or not {"eps", "tau"} <= kit.has or not (
            "reset_enabled" in kit.has or built_in.get("reset_enabled")):
        return Result("step_sizes", SKIP, "the FMU has no reset rule the kit can configure (reset_enabled, eps, tau)")
    judged = [n for n in ("reset_active", "reset_count") if n in kit.has]
    if not judged:
        return Result("step_sizes", SKIP, "the FMU publishes neither reset_active nor reset_count")
    facts, held, exact_at_fixed = [], [], set()
    fixed = kit.facts.fixed_step
    for dt in (1e-3, 2e-3):
        for tau in (0.01, 0.006):
            params = dataclasses.replace(core.PassivityParams(reset_enabled=True, eps=0.2, tau=tau),
                                         **built_in).validate()
            # contact (the PO moves), then a quiet stretch long enough for the reset, twice; then
            # the random blocks, whose quiet stretches are of every length
            rnd = cases.random_sequence(61, 150, eps=0.2, dt=dt, with_hc="f_hc" in kit.has).samples
            quiet = tuple(Sample(0.05 * (-1) ** k, 0.05, 0.0, 0.0, dt) for k in range(25))
            contact = tuple(dataclasses.replace(s, f_ve=abs(s.f_ve) + 5.0) for s in rnd[:15])
            samples = kit.adapt(contact + quiet + contact + quiet + rnd)
            label = f"dT = {dt * 1e3:g} ms, tau = {tau * 1e3:g} ms"
            config = f"reset_enabled, eps = 0.2 N, {label}"
            probe(f"step_sizes: {label}")
            inst = kit.start(params)
            outs = kit.run(inst, samples)
            _all_ok(outs, inst, label)
            inst.free()
            core_outs = kit.reference(params, samples)
            # the quiet sample at which the core's reset first fires (round(tau/dT) at a fixed dT)
            want = [bool(o["reset_active"]) for o in core_outs[15:40]].index(True) + 1
            fired = [bool(o["reset_active"]) if "reset_active" in o else None for o in outs[15:40]]
            if fired[0] is not None:
                got = fired.index(True) + 1 if True in fired else None
                if got != want:
                    raise _Failure(f"{label}: the reset first fires at quiet sample {got}, expected "
                                   f"round(tau/dT) = {want}",
                                   dict(config=config, expected=f"reset_active first at quiet sample {want}",
                                        actual=f"first at quiet sample {got}"))
            # the reset's timing sample by sample (the PO's numbers are the numbers check's)
            expected = [{k: o[k] for k in judged} for o in core_outs]
            kit.compare(expected, [{k: o[k] for k in judged} for o in outs], samples, config=config,
                        sequence=f"contact, quiet and random blocks at dT = {dt * 1e3:g} ms", inst=inst)
            facts.append(f"{label}: reset after {want} quiet samples")
            # an FMU with a fixed internal step: a longer step is whole fixed steps with the inputs
            # held, every output; judged only where the same sequence at the fixed step is exact,
            # so that a wrong equation stays the numbers check's
            if fixed is not None and dt == fixed:
                try:
                    kit.compare(core_outs, outs, samples, config=config, sequence="")
                    exact_at_fixed.add(tau)
                except _Failure:
                    pass
            elif fixed is not None and tau in exact_at_fixed:
                kit.compare(core_outs, outs, samples, config=config, inst=inst,
                            sequence=f"{round(dt / fixed)} fixed internal steps with the inputs held per step")
                held.append(label)
    return Result("step_sizes", PASS, "; ".join(facts[::2]) + f" (and at tau = 6 ms); {', '.join(judged)} "
                  f"equal the core's sample by sample at both steps"
                  + (f"; every output equals whole fixed steps of {fixed * 1e3:g} ms with the inputs held "
                     f"({len(held)} runs)" if held else ""))


CHECKS = {"numbers": numbers, "passivity": passivity, "bad_input": bad_input, "bad_parameters": bad_parameters,
          "state": state, "lifecycle": lifecycle, "step_sizes": step_sizes}


def run_check(name: str, kit: Kit, table: dict | None = None) -> Result:
    """Run one FMU-loading check of ``table`` (default :data:`CHECKS`; every check of the kit:
    :data:`tdpa.kit.registry.CHECKS`); a :class:`_Failure` becomes a failed result."""
    try:
        return (CHECKS if table is None else table)[name](kit)
    except _Failure as fail:
        return Result(name, FAIL, fail.summary, mismatch=fail.mismatch)
    except Exception as err:  # fmpy or the FMU misbehaving in a way the check did not foresee
        return Result(name, FAIL, f"the check stopped on {type(err).__name__}: {err}")
    finally:
        kit.close_all()
