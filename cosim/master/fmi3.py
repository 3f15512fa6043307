"""FMI 3.0 co-simulation FMUs behind the FMI 2.0-shaped calls the master and the kit make.

The master (:mod:`tdpa.run`, :mod:`tdpa.loops`) and the kit's driver speak FMPy's ``FMU2Slave``:
``setupExperiment``, ``enterInitializationMode``, ``setReal`` ..., and the raw
``fmi2Get<T>(component, vr, n, values) -> status`` calls the loops bind. :class:`Fmi3Slave`
offers exactly those over FMPy's ``FMU3Slave``: Real is Float64, Integer Int32 and Boolean
fmi3Boolean (converted from and to the master's C ``int`` buffers); ``fmi2DoStep`` is
``fmi3DoStep`` with its out-arguments kept here (no event mode, no early return: the master
steps on a fixed grid); ``setupExperiment`` keeps the start and stop time for
``fmi3EnterInitializationMode``. The statuses are the same numbers in both standards.

:func:`as_fmi2_types` gives an FMI 3 model description the FMI 2 type names the master
validates connections and start values with, so the same system definition works for both.
"""
from __future__ import annotations

import ctypes
from typing import Any, Callable

__all__ = ["FMI3_TYPE_NAMES", "as_fmi2_types", "Fmi3Slave"]

# FMI 3 variable types the master moves, by the FMI 2 name it uses for them
FMI3_TYPE_NAMES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}


def as_fmi2_types(md: Any) -> Any:
    """``md`` (an FMI 3.0 ``ModelDescription``) with ``Float64`` variables typed ``Real`` and
    ``Int32`` ``Integer`` (in place; returned). Other FMI 3 types keep their names, which the
    master's type checks refuse naming them."""
    for v in md.modelVariables:
        v.type = FMI3_TYPE_NAMES.get(v.type, v.type)
    return md


class Fmi3Slave:
    """One FMI 3.0 co-simulation instance with the ``FMU2Slave`` calls the master makes.

    Args:
        guid: the model description's ``instantiationToken``.
        unzipDirectory, modelIdentifier, instanceName, fmiCallLogger: as for ``FMU2Slave``.
        on_log: ``on_log(instance_name: bytes, status, category: bytes, message: bytes)``, the
            master's logger (FMI 3 messages carry no instance name: this instance's is given).
    """

    def __init__(self, *, guid: str, unzipDirectory: str, modelIdentifier: str, instanceName: str,
                 fmiCallLogger: Callable[[str], None] | None = None, on_log=None):
        from fmpy.fmi3 import FMU3Slave

        self._fmu = FMU3Slave(guid=guid, unzipDirectory=unzipDirectory, modelIdentifier=modelIdentifier,
                              instanceName=instanceName, fmiCallLogger=fmiCallLogger)
        self._name = instanceName.encode()
        self._on_log = on_log
        self.fmiCallLogger = fmiCallLogger
        self.dll = None  # no raw FMI 2 functions: the loops bind this object's methods
        self.component = None
        self._start, self._stop = 0.0, None
        # fmi3DoStep's out-arguments, made once (the step loop passes the same references)
        self._outs = (ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double())
        self._out_refs = tuple(ctypes.pointer(x) for x in self._outs)
        self._booleans: dict[int, Any] = {}
        # the ctypes functions FMPy bound (its argtypes), or with a call logger FMPy's logging
        # wrappers (which raise FMICallException themselves)
        raw = fmiCallLogger is None
        for name in ("fmi3GetFloat64", "fmi3SetFloat64", "fmi3GetInt32", "fmi3SetInt32", "fmi3GetBoolean",
                     "fmi3SetBoolean", "fmi3DoStep"):
            f = getattr(self._fmu.dll, name, None) if raw else None
            setattr(self, "_" + name, f if f is not None and f.argtypes is not None else getattr(self._fmu, name))

    # ---------------------------------------------------------------- life cycle

    def instantiate(self, callbacks=None, loggingOn: bool = False) -> None:
        def log(env, status, category, message):
            if self._on_log is not None:
                self._on_log(self._name, status, category, message)

        self._fmu.instantiate(loggingOn=loggingOn, logMessage=log)
        self.component = self._fmu.component

    def setupExperiment(self, tolerance=None, startTime: float = 0.0, stopTime=None) -> None:
        self._start, self._stop = startTime, stopTime

    def enterInitializationMode(self) -> None:
        self._fmu.enterInitializationMode(startTime=self._start, stopTime=self._stop)

    def exitInitializationMode(self) -> None:
        self._fmu.exitInitializationMode()

    def terminate(self) -> int:
        return self._fmu.terminate()

    def reset(self) -> int:
        return self._fmu.reset()

    def freeInstance(self) -> None:
        """fmi3FreeInstance and unload the library, as ``FMU2Slave.freeInstance``."""
        self._fmu.freeInstance()
        self.component = None

    def fmi2FreeInstance(self, component) -> None:
        """fmi3FreeInstance only: the shared library stays loaded, as the master wants."""
        self._fmu.fmi3FreeInstance(component)
        self.component = None

    # ---------------------------------------------------------------- values by FMI 2 name

    def setReal(self, vr, values) -> None:
        self._fmu.setFloat64(list(vr), [float(x) for x in values])

    def setInteger(self, vr, values) -> None:
        self._fmu.setInt32(list(vr), [int(x) for x in values])

    def setBoolean(self, vr, values) -> None:
        self._fmu.setBoolean(list(vr), [bool(x) for x in values])

    def getReal(self, vr) -> list:
        return self._fmu.getFloat64(list(vr))

    def getInteger(self, vr) -> list:
        return self._fmu.getInt32(list(vr))

    def getBoolean(self, vr) -> list:
        return self._fmu.getBoolean(list(vr))

    def doStep(self, currentCommunicationPoint: float, communicationStepSize: float,
               noSetFMUStatePriorToCurrentPoint: bool = True) -> None:
        self._fmu.doStep(currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint)

    def getFMUstate(self) -> Any:
        return self._fmu.getFMUState()

    def setFMUstate(self, state) -> None:
        self._fmu.setFMUState(state)

    def freeFMUstate(self, state) -> None:
        self._fmu.freeFMUState(state)

    def serializeFMUstate(self, state) -> bytes:
        return self._fmu.serializeFMUState(state)

    def deSerializeFMUstate(self, data: bytes) -> Any:
        return self._fmu.deserializeFMUState(data)

    # ---------------------------------------------------------------- the raw calls the loops bind

    def fmi2GetReal(self, component, vr, n, values) -> int:
        return self._fmi3GetFloat64(component, vr, n, values, n)

    def fmi2SetReal(self, component, vr, n, values) -> int:
        return self._fmi3SetFloat64(component, vr, n, values, n)

    def fmi2GetInteger(self, component, vr, n, values) -> int:
        return self._fmi3GetInt32(component, vr, n, values, n)

    def fmi2SetInteger(self, component, vr, n, values) -> int:
        return self._fmi3SetInt32(component, vr, n, values, n)

    def _bool_buffer(self, n: int):
        buf = self._booleans.get(n)
        if buf is None:
            buf = self._booleans[n] = (ctypes.c_bool * n)()
        return buf

    def fmi2GetBoolean(self, component, vr, n, values) -> int:
        """Into the master's ``int`` buffer (fmi3Boolean is a C ``bool``)."""
        buf = self._bool_buffer(n)
        status = self._fmi3GetBoolean(component, vr, n, buf, n)
        for i in range(n):
            values[i] = 1 if buf[i] else 0
        return status

    def fmi2SetBoolean(self, component, vr, n, values) -> int:
        buf = self._bool_buffer(n)
        for i in range(n):
            buf[i] = bool(values[i])
        return self._fmi3SetBoolean(component, vr, n, buf, n)

    def raw_do_step(self) -> tuple[Callable[..., int], tuple]:
        """``(fmi3DoStep, out_refs)``: ``f(component, t, h, no_set_prior, *out_refs) -> status``,
        the ctypes function itself (for latency measurements without this adapter's call)."""
        return self._fmi3DoStep, self._out_refs

    def fmi2DoStep(self, component, t: float, h: float, no_set_prior: int) -> int:
        return self._fmi3DoStep(component, t, h, bool(no_set_prior), *self._out_refs)
