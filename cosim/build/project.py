"""Build everything ``tdpa build`` writes: the pythonfmu FMUs, their readmes, the native FMU, the
SSP package and the FMI 3 container of the closed loop."""
from __future__ import annotations

import concurrent.futures
from pathlib import Path

from tdpa.build import container, ssp
from tdpa.build.common import FMU_NAMES, check_name
from tdpa.build.fmus import build_pythonfmu, fmu_paths
from tdpa.build.native import NATIVE_NAME, build_native
from tdpa.build.native_facts import NATIVE_FMI3_NAME, PLANT_NATIVE_FMI3_NAME
from tdpa.build.native_fmi3 import build_native3, build_native_controllers
from tdpa.build.native_plant import PLANT_NATIVE_NAME, build_native_plant, build_native_plant3, build_native_plants
from tdpa.build.readmes import write_readmes

__all__ = ["build_fmus", "build_loop_fmus", "build_loop_packages"]

# the C FMUs a closed loop can use: file -> (builder, the readme folder it shares)
_NATIVE_BUILDERS = {
    f"{NATIVE_NAME}.fmu": (build_native, NATIVE_NAME),
    f"{NATIVE_FMI3_NAME}.fmu": (build_native3, NATIVE_NAME),
    f"{PLANT_NATIVE_NAME}.fmu": (build_native_plant, PLANT_NATIVE_NAME),
    f"{PLANT_NATIVE_FMI3_NAME}.fmu": (build_native_plant3, PLANT_NATIVE_NAME),
}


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


def build_loop_fmus(out_dir: Path | str, files, *, force: bool = False) -> dict[str, Path | None]:
    """Build only the FMU ``files`` a closed loop uses (e.g. the values of
    :func:`tdpa.loop.fmu_files`), each unless up to date, with their readmes: what ``tdpa run``,
    ``sweep`` and ``paper`` need, without the rest of ``tdpa build``. The C FMUs compile side by
    side. Returns ``{file: path}``; a C FMU's path is None when there is no C compiler.

    Raises:
        ValueError: a file that is no loop FMU of this project.
    """
    out_dir = Path(out_dir)
    files = tuple(dict.fromkeys(files))
    python_names = [f[:-4] for f in files if f[:-4] in FMU_NAMES]
    unknown = [f for f in files if f[:-4] not in FMU_NAMES and f not in _NATIVE_BUILDERS]
    if unknown:
        raise ValueError(f"no loop FMU named {unknown[0]!r}; known: "
                         f"{', '.join([f'{n}.fmu' for n in FMU_NAMES] + list(_NATIVE_BUILDERS))}")
    built: dict[str, Path | None] = {}
    if python_names:
        build_pythonfmu(out_dir, names=python_names, force=force)
        write_readmes(out_dir, names=python_names)
        paths = fmu_paths(out_dir)
        built.update({f"{n}.fmu": paths[n] for n in python_names})
    natives = [f for f in files if f in _NATIVE_BUILDERS]
    if natives:
        write_readmes(out_dir, names=tuple(dict.fromkeys(_NATIVE_BUILDERS[f][1] for f in natives)))
        # side by side: the time is in the compiler processes
        with concurrent.futures.ThreadPoolExecutor(len(natives)) as pool:
            paths = pool.map(lambda f: _NATIVE_BUILDERS[f][0](out_dir, force=force), natives)
            built.update(zip(natives, paths, strict=True))
    return {f: built[f] for f in files}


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
