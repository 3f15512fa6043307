"""FMI 2.0 co-simulation adapter of the PO/PC with the Kim & Hannaford reset heuristic.

A thin pythonfmu shell around ``tdpa_passivity_core`` (all the algorithm lives there). Every
``fmi2DoStep`` is one controller sample taken with the inputs currently set and ``dT`` equal to
the communication step size; no time is kept here.

pythonfmu 0.7.0 behaviour this adapter relies on (checked with fmpy 0.3.32):
- ``do_step`` returning False gives ``fmi2Discard`` and the instance stays usable; an exception
  gives ``fmi2Fatal``. Bad inputs therefore return False after logging.
- The return value of ``exit_initialization_mode`` is ignored; only an exception makes the call
  fail, and it then returns ``fmi2Fatal`` (the wrapper maps every Python exception to fatal).
  The wrapper also mis-counts references after an exception, which ``_raise_to_host`` offsets
  so that freeing or resetting a refused instance does not crash the host.
- ``self.log`` messages reach the host only when it instantiated with ``loggingOn``.
- ``fmi2Reset`` re-runs ``__init__``: the instance is as after ``fmi2Instantiate`` (FMI 2.0),
  parameters back to their start values. The host reapplies its parameters before
  ``fmi2ExitInitializationMode``, as fmpy's ``simulate_fmu`` does.
- pythonfmu re-executes this file's source in the module's namespace at every
  ``fmi2Instantiate``: module-level code must not depend on the extraction folder still existing
  (``simulate_fmu`` deletes it after each run), so the core is loaded only once (``_core``).
- pythonfmu frees its interpreter handle twice at process exit (heap corruption, sometimes an
  abort after the host's work is done); ``_finalize_binary_at_exit`` releases it first.
- pythonfmu does not enforce the FMI 2.0 call sequence; this adapter does (see ``_fmi_state``):
  ``fmi2DoStep`` before ``fmi2ExitInitializationMode`` (or after ``fmi2Terminate``) logs an error
  and returns ``fmi2Discard`` (the instance stays usable: initialise it and step again), and
  ``fmi2Set<T>`` of anything but an input after ``fmi2ExitInitializationMode`` (every parameter
  is ``fixed``) logs an error and fails; the setters can only fail by raising, so the host gets
  ``fmi2Fatal`` with the message (via ``_raise_to_host``: freeing the instance is safe). The
  same holds for an unknown value reference or a value of the wrong type in ``fmi2Set<T>`` /
  ``fmi2Get<T>``.
"""
from __future__ import annotations

import atexit
import ctypes
import importlib.util
import os
import sys
import threading
from pathlib import Path

from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


def _load_core():
    """Load the core bundled next to this file under a name private to this FMU.

    A by-path load keeps the FMU on its own bundled copy rather than whatever the host can
    import, and the private name lets other FMUs bundle modules of the same file name. The module
    goes into ``sys.modules`` before it runs because ``dataclasses`` looks it up there.
    """
    name = "_PassivityController_core"
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("tdpa_passivity_core.py"))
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
_DEFAULTS = _core.PassivityParams()

# (name, type, causality, unit, description): the FMU's public interface, in registration order.
# build.py reads the units from here; "1" means dimensionless.
VARIABLES = (
    ("v", "Real", "input", "m/s", "Device velocity v(n)"),
    ("f_ve", "Real", "input", "N", "Virtual environment force f_ve(n) (positive pushes out of the wall)"),
    ("f_hc", "Real", "input", "N", "Haptic controller force f_hc(n), e.g. friction compensation; 0 when absent"),
    ("f_out", "Real", "output", "N", "Force sent to the device: clip(f_ve + f_hc + alpha v, -f_max, f_max)"),
    ("E_obs", "Real", "output", "J", "Passivity observer value after the reset rule of this sample"),
    ("alpha", "Real", "output", "N.s/m", "Passivity controller damping a(n)"),
    ("f_pc", "Real", "output", "N", "PC force actually delivered (after the actuator limit)"),
    ("E_pc", "Real", "output", "J", "Total energy dissipated by the PC"),
    ("E_undelivered", "Real", "output", "J", "Sum of per-sample PC dissipation shortfalls caused by the actuator limit (each stays in the PO)"),
    ("reset_count", "Integer", "output", "1", "Number of reset episodes (rising edges of reset_active)"),
    ("reset_active", "Boolean", "output", "1", "The reset rule fired in this sample"),
    ("pc_enabled", "Boolean", "parameter", "1", "Enable the passivity controller (off: observe only)"),
    ("reset_enabled", "Boolean", "parameter", "1", "Enable the Kim & Hannaford reset rule"),
    ("eps", "Real", "parameter", "N", "Reset rule force threshold: reset when |f_ve| < eps for tau"),
    ("tau", "Real", "parameter", "s", "Reset rule duration (N = round(tau/dT) samples)"),
    ("pairing", "Integer", "parameter", "1", "PO force/velocity pairing: 0 paper (f(n) v(n)), 1 held (f_out(n-1) v(n))"),
    ("reset_mode", "Integer", "parameter", "1", "Reset mode: 0 zero (E = 0, the paper), 1 credit_only (E = min(E, 0))"),
    ("f_max", "Real", "parameter", "N", "Actuator force limit the output is clipped to"),
    ("v_min", "Real", "parameter", "m/s", "The PC is off for |v| <= v_min"),
    ("a_max", "Real", "parameter", "N.s/m", "Cap on the PC damping (default: no cap)"),
)
UNITS = {name: unit for name, kind, _, unit, _ in VARIABLES if kind == "Real"}
INPUT_NAMES = tuple(name for name, _, causality, _, _ in VARIABLES if causality == "input")
PARAMETER_NAMES = tuple(name for name, _, causality, _, _ in VARIABLES if causality == "parameter")
OUTPUT_NAMES = tuple(name for name, _, causality, _, _ in VARIABLES if causality == "output")
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


class FmiCallSequenceError(RuntimeError):
    """An FMI function was called in a state where FMI 2.0 does not allow it."""


class PassivityController(Fmi2Slave):

    author = "tdpa-fmu"
    description = "Time domain passivity observer/controller (series PC, impedance causality) with the Kim & Hannaford (2001) reset heuristic"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=0.001)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # FMI 2.0 state of this instance: instantiated -> initialization -> step -> terminated
        # (fmi2Reset re-runs __init__)
        self._fmi_state = "instantiated"
        _finalize_binary_at_exit(self.resources, type(self).__name__)
        self.v = 0.0
        self.f_ve = 0.0
        self.f_hc = 0.0
        for name in PARAMETER_NAMES:
            setattr(self, name, getattr(_DEFAULTS, name))
        self._params = _DEFAULTS
        self._state = _core.initial_state()
        self._publish_state(self._state)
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

    def _publish_state(self, state):
        """Outputs before the first sample: what the initial state holds, no PC force yet."""
        self.f_out = 0.0
        self.E_obs = state.E_obs
        self.alpha = 0.0
        self.f_pc = 0.0
        self.E_pc = state.E_pc
        self.E_undelivered = state.E_undelivered
        self.reset_count = state.reset_count
        self.reset_active = state.reset_active

    def _params_from_variables(self):
        return _core.PassivityParams(**{name: getattr(self, name) for name in PARAMETER_NAMES})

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
            self._refuse(f"PassivityController: {function} refused: {what}")

    def _check_set(self, function: str, kind: str, vrs):
        self._check_vrs(function, kind, vrs)
        if self._fmi_state in ("step", "terminated") and not self._input_vrs.issuperset(vrs):
            fixed = ", ".join(self.vars[vr].name for vr in vrs if vr not in self._input_vrs)
            self._refuse(f"PassivityController: {function} refused: {fixed} cannot be set after "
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
        except _core.PassivityParameterError as err:
            self.log(f"PassivityController refused its parameters: {err}", Fmi2Status.error)
            # raising is the only way to fail this call in pythonfmu 0.7.0 (the return value is
            # ignored); the host gets fmi2Fatal
            _raise_to_host(self, err)
        self._state = _core.initial_state()
        self._publish_state(self._state)
        self._fmi_state = "step"

    def do_step(self, current_time, step_size):
        if self._fmi_state != "step":
            # False -> fmi2Discard: nothing happened, the instance stays usable
            self.log(f"PassivityController: fmi2DoStep at t = {current_time!r} s refused: the instance is "
                     f"in {self._fmi_state} mode; fmi2DoStep is allowed only after fmi2ExitInitializationMode "
                     f"and before fmi2Terminate", Fmi2Status.error)
            return False
        try:
            state, out = _core.passivity_step(
                self._params, self._state, v=self.v, f_ve=self.f_ve, f_hc=self.f_hc, dt=step_size)
        except _core.PassivityInputError as err:
            # False -> fmi2Discard: the state is untouched and the host may retry with good inputs
            # (an exception would give fmi2Fatal)
            self.log(f"PassivityController step at t = {current_time!r} s refused: {err}", Fmi2Status.error)
            return False
        self._state = state
        for name in OUTPUT_NAMES:
            setattr(self, name, getattr(out, name))
        return True

    # FMU state: all variables (parameters, inputs, outputs) plus the whole core state, as plain
    # JSON-able values (pythonfmu serialises the dict with json).
    def _get_fmu_state(self):
        return {
            "variables": {name: getattr(self, name) for name, *_ in VARIABLES},
            "core": self._state.to_dict(),
        }

    def _set_fmu_state(self, state):
        for name, value in state["variables"].items():
            setattr(self, name, value)
        self._params = self._params_from_variables()
        self._state = _core.PassivityState.from_dict(state["core"])
