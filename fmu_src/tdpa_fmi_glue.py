"""FMI 2.0 glue shared by the pythonfmu adapters (``PassivityController.py``, ``ExcaliburWall.py``).

Standard library and pythonfmu only, no physics. Bundled into each FMU next to its adapter and
loaded by path under a name private to that FMU (``_<model>_glue``), like the cores: each FMU
runs its own copy, and two FMUs in one process do not clash over the module name.

``CheckedSlave`` is the adapters' base class and does all of the FMI work: it registers the
variables of the adapter's ``VARIABLES`` table, enforces the FMI 2.0 call sequence and the
communication time, validates the parameters with the core, steps the core, publishes its
outputs, and saves/restores the whole FMU state. An adapter is a table plus four small hooks
(``_make_params``, ``_initial``, ``_core_step``, ``_state_from_dict``); the hook ``_core_step``
is abstract here, so pythonfmu's builder (the longest MRO among the non-abstract ``Fmi2Slave``
subclasses of the script) and its C++ wrapper (the deepest class with ``Fmi2Slave`` in its MRO)
both pick the adapter's class.

Every Python method pythonfmu 0.7.0's C++ wrapper calls (``setup_experiment``,
``enter/exit_initialization_mode``, ``do_step``, ``terminate``, ``set_<T>``, ``get_<T>``,
``_get_fmu_state``, ``_set_fmu_state`` on the instance; ``_fmu_state_to_bytes``,
``_fmu_state_from_bytes`` on the class) goes through ``_guarded``, which catches every exception
(``BaseException``: also ``KeyboardInterrupt``, ``MemoryError``, ``OverflowError``), logs it in
one line and fails the call the way that call can fail safely:

- ``do_step`` returns False, nothing changed (the core is pure; the instance only stores its
  result after the core returned), the instance stays usable.
- every other instance method can fail only by raising (pythonfmu ignores return values), and
  ``raise_to_host`` offsets the references pythonfmu drops when a callback raises, so the
  instance stays usable and freeing or resetting it is safe.
- an exception while the instance is writing its own state (storing a step's result, restoring
  a validated FMU state) could leave it half-written: the instance then logs one fatal message
  and refuses every later call except fmi2Reset and fmi2FreeInstance.
- the class methods cannot fail safely at all (pythonfmu then drops references of an instance
  the class cannot name), so ``_fmu_state_from_bytes`` never raises: a blob that is not a state
  of this model decodes to a refused state, and ``fmi2SetFMUstate`` of it is refused naming why.

Status codes, as the native controller returns them: a bad call sequence, value reference,
time, parameter or FMU state gives ``fmi2Error`` (the instance unchanged, the call may be
retried), bad inputs to a step ``fmi2Discard``, a half-written instance ``fmi2Fatal``.
pythonfmu 0.7.0 itself can only say ``fmi2Discard`` (``do_step`` returned False) or
``fmi2Fatal`` (a callback raised): the glue names the status through the C loader in front of
pythonfmu's binary (``tdpaRequestStatus`` of ``tdpa/build/pyhost_shim.c``), which returns it. Where
that loader is absent (an FMU built without a C compiler), pythonfmu's two codes remain.

Time: the instance keeps its own time, the ``startTime`` of ``fmi2SetupExperiment``, then the
``currentCommunicationPoint + communicationStepSize`` of each accepted step, saved and restored
with the FMU state. ``fmi2DoStep`` at any other ``currentCommunicationPoint`` (relative tolerance
``TIME_TOLERANCE``; the native C FMU uses the same rule) is refused (``fmi2Error``) naming both
times.

Other pythonfmu 0.7.0 behaviour this relies on (checked with fmpy 0.3.32):
- ``self.log`` messages reach the host only when pythonfmu's instance has ``loggingOn``: the C
  loader always instantiates it so and filters itself (errors and warnings always reach the host).
- ``fmi2Reset`` re-runs ``__init__``: the instance is as after ``fmi2Instantiate``, parameters
  back to their start values; the host reapplies its parameters (fmpy's ``simulate_fmu`` does).
- At every ``fmi2Instantiate`` the wrapper re-executes the adapter's source in the module's
  namespace and then (a) keeps a list of the MRO of every class the source defines, never
  released, and (b) releases one reference to the module's dict it does not own. A class
  created anew at each instantiation therefore leaked (about 18 KB a cycle with its methods),
  and its methods' references to the dict were what kept (b) from freeing the dict.
  ``keep_first_class`` binds the name back to the class of the first import and restores the
  dict's reference, so only pythonfmu's own small leak remains (about 2.5 KB a cycle, README).
- pythonfmu adds the resources folder to ``sys.path`` at every ``fmi2Instantiate``;
  ``_drop_repeated_path`` keeps one entry.
- pythonfmu frees its interpreter handle twice at process exit (heap corruption, sometimes an
  abort after the host's work is done); ``finalize_binary_at_exit`` releases it first.
"""
from __future__ import annotations

import atexit
import ctypes
import functools
import importlib.util
import json
import math
import os
import struct
import sys
import threading
import types
import zlib
from abc import abstractmethod
from pathlib import Path
from typing import NoReturn

from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

__all__ = ["CheckedSlave", "DefaultExperiment", "FmiCallSequenceError", "STATE_MAGIC", "STATE_VERSION",
           "TIME_TOLERANCE", "pack_state", "unpack_state",
           "interface_tables", "keep_first_class", "load_bundled", "raise_to_host", "time_mismatch"]

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
# version of the FMU state blob (kind, version, time, variables, core); another version is refused
STATE_VERSION = 1
# a serialised FMU state: this magic, the JSON's length and CRC-32 (little-endian u32 each), the
# JSON; a CRC-32 detects every single-bit and burst error up to 32 bits
STATE_MAGIC = b"TDPAPYS\0"
_STATE_HEADER = struct.Struct("<8sII")
# currentCommunicationPoint must be the instance's time to this relative tolerance (the native C
# FMU uses the same rule): wide enough for hosts that compute the time from integer nanoseconds
# (libcosim) or as t0 + k h, far below any step
TIME_TOLERANCE = 1e-9


class FmiCallSequenceError(RuntimeError):
    """An FMI function was called in a state where FMI 2.0 does not allow it."""


class _Refused(Exception):
    """A call refused with a message that is already logged."""


def load_bundled(adapter_file: str, file_name: str, role: str) -> types.ModuleType:
    """Load ``file_name``, bundled next to ``adapter_file``, as ``_<Model>_<role>``.

    By path, so the FMU runs its own bundled copy rather than whatever the host can import; under
    a name private to this FMU, so other FMUs may bundle modules of the same file name; put in
    ``sys.modules`` before it runs because ``dataclasses`` looks the module up there.
    """
    model = Path(adapter_file).stem
    spec = importlib.util.spec_from_file_location(f"_{model}_{role}", Path(adapter_file).with_name(file_name))
    module = sys.modules[spec.name] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def keep_first_class(namespace: dict, cls: type) -> type:
    """The model class to bind to ``cls.__name__``: ``cls`` at the first import, the class of
    the first import when pythonfmu re-executes the source at a later ``fmi2Instantiate``.

    ``namespace`` is the adapter's ``globals()``: the module's dict, which on a re-execution
    already holds the first class (the new one lives in pythonfmu's separate locals). A
    re-execution also gives back the dict reference pythonfmu releases without owning it.
    """
    first = namespace.get(cls.__name__)
    if first is None or first is cls:
        return cls
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))
    return first


def interface_tables(variables) -> tuple[dict[str, str], tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """``(UNITS, INPUT_NAMES, PARAMETER_NAMES, OUTPUT_NAMES)`` of a ``VARIABLES`` table of
    ``(name, type, causality, unit, description)`` rows; the units are those of the Reals."""
    units = {name: unit for name, kind, _, unit, _ in variables if kind == "Real"}
    names = {c: tuple(name for name, _, causality, _, _ in variables if causality == c)
             for c in ("input", "parameter", "output")}
    return units, names["input"], names["parameter"], names["output"]


def time_mismatch(time: float, current: float) -> bool:
    """Whether ``currentCommunicationPoint = current`` is not the instance's ``time``:
    ``|current - time| > TIME_TOLERANCE * max(1, |time|)`` (NaN never matches)."""
    return not abs(current - time) <= TIME_TOLERANCE * max(1.0, abs(time))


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


def status_channel(resources, model_identifier: str):
    """The C loader's ``tdpaRequestStatus(status)`` in this FMU's library (see the module
    docstring), or ``None`` where the FMU has no loader (pythonfmu's own status codes)."""
    if not resources or not sys.platform.startswith("linux"):
        return None
    path = str(Path(resources).resolve().parent / "binaries" / "linux64" / f"{model_identifier}.so")
    if path not in _STATUS_CHANNELS:
        try:
            request = ctypes.CDLL(path, mode=os.RTLD_NOW | os.RTLD_NOLOAD).tdpaRequestStatus
        except (OSError, AttributeError):
            request = None
        else:
            request.restype, request.argtypes = None, [ctypes.c_int]
        _STATUS_CHANNELS[path] = request
    return _STATUS_CHANNELS[path]


_STATUS_CHANNELS: dict = {}


def raise_to_host(instance, err: BaseException) -> NoReturn:
    """Raise ``err`` out of a pythonfmu callback so the call fails, without a later crash.

    pythonfmu 0.7.0 drops one reference to the instance, its class and its log queue when a
    callback raises, and drops them again in fmi2FreeInstance or fmi2Reset: a refused instance
    would be freed twice and crash the host. One extra reference each restores the balance.
    """
    for obj in (instance, instance.log_queue, type(instance)):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
    raise err


def _guarded(fmi_function: str, *, step: bool = False):
    """Wrap a method pythonfmu calls: every exception is logged and fails the call safely (see
    the module docstring); after a fatal error every call is refused."""

    def decorate(method):
        @functools.wraps(method)
        def wrapper(self, *args):
            try:
                if self._fatal is not None:
                    raise self._refusal(f"{self._name}: {fmi_function} refused: the instance is unusable after "
                                        f"the fatal error in {self._fatal}; free or reset it")
                return method(self, *args)
            except BaseException as err:  # noqa: BLE001 - nothing may escape into pythonfmu's C++
                fatal = self._writing and not isinstance(err, _Refused)
                self._writing = False
                if fatal:
                    self._fatal = fmi_function
                    self._log_status(f"{self._name}: {fmi_function} failed: {type(err).__name__}: {err}; the "
                                     f"instance may be half-written and refuses every further call", Fmi2Status.fatal)
                elif not isinstance(err, _Refused):
                    # a step stores nothing before its core returned; a setter may have set some values
                    what = "nothing was changed" if step else "the instance stays usable"
                    self._log_status(f"{self._name}: {fmi_function} failed: {type(err).__name__}: {err}; {what}",
                                     Fmi2Status.discard if step else Fmi2Status.error)
                if step and not fatal:
                    return False
                raise_to_host(self, err if isinstance(err, Exception) else _Refused(repr(err)))
        return wrapper

    return decorate


class CheckedSlave(Fmi2Slave):
    """An ``Fmi2Slave`` that does the FMI work for a core; see the module docstring.

    The adapter sets the class attributes ``VARIABLES`` (its interface table), optionally
    ``STEP_WARNING`` (``("above", h)``: warn once for a step longer than ``h``; ``("differs", h)``:
    warn once for a step other than ``h``), and implements the hooks. Messages name the model by
    its class name.
    """

    VARIABLES: tuple = ()
    STEP_WARNING: tuple | None = None

    def __init__(self, **kwargs):
        self._fatal = None  # the FMI function whose failure made this instance unusable
        self._writing = False  # storing a result: an exception now leaves the instance unusable
        super().__init__(**kwargs)
        self._name = type(self).__name__
        self._request_status = status_channel(self.resources, self._name)
        # FMI 2.0 state of this instance: instantiated -> initialization -> step -> terminated
        # (fmi2Reset re-runs __init__)
        self._fmi_state = "instantiated"
        self._time = 0.0
        self._step_warned = False
        try:
            self._set_up()
        except BaseException as err:  # noqa: BLE001 - an exception here would corrupt pythonfmu's fmi2Reset
            self._fatal = "fmi2Instantiate"
            self._log_status(f"{self._name}: fmi2Instantiate failed: {type(err).__name__}: {err}; the instance refuses "
                     f"every further call", Fmi2Status.fatal)

    def _set_up(self):
        _, self._input_names, self._parameter_names, self._output_names = interface_tables(self.VARIABLES)
        for name, kind, causality, _, _ in self.VARIABLES:
            if causality == "input":
                setattr(self, name, False if kind == "Boolean" else (0 if kind == "Integer" else 0.0))
        for name, value in self._default_parameters().items():
            setattr(self, name, value)
        self._params = self._make_params({name: getattr(self, name) for name in self._parameter_names})
        self._state, outputs = self._initial(self._params)
        self._publish(outputs)
        self._register_variables(self.VARIABLES)
        finalize_binary_at_exit(self.resources, self._name)
        _drop_repeated_path(self.resources)

    # ------------------------------------------------------------------ adapter hooks

    @abstractmethod
    def _default_parameters(self) -> dict:
        """``{name: start value}`` of every parameter."""

    @abstractmethod
    def _make_params(self, values: dict):
        """The core's validated parameter object for ``{name: value}``, or raise the core's
        parameter error (a ``ValueError`` naming the parameter and value)."""

    @abstractmethod
    def _initial(self, params) -> tuple:
        """``(state, outputs)`` of the core right after initialisation."""

    @abstractmethod
    def _core_step(self, params, state, inputs: dict, step_size: float) -> tuple:
        """``(state, outputs)`` after one step, or raise the core's input error (a ``ValueError``);
        must not modify ``state``."""

    @abstractmethod
    def _state_from_dict(self, params, saved: dict):
        """The core state saved by ``to_dict()``, checked against ``params`` (raise ``ValueError``)."""

    # ------------------------------------------------------------------ variables

    def _register_variables(self, variables):
        """Register the ``(name, type, causality, unit, description)`` rows of ``variables``.

        Outputs are registered ``initial="exact"`` and, unless Real, discrete; parameters are
        fixed. ``tdpa build`` then declares the outputs computed from parameters
        ``initial="calculated"`` with their InitialUnknowns (pythonfmu writes none).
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
        self._variable_kinds = {name: kind for name, kind, *_ in variables}
        # the call-sequence checks use frozensets of value references, so the common case,
        # inputs set and outputs read every step, costs two set look-ups per call
        self._vrs_of_type = {kind: frozenset(vr for vr, v in self.vars.items() if isinstance(v, cls))
                             for kind, cls in _TYPES.items()}
        self._input_vrs = frozenset(vr for vr, v in self.vars.items() if v.name in self._input_names)

    def _publish(self, outputs):
        for name in self._output_names:
            setattr(self, name, getattr(outputs, name))

    def _follow_parameters(self, function: str) -> None:
        """Before fmi2ExitInitializationMode the outputs are those of the parameters as set: the
        outputs computed from parameters are ``initial="calculated"`` (tdpa.build.model_structure)."""
        if self._fmi_state not in ("instantiated", "initialization"):
            return
        try:
            params = self._make_params({name: getattr(self, name) for name in self._parameter_names})
        except ValueError as err:
            raise self._refusal(f"{self._name}: {function} refused: the outputs follow the parameters before "
                                f"fmi2ExitInitializationMode, and {err}") from None
        self._publish(self._initial(params)[1])

    # ------------------------------------------------------------------ failing a call

    def _log_status(self, message: str, status) -> None:
        """Log ``message`` with ``status`` and make it the status of the call under way."""
        self.log(message, status, f"logStatus{status.name.capitalize()}")
        if self._request_status is not None:
            self._request_status(int(status))

    def _refusal(self, message: str, status=Fmi2Status.error) -> _Refused:
        """Log ``message``, make ``status`` the call's status; returns the exception that fails
        the call (raise it)."""
        self._log_status(message, status)
        return _Refused(message)

    def _check_vrs(self, function: str, kind: str, vrs):
        if not self._vrs_of_type.get(kind, frozenset()).issuperset(vrs):
            unknown = [vr for vr in vrs if vr not in self.vars]
            what = (f"unknown value reference {unknown[0]!r}" if unknown else
                    f"{', '.join(self.vars[vr].name for vr in vrs if vr not in self._vrs_of_type.get(kind, ()))} "
                    f"is not of type {kind}")
            raise self._refusal(f"{self._name}: {function} refused: {what}")

    def _check_set(self, function: str, kind: str, vrs, values):
        self._check_vrs(function, kind, vrs)
        if len(values) != len(vrs):
            raise self._refusal(f"{self._name}: {function} refused: {len(vrs)} value references but "
                                f"{len(values)} values")
        if self._fmi_state in ("step", "terminated") and not self._input_vrs.issuperset(vrs):
            fixed = ", ".join(self.vars[vr].name for vr in vrs if vr not in self._input_vrs)
            raise self._refusal(f"{self._name}: {function} refused: {fixed} cannot be set after "
                                f"fmi2ExitInitializationMode (fixed parameter; FMI 2.0 allows only inputs and "
                                f"tunable parameters then)")

    # ------------------------------------------------------------------ FMI functions

    @_guarded("fmi2SetReal")
    def set_real(self, vrs, values) -> None:
        self._check_set("fmi2SetReal", "Real", vrs, values)
        super().set_real(vrs, values)

    @_guarded("fmi2SetInteger")
    def set_integer(self, vrs, values) -> None:
        self._check_set("fmi2SetInteger", "Integer", vrs, values)
        super().set_integer(vrs, values)

    @_guarded("fmi2SetBoolean")
    def set_boolean(self, vrs, values) -> None:
        self._check_set("fmi2SetBoolean", "Boolean", vrs, values)
        super().set_boolean(vrs, values)

    @_guarded("fmi2SetString")
    def set_string(self, vrs, values) -> None:
        self._check_vrs("fmi2SetString", "String", vrs)

    @_guarded("fmi2GetReal")
    def get_real(self, vrs) -> list[float]:
        self._check_vrs("fmi2GetReal", "Real", vrs)
        self._follow_parameters("fmi2GetReal")
        return super().get_real(vrs)

    @_guarded("fmi2GetInteger")
    def get_integer(self, vrs) -> list[int]:
        self._check_vrs("fmi2GetInteger", "Integer", vrs)
        self._follow_parameters("fmi2GetInteger")
        return super().get_integer(vrs)

    @_guarded("fmi2GetBoolean")
    def get_boolean(self, vrs) -> list[bool]:
        self._check_vrs("fmi2GetBoolean", "Boolean", vrs)
        self._follow_parameters("fmi2GetBoolean")
        return super().get_boolean(vrs)

    @_guarded("fmi2GetString")
    def get_string(self, vrs) -> list[str]:
        self._check_vrs("fmi2GetString", "String", vrs)
        return []

    @_guarded("fmi2SetupExperiment")
    def setup_experiment(self, start_time, stop_time=None, tolerance=None) -> None:
        if self._fmi_state != "instantiated":
            raise self._refusal(f"{self._name}: fmi2SetupExperiment refused: the instance is in "
                                f"{self._fmi_state} mode; it is allowed only after fmi2Instantiate or fmi2Reset")
        if not math.isfinite(start_time):
            raise self._refusal(f"{self._name}: fmi2SetupExperiment refused: startTime = {start_time!r} s "
                                f"is not a finite number")
        self._time = float(start_time)

    @_guarded("fmi2EnterInitializationMode")
    def enter_initialization_mode(self) -> None:
        if self._fmi_state != "instantiated":
            raise self._refusal(f"{self._name}: fmi2EnterInitializationMode refused: the instance is in "
                                f"{self._fmi_state} mode; it is allowed only after fmi2Instantiate or fmi2Reset")
        self._fmi_state = "initialization"

    @_guarded("fmi2ExitInitializationMode")
    def exit_initialization_mode(self) -> None:
        if self._fmi_state != "initialization":
            raise self._refusal(f"{self._name}: fmi2ExitInitializationMode refused: the instance is in "
                                f"{self._fmi_state} mode, not initialization mode")
        try:
            params = self._make_params({name: getattr(self, name) for name in self._parameter_names})
        except ValueError as err:
            # fmi2Error: the instance stays in initialization mode, and good parameters may be set
            # and tried again
            raise self._refusal(f"{self._name} refused its parameters: {err}") from None
        state, outputs = self._initial(params)
        self._writing = True
        self._params, self._state = params, state
        self._publish(outputs)
        self._fmi_state = "step"
        self._writing = False

    @_guarded("fmi2Terminate")
    def terminate(self) -> None:
        self._fmi_state = "terminated"

    @_guarded("fmi2DoStep", step=True)
    def do_step(self, current_time, step_size) -> bool:
        where = f"{self._name}: fmi2DoStep at t = {current_time!r} s"
        if self._fmi_state != "step":
            raise self._refusal(f"{where} refused: the instance is in {self._fmi_state} mode; fmi2DoStep is "
                                f"allowed only after fmi2ExitInitializationMode and before fmi2Terminate")
        if time_mismatch(self._time, current_time):
            raise self._refusal(f"{where} refused: currentCommunicationPoint = {current_time!r} s is not the "
                                f"instance's time {self._time!r} s (the end of its last accepted step)")
        if not math.isfinite(current_time + step_size):
            raise self._refusal(f"{where} refused: communicationStepSize = {step_size!r} s would end the step "
                                f"at t = {current_time + step_size!r} s")
        try:
            state, outputs = self._core_step(self._params, self._state,
                                             {name: getattr(self, name) for name in self._input_names}, step_size)
        except ValueError as err:
            # fmi2Discard: the state is untouched and the host may retry with good inputs
            raise self._refusal(f"{where} refused: {err}", Fmi2Status.discard) from None
        self._writing = True
        self._state = state
        self._publish(outputs)
        self._time = current_time + step_size
        self._writing = False
        self._warn_step_size(step_size)
        return True

    def _warn_step_size(self, step_size: float) -> None:
        if self.STEP_WARNING is None or self._step_warned:
            return
        rule, h = self.STEP_WARNING
        if rule == "above" and step_size > h:
            why = (f"is above {h!r} s, where the sampled loop no longer stands for the device's "
                   f"{1.0 / h:g} Hz controller")
        elif rule == "differs" and not math.isclose(step_size, h, rel_tol=TIME_TOLERANCE):
            why = (f"differs from the default experiment's {h!r} s: the reset duration tau and the PO's "
                   f"dT follow the step size")
        else:
            return
        self._step_warned = True
        self._log_status(f"{self._name}: communication step size {step_size!r} s {why} (warned once)",
                         Fmi2Status.warning)

    # ------------------------------------------------------------------ FMU state
    # a plain JSON-able dict: the model's kind, the blob version, the instance's time, all
    # variables (parameters, inputs, outputs) and the core's whole state

    @_guarded("fmi2GetFMUstate")
    def _get_fmu_state(self):
        return {"kind": self._name, "version": STATE_VERSION, "time": self._time,
                "variables": {name: getattr(self, name) for name in self._variable_names},
                "core": self._state.to_dict()}

    @_guarded("fmi2SetFMUstate")
    def _set_fmu_state(self, state):
        # validate everything first: nothing is written unless the whole state is good
        try:
            time, values, params, core_state = self._checked_state(state)
        except ValueError as err:
            raise self._refusal(f"{self._name}: fmi2SetFMUstate refused: {err}; nothing was changed") from None
        self._writing = True
        for name, value in values.items():
            setattr(self, name, value)
        self._params, self._state, self._time = params, core_state, time
        self._writing = False

    def _checked_state(self, state):
        if not isinstance(state, dict):
            raise ValueError(f"the state is a {type(state).__name__}, not an FMU state of this model")
        if "refused" in state:
            raise ValueError(state["refused"])
        kind = state.get("kind")
        if kind != self._name:
            raise ValueError(f"the state is of kind {kind!r}, not {self._name!r}")
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"state version {state.get('version')!r} is not {STATE_VERSION}")
        time = state.get("time")
        if isinstance(time, bool) or not isinstance(time, (int, float)) or not math.isfinite(time):
            raise ValueError(f"time = {time!r} is not a finite number")
        values = state.get("variables")
        if not isinstance(values, dict) or set(values) != set(self._variable_names):
            missing = set(self._variable_names) - set(values or ())
            extra = set(values or ()) - set(self._variable_names)
            raise ValueError(f"the variables do not match the model (missing {sorted(missing)}, "
                             f"unknown {sorted(extra)})")
        for name, value in values.items():
            kind = self._variable_kinds[name]
            ok = (isinstance(value, bool) if kind == "Boolean" else
                  not isinstance(value, bool) and isinstance(value, int if kind == "Integer" else (int, float)))
            if not ok:
                raise ValueError(f"variable {name} = {value!r} is not a {kind}")
        params = self._make_params({name: values[name] for name in self._parameter_names})
        saved = state.get("core")
        template = self._state.to_dict()
        if not isinstance(saved, dict) or set(saved) != set(template):
            raise ValueError("the core state does not have the fields of this model's core")
        for name, value in saved.items():
            expected = template[name]
            if isinstance(expected, bool):
                ok = isinstance(value, bool)
            elif isinstance(expected, int):
                ok = isinstance(value, int) and not isinstance(value, bool)
            elif isinstance(expected, float):
                ok = _is_finite_number(value)
            else:  # a list of finite numbers (the plant's delay line)
                ok = isinstance(value, list) and all(_is_finite_number(v) for v in value)
            if not ok:
                raise ValueError(f"core state field {name} = {value!r} is not of the type of {expected!r}")
        return float(time), values, params, self._state_from_dict(params, saved)

    @classmethod
    def _fmu_state_to_bytes(cls, state) -> bytes:
        # called on the class: must not raise (see the module docstring)
        try:
            return pack_state(state)
        except BaseException as err:  # noqa: BLE001
            return pack_state({"refused": f"the state could not be serialised ({type(err).__name__}: {err})"})

    @classmethod
    def _fmu_state_from_bytes(cls, state) -> dict:
        # called on the class: must not raise (see the module docstring); fmi2SetFMUstate refuses
        # what is not a state of this model, naming why
        try:
            return unpack_state(state)
        except BaseException as err:  # noqa: BLE001
            return {"refused": f"the serialised state is not one of {cls.__name__} ({err})"}


def pack_state(state: dict) -> bytes:
    """The serialised FMU state: the header (:data:`STATE_MAGIC`, the JSON's length and CRC-32)
    and ``state`` as JSON."""
    payload = json.dumps(state).encode("utf-8")
    return _STATE_HEADER.pack(STATE_MAGIC, len(payload), zlib.crc32(payload)) + payload


def unpack_state(blob) -> dict:
    """The state dict :func:`pack_state` made into ``blob``; ``ValueError`` naming what is wrong."""
    data = bytes(blob)
    if len(data) < _STATE_HEADER.size or data[:len(STATE_MAGIC)] != STATE_MAGIC:
        raise ValueError(f"no {STATE_MAGIC!r} header")
    _, length, crc = _STATE_HEADER.unpack_from(data)
    payload = data[_STATE_HEADER.size:]
    if length != len(payload):
        raise ValueError(f"{len(payload)} bytes follow the header, which says {length}: truncated or corrupt")
    if zlib.crc32(payload) != crc:
        raise ValueError("its checksum does not match: corrupt")
    try:
        decoded = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"not JSON ({err})") from None
    if not isinstance(decoded, dict):
        raise ValueError("not a JSON object")
    return decoded


def _drop_repeated_path(resources) -> None:
    """pythonfmu 0.7.0 puts the resources folder at the front of ``sys.path`` at every
    ``fmi2Instantiate`` and never takes it out: keep its first entry only, so that ``sys.path``
    (which every import searches) does not grow by one folder per instantiation."""
    if not resources:
        return
    keep = []
    seen = False
    for entry in sys.path:
        if entry == resources:
            if seen:
                continue
            seen = True
        keep.append(entry)
    if len(keep) != len(sys.path):
        sys.path[:] = keep


def _is_finite_number(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
