"""FMI 2.0 co-simulation adapter of the teleoperator's slave (``tdpa_slave_core``): a 1-DOF slave
robot with its local position-velocity controller in contact with a stiff wall. Every ``fmi2DoStep``
advances the slave over the communication step with the velocity command held. The FMI work is
``tdpa_fmi_glue``'s ``CheckedSlave``.
"""
from __future__ import annotations

import importlib.util
import os
import sys

if "_glue" not in globals():
    _spec = importlib.util.spec_from_file_location("_SlaveWall_glue",
                                                   os.path.join(os.path.dirname(__file__), "tdpa_fmi_glue.py"))
    _glue = sys.modules[_spec.name] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_glue)
    _core = _glue.load_bundled(__file__, "tdpa_slave_core.py", "core")
    # pythonfmu's builder and wrapper look for a subclass of a class named Fmi2Slave
    Fmi2Slave = _glue.CheckedSlave

INPUTS = (("v_cmd", "Real", "m/s", "Velocity command (from the channel, after the slave-side PC)"),)
OUTPUTS = (
    ("x", "Real", "m", "Sensed slave position, positive into the wall"),
    ("v", "Real", "m/s", "Sensed slave velocity (backward difference)"),
    ("f", "Real", "N", "Local controller force (pushes the slave into the wall; sent back to the master)"),
    ("f_env", "Real", "N", "Force of the wall on the slave (positive pushes out of the wall)"),
    ("x_d", "Real", "m", "Position command: the integral of v_cmd"),
    ("in_contact", "Boolean", "1", "The slave is inside the wall"),
    ("W_ctrl", "Real", "J", "Work of the controller force on the slave since start"),
    ("D_env", "Real", "J", "Energy dissipated by the wall's damper since start"),
)
PARAMETERS = tuple((s.name, s.kind, s.unit, f"{s.description}{f' [{s.range_text()}]' if s.range_text() else ''}")
                   for s in _core.PARAMETER_SPECS)
VARIABLES = tuple((n, k, "input", u, d) for n, k, u, d in INPUTS) \
    + tuple((n, k, "output", u, d) for n, k, u, d in OUTPUTS) \
    + tuple((n, k, "parameter", u, d) for n, k, u, d in PARAMETERS)
UNITS, INPUT_NAMES, PARAMETER_NAMES, OUTPUT_NAMES = _glue.interface_tables(VARIABLES)
CORE = _core  # the bundled core: tdpa build reads its tables (parameter specs, state, outputs)


def default_parameters() -> dict:
    """``{name: start value}`` of every parameter (the defaults of the core's PARAMETER_SPECS)."""
    return {s.name: s.default for s in _core.PARAMETER_SPECS}


def make_params(values: dict) -> "_core.SlaveParams":
    """The core's validated parameters for ``{name: value}`` (``ValueError`` naming a bad one)."""
    return _core.SlaveParams(**values).validate()


def initial(params) -> tuple:
    """``(state, outputs)`` right after initialisation for ``params``."""
    state = _core.initial_state(params)
    return state, _core.outputs_of(params, state)


class SlaveWall(Fmi2Slave):

    author = "tdpa-fmu"
    description = "1-DOF slave robot with a local position-velocity controller in contact with a stiff wall"
    # 0.5 s at 1 ms: 500 communication points, so fmpy (which doubles the step until at most 1000
    # remain) and fmuCheck (500 output points) run it at the 1 ms it samples at
    default_experiment = _glue.DefaultExperiment(start_time=0.0, stop_time=0.5, step_size=0.001)
    VARIABLES = VARIABLES
    STEP_WARNING = ("above", 0.01)

    _default_parameters = staticmethod(default_parameters)
    _make_params = staticmethod(make_params)
    _initial = staticmethod(initial)

    def _core_step(self, params, state, inputs, step_size):
        return _core.slave_step(params, state, h=step_size, **inputs)

    def _state_from_dict(self, params, saved):
        return _core.SlaveState.from_dict(saved)


SlaveWall = _glue.keep_first_class(globals(), SlaveWall)
