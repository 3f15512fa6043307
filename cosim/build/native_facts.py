"""What the native controller FMU is, as data: its name, compiler flags, parameter ranges and
start values. The native build (:mod:`tdpa.build.native`) and its readme
(:mod:`tdpa.build.readmes`, which the FMU also carries as its documentation) both read them here,
so neither imports the other."""
from __future__ import annotations

import types

from tdpa.build.common import load_adapter
from tdpa.build.model_structure import SMALLEST_POSITIVE
from tdpa.fmu_src import tdpa_passivity_core as pc_core

__all__ = ["NATIVE_NAME", "CFLAGS", "BUILD_DESCRIPTION_OPTIONS", "PARAMETER_RANGES", "controller_adapter", "start_text",
           "start_values"]

NATIVE_NAME = "PassivityControllerNative"
# exact doubles: C99, no fast-math, no FMA contraction; every warning an error; only the FMI
# functions exported; no undefined symbol left (the library needs nothing but libc)
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
          "-fvisibility=hidden", "-Wl,-z,defs")

# what the outputs' bit-exactness depends on, stated in the build description (a tool adds its own
# -fPIC / -shared): ISO C99, and no contraction of a * b + c into a fused multiply-add
BUILD_DESCRIPTION_OPTIONS = ("-std=c99", "-O2", "-ffp-contract=off")


# (min, max) of each parameter, from PassivityParams.validate(); None: no bound. FMI bounds are
# inclusive, so f_max > 0 becomes min = the smallest positive normal double (a subnormal literal
# overflows C++'s std::stod; tdpa.build.model_structure.SMALLEST_POSITIVE).
PARAMETER_RANGES: dict[str, tuple[float | int | None, float | int | None]] = {
    "eps": (0.0, None),
    "tau": (0.0, None),
    "f_max": (SMALLEST_POSITIVE, None),
    "v_min": (0.0, None),
    "a_max": (0.0, None),
    "pairing": (pc_core.PAIRING_PAPER, pc_core.PAIRING_HELD),
    "reset_mode": (pc_core.RESET_ZERO, pc_core.RESET_CREDIT_ONLY),
    "reset_signal": (pc_core.RESET_SIGNAL_F_VE, pc_core.RESET_SIGNAL_F_VE_PLUS_F_HC),
    "reset_order": (pc_core.RESET_AFTER_UPDATE, pc_core.RESET_BEFORE_UPDATE),
}


def controller_adapter() -> types.ModuleType:
    """The pythonfmu controller's adapter module: the native FMU has the same variables."""
    return load_adapter("PassivityController")


def start_text(kind: str, value) -> str:
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Integer":
        return str(int(value))
    return repr(float(value))


def start_values() -> dict[str, object]:
    """Start values: parameters from PassivityParams, outputs from initial_outputs, inputs 0."""
    import dataclasses

    params = pc_core.PassivityParams()
    outs = dataclasses.asdict(pc_core.initial_outputs(pc_core.initial_state()))
    starts = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}
    starts.update(outs)
    return starts
