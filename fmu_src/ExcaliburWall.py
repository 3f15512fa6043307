"""FMI 2.0 co-simulation adapter of the Excalibur axis + hand + haptic controller + virtual wall.

A thin pythonfmu shell around ``tdpa_excalibur_core`` (all the physics lives there; the
parameters, their units and descriptions come from its ``PARAMETER_SPECS``). Every
``fmi2DoStep`` advances the plant over the given communication step with ``f_cmd`` held.

pythonfmu 0.7.0 behaviour this adapter relies on: see ``PassivityController.py`` (do_step False ->
fmi2Discard with the instance still usable, exceptions -> fmi2Fatal, exit_initialization_mode can
only fail by raising and ``_raise_to_host`` offsets the wrapper's reference miscount, log messages
need ``loggingOn``, fmi2Reset re-runs ``__init__`` so the host reapplies its parameters).
"""
from __future__ import annotations

import dataclasses
import ctypes
import importlib.util
import sys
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
PARAMETER_NAMES = tuple(s.fmu_name for s in _core.PARAMETER_SPECS)
OUTPUT_NAMES = tuple(name for name, *_ in OUTPUTS)
_CORE_OUTPUTS = tuple(f.name for f in dataclasses.fields(_core.PlantOutputs))
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


class ExcaliburWall(Fmi2Slave):

    author = "tdpa-fmu"
    description = "One axis of the Excalibur haptic device with a hand model, haptic controller and a sampled virtual wall (Kim & Hannaford 2001, Sec. IV)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=DEFAULT_STEP)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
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

    def do_step(self, current_time, step_size):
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
