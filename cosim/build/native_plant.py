"""The ExcaliburWall plant as a native C model: ``ExcaliburWallNative.fmu``.

Its table for the model-independent glue (:class:`tdpa.build.native_model.NativeModel`): the pythonfmu
adapter's ``VARIABLES``, the core's ``PARAMETER_SPECS``, the fields of its state (the delay line a
fixed array of ``MAX_DELAY_SAMPLES`` commands with its length and ring position) and outputs, the
adapter's default experiment, description and step-size warning; the equations are
``fmu_src/native/plant/model.c``, a line-for-line mirror of ``tdpa_excalibur_core.py``. Built by
:func:`tdpa.build.native.build_native_model`, the same code as the native controller.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from tdpa.build.common import load_adapter
from tdpa.build.native import NATIVE_DIR, build_native_model
from tdpa.build.native_model import Field, NativeModel

__all__ = ["PLANT_NATIVE_NAME", "plant_model", "build_native_plant"]

PLANT_NATIVE_NAME = "ExcaliburWallNative"
PLANT_NATIVE_FMI3_NAME = "ExcaliburWallFMI3"
LOG_CATEGORIES = (
    ("logStatusWarning", "Warnings (fmi2Warning): a communication step above 10 ms, once."),
    ("logStatusDiscard", "Refused steps (fmi2Discard): a non-finite f_cmd or step, a step too long for the RK4 "
                         "sub-steps, or a result that would not be finite."),
    ("logStatusError", "Refused calls (fmi2Error): call sequence, value reference, time, parameters, state."),
)
_STATE_REALS = ("x", "v", "x_meas", "v_meas", "f_applied", "E_actuator", "W_hand", "D_damping", "D_friction")


def plant_model() -> NativeModel:
    """The plant as a native model (the core the adapter bundles, from the source folder)."""
    adapter = load_adapter("ExcaliburWall")
    core = adapter._core
    cls = adapter.ExcaliburWall
    exp = cls.default_experiment
    kinds = {"float": "Real", "bool": "Boolean"}
    p = core.ExcaliburParams()
    rule, h_warn = cls.STEP_WARNING
    return NativeModel(
        identifier=PLANT_NATIVE_NAME, identifier_fmi3=PLANT_NATIVE_FMI3_NAME, state_magic="TDPAEWN",
        description=cls.description + " (native C99 implementation)", author=cls.author,
        default_experiment=(exp.start_time, exp.stop_time, exp.step_size),
        variables=adapter.VARIABLES, parameters=core.PARAMETER_SPECS,
        state_fields=(*(Field(n, "Real") for n in _STATE_REALS), Field("n", "Int64"), Field("n_pending", "Integer"),
                      Field("oldest", "Integer"), Field("f_pending", "Real", core.MAX_DELAY_SAMPLES)),
        output_fields=tuple(Field(f.name, kinds[str(f.type)]) for f in dataclasses.fields(core.PlantOutputs)),
        source_dir=NATIVE_DIR / "plant", model_files=("model.c", "model.h"),
        output_starts=dataclasses.asdict(core.outputs_of(p, core.initial_state(p, adapter.DEFAULT_STEP))),
        unchanged="the plant state was left unchanged",
        # the adapter's warning: once, for a step above 10 ms (tdpa_fmi_glue.CheckedSlave._warn_step_size)
        nominal_step=h_warn, step_warning_above=rule == "above",
        step_warning=(f"is above {h_warn!r} s, where the sampled loop no longer stands for the device's "
                      f"{1.0 / h_warn:g} Hz controller"),
        log_categories=LOG_CATEGORIES,
    ).check()


def build_native_plant(out_dir: Path | str = "models", *, force: bool = False, say=print) -> Path | None:
    """Build ``out_dir/ExcaliburWallNative.fmu`` (unless up to date; its readme:
    :func:`tdpa.build.readmes.write_readmes`); None when there is no C compiler (``say`` gets one
    line)."""
    return build_native_model(plant_model(), out_dir, force=force, say=say)
