"""What the kit feeds a controller FMU: configurations, input sequences, and the reference core's
answers to them.

The expected outputs always come from ``tdpa.fmu_src.tdpa_passivity_core``, the module the
project's FMUs are built from; nothing here restates its equations.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from tdpa.fmu_src import tdpa_passivity_core as core

__all__ = [
    "INPUTS",
    "OUTPUTS",
    "PARAMETERS",
    "REQUIRED",
    "INTERFACE",
    "GROUPS",
    "OPT_IN_GROUPS",
    "Config",
    "CONFIGS",
    "Sample",
    "Sequence",
    "random_sequence",
    "boundary_samples",
    "thresholds",
    "scenario_sequences",
    "core_run",
]

INPUTS = ("v", "f_ve", "f_hc", "f_reset_noise")
OUTPUTS = tuple(f.name for f in dataclasses.fields(core.PassivityOutputs))
PARAMETERS = tuple(f.name for f in dataclasses.fields(core.PassivityParams))
# the port: without these the kit cannot say anything about the algorithm (the passivity check
# needs nothing more; E_obs and the other outputs are compared where the FMU has them)
REQUIRED = ("v", "f_ve", "f_out")

_UNITS = {"v": "m/s", "f_ve": "N", "f_hc": "N", "f_reset_noise": "N", "f_out": "N", "E_obs": "J",
          "alpha": "N.s/m", "f_pc": "N", "E_pc": "J", "E_undelivered": "J", "eps": "N", "tau": "s",
          "f_max": "N", "v_min": "m/s", "a_max": "N.s/m"}


def _kind(value) -> str:
    return "Boolean" if isinstance(value, bool) else ("Integer" if isinstance(value, int) else "Real")


def _interface() -> dict:
    """kit name -> (causality, type, unit or None); types of parameters and outputs from the core."""
    table = {name: ("input", "Real", _UNITS[name]) for name in INPUTS}
    probe = core.initial_outputs(core.initial_state())
    for name in OUTPUTS:
        kind = _kind(getattr(probe, name))
        table[name] = ("output", kind, _UNITS.get(name) if kind == "Real" else None)
    defaults = core.PassivityParams()
    for name in PARAMETERS:
        kind = _kind(getattr(defaults, name))
        table[name] = ("parameter", kind, _UNITS.get(name) if kind == "Real" else None)
    return table


INTERFACE = _interface()

# a configuration group is tested when the FMU has its variables (or when asked for by name)
GROUPS = {
    "base": (),
    "pc": ("pc_enabled",),
    "reset": ("reset_enabled", "eps", "tau"),
    "pairing": ("pairing",),
    "reset_mode": ("reset_mode", "reset_enabled"),
    "reset_signal": ("reset_signal", "reset_enabled", "f_hc"),
    "reset_order": ("reset_order", "reset_enabled"),
    "noise": ("f_reset_noise", "reset_enabled"),
    "clip": ("f_max",),
    "v_min": ("v_min",),
    "a_max": ("a_max",),
    # opt-in: the FMU refuses an fmi2DoStep whose currentCommunicationPoint is not its own time
    "time": (),
}
OPT_IN_GROUPS = ("time",)


@dataclass(frozen=True)
class Config:
    """One parameter configuration: overrides over the core's defaults."""

    name: str
    groups: tuple[str, ...]
    overrides: dict = field(default_factory=dict)
    noise: bool = False  # drive f_reset_noise

    def params(self) -> core.PassivityParams:
        return core.PassivityParams(**self.overrides).validate()

    def describe(self) -> str:
        parts = [f"{k}={v}" for k, v in self.overrides.items()] + (["f_reset_noise driven"] if self.noise else [])
        return f"{self.name} ({', '.join(parts) or 'core defaults'})"


_R = {"reset_enabled": True}
CONFIGS: tuple[Config, ...] = (
    Config("defaults", ("base",)),
    Config("pc_off", ("pc",), {"pc_enabled": False}),
    Config("reset", ("reset",), {**_R, "eps": 0.2, "tau": 0.01}),
    Config("reset_eps0.5_tau5ms", ("reset",), {**_R, "eps": 0.5, "tau": 0.005}),
    Config("reset_eps2_tau1ms", ("reset",), {**_R, "eps": 2.0, "tau": 0.001}),
    Config("reset_eps0.05_tau20ms", ("reset",), {**_R, "eps": 0.05, "tau": 0.02}),
    Config("reset_tau0", ("reset",), {**_R, "eps": 0.3, "tau": 0.0}),
    Config("pc_off_reset", ("pc", "reset"), {"pc_enabled": False, **_R, "eps": 0.2, "tau": 0.01}),
    Config("held", ("pairing",), {"pairing": core.PAIRING_HELD}),
    Config("held_reset", ("pairing", "reset"), {"pairing": core.PAIRING_HELD, **_R, "eps": 0.5, "tau": 0.005}),
    Config("credit_only", ("reset_mode", "reset"), {**_R, "reset_mode": core.RESET_CREDIT_ONLY}),
    Config("held_credit_only", ("pairing", "reset_mode", "reset"),
           {"pairing": core.PAIRING_HELD, **_R, "reset_mode": core.RESET_CREDIT_ONLY, "tau": 0.005}),
    Config("reset_signal_f_ve_plus_f_hc", ("reset_signal", "reset"),
           {**_R, "reset_signal": core.RESET_SIGNAL_F_VE_PLUS_F_HC}),
    Config("reset_before_update", ("reset_order", "reset"), {**_R, "reset_order": core.RESET_BEFORE_UPDATE}),
    Config("reset_noise", ("noise", "reset"), {**_R, "eps": 0.5}, noise=True),
    Config("clip_f_max20", ("clip",), {"f_max": 20.0}),
    Config("clip_reset", ("clip", "reset"), {"f_max": 40.0, **_R, "eps": 0.2, "tau": 0.01}),
    Config("v_min", ("v_min",), {"v_min": 0.01}),
    Config("a_max", ("a_max",), {"a_max": 500.0}),
)


@dataclass(frozen=True)
class Sample:
    v: float
    f_ve: float
    f_hc: float
    f_reset_noise: float
    dt: float

    def inputs(self) -> dict:
        return {"v": self.v, "f_ve": self.f_ve, "f_hc": self.f_hc, "f_reset_noise": self.f_reset_noise}


@dataclass(frozen=True)
class Sequence:
    name: str
    samples: tuple[Sample, ...]


def random_sequence(seed: int, n: int, *, eps: float, dt: float = 1e-3, with_hc: bool = True,
                    noise: bool = False, v_nonzero: bool = False, v_min: float = 0.0, f_max: float = 200.0,
                    tau: float = 0.01) -> Sequence:
    """Seeded samples in alternating quiet and contact blocks, beginning (for ``n`` at least
    twice their number) with the :func:`boundary_samples` of ``eps``, ``v_min``, ``f_max``,
    ``tau`` (a configuration's own: ``**thresholds(params)``). At the beginning the PO is 0, so
    each of their debt samples leaves a debt for the next sample to meet a threshold with; after
    the random part the PO may hold more energy than a debt sample takes.

    Quiet blocks (|f_ve| < eps, the reset rule's ground) hold now and then a sample with |f_ve|
    exactly eps and no other force, so ``<`` and ``<=`` give different resets; half of them have
    no f_hc, so the f_ve + f_hc reading can reset too. Contact blocks have forces beyond 200 N
    now and then (clipping) and, unless ``v_nonzero``, some samples with v = 0.
    """
    rng = np.random.default_rng(seed)
    out: list[Sample] = []
    quiet = bool(rng.integers(2))
    while len(out) < n:
        hc_block = with_hc and (not quiet or rng.random() < 0.5)
        for _ in range(int(rng.integers(3, 30))):
            v = float(rng.normal(0.0, 0.2))
            if v_nonzero:
                v = math.copysign(max(abs(v), 1e-3), v)
            elif rng.random() < 0.05:
                v = 0.0
            f_hc = -math.copysign(1.0, v) if (hc_block and v != 0.0 and rng.random() < 0.7) else 0.0
            f_noise = float(rng.uniform(-0.5, 0.5) * eps) if noise else 0.0
            if quiet:
                if rng.random() < 0.15:  # the boundary of the rule, with nothing else added
                    f_ve, f_hc, f_noise = float(math.copysign(eps, rng.normal())), 0.0, 0.0
                else:
                    f_ve = float(rng.uniform(-0.9, 0.9) * eps)
            else:
                f_ve = float(abs(rng.normal(0.0, 90.0)))
            out.append(Sample(v, f_ve, f_hc, f_noise, dt))
        quiet = not quiet
    out = out[:n]
    edge = boundary_samples(eps=eps, v_min=v_min, f_max=f_max, tau=tau, dt=dt, v_nonzero=v_nonzero,
                            with_hc=with_hc)
    if n >= 2 * len(edge):
        out[:len(edge)] = edge
    return Sequence(f"random(seed={seed}, n={n}, dT={dt:g} s)", tuple(out))


def thresholds(params: core.PassivityParams) -> dict:
    """The thresholds of ``params`` that :func:`boundary_samples` puts every comparison at:
    ``eps``, ``v_min``, ``f_max``, ``tau``, as keyword arguments of :func:`random_sequence`."""
    return {"eps": params.eps, "v_min": params.v_min, "f_max": params.f_max, "tau": params.tau}


def boundary_samples(*, eps: float, v_min: float = 0.0, f_max: float = 200.0, tau: float = 0.01,
                     dt: float = 1e-3, v_nonzero: bool = False, with_hc: bool = True) -> list[Sample]:
    """Samples that put every comparison of the controller at its threshold and one ulp either
    side: |f_ve| (and f_ve + f_hc) at eps; runs of round(tau/dT) - 1, round(tau/dT) and one more
    quiet samples with no force, so the PO is exactly 0 after a reset; |v| at v_min, and v = +-1,
    each right after a sample that leaves a debt; f_ve at +-f_max with a debt to pay. With
    ``v_nonzero`` no velocity is 0 or so small that dT v^2 underflows (where no PC can pay)."""
    def up(x):
        return math.nextafter(x, math.inf)

    def down(x):
        return math.nextafter(x, -math.inf)

    # v f2 dT = -0.075 J (at f_max >= 200 N): energy generated; the PC pays it in this sample (its
    # force, 0.75 f_max the other way, within the limit), so the next sample's PO is that sample's
    # own v f2 dT (paper pairing), negative in the samples that follow a debt
    debt = Sample(0.5, -0.75 * min(f_max, 200.0), 0.0, 0.0, dt)
    loud = Sample(0.1, 50.0, 0.0, 0.0, dt)
    out = [Sample(0.05, f, 0.0, 0.0, dt) for f in (eps, down(eps), up(eps), -eps, up(-eps), down(-eps))]
    if with_hc:
        out.append(Sample(0.05, 0.5 * eps, 0.5 * eps, 0.0, dt))  # f_ve + f_hc = eps exactly
    n_quiet = max(1, round(tau / dt))
    for length in (n_quiet - 1, n_quiet, n_quiet + 1):
        out += [loud] + [Sample(0.1, 0.0, 0.0, 0.0, dt)] * length
    velocities = [v_min, up(v_min), down(v_min), 1.0]
    for v in velocities + [-x for x in velocities]:
        if v_nonzero and abs(v) < 1e-150:  # no v = 0, nor a v whose dT v^2 underflows
            continue
        push = -math.copysign(2.0, v)  # opposes v: generates energy in this very sample
        out += [debt, Sample(v, 0.0, push, 0.0, dt) if with_hc else Sample(v, push, 0.0, 0.0, dt)]
    for f in (f_max, up(f_max), down(f_max)):
        for sign in (1.0, -1.0):
            out += [debt, Sample(sign * 0.1, sign * f, 0.0, 0.0, dt), Sample(-sign * 0.1, sign * f, 0.0, 0.0, dt)]
    return out


@lru_cache(maxsize=None)
def scenario_sequences(stop_time_s: float = 0.8) -> tuple[Sequence, ...]:
    """v, f_ve, f_hc the controller saw in the paper's closed loops fig5, fig4 and fig6 (in this
    order), run on the cores alone (``tdpa.build.reference.run_reference``, no FMI), over their first
    ``stop_time_s``."""
    from tdpa.build.reference import run_reference
    from tdpa.scenarios import get_scenario

    seqs = []
    for name in ("fig5", "fig4", "fig6"):
        sc = get_scenario(name)
        rec = run_reference(sc.start_values, stop_time=stop_time_s, step_size=sc.step_size_s)
        # row k+1 holds the plant outputs the controller sampled in step k
        samples = tuple(Sample(float(r["plant.v"]), float(r["plant.f_ve"]), float(r["plant.f_hc"]), 0.0,
                               sc.step_size_s) for r in rec[1:])
        seqs.append(Sequence(f"{name} closed loop (reference run, first {stop_time_s:g} s)", samples))
    return tuple(seqs)


def core_run(params: core.PassivityParams, samples, state=None, fixed_step: float | None = None) -> list:
    """The reference core over ``samples``: a list of output dicts, or, at a sample the core
    refuses, the :class:`core.PassivityInputError` in its place (and the state kept).

    ``fixed_step``: the FMU's FMI 3 ``fixedInternalStepSize``. A sample of ``dt`` = n fixed
    steps is then n core samples of the fixed step with the inputs held (all refused if one is),
    the outputs those after the last: what such an FMU computes for a communication step."""
    state = core.initial_state() if state is None else state
    outs = []
    for s in samples:
        n, dt = (1, s.dt) if fixed_step is None else (max(1, round(s.dt / fixed_step)), fixed_step)
        try:
            new = state
            for _ in range(n):
                new, o = core.passivity_step(params, new, v=s.v, f_ve=s.f_ve, f_hc=s.f_hc, dt=dt,
                                             f_reset_noise=s.f_reset_noise)
        except core.PassivityInputError as err:
            outs.append(err)
            continue
        state = new
        outs.append(dict(vars(o)))  # the outputs are scalars: asdict's deep copy costs a third of a check
    return outs
