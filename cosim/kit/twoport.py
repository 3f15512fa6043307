"""The conformance kit for two-port TDPA controller FMUs (one side of a delayed channel each).

The invariant, from the port's signals *after* its PC (nothing the controller reports about its own
output is trusted): at every sample ``n`` and on each side,

    E_out(n) = dT sum_k max(-P(k), 0)  <=  E_peer(n) + E_undelivered(n)

where ``P`` is the power into the channel at the port (``f v`` at the master, ``-f v`` at the
slave), ``E_peer`` the largest input energy of the peer that the channel has delivered to this side
so far, and ``E_undelivered`` the shortfall the side reports its force or damping limits left
(0 without limits). The side's reported ``E_in`` (what it sends) must also be the input energy of
its port, ``dT sum_k max(P(k), 0)``, and what the channel delivers may never exceed what the peer
has put in.

:func:`invariant_report` checks recorded signals (the study's runs, any run of a teleoperator);
:func:`run_twoport_kit` drives two instances of an FMU (side 0 and side 1) in the kit's own loop:
a prescribed master motion, a spring at the slave, a channel of ``delay`` samples each way, and
checks the invariant on both sides, then bad inputs and bad parameters. A two-port FMU is one with
the inputs ``v``, ``f``, ``E_peer_recv``, the parameter ``side`` and the outputs ``f_out``, ``v_out``,
``E_in``, ``E_undelivered`` (or ``tdpa check --two-port``).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["TWO_PORT_VARIABLES", "InvariantReport", "invariant_report", "CoreSide", "FmuSide", "drive_pair",
           "is_two_port", "TwoPortKitReport", "run_twoport_kit", "format_twoport_report"]

# the variables the kit drives and reads, by the reference core's names
TWO_PORT_VARIABLES = {"inputs": ("v", "f", "E_peer_recv"), "parameters": ("side", "pc_enabled"),
                      "outputs": ("f_out", "v_out", "E_in", "E_undelivered")}
SIDE_NAMES = {0: "master", 1: "slave"}


@dataclass(frozen=True)
class InvariantReport:
    passed: bool
    summary: str
    worst: dict = field(default_factory=dict)  # side -> largest excess E_out - E_peer - E_undelivered [J]
    side: str = ""  # where the first violation is ('' when passed)
    sample: int = -1


def _tolerance(scale: float, atol: float, rtol: float) -> float:
    return atol + rtol * scale


def invariant_report(sides: dict, *, dt: float, atol: float = 1e-12, rtol: float = 1e-9) -> InvariantReport:
    """Check the two-port invariant on recorded signals.

    Args:
        sides: ``{name: {"side": 0|1, "f", "v", "E_in", "E_recv", "E_undelivered": arrays}}``, one
            entry per side, row ``k`` = the port after the PC in sample ``k`` (row 0 the state
            before the first sample), ``E_recv`` what the channel delivered to this side.
        dt: the sample period [s].

    Returns:
        the first violation found (side, sample, numbers) or ``passed``.
    """
    energies = {}
    for name, s in sides.items():
        p = np.asarray(s["f"], dtype=float) * np.asarray(s["v"], dtype=float) * dt
        p = p if s["side"] == 0 else -p
        energies[name] = (np.cumsum(np.maximum(p, 0.0)), np.cumsum(np.maximum(-p, 0.0)))
    peers = list(sides)
    worst = {}
    for name, s in sides.items():
        e_in, e_out = energies[name]
        scale = float(max(np.max(e_in), np.max(e_out), 1e-300))
        tol = _tolerance(scale, atol, rtol)
        reported = np.asarray(s["E_in"], dtype=float)
        bad = np.flatnonzero(np.abs(reported - e_in) > tol)
        if bad.size:
            k = int(bad[0])
            return InvariantReport(False, f"{name}: E_in = {float(reported[k])!r} J at sample {k} is not the input "
                                          f"energy of its port, {float(e_in[k])!r} J (in and out not split?)",
                                   worst, name, k)
        recv = np.asarray(s["E_recv"], dtype=float)
        others = [o for o in peers if o != name]
        if others:
            peer_in = energies[others[0]][0]
            peer_tol = _tolerance(float(max(np.max(peer_in), 1e-300)), atol, rtol)
            bad = np.flatnonzero(recv > peer_in + peer_tol)
            if bad.size:
                k = int(bad[0])
                return InvariantReport(False, f"{name}: the channel delivered E = {float(recv[k])!r} J at sample {k}, "
                                              f"more than {others[0]} had put in ({float(peer_in[k])!r} J)",
                                       worst, name, k)
        held = np.maximum.accumulate(recv)
        undelivered = np.asarray(s["E_undelivered"], dtype=float)
        excess = e_out - held - undelivered
        worst[name] = float(np.max(excess))
        bad = np.flatnonzero(excess > tol)
        if bad.size:
            k = int(bad[0])
            return InvariantReport(False, f"{name}: at sample {k} E_out = {float(e_out[k])!r} J > E_peer received "
                                          f"{float(held[k])!r} J + E_undelivered {float(undelivered[k])!r} J",
                                   worst, name, k)
    return InvariantReport(True, "E_out <= E_peer received + E_undelivered at every sample on every side", worst)


# ---------------------------------------------------------------------------------------------
# the kit's own loop


class CoreSide:
    """One side run by a core module (``tdpa_twoport_core`` or an edited copy of it)."""

    def __init__(self, core, parameters: dict, dt: float):
        self.core, self.dt = core, dt
        self.params = core.TwoPortParams.from_fmu_values(parameters).validate()
        self.state = core.initial_state()

    def step(self, v: float, f: float, E_peer_recv: float) -> dict:
        self.state, out = self.core.twoport_step(self.params, self.state, v=v, f=f, E_peer_recv=E_peer_recv,
                                                 dt=self.dt)
        return {"f_out": out.f_out, "v_out": out.v_out, "E_in": out.E_in, "E_undelivered": out.E_undelivered}


class FmuSide:
    """One side run by an instance of a two-port FMU (fmpy, in this process)."""

    def __init__(self, fmu_path: Path | str, parameters: dict, dt: float, instance_name: str = "side"):
        from fmpy import extract, read_model_description
        from tdpa.kit.driver import instantiate_logged

        md = read_model_description(str(fmu_path))
        self.vars = {v.name: v for v in md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self.dt, self.time, self.k = dt, 0.0, 0
        self.fmu, self._callbacks = instantiate_logged(
            guid=md.guid, unzip_dir=extract(str(fmu_path)), model_identifier=md.coSimulation.modelIdentifier,
            instance_name=instance_name, logging_on=True,
            on_log=lambda status, category, text: self.messages.append((status, text)))
        self.fmu.setupExperiment(startTime=0.0)
        self.set(parameters)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set(self, values: dict) -> None:
        for name, value in values.items():
            var = self.vars[name]
            if var.type == "Real":
                self.fmu.setReal([var.valueReference], [float(value)])
            elif var.type == "Integer":
                self.fmu.setInteger([var.valueReference], [int(value)])
            else:
                self.fmu.setBoolean([var.valueReference], [bool(value)])

    def get(self, names) -> dict:
        return {n: self.fmu.getReal([self.vars[n].valueReference])[0] for n in names}

    def step(self, v: float, f: float, E_peer_recv: float) -> dict:
        self.set({"v": v, "f": f, "E_peer_recv": E_peer_recv})
        self.fmu.doStep(currentCommunicationPoint=self.time, communicationStepSize=self.dt)
        self.k += 1
        self.time = self.k * self.dt
        return self.get(TWO_PORT_VARIABLES["outputs"])

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def master_motion(n: int, dt: float) -> float:
    """The kit's master position [m]: 4 mm + 4 mm sin(2 pi 3 t), pushing into the slave's spring."""
    return 0.004 + 0.004 * math.sin(2.0 * math.pi * 3.0 * n * dt)


def drive_pair(master, slave, *, delay: int = 20, steps: int = 1000, dt: float = 1e-3, k_spring: float = 2000.0,
               wiring: str = "delayed") -> dict:
    """The kit's loop: ``master`` and ``slave`` (``step(v, f, E_peer_recv) -> outputs``) over a channel of
    ``delay`` samples each way; the master moves by :func:`master_motion`, the slave's velocity command
    drives a spring ``f = k_spring max(x, 0)``.

    ``wiring="undelayed"`` is a mistake the check must catch: the slave is told the master's input
    energy as it is now; the signals for the check keep what the channel really delivered.

    Returns the :func:`invariant_report` input (``{"master": ..., "slave": ...}``).
    """
    if wiring not in ("delayed", "undelayed"):
        raise ValueError(f"wiring {wiring!r}: choose 'delayed' or 'undelayed'")
    fwd = deque([(0.0, 0.0)] * delay)  # (v, E_in master) in flight
    bwd = deque([(0.0, 0.0)] * delay)  # (f, E_in slave)
    rec = {name: {k: [0.0] for k in ("f", "v", "E_in", "E_recv", "E_undelivered")} for name in ("master", "slave")}
    x_prev = master_motion(0, dt)
    x_s = x_prev
    f_s = k_spring * max(x_s, 0.0)
    f_at_master, e_at_master = 0.0, 0.0
    for n in range(1, steps + 1):
        x_m = master_motion(n, dt)
        v_m = (x_m - x_prev) / dt
        x_prev = x_m
        out_m = master.step(v_m, f_at_master, e_at_master)
        fwd.append((out_m["v_out"], out_m["E_in"]))
        v_at_slave, e_at_slave = fwd.popleft()
        e_told = out_m["E_in"] if wiring == "undelayed" else e_at_slave
        out_s = slave.step(v_at_slave, f_s, e_told)
        bwd.append((f_s, out_s["E_in"]))
        for name, out, recv in (("master", out_m, e_at_master), ("slave", out_s, e_at_slave)):
            r = rec[name]
            for key in ("f", "v", "E_in", "E_undelivered"):
                r[key].append(out[{"f": "f_out", "v": "v_out"}.get(key, key)])
            r["E_recv"].append(recv)
        x_s += out_s["v_out"] * dt
        f_s = k_spring * max(x_s, 0.0)
        f_at_master, e_at_master = bwd.popleft()
    return {name: {"side": side, **{k: np.asarray(v) for k, v in rec[name].items()}}
            for side, name in ((0, "master"), (1, "slave"))}


def is_two_port(fmu_path: Path | str) -> bool:
    """Whether the FMU has the variables of a two-port TDPA controller (:data:`TWO_PORT_VARIABLES`)."""
    from fmpy import read_model_description

    try:
        names = {v.name for v in read_model_description(str(fmu_path)).modelVariables}
    except Exception:  # noqa: BLE001 - not a readable FMU: the one-port kit says what is wrong with it
        return False
    return all(n in names for group in TWO_PORT_VARIABLES.values() for n in group)


@dataclass
class TwoPortKitReport:
    results: list = field(default_factory=list)  # (check, passed, message)

    @property
    def passed(self) -> bool:
        return all(ok for _, ok, _ in self.results)


LIMITED = {0: {"f_max": 3.0, "a_max": 50.0}, 1: {"v_max": 0.05, "b_max": 1e-3}}


def _bad_input_check(fmu_path) -> tuple[bool, str]:
    """A NaN, an inf and a huge input are each refused (fmi2Discard) naming the input, and the
    instance then continues exactly as one that never saw them."""
    from fmpy.fmi1 import FMICallException

    good, probe = FmuSide(fmu_path, {"side": 0}, 1e-3, "good"), FmuSide(fmu_path, {"side": 0}, 1e-3, "probe")
    try:
        good.step(0.1, -5.0, 1e-4)
        probe.step(0.1, -5.0, 1e-4)
        for name, bad in (("v", math.nan), ("f", math.inf), ("E_peer_recv", 1e300)):
            values = {"v": 0.1, "f": -5.0, "E_peer_recv": 1e-4, name: bad}
            probe.set(values)
            try:
                probe.fmu.doStep(currentCommunicationPoint=probe.time, communicationStepSize=probe.dt)
                return False, f"{name} = {bad!r} was accepted"
            except FMICallException as err:
                if err.status != 2:
                    return False, f"{name} = {bad!r}: status {err.status}, not fmi2Discard"
            said = " ".join(t for _, t in probe.messages[-1:])
            if name not in said:
                return False, f"{name} = {bad!r} refused without naming it ({said!r})"
        a, b = good.step(0.2, -3.0, 2e-4), probe.step(0.2, -3.0, 2e-4)
        if a != b:
            return False, f"after the refusals the outputs differ from an untouched instance: {b} vs {a}"
        return True, "NaN, inf and 1e300 inputs refused with fmi2Discard naming them; the state was kept"
    finally:
        good.free()
        probe.free()


def _bad_parameter_check(fmu_path) -> tuple[bool, str]:
    """Out-of-range parameters make fmi2ExitInitializationMode fail, naming the parameter."""
    from fmpy.fmi1 import FMICallException

    for name, bad in (("side", 2), ("f_max", -1.0), ("b_max", math.nan)):
        try:
            side = FmuSide(fmu_path, {name: bad}, 1e-3, "badparam")
        except FMICallException:
            continue
        side.free()
        return False, f"{name} = {bad!r} was accepted"
    return True, "side = 2, f_max = -1 and b_max = NaN refused"


def run_twoport_kit(fmu_path: Path | str, *, delay: int = 20, steps: int = 600,
                    in_process: bool = False) -> TwoPortKitReport:
    """The two-port checks on one FMU: the invariant without and with limits (two instances in the
    kit's loop), without delay, bad inputs and bad parameters.

    They run in a process of their own unless ``in_process``: pythonfmu binds a model's Python
    class by its name once per process, so an FMU checked after another of the same model name
    would run the first one's code.
    """
    if not in_process:
        import json
        import subprocess
        import sys

        done = subprocess.run([sys.executable, "-m", "tdpa.kit.twoport", str(fmu_path), str(delay), str(steps)],
                              capture_output=True, text=True, timeout=600)
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or ["no output"])[-1]
            return TwoPortKitReport([("load", False, f"the kit's process failed: {last}")])
        return TwoPortKitReport([tuple(r) for r in json.loads(done.stdout)])
    report = TwoPortKitReport()
    for check, d, limited in (("invariant", delay, False), ("invariant_limits", delay, True),
                              ("invariant_no_delay", 0, False)):
        m = FmuSide(fmu_path, {"side": 0, **(LIMITED[0] if limited else {})}, 1e-3, "master")
        s = FmuSide(fmu_path, {"side": 1, **(LIMITED[1] if limited else {})}, 1e-3, "slave")
        try:
            r = invariant_report(drive_pair(m, s, delay=d, steps=steps), dt=1e-3)
        finally:
            m.free()
            s.free()
        report.results.append((check, r.passed, r.summary))
    for check, fn in (("bad_inputs", _bad_input_check), ("bad_parameters", _bad_parameter_check)):
        ok, message = fn(fmu_path)
        report.results.append((check, ok, message))
    return report


def format_twoport_report(report: TwoPortKitReport) -> str:
    lines = [f"  {'PASS' if ok else 'FAIL'}  {check}: {message}" for check, ok, message in report.results]
    failed = sum(1 for _, ok, _ in report.results if not ok)
    lines.append(f"{len(report.results) - failed} of {len(report.results)} two-port checks passed")
    return "\n".join(lines)


if __name__ == "__main__":
    import json
    import sys

    _report = run_twoport_kit(sys.argv[1], delay=int(sys.argv[2]), steps=int(sys.argv[3]), in_process=True)
    print(json.dumps(_report.results))
