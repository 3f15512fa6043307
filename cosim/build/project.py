"""Build everything ``tdpa build`` writes: the pythonfmu FMUs, their readmes, the native FMU, the
SSP package and the FMI 3 container of the closed loop."""
from __future__ import annotations

from pathlib import Path

from tdpa.build import container, ssp
from tdpa.build.common import FMU_NAMES, check_name
from tdpa.build.fmus import build_pythonfmu, fmu_paths
from tdpa.build.native import NATIVE_NAME
from tdpa.build.native_fmi3 import build_native_controllers
from tdpa.build.native_plant import PLANT_NATIVE_NAME, build_native_plants
from tdpa.build.readmes import write_readmes

__all__ = ["build_fmus", "build_loop_packages"]


def build_fmus(out_dir: Path | str = "models", *, names=None, force: bool = False) -> dict[str, Path]:
    """Build the FMUs (all, or ``names``) into ``out_dir``; returns ``{name: path}``.

    An FMU whose stored source hash matches is kept unless ``force``. The readmes in
    ``out_dir/<name>/readme.md`` are (re)written as well. When both FMUs are built, the closed
    loop is also packed as ``out_dir/HapticLoop.ssp`` (:func:`tdpa.build.ssp.write_ssp`) and
    ``out_dir/HapticLoop.fmu`` (:func:`tdpa.build.container.build_container`), each rewritten only
    when missing, built from other FMU files, or ``force``. With the controller, the native C
    controller is built too, as FMI 2.0 and 3.0; with the plant, the native C plant, as FMI 2.0
    and 3.0 (no C compiler: one line says so and they are skipped).
    """
    out_dir = Path(out_dir)
    names = FMU_NAMES if names is None else tuple(names)
    for name in names:
        check_name(name)
    build_pythonfmu(out_dir, names=names, force=force)
    write_readmes(out_dir, names=names)
    if set(FMU_NAMES) <= set(names):
        build_loop_packages(out_dir, force=force)
    if "PassivityController" in names:
        write_readmes(out_dir, names=(NATIVE_NAME,))
        build_native_controllers(out_dir, force=force)  # FMI 2.0 and 3.0; one line names the platforms skipped
    if "ExcaliburWall" in names:  # and the native C plant, FMI 2.0 and 3.0
        write_readmes(out_dir, names=(PLANT_NATIVE_NAME,))
        build_native_plants(out_dir, force=force)
    paths = fmu_paths(out_dir)
    return {name: paths[name] for name in names}


def build_loop_packages(out_dir: Path | str = "models", *, force: bool = False) -> dict[str, Path]:
    """Write ``HapticLoop.ssp`` and ``HapticLoop.fmu`` from the FMUs in ``out_dir`` (when stale
    or ``force``); returns ``{file name: path}``."""
    out_dir = Path(out_dir)
    ssp_path, container_path = out_dir / ssp.SSP_NAME, out_dir / container.CONTAINER_NAME
    if force or ssp.is_stale(ssp_path, models_dir=out_dir):
        ssp.write_ssp(ssp_path, models_dir=out_dir)
    if force or container.is_stale(container_path, models_dir=out_dir):
        container.build_container(container_path, models_dir=out_dir)
    return {ssp.SSP_NAME: ssp_path, container.CONTAINER_NAME: container_path}
