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
"""
from __future__ import annotations

import ctypes
import importlib.util
import sys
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


def _raise_to_host(instance, err: Exception):
    """Raise ``err`` out of a pythonfmu callback so the call fails, without a later crash.

    pythonfmu 0.7.0 drops one reference to the instance, its class and its log queue when a
    callback raises, and drops them again in fmi2FreeInstance or fmi2Reset: a refused instance
    would be freed twice and crash the host. One extra reference each restores the balance.
    """
    for obj in (instance, instance.log_queue, type(instance)):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
    raise err


_core = _load_core()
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
PARAMETER_NAMES = tuple(name for name, _, causality, _, _ in VARIABLES if causality == "parameter")
OUTPUT_NAMES = tuple(name for name, _, causality, _, _ in VARIABLES if causality == "output")
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


class PassivityController(Fmi2Slave):

    author = "tdpa-fmu"
    description = "Time domain passivity observer/controller (series PC, impedance causality) with the Kim & Hannaford (2001) reset heuristic"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=0.001)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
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

    def do_step(self, current_time, step_size):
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
