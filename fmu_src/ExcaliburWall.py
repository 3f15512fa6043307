"""FMI 2.0 co-simulation adapter of the Excalibur axis + hand + haptic controller + virtual wall.

A thin pythonfmu shell around ``tdpa_excalibur_core`` (all the physics lives there; the
parameters, their units and descriptions come from its ``PARAMETER_SPECS``). Every
``fmi2DoStep`` advances the plant over the given communication step with ``f_cmd`` held. The
FMI glue (variable registration, FMI 2.0 call-sequence checks, FMU state, failing a call safely,
the exit-time release of pythonfmu's interpreter handle) is ``tdpa_fmi_glue``, whose docstring
lists the pythonfmu 0.7.0 behaviour it relies on; the loading below is as in
``PassivityController.py``.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from pythonfmu import DefaultExperiment


def _load(file_name: str, role: str):
    """Load ``file_name``, bundled next to this file, as ``_ExcaliburWall_<role>`` (by path, under
    a name private to this FMU, in ``sys.modules`` before it runs: see ``PassivityController``)."""
    spec = importlib.util.spec_from_file_location(f"_ExcaliburWall_{role}", Path(__file__).with_name(file_name))
    module = sys.modules[spec.name] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# pythonfmu re-executes this file at every fmi2Instantiate, maybe after the host deleted the
# extraction folder __file__ points into: keep what was loaded first (see PassivityController)
_glue = globals().get("_glue") or _load("tdpa_fmi_glue.py", "glue")
_core = globals().get("_core") or _load("tdpa_excalibur_core.py", "core")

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
    ("f_reset_noise", "Real", "N", "Noise for the controller's reset rule (input f_reset_noise): reset_noise times a seeded uniform sequence; 0 by default"),
)
INPUTS = (("f_cmd", "Real", "N", "Force the controller wants displayed (positive pushes the device out of the wall)"),)
PARAMETERS = tuple((s.fmu_name, s.kind, s.unit, f"{s.description} (source: {s.source})")
                   for s in _core.PARAMETER_SPECS)
# (name, type, causality, unit, description): the FMU's public interface; build.py reads the units
VARIABLES = tuple((n, k, "input", u, d) for n, k, u, d in INPUTS) \
    + tuple((n, k, "output", u, d) for n, k, u, d in OUTPUTS) \
    + tuple((n, k, "parameter", u, d) for n, k, u, d in PARAMETERS)
UNITS, INPUT_NAMES, PARAMETER_NAMES, OUTPUT_NAMES = _glue.interface_tables(VARIABLES)

# pythonfmu's wrapper finds the model class by the text "class X(Fmi2Slave):" in this file
Fmi2Slave = _glue.CheckedSlave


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
        self._publish(_core.outputs_of(self._params, self._state))
        self._register_variables(VARIABLES)

    def _publish(self, out):
        for name in OUTPUT_NAMES:
            setattr(self, name, getattr(out, name))

    def _params_from_variables(self):
        return _core.ExcaliburParams.from_fmu_values({name: getattr(self, name) for name in PARAMETER_NAMES})

    def exit_initialization_mode(self):
        try:
            self._params = self._params_from_variables().validate()
        except _core.PlantParameterError as err:
            # raising is the only way to fail this call (pythonfmu ignores the return value): fmi2Fatal
            self._refuse(f"ExcaliburWall refused its parameters: {err}", err)
        self._state = _core.initial_state(self._params, DEFAULT_STEP)
        self._publish(_core.outputs_of(self._params, self._state))
        super().exit_initialization_mode()

    def do_step(self, current_time, step_size):
        if not self._may_step(current_time):
            return False
        try:
            state, out = _core.plant_step(self._params, self._state, f_cmd=self.f_cmd, h=step_size)
        except _core.PlantInputError as err:
            # fmi2Discard: the state is untouched and the host may retry with good inputs
            return self._discard(f"ExcaliburWall step at t = {current_time!r} s refused: {err}")
        self._state = state
        self._publish(out)
        return True

    def _save_core(self):
        return self._state.to_dict()

    def _restore_core(self, saved):
        self._params = self._params_from_variables()
        self._state = _core.PlantState.from_dict(saved)
