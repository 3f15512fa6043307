"""A minimal second native model, a gain, for the model-independent FMI glue: its table.

``y = clip(s k 2**exponent u, -y_max, y_max)`` with ``s = -1`` when ``invert``, and the sums a
state must carry (``y_integral = sum y dt``, ``steps``). Built by the same code as the controller
(:func:`tdpa.build.native.build_native_model`) from this table and ``model.c`` next to it;
:func:`gain_step` is the Python reference the tests compare with.
"""
from __future__ import annotations

import math
from pathlib import Path

from tdpa.build.native_model import Field, NativeModel
from tdpa.fmu_src.tdpa_passivity_core import ParamSpec

PARAMETER_SPECS = (
    ParamSpec("k", "1", 2.0, "Real", "Gain", "any finite value"),
    ParamSpec("y_max", "1", 10.0, "Real", "Output limit", "a limit that clips", 0.0, True),
    ParamSpec("exponent", "1", 0, "Integer", "Power of two the gain is scaled by", "exact scaling", -8, False, 8),
    ParamSpec("invert", "1", False, "Boolean", "Negate the gain", "a Boolean parameter"),
)
VARIABLES = (
    ("u", "Real", "input", "1", "Input"),
    ("y", "Real", "output", "1", "Output: the clipped gain times u"),
    ("y_integral", "Real", "output", "1", "Sum of y times the step"),
    ("steps", "Integer", "output", "1", "Steps taken"),
    ("saturated", "Boolean", "output", "1", "The output was clipped in the last step"),
    *((s.name, s.kind, "parameter", s.unit, s.description) for s in PARAMETER_SPECS),
)


def native_model() -> NativeModel:
    return NativeModel(
        identifier="NativeGain", identifier_fmi3="NativeGain3", state_magic="TDPAGAN",
        description="A gain: the model-independent glue's second model", author="tdpa-fmu tests",
        default_experiment=(0.0, 1.0, 0.01), variables=VARIABLES, parameters=PARAMETER_SPECS,
        state_fields=(Field("y_integral", "Real"), Field("steps", "Int64"), Field("saturated", "Boolean")),
        output_fields=(Field("y", "Real"), Field("y_integral", "Real"), Field("steps", "Integer"),
                       Field("saturated", "Boolean")),
        source_dir=Path(__file__).resolve().parent, model_files=("model.c",),
        unchanged="the gain's state was left unchanged",
    ).check()


def validate(values: dict) -> None:
    """The gain's parameters: the table's checks (ParamSpec.check), in table order."""
    for s in PARAMETER_SPECS:
        s.check(values.get(s.name, s.default))


def gain_step(params: dict, state: dict, u: float, dt: float) -> tuple[dict, dict]:
    """One step in Python: ``(state, outputs)``; ValueError as the C model refuses."""
    p = {s.name: s.default for s in PARAMETER_SPECS} | params
    if not math.isfinite(u):
        raise ValueError(f"input u = {u!r} is not a finite number; the gain's state was left unchanged")
    g = math.ldexp(-p["k"] if p["invert"] else p["k"], p["exponent"])
    y = g * u
    saturated = y > p["y_max"] or y < -p["y_max"]
    y = p["y_max"] if y > p["y_max"] else (-p["y_max"] if y < -p["y_max"] else y)
    integral = state["y_integral"] + y * dt
    if not math.isfinite(integral):
        raise ValueError(f"result y_integral = {integral!r} would result from these inputs; the gain's state was "
                         "left unchanged")
    new = {"y_integral": integral, "steps": state["steps"] + 1, "saturated": saturated}
    return new, {"y": y, **new}
