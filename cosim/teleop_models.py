"""Build the teleoperator's FMUs: the pythonfmu two-port controller, channel and slave, their
readmes (:mod:`tdpa.build.teleop_readmes`) and the native two-port controller."""
from __future__ import annotations

from pathlib import Path

from tdpa.build.common import TELEOP_FMU_NAMES
from tdpa.build.fmus import build_pythonfmu
from tdpa.build.teleop_readmes import write_teleop_readmes
from tdpa.teleop_native import TWOPORT_NATIVE_NAME, build_twoport_native

__all__ = ["build_teleop_fmus"]


def build_teleop_fmus(out_dir: Path | str = "models", *, force: bool = False) -> dict[str, Path]:
    """Build the teleoperator's pythonfmu FMUs, their readmes and the native two-port controller
    (no C compiler: one line says so and it is skipped) into ``out_dir``; returns ``{name: path}``."""
    built = build_pythonfmu(out_dir, names=TELEOP_FMU_NAMES, force=force)
    write_teleop_readmes(out_dir, names=(*TELEOP_FMU_NAMES, TWOPORT_NATIVE_NAME))
    native = build_twoport_native(out_dir, force=force)
    if native is not None:
        built[TWOPORT_NATIVE_NAME] = native
    return built
