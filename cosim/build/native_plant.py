"""Build ``ExcaliburWallNative.fmu`` (FMI 2.0) and ``ExcaliburWallFMI3.fmu`` (FMI 3.0): the
ExcaliburWall plant as a native C model.

Its table is :func:`tdpa.build.native_facts.plant_model` (the native FMUs as data); the equations
are ``fmu_src/native/plant/model.c``, a line-for-line mirror of ``tdpa_excalibur_core.py``. Built by
:func:`tdpa.build.native.build_native_model` and :func:`tdpa.build.native_fmi3.build_native_model3`,
the same code as the native controller's. The plant has no fixed internal step (RK4 over whatever
step it is given), so its FMI 3.0 FMU takes any communication step as one step, as in FMI 2.0.
"""
from __future__ import annotations

from pathlib import Path

from tdpa.build.native import build_native_model
from tdpa.build.native_facts import PLANT_NATIVE_FMI3_NAME, PLANT_NATIVE_NAME, plant_model
from tdpa.build.native_fmi3 import build_native_model3, build_native_pair

__all__ = ["PLANT_NATIVE_NAME", "PLANT_NATIVE_FMI3_NAME", "plant_model", "build_native_plant",
           "build_native_plant3", "build_native_plants"]


def build_native_plant(out_dir: Path | str = "models", *, force: bool = False, say=print,
                       say_skipped: bool = True) -> Path | None:
    """Build ``out_dir/ExcaliburWallNative.fmu`` (unless up to date; its readme:
    :func:`tdpa.build.readmes.write_readmes`); None when there is no C compiler (``say`` gets one
    line)."""
    return build_native_model(plant_model(), out_dir, force=force, say=say, say_skipped=say_skipped)


def build_native_plant3(out_dir: Path | str = "models", *, force: bool = False, say=print,
                        say_skipped: bool = True) -> Path | None:
    """Build ``out_dir/ExcaliburWallFMI3.fmu`` (FMI 3.0, unless up to date); None without a C compiler."""
    return build_native_model3(plant_model(), out_dir, force=force, say=say, say_skipped=say_skipped)


def build_native_plants(out_dir: Path | str = "models", *, force: bool = False, say=print) -> list[Path]:
    """Build both native plant FMUs (FMI 2.0 and 3.0): :func:`tdpa.build.native_fmi3.build_native_pair`."""
    return build_native_pair(plant_model(), out_dir, force=force, say=say)
