"""FMI 2.0 glue shared by the pythonfmu adapters (``PassivityController.py``, ``ExcaliburWall.py``).

Standard library and pythonfmu only, no physics. Bundled into each FMU next to its adapter and
loaded by path under a name private to that FMU (``_<model>_glue``), like the cores: each FMU
runs its own copy, and two FMUs in one process do not clash over the module name.

``CheckedSlave`` is the adapters' base class: it registers the variables from the adapter's
``VARIABLES`` table, enforces the FMI 2.0 call sequence, and saves/restores the FMU state
(variables here, the core's state through the adapter's ``_save_core``/``_restore_core``). It
leaves ``do_step`` abstract, so pythonfmu's builder (the longest MRO among the non-abstract
``Fmi2Slave`` subclasses of the script) still picks the adapter's class.

pythonfmu 0.7.0 behaviour this relies on (checked with fmpy 0.3.32):
- ``do_step`` returning False gives ``fmi2Discard`` and the instance stays usable; an exception
  gives ``fmi2Fatal``. Bad inputs therefore return False after logging.
- The return value of ``exit_initialization_mode`` is ignored; only an exception makes the call
  fail, and it then returns ``fmi2Fatal`` (the wrapper maps every Python exception to fatal).
  The wrapper also mis-counts references after an exception, which ``raise_to_host`` offsets
  so that freeing or resetting a refused instance does not crash the host.
- ``self.log`` messages reach the host only when it instantiated with ``loggingOn``.
- ``fmi2Reset`` re-runs ``__init__``: the instance is as after ``fmi2Instantiate`` (FMI 2.0),
  parameters back to their start values. The host reapplies its parameters before
  ``fmi2ExitInitializationMode``, as fmpy's ``simulate_fmu`` does.
- pythonfmu frees its interpreter handle twice at process exit (heap corruption, sometimes an
  abort after the host's work is done); ``finalize_binary_at_exit`` releases it first.
- pythonfmu does not enforce the FMI 2.0 call sequence; ``CheckedSlave`` does (``_fmi_state``):
  ``fmi2DoStep`` before ``fmi2ExitInitializationMode`` (or after ``fmi2Terminate``) logs an error
  and returns ``fmi2Discard`` (the instance stays usable: initialise it and step again), and
  ``fmi2Set<T>`` of anything but an input after ``fmi2ExitInitializationMode`` (every parameter
  is ``fixed``) logs an error and fails; the setters can only fail by raising, so the host gets
  ``fmi2Fatal`` with the message (via ``raise_to_host``: freeing the instance is safe). The
  same holds for an unknown value reference or a value of the wrong type in ``fmi2Set<T>`` /
  ``fmi2Get<T>``.
- pythonfmu's wrapper also finds the model class by the text ``class X(Fmi2Slave):`` in the
  adapter's source, which is why each adapter binds this module's ``CheckedSlave`` to the name
  ``Fmi2Slave``.
"""
from __future__ import annotations

import atexit
import ctypes
import os
import sys
import threading
from abc import abstractmethod
from pathlib import Path

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


class FmiCallSequenceError(RuntimeError):
    """An FMI function was called in a state where FMI 2.0 does not allow it."""


def interface_tables(variables):
    """``(UNITS, INPUT_NAMES, PARAMETER_NAMES, OUTPUT_NAMES)`` of a ``VARIABLES`` table of
    ``(name, type, causality, unit, description)`` rows; the units are those of the Reals."""
    units = {name: unit for name, kind, _, unit, _ in variables if kind == "Real"}
    names = {c: tuple(name for name, _, causality, _, _ in variables if causality == c)
             for c in ("input", "parameter", "output")}
    return units, names["input"], names["parameter"], names["output"]


def finalize_binary_at_exit(resources, model_identifier: str) -> bool:
    """Release pythonfmu's interpreter handle in this FMU's library before the process exits.

    pythonfmu 0.7.0 keeps a static ``std::shared_ptr`` in each FMU library and resets it again in
    an ELF destructor. The library is never unloaded (its C++ unique symbols make ``dlclose`` a
    no-op), so at process exit the C++ static destructor frees the object first and the ELF
    destructor then writes to the freed block: a corrupted heap, and now and then an abort after
    all the work is done ("corrupted double-linked list", seen with fmpy's SSP master and the
    container FMU). Calling the library's own ``finalizePythonInterpreter`` from a Python exit
    handler, on the host's main thread, releases it while everything is still alive; both later
    resets then find it empty. Skipped when pythonfmu started the interpreter itself (a C host:
    Python then finalises on pythonfmu's thread) and on other platforms. Returns whether the
    handler is registered.
    """
    if not resources or not sys.platform.startswith("linux"):
        return False
    try:
        path = str(Path(resources).resolve().parent / "binaries" / "linux64" / f"{model_identifier}.so")
        if path in _FINALIZED_BINARIES:
            return True
        release = ctypes.CDLL(path, mode=os.RTLD_NOW | os.RTLD_NOLOAD).finalizePythonInterpreter
    except (OSError, AttributeError):
        return False
    release.restype, release.argtypes = None, []

    def release_before_exit():
        # Python exit handlers run where the interpreter is finalised: the process's main thread
        # (thread id = process id) when the host started Python, pythonfmu's thread otherwise
        if threading.get_native_id() == os.getpid():
            release()

    atexit.register(release_before_exit)
    _FINALIZED_BINARIES.add(path)
    return True


# the FMU libraries whose exit handler is registered (one glue copy per FMU: its own library)
_FINALIZED_BINARIES: set = set()


def raise_to_host(instance, err: Exception):
    """Raise ``err`` out of a pythonfmu callback so the call fails, without a later crash.

    pythonfmu 0.7.0 drops one reference to the instance, its class and its log queue when a
    callback raises, and drops them again in fmi2FreeInstance or fmi2Reset: a refused instance
    would be freed twice and crash the host. One extra reference each restores the balance.
    """
    for obj in (instance, instance.log_queue, type(instance)):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
    raise err


class CheckedSlave(Fmi2Slave):
    """An ``Fmi2Slave`` that enforces the FMI 2.0 call sequence and knows its variable table.

    The adapter sets its variables' start values as attributes, then calls
    ``_register_variables(VARIABLES)``; its ``exit_initialization_mode`` ends with
    ``super().exit_initialization_mode()`` and its ``do_step`` begins with
    ``if not self._may_step(current_time): return False``. Messages name the model by its
    class name.
    """

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # FMI 2.0 state of this instance: instantiated -> initialization -> step -> terminated
        # (fmi2Reset re-runs __init__)
        self._fmi_state = "instantiated"
        finalize_binary_at_exit(self.resources, type(self).__name__)

    def _register_variables(self, variables):
        """Register the ``(name, type, causality, unit, description)`` rows of ``variables``.

        Outputs are ``initial="exact"`` (pythonfmu writes no InitialUnknowns: exact outputs keep
        fmpy validate clean) and, unless Real, discrete; parameters are fixed.
        """
        for name, kind, causality, _, description in variables:
            kw = {"causality": getattr(Fmi2Causality, causality), "description": description}
            if causality == "output":
                kw["initial"] = Fmi2Initial.exact
                if kind != "Real":
                    kw["variability"] = Fmi2Variability.discrete
            elif causality == "parameter":
                kw["variability"] = Fmi2Variability.fixed
            self.register_variable(_TYPES[kind](name, **kw))
        self._variable_names = tuple(name for name, *_ in variables)
        # the call-sequence checks use frozensets of value references, so the common case,
        # inputs set and outputs read every step, costs two set look-ups per call
        self._vrs_of_type = {kind: frozenset(vr for vr, v in self.vars.items() if isinstance(v, cls))
                             for kind, cls in _TYPES.items()}
        inputs = {name for name, _, causality, _, _ in variables if causality == "input"}
        self._input_vrs = frozenset(vr for vr, v in self.vars.items() if v.name in inputs)

    # ------------------------------------------------------------------ FMI call sequence

    def _refuse(self, message: str, err: Exception | None = None):
        """Log ``message`` as an error and fail the current call (fmi2Fatal)."""
        self.log(message, Fmi2Status.error)
        raise_to_host(self, err if err is not None else FmiCallSequenceError(message))

    def _check_vrs(self, function: str, kind: str, vrs):
        if not self._vrs_of_type[kind].issuperset(vrs):
            unknown = [vr for vr in vrs if vr not in self.vars]
            what = (f"unknown value reference {unknown[0]!r}" if unknown else
                    f"{', '.join(self.vars[vr].name for vr in vrs if vr not in self._vrs_of_type[kind])} "
                    f"is not of type {kind}")
            self._refuse(f"{type(self).__name__}: {function} refused: {what}")

    def _check_set(self, function: str, kind: str, vrs):
        self._check_vrs(function, kind, vrs)
        if self._fmi_state in ("step", "terminated") and not self._input_vrs.issuperset(vrs):
            fixed = ", ".join(self.vars[vr].name for vr in vrs if vr not in self._input_vrs)
            self._refuse(f"{type(self).__name__}: {function} refused: {fixed} cannot be set after "
                         f"fmi2ExitInitializationMode (fixed parameter; FMI 2.0 allows only inputs and "
                         f"tunable parameters then)")

    def set_real(self, vrs, values):
        self._check_set("fmi2SetReal", "Real", vrs)
        super().set_real(vrs, values)

    def set_integer(self, vrs, values):
        self._check_set("fmi2SetInteger", "Integer", vrs)
        super().set_integer(vrs, values)

    def set_boolean(self, vrs, values):
        self._check_set("fmi2SetBoolean", "Boolean", vrs)
        super().set_boolean(vrs, values)

    def get_real(self, vrs):
        self._check_vrs("fmi2GetReal", "Real", vrs)
        return super().get_real(vrs)

    def get_integer(self, vrs):
        self._check_vrs("fmi2GetInteger", "Integer", vrs)
        return super().get_integer(vrs)

    def get_boolean(self, vrs):
        self._check_vrs("fmi2GetBoolean", "Boolean", vrs)
        return super().get_boolean(vrs)

    def enter_initialization_mode(self):
        self._fmi_state = "initialization"

    def exit_initialization_mode(self):
        """Called by the adapter's override once its parameters are accepted."""
        self._fmi_state = "step"

    def terminate(self):
        self._fmi_state = "terminated"

    def _discard(self, message: str) -> bool:
        """Log ``message`` as an error; returns False, which ``do_step`` returns for fmi2Discard
        (nothing happened, the instance stays usable; an exception would give fmi2Fatal)."""
        self.log(message, Fmi2Status.error)
        return False

    def _may_step(self, current_time) -> bool:
        """Whether fmi2DoStep is allowed now; if not, logs why (``do_step`` then returns False)."""
        return self._fmi_state == "step" or self._discard(
            f"{type(self).__name__}: fmi2DoStep at t = {current_time!r} s refused: the instance is "
            f"in {self._fmi_state} mode; fmi2DoStep is allowed only after fmi2ExitInitializationMode "
            f"and before fmi2Terminate")

    @abstractmethod
    def do_step(self, current_time: float, step_size: float) -> bool:
        """The adapter's step (abstract here, so pythonfmu's builder never picks this class)."""

    # ------------------------------------------------------------------ FMU state
    # all variables (parameters, inputs, outputs) plus the core's whole state, as plain JSON-able
    # values (pythonfmu serialises the dict with json)

    def _get_fmu_state(self):
        return {"variables": {name: getattr(self, name) for name in self._variable_names},
                "core": self._save_core()}

    def _set_fmu_state(self, state):
        for name, value in state["variables"].items():
            setattr(self, name, value)
        self._restore_core(state["core"])

    @abstractmethod
    def _save_core(self) -> dict:
        """The core's state as JSON-able values."""

    @abstractmethod
    def _restore_core(self, saved: dict) -> None:
        """Restore what ``_save_core`` returned (the variables are already restored)."""
