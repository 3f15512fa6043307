"""The passivity oracle: the energy at a PO/PC's port judged from the signals that crossed it.

Pure Python, no FMI; the reference core supplies the reset rule and the PC law the limits are
measured against, nothing else. :func:`judge_port` takes what went
into a controller (``v``, ``f_ve``, ``f_hc``, ``f_reset_noise``, ``dT``; ``x`` with the held
pairing) and the force that came out (``f_out``), computes the port's energy itself and says
whether the controller kept it passive. What the controller reports about itself (``E_obs``,
``f_pc``, ``E_pc``, ``reset_active``, ``reset_count``) is never used to judge the energy; when
given it is checked against the oracle's own numbers.

Sign convention as in :mod:`tdpa.fmu_src.tdpa_passivity_core`: ``f v > 0`` is energy flowing into
the controller's side of the port. ``f2 = f_ve + f_hc`` is the computed force, ``clip`` the
actuator limit ``+-f_max``, and the PC force the port received is ``f_pc = f_out - clip(f2)``.

**The account.** Per sample ``n``, from the signals alone:

- paper pairing: ``A(n) = A(n-1) + v(n) f2(n) dT + f_pc(n-1) v(n-1) dT`` before the PC acts, and
  ``B(n) = A(n) + f_pc(n) v(n) dT`` after it. The port's energy since the last reset is
  ``W(n) = dT sum v(k) f_out(k)``; it differs from ``B(n)`` by ``C(n) = sum (f2 - clip(f2)) v dT``,
  the energy the actuator limit took off the computed force (a PO that observes ``f2``, as the
  paper's does, credits it; the port never saw it).
- held pairing: ``A(n) = W(n) = sum f_out(k-1) (x(k) - x(k-1))`` (``x(k) - x(k-1) = v(k) dT``
  when ``x`` is not given), the port's energy exactly. The force chosen at ``n`` acts over the
  next interval, so ``B(n) = W(n) + f_pc(n) v(n) dT`` is the account once the PC force has
  done its work if the velocity holds.

``A(n)`` is what a correct PO reports as ``E_obs(n)``.

**Resets.** Where a reset falls is decided by the rule applied to the inputs (the reference
core's rule, :func:`reset_schedule`), never by what the controller reports. A reset acts on the
account where the core's acts on the PO: after the computed force's energy and before the PC's
of that sample (``reset_order = 0``), or on the previous sample's account before this sample's
energy (``reset_order = 1``). ``zero`` restarts the account at 0, ``credit_only`` sets it to
``min(A, 0)``: a credit is forgotten, a debt is kept.

**The verdict.** At every sample with the PC on: ``W(n) >= bound(n)`` with
``bound(n) = -(tol(n) + withheld(n)) - max(C(n), 0)`` (paper) or
``-(tol(n) + withheld(n)) - f_pc(n) v(n) dT`` (held). For the held pairing, and for the paper
pairing while ``C >= 0``, this is ``B(n) >= -(tol(n) + withheld(n))``: the PC pays the debt the
account shows, up to what the limits let through. (With ``C < 0`` the limit took generated energy
off the computed force: the port is better off than the PO, and only the port is held to the bound.)

- ``withheld(n) = max(need - allowed, 0)``, the energy the limits withheld from the PC at this
  sample: ``need = max(-A(n), 0)`` and ``allowed`` the energy the reference PC law delivers for
  that debt (damping ``need / (dT v^2)`` capped at ``a_max``, output clipped to ``f_max``; the
  core's own step, :func:`_delivered_for`). A deficit is excused only where the controller paid
  at least that, and it cannot persist: at the next sample where the limits leave room, it must
  be paid. A PC that pays more (over-damps) always passes.
- The PC cannot act at ``|v| <= v_min`` or ``v = 0`` (``allowed = 0``). With the paper pairing a
  sample with ``v = 0`` moves no energy through the port, and it is judged with the previous
  sample's excuse (being at rest excuses nothing new). With the held pairing the PC cannot plan
  a payment without a velocity: the deficit there is excused, and must be paid at the next
  moving sample.
- ``tol(n) = tol_J + rtol * M(n)``, ``M(n)`` the sum of the magnitudes of the energies that
  entered the account since the last reset, plus this sample's ``|v clip(f2) dT|`` and
  ``|f_out v dT|`` (rounding of a variant that sums in another order). The defaults,
  ``1e-12 J`` and ``1e-9``, are far above the rounding of a double-precision controller and far
  below any energy that matters to a haptic device.

Also judged: ``|f_out| <= f_max`` (within ``rtol``); with the PC off, ``f_out = clip(f2)``; and the
reported values, when given: ``f_pc = f_out - clip(f2)`` (within ``rtol`` of the forces),
``E_obs = A(n)`` and ``E_pc = sum f_pc v dT`` (within ``tol``), ``reset_active`` and
``reset_count`` equal to the rule's.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from tdpa.fmu_src import tdpa_passivity_core as core

__all__ = ["PortSignalError", "PortTrace", "PortVerdict", "judge_port", "port_energy", "reset_schedule",
           "TOL_J", "RTOL", "REPORTED"]

TOL_J = 1e-12  # J, absolute tolerance of the energy bound
RTOL = 1e-9  # of the energies through the account (and of the forces, for f_pc and f_out)
REPORTED = ("E_obs", "f_pc", "E_pc", "reset_active", "reset_count")


class PortSignalError(ValueError):
    """A signal given to the oracle is missing, of the wrong length, or not a finite number."""

    def __init__(self, name: str, problem: str):
        self.name = name
        super().__init__(f"signal {name}: {problem}")


@dataclass(frozen=True)
class PortTrace:
    """Per-sample numbers of the oracle (tuples as long as the signals)."""

    port_energy_J: tuple  # W(n): the port's energy since the last reset, from v (or x) and f_out
    bound_J: tuple  # the least W(n) allowed (nan where nothing is judged: PC off)
    po_J: tuple  # A(n): the PO the signals give, what E_obs must be
    account_J: tuple  # B(n): the account after this sample's PC force
    withheld_J: tuple  # energy the limits (f_max, a_max, v_min, v = 0) withheld from the PC
    limit_credit_J: tuple  # C(n): energy the actuator limit took off the computed force (paper)
    f_pc_N: tuple  # f_out - clip(f_ve + f_hc): the PC force the port received
    reset: tuple  # the rule fires at this sample


@dataclass(frozen=True)
class PortVerdict:
    """What :func:`judge_port` found. ``passed`` is False when any sample failed; ``sample``,
    ``port_energy_J`` and ``bound_J`` are then those of the first failing sample (when passed:
    ``None``, and the last sample's values)."""

    passed: bool
    message: str  # one line: the facts judged, or the first failure naming sample, energy, bound
    sample: int | None  # first failing sample
    kind: str | None  # what failed there: energy, f_out, pc_off, E_obs, f_pc, E_pc, reset_active, reset_count
    port_energy_J: float  # W at the failing (or last) sample
    bound_J: float  # the bound there (nan with the PC off)
    samples: int
    judged: int  # samples where the PC was on and the energy bound was judged
    limited: int  # of those, samples where a limit withheld more than tol
    excused: int  # samples where the PC could not act (v = 0 with the held pairing, |v| <= v_min)
    resets: int  # samples at which the rule fires
    trace: PortTrace


def reset_schedule(params: core.PassivityParams, f_ve, f_hc=None, f_reset_noise=None, dt=1e-3) -> list[bool]:
    """Where the reset rule fires, sample by sample, from the inputs the rule tests.

    The reference core's rule itself (``tdpa_passivity_core.passivity_step`` run with ``v = 0``:
    the rule does not look at the velocity or the PO), so the oracle has no copy of it.
    """
    n = len(f_ve)
    f_hc = _series("f_hc", f_hc, n, 0.0)
    noise = _series("f_reset_noise", f_reset_noise, n, 0.0)
    steps = _series("dt", dt, n, None)
    state, fired = core.initial_state(), []
    for k in range(n):
        try:
            state, out = core.passivity_step(params, state, v=0.0, f_ve=f_ve[k], f_hc=f_hc[k], dt=steps[k],
                                             f_reset_noise=noise[k])
        except core.PassivityInputError as err:
            raise PortSignalError(err.name, f"sample {k}: {err}") from None
        fired.append(out.reset_active)
    return fired


def port_energy(v, f_out, dt=1e-3, *, pairing: int = core.PAIRING_PAPER, x=None) -> list[float]:
    """The energy that entered the port up to each sample, no resets: ``dT sum v(k) f_out(k)``
    (paper) or ``sum f_out(k-1) (x(k) - x(k-1))`` (held; ``x(k) - x(k-1) = v(k) dT`` without ``x``)."""
    n = len(v)
    v, f_out = _series("v", v, n, None), _series("f_out", f_out, n, None)
    steps = _series("dt", dt, n, None)
    xs = None if x is None else _series("x", x, n, None)
    total, out = 0.0, []
    for k in range(n):
        if pairing == core.PAIRING_PAPER:
            total += v[k] * f_out[k] * steps[k]
        elif k:
            total += f_out[k - 1] * (xs[k] - xs[k - 1]) if xs is not None else f_out[k - 1] * v[k] * steps[k]
        out.append(total)
    return out


def judge_port(*, v, f_ve, f_out, dt=1e-3, params: core.PassivityParams | None = None, f_hc=None,
               f_reset_noise=None, x=None, reported: Mapping[str, Sequence] | None = None,
               tol_J: float = TOL_J, rtol: float = RTOL) -> PortVerdict:
    """Judge a controller's port from its signals (see the module docstring for the rule).

    Args:
        v: velocity v(n) the controller received [m/s].
        f_ve: virtual environment force f_ve(n) [N].
        f_out: force the controller sent out, f_out(n) [N].
        dt: sample duration dT [s], a number or one per sample.
        params: the controller's parameters (``pc_enabled``, ``eps``, ``tau``, ``f_max``,
            ``a_max``, ``v_min``, ``pairing``, ``reset_enabled``, ``reset_mode``,
            ``reset_signal``, ``reset_order``); default the core's defaults.
        f_hc: haptic controller force f_hc(n) [N], None: 0.
        f_reset_noise: noise added to the force the reset rule tests [N], None: 0.
        x: device position x(n) [m] for the held pairing's exact energy, None: ``x(k) - x(k-1) = v(k) dT``.
        reported: what the controller reported, by name (any of ``REPORTED``), one value per sample.
        tol_J, rtol: the tolerance ``tol(n) = tol_J + rtol * M(n)``.

    Returns:
        a :class:`PortVerdict` naming the first failing sample, its port energy and bound.

    Raises:
        PortSignalError: a signal of the wrong length, not a number, not finite, or ``dt <= 0``.
        tdpa_passivity_core.PassivityParameterError: invalid ``params``.
    """
    p = (params or core.PassivityParams()).validate()
    if not (tol_J >= 0.0 and rtol >= 0.0 and math.isfinite(tol_J) and math.isfinite(rtol)):
        raise PortSignalError("tol_J/rtol", f"tolerances {tol_J!r}, {rtol!r} must be finite and >= 0")
    n = len(v)
    v, f_ve, f_out = (_series(name, s, n, None) for name, s in (("v", v), ("f_ve", f_ve), ("f_out", f_out)))
    f_hc = _series("f_hc", f_hc, n, 0.0)
    noise = _series("f_reset_noise", f_reset_noise, n, 0.0)
    steps = _series("dt", dt, n, None)
    if any(h <= 0.0 for h in steps):
        raise PortSignalError("dt", f"must be > 0 s, got {min(steps)!r}")
    xs = None if x is None else _series("x", x, n, None)
    rep = {}
    for name, values in (reported or {}).items():
        if name not in REPORTED:
            raise PortSignalError(name, f"is not a reported value the oracle checks ({', '.join(REPORTED)})")
        if len(values) != n:
            raise PortSignalError(name, f"has {len(values)} samples, v has {n}")
        rep[name] = values
    fires = reset_schedule(p, f_ve, f_hc, noise, steps)
    paper, before = p.pairing == core.PAIRING_PAPER, p.reset_order == core.RESET_BEFORE_UPDATE
    # the reference PC law asked for a given debt, with this configuration's limits
    pc_law = dataclasses.replace(p, pairing=core.PAIRING_HELD, reset_enabled=False)

    A = D = C = M = 0.0  # PO, last PC energy, limit credit, magnitudes, all since the last reset
    f_out_prev = 0.0
    e_pc_total = m_pc_total = 0.0  # E_pc: all the PC delivered, never reset
    withheld_prev = 0.0
    count, was_active = 0, False
    rows = {k: [] for k in PortTrace.__dataclass_fields__}
    judged = limited = excused = 0
    first = None  # (sample, kind, message, W, bound)

    def reset(A, C, M):
        if p.reset_mode == core.RESET_ZERO or A >= 0.0:
            return 0.0, 0.0, 0.0
        return A, C, M  # credit_only keeps a debt with what it came from

    for k in range(n):
        vk, h, fo = v[k], steps[k], f_out[k]
        f2 = f_ve[k] + f_hc[k]
        f2c = _clip(f2, p.f_max)
        f_pc = fo - f2c
        fire = fires[k]
        if fire and before:
            A, C, M = reset(A, C, M)
        if paper:  # the same floating-point expressions as the core, so a correct PO matches exactly
            A = A + vk * f2 * h + D
            C += (f2 - f2c) * vk * h
            M += abs(vk * f2 * h) + abs(D)
        else:
            e = f_out_prev * (xs[k] - xs[k - 1]) if (xs is not None and k) else f_out_prev * vk * h
            A = A + e
            M += abs(e)
        if fire and not before:
            A, C, M = reset(A, C, M)
        D = f_pc * vk * h
        B = A + D
        W = B - C if paper else A
        e_pc_total += D
        m_pc_total += abs(D)
        if fire and not was_active:
            count += 1
        was_active = fire
        tol = tol_J + rtol * (M + abs(vk * f2c * h) + abs(fo * vk * h))

        can_act = p.pc_enabled and vk != 0.0 and abs(vk) > p.v_min
        need = max(-A, 0.0)
        try:
            allowed = _delivered_for(pc_law, need, vk, f_ve[k], f_hc[k], h) if (can_act and need > 0.0) else 0.0
        except core.PassivityInputError as err:  # beyond what a double-precision PC can evaluate
            raise PortSignalError(err.name, f"sample {k}: the PC a debt of {need!r} J asks for: {err}") from None
        withheld = max(need - allowed, 0.0)
        at_rest = paper and vk == 0.0
        if p.pc_enabled and at_rest:
            withheld = min(withheld, withheld_prev)  # no energy moves at rest: nothing new is excused
        excused_here = p.pc_enabled and not can_act and not at_rest
        excused += excused_here
        withheld_prev = withheld
        credit = max(C, 0.0)
        bound = (-(tol + withheld) - (credit if paper else D)) if p.pc_enabled else math.nan

        failure = None
        if abs(fo) > p.f_max * (1.0 + rtol):
            failure = ("f_out", f"f_out = {fo!r} N is beyond the actuator limit f_max = {p.f_max!r} N")
        elif p.pc_enabled:
            judged += not excused_here
            limited += withheld > tol and not excused_here
            if W < bound:
                failure = ("energy", _energy_message(W, bound, tol, withheld, credit if paper else 0.0, D, paper))
        elif abs(f_pc) > rtol * (abs(fo) + abs(f2c)):
            failure = ("pc_off", f"with the PC off f_out = {fo!r} N, not clip(f_ve + f_hc) = {f2c!r} N")
        if failure is None and rep:
            failure = _reported_mismatch(rep, k, A=A, f_pc=f_pc, e_pc=e_pc_total, fire=fire, count=count,
                                         tol=tol, tol_pc=tol_J + rtol * m_pc_total,
                                         tol_f=rtol * (abs(fo) + abs(f2c)))
        if failure is not None and first is None:
            text = failure[1]
            if failure[0] != "energy":
                text += f" (port energy since the last reset {W!r} J, its bound {bound!r} J)"
            first = (k, failure[0], text, W, bound)
        for key, value in (("port_energy_J", W), ("bound_J", bound), ("po_J", A), ("account_J", B),
                           ("withheld_J", withheld), ("limit_credit_J", C), ("f_pc_N", f_pc), ("reset", fire)):
            rows[key].append(value)
        f_out_prev = fo

    trace = PortTrace(**{k: tuple(vals) for k, vals in rows.items()})
    resets = sum(fires)
    if first is not None:
        k, kind, text, W, bound = first
        return PortVerdict(False, f"sample {k}: {text}", k, kind, W, bound, n, judged, limited, excused, resets,
                           trace)
    last_w = trace.port_energy_J[-1] if n else 0.0
    last_b = trace.bound_J[-1] if n else math.nan
    what = (f"{judged} samples judged: the port's energy since the last reset never below its bound "
            f"(-(tol + withheld){' - C' if paper else ' - f_pc v dT'}); {limited} limited by f_max/a_max, "
            f"{excused} where the PC could not act, {resets} reset samples"
            if p.pc_enabled else f"{n} samples with the PC off: f_out = clip(f_ve + f_hc)")
    return PortVerdict(True, what, None, None, last_w, last_b, n, judged, limited, excused, resets, trace)


def _delivered_for(law: core.PassivityParams, need: float, v: float, f_ve: float, f_hc: float, dt: float) -> float:
    """The energy the reference PC delivers at this sample when the PO shows a debt ``need``:
    its damping ``a = need / (dT v^2)`` capped at ``a_max``, through the actuator limit ``f_max``
    (the core itself, from a state whose PO is ``-need`` and which adds no energy this sample)."""
    state = core.PassivityState(E_obs=-need, f_out_prev=0.0)
    _, out = core.passivity_step(law, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt)
    return out.f_pc * v * dt


def _energy_message(W, bound, tol, withheld, C, D, paper) -> str:
    parts = [f"tol {tol:.3g} J"]
    if withheld:
        parts.append(f"withheld by the limits {withheld!r} J")
    if paper and C:
        parts.append(f"taken off the computed force by f_max while the port absorbed {C!r} J")
    if not paper and D:
        parts.append(f"this sample's PC force will dissipate {D!r} J")
    return (f"port energy since the last reset {W!r} J is below the bound {bound!r} J "
            f"({', '.join(parts)})")


def _reported_mismatch(rep, k, *, A, f_pc, e_pc, fire, count, tol, tol_pc, tol_f):
    """``(kind, message)`` for the first reported value that disagrees with the oracle at sample
    ``k``, or None."""
    checks = (("E_obs", A, tol, "J", "the PO the port's signals give"),
              ("f_pc", f_pc, tol_f, "N", "f_out - clip(f_ve + f_hc)"),
              ("E_pc", e_pc, tol_pc, "J", "the sum of f_pc v dT delivered"))
    for name, want, within, unit, what in checks:
        if name in rep:
            got = float(rep[name][k])
            if not abs(got - want) <= within:
                return (name, f"reported {name} = {got!r} {unit}, but {what} is {want!r} {unit} "
                              f"(allowed difference {within:.3g} {unit})")
    if "reset_active" in rep and bool(rep["reset_active"][k]) != fire:
        return ("reset_active", f"reported reset_active = {bool(rep['reset_active'][k])}, but the reset rule "
                                f"applied to the inputs {'fires' if fire else 'does not fire'}")
    if "reset_count" in rep and int(rep["reset_count"][k]) != count:
        return ("reset_count", f"reported reset_count = {int(rep['reset_count'][k])}, but the reset rule "
                               f"applied to the inputs has fired {count} times")
    return None


def _clip(x: float, limit: float) -> float:
    """The actuator limit, as the core applies it."""
    return limit if x > limit else (-limit if x < -limit else x)


def _series(name: str, values, n: int, default) -> list[float]:
    """``values`` as n finite floats: a number is repeated, None gives ``default`` (if any)."""
    if values is None:
        if default is None:
            raise PortSignalError(name, "is required")
        return [default] * n
    if isinstance(values, (int, float)) and not isinstance(values, bool):
        values = [values] * n
    if len(values) != n:
        raise PortSignalError(name, f"has {len(values)} samples, v has {n}")
    out = []
    for k, value in enumerate(values):
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise PortSignalError(name, f"sample {k} is {value!r}, not a number") from None
        if not math.isfinite(x):
            raise PortSignalError(name, f"sample {k} is {x!r}, not a finite number")
        out.append(x)
    return out
