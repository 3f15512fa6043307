"""One axis of the Excalibur haptic device with a human operator, a haptic controller and a
stiff virtual wall: the plant of Kim & Hannaford (2001), Section IV, along the wall normal.

Plain Python, standard library only: bundled verbatim into the ``ExcaliburWall`` FMU and called
directly by the tests and reference runs.

Coordinates and signs: ``x`` is positive into the wall, the wall surface is at ``x_wall``. Every
force the computer side produces (``f_ve``, ``f_hc``, ``f_cmd``) is positive when it pushes the
device toward negative x; the device feels ``-f_applied``. ``f * v > 0`` means energy flows into
the computer side.

Continuous model (hand rigidly holding the handle, so hand and device share x and v)::

    (m_device + m_hand) dv/dt = -f_applied - b_device v - f_coulomb tanh(v / v_coulomb_smooth)
                                + k_hand (x_hand_eq - x) - b_hand v
    x_hand_eq = x_wall + x_push           (the operator's equilibrium inside the wall)

``f_applied = clip(f_cmd(k - delay_samples), -f_max, f_max)`` is held constant over each
communication step (zero-order hold) and integrated with classical RK4 on ``n_substeps`` fixed
sub-steps; the energy integrals are integrated alongside, so the energy balance closes to the
integration error. At the end of each step the sampled loop runs, as on the real 1 kHz device:

    x_meas = encoder_resolution * round(x / encoder_resolution)
    v_meas = (x_meas - x_meas_prev) / h                  (optionally first-order low-pass)
    f_ve   = max(0, k_wall (x_meas - x_wall) + b_wall v_meas)     if x_meas > x_wall, else 0
             + b_obj v_meas                              if obj_x_start <= x_meas <= obj_x_end
    f_hc   = -fc_gain sign(v_meas) if |v_meas| > fc_deadband, else 0;  + f_gravity_comp
    f_reset_noise = reset_noise * u(noise_seed, n),  u uniform in [-1, 1)   (0 by default)

``f_reset_noise`` stands for sensor or computation noise on the force the controller's reset rule
tests (Table 1 reading I3); it is a deterministic function of the seed and the sample count, so
runs repeat exactly, and it is exactly 0.0 when ``reset_noise`` is 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, make_dataclass

__all__ = [
    "PlantParameterError",
    "PlantInputError",
    "PlantStateError",
    "ParamSpec",
    "MAX_DELAY_SAMPLES",
    "MAX_SUBSTEPS",
    "MAX_NOISE_SEED",
    "validate_parameter",
    "validate_spec",
    "RK4_STABLE_RADIUS",
    "max_step_size",
    "DelayLine",
    "PARAMETER_SPECS",
    "ExcaliburParams",
    "PlantState",
    "PlantOutputs",
    "initial_state",
    "outputs_of",
    "plant_step",
    "finite_input",
    "check_finite_results",
]


class PlantParameterError(ValueError):
    """A plant parameter is out of its valid range."""

    def __init__(self, name: str, value, requirement: str):
        self.name = name
        self.value = value
        super().__init__(f"parameter {name} = {value!r} is invalid: {requirement}")


class PlantInputError(ValueError):
    """An input is not a finite number, the step size is not positive, or the step would make a
    state or output value non-finite (``what="result"``); the plant state is left unchanged."""

    def __init__(self, name: str, value, requirement: str = "is not a finite number", *, what: str = "input"):
        self.name = name
        self.value = value
        super().__init__(f"{what} {name} = {value!r} {requirement}; the plant state was left unchanged")


class PlantStateError(ValueError):
    """A plant state cannot be stepped: its delay line has already moved on to a later state."""


@dataclass(frozen=True)
class ParamSpec:
    """One plant parameter: its name (the FMU variable and the ``ExcaliburParams`` field), unit,
    default, meaning, source and valid range."""

    name: str
    unit: str
    default: float
    kind: str  # "Real", "Integer" or "Boolean"
    description: str
    source: str
    minimum: float | None = None  # inclusive lower bound, None: any finite value
    strict_min: bool = False  # lower bound is exclusive
    maximum: float | None = None  # inclusive upper bound, None: any finite value

    def range_text(self) -> str:
        """The valid range in words, e.g. ``>= 0`` or ``0 ... 1000`` (empty: any finite value)."""
        if self.minimum is not None and self.maximum is not None and not self.strict_min:
            return f"{_num(self.minimum)} ... {_num(self.maximum)}"
        parts = [] if self.minimum is None else [f"{'>' if self.strict_min else '>='} {_num(self.minimum)}"]
        return ", ".join(parts + ([] if self.maximum is None else [f"<= {_num(self.maximum)}"]))

    def _unit_text(self) -> str:
        return "" if self.unit == "1" else f" {self.unit}"

    def finite_requirement(self) -> str:
        """What a value that is not a finite number is told (also the native model's message)."""
        return f"must be a finite number [{self.unit}]"

    def min_requirement(self) -> str:
        """What a value below the minimum is told."""
        return f"must be {'>' if self.strict_min else '>='} {_num(self.minimum)}{self._unit_text()}"

    def max_requirement(self) -> str:
        """What a value above the maximum is told."""
        return f"must be <= {_num(self.maximum)}{self._unit_text()}"


def _num(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


# Whole-sample delay and RK4 sub-steps cost memory and time in proportion, so they are bounded;
# 1000 samples is a second of delay at 1 kHz, 1000 sub-steps 1 us at 1 kHz, both far beyond use.
MAX_DELAY_SAMPLES = 1000
MAX_SUBSTEPS = 1000
# fmi2Integer is a 32-bit signed integer: every non-negative value is a valid seed
MAX_NOISE_SEED = 2**31 - 1

# The one place where the parameters are defined (names, defaults, units, ranges); the
# ExcaliburParams fields and models/ExcaliburWall/readme.md are generated from this table.
# Defaults reproduce the paper's experiment. Reals have lower bounds only: an extreme finite
# value (a stiffness of 1e200 N/m, say) is caught where it matters, by plant_step refusing any
# step whose state or outputs would not be finite.
PARAMETER_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("k_wall", "N/m", 90e3, "Real",
              "Virtual wall stiffness", "Kim & Hannaford 2001, Sec. IV: k = 90 kN/m", 0.0),
    ParamSpec("b_wall", "N.s/m", 0.0, "Real",
              "Virtual wall damper (never pulls: f_ve >= 0)", "Kim & Hannaford 2001 use a pure spring", 0.0),
    ParamSpec("x_wall", "m", 0.0, "Real",
              "Wall surface position (x positive into the wall)", "origin at the wall"),
    ParamSpec("m_device", "kg", 1.0, "Real",
              "Effective moving mass of the device axis at the handle",
              "Adams, Moreyra & Hannaford 1999 give none for the Excalibur (3 axes, 200 N peak); "
              "order 1 kg for a desktop device of that force", 0.0, True),
    ParamSpec("b_device", "N.s/m", 29.4, "Real",
              "Viscous damping of the device axis",
              "chosen so device + hand damping (34.9 N.s/m) puts the linear stability limit of the "
              "sampled wall at 70 kN/m, as Kim & Hannaford 2001 state (Colgate & Schenkel 1997: "
              "b > K T / 2)", 0.0),
    ParamSpec("f_coulomb", "N", 1.0, "Real",
              "Coulomb friction of the device (smoothed by tanh)",
              "cable-driven 3-axis device; compensated by the HC (Kim & Hannaford 2001, Sec. IV)", 0.0),
    ParamSpec("v_coulomb_smooth", "m/s", 1e-3, "Real",
              "Velocity scale of the tanh smoothing of Coulomb friction",
              "smooth enough for RK4 at 0.1 ms sub-steps", 0.0, True),
    ParamSpec("encoder_resolution", "m", 8e-6, "Real",
              "Position sensing increment (0 disables quantisation)",
              "Kim & Hannaford 2001, Sec. IV: 0.008 mm", 0.0),
    ParamSpec("f_max", "N", 200.0, "Real",
              "Actuator saturation", "Kim & Hannaford 2001, Sec. IV: 200 N", 0.0, True),
    ParamSpec("m_hand", "kg", 0.8, "Real",
              "Hand mass moving with the handle",
              "mass-spring-damper hand of haptic stability simulations (cf. Hasser & Cutkosky 2002)", 0.0),
    ParamSpec("b_hand", "N.s/m", 5.5, "Real",
              "Hand damping",
              "mass-spring-damper hand of haptic stability simulations (cf. Hasser & Cutkosky 2002)", 0.0),
    ParamSpec("k_hand", "N/m", 200.0, "Real",
              "Hand (arm) stiffness toward the operator's equilibrium",
              "between the 30 N/m arm and 400 N/m fingertip of published hand models", 0.0),
    ParamSpec("x_push", "m", 0.025, "Real",
              "Operator equilibrium depth behind the wall surface (steady push = k_hand x_push)",
              "gives a 5 N steady push, a firm exploratory contact"),
    ParamSpec("v_approach", "m/s", 0.2, "Real",
              "Initial velocity of hand + device toward the wall",
              "Kim & Hannaford 2001, Sec. IV: about 200 mm/s"),
    ParamSpec("gap", "m", 0.003, "Real",
              "Start distance in front of the wall surface", "a short free approach (about 15 ms)", 0.0),
    ParamSpec("fc_gain", "N", 1.0, "Real",
              "Feed-forward Coulomb friction compensation of the HC",
              "matches f_coulomb (Kim & Hannaford 2001, Sec. IV: the HC has friction compensation)", 0.0),
    ParamSpec("fc_deadband", "m/s", 0.005, "Real",
              "Measured-speed dead band below which no compensation is applied",
              "below one encoder count per sample (8 mm/s): compensate whenever the encoder reports motion", 0.0),
    ParamSpec("f_gravity_comp", "N", 0.0, "Real",
              "Feed-forward gravity compensation force of the HC",
              "horizontal axis: no gravity load"),
    ParamSpec("delay_samples", "1", 0, "Integer",
              "Whole samples of computational delay before f_cmd reaches the actuator",
              "Kim & Hannaford 2001: synchronous 1 kHz loop", 0, False, MAX_DELAY_SAMPLES),
    ParamSpec("v_filter_cutoff", "Hz", 0.0, "Real",
              "First-order low-pass on the measured velocity (0 = off)",
              "Kim & Hannaford 2001: raw difference", 0.0),
    ParamSpec("obj_enabled", "1", False, "Boolean",
              "Heavily damped virtual object in front of the wall",
              "Kim & Hannaford 2001, Sec. III.1: the 'very dissipative object'"),
    ParamSpec("b_obj", "N.s/m", 300.0, "Real",
              "Viscous damping of the damped object", "heavily damped relative to the device", 0.0),
    ParamSpec("obj_x_start", "m", -0.06, "Real",
              "Near edge of the damped object region", "region for the build-up experiment"),
    ParamSpec("obj_x_end", "m", -0.01, "Real",
              "Far edge of the damped object region", "ends in front of the wall"),
    ParamSpec("n_substeps", "1", 10, "Integer",
              "RK4 sub-steps per communication step", "0.1 ms at 1 kHz; halving changes x by << 1 um",
              1, False, MAX_SUBSTEPS),
    ParamSpec("reset_noise", "N", 0.0, "Real",
              "Amplitude of the uniform noise output f_reset_noise (0 = off)",
              "Table 1 reading I3: sensor or computation noise on the force the reset rule tests", 0.0),
    ParamSpec("noise_seed", "1", 1, "Integer",
              "Seed of the deterministic noise sequence of f_reset_noise", "any whole number in range",
              0, False, MAX_NOISE_SEED),
)

SPEC_BY_NAME = {s.name: s for s in PARAMETER_SPECS}
_PY_TYPES = {"Real": float, "Integer": int, "Boolean": bool}


class _ParamsMethods:
    """Methods of :class:`ExcaliburParams` (its fields come from :data:`PARAMETER_SPECS`)."""

    __slots__ = ()

    @classmethod
    def from_fmu_values(cls, values: dict) -> "ExcaliburParams":
        """Build from a ``{name: value}`` mapping (missing names take their defaults); an unknown
        name raises :class:`PlantParameterError`."""
        unknown = [name for name in values if name not in SPEC_BY_NAME]
        if unknown:
            raise PlantParameterError(unknown[0], values[unknown[0]],
                                      f"is not a plant parameter (known: {', '.join(SPEC_BY_NAME)})")
        return cls(**values)

    def to_fmu_values(self) -> dict:
        """``{name: value}`` of every parameter, in table order."""
        return {s.name: getattr(self, s.name) for s in PARAMETER_SPECS}

    @property
    def total_mass_kg(self) -> float:
        return self.m_device + self.m_hand

    @property
    def total_damping_N_s_per_m(self) -> float:
        return self.b_device + self.b_hand

    def validate(self) -> "ExcaliburParams":
        """Return self, or raise :class:`PlantParameterError` naming the first bad parameter."""
        for s in PARAMETER_SPECS:
            validate_parameter(s.name, getattr(self, s.name))
        if self.obj_x_end < self.obj_x_start:
            raise PlantParameterError("obj_x_end", self.obj_x_end,
                                      f"must be >= obj_x_start = {self.obj_x_start!r} m")
        if self.total_mass_kg <= 0:
            raise PlantParameterError("m_hand", self.m_hand, "m_device + m_hand must be > 0 kg")
        return self


def validate_parameter(name: str, value) -> None:
    """Raise :class:`PlantParameterError` unless ``value`` is valid for parameter ``name`` on its
    own (type, finiteness, range); :meth:`ExcaliburParams.validate` adds the checks between
    parameters."""
    s = SPEC_BY_NAME.get(name)
    if s is None:
        raise PlantParameterError(name, value, "is not a plant parameter")
    validate_spec(s, value)


def validate_spec(s: ParamSpec, value) -> None:
    """Raise :class:`PlantParameterError` unless ``value`` has the type, finiteness and range
    that the spec ``s`` requires."""
    name = s.name
    if s.kind == "Boolean":
        if not isinstance(value, (bool, int)) or value not in (0, 1):
            raise PlantParameterError(name, value, "must be a Boolean")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PlantParameterError(name, value, s.finite_requirement())
    if s.kind == "Integer" and int(value) != value:
        raise PlantParameterError(name, value, "must be a whole number")
    if s.minimum is not None and not (value > s.minimum if s.strict_min else value >= s.minimum):
        raise PlantParameterError(name, value, s.min_requirement())
    if s.maximum is not None and not value <= s.maximum:
        raise PlantParameterError(name, value, s.max_requirement())


# Plant parameters; fields (name, type, default) generated from PARAMETER_SPECS, so the table is
# the only place a parameter is named and given its default.
ExcaliburParams = make_dataclass(
    "ExcaliburParams",
    [(s.name, _PY_TYPES[s.kind], field(default=s.default)) for s in PARAMETER_SPECS],
    bases=(_ParamsMethods,),
    frozen=True,
    namespace={"__doc__": "Plant parameters; see :data:`PARAMETER_SPECS` for the unit, meaning, "
                          "source and range of each.", "__module__": __name__},
)


class DelayLine:
    """The commands waiting out the computational delay: a ring buffer written in place.

    One list of ``delay_samples`` commands and the position of the oldest. An accepted step
    reads the oldest and overwrites it with the new command, so the delay costs the same per
    step whatever its length. The line belongs to the state at sample ``n``: the step from it
    passes the line on to the next state, after which the earlier state can no longer be
    stepped (:func:`plant_step` refuses it; keep ``to_dict()`` to step a state again).
    """

    __slots__ = ("values", "oldest", "n")

    def __init__(self, values, n: int = 0, oldest: int = 0):
        self.values = [float(v) for v in values]
        self.oldest = oldest
        self.n = n

    def fifo(self) -> list:
        """The commands, oldest first."""
        return self.values[self.oldest:] + self.values[:self.oldest]

    def __len__(self) -> int:
        return len(self.values)

    def __iter__(self):
        return iter(self.fifo())

    def __eq__(self, other) -> bool:
        return isinstance(other, DelayLine) and self.fifo() == other.fifo()

    def __repr__(self) -> str:
        return f"DelayLine({self.fifo()!r})"


@dataclass(frozen=True)
class PlantState:
    """Everything the plant remembers between communication points (immutable but for the delay
    line, see :class:`DelayLine`)."""

    x: float  # m, true position of handle (and hand)
    v: float  # m/s, true velocity
    x_meas: float  # m, quantised position sampled at the last communication point
    v_meas: float  # m/s, measured velocity at the last communication point
    f_pending: DelayLine = None  # N, commands waiting out the computational delay
    f_applied: float = 0.0  # N, force held over the last step, after saturation
    E_actuator: float = 0.0  # J, work of the actuator on the device, integral of -f_applied v
    W_hand: float = 0.0  # J, work of the hand on the device
    D_damping: float = 0.0  # J, dissipated by device viscous damping
    D_friction: float = 0.0  # J, dissipated by Coulomb friction
    n: int = 0

    def __post_init__(self):
        if not isinstance(self.f_pending, DelayLine):
            object.__setattr__(self, "f_pending", DelayLine(self.f_pending or (), self.n))

    def to_dict(self) -> dict:
        """Plain JSON-able values (the delay line as a list, oldest first): a copy."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["f_pending"] = self.f_pending.fifo()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "PlantState":
        kw = {k: d[k] for k in cls.__dataclass_fields__}
        kw["f_pending"] = DelayLine(kw["f_pending"], kw["n"])
        return cls(**kw)

    def kinetic_energy(self, p: ExcaliburParams) -> float:
        return 0.5 * p.total_mass_kg * self.v * self.v


@dataclass(frozen=True)
class PlantOutputs:
    x: float  # m, quantised
    v: float  # m/s, measured
    f_ve: float  # N
    f_hc: float  # N
    x_true: float  # m
    v_true: float  # m/s
    f_applied: float  # N
    E_actuator: float  # J
    in_contact: bool
    W_hand: float  # J, work of the hand on the device
    D_damping: float  # J, dissipated by device viscous damping
    D_friction: float  # J, dissipated by Coulomb friction
    E_kinetic: float  # J, kinetic energy of device + hand
    f_reset_noise: float = 0.0  # N, noise for the controller's reset rule (0 unless reset_noise > 0)


def quantise(x: float, resolution: float) -> float:
    """Encoder reading of position x (counts times resolution); resolution 0 means exact."""
    if resolution <= 0.0:
        return x
    counts = x / resolution
    if not math.isfinite(counts):
        return resolution * counts  # an overflowing count stays infinite: plant_step refuses it
    return resolution * round(counts)


_MASK64 = (1 << 64) - 1


def reset_noise_force(p: ExcaliburParams, n: int) -> float:
    """``reset_noise * u`` with ``u`` uniform in [-1, 1) from splitmix64 of (seed, sample n):
    a counter-based generator, so the value of sample ``n`` needs no stored generator state."""
    if p.reset_noise == 0.0:
        return 0.0
    z = (int(p.noise_seed) * 0x9E3779B97F4A7C15 + (n + 1) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    z ^= z >> 31
    u = (z >> 11) * (2.0 ** -53) * 2.0 - 1.0
    return p.reset_noise * u


def virtual_environment_force(p: ExcaliburParams, x_meas: float, v_meas: float) -> float:
    """f_ve from the sampled position and velocity: unilateral spring-damper wall + damped object."""
    f = 0.0
    pen = x_meas - p.x_wall
    if pen > 0.0:
        f = p.k_wall * pen + p.b_wall * v_meas
        if f < 0.0:
            f = 0.0  # the wall's damper never pulls
    if p.obj_enabled and p.obj_x_start <= x_meas <= p.obj_x_end:
        f += p.b_obj * v_meas
    return f


def haptic_controller_force(p: ExcaliburParams, v_meas: float) -> float:
    """f_hc: feed-forward Coulomb friction compensation (assists motion) + gravity compensation."""
    f = p.f_gravity_comp
    if v_meas > p.fc_deadband:
        f -= p.fc_gain
    elif v_meas < -p.fc_deadband:
        f += p.fc_gain
    return f


def initial_state(p: ExcaliburParams, h: float = 1e-3) -> PlantState:
    """The device a start gap in front of the wall, moving toward it at the approach speed.

    The previous encoder sample is taken as where the device was one step earlier, so the first
    measured velocity is the approach speed rather than a spurious zero.
    """
    x0 = p.x_wall - p.gap
    v0 = p.v_approach
    xm = quantise(x0, p.encoder_resolution)
    xm_prev = quantise(x0 - v0 * h, p.encoder_resolution)
    return PlantState(x=x0, v=v0, x_meas=xm, v_meas=(xm - xm_prev) / h,
                      f_pending=DelayLine((0.0,) * int(p.delay_samples)))


def outputs_of(p: ExcaliburParams, s: PlantState) -> PlantOutputs:
    """The FMU outputs at a communication point (sampled loop quantities from the state)."""
    return PlantOutputs(
        x=s.x_meas,
        v=s.v_meas,
        f_ve=virtual_environment_force(p, s.x_meas, s.v_meas),
        f_hc=haptic_controller_force(p, s.v_meas),
        x_true=s.x,
        v_true=s.v,
        f_applied=s.f_applied,
        E_actuator=s.E_actuator,
        in_contact=s.x_meas > p.x_wall,
        W_hand=s.W_hand,
        D_damping=s.D_damping,
        D_friction=s.D_friction,
        E_kinetic=s.kinetic_energy(p),
        f_reset_noise=reset_noise_force(p, s.n),
    )


def _finite(name: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise PlantInputError(name, value) from None
    if not math.isfinite(x):
        raise PlantInputError(name, value)
    return x


# RK4's stability region holds the left half-disc of this radius (|R(z)| <= 0.873 on its edge)
RK4_STABLE_RADIUS = 2.5


def max_step_size(p: ExcaliburParams) -> float:
    """The longest communication step [s] whose RK4 sub-steps keep every eigenvalue of the
    plant's continuous dynamics, linearised with the friction at its steepest
    (``f_coulomb / v_coulomb_smooth``), inside :data:`RK4_STABLE_RADIUS`. Beyond it the
    integration itself diverges (h = 100 s gave f_ve = 1e70 N, then an overflow)."""
    m = p.total_mass_kg
    c = p.b_device + p.b_hand + p.f_coulomb / p.v_coulomb_smooth
    disc = c * c - 4.0 * m * p.k_hand
    lam = (c + math.sqrt(disc)) / (2.0 * m) if disc >= 0.0 else math.sqrt(p.k_hand / m)
    return math.inf if lam == 0.0 else int(p.n_substeps) * RK4_STABLE_RADIUS / lam


def plant_step(p: ExcaliburParams, s: PlantState, *, f_cmd: float, h: float) -> tuple[PlantState, PlantOutputs]:
    """Advance the plant over one communication step of length h with f_cmd held.

    Args:
        p: validated parameters.
        s: state at the start of the step.
        f_cmd: force the controller wants displayed [N] (positive pushes the device out of the wall).
        h: communication step [s], > 0 (the step the host gives; no time of our own is kept).

    Returns:
        ``(new_state, outputs)`` at the end of the step. ``s`` is not modified, except that its
        delay line (``delay_samples > 0``) moves on to the new state (see :class:`DelayLine`).

    Raises:
        PlantInputError: f_cmd is NaN/inf or h is not positive and finite, or the step would make
            a state or output value non-finite (e.g. an absurd step size): nothing is changed.
        PlantStateError: ``s`` was already stepped and its delay line has moved on.
    """
    f_cmd = _finite("f_cmd", f_cmd)
    h = _finite("step_size", h)
    if h <= 0.0:
        raise PlantInputError("step_size", h, "must be > 0 s")
    h_max = max_step_size(p)
    if h > h_max:
        raise PlantInputError("step_size", h, f"is too long for {int(p.n_substeps)} RK4 sub-steps: their "
                              f"integration is unstable above h = {h_max:.6g} s (raise n_substeps)")

    # computational delay: the oldest command of the ring buffer (overwritten once accepted)
    line = s.f_pending
    if line.values and line.n != s.n:
        raise PlantStateError(f"the plant state at sample {s.n} was already stepped (its delay line is at "
                              f"sample {line.n}); restore it from to_dict() to step it again")
    f_use = line.values[line.oldest] if line.values else f_cmd
    lim = p.f_max
    f_app = lim if f_use > lim else (-lim if f_use < -lim else f_use)

    m = p.total_mass_kg
    bd = p.b_device
    bh = p.b_hand
    kh = p.k_hand
    fc = p.f_coulomb
    vs = p.v_coulomb_smooth
    x_eq = p.x_wall + p.x_push
    inv_m = 1.0 / m
    tanh = math.tanh

    # RK4 on (x, v) with the dissipation integrals D_damp (bd v^2), D_fric, W_hand_damp (bh v^2)
    def accel(x, v):
        return (-f_app - bd * v - fc * tanh(v / vs) + kh * (x_eq - x) - bh * v) * inv_m

    try:
        x, v, dd, df, dh = _integrate(s.x, s.v, h, int(p.n_substeps), accel, bd, bh, fc, vs)
        _check_finite(x_true=x, v_true=v)
        # exact work of the constant actuator force and of the hand spring over the step
        w_act = -f_app * (x - s.x)
        w_spring = 0.5 * kh * ((x_eq - s.x) ** 2 - (x_eq - x) ** 2)
    except OverflowError:
        # float ** raises where * gives inf: the same refusal, named by the step size
        raise PlantInputError("step_size", h, "makes the plant state overflow") from None

    # the sampled 1 kHz loop at the end of the step
    xm = quantise(x, p.encoder_resolution)
    vm = (xm - s.x_meas) / h
    if p.v_filter_cutoff > 0.0:
        alpha = 1.0 - math.exp(-2.0 * math.pi * p.v_filter_cutoff * h)
        vm = s.v_meas + alpha * (vm - s.v_meas)

    ns = PlantState(
        x=x,
        v=v,
        x_meas=xm,
        v_meas=vm,
        f_pending=line,
        f_applied=f_app,
        E_actuator=s.E_actuator + w_act,
        W_hand=s.W_hand + w_spring - dh,
        D_damping=s.D_damping + dd,
        D_friction=s.D_friction + df,
        n=s.n + 1,
    )
    out = outputs_of(p, ns)
    _check_finite(**{k: getattr(ns, k) for k in _FLOAT_STATE}, **{k: getattr(out, k) for k in _FLOAT_OUTPUTS})
    # accepted: only now does the delay line move on
    if line.values:
        line.values[line.oldest] = f_cmd
        line.oldest = (line.oldest + 1) % len(line.values)
        line.n = ns.n
    return ns, out


_FLOAT_STATE = ("x_meas", "v_meas", "E_actuator", "W_hand", "D_damping", "D_friction")
_FLOAT_OUTPUTS = ("f_ve", "f_hc", "E_kinetic", "f_reset_noise")


def _check_finite(**values: float) -> None:
    """Refuse the step (nothing is stored yet) if any value it would store is not finite."""
    for name, value in values.items():
        if not math.isfinite(value):
            raise PlantInputError(name, value, "would result from this step", what="result")


# The helpers the 3-axis plant core builds on, under public names (the same functions)
finite_input = _finite  # (name, value) -> float, or PlantInputError naming it
check_finite_results = _check_finite  # (**values): PlantInputError naming the first non-finite result


def _integrate(x, v, h, n_sub, accel, bd, bh, fc, vs):
    """Classical RK4 over ``n_sub`` sub-steps of ``h``; returns the end point and the dissipation
    integrals ``(x, v, D_damping, D_friction, hand damping)`` over the step."""
    tanh = math.tanh
    dd = df = dh = 0.0
    dt = h / n_sub
    half = 0.5 * dt
    for _ in range(n_sub):
        k1x = v
        k1v = accel(x, v)
        x2 = x + half * k1x
        v2 = v + half * k1v
        k2v = accel(x2, v2)
        x3 = x + half * v2
        v3 = v + half * k2v
        k3v = accel(x3, v3)
        x4 = x + dt * v3
        v4 = v + dt * k3v
        k4v = accel(x4, v4)
        # power integrands at the four RK stages (velocities v, v2, v3, v4)
        dd += dt / 6.0 * bd * (v * v + 2 * v2 * v2 + 2 * v3 * v3 + v4 * v4)
        dh += dt / 6.0 * bh * (v * v + 2 * v2 * v2 + 2 * v3 * v3 + v4 * v4)
        df += dt / 6.0 * fc * (v * tanh(v / vs) + 2 * v2 * tanh(v2 / vs) + 2 * v3 * tanh(v3 / vs)
                               + v4 * tanh(v4 / vs))
        x = x + dt / 6.0 * (k1x + 2 * v2 + 2 * v3 + v4)
        v = v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return x, v, dd, df, dh
