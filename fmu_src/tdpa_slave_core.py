"""A 1-DOF slave robot with its local position-velocity controller, in contact with a stiff wall.

Plain Python, standard library only: bundled into the ``SlaveWall`` FMU and called by the tests.

Coordinates and signs as in the master plant (``tdpa_excalibur_core``): ``x`` positive into the
wall, the wall surface at ``x_env``. The controller force ``f`` pushes the slave toward positive x
(into the wall); sent back and displayed, the same number pushes the master toward negative x
(out of the wall), the project's force sign at the master. So ``f v > 0`` is power the channel
delivers into the slave side, and the slave port's power into the channel is ``-f v``.

The local controller tracks the velocity command ``v_cmd`` and its integral ``x_d`` (the
velocity-force architecture: the slave follows the master's velocity; positions agree as long as
the channel and the PC leave the velocity unchanged). At each communication point ``t_k``:

    x_d(k+1) = x_d(k) + h v_cmd(k)
    f(k)     = clip(kp (x_d(k+1) - x_meas(k)) + kd (v_cmd(k) - v_meas(k)), -f_max, f_max)

``f`` is held over ``[t_k, t_{k+1}]`` (zero-order hold) and drives the slave forward::

    m dv/dt = f - b v - f_env,   f_env = max(0, k_env (x - x_env) + b_env v) if x > x_env, else 0

integrated with classical RK4 on ``n_substeps`` fixed sub-steps (the wall is the physical one, so
it is integrated, not sampled). ``f`` as output is the force the channel carries back to the master
(positive: the slave is pushing into the wall, and the master is pushed back). The work the
controller does on the slave, ``W_ctrl``, and the energy the wall's damper dissipates are
integrated alongside.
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
_plant = _twoport.sibling_module("tdpa_excalibur_core.py")  # the master plant's encoder model and RK4 radius

__all__ = ["SlaveParameterError", "SlaveInputError", "PARAMETER_SPECS", "SlaveParams", "SlaveState",
           "SlaveOutputs", "environment_force", "initial_state", "outputs_of", "slave_step", "max_step_size"]


class SlaveParameterError(ValueError):
    """A slave-plant parameter is out of its valid range."""

    def __init__(self, name: str, value, requirement: str):
        self.name = name
        self.value = value
        super().__init__(f"parameter {name} = {value!r} is invalid: {requirement}")


class SlaveInputError(ValueError):
    """An input is not finite, the step size is not positive, or the step would make a value non-finite."""

    def __init__(self, name: str, value, requirement: str = "is not a finite number", *, what: str = "input"):
        self.name = name
        self.value = value
        super().__init__(f"{what} {name} = {value!r} {requirement}; the slave state was left unchanged")


MAX_SUBSTEPS = _plant.MAX_SUBSTEPS

PARAMETER_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("m_slave", "kg", 1.0, "Real", "Moving mass of the slave axis", "a light 1-DOF slave", 0.0, True),
    ParamSpec("b_slave", "N.s/m", 2.0, "Real", "Viscous damping of the slave axis", "a low-friction slave", 0.0),
    ParamSpec("kp", "N/m", 3000.0, "Real", "Local controller: stiffness of the position tracking",
              "stiff enough to follow the master within millimetres", 0.0),
    ParamSpec("kd", "N.s/m", 60.0, "Real", "Local controller: damping of the velocity tracking",
              "about critical damping of kp on m_slave", 0.0),
    ParamSpec("f_max", "N", 200.0, "Real", "Actuator limit of the slave", "as the master's (Excalibur: 200 N)",
              0.0, True),
    ParamSpec("k_env", "N/m", 50e3, "Real", "Stiffness of the remote wall", "a stiff remote object", 0.0),
    ParamSpec("b_env", "N.s/m", 20.0, "Real", "Damping of the remote wall (never pulls)", "a little contact loss",
              0.0),
    ParamSpec("x_env", "m", 0.0, "Real", "Wall surface position (x positive into the wall)", "origin at the wall"),
    ParamSpec("x0", "m", -0.05, "Real", "Start position of the slave (and of its position command)",
              "where the master starts"),
    ParamSpec("encoder_resolution", "m", 0.0, "Real", "Position sensing increment (0: exact)",
              "ideal sensing by default", 0.0),
    ParamSpec("n_substeps", "1", 10, "Integer", "RK4 sub-steps per communication step", "0.1 ms at 1 kHz",
              1, False, MAX_SUBSTEPS),
)
SPEC_BY_NAME = {s.name: s for s in PARAMETER_SPECS}
_PY_TYPES = {"Real": float, "Integer": int, "Boolean": bool}


class _ParamsMethods:
    __slots__ = ()

    def validate(self) -> "SlaveParams":
        """Return self, or raise :class:`SlaveParameterError` naming the first bad parameter."""
        for s in PARAMETER_SPECS:
            _twoport.check_parameter(s, getattr(self, s.name), SlaveParameterError)
        return self


SlaveParams = make_dataclass(
    "SlaveParams",
    [(s.name, _PY_TYPES[s.kind], field(default=s.default)) for s in PARAMETER_SPECS],
    bases=(_ParamsMethods,),
    frozen=True,
    namespace={"__doc__": "Slave plant parameters; see :data:`PARAMETER_SPECS`.", "__module__": __name__},
)


@dataclass(frozen=True)
class SlaveState:
    x: float  # m, true position
    v: float  # m/s, true velocity
    x_meas: float  # m, sensed position at the last communication point
    v_meas: float  # m/s, backward difference of x_meas
    x_d: float  # m, position command (integral of v_cmd)
    f: float = 0.0  # N, controller force held over the last step
    W_ctrl: float = 0.0  # J, work of the controller force on the slave
    D_env: float = 0.0  # J, dissipated by the wall's damper
    n: int = 0

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, d: dict) -> "SlaveState":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class SlaveOutputs:
    x: float  # m, sensed position
    v: float  # m/s, sensed velocity
    f: float  # N, controller force (sent back to the master)
    f_env: float  # N, force of the wall on the slave (positive pushes out of the wall)
    x_d: float  # m, position command
    in_contact: bool
    W_ctrl: float  # J
    D_env: float  # J


def environment_force(p: SlaveParams, x: float, v: float) -> float:
    """The unilateral wall: spring-damper inside, nothing outside, never pulling."""
    pen = x - p.x_env
    if pen <= 0.0:
        return 0.0
    f = p.k_env * pen + p.b_env * v
    return f if f > 0.0 else 0.0


def initial_state(p: SlaveParams) -> SlaveState:
    xm = _plant.quantise(p.x0, p.encoder_resolution)
    return SlaveState(x=p.x0, v=0.0, x_meas=xm, v_meas=0.0, x_d=p.x0)


def outputs_of(p: SlaveParams, s: SlaveState) -> SlaveOutputs:
    return SlaveOutputs(x=s.x_meas, v=s.v_meas, f=s.f, f_env=environment_force(p, s.x, s.v), x_d=s.x_d,
                        in_contact=s.x > p.x_env, W_ctrl=s.W_ctrl, D_env=s.D_env)


def max_step_size(p: SlaveParams) -> float:
    """The longest step whose RK4 sub-steps keep the wall's fastest eigenvalue inside RK4's
    stability radius (as the master plant's ``max_step_size``)."""
    c = (p.b_slave + p.b_env) / p.m_slave
    k = p.k_env / p.m_slave
    disc = c * c - 4.0 * k
    lam = (c + math.sqrt(disc)) / 2.0 if disc >= 0.0 else math.sqrt(k)
    return math.inf if lam == 0.0 else int(p.n_substeps) * _plant.RK4_STABLE_RADIUS / lam


def slave_step(p: SlaveParams, s: SlaveState, *, v_cmd: float, h: float) -> tuple[SlaveState, SlaveOutputs]:
    """Advance the slave over one communication step of length ``h`` with the command ``v_cmd``.

    Raises:
        SlaveInputError: ``v_cmd`` is not finite, ``h`` is not positive or too long for the RK4
            sub-steps, or the step would make a value non-finite; nothing is changed.
    """
    try:
        v_cmd = float(v_cmd)
    except (TypeError, ValueError):
        raise SlaveInputError("v_cmd", v_cmd) from None
    if not math.isfinite(v_cmd) or abs(v_cmd) > _twoport.INPUT_LIMIT:
        raise SlaveInputError("v_cmd", v_cmd, "is not a finite number in range")
    try:
        h = float(h)
    except (TypeError, ValueError):
        raise SlaveInputError("step_size", h) from None
    if not (math.isfinite(h) and h > 0.0):
        raise SlaveInputError("step_size", h, "must be a finite number > 0 s")
    h_max = max_step_size(p)
    if h > h_max:
        raise SlaveInputError("step_size", h, f"is too long for {int(p.n_substeps)} RK4 sub-steps (unstable "
                              f"above h = {h_max:.6g} s; raise n_substeps)")
    x_d = s.x_d + h * v_cmd
    f = p.kp * (x_d - s.x_meas) + p.kd * (v_cmd - s.v_meas)
    f = p.f_max if f > p.f_max else (-p.f_max if f < -p.f_max else f)
    m, b = p.m_slave, p.b_slave
    n_sub = int(p.n_substeps)
    dt = h / n_sub
    x, v = s.x, s.v
    d_env = 0.0

    def accel(x, v):
        return (f - b * v - environment_force(p, x, v)) / m

    def damper_power(x, v):
        return p.b_env * v * v if x > p.x_env and environment_force(p, x, v) > 0.0 else 0.0

    x0 = x
    try:
        for _ in range(n_sub):
            k1v = accel(x, v)
            x2, v2 = x + 0.5 * dt * v, v + 0.5 * dt * k1v
            k2v = accel(x2, v2)
            x3, v3 = x + 0.5 * dt * v2, v + 0.5 * dt * k2v
            k3v = accel(x3, v3)
            x4, v4 = x + dt * v3, v + dt * k3v
            k4v = accel(x4, v4)
            d_env += dt / 6.0 * (damper_power(x, v) + 2 * damper_power(x2, v2) + 2 * damper_power(x3, v3)
                                 + damper_power(x4, v4))
            x = x + dt / 6.0 * (v + 2 * v2 + 2 * v3 + v4)
            v = v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    except OverflowError:
        raise SlaveInputError("step_size", h, "makes the slave state overflow") from None
    xm = _plant.quantise(x, p.encoder_resolution)
    ns = SlaveState(x=x, v=v, x_meas=xm, v_meas=(xm - s.x_meas) / h, x_d=x_d, f=f,
                    W_ctrl=s.W_ctrl + f * (x - x0), D_env=s.D_env + d_env, n=s.n + 1)
    out = outputs_of(p, ns)
    for name in ("x", "v", "x_meas", "v_meas", "x_d", "W_ctrl", "D_env"):
        if not math.isfinite(getattr(ns, name)):
            raise SlaveInputError(name, getattr(ns, name), "would result from this step", what="result")
    if not math.isfinite(out.f_env):
        raise SlaveInputError("f_env", out.f_env, "would result from this step", what="result")
    return ns, out
