"""Build ``ExcaliburWallNative.fmu``: the ExcaliburWall plant as a native C model.

Its table is :func:`tdpa.build.native_facts.plant_model` (the native FMUs as data); the equations
are ``fmu_src/native/plant/model.c``, a line-for-line mirror of ``tdpa_excalibur_core.py``. Built by
:func:`tdpa.build.native.build_native_model`, the same code as the native controller.
"""
from __future__ import annotations

from pathlib import Path

from tdpa.build.native import build_native_model
from tdpa.build.native_facts import PLANT_NATIVE_NAME, plant_model

__all__ = ["PLANT_NATIVE_NAME", "plant_model", "build_native_plant"]


def build_native_plant(out_dir: Path | str = "models", *, force: bool = False, say=print) -> Path | None:
    """Build ``out_dir/ExcaliburWallNative.fmu`` (unless up to date; its readme:
    :func:`tdpa.build.readmes.write_readmes`); None when there is no C compiler (``say`` gets one
    line)."""
    return build_native_model(plant_model(), out_dir, force=force, say=say)
