"""The three axes of the Excalibur haptic device with a hand in 3-D, a haptic controller and a
virtual environment of axis-aligned stiff blocks ("virtual Lego-like blocks", Kim & Hannaford
2001, Sec. IV).

Plain Python, standard library only, built on the one-axis plant ``tdpa_excalibur_core`` (bundled
with this module into the ``ExcaliburBlocks`` FMU). Signs per axis as there: a force the computer
side produces along axis ``i`` is positive when it pushes the device toward negative ``x_i``.

Device and hand. The Excalibur's three axes are driven separately (one actuator, one cable drive
each), so each axis has its own moving mass, viscous damping, Coulomb friction, actuator limit,
encoder and friction compensation. The hand holds the handle rigidly and pulls it toward the
operator's equilibrium point ``x_eq`` with an isotropic spring-damper (``k_hand``, ``b_hand``),
so the continuous dynamics are three decoupled one-axis plants::

    (m_device_i + m_hand) dv_i/dt = -f_applied_i - b_device_i v_i - f_coulomb_i tanh(v_i / v_coulomb_smooth)
                                    + k_hand (x_eq_i - x_i) - b_hand v_i

and each axis is stepped by the one-axis plant's own ``plant_step`` (RK4 sub-steps, zero-order
hold, whole-sample delay, 0.008 mm quantisation, backward-difference velocity, friction and gravity
compensation, reset-noise output), with its virtual wall switched off. The axes couple only through
the virtual environment, which this module computes from the three sampled positions.

Contact model: penetration along the nearest face normal. A point inside a block ``[lo, hi]`` (all
six face distances positive) is pushed out through the face it is closest to, with the one-axis
wall's unilateral spring-damper along that face's normal: ``F = max(0, k_wall d + b_wall d')``, ``d``
the depth below that face. The force is the gradient of the potential ``k_wall d_min^2 / 2``, so the
environment stores and returns energy without generating any in continuous time, like the one-axis
wall: what the PO sees is the sampling's energy, nothing the contact model makes up. It needs no
memory, so the sampled force is a function of the sampled position as on the real 1 kHz device and
a face hit straight on is the one-axis wall bit for bit. A proxy (god-object) would remember the face
the device came through; the two models differ only within one penetration depth (a 200 N push
at 90 kN/m is 2.2 mm) of an edge, where nearest-face contact pushes a device that entered one face
out through the other. A frictionless edge or corner hit along its bisector is an unstable
equilibrium under both models: the device slides off onto one face (nearest-face: the shallower).
Forces of overlapping blocks add.
"""
from __future__ import annotations

import importlib.util
import math
import sys
from dataclasses import dataclass, field, fields, make_dataclass
from pathlib import Path

try:  # part of the tdpa package
    from . import tdpa_excalibur_core as one_axis
except ImportError:  # bundled in an FMU: the one-axis plant is the file next to this one
    _name = f"{__name__}_base"
    one_axis = sys.modules.get(_name)
    if one_axis is None:
        _spec = importlib.util.spec_from_file_location(_name, Path(__file__).with_name("tdpa_excalibur_core.py"))
        one_axis = sys.modules[_name] = importlib.util.module_from_spec(_spec)
        _spec.loader.exec_module(one_axis)

__all__ = [
    "AXES",
    "N_BLOCKS",
    "PARAMETER_SPECS",
    "Excalibur3Params",
    "Plant3State",
    "Plant3Outputs",
    "PlantParameterError",
    "PlantInputError",
    "PlantStateError",
    "initial_state",
    "outputs_of",
    "plant3_step",
    "block_force",
    "virtual_environment_force",
]

AXES = ("x", "y", "z")
N_BLOCKS = 2  # blocks of the FMU's environment (each can be disabled)
PlantParameterError = one_axis.PlantParameterError
PlantInputError = one_axis.PlantInputError
PlantStateError = one_axis.PlantStateError
ParamSpec = one_axis.ParamSpec
_ONE = one_axis.SPEC_BY_NAME


def _axis_rows(name: str, defaults: tuple, description: str, source: str) -> tuple:
    s = _ONE[name]
    return tuple(ParamSpec(f"{name}_{a}", s.unit, d, s.kind, f"{description} ({a} axis)", source, s.minimum,
                           s.strict_min, s.maximum) for a, d in zip(AXES, defaults, strict=True))


def _shared(name: str, description: str | None = None) -> ParamSpec:
    s = _ONE[name]
    return ParamSpec(s.name, s.unit, s.default, s.kind, description or s.description, s.source, s.minimum,
                     s.strict_min, s.maximum)


def _vector_rows(name: str, unit: str, defaults: tuple, description: str, source: str) -> tuple:
    return tuple(ParamSpec(f"{name}_{a}", unit, d, "Real", f"{description} ({a})", source)
                 for a, d in zip(AXES, defaults, strict=True))


def _block_rows(b: int, enabled: bool, lo: tuple, hi: tuple) -> tuple:
    rows = [ParamSpec(f"block{b}_enabled", "1", enabled, "Boolean", f"Block {b} is part of the environment",
                      "Lego-like blocks (Kim & Hannaford 2001, Sec. IV)")]
    for a, low, high in zip(AXES, lo, hi, strict=True):
        rows.append(ParamSpec(f"block{b}_{a}_min", "m", low, "Real", f"Block {b}: lower face along {a}",
                              "a 40 mm cube with its x_min face at x = 0, the one-axis wall's plane"))
        rows.append(ParamSpec(f"block{b}_{a}_max", "m", high, "Real", f"Block {b}: upper face along {a} (> min)",
                              "a 40 mm cube with its x_min face at x = 0, the one-axis wall's plane"))
    return tuple(rows)


_PAPER = "Kim & Hannaford 2001, Sec. IV"
# The one place the 3-axis plant's parameters are defined; each axis takes the one-axis plant's
# defaults, so the x axis hitting the x_min face straight on is the one-axis experiment.
PARAMETER_SPECS: tuple[ParamSpec, ...] = (
    _shared("k_wall", "Block stiffness along the face normal"),
    _shared("b_wall", "Block damper along the face normal (never pulls)"),
    *_axis_rows("m_device", (1.0, 1.0, 1.0), "Effective moving mass of the device axis", _ONE["m_device"].source),
    *_axis_rows("b_device", (29.4, 29.4, 29.4), "Viscous damping of the device axis", _ONE["b_device"].source),
    *_axis_rows("f_coulomb", (1.0, 1.0, 1.0), "Coulomb friction of the axis drive", _ONE["f_coulomb"].source),
    _shared("v_coulomb_smooth"),
    _shared("encoder_resolution", "Position sensing increment of each axis (0 disables quantisation)"),
    _shared("f_max", "Actuator saturation of each axis"),
    _shared("m_hand"),
    _shared("b_hand", "Hand damping (isotropic)"),
    _shared("k_hand", "Hand (arm) stiffness toward the operator's equilibrium point (isotropic)"),
    *_vector_rows("x_eq", "m", (0.025, 0.0, 0.0), "Operator's equilibrium point",
                  "25 mm behind the block face in front of the start: a 5 N push, as the one-axis plant"),
    *_vector_rows("x0", "m", (-0.003, 0.0, 0.0), "Start position", "3 mm in front of the x_min face"),
    *_vector_rows("v0", "m/s", (0.2, 0.0, 0.0), "Start velocity", f"{_PAPER}: about 200 mm/s"),
    *_axis_rows("fc_gain", (1.0, 1.0, 1.0), "Feed-forward Coulomb friction compensation of the HC",
                _ONE["fc_gain"].source),
    _shared("fc_deadband"),
    *_axis_rows("f_gravity_comp", (0.0, 0.0, 0.0), "Feed-forward gravity compensation force of the HC",
                "gravity along an axis is compensated by that axis's motor; none by default"),
    _shared("delay_samples"),
    _shared("v_filter_cutoff"),
    _shared("n_substeps"),
    _shared("reset_noise", "Amplitude of the uniform noise outputs f_reset_noise_* (0 = off)"),
    _shared("noise_seed", "Seed of the noise of the x axis (y: seed + 1, z: seed + 2, modulo 2^31)"),
    *_block_rows(1, True, (0.0, -0.02, -0.02), (0.04, 0.02, 0.02)),
    *_block_rows(2, False, (0.0, -0.02, 0.02), (0.04, 0.02, 0.04)),
)
SPEC_BY_NAME = {s.name: s for s in PARAMETER_SPECS}
_PY_TYPES = {"Real": float, "Integer": int, "Boolean": bool}


def _axis_params(p, i: int) -> one_axis.ExcaliburParams:
    """The one-axis plant of axis ``i``: its wall and damped object off (the blocks are computed
    here), positions relative to the origin (``x_wall = 0``: start ``0 - gap``, equilibrium
    ``0 + x_push``, both exact)."""
    a = AXES[i]
    return one_axis.ExcaliburParams(
        k_wall=0.0, b_wall=0.0, x_wall=0.0, obj_enabled=False,
        m_device=getattr(p, f"m_device_{a}"), b_device=getattr(p, f"b_device_{a}"),
        f_coulomb=getattr(p, f"f_coulomb_{a}"), v_coulomb_smooth=p.v_coulomb_smooth,
        encoder_resolution=p.encoder_resolution, f_max=p.f_max, m_hand=p.m_hand, b_hand=p.b_hand, k_hand=p.k_hand,
        x_push=getattr(p, f"x_eq_{a}"), gap=-getattr(p, f"x0_{a}"), v_approach=getattr(p, f"v0_{a}"),
        fc_gain=getattr(p, f"fc_gain_{a}"), fc_deadband=p.fc_deadband, f_gravity_comp=getattr(p, f"f_gravity_comp_{a}"),
        delay_samples=p.delay_samples, v_filter_cutoff=p.v_filter_cutoff, n_substeps=p.n_substeps,
        reset_noise=p.reset_noise, noise_seed=(int(p.noise_seed) + i) % (one_axis.MAX_NOISE_SEED + 1))


class _Params3Methods:
    """Methods of :class:`Excalibur3Params` (its fields come from :data:`PARAMETER_SPECS`)."""

    @classmethod
    def from_fmu_values(cls, values: dict) -> "Excalibur3Params":
        unknown = [name for name in values if name not in SPEC_BY_NAME]
        if unknown:
            raise PlantParameterError(unknown[0], values[unknown[0]], "is not a parameter of the 3-axis plant")
        return cls(**values)

    def to_fmu_values(self) -> dict:
        return {s.name: getattr(self, s.name) for s in PARAMETER_SPECS}

    def validate(self) -> "Excalibur3Params":
        """Return self, or raise :class:`PlantParameterError` naming the first bad parameter."""
        for s in PARAMETER_SPECS:
            one_axis.validate_spec(s, getattr(self, s.name))
        for a in AXES:
            if getattr(self, f"m_device_{a}") + self.m_hand <= 0:
                raise PlantParameterError("m_hand", self.m_hand, f"m_device_{a} + m_hand must be > 0 kg")
        for b in range(1, N_BLOCKS + 1):
            for a in AXES:
                lo, hi = getattr(self, f"block{b}_{a}_min"), getattr(self, f"block{b}_{a}_max")
                if not hi > lo:
                    raise PlantParameterError(f"block{b}_{a}_max", hi, f"must be > block{b}_{a}_min = {lo!r} m")
        return self

    @property
    def axis_params(self) -> tuple:
        """The three one-axis plants (computed once per parameter object)."""
        cached = self.__dict__.get("_axis_params")
        if cached is None:
            cached = tuple(_axis_params(self, i) for i in range(3))
            self.__dict__["_axis_params"] = cached
        return cached

    @property
    def blocks(self) -> tuple:
        """``((lo, hi), ...)`` of the enabled blocks, each a 3-tuple of face positions."""
        cached = self.__dict__.get("_blocks")
        if cached is None:
            cached = tuple((tuple(getattr(self, f"block{b}_{a}_min") for a in AXES),
                            tuple(getattr(self, f"block{b}_{a}_max") for a in AXES))
                           for b in range(1, N_BLOCKS + 1) if getattr(self, f"block{b}_enabled"))
            self.__dict__["_blocks"] = cached
        return cached


Excalibur3Params = make_dataclass(
    "Excalibur3Params",
    [(s.name, _PY_TYPES[s.kind], field(default=s.default)) for s in PARAMETER_SPECS],
    bases=(_Params3Methods,),
    frozen=True,
    namespace={"__doc__": "3-axis plant parameters; see :data:`PARAMETER_SPECS`.", "__module__": __name__},
)


def block_force(k_wall: float, b_wall: float, lo, hi, x_meas, v_meas) -> tuple | None:
    """``(axis, f)`` of one block at the sampled position and velocity: the force along the
    normal of the nearest face (computer-side sign), or None outside the block. Ties go to the
    first face in the order x_min, x_max, y_min, y_max, z_min, z_max."""
    best_depth = math.inf
    best = None
    for i in range(3):
        d_lo = x_meas[i] - lo[i]  # depth below the x_i-min face (outward normal -e_i)
        d_hi = hi[i] - x_meas[i]  # depth below the x_i-max face (outward normal +e_i)
        if not (d_lo > 0.0 and d_hi > 0.0):
            return None
        if d_lo < best_depth:
            best_depth, best = d_lo, (i, -1)
        if d_hi < best_depth:
            best_depth, best = d_hi, (i, 1)
    i, normal = best
    if normal < 0:  # pushed toward -x_i: positive, as the one-axis wall
        f = k_wall * best_depth + b_wall * v_meas[i]
        return i, (f if f > 0.0 else 0.0)
    f = k_wall * best_depth + b_wall * -v_meas[i]
    return i, -(f if f > 0.0 else 0.0)


def virtual_environment_force(p, x_meas, v_meas) -> tuple[list, bool]:
    """``(f_ve, in_contact)``: the blocks' summed force per axis and whether any block holds the
    sampled position."""
    f = [0.0, 0.0, 0.0]
    contact = False
    for lo, hi in p.blocks:
        hit = block_force(p.k_wall, p.b_wall, lo, hi, x_meas, v_meas)
        if hit is not None:
            contact = True
            f[hit[0]] += hit[1]
    return f, contact


@dataclass(frozen=True)
class Plant3State:
    """The three one-axis plant states (each with its own delay line)."""

    axes: tuple

    @property
    def n(self) -> int:
        return self.axes[0].n

    def to_dict(self) -> dict:
        """Plain JSON-able values: each one-axis field as a list over the axes, each delay line as
        its own list (oldest first)."""
        dicts = [s.to_dict() for s in self.axes]
        d = {k: [x[k] for x in dicts] for k in dicts[0] if k not in ("f_pending", "n")}
        for a, x in zip(AXES, dicts, strict=True):
            d[f"f_pending_{a}"] = x["f_pending"]
        d["n"] = dicts[0]["n"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Plant3State":
        keys = [k for k in d if k not in ("n",) and not k.startswith("f_pending_")]
        for k in keys:
            if not isinstance(d[k], list) or len(d[k]) != 3:
                raise ValueError(f"state field {k} is not a list of 3 values")
        return cls(tuple(one_axis.PlantState.from_dict({**{k: d[k][i] for k in keys},
                                                        "f_pending": d[f"f_pending_{a}"], "n": d["n"]})
                         for i, a in enumerate(AXES)))

    def kinetic_energy(self, p) -> float:
        return sum(s.kinetic_energy(q) for s, q in zip(self.axes, p.axis_params, strict=True))


@dataclass(frozen=True)
class Plant3Outputs:
    """The outputs at a communication point; tuples are (x, y, z)."""

    x: tuple  # m, quantised position
    v: tuple  # m/s, measured velocity
    f_ve: tuple  # N, blocks' force
    f_hc: tuple  # N, friction and gravity compensation
    f_reset_noise: tuple  # N
    x_true: tuple  # m
    v_true: tuple  # m/s
    f_applied: tuple  # N
    in_contact: bool
    E_actuator: float  # J, work of the actuators on the device
    W_hand: float  # J, work of the hand on the device
    D_damping: float  # J
    D_friction: float  # J
    E_kinetic: float  # J

    def as_fmu_outputs(self) -> dict:
        """``{FMU output name: value}``: a per-axis field ``x`` as ``x_x, x_y, x_z``, the others
        under their own name."""
        d = {}
        for name, keys in _OUTPUT_KEYS:
            value = getattr(self, name)
            if keys is None:
                d[name] = value
            else:
                d[keys[0]], d[keys[1]], d[keys[2]] = value
        return d


# (field, FMU names of its components or None for a scalar), computed once: a step publishes them
_OUTPUT_KEYS = tuple((f.name, tuple(f"{f.name}_{a}" for a in AXES) if f.type == "tuple" else None)
                     for f in fields(Plant3Outputs))


def initial_state(p, h: float = 1e-3) -> Plant3State:
    """Hand and device at the start position with the start velocity (each axis as the one-axis
    plant starts: the first measured velocity is the start velocity)."""
    return Plant3State(tuple(one_axis.initial_state(q, h) for q in p.axis_params))


def _outputs(p, axis_outs) -> Plant3Outputs:
    ox, oy, oz = axis_outs
    xm = (ox.x, oy.x, oz.x)
    vm = (ox.v, oy.v, oz.v)
    f_ve, contact = virtual_environment_force(p, xm, vm)
    fsum = math.fsum
    return Plant3Outputs(
        x=xm, v=vm, f_ve=tuple(f_ve), f_hc=(ox.f_hc, oy.f_hc, oz.f_hc),
        f_reset_noise=(ox.f_reset_noise, oy.f_reset_noise, oz.f_reset_noise),
        x_true=(ox.x_true, oy.x_true, oz.x_true), v_true=(ox.v_true, oy.v_true, oz.v_true),
        f_applied=(ox.f_applied, oy.f_applied, oz.f_applied), in_contact=contact,
        E_actuator=fsum((ox.E_actuator, oy.E_actuator, oz.E_actuator)),
        W_hand=fsum((ox.W_hand, oy.W_hand, oz.W_hand)), D_damping=fsum((ox.D_damping, oy.D_damping, oz.D_damping)),
        D_friction=fsum((ox.D_friction, oy.D_friction, oz.D_friction)),
        E_kinetic=fsum((ox.E_kinetic, oy.E_kinetic, oz.E_kinetic)))


def outputs_of(p, state: Plant3State) -> Plant3Outputs:
    """The outputs at a communication point, from the state."""
    return _outputs(p, [one_axis.outputs_of(q, s) for q, s in zip(p.axis_params, state.axes, strict=True)])


def plant3_step(p, s: Plant3State, *, f_cmd, h: float) -> tuple[Plant3State, Plant3Outputs]:
    """Advance the three axes over one communication step of length ``h`` with ``f_cmd`` (3
    forces [N]) held.

    Raises:
        PlantInputError: a component of ``f_cmd`` is not finite (named ``f_cmd_<axis>``), ``h`` is
            not a valid step, or the step would make a value non-finite; nothing is changed
            (every delay line is as before).
        PlantStateError: ``s`` was already stepped.
    """
    try:
        n = len(f_cmd)
    except TypeError:
        raise PlantInputError("f_cmd", f_cmd, "is not a sequence of 3 numbers") from None
    if n != 3:
        raise PlantInputError("f_cmd", f_cmd, f"has {n} components, not 3")
    try:  # the common case, three finite numbers, without naming each
        cmds = [float(f) for f in f_cmd]
    except (TypeError, ValueError):
        cmds = [math.nan]
    if not all(map(math.isfinite, cmds)):
        cmds = [one_axis.finite_input(f"f_cmd_{a}", f) for a, f in zip(AXES, f_cmd, strict=True)]
    lines = [(st.f_pending, list(st.f_pending.values), st.f_pending.oldest, st.f_pending.n) for st in s.axes]
    steps = []
    try:
        for i, (q, st) in enumerate(zip(p.axis_params, s.axes, strict=True)):
            try:
                steps.append(one_axis.plant_step(q, st, f_cmd=cmds[i], h=h))
            except PlantInputError as err:
                if err.name == "step_size":  # the same for every axis: named as it is
                    raise
                raise PlantInputError(f"{err.name}_{AXES[i]}", err.value, "would result from this step",
                                      what="result") from None
        out = _outputs(p, [o for _, o in steps])
        if not all(map(math.isfinite, out.f_ve)):
            one_axis.check_finite_results(**{f"f_ve_{a}": f for a, f in zip(AXES, out.f_ve, strict=True)})
    except BaseException:
        for line, values, oldest, count in lines:  # undo the axes already stepped
            line.values[:], line.oldest, line.n = values, oldest, count
        raise
    return Plant3State(tuple(st for st, _ in steps)), out
