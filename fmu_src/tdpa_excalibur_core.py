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
from dataclasses import dataclass, fields

__all__ = [
    "PlantParameterError",
    "PlantInputError",
    "ParamSpec",
    "PARAMETER_SPECS",
    "ExcaliburParams",
    "PlantState",
    "PlantOutputs",
    "initial_state",
    "outputs_of",
    "plant_step",
]


class PlantParameterError(ValueError):
    """A plant parameter is out of its valid range."""

    def __init__(self, name: str, value, requirement: str):
        self.name = name
        self.value = value
        super().__init__(f"parameter {name} = {value!r} is invalid: {requirement}")


class PlantInputError(ValueError):
    """An input is not a finite number (or the step size is not positive)."""

    def __init__(self, name: str, value, requirement: str = "is not a finite number"):
        self.name = name
        self.value = value
        super().__init__(f"input {name} = {value!r} {requirement}; the plant state was left unchanged")


@dataclass(frozen=True)
class ParamSpec:
    """One plant parameter: its FMU name, Python attribute, unit, default, meaning and source."""

    fmu_name: str
    attr: str
    unit: str
    default: float
    kind: str  # "Real", "Integer" or "Boolean"
    description: str
    source: str
    minimum: float | None = None  # inclusive lower bound, None: any finite value
    strict_min: bool = False  # lower bound is exclusive


# The one place where the defaults are documented (models/ExcaliburWall/readme.md is generated
# from this table). Defaults reproduce the paper's experiment.
PARAMETER_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("k_wall", "wall_stiffness_N_per_m", "N/m", 90e3, "Real",
              "Virtual wall stiffness", "Kim & Hannaford 2001, Sec. IV: k = 90 kN/m", 0.0),
    ParamSpec("b_wall", "wall_damping_N_s_per_m", "N.s/m", 0.0, "Real",
              "Virtual wall damper (never pulls: f_ve >= 0)", "paper uses a pure spring", 0.0),
    ParamSpec("x_wall", "wall_position_m", "m", 0.0, "Real",
              "Wall surface position (x positive into the wall)", "origin at the wall"),
    ParamSpec("m_device", "device_mass_kg", "kg", 1.0, "Real",
              "Effective moving mass of the device axis at the handle",
              "order 1 kg for a 200 N desktop device (tdpa-background sec. 5)", 0.0, True),
    ParamSpec("b_device", "device_damping_N_s_per_m", "N.s/m", 29.4, "Real",
              "Viscous damping of the device axis",
              "chosen so device + hand damping (34.9 N.s/m) puts the linear stability limit of the "
              "sampled wall at 70 kN/m, as the paper states (Colgate: b > K T / 2)", 0.0),
    ParamSpec("f_coulomb", "device_coulomb_friction_N", "N", 1.0, "Real",
              "Coulomb friction of the device (smoothed by tanh)",
              "cable-driven 3-axis device; compensated by the HC (paper Sec. IV)", 0.0),
    ParamSpec("v_coulomb_smooth", "coulomb_smoothing_velocity_m_per_s", "m/s", 1e-3, "Real",
              "Velocity scale of the tanh smoothing of Coulomb friction",
              "smooth enough for RK4 at 0.1 ms sub-steps", 0.0, True),
    ParamSpec("encoder_resolution", "encoder_resolution_m", "m", 8e-6, "Real",
              "Position sensing increment (0 disables quantisation)",
              "paper Sec. IV: 0.008 mm", 0.0),
    ParamSpec("f_max", "actuator_force_limit_N", "N", 200.0, "Real",
              "Actuator saturation", "paper Sec. IV: 200 N", 0.0, True),
    ParamSpec("m_hand", "hand_mass_kg", "kg", 0.8, "Real",
              "Hand mass moving with the handle", "published hand models (tdpa-background sec. 6)", 0.0),
    ParamSpec("b_hand", "hand_damping_N_s_per_m", "N.s/m", 5.5, "Real",
              "Hand damping", "published hand models (tdpa-background sec. 6)", 0.0),
    ParamSpec("k_hand", "hand_stiffness_N_per_m", "N/m", 200.0, "Real",
              "Hand (arm) stiffness toward the operator's equilibrium",
              "between the 30 N/m arm and 400 N/m fingertip of published models", 0.0),
    ParamSpec("x_push", "push_depth_m", "m", 0.025, "Real",
              "Operator equilibrium depth behind the wall surface (steady push = k_hand x_push)",
              "gives a 5 N steady push, a firm exploratory contact"),
    ParamSpec("v_approach", "approach_speed_m_per_s", "m/s", 0.2, "Real",
              "Initial velocity of hand + device toward the wall",
              "paper Sec. IV: about 200 mm/s"),
    ParamSpec("gap", "start_gap_m", "m", 0.003, "Real",
              "Start distance in front of the wall surface", "a short free approach (about 15 ms)", 0.0),
    ParamSpec("fc_gain", "friction_compensation_N", "N", 1.0, "Real",
              "Feed-forward Coulomb friction compensation of the HC",
              "matches f_coulomb (paper Sec. IV: HC has friction compensation)", 0.0),
    ParamSpec("fc_deadband", "friction_compensation_deadband_m_per_s", "m/s", 0.005, "Real",
              "Measured-speed dead band below which no compensation is applied",
              "below one encoder count per sample (8 mm/s): compensate whenever the encoder reports motion", 0.0),
    ParamSpec("f_gravity_comp", "gravity_compensation_N", "N", 0.0, "Real",
              "Feed-forward gravity compensation force of the HC",
              "horizontal axis: no gravity load"),
    ParamSpec("delay_samples", "computation_delay_samples", "1", 0, "Integer",
              "Whole samples of computational delay before f_cmd reaches the actuator",
              "paper: synchronous 1 kHz loop", 0),
    ParamSpec("v_filter_cutoff", "velocity_filter_cutoff_Hz", "Hz", 0.0, "Real",
              "First-order low-pass on the measured velocity (0 = off)", "paper: raw difference", 0.0),
    ParamSpec("obj_enabled", "damped_object_enabled", "1", False, "Boolean",
              "Heavily damped virtual object in front of the wall",
              "paper Sec. III.1: the 'very dissipative object'"),
    ParamSpec("b_obj", "damped_object_damping_N_s_per_m", "N.s/m", 300.0, "Real",
              "Viscous damping of the damped object", "heavily damped relative to the device", 0.0),
    ParamSpec("obj_x_start", "damped_object_start_m", "m", -0.06, "Real",
              "Near edge of the damped object region", "region for the build-up experiment"),
    ParamSpec("obj_x_end", "damped_object_end_m", "m", -0.01, "Real",
              "Far edge of the damped object region", "ends in front of the wall"),
    ParamSpec("n_substeps", "integration_substeps", "1", 10, "Integer",
              "RK4 sub-steps per communication step", "0.1 ms at 1 kHz; halving changes x by << 1 um", 1),
    ParamSpec("reset_noise", "reset_noise_amplitude_N", "N", 0.0, "Real",
              "Amplitude of the uniform noise output f_reset_noise (0 = off)",
              "Table 1 reading I3: sensor or computation noise on the force the reset rule tests", 0.0),
    ParamSpec("noise_seed", "reset_noise_seed", "1", 1, "Integer",
              "Seed of the deterministic noise sequence of f_reset_noise", "any whole number >= 0", 0),
)

_SPEC_BY_ATTR = {s.attr: s for s in PARAMETER_SPECS}


@dataclass(frozen=True)
class ExcaliburParams:
    """Plant parameters; see :data:`PARAMETER_SPECS` for units, meaning and source of each."""

    wall_stiffness_N_per_m: float = 90e3
    wall_damping_N_s_per_m: float = 0.0
    wall_position_m: float = 0.0
    device_mass_kg: float = 1.0
    device_damping_N_s_per_m: float = 29.4
    device_coulomb_friction_N: float = 1.0
    coulomb_smoothing_velocity_m_per_s: float = 1e-3
    encoder_resolution_m: float = 8e-6
    actuator_force_limit_N: float = 200.0
    hand_mass_kg: float = 0.8
    hand_damping_N_s_per_m: float = 5.5
    hand_stiffness_N_per_m: float = 200.0
    push_depth_m: float = 0.025
    approach_speed_m_per_s: float = 0.2
    start_gap_m: float = 0.003
    friction_compensation_N: float = 1.0
    friction_compensation_deadband_m_per_s: float = 0.005
    gravity_compensation_N: float = 0.0
    computation_delay_samples: int = 0
    velocity_filter_cutoff_Hz: float = 0.0
    damped_object_enabled: bool = False
    damped_object_damping_N_s_per_m: float = 300.0
    damped_object_start_m: float = -0.06
    damped_object_end_m: float = -0.01
    integration_substeps: int = 10
    reset_noise_amplitude_N: float = 0.0
    reset_noise_seed: int = 1

    @classmethod
    def from_fmu_values(cls, values: dict) -> "ExcaliburParams":
        """Build from a ``{fmu_name: value}`` mapping (missing names take their defaults)."""
        kwargs = {}
        for s in PARAMETER_SPECS:
            if s.fmu_name in values:
                kwargs[s.attr] = values[s.fmu_name]
        return cls(**kwargs)

    def to_fmu_values(self) -> dict:
        return {s.fmu_name: getattr(self, s.attr) for s in PARAMETER_SPECS}

    @property
    def total_mass_kg(self) -> float:
        return self.device_mass_kg + self.hand_mass_kg

    @property
    def total_damping_N_s_per_m(self) -> float:
        return self.device_damping_N_s_per_m + self.hand_damping_N_s_per_m

    def validate(self) -> "ExcaliburParams":
        """Return self, or raise :class:`PlantParameterError` naming the first bad parameter."""
        for f in fields(self):
            s = _SPEC_BY_ATTR[f.name]
            value = getattr(self, f.name)
            if s.kind == "Boolean":
                if not isinstance(value, (bool, int)):
                    raise PlantParameterError(s.fmu_name, value, "must be a Boolean")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise PlantParameterError(s.fmu_name, value, f"must be a finite number [{s.unit}]")
            if s.kind == "Integer" and int(value) != value:
                raise PlantParameterError(s.fmu_name, value, "must be a whole number")
            if s.minimum is not None:
                if s.strict_min and not value > s.minimum:
                    raise PlantParameterError(s.fmu_name, value, f"must be > {s.minimum:g} {s.unit}")
                if not s.strict_min and not value >= s.minimum:
                    raise PlantParameterError(s.fmu_name, value, f"must be >= {s.minimum:g} {s.unit}")
        if self.damped_object_end_m < self.damped_object_start_m:
            raise PlantParameterError("obj_x_end", self.damped_object_end_m,
                                      f"must be >= obj_x_start = {self.damped_object_start_m!r} m")
        if self.total_mass_kg <= 0:
            raise PlantParameterError("m_hand", self.hand_mass_kg, "m_device + m_hand must be > 0 kg")
        return self


@dataclass(frozen=True)
class PlantState:
    """Everything the plant remembers between communication points (immutable)."""

    x: float  # m, true position of handle (and hand)
    v: float  # m/s, true velocity
    x_meas: float  # m, quantised position sampled at the last communication point
    v_meas: float  # m/s, measured velocity at the last communication point
    f_pending: tuple = ()  # N, commands waiting out the computational delay (oldest first)
    f_applied: float = 0.0  # N, force held over the last step, after saturation
    E_actuator: float = 0.0  # J, work of the actuator on the device, integral of -f_applied v
    W_hand: float = 0.0  # J, work of the hand on the device
    D_damping: float = 0.0  # J, dissipated by device viscous damping
    D_friction: float = 0.0  # J, dissipated by Coulomb friction
    n: int = 0

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["f_pending"] = list(self.f_pending)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "PlantState":
        kw = {k: d[k] for k in cls.__dataclass_fields__}
        kw["f_pending"] = tuple(kw["f_pending"])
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
    return resolution * round(x / resolution)


_MASK64 = (1 << 64) - 1


def reset_noise_force(p: ExcaliburParams, n: int) -> float:
    """``reset_noise * u`` with ``u`` uniform in [-1, 1) from splitmix64 of (seed, sample n):
    a counter-based generator, so the value of sample ``n`` needs no stored generator state."""
    if p.reset_noise_amplitude_N == 0.0:
        return 0.0
    z = (int(p.reset_noise_seed) * 0x9E3779B97F4A7C15 + (n + 1) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    z ^= z >> 31
    u = (z >> 11) * (2.0 ** -53) * 2.0 - 1.0
    return p.reset_noise_amplitude_N * u


def virtual_environment_force(p: ExcaliburParams, x_meas: float, v_meas: float) -> float:
    """f_ve from the sampled position and velocity: unilateral spring-damper wall + damped object."""
    f = 0.0
    pen = x_meas - p.wall_position_m
    if pen > 0.0:
        f = p.wall_stiffness_N_per_m * pen + p.wall_damping_N_s_per_m * v_meas
        if f < 0.0:
            f = 0.0  # the wall's damper never pulls
    if p.damped_object_enabled and p.damped_object_start_m <= x_meas <= p.damped_object_end_m:
        f += p.damped_object_damping_N_s_per_m * v_meas
    return f


def haptic_controller_force(p: ExcaliburParams, v_meas: float) -> float:
    """f_hc: feed-forward Coulomb friction compensation (assists motion) + gravity compensation."""
    f = p.gravity_compensation_N
    if v_meas > p.friction_compensation_deadband_m_per_s:
        f -= p.friction_compensation_N
    elif v_meas < -p.friction_compensation_deadband_m_per_s:
        f += p.friction_compensation_N
    return f


def initial_state(p: ExcaliburParams, h: float = 1e-3) -> PlantState:
    """The device a start gap in front of the wall, moving toward it at the approach speed.

    The previous encoder sample is taken as where the device was one step earlier, so the first
    measured velocity is the approach speed rather than a spurious zero.
    """
    x0 = p.wall_position_m - p.start_gap_m
    v0 = p.approach_speed_m_per_s
    xm = quantise(x0, p.encoder_resolution_m)
    xm_prev = quantise(x0 - v0 * h, p.encoder_resolution_m)
    return PlantState(x=x0, v=v0, x_meas=xm, v_meas=(xm - xm_prev) / h,
                      f_pending=(0.0,) * int(p.computation_delay_samples))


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
        in_contact=s.x_meas > p.wall_position_m,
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


def plant_step(p: ExcaliburParams, s: PlantState, *, f_cmd: float, h: float) -> tuple[PlantState, PlantOutputs]:
    """Advance the plant over one communication step of length h with f_cmd held.

    Args:
        p: validated parameters.
        s: state at the start of the step.
        f_cmd: force the controller wants displayed [N] (positive pushes the device out of the wall).
        h: communication step [s], > 0 (the step the host gives; no time of our own is kept).

    Returns:
        ``(new_state, outputs)`` at the end of the step. ``s`` is never modified.

    Raises:
        PlantInputError: f_cmd is NaN/inf or h is not positive.
    """
    f_cmd = _finite("f_cmd", f_cmd)
    h = _finite("step_size", h)
    if h <= 0.0:
        raise PlantInputError("step_size", h, "must be > 0 s")

    # computational delay: a FIFO of whole samples
    if s.f_pending:
        f_use = s.f_pending[0]
        pending = s.f_pending[1:] + (f_cmd,)
    else:
        f_use = f_cmd
        pending = ()
    lim = p.actuator_force_limit_N
    f_app = lim if f_use > lim else (-lim if f_use < -lim else f_use)

    m = p.total_mass_kg
    bd = p.device_damping_N_s_per_m
    bh = p.hand_damping_N_s_per_m
    kh = p.hand_stiffness_N_per_m
    fc = p.device_coulomb_friction_N
    vs = p.coulomb_smoothing_velocity_m_per_s
    x_eq = p.wall_position_m + p.push_depth_m
    inv_m = 1.0 / m
    tanh = math.tanh

    # RK4 on (x, v) with the dissipation integrals D_damp (bd v^2), D_fric, W_hand_damp (bh v^2)
    def accel(x, v):
        return (-f_app - bd * v - fc * tanh(v / vs) + kh * (x_eq - x) - bh * v) * inv_m

    x, v = s.x, s.v
    dd = df = dh = 0.0
    n_sub = int(p.integration_substeps)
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

    # exact work of the constant actuator force and of the hand spring over the step
    w_act = -f_app * (x - s.x)
    w_spring = 0.5 * kh * ((x_eq - s.x) ** 2 - (x_eq - x) ** 2)

    # the sampled 1 kHz loop at the end of the step
    xm = quantise(x, p.encoder_resolution_m)
    vm = (xm - s.x_meas) / h
    if p.velocity_filter_cutoff_Hz > 0.0:
        alpha = 1.0 - math.exp(-2.0 * math.pi * p.velocity_filter_cutoff_Hz * h)
        vm = s.v_meas + alpha * (vm - s.v_meas)

    ns = PlantState(
        x=x,
        v=v,
        x_meas=xm,
        v_meas=vm,
        f_pending=pending,
        f_applied=f_app,
        E_actuator=s.E_actuator + w_act,
        W_hand=s.W_hand + w_spring - dh,
        D_damping=s.D_damping + dd,
        D_friction=s.D_friction + df,
        n=s.n + 1,
    )
    return ns, outputs_of(p, ns)
