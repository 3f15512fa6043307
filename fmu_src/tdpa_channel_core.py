"""A sampled communication channel with delay, jitter and packet loss, in both directions.

Plain Python, standard library only: bundled into the ``DelayChannel`` FMU and called by the tests.

Each sample ``k`` (period ``dt``, the communication step) sends one packet in each direction:
forward (master to slave) the master's velocity and input energy, backward (slave to master) the
slave's force and input energy. Packet ``k`` of a direction

- is lost when ``u_loss(k) < loss`` (``u`` uniform in [0, 1) from a counter-based generator of
  ``seed``, the direction and ``k``: the same seed gives the same run);
- else arrives ``D(k) = round((delay + delay_variation sin(2 pi k dt / delay_period)
  + jitter u_jitter(k)) / dt)`` samples later (``D(k) >= 0``; a packet sent at ``k`` with
  ``D = 0`` is delivered in sample ``k``).

The receiver's output is the newest packet (by send sample) that has arrived; a packet that
arrives after a newer one is dropped (so jitter may reorder, never rewind), and while nothing new
arrives the last value is held. At the start (nothing arrived yet) the outputs are 0.

Packets wait in one ring buffer per direction of ``capacity = max_delay_samples + 1`` slots (the
longest delay the parameters allow, bounded by ``MAX_DELAY_SAMPLES``), written in place like the
plant core's delay line: a step passes its ring on to the next state, after which the earlier
state can no longer be stepped (``to_dict()`` keeps a copy).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, make_dataclass

try:
    from . import tdpa_twoport_core as _twoport
except ImportError:  # inside an FMU: loaded by path, next to the two-port core
    import importlib.util
    import os
    import sys

    _name = f"{__name__}_tdpa_twoport_core"
    if _name not in sys.modules:
        _spec = importlib.util.spec_from_file_location(
            _name, os.path.join(os.path.dirname(__file__), "tdpa_twoport_core.py"))
        sys.modules[_name] = importlib.util.module_from_spec(_spec)
        _spec.loader.exec_module(sys.modules[_name])
    _twoport = sys.modules[_name]

ParamSpec = _twoport.ParamSpec
check_parameter = _twoport.check_parameter

__all__ = ["MAX_DELAY", "MAX_DELAY_SAMPLES", "MAX_SEED", "ChannelParameterError", "ChannelInputError",
           "ChannelStateError", "PARAMETER_SPECS", "ChannelParams", "ChannelState", "ChannelOutputs",
           "FORWARD", "BACKWARD", "uniform", "delay_samples", "initial_state", "initial_outputs", "channel_step"]

MAX_DELAY = 2.0  # s, longest delay (including variation and jitter) the channel carries
MAX_DELAY_SAMPLES = 4000  # longest delay in samples: the ring buffer's size is bounded by it
MAX_SEED = 2**31 - 1  # an fmi2Integer
INPUT_LIMIT = _twoport.INPUT_LIMIT
FORWARD, BACKWARD = 0, 1  # the two directions (random streams)
# (value name, direction): what each packet carries
FORWARD_VALUES = ("v", "E_in_master")
BACKWARD_VALUES = ("f", "E_in_slave")


class ChannelParameterError(ValueError):
    """A channel parameter is out of its valid range."""

    def __init__(self, name: str, value, requirement: str):
        self.name = name
        self.value = value
        super().__init__(f"parameter {name} = {value!r} is invalid: {requirement}")


class ChannelInputError(ValueError):
    """An input is not a finite number in range, or the step size is not the channel's ``dt``."""

    def __init__(self, name: str, value, requirement: str = "is not a finite number"):
        self.name = name
        self.value = value
        super().__init__(f"input {name} = {value!r} {requirement}; the channel state was left unchanged")


class ChannelStateError(ValueError):
    """A channel state cannot be stepped: its ring buffers have already moved on."""


PARAMETER_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("dt", "s", 1e-3, "Real", "Sample period of the channel: every communication step must be this long",
              "the 1 kHz haptic loop", 0.0, True, 1.0),
    ParamSpec("delay", "s", 0.0, "Real", "Constant one-way delay, each direction",
              "Ryu & Preusche 2007 test up to hundreds of ms", 0.0, False, MAX_DELAY),
    ParamSpec("delay_variation", "s", 0.0, "Real",
              "Amplitude of a sinusoidal variation of the delay (time-varying delay)",
              "Ryu, Artigas & Preusche 2010: time-varying delay", 0.0, False, MAX_DELAY),
    ParamSpec("delay_period", "s", 1.0, "Real", "Period of the delay variation", "a slow drift of the route",
              0.0, True, 1e6),
    ParamSpec("jitter", "s", 0.0, "Real", "Extra delay, uniform in [0, jitter) per packet (may reorder packets)",
              "packet networks", 0.0, False, MAX_DELAY),
    ParamSpec("loss", "1", 0.0, "Real", "Probability that a packet is lost (the receiver holds the last value)",
              "e.g. 0.1 for 10 % loss", 0.0, False, 1.0),
    ParamSpec("seed", "1", 1, "Integer", "Seed of the loss and jitter sequences (same seed, same run)",
              "any whole number in range", 0, False, MAX_SEED),
)
SPEC_BY_NAME = {s.name: s for s in PARAMETER_SPECS}
_PY_TYPES = {"Real": float, "Integer": int, "Boolean": bool}


class _ParamsMethods:
    __slots__ = ()

    def validate(self) -> "ChannelParams":
        """Return self, or raise :class:`ChannelParameterError` naming the first bad parameter."""
        for s in PARAMETER_SPECS:
            check_parameter(s, getattr(self, s.name), ChannelParameterError)
        longest = self.delay + self.delay_variation + self.jitter
        if longest > MAX_DELAY:
            raise ChannelParameterError("delay", self.delay, f"delay + delay_variation + jitter = {longest!r} s "
                                        f"must be <= {MAX_DELAY} s")
        if self.max_delay_samples() > MAX_DELAY_SAMPLES:
            raise ChannelParameterError("dt", self.dt, f"the longest delay is {self.max_delay_samples()} samples of "
                                        f"dt; at most {MAX_DELAY_SAMPLES} fit the buffer (raise dt)")
        return self

    def max_delay_samples(self) -> int:
        """The longest delay any packet can have, in samples (the ring buffer holds one more)."""
        return int(math.floor((self.delay + self.delay_variation + self.jitter) / self.dt + 0.5))


ChannelParams = make_dataclass(
    "ChannelParams",
    [(s.name, _PY_TYPES[s.kind], field(default=s.default)) for s in PARAMETER_SPECS],
    bases=(_ParamsMethods,),
    frozen=True,
    namespace={"__doc__": "Channel parameters; see :data:`PARAMETER_SPECS`.", "__module__": __name__},
)

_MASK64 = (1 << 64) - 1


def uniform(seed: int, stream: int, k: int) -> float:
    """Uniform in [0, 1) from splitmix64 of (seed, stream, k): counter based, so the value for packet
    ``k`` needs no stored generator state and a restored FMU state repeats exactly."""
    z = (int(seed) * 0x9E3779B97F4A7C15 + (4 * k + stream + 1) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    z ^= z >> 31
    return (z >> 11) * (2.0 ** -53)


def delay_samples(p: ChannelParams, direction: int, k: int) -> int | None:
    """Delay of packet ``k`` of ``direction`` in samples, or None when it is lost."""
    if p.loss > 0.0 and uniform(p.seed, 2 * direction, k) < p.loss:
        return None
    d = p.delay
    if p.delay_variation > 0.0:
        d += p.delay_variation * math.sin(2.0 * math.pi * k * p.dt / p.delay_period)
    if p.jitter > 0.0:
        d += p.jitter * uniform(p.seed, 2 * direction + 1, k)
    n = int(math.floor(d / p.dt + 0.5))
    return n if n > 0 else 0


class Ring:
    """Packets in flight of one direction: slot ``k % capacity`` holds packet ``k`` (its arrival
    sample, or -1 when lost, and its values). Written in place once a step is accepted."""

    __slots__ = ("arrival", "values", "n")

    def __init__(self, capacity: int, width: int, arrival=None, values=None, n: int = 0):
        self.arrival = list(arrival) if arrival is not None else [-1] * capacity
        self.values = [list(v) for v in values] if values is not None else [[0.0] * width for _ in range(capacity)]
        self.n = n

    def copy_dict(self) -> dict:
        return {"arrival": list(self.arrival), "values": [list(v) for v in self.values]}


@dataclass(frozen=True)
class ChannelState:
    """Both directions' rings, the newest packet delivered in each and what it carried."""

    forward: Ring
    backward: Ring
    newest_forward: int = -1  # send sample of the newest packet delivered forward (-1: none yet)
    newest_backward: int = -1
    held_forward: tuple = (0.0, 0.0)  # (v, E_in_master) at the slave
    held_backward: tuple = (0.0, 0.0)  # (f, E_in_slave) at the master
    lost_forward: int = 0
    lost_backward: int = 0
    n: int = 0

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("newest_forward", "newest_backward", "lost_forward",
                                           "lost_backward", "n")}
        d["held_forward"] = list(self.held_forward)
        d["held_backward"] = list(self.held_backward)
        for name in ("forward", "backward"):
            ring = getattr(self, name).copy_dict()
            d[f"{name}_arrival"] = [float(a) for a in ring["arrival"]]
            d[f"{name}_values"] = [x for v in ring["values"] for x in v]
        return d

    @classmethod
    def from_dict(cls, p: ChannelParams, d: dict) -> "ChannelState":
        cap = p.max_delay_samples() + 1
        rings = {}
        for name in ("forward", "backward"):
            arrival, flat = d[f"{name}_arrival"], d[f"{name}_values"]
            if len(arrival) != cap or len(flat) != 2 * cap:
                raise ValueError(f"the {name} buffer holds {len(arrival)} packets, not {cap} (these parameters')")
            rings[name] = Ring(cap, 2, [int(a) for a in arrival], [flat[2 * i:2 * i + 2] for i in range(cap)],
                               int(d["n"]))
        return cls(rings["forward"], rings["backward"], int(d["newest_forward"]), int(d["newest_backward"]),
                   tuple(d["held_forward"]), tuple(d["held_backward"]), int(d["lost_forward"]),
                   int(d["lost_backward"]), int(d["n"]))


@dataclass(frozen=True)
class ChannelOutputs:
    v_slave: float  # m/s, the master velocity as delivered at the slave
    E_in_master_at_slave: float  # J, the master's input energy as delivered at the slave
    f_master: float  # N, the slave force as delivered at the master
    E_in_slave_at_master: float  # J, the slave's input energy as delivered at the master
    age_forward: float  # s, age of the forward packet held (its delay; 0 before the first)
    age_backward: float  # s
    lost_forward: int  # packets lost so far, forward
    lost_backward: int


def initial_state(p: ChannelParams) -> ChannelState:
    cap = p.max_delay_samples() + 1
    return ChannelState(Ring(cap, 2), Ring(cap, 2))


def _outputs(p: ChannelParams, s: ChannelState, k: int) -> ChannelOutputs:
    age_f = (k - s.newest_forward) * p.dt if s.newest_forward >= 0 else 0.0
    age_b = (k - s.newest_backward) * p.dt if s.newest_backward >= 0 else 0.0
    return ChannelOutputs(s.held_forward[0], s.held_forward[1], s.held_backward[0], s.held_backward[1],
                          age_f, age_b, s.lost_forward, s.lost_backward)


def initial_outputs(p: ChannelParams, s: ChannelState) -> ChannelOutputs:
    return _outputs(p, s, s.n - 1)


def _receive(ring: Ring, cap: int, k: int, newest: int, held: tuple) -> tuple[int, tuple]:
    """The newest packet arrived by sample ``k`` that is newer than ``newest``, scanning back from
    ``k`` over the samples whose packets can still be in flight."""
    low = max(newest + 1, k - cap + 1)
    for j in range(k, low - 1, -1):
        slot = j % cap
        a = ring.arrival[slot]
        if 0 <= a <= k:
            return j, tuple(ring.values[slot])
    return newest, held


def channel_step(p: ChannelParams, s: ChannelState, *, v: float, E_in_master: float, f: float,
                 E_in_slave: float, h: float) -> tuple[ChannelState, ChannelOutputs]:
    """Send this sample's packets, deliver what has arrived.

    Args:
        p: validated parameters.
        s: the state after the previous sample.
        v, E_in_master: the master's velocity [m/s] and input energy [J] to send forward.
        f, E_in_slave: the slave's force [N] and input energy [J] to send back.
        h: the communication step [s]; must equal ``p.dt`` (the channel counts samples).

    Raises:
        ChannelInputError: an input is not finite or beyond ``INPUT_LIMIT``, or ``h`` is not ``dt``.
        ChannelStateError: ``s`` was already stepped (its rings have moved on).
    """
    values = {}
    for name, value in (("v", v), ("E_in_master", E_in_master), ("f", f), ("E_in_slave", E_in_slave)):
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise ChannelInputError(name, value) from None
        if not math.isfinite(x):
            raise ChannelInputError(name, value)
        if abs(x) > INPUT_LIMIT:
            raise ChannelInputError(name, value, f"is beyond the input limit of {INPUT_LIMIT!r} in magnitude")
        values[name] = x
    try:
        h = float(h)
    except (TypeError, ValueError):
        raise ChannelInputError("step_size", h) from None
    if not math.isclose(h, p.dt, rel_tol=1e-9):
        raise ChannelInputError("step_size", h, f"is not the channel's sample period dt = {p.dt!r} s")
    if s.forward.n != s.n or s.backward.n != s.n:
        raise ChannelStateError(f"the channel state at sample {s.n} was already stepped; restore it from "
                                "to_dict() to step it again")
    k = s.n
    cap = len(s.forward.arrival)
    lost = [s.lost_forward, s.lost_backward]
    # accepted from here on (nothing below can fail): write this sample's packets in place
    for direction, ring, names in ((FORWARD, s.forward, FORWARD_VALUES), (BACKWARD, s.backward, BACKWARD_VALUES)):
        d = delay_samples(p, direction, k)
        slot = k % cap
        ring.arrival[slot] = -1 if d is None else k + d
        ring.values[slot] = [values[names[0]], values[names[1]]]
        ring.n = k + 1
        if d is None:
            lost[direction] += 1
    newest_f, held_f = _receive(s.forward, cap, k, s.newest_forward, s.held_forward)
    newest_b, held_b = _receive(s.backward, cap, k, s.newest_backward, s.held_backward)
    ns = ChannelState(s.forward, s.backward, newest_f, newest_b, held_f, held_b, lost[0], lost[1], k + 1)
    return ns, _outputs(p, ns, k)
