"""The master's stepping loop in C (``step_kernel.c``), driven with the FMUs' function pointers.

After fmpy has loaded and instantiated the FMUs and :func:`tdpa.master.loops.bind` has bound the value
buffers and calls, :class:`KernelProgram` lays one communication step's FMI calls out as an array
of C structs (function pointer, component, value references, buffer) and the recording as an
array of columns (source value, offset in the result row), and one C call runs a whole segment of
steps. The calls, their order, their arguments and the recorded values are those of
:func:`tdpa.master.loops.steps_gauss_seidel` and :func:`tdpa.master.loops.steps_jacobi`, which stay the
reference and run whatever the kernel cannot: an FMI call logger (fmpy's per-call wrapper), or
no C compiler on the machine. A failing call raises the loops' :class:`~tdpa.master.loops.StepFailure`
naming the instance, the step and the FMI function and status.

The library is compiled on first use with the machine's C compiler into a cache folder
(``$TDPA_KERNEL_DIR``, else ``$XDG_CACHE_HOME/tdpa-fmu`` or ``~/.cache/tdpa-fmu``), named by
the hash of its source and flags, so later processes load it without compiling.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from fmpy.fmi1 import FMICallException
from tdpa.master.loops import StepFailure

__all__ = ["KERNEL_SOURCE", "KERNEL_CFLAGS", "KernelProgram", "kernel_library", "kernel_problem"]

KERNEL_SOURCE = Path(__file__).resolve().with_name("kernel.c")
KERNEL_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared", "-fvisibility=hidden")
_CALL_VALUES, _CALL_DO_STEP = 0, 1
_SRC = {"Real": 0, "Integer": 1, "Boolean": 1}


class _Call(ctypes.Structure):
    _fields_ = [("kind", ctypes.c_int), ("fn", ctypes.c_void_p), ("component", ctypes.c_void_p),
                ("vr", ctypes.c_void_p), ("nvr", ctypes.c_size_t), ("values", ctypes.c_void_p)]


class _Column(ctypes.Structure):
    _fields_ = [("src", ctypes.c_void_p), ("src_type", ctypes.c_int), ("dst_offset", ctypes.c_size_t),
                ("dst_type", ctypes.c_int)]


_LIBRARY: dict[str, Any] = {}  # "lib": the loaded kernel, or "problem": why there is none


def _cache_dir() -> Path:
    if os.environ.get("TDPA_KERNEL_DIR"):
        return Path(os.environ["TDPA_KERNEL_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "tdpa-fmu"


def _compile(cc: str, dest: Path) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, partial = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".partial", dir=dest.parent)
    os.close(fd)
    try:
        proc = subprocess.run([cc, *KERNEL_CFLAGS, "-o", partial, str(KERNEL_SOURCE)], capture_output=True,
                              text=True, timeout=120)
        if proc.returncode != 0:
            raise OSError(f"{cc} failed: {proc.stderr.strip()}")
        os.replace(partial, dest)
    finally:
        if os.path.exists(partial):
            os.remove(partial)


def kernel_library() -> ctypes.CDLL | None:
    """The loaded kernel library (compiled on first use), or None when it cannot be had
    (:func:`kernel_problem` says why)."""
    if "lib" in _LIBRARY or "problem" in _LIBRARY:
        return _LIBRARY.get("lib")
    # $CC, else gcc, else cc (as tdpa build looks it up; the master imports nothing of the build)
    cc = next((shutil.which(n) for n in (os.environ.get("CC"), "gcc", "cc") if n and shutil.which(n)), None)
    digest = hashlib.sha256(KERNEL_SOURCE.read_bytes() + " ".join(KERNEL_CFLAGS).encode()).hexdigest()[:16]
    dest = _cache_dir() / f"step_kernel-{digest}.so"
    try:
        if not dest.exists():
            if cc is None:
                raise OSError("no C compiler found (set CC or install gcc)")
            _compile(cc, dest)
        lib = ctypes.CDLL(str(dest))
    except (OSError, subprocess.SubprocessError) as err:
        _LIBRARY["problem"] = f"the C stepping kernel is not available: {err}"
        return None
    run = lib.tdpa_kernel_run
    run.restype = ctypes.c_long
    run.argtypes = [ctypes.POINTER(_Call), ctypes.c_long, ctypes.POINTER(_Column), ctypes.c_long, ctypes.c_void_p,
                    ctypes.c_long, ctypes.c_void_p, ctypes.c_long, ctypes.c_double, ctypes.c_longlong,
                    ctypes.c_longlong, ctypes.POINTER(ctypes.c_longlong), ctypes.POINTER(ctypes.c_int)]
    _LIBRARY["lib"] = lib
    return lib


def kernel_problem() -> str | None:
    """Why the kernel is not available (None when it is, or has not been asked for yet)."""
    return _LIBRARY.get("problem")


def _raw(call) -> tuple[Any, tuple] | None:
    """``(ctypes function, bound arguments)`` of a bound get/set call, or None when it goes
    through fmpy's Python wrapper (an FMI call logger)."""
    func = getattr(call, "func", None)
    if not isinstance(func, ctypes._CFuncPtr):
        return None
    return func, call.args


def _address(obj) -> int | None:
    if obj is None or isinstance(obj, int):
        return obj
    if isinstance(obj, ctypes.c_void_p):
        return obj.value
    return ctypes.addressof(obj)


class KernelProgram:
    """One communication step's FMI calls and the recording, as the kernel's arrays.

    Build with :meth:`gauss_seidel` or :meth:`jacobi` (None when a call cannot go to C), then
    :meth:`run` segments of steps as the Python loops do.
    """

    def __init__(self, lib, entries, storage: np.ndarray, runs, buffers):
        self._lib = lib
        self._instances = [inst for inst, _, _ in entries]
        self._names = [name for _, name, _ in entries]
        self._calls = (_Call * max(1, len(entries)))(*(c for _, _, c in entries))
        cols = []
        names = storage.dtype.names
        for j0, ncols, key, pos in runs:
            buf = buffers[key]
            size = ctypes.sizeof(buf) // len(buf)
            for i in range(ncols):
                field = storage.dtype.fields[names[j0 + 1 + i]]
                cols.append(_Column(ctypes.addressof(buf) + (pos + i) * size, _SRC[key[1]], field[1],
                                    1 if field[0] == np.bool_ else 0))
        self._columns = (_Column * max(1, len(cols)))(*cols)
        self._n_columns = len(cols)
        self._storage = storage  # kept alive: the kernel writes into it
        self._failed_k, self._failed_status = ctypes.c_longlong(), ctypes.c_int()

    @staticmethod
    def _entry(inst, call):
        raw = _raw(call)
        if raw is None:
            return None
        func, (component, vr, n, values) = raw
        return inst, func.__name__, _Call(_CALL_VALUES, ctypes.cast(func, ctypes.c_void_p).value, _address(component),
                                          _address(vr), n, _address(values))

    @staticmethod
    def _step_entry(inst, do_step, component):
        if not isinstance(do_step, ctypes._CFuncPtr):
            return None
        return inst, do_step.__name__, _Call(_CALL_DO_STEP, ctypes.cast(do_step, ctypes.c_void_p).value,
                                             _address(component), None, 0, None)

    @classmethod
    def gauss_seidel(cls, gs, storage, runs, buffers) -> "KernelProgram | None":
        """The program of :func:`tdpa.master.loops.steps_gauss_seidel`'s ``gs`` tuple."""
        lib = kernel_library()
        entries = []
        for inst, pre, do_step, component, post in gs:
            entries += [cls._entry(inst, c) for c in pre]
            entries.append(cls._step_entry(inst, do_step, component))
            entries += [cls._entry(inst, c) for c in post]
        if lib is None or any(e is None for e in entries):
            return None
        return cls(lib, entries, storage, runs, buffers)

    @classmethod
    def jacobi(cls, jac_sets, jac_steps, jac_gets, storage, runs, buffers) -> "KernelProgram | None":
        """The program of :func:`tdpa.master.loops.steps_jacobi`'s tuples."""
        lib = kernel_library()
        entries = [cls._entry(inst, c) for inst, c in jac_sets]
        entries += [cls._step_entry(inst, do_step, component) for inst, do_step, component in jac_steps]
        entries += [cls._entry(inst, c) for inst, c in jac_gets]
        if lib is None or any(e is None for e in entries):
            return None
        return cls(lib, entries, storage, runs, buffers)

    def run(self, starts, h: float, k_lo: int, base: int) -> None:
        """Steps ``k_lo .. k_lo + len(starts) - 1`` as :func:`tdpa.master.loops.steps_gauss_seidel`."""
        t = np.ascontiguousarray(starts, dtype=np.float64)
        failed = self._lib.tdpa_kernel_run(
            self._calls, len(self._names), self._columns, self._n_columns, self._storage.ctypes.data,
            self._storage.itemsize, t.ctypes.data, len(t), h, k_lo, base, ctypes.byref(self._failed_k),
            ctypes.byref(self._failed_status))
        if failed >= 0:
            error = FMICallException(self._names[failed], self._failed_status.value)
            raise StepFailure(self._instances[failed], self._failed_k.value, error) from error
