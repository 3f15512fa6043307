"""The 3-axis FMUs: ``PassivityController3`` and ``ExcaliburBlocks`` built by the pythonfmu step
(:func:`tdpa.build.fmus.build_pythonfmu`), and ``PassivityController3Native``, the 3-axis
controller in C (``fmu_src/native/multiaxis/model.c``, a line-for-line mirror of
``tdpa_multiaxis_core.py``) on the model-independent native glue, built by
:func:`tdpa.build.native.build_native_model` from one table: the pythonfmu adapter's
``VARIABLES``, the core's ``PARAMETER_SPECS`` and its state's fields; with their readmes
(:func:`tdpa.build.multiaxis_readmes.multiaxis_readme_text`). ``PassivityController3FMI3`` is the
same C model on the FMI 3.0 glue with the ports as arrays of 3."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from tdpa.build.common import MULTIAXIS_FMU_NAMES, load_adapter
from tdpa.build.fmus import build_pythonfmu
from tdpa.build.multiaxis_readmes import MULTIAXIS_NATIVE_NAME, multiaxis_readme_text
from tdpa.build.native import build_native_model
from tdpa.build.native_facts import LOG_CATEGORIES, NATIVE_DIR
from tdpa.build.native_fmi3 import build_native_model3
from tdpa.build.native_model import Field, NativeModel

__all__ = ["MULTIAXIS_NATIVE_NAME", "MULTIAXIS_FMI3_NAME", "multiaxis_native_model", "write_multiaxis_readmes",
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
    exp = cls.default_experiment
    n_axes = len(adapter.AXES)
    state_names = [f.name for f in dataclasses.fields(core.MultiAxisState)]
    if state_names != [*_STATE_KINDS, "n"]:
        raise ValueError(f"MultiAxisState's fields {state_names} are not the native model's {[*_STATE_KINDS, 'n']}")
    kinds = {n: k for n, k, c, *_ in adapter.VARIABLES if c == "output"}
    params = core.MultiAxisParams()
    return NativeModel(
        identifier=MULTIAXIS_NATIVE_NAME, identifier_fmi3=MULTIAXIS_FMI3_NAME, state_magic="TDPAPC3",
        description=cls.description + " (native C99 implementation)", author=cls.author,
        default_experiment=(exp.start_time, exp.stop_time, exp.step_size),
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
            MULTIAXIS_FMI3_NAME: build_native_model3(model, out_dir, force=force, say=say, say_skipped=False)}


def build_multiaxis_fmus(out_dir: Path | str = "models", *, force: bool = False) -> dict[str, Path]:
    """Build the 3-axis FMUs into ``out_dir`` (when stale or ``force``; the native one needs a C
    compiler, else one line says so) and write their readmes; returns ``{name: path}``."""
    built = build_pythonfmu(out_dir, names=MULTIAXIS_FMU_NAMES, force=force)
    write_multiaxis_readmes(out_dir)
    built.update(build_multiaxis_native(out_dir, force=force))
    return built
