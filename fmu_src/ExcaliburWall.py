"""FMI 2.0 co-simulation adapter of the Excalibur axis + hand + haptic controller + virtual wall.

A thin pythonfmu shell around ``tdpa_excalibur_core`` (all the physics lives there; the
parameters, their units and descriptions come from its ``PARAMETER_SPECS``). Every
``fmi2DoStep`` advances the plant over the given communication step with ``f_cmd`` held.

pythonfmu 0.7.0 behaviour this adapter relies on: see ``PassivityController.py`` (do_step False ->
fmi2Discard with the instance still usable, exceptions -> fmi2Fatal, exit_initialization_mode can
only fail by raising and ``_raise_to_host`` offsets the wrapper's reference miscount, log messages
need ``loggingOn``, fmi2Reset re-runs ``__init__`` so the host reapplies its parameters) and
the FMI 2.0 call-sequence checks (``_fmi_state``): ``fmi2DoStep`` outside step mode logs an error
and returns ``fmi2Discard``; ``fmi2Set<T>`` of anything but ``f_cmd`` after
``fmi2ExitInitializationMode`` (every parameter is ``fixed``), an unknown value reference or a
value of the wrong type logs an error and fails with ``fmi2Fatal`` (freeing the instance is safe).
Like the controller it survives pythonfmu's re-execution of this file at every ``fmi2Instantiate``
(the core is loaded once) and releases pythonfmu's interpreter handle before the process exits
(``_finalize_binary_at_exit``).
"""
from __future__ import annotations

import atexit
import ctypes
import dataclasses
import importlib.util
import os
import sys
import threading
from pathlib import Path

from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


def _load_core():
    """Load the core bundled next to this file under a name private to this FMU.

    See ``PassivityController._load_core``: own bundled copy, no clash with other FMUs' modules,
    registered in ``sys.modules`` before it runs for ``dataclasses``.
    """
    name = "_ExcaliburWall_core"
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("tdpa_excalibur_core.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _finalize_binary_at_exit(resources, model_identifier: str) -> bool:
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


_FINALIZED_BINARIES: set = set()


def _raise_to_host(instance, err: Exception):
    """Raise ``err`` out of a pythonfmu callback so the call fails, without a later crash.

    pythonfmu 0.7.0 drops one reference to the instance, its class and its log queue when a
    callback raises, and drops them again in fmi2FreeInstance or fmi2Reset: a refused instance
    would be freed twice and crash the host. One extra reference each restores the balance.
    """
    for obj in (instance, instance.log_queue, type(instance)):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
    raise err


# pythonfmu 0.7.0 re-executes this file's source in this module's namespace at every
# fmi2Instantiate (to find the Fmi2Slave class); by then __file__ may point into an extraction
# folder the host has deleted (fmpy's simulate_fmu removes it after each run), and re-loading
# the core from there fails and crashes the next instantiation. Keep the core loaded first.
_core = globals().get("_core") or _load_core()

# Step assumed for the initial measured velocity (the default experiment's): FMI gives the step
# size only with the first fmi2DoStep, which then uses the step it is given.
DEFAULT_STEP = 0.001

# (name, type, unit, description) of the outputs, in registration order; "1" = dimensionless.
OUTPUTS = (
    ("x", "Real", "m", "Measured (encoder-quantised) position, positive into the wall"),
    ("v", "Real", "m/s", "Measured velocity: backward difference of x over the step"),
    ("f_ve", "Real", "N", "Virtual environment force from the sampled position (positive pushes out of the wall)"),
    ("f_hc", "Real", "N", "Haptic controller force: friction and gravity compensation"),
    ("x_true", "Real", "m", "True position of handle and hand"),
    ("v_true", "Real", "m/s", "True velocity of handle and hand"),
    ("f_applied", "Real", "N", "Force held over the last step after actuator saturation (device feels -f_applied)"),
    ("E_actuator", "Real", "J", "Work done by the actuator on the device since start"),
    ("in_contact", "Boolean", "1", "Measured position is inside the wall"),
    ("W_hand", "Real", "J", "Work done by the hand on the device since start"),
    ("D_damping", "Real", "J", "Energy dissipated by device viscous damping since start"),
    ("D_friction", "Real", "J", "Energy dissipated by Coulomb friction since start"),
    ("E_kinetic", "Real", "J", "Kinetic energy of device + hand"),
)
INPUTS = (("f_cmd", "Real", "N", "Force the controller wants displayed (positive pushes the device out of the wall)"),)
PARAMETERS = tuple((s.fmu_name, s.kind, s.unit, f"{s.description} (source: {s.source})")
                   for s in _core.PARAMETER_SPECS)
# (name, type, causality, unit, description): the FMU's public interface; build.py reads the units
VARIABLES = tuple((n, k, "input", u, d) for n, k, u, d in INPUTS) \
    + tuple((n, k, "output", u, d) for n, k, u, d in OUTPUTS) \
    + tuple((n, k, "parameter", u, d) for n, k, u, d in PARAMETERS)
UNITS = {name: unit for name, kind, _, unit, _ in VARIABLES if kind == "Real"}
INPUT_NAMES = tuple(name for name, *_ in INPUTS)
PARAMETER_NAMES = tuple(s.fmu_name for s in _core.PARAMETER_SPECS)
OUTPUT_NAMES = tuple(name for name, *_ in OUTPUTS)
_CORE_OUTPUTS = tuple(f.name for f in dataclasses.fields(_core.PlantOutputs))
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


class FmiCallSequenceError(RuntimeError):
    """An FMI function was called in a state where FMI 2.0 does not allow it."""


class ExcaliburWall(Fmi2Slave):

    author = "tdpa-fmu"
    description = "One axis of the Excalibur haptic device with a hand model, haptic controller and a sampled virtual wall (Kim & Hannaford 2001, Sec. IV)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=DEFAULT_STEP)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # FMI 2.0 state of this instance: instantiated -> initialization -> step -> terminated
        # (fmi2Reset re-runs __init__)
        self._fmi_state = "instantiated"
        _finalize_binary_at_exit(self.resources, type(self).__name__)
        self.f_cmd = 0.0
        for spec in _core.PARAMETER_SPECS:
            setattr(self, spec.fmu_name, spec.default)
        self._params = self._params_from_variables()
        self._state = _core.initial_state(self._params, DEFAULT_STEP)
        self._publish(self._state)
        for name, kind, causality, _, description in VARIABLES:
            kw = {"causality": getattr(Fmi2Causality, causality), "description": description}
            if causality == "output":
                # pythonfmu writes no InitialUnknowns: exact outputs keep fmpy validate clean
                kw["initial"] = Fmi2Initial.exact
                if kind != "Real":
                    kw["variability"] = Fmi2Variability.discrete
            elif causality == "parameter":
                kw["variability"] = Fmi2Variability.fixed
            self.register_variable(_TYPES[kind](name, **kw))
        self._index_variables()

    def _publish(self, state):
        out = _core.outputs_of(self._params, state)
        for name in _CORE_OUTPUTS:
            setattr(self, name, getattr(out, name))
        self.W_hand = state.W_hand
        self.D_damping = state.D_damping
        self.D_friction = state.D_friction
        self.E_kinetic = state.kinetic_energy(self._params)

    def _params_from_variables(self):
        return _core.ExcaliburParams.from_fmu_values({name: getattr(self, name) for name in PARAMETER_NAMES})

    # ------------------------------------------------------------------ FMI call sequence
    # Checked with frozensets of value references (built in _index_variables) so the common case,
    # inputs set and outputs read every step, costs two set look-ups per call.

    def _index_variables(self):
        by_type = {kind: frozenset(vr for vr, v in self.vars.items() if isinstance(v, cls))
                   for kind, cls in _TYPES.items()}
        self._vrs_of_type = by_type
        self._input_vrs = frozenset(vr for vr, v in self.vars.items() if v.name in INPUT_NAMES)

    def _refuse(self, message: str, err: Exception | None = None):
        self.log(message, Fmi2Status.error)
        _raise_to_host(self, err if err is not None else FmiCallSequenceError(message))

    def _check_vrs(self, function: str, kind: str, vrs):
        if not self._vrs_of_type[kind].issuperset(vrs):
            unknown = [vr for vr in vrs if vr not in self.vars]
            what = (f"unknown value reference {unknown[0]!r}" if unknown else
                    f"{', '.join(self.vars[vr].name for vr in vrs if vr not in self._vrs_of_type[kind])} "
                    f"is not of type {kind}")
            self._refuse(f"ExcaliburWall: {function} refused: {what}")

    def _check_set(self, function: str, kind: str, vrs):
        self._check_vrs(function, kind, vrs)
        if self._fmi_state in ("step", "terminated") and not self._input_vrs.issuperset(vrs):
            fixed = ", ".join(self.vars[vr].name for vr in vrs if vr not in self._input_vrs)
            self._refuse(f"ExcaliburWall: {function} refused: {fixed} cannot be set after "
                         f"fmi2ExitInitializationMode (fixed parameter; FMI 2.0 allows only inputs and "
                         f"tunable parameters then)")

    def set_real(self, vrs, values):
        self._check_set("fmi2SetReal", "Real", vrs)
        Fmi2Slave.set_real(self, vrs, values)

    def set_integer(self, vrs, values):
        self._check_set("fmi2SetInteger", "Integer", vrs)
        Fmi2Slave.set_integer(self, vrs, values)

    def set_boolean(self, vrs, values):
        self._check_set("fmi2SetBoolean", "Boolean", vrs)
        Fmi2Slave.set_boolean(self, vrs, values)

    def get_real(self, vrs):
        self._check_vrs("fmi2GetReal", "Real", vrs)
        return Fmi2Slave.get_real(self, vrs)

    def get_integer(self, vrs):
        self._check_vrs("fmi2GetInteger", "Integer", vrs)
        return Fmi2Slave.get_integer(self, vrs)

    def get_boolean(self, vrs):
        self._check_vrs("fmi2GetBoolean", "Boolean", vrs)
        return Fmi2Slave.get_boolean(self, vrs)

    def enter_initialization_mode(self):
        self._fmi_state = "initialization"

    def terminate(self):
        self._fmi_state = "terminated"

    # ------------------------------------------------------------------ model

    def exit_initialization_mode(self):
        try:
            self._params = self._params_from_variables().validate()
        except _core.PlantParameterError as err:
            self.log(f"ExcaliburWall refused its parameters: {err}", Fmi2Status.error)
            # raising is the only way to fail this call in pythonfmu 0.7.0 (the return value is
            # ignored); the host gets fmi2Fatal
            _raise_to_host(self, err)
        self._state = _core.initial_state(self._params, DEFAULT_STEP)
        self._publish(self._state)
        self._fmi_state = "step"

    def do_step(self, current_time, step_size):
        if self._fmi_state != "step":
            # False -> fmi2Discard: nothing happened, the instance stays usable
            self.log(f"ExcaliburWall: fmi2DoStep at t = {current_time!r} s refused: the instance is "
                     f"in {self._fmi_state} mode; fmi2DoStep is allowed only after fmi2ExitInitializationMode "
                     f"and before fmi2Terminate", Fmi2Status.error)
            return False
        try:
            state, _ = _core.plant_step(self._params, self._state, f_cmd=self.f_cmd, h=step_size)
        except _core.PlantInputError as err:
            # False -> fmi2Discard: the state is untouched and the host may retry with good inputs
            # (an exception would give fmi2Fatal)
            self.log(f"ExcaliburWall step at t = {current_time!r} s refused: {err}", Fmi2Status.error)
            return False
        self._state = state
        self._publish(state)
        return True

    # FMU state: all variables plus the whole core state, as JSON-able values
    def _get_fmu_state(self):
        return {
            "variables": {name: getattr(self, name) for name, *_ in VARIABLES},
            "core": self._state.to_dict(),
        }

    def _set_fmu_state(self, state):
        for name, value in state["variables"].items():
            setattr(self, name, value)
        self._params = self._params_from_variables()
        self._state = _core.PlantState.from_dict(state["core"])
