"""M-port Passivity Observer / Passivity Controller over the axes of a multi-axis haptic device.

Plain Python, standard library only, built on the one-port core ``tdpa_passivity_core`` (its
parameters, input checks, clipping, reset rule and, for the per-axis PO, its whole step): this
module and that one are bundled verbatim into the ``PassivityController3`` FMU and called by the
tests and reference runs.

Signs as in the one-port core, per axis: ``f_i`` is the force the computer side produces along
axis ``i``, positive when it pushes the device toward negative ``x_i``; ``sum_i f_i v_i > 0`` means
energy flows into the observed network (virtual environment + haptic controller + PC).

Two ways to observe the M ports (``po_mode``):

``summed`` (default; Kim & Hannaford 2001, Eqs. 1-2): one PO over the sum of the ports and one
series PC acting along the velocity vector. One sample ``n``:

1. ``f2_i = f_ve_i + f_hc_i``.
2. PO update, ``paper`` pairing: ``E(n) = E(n-1) + (sum_i v_i f2_i) dT + D(n-1)``, ``D(n-1)`` the
   dissipation the PC delivered in the previous sample; ``held`` pairing:
   ``E(n) = E(n-1) + (sum_i f_out_i(n-1) v_i(n)) dT``.
3. Reset rule of the one-port core on the norm of the force vector: quiet when
   ``|f_r + f_reset_noise| < eps`` (the Euclidean norm of ``_norm``, which C computes to the
   same double; ``f_r`` is ``f_ve`` or ``f_ve + f_hc`` per ``reset_signal``), for ``tau``;
   ``zero`` / ``credit_only`` modes, ``reset_order`` as there.
4. ``a(n) = -E(n) / (dT |v(n)|^2)`` if the PC is on, ``E(n) < 0`` and ``|v(n)| > v_min``; else 0;
   capped at ``a_max``, with the one-port core's floating-point guards (``DBL_MIN``).
5. ``f_out_i = clip(f2_i + a v_i, -f_max, f_max)`` per axis (each axis has its own actuator). The
   PC force delivered is ``f_pc_i = f_out_i - clip(f2_i)``; the PO is credited only with
   ``(sum_i f_pc_i v_i) dT``, so what clipping ate on any axis stays owed.

``per_axis``: one one-port PO/PC per axis (the per-subspace choice of public multi-DOF TDPA code),
each exactly the one-port core's step on that axis's signals, its reset rule testing that axis's
own force component. ``E_obs`` is then the sum of the M POs.

The sums run over the axes in order and are formed as in the one-port core (``dT v_i v_i``,
``a v_i v_i``, ``f v dT``), so with M = 1, or with motion and forces along one axis only, a
sample gives the one-port core's numbers bit for bit.

A sample with a bad input is refused with the one-port core's :class:`PassivityInputError`, naming
the axis (``v_y``; ``v[3]`` beyond three axes); the caller keeps the state from before the sample.
"""
from __future__ import annotations

import importlib.util
import math
import sys
from dataclasses import dataclass, fields, replace
from pathlib import Path

try:  # part of the tdpa package
    from . import tdpa_passivity_core as one_port
except ImportError:  # bundled in an FMU: the one-port core is the file next to this one
    _name = f"{__name__}_base"
    one_port = sys.modules.get(_name)
    if one_port is None:
        _spec = importlib.util.spec_from_file_location(_name, Path(__file__).with_name("tdpa_passivity_core.py"))
        one_port = sys.modules[_name] = importlib.util.module_from_spec(_spec)
        _spec.loader.exec_module(one_port)

__all__ = [
    "PO_SUMMED",
    "PO_PER_AXIS",
    "MAX_AXES",
    "PARAMETER_SPECS",
    "MultiAxisParams",
    "MultiAxisState",
    "MultiAxisOutputs",
    "PassivityParameterError",
    "PassivityInputError",
    "initial_state",
    "initial_outputs",
    "multiaxis_step",
    "run_sequence",
]

PO_SUMMED = 0  # one PO over the sum of the ports, the PC along the velocity vector (Eq. 2)
PO_PER_AXIS = 1  # one one-port PO/PC per axis
AXIS_NAMES = ("x", "y", "z")  # how the components of up to 3 axes are named
MAX_AXES = 64  # far beyond any device; bounds the state a caller can make us hold
_PO_MODE_NAMES = {PO_SUMMED: "summed", PO_PER_AXIS: "per_axis"}

PassivityParameterError = one_port.PassivityParameterError
PassivityInputError = one_port.PassivityInputError


_ONE_PORT_DEFAULTS = one_port.PassivityParams()
# the one-port parameters keep their name, default, range, messages and source; these say what
# they mean on M ports (the others read as on one port)
_M_PORT_DESCRIPTIONS = {
    "eps": "Reset rule force threshold on the norm of the force vector (per axis: its component)",
    "f_max": "Actuator force limit of each axis, the output components are clipped to",
    "v_min": "The PC is off for |v| <= v_min (per axis: |v_i|)",
}
_ONE_PORT_NAMES = tuple(s.name for s in one_port.PARAMETER_SPECS)
# The one place the M-port controller's parameters are named, typed and given a default and a
# range: the one-port core's specs (its ParamSpec, so the same messages), then po_mode.
PARAMETER_SPECS: tuple[one_port.ParamSpec, ...] = tuple(
    replace(s, description=_M_PORT_DESCRIPTIONS.get(s.name, s.description)) for s in one_port.PARAMETER_SPECS
) + (
    one_port.ParamSpec(
        "po_mode", "1", PO_SUMMED, "Integer",
        "0 summed: one PO over all axes, PC along the velocity vector (Eq. 2); 1 per_axis: one PO/PC per axis",
        "Kim & Hannaford 2001, Eqs. 1-2 (summed); per_axis: the per-subspace choice of public multi-DOF TDPA code",
        PO_SUMMED, False, PO_PER_AXIS, ("summed", "per_axis")),
)


@dataclass(frozen=True)
class MultiAxisParams:
    """Parameters of the M-port PO/PC (see :data:`PARAMETER_SPECS`)."""

    pc_enabled: bool = _ONE_PORT_DEFAULTS.pc_enabled
    reset_enabled: bool = _ONE_PORT_DEFAULTS.reset_enabled
    eps: float = _ONE_PORT_DEFAULTS.eps
    tau: float = _ONE_PORT_DEFAULTS.tau
    pairing: int = _ONE_PORT_DEFAULTS.pairing
    reset_mode: int = _ONE_PORT_DEFAULTS.reset_mode
    f_max: float = _ONE_PORT_DEFAULTS.f_max
    v_min: float = _ONE_PORT_DEFAULTS.v_min
    a_max: float = _ONE_PORT_DEFAULTS.a_max
    reset_signal: int = _ONE_PORT_DEFAULTS.reset_signal
    reset_order: int = _ONE_PORT_DEFAULTS.reset_order
    po_mode: int = PO_SUMMED

    @property
    def one_port(self) -> one_port.PassivityParams:
        """The one-port core's parameters with the same values (what each axis, or the sum, uses;
        made once per parameter set: a step reads them)."""
        cached = self.__dict__.get("_one_port")
        if cached is None:
            cached = one_port.PassivityParams(**{name: getattr(self, name) for name in _ONE_PORT_NAMES})
            self.__dict__["_one_port"] = cached
        return cached

    def validate(self) -> "MultiAxisParams":
        """Return self, or raise :class:`PassivityParameterError` naming the first bad parameter."""
        self.one_port.validate()
        if isinstance(self.po_mode, bool) or self.po_mode not in _PO_MODE_NAMES:
            raise PassivityParameterError("po_mode", self.po_mode, "must be 0 (summed) or 1 (per_axis)")
        return self


@dataclass(frozen=True)
class MultiAxisState:
    """What the M-port PO/PC remembers between samples. The per-PO fields are lists of one entry
    (summed) or one per axis (per_axis); ``f_out_prev`` has one entry per axis."""

    E_obs: list  # J, PO value(s) after the reset step of the last sample
    D_prev: list  # J, dissipation the PC delivered in the last sample
    quiet_time: list  # s, how long the reset rule's force has been below eps
    reset_active: list  # 0/1, the reset fired in the last sample
    reset_count: list  # reset episodes (rising edges)
    E_pc: list  # J, total dissipation the PC delivered
    E_undelivered: list  # J, sum of the PC shortfalls the actuator limit caused
    f_out_prev: list  # N, output held over the last interval, per axis
    n: int = 0  # samples taken

    @property
    def n_axes(self) -> int:
        return len(self.f_out_prev)

    def to_dict(self) -> dict:
        """Plain JSON-able values (a copy)."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), list) else v) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict) -> "MultiAxisState":
        kw = {f.name: d[f.name] for f in fields(cls)}
        n_po = len(kw["E_obs"])
        for name in ("D_prev", "quiet_time", "reset_active", "reset_count", "E_pc", "E_undelivered"):
            if len(kw[name]) != n_po:
                raise ValueError(f"state field {name} has {len(kw[name])} entries, E_obs {n_po}")
        for name in ("E_obs", "D_prev", "quiet_time", "E_pc", "E_undelivered", "f_out_prev"):
            kw[name] = [float(x) for x in kw[name]]
        kw["reset_active"] = [int(bool(x)) for x in kw["reset_active"]]
        kw["reset_count"] = [int(x) for x in kw["reset_count"]]
        return cls(**kw)

    def _one_port_state(self, i: int) -> one_port.PassivityState:
        return one_port.PassivityState(
            E_obs=self.E_obs[i], D_prev=self.D_prev[i], f_out_prev=self.f_out_prev[i],
            quiet_time=self.quiet_time[i], reset_active=bool(self.reset_active[i]),
            reset_count=self.reset_count[i], E_pc=self.E_pc[i], E_undelivered=self.E_undelivered[i], n=self.n)


@dataclass(frozen=True)
class MultiAxisOutputs:
    """What one sample produces; tuples have one entry per axis."""

    f_out: tuple  # N, force sent to each axis
    f_pc: tuple  # N, PC force delivered on each axis
    alpha: tuple  # N.s/m, PC damping acting on each axis (summed: the one damping on every axis)
    E_obs_axis: tuple  # J, each axis's PO (per_axis); summed: the one PO on every axis
    E_obs: float  # J, the PO of the sum of the ports (per_axis: the sum of the axis POs)
    E_pc: float  # J, total dissipation delivered by the PC
    reset_count: int  # reset episodes (per_axis: summed over the axes)
    reset_active: bool  # the reset fired in this sample (per_axis: on any axis)
    E_undelivered: float  # J, sum of the PC shortfalls caused by the actuator limits

    def as_fmu_outputs(self, axes=("x", "y", "z")) -> dict:
        """``{FMU output name: value}``: a per-axis field ``f_out`` as ``f_out_x, f_out_y, ...``
        (``E_obs_axis`` as ``E_obs_x, ...``), the others under their own name."""
        keys = _OUTPUT_KEYS.get(axes)
        if keys is None:  # computed once per naming of the axes: a step publishes them
            keys = _OUTPUT_KEYS[axes] = tuple(
                (f.name, None if f.type != "tuple" else
                 tuple(f"{'E_obs' if f.name == 'E_obs_axis' else f.name}_{a}" for a in axes))
                for f in fields(self))
        d = {}
        for name, names in keys:
            value = getattr(self, name)
            if names is None:
                d[name] = value
            else:
                d.update(zip(names, value, strict=True))
        return d


_OUTPUT_KEYS: dict = {}


def _check_axes(n_axes) -> int:
    if isinstance(n_axes, bool) or not isinstance(n_axes, int) or not 1 <= n_axes <= MAX_AXES:
        raise PassivityParameterError("n_axes", n_axes, f"must be a whole number in 1 ... {MAX_AXES}")
    return n_axes


def initial_state(params: MultiAxisParams, n_axes: int = 3) -> MultiAxisState:
    """The state before the first sample: no energy observed, no force held."""
    n_axes = _check_axes(n_axes)
    n_po = n_axes if params.po_mode == PO_PER_AXIS else 1
    zeros = [0.0] * n_po
    return MultiAxisState(E_obs=list(zeros), D_prev=list(zeros), quiet_time=list(zeros), reset_active=[0] * n_po,
                          reset_count=[0] * n_po, E_pc=list(zeros), E_undelivered=list(zeros),
                          f_out_prev=[0.0] * n_axes)


def initial_outputs(state: MultiAxisState) -> MultiAxisOutputs:
    """The outputs before the first sample: no force yet, the sums the state holds."""
    m = state.n_axes
    e_axis = tuple(state.E_obs) if len(state.E_obs) == m else (state.E_obs[0],) * m
    return MultiAxisOutputs(f_out=(0.0,) * m, f_pc=(0.0,) * m, alpha=(0.0,) * m, E_obs_axis=e_axis,
                            E_obs=_sum(state.E_obs), E_pc=_sum(state.E_pc),
                            reset_count=sum(state.reset_count), reset_active=any(state.reset_active),
                            E_undelivered=_sum(state.E_undelivered))


def _sum(values) -> float:
    """Left-to-right sum starting from the first value (one value: itself, bit for bit)."""
    total = values[0]
    for x in values[1:]:
        total = total + x
    return total


def _norm(x) -> float:
    """The Euclidean norm of the components ``x``, scaled by the largest magnitude ``s``:
    ``s * sqrt(sum_i (x_i / s)^2)``, summed left to right (0 when every component is 0). Each
    step is one correctly rounded IEEE operation, so C computes the same double; no square
    overflows or, for the largest component, underflows; and a single non-zero component gives its
    magnitude exactly (``x / s = +-1``), the one-port core's ``abs``."""
    s = 0.0
    for xi in x:
        if abs(xi) > s:
            s = abs(xi)
    if s == 0.0:
        return 0.0
    total = 0.0
    for xi in x:
        r = xi / s
        total = total + r * r
    return s * math.sqrt(total)


def _vector(name: str, values, m: int) -> list:
    try:
        n = len(values)
    except TypeError:
        raise PassivityInputError(name, values, f"is not a sequence of {m} numbers") from None
    if n != m:
        raise PassivityInputError(name, values, f"has {n} components, not one per axis ({m})")
    try:  # the common case, every component a finite number in range, without naming each
        out = [float(x) for x in values]
    except (TypeError, ValueError):
        out = ()
    else:
        for x in out:
            if not abs(x) <= one_port.INPUT_LIMIT:  # also NaN
                break
        else:
            return out
    return [one_port.checked_input(_component(name, i, m), x) for i, x in enumerate(values)]


def _component(name: str, i: int, m: int) -> str:
    """The name of component ``i``: ``v_x``, ``v_y``, ``v_z`` for up to 3 axes (the FMU's
    variables), ``v[i]`` beyond."""
    return f"{name}_{AXIS_NAMES[i]}" if m <= len(AXIS_NAMES) else f"{name}[{i}]"


def multiaxis_step(params: MultiAxisParams, state: MultiAxisState, *, v, f_ve, f_hc=None, dt: float,
                   f_reset_noise=None) -> tuple[MultiAxisState, MultiAxisOutputs]:
    """Advance the M-port PO/PC by one sample.

    Args:
        params: validated :class:`MultiAxisParams`.
        state: the state after the previous sample (its number of axes is M).
        v: device velocity per axis v_i(n) [m/s], M numbers.
        f_ve: virtual environment force per axis [N].
        f_hc: haptic controller force per axis [N]; None: zeros.
        dt: duration of this sample dT [s], > 0.
        f_reset_noise: noise on the force the reset rule tests, per axis [N]; None: zeros.

    Returns:
        ``(new_state, outputs)``; ``state`` is never modified.

    Raises:
        PassivityInputError: an input component is NaN/inf or beyond the one-port core's
            ``INPUT_LIMIT`` (named with its axis), a vector has the wrong length, ``dt`` is not
            positive and finite, or the sample would make a state or output value non-finite.
    """
    m = state.n_axes
    zeros = [0.0] * m
    v = _vector("v", v, m)
    f_ve = _vector("f_ve", f_ve, m)
    f_hc = zeros if f_hc is None else _vector("f_hc", f_hc, m)
    noise = zeros if f_reset_noise is None else _vector("f_reset_noise", f_reset_noise, m)
    dt = one_port.finite_input("dt", dt)
    if dt <= 0.0:
        raise PassivityInputError("dt", dt, "must be > 0 s")
    p1 = params.one_port
    if params.po_mode == PO_PER_AXIS:
        return _per_axis_step(p1, state, v, f_ve, f_hc, noise, dt)
    return _summed_step(p1, state, v, f_ve, f_hc, noise, dt)


def _per_axis_step(p1, state, v, f_ve, f_hc, noise, dt):
    """Each axis is a one-port: the one-port core's step, axis by axis."""
    steps = []
    for i in range(state.n_axes):
        try:
            steps.append(one_port.passivity_step(p1, state._one_port_state(i), v=v[i], f_ve=f_ve[i], f_hc=f_hc[i],
                                                 dt=dt, f_reset_noise=noise[i]))
        except PassivityInputError as err:  # a non-finite result on this axis: name the axis
            raise PassivityInputError(_component(err.name, i, state.n_axes), err.value,
                                      "would result from these inputs", what="result") from None
    states = [s for s, _ in steps]
    outs = [o for _, o in steps]
    new_state = MultiAxisState(
        E_obs=[s.E_obs for s in states], D_prev=[s.D_prev for s in states],
        quiet_time=[s.quiet_time for s in states], reset_active=[int(s.reset_active) for s in states],
        reset_count=[s.reset_count for s in states], E_pc=[s.E_pc for s in states],
        E_undelivered=[s.E_undelivered for s in states], f_out_prev=[s.f_out_prev for s in states],
        n=state.n + 1)
    e_axis = tuple(o.E_obs for o in outs)
    totals = dict(E_obs=_sum(e_axis), E_pc=_sum(new_state.E_pc), E_undelivered=_sum(new_state.E_undelivered))
    one_port.check_finite_results(**totals)
    out = MultiAxisOutputs(f_out=tuple(o.f_out for o in outs), f_pc=tuple(o.f_pc for o in outs),
                           alpha=tuple(o.alpha for o in outs), E_obs_axis=e_axis,
                           reset_count=sum(new_state.reset_count), reset_active=any(new_state.reset_active),
                           **totals)
    return new_state, out


def _summed_step(p1, state, v, f_ve, f_hc, noise, dt):
    """One PO over the sum of the ports, one series PC along the velocity vector."""
    m = state.n_axes
    f2 = [fe + fh for fe, fh in zip(f_ve, f_hc, strict=True)]
    # 3. (tested first: reset_order may apply it before step 2) the reset rule on the force norm
    f_r = f_ve if p1.reset_signal == one_port.RESET_SIGNAL_F_VE else f2
    quiet = _norm([fr + fn for fr, fn in zip(f_r, noise, strict=True)]) < p1.eps
    quiet_time = state.quiet_time[0] + dt if quiet else 0.0
    fire = p1.reset_enabled and quiet and quiet_time >= p1.tau - 0.5 * dt - 1e-12 * max(p1.tau, dt)
    E = state.E_obs[0]
    if fire and p1.reset_order == one_port.RESET_BEFORE_UPDATE:
        E = one_port.reset_energy(p1, E)
    # 2. PO update over the sum of the ports
    if p1.pairing == one_port.PAIRING_PAPER:
        E = E + _sum([vi * fi for vi, fi in zip(v, f2, strict=True)]) * dt + state.D_prev[0]
    else:
        E = E + _sum([fo * vi for fo, vi in zip(state.f_out_prev, v, strict=True)]) * dt
    if fire and p1.reset_order == one_port.RESET_AFTER_UPDATE:
        E = one_port.reset_energy(p1, E)
    reset_count = state.reset_count[0] + (1 if fire and not state.reset_active[0] else 0)

    # 4. PC damping along the velocity vector
    a = 0.0
    speed = _norm(v)
    if p1.pc_enabled and E < 0.0 and speed != 0.0 and speed > p1.v_min:
        den = _sum([dt * vi * vi for vi in v])
        a = -E / den if den >= one_port.DBL_MIN else p1.a_max
        if a < one_port.DBL_MIN:
            a = one_port.DBL_MIN
        if a > p1.a_max:
            a = p1.a_max

    # 5. each axis's actuator limit; credit only for the PC force delivered
    clip, f_max = one_port.clip, p1.f_max
    f_out = [clip(fi + a * vi, f_max) for fi, vi in zip(f2, v, strict=True)]
    f_pc = [fo - clip(fi, f_max) for fo, fi in zip(f_out, f2, strict=True)]
    delivered = _sum([fp * vi for fp, vi in zip(f_pc, v, strict=True)]) * dt
    wanted = _sum([a * vi * vi for vi in v]) * dt
    E_pc = state.E_pc[0] + delivered
    E_undelivered = state.E_undelivered[0] + (wanted - delivered)
    if not all(map(math.isfinite, (E, a, delivered, E_pc, E_undelivered, quiet_time, *f_out, *f_pc))):
        # refused: name the first value that is not finite, in this order
        one_port.check_finite_results(E_obs=E, alpha=a, D_prev=delivered, E_pc=E_pc, E_undelivered=E_undelivered,
                               quiet_time=quiet_time)
        for i in range(m):
            one_port.check_finite_results(**{_component("f_out", i, m): f_out[i], _component("f_pc", i, m): f_pc[i]})
    new_state = MultiAxisState(E_obs=[E], D_prev=[delivered], quiet_time=[quiet_time], reset_active=[int(fire)],
                               reset_count=[reset_count], E_pc=[E_pc], E_undelivered=[E_undelivered],
                               f_out_prev=f_out, n=state.n + 1)
    out = MultiAxisOutputs(f_out=tuple(f_out), f_pc=tuple(f_pc), alpha=(a,) * m, E_obs_axis=(E,) * m, E_obs=E,
                           E_pc=E_pc, reset_count=reset_count, reset_active=fire, E_undelivered=E_undelivered)
    return new_state, out


def run_sequence(params: MultiAxisParams, v, f_ve, f_hc=None, dt: float = 1e-3) -> list[MultiAxisOutputs]:
    """Run the PO/PC over sequences of per-axis samples (``v[n]`` is the M velocities of sample
    n); returns one output per sample."""
    params.validate()
    state = initial_state(params, len(v[0]))
    outs = []
    for n, (vn, fn) in enumerate(zip(v, f_ve, strict=True)):
        state, o = multiaxis_step(params, state, v=vn, f_ve=fn, f_hc=None if f_hc is None else f_hc[n], dt=dt)
        outs.append(o)
    return outs
