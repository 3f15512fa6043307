"""The two-port controller in C: ``TwoPortControllerNative.fmu``, built by the native glue.

One table for both controllers: the pythonfmu adapter's ``VARIABLES``, the two-port core's
``PARAMETER_SPECS``, ``TwoPortState`` and ``TwoPortOutputs`` give the generated header and the
model description (:class:`tdpa.build.native_model.NativeModel`); the equations are
``fmu_src/native/twoport/model.c``, a line-for-line mirror of ``tdpa_twoport_core.py``.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from tdpa.build.common import load_adapter
from tdpa.build.native import build_native_model
from tdpa.build.native_facts import LOG_CATEGORIES, NATIVE_DIR
from tdpa.build.native_model import Field, NativeModel, adapter_facts

__all__ = ["TWOPORT_NATIVE_NAME", "twoport_model", "build_twoport_native"]

TWOPORT_NATIVE_NAME = "TwoPortControllerNative"


def _c_fields(cls, wide=()) -> tuple[Field, ...]:
    """A core dataclass's fields as C fields: float Real, bool Boolean, int Integer (Int64 for ``wide``)."""
    kinds = {"float": "Real", "bool": "Boolean", "int": "Integer"}
    return tuple(Field(f.name, "Int64" if f.name in wide else kinds[str(f.type)]) for f in dataclasses.fields(cls))


def twoport_model() -> NativeModel:
    """The TwoPortController as a native model (its adapter's table, its bundled core's specs)."""
    adapter = load_adapter("TwoPortController")
    core = adapter.CORE
    cls = adapter.TwoPortController
    return NativeModel(
        identifier=TWOPORT_NATIVE_NAME, identifier_fmi3="TwoPortControllerFMI3", state_magic="TDPA2PN",
        **adapter_facts(cls),
        variables=adapter.VARIABLES, parameters=core.PARAMETER_SPECS,
        state_fields=_c_fields(core.TwoPortState, wide=("n",)), output_fields=_c_fields(core.TwoPortOutputs),
        source_dir=NATIVE_DIR / "twoport", model_files=("model.c", "model.h"),
        output_starts=dataclasses.asdict(core.initial_outputs(core.initial_state())),
        unchanged="the PO state was left unchanged",
        log_categories=tuple((n, d.replace("a communication step other than 1 ms, once", "none"))
                             for n, d in LOG_CATEGORIES),
    ).check()


def build_twoport_native(out_dir: Path | str = "models", *, force: bool = False, say=print) -> Path | None:
    """Build ``out_dir/TwoPortControllerNative.fmu`` unless up to date (None without a C compiler)."""
    return build_native_model(twoport_model(), out_dir, force=force, say=say)
