"""FMI 2.0 co-simulation adapter of the Excalibur axis + hand + haptic controller + virtual wall.

A table around ``tdpa_excalibur_core`` (all the physics lives there; the parameters, their
units, descriptions and ranges come from its ``PARAMETER_SPECS``). Every ``fmi2DoStep``
advances the plant over the given communication step with ``f_cmd`` held; the glue logs one
warning for a step above 10 ms, where the sampled wall no longer stands for the 1 kHz device.
The FMI work is ``tdpa_fmi_glue``'s ``CheckedSlave``; the loading is as in
``PassivityController.py``.
"""
from __future__ import annotations

import importlib.util
import os
import sys

if "_glue" not in globals():
    _spec = importlib.util.spec_from_file_location("_ExcaliburWall_glue",
                                                   os.path.join(os.path.dirname(__file__), "tdpa_fmi_glue.py"))
    _glue = sys.modules[_spec.name] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_glue)
    _core = _glue.load_bundled(__file__, "tdpa_excalibur_core.py", "core")
    # pythonfmu's builder and wrapper look for a subclass of a class named Fmi2Slave
    Fmi2Slave = _glue.CheckedSlave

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
    ("f_reset_noise", "Real", "N", "Noise for the controller's reset rule (input f_reset_noise): "
     "reset_noise times a seeded uniform sequence; 0 by default"),
)
INPUTS = (("f_cmd", "Real", "N", "Force the controller wants displayed (positive pushes the device out of the wall)"),)
PARAMETERS = tuple((s.name, s.kind, s.unit, f"{s.description}{f' [{s.range_text()}]' if s.range_text() else ''} "
                    f"(source: {s.source})") for s in _core.PARAMETER_SPECS)
# (name, type, causality, unit, description): the FMU's public interface; build.py reads the units
VARIABLES = tuple((n, k, "input", u, d) for n, k, u, d in INPUTS) \
    + tuple((n, k, "output", u, d) for n, k, u, d in OUTPUTS) \
    + tuple((n, k, "parameter", u, d) for n, k, u, d in PARAMETERS)
UNITS, INPUT_NAMES, PARAMETER_NAMES, OUTPUT_NAMES = _glue.interface_tables(VARIABLES)
CORE = _core  # the bundled core: tdpa build reads its tables (parameter specs, state, outputs)




def default_parameters() -> dict:
    """``{name: start value}`` of every parameter (the core's ``PARAMETER_SPECS``)."""
    return {s.name: s.default for s in _core.PARAMETER_SPECS}


def make_params(values: dict) -> "_core.ExcaliburParams":
    """The core's validated parameters for ``{name: value}`` (``ValueError`` naming a bad one)."""
    return _core.ExcaliburParams(**values).validate()


def initial(params) -> tuple:
    """``(state, outputs)`` right after initialisation: computed from the parameters (the initial
    position, the measured velocity over ``DEFAULT_STEP``, the forces and energies there)."""
    state = _core.initial_state(params, DEFAULT_STEP)
    return state, _core.outputs_of(params, state)


class ExcaliburWall(Fmi2Slave):

    author = "tdpa-fmu"
    description = ("One axis of the Excalibur haptic device (Adams, Moreyra & Hannaford 1999) with a hand model, "
                   "haptic controller and a sampled virtual wall (Kim & Hannaford 2001, Sec. IV)")
    # 0.5 s at 1 ms: fmpy and fmuCheck then communicate at the device's 1 kHz by default
    default_experiment = _glue.DefaultExperiment(start_time=0.0, stop_time=0.5, step_size=DEFAULT_STEP)
    VARIABLES = VARIABLES
    STEP_WARNING = ("above", 0.01)

    _default_parameters = staticmethod(default_parameters)
    _make_params = staticmethod(make_params)
    _initial = staticmethod(initial)

    def _core_step(self, params, state, inputs, step_size):
        return _core.plant_step(params, state, h=step_size, **inputs)

    def _state_from_dict(self, params, saved):
        if len(saved["f_pending"]) != params.delay_samples:
            raise ValueError(f"the delay line holds {len(saved['f_pending'])} commands, not delay_samples = "
                             f"{params.delay_samples}")
        return _core.PlantState.from_dict(saved)


ExcaliburWall = _glue.keep_first_class(globals(), ExcaliburWall)
