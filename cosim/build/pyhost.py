"""Make a pythonfmu FMU loadable by FMI hosts that have no Python in them (fmuCheck, fmusim,
OMSimulator, C++ co-simulation tools), with a clear message where it cannot work.

pythonfmu 0.7.0's binary calls into libpython without linking it (NTNU-IHB/PythonFMU#202): it
loads only where libpython's symbols are already global, as in fmpy's Python process. Declaring
libpython as a dependency is not enough (the standard library's extension modules need its
symbols in the global scope), and the embedded interpreter takes its standard library from
whichever ``python3`` is on PATH. So :func:`add_loader` moves pythonfmu's binary in the FMU to
``binaries/linux64/<id>.pythonfmu.so`` and puts at ``<id>.so`` a small C library with no Python
dependency (``pyhost_shim.c``, compiled here with the facts of the building Python) that, at the
first ``fmi2Instantiate``, loads libpython with ``RTLD_GLOBAL`` (unless the process already runs
a Python of the same version), points the interpreter at the standard library next to it, loads
pythonfmu's binary and forwards every FMI call to it. Where libpython is missing it logs which
library (``libpythonX.Y.so.1.0``) and what to install through the host's logger and returns
NULL. In a Python host nothing changes: the same pythonfmu binary runs in that interpreter.

:func:`build_python` is the building interpreter; :func:`problem` the one-line message
``tdpa build`` prints when a C host could not use its FMUs (no shared libpython, no compiler).
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from tdpa.build.common import FmuBuildError, find_compiler, fmi_include_dir

__all__ = ["BuildPython", "build_python", "install_hint", "problem", "hash_text", "compile_loader",
           "add_loader", "REAL_SUFFIX", "NATIVE_ALTERNATIVE"]

SHIM_SOURCE = Path(__file__).resolve().with_name("pyhost_shim.c")
REAL_SUFFIX = ".pythonfmu.so"  # pythonfmu's own binary, next to the loader
PLATFORM_DIR = "binaries/linux64/"
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared")


@dataclasses.dataclass(frozen=True)
class BuildPython:
    """What the FMU records about the Python that builds it."""

    version: str          # "3.11"
    shared: bool          # built with --enable-shared: there is a libpythonX.Y.so
    libpython: str        # absolute path of that library ("" when not shared)
    soname: str           # "libpython3.11.so.1.0": what a target machine must have
    executable: str


def build_python() -> BuildPython:
    """The running interpreter's libpython facts (from ``sysconfig``)."""
    version = sysconfig.get_config_var("py_version_short") or f"{sys.version_info[0]}.{sys.version_info[1]}"
    abiflags = getattr(sys, "abiflags", "")
    shared = bool(sysconfig.get_config_var("Py_ENABLE_SHARED"))
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    if not shared or not soname.endswith((".so", ".so.1.0")):
        soname = f"libpython{version}{abiflags}.so.1.0"
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    libpython = os.path.join(libdir, soname) if shared and libdir else ""
    return BuildPython(version=version, shared=shared, libpython=libpython, soname=soname,
                       executable=sys.executable)


# FMUs that have a counterpart without Python, named in the message where Python is missing
NATIVE_ALTERNATIVE = {"PassivityController": "PassivityControllerNative.fmu"}


def install_hint(py: BuildPython, model_identifier: str | None = None) -> str:
    """Where to get ``py.soname`` (the same text goes into the FMU's message)."""
    hint = (f"Debian/Ubuntu: apt install {py.soname.split('.so')[0]}; pyenv: "
            f"PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install {py.version}")
    native = NATIVE_ALTERNATIVE.get(model_identifier or "")
    return hint + (f"; or use {native}, which needs no Python" if native else "")


def _compiler() -> str | None:
    """The C compiler the loader is built with: the one the native FMU's build finds ($CC, else
    gcc, else cc; :func:`tdpa.build.common.find_compiler`), so both agree; None if there is none."""
    return find_compiler()


def problem(py: BuildPython | None = None) -> str | None:
    """One line saying why C hosts cannot use the FMUs this Python builds, or ``None``."""
    py = build_python() if py is None else py
    if sys.platform != "linux":
        return None  # the loader is for linux64; pythonfmu's win64 binary links python3X.dll itself
    if not py.shared:
        return (f"tdpa build: {py.executable} (Python {py.version}) has no shared libpython (built "
                f"without --enable-shared): the FMUs run in Python hosts, a C host needs {py.soname} "
                f"({install_hint(py)})")
    if not os.path.isfile(py.libpython):
        return (f"tdpa build: {py.libpython} (the shared libpython of {py.executable}) does not exist: "
                f"the FMUs run in Python hosts, a C host needs {py.soname} ({install_hint(py)})")
    if _compiler() is None:
        return ("tdpa build: no C compiler (gcc, or $CC) found: the FMUs keep pythonfmu's binary, "
                "which loads only in Python hosts (fmpy, libcosimpy), not in fmuCheck or fmusim")
    return None


def hash_text(py: BuildPython | None = None) -> str:
    """What the loader step adds to an FMU's build hash: the C source, this module, the facts."""
    py = build_python() if py is None else py
    h = hashlib.sha256()
    for path in (SHIM_SOURCE, Path(__file__).resolve()):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(repr((dataclasses.astuple(py), _compiler() is not None)).encode())
    return f"pyhost {h.hexdigest()}\n"


def _c_string(text: str) -> str:
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif " " <= ch <= "~":
            out.append(ch)
        else:  # octal escapes of the UTF-8 bytes: the path goes to dlopen byte for byte
            out.extend(f"\\{b:03o}" for b in ch.encode())
    return '"' + "".join(out) + '"'


def compile_loader(model_identifier: str, out: Path, py: BuildPython | None = None, *, guid: str) -> Path:
    """Compile ``pyhost_shim.c`` for ``model_identifier`` (whose modelDescription.xml has
    ``guid``) into ``out``; returns ``out``."""
    py = build_python() if py is None else py
    config = {
        "TDPA_FMU": f"{model_identifier}.fmu",
        "TDPA_GUID": guid,
        "TDPA_REAL_BINARY": model_identifier + REAL_SUFFIX,
        "TDPA_PY_VERSION": py.version,
        "TDPA_LIBPYTHON": py.libpython,
        "TDPA_SONAME": py.soname,
        "TDPA_HINT": install_hint(py, model_identifier),
    }
    with tempfile.TemporaryDirectory(prefix="tdpa_pyhost_") as tmp:
        header = Path(tmp) / "pyhost_config.h"
        header.write_text("".join(f"#define {k} {_c_string(v)}\n" for k, v in config.items()))
        cmd = [_compiler() or "gcc", *CFLAGS, "-I", tmp, "-I", str(fmi_include_dir()), "-o", str(out),
               str(SHIM_SOURCE), "-ldl"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise FmuBuildError(f"compiling {SHIM_SOURCE.name} failed:\n{done.stderr.strip()}")
    return out


def add_loader(fmu: Path | str, model_identifier: str, py: BuildPython | None = None) -> bool:
    """Rewrite the pythonfmu FMU at ``fmu`` with the loader in front of its linux64 binary.

    Returns ``False`` (FMU unchanged) where the loader cannot be compiled here: not Linux, or no
    C compiler (:func:`problem` says so). Everything else in the FMU keeps its bytes.
    """
    py = build_python() if py is None else py
    if sys.platform != "linux" or _compiler() is None:
        return False
    fmu = Path(fmu)
    binary = f"{PLATFORM_DIR}{model_identifier}.so"
    with tempfile.TemporaryDirectory(prefix="tdpa_pyhost_") as tmp:
        with zipfile.ZipFile(fmu) as zin:
            if binary not in zin.namelist():
                raise FmuBuildError(f"{fmu.name} has no {binary} (pythonfmu's layout changed?)")
            guid = ET.fromstring(zin.read("modelDescription.xml")).get("guid")
        loader = compile_loader(model_identifier, Path(tmp) / "loader.so", py, guid=guid)
        rewritten = Path(tmp) / "with_loader.fmu"
        with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(rewritten, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename == binary:
                    real = zipfile.ZipInfo(PLATFORM_DIR + model_identifier + REAL_SUFFIX, item.date_time)
                    real.external_attr = item.external_attr
                    zout.writestr(real, data, compress_type=zipfile.ZIP_DEFLATED)
                    data = loader.read_bytes()
                zout.writestr(item, data)
        shutil.move(rewritten, fmu)
    return True
