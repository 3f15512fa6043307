"""Two-port time domain passivity control of a delayed communication channel (bilateral teleoperation).

Plain Python, standard library only: bundled into the ``TwoPortController`` FMU next to the
one-port core it shares its input checks, limits and errors with, and called directly by the
tests, the kit and the teleoperation study.

The network (velocity-force architecture)::

    hand - master device - [master port] == channel (delay) == [slave port] - slave controller - slave - environment

The master sends its velocity ``v_m`` forward, the slave's local controller makes the slave follow
it and sends its force ``f_s`` back, the master device displays that force. Power is counted
positive *into the channel* at either port. Forces are positive when they push toward negative x
(the project's convention), so at the master port ``P_M = f_m v_m`` (the hand pushes against the
displayed force: energy enters the channel) and at the slave port ``P_S = -f_s v_s`` (the channel
drives the slave against its controller force: energy leaves the channel). One function
(:func:`port_power`) holds this sign.

One sample ``n`` of one side (Ryu & Preusche, ICRA 2007; Ryu, Artigas & Preusche, Mechatronics 2010),
using only this side's data and what the channel has delivered:

1. The peer's input energy as received, held: ``E_peer(n) = max(E_peer(n-1), E_peer_recv(n))``;
   a stale, lost or reordered packet cannot lower it (input energies never decrease).
2. The port's signals without PC: master ``f = clip(f_recv, f_max)``, ``v = v_local``; slave
   ``v = clip(v_recv, v_max)``, ``f = f_local``; ``P = port_power(side, f, v)``.
3. Observer: ``W(n) = E_peer(n) - E_out(n-1) - dT max(-P, 0)``. ``E_out(n-1)`` is the output
   energy *after* the PC's past actions, so ``W`` is the observer ``E_peer - E_out,raw + E_pc`` of
   the papers with the dissipation already applied counted in.
4. PC, when ``W < 0`` and this sample outputs energy (``P < 0``): dissipate the deficit, at most the
   sample's own output (energy that has already left cannot be taken back):
   ``d = min(-W, dT max(-P, 0))``.
   - master side, impedance type: ``f' = clip(f + a v, f_max)``, ``a = d / (dT v^2)`` capped at ``a_max``;
   - slave side, admittance type: ``v' = clip(v - b f, v_max)``, ``b = d / (dT f^2)`` capped at
     ``b_max`` (the summary's ``v' = v + b f`` with the force's sign flipped by the power
     convention above; ``b >= 0`` here always dissipates).
   In floating point a denominator below ``DBL_MIN`` gives the cap, and the gain is at least
   ``DBL_MIN``, as in the one-port core.
5. Energies from the port's output *after* the PC, ``P' = port_power(side, f', v')``:
   ``E_in += dT max(P', 0)``, ``E_out += dT max(-P', 0)`` (each non-decreasing, kept apart).
   ``E_in`` is what this side sends to the peer.
6. What the limits left unpaid: ``E_owed = max(0, E_out - E_peer)`` (now) and ``E_undelivered``, the
   sum over samples of ``d`` minus the dissipation actually delivered. Without limits
   ``E_out <= E_peer`` holds at every sample (to rounding); with them
   ``E_out - E_peer <= E_undelivered``: the invariant the kit checks.

The position-position architecture and position drift compensation are not included: see
README ("Bilateral teleoperation over a delayed channel").

``fmu_src/native/twoport/model.c`` mirrors this module line for line (the native FMU).

A sample whose inputs are not finite or beyond ``INPUT_LIMIT``, or would make a stored value
non-finite, is refused with the one-port core's :class:`PassivityInputError` naming the value;
the caller keeps the state from before the sample.
"""
from __future__ import annotations

import importlib
import importlib.util
import math
import os
import sys
import types
from dataclasses import dataclass, field, make_dataclass


def sibling_module(file_name: str) -> types.ModuleType:
    """A module bundled next to this one: the package's module in the source tree, a private copy
    loaded by path inside an FMU (where this file is loaded by path under a private name)."""
    stem = file_name[:-3]
    if __package__:
        return importlib.import_module(f"{__package__}.{stem}")
    name = f"{__name__}_{stem}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, os.path.join(os.path.dirname(__file__), file_name))
        module = sys.modules[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    return sys.modules[name]


_one_port = sibling_module("tdpa_passivity_core.py")

ParamSpec = _one_port.ParamSpec
PassivityInputError = _one_port.PassivityInputError
PassivityParameterError = _one_port.PassivityParameterError
INPUT_LIMIT = _one_port.INPUT_LIMIT
DBL_MIN = _one_port.DBL_MIN
A_MAX_NO_CAP = _one_port.A_MAX_NO_CAP
_input = _one_port.checked_input
_finite = _one_port.finite_input
_clip = _one_port.clip
_check_finite = _one_port.check_finite_results

__all__ = [
    "SIDE_MASTER",
    "SIDE_SLAVE",
    "SIDE_NAMES",
    "NO_LIMIT",
    "INPUT_LIMIT",
    "DBL_MIN",
    "PassivityInputError",
    "PassivityParameterError",
    "ParamSpec",
    "check_parameter",
    "PARAMETER_SPECS",
    "TwoPortParams",
    "TwoPortState",
    "TwoPortOutputs",
    "port_power",
    "initial_state",
    "initial_outputs",
    "twoport_step",
    "sibling_module",
]

SIDE_MASTER = 0  # impedance-type PC: the channel outputs a force to the master device
SIDE_SLAVE = 1  # admittance-type PC: the channel outputs a velocity command to the slave
SIDE_NAMES = {SIDE_MASTER: "master", SIDE_SLAVE: "slave"}
NO_LIMIT = A_MAX_NO_CAP  # default of every limit: none (finite so it fits an FMI Real)


def check_parameter(spec: ParamSpec, value, error=PassivityParameterError) -> None:
    """Raise ``error(name, value, requirement)`` unless ``value`` fits ``spec``: the one-port
    core's :meth:`ParamSpec.check` with its words (the native glue's too), for any error class
    (the channel and slave cores have their own); an Integer must also be a whole number."""
    try:
        spec.check(value)
    except PassivityParameterError:
        if spec.kind == "Boolean":
            requirement = "must be a Boolean (true or false)"
        elif spec.choices:
            requirement = spec.choices_requirement()
        elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            requirement = spec.finite_requirement()
        elif spec.minimum is not None and not (value > spec.minimum if spec.strict_min else value >= spec.minimum):
            requirement = spec.min_requirement()
        else:
            requirement = spec.max_requirement()
        raise error(spec.name, value, requirement) from None
    if spec.kind == "Integer" and int(value) != value:
        raise error(spec.name, value, "must be a whole number")


# The one place the controller's parameters are defined; TwoPortParams and the FMU's variables
# and readme come from it.
PARAMETER_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("side", "1", SIDE_MASTER, "Integer",
              "Which port this controller guards: 0 master (impedance PC, modifies the displayed force), "
              "1 slave (admittance PC, modifies the velocity command)",
              "Ryu & Preusche 2007: one PO/PC pair at each end of the channel", SIDE_MASTER, False, SIDE_SLAVE,
              ("master", "slave")),
    ParamSpec("pc_enabled", "1", True, "Boolean",
              "Enable the passivity controller (off: observe only)", "for the study without TDPA"),
    ParamSpec("f_max", "N", NO_LIMIT, "Real",
              "Master side: actuator limit the displayed force is clipped to (default: none)",
              "Excalibur: 200 N (Adams, Moreyra & Hannaford 1999)", 0.0, True),
    ParamSpec("a_max", "N.s/m", NO_LIMIT, "Real",
              "Master side: cap on the PC damping a (default: none)", "the one-port core's a_max", 0.0),
    ParamSpec("v_max", "m/s", NO_LIMIT, "Real",
              "Slave side: limit the velocity command is clipped to (default: none)",
              "a slave's speed limit", 0.0, True),
    ParamSpec("b_max", "m/(N.s)", NO_LIMIT, "Real",
              "Slave side: cap on the PC admittance b (default: none)", "the admittance dual of a_max", 0.0),
)
SPEC_BY_NAME = {s.name: s for s in PARAMETER_SPECS}
_PY_TYPES = {"Real": float, "Integer": int, "Boolean": bool}


class _ParamsMethods:
    __slots__ = ()

    def validate(self) -> "TwoPortParams":
        """Return self, or raise :class:`PassivityParameterError` naming the first bad parameter."""
        for s in PARAMETER_SPECS:
            check_parameter(s, getattr(self, s.name))
        return self

    @classmethod
    def from_fmu_values(cls, values: dict) -> "TwoPortParams":
        """From ``{name: value}`` (missing names take their defaults); an unknown name is refused."""
        for name, value in values.items():
            if name not in SPEC_BY_NAME:
                raise PassivityParameterError(name, value, f"is not a parameter (known: {', '.join(SPEC_BY_NAME)})")
        return cls(**values)


TwoPortParams = make_dataclass(
    "TwoPortParams",
    [(s.name, _PY_TYPES[s.kind], field(default=s.default)) for s in PARAMETER_SPECS],
    bases=(_ParamsMethods,),
    frozen=True,
    namespace={"__doc__": "Two-port PO/PC parameters; see :data:`PARAMETER_SPECS`.", "__module__": __name__},
)


@dataclass(frozen=True)
class TwoPortState:
    """What one side remembers between samples (immutable: a step returns a new one)."""

    E_in: float = 0.0  # J, energy that entered the channel at this port (sent to the peer)
    E_out: float = 0.0  # J, energy that left the channel at this port, after the PC
    E_peer: float = 0.0  # J, the largest peer input energy received so far
    E_pc: float = 0.0  # J, total dissipation the PC delivered
    E_undelivered: float = 0.0  # J, sum of per-sample dissipation the limits did not let the PC deliver
    n_active: int = 0  # samples in which the PC acted
    n: int = 0  # samples taken

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, d: dict) -> "TwoPortState":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class TwoPortOutputs:
    """What one sample produces (also the FMU's outputs, by name)."""

    f_out: float  # N, force at the port after the PC (master: displayed; slave: f passed through)
    v_out: float  # m/s, velocity at the port after the PC (slave: command; master: v passed through)
    E_in: float  # J, input energy at this port: what this side sends to the peer
    E_out: float  # J, output energy at this port after the PC
    E_peer: float  # J, the peer's input energy as held
    W: float  # J, observer of this sample before its PC
    E_owed: float  # J, max(0, E_out - E_peer): what the limits left unpaid, now
    a: float  # N.s/m, master side: the PC damping (0 at the slave)
    b: float  # m/(N.s), slave side: the PC admittance (0 at the master)
    f_pc: float  # N, master side: the force the PC added, after the limits
    v_pc: float  # m/s, slave side: the velocity the PC added, after the limits
    E_pc: float  # J, total dissipation delivered by the PC
    E_undelivered: float  # J, sum of per-sample shortfalls caused by the limits
    pc_active: bool  # the PC acted in this sample


def port_power(side: int, f: float, v: float) -> float:
    """Power into the channel at the port [W]: ``f v`` at the master, ``-f v`` at the slave."""
    return f * v if side == SIDE_MASTER else -f * v


def initial_state() -> TwoPortState:
    return TwoPortState()


def initial_outputs(state: TwoPortState) -> TwoPortOutputs:
    """The outputs before the first sample: no signal yet, the sums the state holds."""
    return TwoPortOutputs(f_out=0.0, v_out=0.0, E_in=state.E_in, E_out=state.E_out, E_peer=state.E_peer,
                          W=state.E_peer - state.E_out, E_owed=max(0.0, state.E_out - state.E_peer), a=0.0, b=0.0,
                          f_pc=0.0, v_pc=0.0, E_pc=state.E_pc, E_undelivered=state.E_undelivered, pc_active=False)


def _gain(deficit: float, dt: float, x: float, cap: float) -> float:
    """``deficit / (dt x^2)`` capped at ``cap``, with the one-port core's floating-point guards."""
    den = dt * x * x
    g = deficit / den if den >= DBL_MIN else cap
    if g < DBL_MIN:
        g = DBL_MIN
    return cap if g > cap else g


def twoport_step(params: TwoPortParams, state: TwoPortState, *, v: float, f: float, E_peer_recv: float,
                 dt: float) -> tuple[TwoPortState, TwoPortOutputs]:
    """Advance one side's PO/PC by one sample.

    Args:
        params: validated :class:`TwoPortParams` (``side`` says which port).
        state: the state after the previous sample.
        v: velocity at the port [m/s]: master: the master device's; slave: the command received.
        f: force at the port [N]: master: the slave force received; slave: the slave controller's.
        E_peer_recv: the peer's input energy in the packet received [J] (held, so it may be stale).
        dt: duration of the sample [s], > 0.

    Returns:
        ``(new_state, outputs)``; ``state`` is never modified.

    Raises:
        PassivityInputError: an input is NaN/inf or beyond ``INPUT_LIMIT``, ``dt`` is not positive,
            or a stored value would not be finite.
    """
    v = _input("v", v)
    f = _input("f", f)
    E_peer_recv = _input("E_peer_recv", E_peer_recv)
    dt = _finite("dt", dt)
    if dt <= 0.0:
        raise PassivityInputError("dt", dt, "must be > 0 s")
    side = params.side
    master = side == SIDE_MASTER

    # 1. the peer's input energy, held: packets that are stale or out of order cannot lower it
    E_peer = E_peer_recv if E_peer_recv > state.E_peer else state.E_peer
    # 2. the port without PC (the limits of the side's actuator applied)
    if master:
        f = _clip(f, params.f_max)
    else:
        v = _clip(v, params.v_max)
    out_raw = -port_power(side, f, v) * dt
    if out_raw < 0.0:
        out_raw = 0.0
    # 3. observer before this sample's PC (past dissipation is in E_out already)
    W = E_peer - state.E_out - out_raw

    # 4. PC: pay the deficit, at most this sample's own output
    gain = 0.0  # a (master) or b (slave)
    f_new, v_new = f, v
    wanted = 0.0
    if params.pc_enabled and W < 0.0 and out_raw > 0.0:
        wanted = -W if -W < out_raw else out_raw
        if master:
            gain = _gain(wanted, dt, v, params.a_max)
            f_new = _clip(f + gain * v, params.f_max)
        else:
            gain = _gain(wanted, dt, f, params.b_max)
            v_new = _clip(v - gain * f, params.v_max)
    # 5. energies from the port's output after the PC
    P_new = port_power(side, f_new, v_new) * dt
    delivered = P_new + out_raw if wanted > 0.0 else 0.0  # raw power was -out_raw
    E_in = state.E_in + (P_new if P_new > 0.0 else 0.0)
    E_out = state.E_out + (-P_new if P_new < 0.0 else 0.0)
    shortfall = wanted - delivered if wanted > delivered else 0.0
    active = wanted > 0.0
    new_state = TwoPortState(E_in=E_in, E_out=E_out, E_peer=E_peer, E_pc=state.E_pc + delivered,
                             E_undelivered=state.E_undelivered + shortfall,
                             n_active=state.n_active + (1 if active else 0), n=state.n + 1)
    out = TwoPortOutputs(f_out=f_new, v_out=v_new, E_in=E_in, E_out=E_out, E_peer=E_peer, W=W,
                         E_owed=E_out - E_peer if E_out > E_peer else 0.0,
                         a=gain if master else 0.0, b=0.0 if master else gain, f_pc=f_new - f, v_pc=v_new - v,
                         E_pc=new_state.E_pc,
                         E_undelivered=new_state.E_undelivered, pc_active=active)
    _check_finite(E_in=E_in, E_out=E_out, W=W, **{"a" if master else "b": gain}, f_out=f_new, v_out=v_new,
                  E_pc=new_state.E_pc, E_undelivered=new_state.E_undelivered)
    return new_state, out
