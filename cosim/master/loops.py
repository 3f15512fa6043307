"""The master's stepping loops and the ctypes bindings they call.

:func:`bind` lays out one value buffer per (instance, FMI type) holding every variable a
connection or the recording needs, binds one ``fmi2Get<T>`` call per buffer and one
``fmi2Set<T>`` call per connection group (its values a zero-copy view of the source's buffer),
and maps the recorded columns onto the buffers. :func:`steps_gauss_seidel` and
:func:`steps_jacobi` then run communication steps with local variables only (no attribute or
dictionary look-up per step).
"""
from __future__ import annotations

import ctypes
from functools import partial
from typing import Any, Callable

import numpy as np
from fmpy.fmi1 import FMICallException
from tdpa.master.system import CALL_TYPES

__all__ = ["StepFailure", "bind", "record_runs", "call_all", "steps_gauss_seidel",
           "steps_jacobi", "fmi_function"]

_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}
_BUFFER_DTYPE = {"Real": np.float64, "Integer": np.intc, "Boolean": np.intc}


class StepFailure(Exception):
    """An FMI call of ``instance`` failed in communication step ``k``."""

    def __init__(self, instance: Any, k: int, error: FMICallException):
        super().__init__(str(error))
        self.instance, self.k, self.error = instance, k, error


def fmi_function(fmu: Any, name: str) -> Callable[..., int]:
    """The FMI function ``name`` of ``fmu``, called as ``f(component, *args) -> status``.

    Without an FMI call logger this is the ctypes function FMPy bound (``CDLL`` caches it, with
    FMPy's argtypes), which skips FMPy's per-call wrapper; the caller checks the status. With a
    logger it is FMPy's method, which logs and raises ``FMICallException`` itself.
    """
    if getattr(fmu, "fmiCallLogger", None) is None:
        f = getattr(fmu.dll, name, None)
        if f is not None and f.argtypes is not None:
            return f
    return getattr(fmu, name)


def _find_sublist(haystack: list[int], needle: list[int]) -> int:
    n = len(needle)
    for i in range(len(haystack) - n + 1):
        if haystack[i:i + n] == needle:
            return i
    return -1


def _layout(columns, groups):
    """Value references per (instance, type) buffer, connection groups and recording runs."""
    layouts: dict[tuple[int, str], list[int]] = {}
    col_pos = []
    for inst, var in columns:
        key = (inst.index, var.type)
        lay = layouts.setdefault(key, [])
        col_pos.append((key, len(lay)))
        lay.append(var.valueReference)
    placed = []
    for (si, ti, t), pairs in groups.items():
        src_vrs = [p[0] for p in pairs]
        tgt_vrs = [p[1] for p in pairs]
        lay = layouts.setdefault((si, t), [])
        offset = _find_sublist(lay, src_vrs)
        if offset < 0:
            offset = len(lay)
            lay.extend(src_vrs)
        placed.append((si, ti, t, tgt_vrs, offset))
    runs: list[list] = []  # [first column, n columns, (instance, type), first position]
    for j, (key, pos) in enumerate(col_pos):
        if runs and runs[-1][2] == key and runs[-1][3] + runs[-1][1] == pos:
            runs[-1][1] += 1
        else:
            runs.append([j, 1, key, pos])
    return layouts, placed, runs


def bind(instances, columns, groups) -> tuple[dict[int, list[Callable[[], int]]], dict[int, list[Callable[[], int]]],
                                              dict[tuple[int, str], Any], list]:
    """Bind the buffers and calls of a run (no FMI call yet).

    Returns:
        ``(gets, sets, buffers, runs)``: per instance index the bound ``fmi2Get<T>`` and
        ``fmi2Set<T>`` calls (each ``call() -> status``), the value buffers by (instance, type),
        and the recording runs for :func:`record_runs`.
    """
    layouts, placed, runs = _layout(columns, groups)
    buffers: dict[tuple[int, str], Any] = {}
    gets: dict[int, list[Callable[[], int]]] = {inst.index: [] for inst in instances}
    sets: dict[int, list[Callable[[], int]]] = {inst.index: [] for inst in instances}
    for inst in instances:
        for t in CALL_TYPES:
            vrs = layouts.get((inst.index, t))
            if not vrs:
                continue
            n = len(vrs)
            vr_arr = (ctypes.c_uint * n)(*vrs)
            values = (_CTYPE[t] * n)()
            buffers[(inst.index, t)] = values
            fget = fmi_function(inst.fmu, f"fmi2Get{t}")
            gets[inst.index].append(partial(fget, inst.fmu.component, vr_arr, n, values))
    for si, ti, t, tgt_vrs, offset in placed:
        n = len(tgt_vrs)
        view = (_CTYPE[t] * n).from_buffer(buffers[(si, t)], offset * ctypes.sizeof(_CTYPE[t]))
        tgt = instances[ti]
        fset = fmi_function(tgt.fmu, f"fmi2Set{t}")
        sets[ti].append(partial(fset, tgt.fmu.component, (ctypes.c_uint * n)(*tgt_vrs), n, view))
    return gets, sets, buffers, runs


def record_runs(storage: np.ndarray, runs, buffers) -> tuple:
    """``(destination, source)`` array pairs: ``dst[row] = src`` copies a row's recorded values
    from the value buffers into ``storage`` (one copy per run of adjacent columns)."""
    names = storage.dtype.names
    capacity = len(storage)
    out = []
    for j0, ncols, key, pos in runs:
        first = storage[names[j0 + 1]]
        dst = np.lib.stride_tricks.as_strided(
            first, shape=(capacity, ncols), strides=(storage.itemsize, first.itemsize))
        src = np.frombuffer(buffers[key], dtype=_BUFFER_DTYPE[key[1]])[pos:pos + ncols]
        out.append((dst, src))
    return tuple(out)


def _fmi_name(call) -> str:
    func = getattr(call, "func", call)
    return getattr(func, "__name__", repr(func))


def call_all(calls) -> None:
    """Call each bound call; raise ``FMICallException`` on a status above warning."""
    for c in calls:
        status = c()
        if status > 1:
            raise FMICallException(_fmi_name(c), status)


def steps_gauss_seidel(gs, rec_runs, times, h, k_lo, base) -> None:
    """Steps ``k_lo .. k_lo + len(times) - 1`` (``times[i] = t_(k_lo+i)``), one instance after
    the other in ``gs = ((inst, sets, do_step, component, gets), ...)``; row ``k+1-base`` of the
    recording receives the values at ``t_(k+1)``."""
    k, inst = k_lo, None
    try:
        for k, t in enumerate(times, start=k_lo):
            for inst, pre, do_step, component, post in gs:  # noqa: B007 (inst names the failure)
                for c in pre:
                    status = c()
                    if status > 1:
                        raise FMICallException(_fmi_name(c), status)
                status = do_step(component, t, h, 1)
                if status > 1:
                    raise FMICallException(_fmi_name(do_step), status)
                for c in post:
                    status = c()
                    if status > 1:
                        raise FMICallException(_fmi_name(c), status)
            row = k + 1 - base
            for dst, src in rec_runs:
                dst[row] = src
    except FMICallException as e:
        raise StepFailure(inst, k, e) from e


def steps_jacobi(jac_sets, jac_steps, jac_gets, rec_runs, times, h, k_lo, base) -> None:
    """Like :func:`steps_gauss_seidel`, but every input is set from the outputs at ``t_k``
    before any instance steps."""
    k, inst = k_lo, None
    try:
        for k, t in enumerate(times, start=k_lo):
            for inst, c in jac_sets:  # noqa: B007 (inst names the failure)
                status = c()
                if status > 1:
                    raise FMICallException(_fmi_name(c), status)
            for inst, do_step, component in jac_steps:  # noqa: B007 (inst names the failure)
                status = do_step(component, t, h, 1)
                if status > 1:
                    raise FMICallException(_fmi_name(do_step), status)
            for inst, c in jac_gets:  # noqa: B007 (inst names the failure)
                status = c()
                if status > 1:
                    raise FMICallException(_fmi_name(c), status)
            row = k + 1 - base
            for dst, src in rec_runs:
                dst[row] = src
    except FMICallException as e:
        raise StepFailure(inst, k, e) from e
