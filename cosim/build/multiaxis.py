"""The 3-axis FMUs: ``PassivityController3`` and ``ExcaliburBlocks`` built by the pythonfmu step
(:func:`tdpa.build.fmus.build_pythonfmu`), and ``PassivityController3Native``, the 3-axis
controller in C (``fmu_src/native/multiaxis/model.c``, a line-for-line mirror of
``tdpa_multiaxis_core.py``) on the model-independent native glue, built by
:func:`tdpa.build.native.build_native_model` from one table: the pythonfmu adapter's
``VARIABLES``, the core's ``PARAMETER_SPECS`` and its state's fields; with their readmes
(:func:`tdpa.build.multiaxis_readmes.multiaxis_readme_text`). ``PassivityController3FMI3`` is the
same C model on the FMI 3.0 glue with the ports as arrays of 3. ``ExcaliburBlocksNative`` is the
3-axis plant in C (``fmu_src/native/blocks/blocks.c``, a line-for-line mirror of
``tdpa_excalibur3_core.py``, which includes the one-axis plant's ``model.c`` as that core imports
the one-axis core), built the same way from the ExcaliburBlocks adapter's table (FMI 2.0)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from tdpa.build.common import MULTIAXIS_FMU_NAMES, load_adapter
from tdpa.build.fmus import build_pythonfmu
from tdpa.build.model_structure import initial_dependencies
from tdpa.build.multiaxis_readmes import MULTIAXIS_NATIVE_NAME, multiaxis_readme_text
from tdpa.build.native import build_native_model
from tdpa.build.native_facts import LOG_CATEGORIES, NATIVE_DIR, PLANT_LOG_CATEGORIES, plant_model
from tdpa.build.native_fmi3 import build_native_model3
from tdpa.build.native_model import Field, NativeModel, adapter_facts, structs_text

__all__ = ["MULTIAXIS_NATIVE_NAME", "MULTIAXIS_FMI3_NAME", "BLOCKS_NATIVE_NAME", "multiaxis_native_model",
           "blocks_native_model", "write_multiaxis_readmes",
           "build_multiaxis_native",
           "build_multiaxis_fmus"]

MULTIAXIS_FMI3_NAME = "PassivityController3FMI3"
# the state's fields: the per-PO lists as arrays of one entry per axis (the summed PO uses the
# first), then the held output per axis and the sample count
_STATE_KINDS = {"E_obs": "Real", "D_prev": "Real", "quiet_time": "Real", "reset_active": "Boolean",
                "reset_count": "Integer", "E_pc": "Real", "E_undelivered": "Real", "f_out_prev": "Real"}


def multiaxis_native_model() -> NativeModel:
    """The PassivityController3 as a native model (its adapter's table, its bundled core's specs)."""
    adapter = load_adapter("PassivityController3")
    core = adapter.CORE
    cls = adapter.PassivityController3
    n_axes = len(adapter.AXES)
    state_names = [f.name for f in dataclasses.fields(core.MultiAxisState)]
    if state_names != [*_STATE_KINDS, "n"]:
        raise ValueError(f"MultiAxisState's fields {state_names} are not the native model's {[*_STATE_KINDS, 'n']}")
    kinds = {n: k for n, k, c, *_ in adapter.VARIABLES if c == "output"}
    params = core.MultiAxisParams()
    return NativeModel(
        identifier=MULTIAXIS_NATIVE_NAME, identifier_fmi3=MULTIAXIS_FMI3_NAME, state_magic="TDPAPC3",
        **adapter_facts(cls),
        variables=adapter.VARIABLES, parameters=core.PARAMETER_SPECS,
        state_fields=(*(Field(n, k, n_axes) for n, k in _STATE_KINDS.items()), Field("n", "Int64")),
        output_fields=tuple(Field(n, k) for n, k in kinds.items()),
        source_dir=NATIVE_DIR / "multiaxis", model_files=("model.c", "model.h"),
        output_starts=vars(adapter.initial(params)[1]),
        unchanged="the PO state was left unchanged", nominal_step=0.001,
        step_warning=("is not the 1 ms the defaults assume: each step is one sample with dT = the step, and the "
                      "reset rule counts tau in time"),
        log_categories=LOG_CATEGORIES,
        # FMI 3.0: the ports as arrays of 3 (v, f_ve, ..., f_out, ...; the per-axis POs as E_obs_axis)
        fmi3_array_axes=tuple(adapter.AXES), fmi3_array_names={"E_obs": "E_obs_axis"},
    ).check()


BLOCKS_NATIVE_NAME = "ExcaliburBlocksNative"
# the one-axis plant's state fields, each an array of one entry per axis (the sample count and the
# delay lines apart)
_AXIS_STATE_FIELDS = ("x", "v", "x_meas", "v_meas", "f_applied", "E_actuator", "W_hand", "D_damping", "D_friction")


def blocks_native_model() -> NativeModel:
    """The ExcaliburBlocks plant as a native model (its adapter's table, its bundled core's specs),
    with the one-axis plant's model.c and header and its structs (``excalibur_table.h``) included."""
    adapter = load_adapter("ExcaliburBlocks")
    core = adapter.CORE
    cls = adapter.ExcaliburBlocks
    one_axis = plant_model()
    n_axes = len(adapter.AXES)
    axis_state = [f.name for f in one_axis.state_fields]
    if axis_state != [*_AXIS_STATE_FIELDS, "n", "n_pending", "oldest", "f_pending"]:
        raise ValueError(f"the one-axis plant's state fields {axis_state} are not the 3-axis model's")
    delay_line = one_axis.state_fields[-1].count
    kinds = {n: k for n, k, c, *_ in adapter.VARIABLES if c == "output"}
    rule, h_warn = cls.STEP_WARNING
    plant_dir = one_axis.source_dir
    return NativeModel(
        identifier=BLOCKS_NATIVE_NAME, identifier_fmi3="ExcaliburBlocksFMI3", state_magic="TDPAEBN",
        **adapter_facts(cls),
        variables=adapter.VARIABLES, parameters=core.PARAMETER_SPECS,
        state_fields=(*(Field(n, "Real", n_axes) for n in _AXIS_STATE_FIELDS), Field("n", "Int64"),
                      Field("n_pending", "Integer", n_axes), Field("oldest", "Integer", n_axes),
                      *(Field(f"f_pending_{a}", "Real", delay_line) for a in adapter.AXES)),
        output_fields=tuple(Field(n, k) for n, k in kinds.items()),
        source_dir=NATIVE_DIR / "blocks", model_files=("blocks.c", "blocks.h"),
        included=(("excalibur_model.c", (plant_dir / "model.c").read_bytes()),
                  ("model.h", (plant_dir / "model.h").read_bytes()),
                  ("excalibur_table.h", structs_text(one_axis, "Axis", "excalibur_table.h").encode())),
        output_starts=vars(adapter.initial(core.Excalibur3Params())[1]),
        unchanged="the plant state was left unchanged",
        nominal_step=h_warn, step_warning_above=rule == "above",
        step_warning=(f"is above {h_warn!r} s, where the sampled loop no longer stands for the device's "
                      f"{1.0 / h_warn:g} Hz controller"),
        log_categories=PLANT_LOG_CATEGORIES,
        calculated=initial_dependencies(adapter),
        fixed_step=0.0,
    ).check()


def write_multiaxis_readmes(out_dir: Path | str = "models") -> dict[str, Path]:
    """Write ``out_dir/<name>/readme.md`` of the 3-axis FMUs (only when the text changed)."""
    written = {}
    for name in (*MULTIAXIS_FMU_NAMES, MULTIAXIS_NATIVE_NAME):
        path = Path(out_dir) / name / "readme.md"
        path.parent.mkdir(parents=True, exist_ok=True)
        text = multiaxis_readme_text(name)
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        written[name] = path
    return written


def build_multiaxis_native(out_dir: Path | str = "models", *, force: bool = False, say=print) -> dict[str, Path]:
    """Build ``out_dir/PassivityController3Native.fmu`` (FMI 2.0) and
    ``PassivityController3FMI3.fmu`` (FMI 3.0, the ports as arrays) unless up to date; returns
    ``{name: path}`` of those built (none without a C compiler: ``say`` gets one line)."""
    model = multiaxis_native_model()
    fmi2 = build_native_model(model, out_dir, force=force, say=say)
    if fmi2 is None:
        return {}
    return {MULTIAXIS_NATIVE_NAME: fmi2,
            MULTIAXIS_FMI3_NAME: build_native_model3(model, out_dir, force=force, say=say, say_skipped=False),
            BLOCKS_NATIVE_NAME: build_native_model(blocks_native_model(), out_dir, force=force, say=say,
                                                   say_skipped=False)}


def build_multiaxis_fmus(out_dir: Path | str = "models", *, force: bool = False) -> dict[str, Path]:
    """Build the 3-axis FMUs into ``out_dir`` (when stale or ``force``; the native one needs a C
    compiler, else one line says so) and write their readmes; returns ``{name: path}``."""
    built = build_pythonfmu(out_dir, names=MULTIAXIS_FMU_NAMES, force=force)
    write_multiaxis_readmes(out_dir)
    built.update(build_multiaxis_native(out_dir, force=force))
    return built
