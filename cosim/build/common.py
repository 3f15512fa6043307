"""What every build step shares: the FMU names, the source folder, the unit table, the build
error, the adapters' tables, the C compiler and the FMI headers, atomic writes, reproducible zip
entries, the stored build hash and XML literals.

It imports no other module of :mod:`tdpa.build`, so each build step (pythonfmu FMUs, the native
FMU, the C-host loader, the SSP package, the container, the readmes) depends on it and on
nothing circular.
"""
from __future__ import annotations

import importlib
import importlib.util
import os
import shutil
import sys
import tempfile
import threading
import types
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from tdpa import fmu_src

__all__ = ["FMU_NAMES", "TELEOP_FMU_NAMES", "MULTIAXIS_FMU_NAMES", "ALL_FMU_NAMES", "SRC_DIR",
           "UNIT_DEFINITIONS", "FmuBuildError", "check_name", "load_adapter", "isolated_imports",
           "adapter_module_names", "find_compiler", "fmi_include_dir", "atomic_output", "HASH_ENTRY", "ZIP_DATE",
           "stored_hash", "xml_literal"]

# the pythonfmu FMUs: fmu_src/<name>.py is the adapter of each
FMU_NAMES = ("PassivityController", "ExcaliburWall")
# the teleoperator's (two-port controller, channel, slave): tdpa.teleop_models.build_teleop_fmus builds them
TELEOP_FMU_NAMES = ("TwoPortController", "DelayChannel", "SlaveWall")
# the 3-axis loop (tdpa.multiaxis): tdpa.build.multiaxis.build_multiaxis_fmus builds them
MULTIAXIS_FMU_NAMES = ("PassivityController3", "ExcaliburBlocks")
ALL_FMU_NAMES = FMU_NAMES + TELEOP_FMU_NAMES + MULTIAXIS_FMU_NAMES
SRC_DIR = Path(fmu_src.__file__).resolve().parent

# FMI 2.0 base-unit exponents of every unit the adapters use
UNIT_DEFINITIONS = {
    "N": {"kg": 1, "m": 1, "s": -2},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "N.s/m": {"kg": 1, "s": -1},
    "N/m": {"kg": 1, "s": -2},
    "m/(N.s)": {"kg": -1, "s": 1},
    "J": {"kg": 1, "m": 2, "s": -2},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "Hz": {"s": -1},
}


class FmuBuildError(RuntimeError):
    """A built FMU failed validation or its sources are inconsistent."""


def check_name(name: str) -> None:
    """A ``ValueError`` unless ``name`` is one of :data:`ALL_FMU_NAMES`."""
    if name not in ALL_FMU_NAMES:
        raise ValueError(f"unknown FMU {name!r}; known: {', '.join(ALL_FMU_NAMES)}")


@contextmanager
def isolated_imports(*module_names: str) -> Iterator[None]:
    """Leave ``sys.path`` and the named ``sys.modules`` entries as they were.

    pythonfmu's builder inserts the script's folder into ``sys.path`` and imports the adapter by
    its module name; the pythonfmu wrapper later instantiates whatever module of that name is in
    ``sys.modules``. Without this, an FMU loaded in the building process would run the source
    tree's adapter instead of its bundled copy, and a second build would reuse a stale module.
    One thread at a time: ``sys.path`` and ``sys.modules`` belong to the whole process (builds
    run side by side in threads).
    """
    with _IMPORTS_LOCK:
        yield from _isolated(module_names)


_IMPORTS_LOCK = threading.RLock()


def _isolated(module_names) -> Iterator[None]:
    saved_path = list(sys.path)
    saved = {n: sys.modules.pop(n) for n in module_names if n in sys.modules}
    # compile the sources as they are now: a .pyc written within the same second for a file of
    # the same size would pass Python's (mtime, size) check and bring back the old code
    saved_bytecode = sys.dont_write_bytecode, sys.pycache_prefix
    sys.dont_write_bytecode = True
    sys.pycache_prefix = os.path.join(tempfile.gettempdir(), f"tdpa-build-no-bytecode-{os.getpid()}")
    importlib.invalidate_caches()
    try:
        yield
    finally:
        sys.dont_write_bytecode, sys.pycache_prefix = saved_bytecode
        sys.path[:] = saved_path
        for n in module_names:
            sys.modules.pop(n, None)
        sys.modules.update(saved)


def adapter_module_names(name: str) -> tuple[str, ...]:
    """The module names an adapter and its bundled core and glue load under (``_core_base``: the
    one-axis core a multi-axis core loads next to itself)."""
    return (name, f"_{name}_core", f"_{name}_core_base", f"_{name}_glue", f"_tdpa_build_{name}")


def load_adapter(name: str) -> types.ModuleType:
    """The adapter module (for its UNITS and VARIABLES tables), without leaving it imported."""
    check_name(name)
    with isolated_imports(*adapter_module_names(name)):
        mod_name = f"_tdpa_build_{name}"
        spec = importlib.util.spec_from_file_location(mod_name, SRC_DIR / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = module
        spec.loader.exec_module(module)
        return module


def find_compiler() -> str | None:
    """``$CC``, else ``gcc``, else ``cc`` on PATH; None if there is none. The native FMU and the
    C-host loader are built with the same one."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def fmi_include_dir() -> Path:
    """fmpy's folder of the FMI headers (fmi2Functions.h ...)."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"

HASH_ENTRY = "resources/build_hash.txt"  # the hash of what a package was built from
ZIP_DATE = (2001, 1, 1, 0, 0, 0)  # fixed entry time stamps: same inputs, same bytes


def stored_hash(path: Path | str, entry: str = HASH_ENTRY) -> str | None:
    """The build hash stored in the zip file ``path`` (an FMU or SSP), or None when there is
    none (a missing, unreadable or foreign file)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return zf.read(entry).decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def xml_literal(value) -> str:
    """A start or attribute value as XML text: ``true``/``false``, floats as their shortest
    round-trip repr, integers as digits."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


@contextmanager
def atomic_output(path: Path | str) -> Iterator[str]:
    """Yield the name of a temporary file next to ``path``; when the block succeeds it replaces
    ``path`` (with the permissions of a normally created file), when it raises it is removed and
    ``path`` is left as it was."""
    path = Path(path)
    fd, partial = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        yield partial
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(partial, 0o666 & ~umask)  # mkstemp made it private
        os.replace(partial, path)
    finally:
        if os.path.exists(partial):
            os.remove(partial)
