"""The fixed call sequence the platform tests run through ``tests/drivers/fmu_driver.c``, what
the Python core says every line of its output must be, and the comparison of the two.

The script holds the controller's reference case (:func:`tdpa.build.reference_results.controller_reference_case`),
two parameter sets stepped through inputs that reach every branch of the core (clipping, the
a_max cap, v_min, both pairings and reset orders, subnormal and huge values, results that
overflow) with refused inputs (NaN, inf, beyond the input limit) mixed in, and refused calls:
parameters the core rejects, a parameter set in step mode, a step at the wrong time, and a
communication step other than 1 ms (FMI 2: one sample of that length, warned once; FMI 3: whole
fixed steps with the inputs held, warned once, any other size refused). Doubles travel as their
IEEE bits in hex both ways, so nothing is lost to decimal conversion.
"""
from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import read_model_description
from tdpa.build.reference_results import controller_reference_case
from tdpa.fmu_src import tdpa_passivity_core as core

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
DT = 1e-3


def bits(x: float) -> str:
    """The 16 hex digits of a double's IEEE 754 bits (the driver's number format)."""
    return struct.pack(">d", float(x)).hex()


@dataclass(frozen=True)
class Interface:
    """What the script needs from an FMU's modelDescription.xml."""

    fmi_version: str  # "2.0" or "3.0"
    token: str  # FMI 2 guid or FMI 3 instantiationToken
    vr: dict  # name -> value reference
    kind: dict  # name -> "real", "int" or "bool"
    outputs: tuple  # output names in value-reference order

    @classmethod
    def of(cls, fmu: Path | str) -> "Interface":
        md = read_model_description(str(fmu))
        kinds = {"Real": "real", "Float64": "real", "Integer": "int", "Int32": "int", "Boolean": "bool"}
        vr = {v.name: v.valueReference for v in md.modelVariables}
        kind = {v.name: kinds[v.type] for v in md.modelVariables if v.type in kinds}
        outs = tuple(sorted((v.name for v in md.modelVariables if v.causality == "output"), key=vr.get))
        return cls(md.fmiVersion, md.guid, vr, kind, outs)  # fmpy keeps FMI 3's instantiationToken there too


@dataclass
class Call:
    """One expected call record: the status line, the value lines, and the messages logged with
    status Warning or worse (each given as a text the message must end with)."""

    line: str
    status: int
    values: list = field(default_factory=list)
    logs: list = field(default_factory=list)  # [(status, required ending)]
    where: str = ""


class Script:
    """Script lines for the driver and the calls the core expects, written together."""

    def __init__(self, iface: Interface):
        self.iface = iface
        self.lines: list[str] = []
        self.calls: list[Call] = []

    def call(self, line: str, status: int, *, logs=(), values=(), where: str = "") -> None:
        self.lines.append(line)
        self.calls.append(Call(line.split()[0], status, list(values), list(logs), where))

    def set(self, name: str, value, status: int = OK, *, logs=(), where: str = "") -> None:
        kind = self.iface.kind[name]
        text = bits(value) if kind == "real" else str(int(value))
        self.call(f"{kind} {self.iface.vr[name]} {text}", status, logs=logs, where=where)

    def save(self, where: str = "") -> None:
        """Get and serialise the FMU state: the driver prints the blob (any bytes accepted)."""
        self.lines.append("save")
        self.calls.append(Call("save", OK, None, [], where))

    def restore(self, blob: str, where: str = "") -> None:
        self.call(f"restore {blob}", OK, where=where)

    def init(self, t0: float = 0.0) -> None:
        self.lines.append(f"init {bits(t0)}")
        self.calls.append(Call("setup", OK))
        self.calls.append(Call("init", OK))

    def get_outputs(self, values: dict, where: str) -> None:
        """Get every output; ``values`` holds what the core says they are."""
        for kind, command in (("real", "getreal"), ("int", "getint"), ("bool", "getbool")):
            names = [n for n in self.iface.outputs if self.iface.kind[n] == kind]
            if not names:
                continue
            vrs = [self.iface.vr[n] for n in names]
            lines = []
            for n, vr in zip(names, vrs, strict=True):
                if kind == "real":
                    lines.append(f"r {vr} {bits(values[n])}")
                else:
                    lines.append(f"{kind[0]} {vr} {int(values[n])}")
            self.call(f"{command} {' '.join(map(str, vrs))}", OK, values=lines, where=where)


def _set_parameters(s: Script, parameters: dict) -> None:
    for name, value in parameters.items():
        s.set(name, value)


def run_case(s: Script, label: str, parameters: dict, samples, *, dt: float = DT, t0: float = 0.0,
             instance: bool = True, after: tuple | None = None) -> tuple:
    """An instance with ``parameters`` stepped through ``samples`` (v, f_ve, f_hc, noise); every
    output after every step is the core's, a refused sample is discarded with the core's message
    and leaves every output as it was. The grid time comes from the count of accepted steps.
    ``after``: go on from a returned ``(state, outputs, steps)`` instead of the initial state.
    Returns ``(state, outputs, steps)`` after the last sample."""
    p = core.PassivityParams(**parameters).validate()
    if instance:
        s.call(f"instantiate {label} {s.iface.token}", OK)
        _set_parameters(s, parameters)
        s.init(t0)
        s.call("exit", OK)
    if after is None:
        state = core.initial_state()
        outs, k = dataclasses.asdict(core.initial_outputs(state)), 0
    else:
        state, outs, k = after
    s.get_outputs(outs, f"{label} start")
    for n, (v, f_ve, f_hc, noise) in enumerate(samples):
        where = f"{label} sample {n} (v={v!r}, f_ve={f_ve!r}, f_hc={f_hc!r}, noise={noise!r})"
        t = t0 + k * dt
        for name, value in (("v", v), ("f_ve", f_ve), ("f_hc", f_hc), ("f_reset_noise", noise)):
            s.set(name, value, where=where)
        try:
            state, o = core.passivity_step(p, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt, f_reset_noise=noise)
        except core.PassivityInputError as err:
            s.call(f"step {bits(t)} {bits(dt)}", DISCARD, logs=[(DISCARD, f"refused: {err}")], where=where)
        else:
            s.call(f"step {bits(t)} {bits(dt)}", OK, where=where)
            outs = dataclasses.asdict(o)
            k += 1
        s.get_outputs(outs, where)
    return state, outs, k


SPECIALS = (
    (5e-324, 1.0, 0.0, 0.0), (-1e-310, -50.0, 0.0, 0.0), (1e-170, 3.0, -1.0, 0.0),  # subnormal, tiny
    (1e99, 1e99, 1e99, 0.0), (-1e100, 1e100, -1e100, 1e100),  # huge but allowed
    (1e100, 1e100, 1e100, 0.0),  # allowed inputs whose results overflow
    (float("nan"), 0.0, 0.0, 0.0), (0.1, float("inf"), 0.0, 0.0), (0.1, 0.0, -float("inf"), 0.0),
    (0.1, 0.0, 0.0, float("nan")), (2e100, 0.0, 0.0, 0.0), (0.1, -1.0000000000000002e100, 0.0, 0.0),
    (1.0, 1e-320, -1e-320, 5e-324), (3e-154, -2.0, 0.0, 0.0),
)


def mixed_inputs(seed: int, n: int = 300, *, noise: float = 0.0) -> list[tuple]:
    """Quiet and contact blocks (numpy's seeded generator, the same numbers on every machine)
    with :data:`SPECIALS` inserted at fixed places."""
    rng = np.random.default_rng(seed)
    seq, quiet = [], False
    while len(seq) < n:
        for _ in range(int(rng.integers(3, 30))):
            v = 0.0 if rng.random() < 0.08 else float(rng.normal(0.0, 0.2))
            f_ve = float(rng.uniform(-0.15, 0.15)) if quiet else float(rng.normal(0.0, 120.0))
            f_hc = -math.copysign(float(rng.uniform(0.0, 1.5)), v) if (v != 0.0 and rng.random() < 0.7) else 0.0
            seq.append((v, f_ve, f_hc, float(rng.normal(0.0, noise)) if noise else 0.0))
        quiet = not quiet
    seq = seq[:n]
    for i, special in enumerate(SPECIALS):
        seq.insert(7 + i * (n // len(SPECIALS)), special)
    return seq


CONFIGS = (
    {"pc_enabled": True, "reset_enabled": True, "pairing": core.PAIRING_HELD, "reset_mode": core.RESET_CREDIT_ONLY,
     "reset_signal": core.RESET_SIGNAL_F_VE_PLUS_F_HC, "reset_order": core.RESET_BEFORE_UPDATE,
     "f_max": 40.0, "a_max": 400.0, "v_min": 0.02, "eps": 0.5, "tau": 0.004},
    {"pc_enabled": True, "reset_enabled": True, "pairing": core.PAIRING_PAPER, "reset_mode": core.RESET_ZERO,
     "reset_signal": core.RESET_SIGNAL_F_VE, "reset_order": core.RESET_AFTER_UPDATE,
     "f_max": 90.0, "a_max": core.A_MAX_NO_CAP, "v_min": 0.0, "eps": 0.2, "tau": 0.01},
)


def refused_calls(s: Script) -> None:
    """Calls the FMU must refuse without changing anything, then a run that shows it did not."""
    case = controller_reference_case()
    s.call(f"instantiate refusals {s.iface.token}", OK)
    s.set("f_max", 0.0)
    s.init()
    err = core.PassivityParameterError("f_max", 0.0, "must be > 0 N")
    s.call("exit", ERROR, logs=[(ERROR, str(err))], where="exit with f_max = 0")
    s.set("f_max", 30.0)
    s.set("reset_enabled", True)
    s.call("exit", OK, where="exit after f_max = 30")
    s.set("f_max", 50.0, ERROR, logs=[(ERROR, "")], where="a parameter set in step mode")
    samples = list(zip(case["v"], case["f_ve"], case["f_hc"], [0.0] * len(case["v"]), strict=True))[:40]
    s.call(f"step {bits(0.5)} {bits(DT)}", ERROR, logs=[(ERROR, "")], where="a step at t = 0.5 s, not 0")
    run_case(s, "refusals", case["parameters"], samples, instance=False)
    if s.iface.fmi_version.startswith("2"):
        # a step other than 1 ms is one sample with dT = the step, warned once
        p = core.PassivityParams(**case["parameters"]).validate()
        state = core.initial_state()
        for v, f_ve, f_hc, noise in samples:
            state, _ = core.passivity_step(p, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=DT, f_reset_noise=noise)
        t = 40 * DT
        for i, h in enumerate((5e-4, 2e-3, 5e-4)):
            where = f"a step of {h!r} s"
            state, o = core.passivity_step(p, state, v=0.05, f_ve=1.0, f_hc=-0.5, dt=h)
            for name, value in (("v", 0.05), ("f_ve", 1.0), ("f_hc", -0.5)):
                s.set(name, value, where=where)
            s.call(f"step {bits(t)} {bits(h)}", WARNING if i == 0 else OK,
                   logs=[(WARNING, "")] if i == 0 else [], where=where)
            s.get_outputs(dataclasses.asdict(o), where)
            t = t + h
    else:
        # FMI 3: a step of n whole fixed steps runs n samples with the inputs held (warned once);
        # any other size is refused and changes nothing
        p = core.PassivityParams(**case["parameters"]).validate()
        state = core.initial_state()
        for v, f_ve, f_hc, noise in samples:
            state, o = core.passivity_step(p, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=DT, f_reset_noise=noise)
        t = 40 * DT
        for h, n in ((2e-3, 2), (5e-4, 0), (3e-3, 3), (1e-3, 1)):
            where = f"a step of {h!r} s"
            for name, value in (("v", 0.05), ("f_ve", 1.0), ("f_hc", -0.5)):
                s.set(name, value, where=where)
            for _ in range(n):
                state, o = core.passivity_step(p, state, v=0.05, f_ve=1.0, f_hc=-0.5, dt=DT)
            status = WARNING if h == 2e-3 else (ERROR if n == 0 else OK)
            s.call(f"step {bits(t)} {bits(h)}", status, logs=[(status, "")] if status else [], where=where)
            s.get_outputs(dataclasses.asdict(o), where)
            t = t + h if n else t
    s.call("terminate", OK)
    s.call("reset", OK)  # back to the instantiated state: the same instance runs afresh
    _set_parameters(s, case["parameters"])
    s.init()
    s.call("exit", OK)
    run_case(s, "refusals after reset", case["parameters"], samples[:20], instance=False)
    s.call("terminate", OK)
    s.call("free", OK)


def controller_script(iface: Interface) -> Script:
    """The whole fixed sequence for the controller FMU described by ``iface``."""
    s = Script(iface)
    case = controller_reference_case()
    reference = list(zip(case["v"], case["f_ve"], case["f_hc"], [0.0] * len(case["v"]), strict=True))
    run_case(s, "reference", case["parameters"], reference, dt=case["dt"])
    s.call("terminate", OK)
    s.call("free", OK)
    for i, parameters in enumerate(CONFIGS):
        run_case(s, f"mixed{i}", parameters, mixed_inputs(seed=19 + i, noise=0.3 * i))
        s.call("terminate", OK)
        s.call("free", OK)
    refused_calls(s)
    return s


def parse_transcript(text: str) -> list[Call]:
    """The driver's output as call records (each call's log lines and value lines with it)."""
    calls, logs, pending = [], [], None
    for raw in text.splitlines():
        line = raw.rstrip("\r")
        if not line:
            continue
        head, _, rest = line.partition(" ")
        if head == "log":
            status, _, rest = rest.partition(" ")
            _category, _, message = rest.partition(" ")
            logs.append((int(status), message))
        elif head in ("r", "i", "b", "blob"):
            if pending is None:
                raise ValueError(f"value line before any call: {line!r}")
            pending.values.append(" ".join(line.split()[:3]))  # the %a text is for people
        else:
            try:
                status = int(rest)
            except ValueError:
                raise ValueError(f"not a driver line: {line!r}") from None
            pending = Call(head, status, [], logs)
            calls.append(pending)
            logs = []
    return calls


def compare(expected: Script, transcript: str, *, limit: int = 8) -> list[str]:
    """Every difference between the driver's transcript and what the core expects, as text
    (at most ``limit``); empty when every status, value and message agrees."""
    got = parse_transcript(transcript)
    problems = []
    if len(got) != len(expected.calls):
        problems.append(f"{len(got)} calls in the transcript, {len(expected.calls)} in the script")
    for i, (want, have) in enumerate(zip(expected.calls, got, strict=False)):
        where = f"call {i} ({want.line}{', ' + want.where if want.where else ''})"
        if (have.line, have.status) != (want.line, want.status):
            problems.append(f"{where}: {have.line} status {have.status}, expected {want.status}")
        if want.values is not None and have.values != want.values:
            diff = [f"{h} != {w}" for h, w in zip(have.values, want.values, strict=False) if h != w]
            problems.append(f"{where}: got {'; '.join(diff) or have.values}, the core's values")
        loud = [(status, message) for status, message in have.logs if status >= WARNING]
        if len(loud) != len(want.logs) or not all(
                st == ws and msg.endswith(end) for (st, msg), (ws, end) in zip(loud, want.logs, strict=False)):
            problems.append(f"{where}: logged {loud}, expected {want.logs}")
        if len(problems) >= limit:
            break
    return problems[:limit]


def saved_blobs(transcript: str) -> list[str]:
    """The hex blobs the driver printed for the script's save calls, in order."""
    return [c.values[0].split()[1] for c in parse_transcript(transcript) if c.line == "save" and c.values]


HALF = 100  # the state is saved after this many reference samples


def _reference_samples() -> tuple[dict, list]:
    case = controller_reference_case()
    return case["parameters"], list(zip(case["v"], case["f_ve"], case["f_hc"], [0.0] * len(case["v"]), strict=True))


def save_script(iface: Interface) -> Script:
    """The reference case's first :data:`HALF` samples, then the FMU state saved."""
    parameters, samples = _reference_samples()
    s = Script(iface)
    run_case(s, "saving", parameters, samples[:HALF])
    s.save(f"after {HALF} samples")
    s.call("terminate", OK)
    s.call("free", OK)
    return s


def restore_script(iface: Interface, blob: str) -> Script:
    """A fresh instance given the saved ``blob`` goes on with the rest of the reference case as
    the core goes on from its state after :data:`HALF` samples."""
    parameters, samples = _reference_samples()
    p = core.PassivityParams(**parameters).validate()
    state = core.initial_state()
    for v, f_ve, f_hc, noise in samples[:HALF]:
        state, o = core.passivity_step(p, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=DT, f_reset_noise=noise)
    s = Script(iface)
    s.call(f"instantiate restoring {iface.token}", OK)
    s.init()
    s.call("exit", OK)
    s.restore(blob, f"the state after {HALF} samples")
    run_case(s, "restored", parameters, samples[HALF:], instance=False, after=(state, dataclasses.asdict(o), HALF))
    s.call("terminate", OK)
    s.call("free", OK)
    return s
