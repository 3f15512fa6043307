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
from dataclasses import dataclass, field, make_dataclass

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
    "ParamSpec",
    "PARAMETER_SPECS",
    "SPEC_BY_NAME",
    "PassivityInputError",
    "PassivityParams",
    "PassivityState",
    "PassivityOutputs",
    "initial_state",
    "initial_outputs",
    "passivity_step",
    "run_sequence",
    "finite_input",
    "checked_input",
    "clip",
    "reset_energy",
    "check_finite_results",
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
class ParamSpec:
    """One controller parameter: its name (the FMU variable and the ``PassivityParams`` field),
    unit, default, meaning, source and valid range; ``choices`` names the values of an
    enumeration (an Integer from ``minimum`` to ``maximum``)."""

    name: str
    unit: str
    default: float
    kind: str  # "Real", "Integer" or "Boolean"
    description: str
    source: str
    minimum: float | None = None  # inclusive lower bound, None: any finite value
    strict_min: bool = False  # lower bound is exclusive
    maximum: float | None = None  # inclusive upper bound, None: any finite value
    choices: tuple[str, ...] = ()  # names of the values minimum, minimum + 1, ... of an enumeration

    def range_text(self) -> str:
        """The valid range in words, e.g. ``>= 0``, ``> 0`` or ``0 ... 1`` (empty: any value)."""
        if self.minimum is not None and self.maximum is not None and not self.strict_min:
            return f"{_num(self.minimum)} ... {_num(self.maximum)}"
        parts = [] if self.minimum is None else [f"{'>' if self.strict_min else '>='} {_num(self.minimum)}"]
        return ", ".join(parts + ([] if self.maximum is None else [f"<= {_num(self.maximum)}"]))

    def finite_requirement(self) -> str:
        return "must be a finite number"

    def min_requirement(self) -> str:
        """What a value below the minimum is told (also the C message)."""
        if self.choices:
            return self.choices_requirement()
        unit = "" if self.unit == "1" else f" {self.unit}"
        return f"must be {'>' if self.strict_min else '>='} {_num(self.minimum)}{unit}"

    def max_requirement(self) -> str:
        if self.choices:
            return self.choices_requirement()
        unit = "" if self.unit == "1" else f" {self.unit}"
        return f"must be <= {_num(self.maximum)}{unit}"

    def choices_requirement(self) -> str:
        return "must be " + " or ".join(f"{self.minimum + i} ({name})" for i, name in enumerate(self.choices))

    def check(self, value) -> None:
        """Raise :class:`PassivityParameterError` unless ``value`` is valid for this parameter."""
        if self.kind == "Boolean":
            if isinstance(value, (bool, int, float)) and value in (0, 1):
                return
            raise PassivityParameterError(self.name, value, "must be a Boolean (true or false)")
        if self.choices:
            if value not in range(int(self.minimum), int(self.maximum) + 1):
                raise PassivityParameterError(self.name, value, self.choices_requirement())
            return
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise PassivityParameterError(self.name, value, self.finite_requirement())
        if self.minimum is not None and not (value > self.minimum if self.strict_min else value >= self.minimum):
            raise PassivityParameterError(self.name, value, self.min_requirement())
        if self.maximum is not None and not value <= self.maximum:
            raise PassivityParameterError(self.name, value, self.max_requirement())


def _num(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


_KH = "Kim & Hannaford 2001"
# The one place where the parameters are defined (names, units, defaults, ranges, meaning): the
# PassivityParams fields and validate(), the FMUs' parameter variables with their start, min and
# max, the readmes' tables and the native model's C header (tdpa build) come from this table.
PARAMETER_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("pc_enabled", "1", True, "Boolean", "Enable the passivity controller (off: observe only)",
              "Hannaford & Ryu 2002: the series PC"),
    ParamSpec("reset_enabled", "1", False, "Boolean", "Enable the Kim & Hannaford reset rule",
              f"{_KH}, Sec. III: off reproduces the plain PO/PC"),
    ParamSpec("eps", "N", 0.2, "Real", "Reset rule force threshold: reset when |f_ve| < eps for tau",
              f"{_KH}, Sec. III: 1e-3 of the 200 N actuator limit", 0.0),
    ParamSpec("tau", "s", 0.01, "Real", "Reset rule duration (N = round(tau/dT) samples)",
              f"{_KH}, Sec. III: 10 samples at 1 kHz", 0.0),
    ParamSpec("pairing", "1", PAIRING_PAPER, "Integer",
              "PO force/velocity pairing: 0 paper (f(n) v(n)), 1 held (f_out(n-1) v(n))",
              f"{_KH}, step 3 (paper); held: exact for a zero-order-hold force",
              PAIRING_PAPER, False, PAIRING_HELD, ("paper", "held")),
    ParamSpec("reset_mode", "1", RESET_ZERO, "Integer",
              "Reset mode: 0 zero (E = 0, the paper), 1 credit_only (E = min(E, 0))",
              f"{_KH}, Sec. III (zero); credit_only never forgets a debt",
              RESET_ZERO, False, RESET_CREDIT_ONLY, ("zero", "credit_only")),
    ParamSpec("f_max", "N", 200.0, "Real", "Actuator force limit the output is clipped to",
              f"{_KH}, Sec. IV: 200 N", 0.0, True),
    ParamSpec("v_min", "m/s", 0.0, "Real", "The PC is off for |v| <= v_min",
              "0: the PC acts at any speed, as in the paper", 0.0),
    ParamSpec("a_max", "N.s/m", A_MAX_NO_CAP, "Real", "Cap on the PC damping (default: no cap)",
              "no cap, as in the paper (finite so it fits an FMI Real)", 0.0),
    ParamSpec("reset_signal", "1", RESET_SIGNAL_F_VE, "Integer",
              "Force the reset rule tests: 0 f_ve (the paper), 1 f_ve + f_hc (Table 1 reading I1)",
              f"{_KH}: |f_ve| (the paper's words)",
              RESET_SIGNAL_F_VE, False, RESET_SIGNAL_F_VE_PLUS_F_HC, ("f_ve", "f_ve + f_hc")),
    ParamSpec("reset_order", "1", RESET_AFTER_UPDATE, "Integer",
              "When the reset applies: 0 after the PO update (the paper), 1 before it (Table 1 reading I2)",
              f"{_KH}: after the PO update",
              RESET_AFTER_UPDATE, False, RESET_BEFORE_UPDATE, ("after the PO update", "before it")),
)
SPEC_BY_NAME = {s.name: s for s in PARAMETER_SPECS}
_PY_TYPES = {"Real": float, "Integer": int, "Boolean": bool}


class _ParamsMethods:
    """Methods of :class:`PassivityParams` (its fields come from :data:`PARAMETER_SPECS`)."""

    __slots__ = ()

    def validate(self) -> "PassivityParams":
        """Return self, or raise :class:`PassivityParameterError` naming the first bad parameter
        (table order)."""
        for s in PARAMETER_SPECS:
            s.check(getattr(self, s.name))
        return self


# Parameters of the PO/PC and the reset rule; fields (name, type, default) generated from
# PARAMETER_SPECS, so the table is the only place a parameter is named and given its default.
PassivityParams = make_dataclass(
    "PassivityParams",
    [(s.name, _PY_TYPES[s.kind], field(default=s.default)) for s in PARAMETER_SPECS],
    bases=(_ParamsMethods,),
    frozen=True,
    namespace={"__doc__": "Parameters of the PO/PC and the reset rule; see :data:`PARAMETER_SPECS` for the "
                          "unit, meaning, source and range of each.", "__module__": __name__},
)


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


# The helpers the multi-axis and two-port cores build on, under public names (the same functions)
finite_input = _finite  # (name, value) -> float, or PassivityInputError naming it
checked_input = _input  # ... and within INPUT_LIMIT
clip = _clip  # (x, limit) -> x clipped to [-limit, limit]
reset_energy = _reset  # (params, E) -> E after the reset of step 3
check_finite_results = _check_finite  # (**values): PassivityInputError naming the first non-finite result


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
