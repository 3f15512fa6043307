"""Passivity Observer / Passivity Controller with the Kim & Hannaford reset heuristic.

Plain Python, standard library only: this module is bundled verbatim into the
``PassivityController`` FMU and is also what the tests and reference runs call.

Sign convention: forces are those the computer side produces, positive when they push the device
toward negative x (out of a wall at positive x). ``f * v > 0`` means energy flows *into* the
observed network (virtual environment + haptic controller + PC), so a negative PO means that
network has generated energy.

One sample ``n`` of the series PC with impedance causality (Hannaford & Ryu 2002; Kim & Hannaford
2001, Sections II-III), in this order:

1. ``f2(n) = f_ve(n) + f_hc(n)``.
2. PO update.
   ``paper`` pairing:  ``E(n) = E(n-1) + v(n) f2(n) dT + D(n-1)`` where ``D(n-1)`` is the energy the
   PC actually delivered as dissipation in the previous sample (``a(n-1) v(n-1)^2 dT`` unless the
   output was clipped).
   ``held`` pairing:   ``E(n) = E(n-1) + f_out(n-1) v(n) dT`` (exact for a zero-order-hold force
   and a backward-difference velocity).
3. Reset: if ``|f_r| < eps`` has held for the last ``N = round(tau/dT)`` samples including ``n``
   (time based, so it also works when ``dT`` varies), ``zero`` mode sets ``E(n) = 0`` (the paper),
   ``credit_only`` mode sets ``E(n) = min(E(n), 0)``. It fires every sample while it holds.
   ``f_r`` is the force the rule tests: ``f_ve(n)`` (the paper's literal reading, default) or
   ``f_ve(n) + f_hc(n)`` (``reset_signal = 1``), plus the input ``f_reset_noise`` (0 unless a
   noise source is connected; Table 1 reading I3). With ``reset_order = 1`` the reset clears
   ``E(n-1)`` *before* step 2 instead (Table 1 reading I2), so this sample's energy is kept.
4. ``a(n) = -E(n) / (dT v(n)^2)`` if the PC is enabled, ``E(n) < 0`` and ``|v(n)| > v_min``; else 0;
   capped at ``a_max``. In floating point: ``dT v^2`` below ``DBL_MIN`` gives ``a = a_max``, and
   ``a`` is at least ``DBL_MIN``, so that a subnormal never loses the digits that pay the debt.
5. ``f_out(n) = clip(f2(n) + a(n) v(n), -f_max, f_max)``. The PC force actually delivered is
   ``f_pc = f_out - clip(f2)``; the dissipation that clipping ate stays owed because the next PO
   update credits only ``f_pc v dT``.

A sample whose inputs are not finite, exceed ``INPUT_LIMIT`` in magnitude, or would make any
state or output value non-finite is refused with :class:`PassivityInputError` naming the value;
the caller keeps the state from before the sample (an FMU returns ``fmi2Discard``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "PAIRING_PAPER",
    "PAIRING_HELD",
    "RESET_ZERO",
    "RESET_CREDIT_ONLY",
    "A_MAX_NO_CAP",
    "RESET_SIGNAL_F_VE",
    "RESET_SIGNAL_F_VE_PLUS_F_HC",
    "RESET_AFTER_UPDATE",
    "RESET_BEFORE_UPDATE",
    "INPUT_LIMIT",
    "DBL_MIN",
    "PassivityParameterError",
    "PassivityInputError",
    "PassivityParams",
    "PassivityState",
    "PassivityOutputs",
    "initial_state",
    "initial_outputs",
    "passivity_step",
    "run_sequence",
]

PAIRING_PAPER = 0  # same-sample f(n) v(n): the paper's step 3
PAIRING_HELD = 1  # held f_out(n-1) v(n): exact energy of a zero-order-hold force
RESET_ZERO = 0  # the paper: E = 0
RESET_CREDIT_ONLY = 1  # E = min(E, 0): forget credit, never a debt
A_MAX_NO_CAP = 1.0e300  # default a_max: no cap (finite so it fits an FMI Real)
RESET_SIGNAL_F_VE = 0  # the reset tests |f_ve| (the paper's words)
RESET_SIGNAL_F_VE_PLUS_F_HC = 1  # ... or |f_ve + f_hc|, the whole computed force (reading I1)
RESET_AFTER_UPDATE = 0  # the paper's order: PO update, then reset
RESET_BEFORE_UPDATE = 1  # reset E(n-1), then the PO update (reading I2)
# |input| above this is refused: far beyond any device (N, m/s), and small enough that the product
# of two inputs and dT cannot overflow, so a huge input cannot pin the PO at +-1e300 for good
INPUT_LIMIT = 1.0e100
# the smallest positive normal double (C: DBL_MIN). A denominator dT v^2 or a damping below it has
# lost digits (or is 0), and the PC would not pay the PO's debt to its precision: see step 4
DBL_MIN = 2.2250738585072014e-308

_PAIRING_NAMES = {PAIRING_PAPER: "paper", PAIRING_HELD: "held"}
_RESET_NAMES = {RESET_ZERO: "zero", RESET_CREDIT_ONLY: "credit_only"}
_RESET_SIGNAL_NAMES = {RESET_SIGNAL_F_VE: "f_ve", RESET_SIGNAL_F_VE_PLUS_F_HC: "f_ve + f_hc"}
_RESET_ORDER_NAMES = {RESET_AFTER_UPDATE: "after the PO update", RESET_BEFORE_UPDATE: "before the PO update"}


class PassivityParameterError(ValueError):
    """A passivity-controller parameter is out of its valid range."""

    def __init__(self, name: str, value, requirement: str):
        self.name = name
        self.value = value
        super().__init__(f"parameter {name} = {value!r} is invalid: {requirement}")


class PassivityInputError(ValueError):
    """An input sample is not a finite number in range, the step size is not positive, or the
    sample would make a state or output value non-finite."""

    def __init__(self, name: str, value, requirement: str = "is not a finite number", *, what: str = "input"):
        self.name = name
        self.value = value
        super().__init__(f"{what} {name} = {value!r} {requirement}; the PO state was left unchanged")


@dataclass(frozen=True)
class PassivityParams:
    """Parameters of the PO/PC and the reset rule (units in the names' comments)."""

    pc_enabled: bool = True
    reset_enabled: bool = False
    eps: float = 0.2  # N, force threshold of the reset rule (1e-3 x 200 N)
    tau: float = 0.01  # s, duration of the reset rule (10 samples at 1 kHz)
    pairing: int = PAIRING_PAPER
    reset_mode: int = RESET_ZERO
    f_max: float = 200.0  # N, actuator limit the output is clipped to
    v_min: float = 0.0  # m/s, the PC is off for |v| <= v_min
    a_max: float = A_MAX_NO_CAP  # N.s/m, cap on the PC damping
    reset_signal: int = RESET_SIGNAL_F_VE  # which force the reset rule tests
    reset_order: int = RESET_AFTER_UPDATE  # reset after (paper) or before the PO update

    def validate(self) -> "PassivityParams":
        """Return self, or raise :class:`PassivityParameterError` naming the first bad parameter."""
        for name in ("eps", "tau", "f_max", "v_min", "a_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise PassivityParameterError(name, value, "must be a finite number")
        if self.eps < 0:
            raise PassivityParameterError("eps", self.eps, "must be >= 0 N")
        if self.tau < 0:
            raise PassivityParameterError("tau", self.tau, "must be >= 0 s")
        if self.f_max <= 0:
            raise PassivityParameterError("f_max", self.f_max, "must be > 0 N")
        if self.v_min < 0:
            raise PassivityParameterError("v_min", self.v_min, "must be >= 0 m/s")
        if self.a_max < 0:
            raise PassivityParameterError("a_max", self.a_max, "must be >= 0 N.s/m")
        if self.pairing not in _PAIRING_NAMES:
            raise PassivityParameterError("pairing", self.pairing, "must be 0 (paper) or 1 (held)")
        if self.reset_mode not in _RESET_NAMES:
            raise PassivityParameterError("reset_mode", self.reset_mode, "must be 0 (zero) or 1 (credit_only)")
        if self.reset_signal not in _RESET_SIGNAL_NAMES:
            raise PassivityParameterError("reset_signal", self.reset_signal,
                                          "must be 0 (f_ve) or 1 (f_ve + f_hc)")
        if self.reset_order not in _RESET_ORDER_NAMES:
            raise PassivityParameterError("reset_order", self.reset_order,
                                          "must be 0 (after the PO update) or 1 (before it)")
        return self


@dataclass(frozen=True)
class PassivityState:
    """Everything the PO/PC remembers between samples (immutable: a step returns a new one)."""

    E_obs: float = 0.0  # J, PO value after the reset step of the last sample
    D_prev: float = 0.0  # J, dissipation the PC delivered in the last sample (paper pairing credit)
    f_out_prev: float = 0.0  # N, output held over the last interval (held pairing)
    quiet_time: float = 0.0  # s, how long |f_ve| < eps has held, including the last sample
    reset_active: bool = False  # the reset fired in the last sample
    reset_count: int = 0  # number of reset episodes (rising edges of reset_active)
    E_pc: float = 0.0  # J, total dissipation the PC delivered
    E_undelivered: float = 0.0  # J, sum over samples of the PC dissipation the actuator limit ate
                                # (each shortfall stays in the PO and is asked for again next sample)
    n: int = 0  # samples taken

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, d: dict) -> "PassivityState":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class PassivityOutputs:
    """What one sample produces."""

    f_out: float  # N, force sent to the device
    E_obs: float  # J, PO after step 3
    alpha: float  # N.s/m, PC damping a(n)
    f_pc: float  # N, PC force actually delivered
    E_pc: float  # J, total dissipation delivered by the PC
    reset_count: int
    reset_active: bool
    E_undelivered: float  # J, sum of per-sample PC shortfalls caused by the actuator limit


def initial_state() -> PassivityState:
    return PassivityState()


def initial_outputs(state: PassivityState) -> PassivityOutputs:
    """The outputs before the first sample: no force yet, the sums the state holds."""
    return PassivityOutputs(f_out=0.0, E_obs=state.E_obs, alpha=0.0, f_pc=0.0, E_pc=state.E_pc,
                            reset_count=state.reset_count, reset_active=state.reset_active,
                            E_undelivered=state.E_undelivered)


def _finite(name: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise PassivityInputError(name, value) from None
    if not math.isfinite(x):
        raise PassivityInputError(name, value)
    return x


def _input(name: str, value) -> float:
    x = _finite(name, value)
    if abs(x) > INPUT_LIMIT:
        raise PassivityInputError(name, value, f"is beyond the input limit of {INPUT_LIMIT!r} in magnitude")
    return x


def _clip(x: float, limit: float) -> float:
    return limit if x > limit else (-limit if x < -limit else x)


def passivity_step(
    params: PassivityParams, state: PassivityState, *, v: float, f_ve: float, f_hc: float = 0.0, dt: float,
    f_reset_noise: float = 0.0,
) -> tuple[PassivityState, PassivityOutputs]:
    """Advance the PO/PC by one sample.

    Args:
        params: validated :class:`PassivityParams`.
        state: the state after the previous sample.
        v: device velocity v(n) [m/s].
        f_ve: virtual environment force f_ve(n) [N].
        f_hc: haptic controller force f_hc(n) [N] (e.g. friction compensation), 0 when absent.
        dt: duration of this sample dT [s], > 0.
        f_reset_noise: noise added to the force the reset rule tests [N] (reading I3), 0 when absent.

    Returns:
        ``(new_state, outputs)``. ``state`` itself is never modified, so on an exception the caller
        still holds the state from before the step.

    Raises:
        PassivityInputError: an input is NaN/inf or beyond ``INPUT_LIMIT``, ``dt`` is not
            positive and finite, or the sample would make a state or output value non-finite.
    """
    v = _input("v", v)
    f_ve = _input("f_ve", f_ve)
    f_hc = _input("f_hc", f_hc)
    f_reset_noise = _input("f_reset_noise", f_reset_noise)
    dt = _finite("dt", dt)
    if dt <= 0.0:
        raise PassivityInputError("dt", dt, "must be > 0 s")

    f2 = f_ve + f_hc
    # 3. (tested first: reset_order may apply it before step 2) the reset rule, time based so it
    # means "the last round(tau/dT) samples" at a fixed dT
    f_r = f_ve if params.reset_signal == RESET_SIGNAL_F_VE else f2
    quiet = abs(f_r + f_reset_noise) < params.eps
    quiet_time = state.quiet_time + dt if quiet else 0.0
    fire = (
        params.reset_enabled
        and quiet
        and quiet_time >= params.tau - 0.5 * dt - 1e-12 * max(params.tau, dt)
    )
    E = state.E_obs
    if fire and params.reset_order == RESET_BEFORE_UPDATE:
        E = _reset(params, E)
    # 2. PO update
    if params.pairing == PAIRING_PAPER:
        E = E + v * f2 * dt + state.D_prev
    else:
        E = E + state.f_out_prev * v * dt
    if fire and params.reset_order == RESET_AFTER_UPDATE:
        E = _reset(params, E)
    reset_count = state.reset_count
    if fire and not state.reset_active:
        reset_count += 1

    # 4. PC damping
    a = 0.0
    if params.pc_enabled and E < 0.0 and v != 0.0 and abs(v) > params.v_min:
        den = dt * v * v
        # below the normal range (|v| < ~1e-153 at 1 kHz) den has lost digits or is 0: a is then
        # beyond any cap, and -E / den would not pay the debt to the PO's precision
        a = -E / den if den >= DBL_MIN else params.a_max
        if a < DBL_MIN:
            a = DBL_MIN  # -E / den is subnormal or 0: it has lost digits; the least normal damping over-pays
        if a > params.a_max:
            a = params.a_max

    # 5. output with the actuator limit; the PC gets credit only for what is delivered
    f2_clipped = _clip(f2, params.f_max)
    f_out = _clip(f2 + a * v, params.f_max)
    f_pc = f_out - f2_clipped
    delivered = f_pc * v * dt
    wanted = a * v * v * dt
    _check_finite(E_obs=E, alpha=a, f_out=f_out, f_pc=f_pc, D_prev=delivered, E_pc=state.E_pc + delivered,
                  E_undelivered=state.E_undelivered + (wanted - delivered), quiet_time=quiet_time)
    new_state = PassivityState(
        E_obs=E,
        D_prev=delivered,
        f_out_prev=f_out,
        quiet_time=quiet_time,
        reset_active=fire,
        reset_count=reset_count,
        E_pc=state.E_pc + delivered,
        E_undelivered=state.E_undelivered + (wanted - delivered),
        n=state.n + 1,
    )
    out = PassivityOutputs(
        f_out=f_out,
        E_obs=E,
        alpha=a,
        f_pc=f_pc,
        E_pc=new_state.E_pc,
        reset_count=reset_count,
        reset_active=fire,
        E_undelivered=new_state.E_undelivered,
    )
    return new_state, out


def _reset(params: PassivityParams, E: float) -> float:
    """The reset of step 3: ``zero`` forgets everything, ``credit_only`` only a credit."""
    if params.reset_mode == RESET_ZERO:
        return 0.0
    return min(E, 0.0)


def _check_finite(**values: float) -> None:
    """Refuse the sample (nothing is stored yet) if any value it would store is not finite."""
    for name, value in values.items():
        if not math.isfinite(value):
            raise PassivityInputError(name, value, "would result from these inputs", what="result")


def run_sequence(params: PassivityParams, v, f_ve, f_hc=None, dt: float = 1e-3) -> list[PassivityOutputs]:
    """Run the PO/PC over input sequences (reference runs and tests); returns one output per sample."""
    params.validate()
    state = initial_state()
    outs = []
    if f_hc is None:
        f_hc = [0.0] * len(v)
    for vn, fn, hn in zip(v, f_ve, f_hc, strict=False):
        state, o = passivity_step(params, state, v=vn, f_ve=fn, f_hc=hn, dt=dt)
        outs.append(o)
    return outs
