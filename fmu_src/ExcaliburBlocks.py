"""FMI 2.0 co-simulation adapter of the 3-axis Excalibur with a hand, a haptic controller and a
virtual environment of axis-aligned stiff blocks.

A table around ``tdpa_excalibur3_core`` (which builds on ``tdpa_excalibur_core``; all the physics
lives there; the parameters come from its ``PARAMETER_SPECS``). Every ``fmi2DoStep`` advances the
three axes over the communication step with ``f_cmd_x``, ``f_cmd_y``, ``f_cmd_z`` held; the glue
logs one warning for a step above 10 ms. The FMI work is ``tdpa_fmi_glue``'s ``CheckedSlave``.
"""
from __future__ import annotations

import importlib.util
import os
import sys

if "_glue" not in globals():
    _spec = importlib.util.spec_from_file_location("_ExcaliburBlocks_glue",
                                                   os.path.join(os.path.dirname(__file__), "tdpa_fmi_glue.py"))
    _glue = sys.modules[_spec.name] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_glue)
    _core = _glue.load_bundled(__file__, "tdpa_excalibur3_core.py", "core")
    Fmi2Slave = _glue.CheckedSlave

DEFAULT_STEP = 0.001  # step assumed for the initial measured velocity (as ExcaliburWall)
AXES = _core.AXES
AXIS_OUTPUTS = (
    ("x", "Real", "m", "Measured (encoder-quantised) position"),
    ("v", "Real", "m/s", "Measured velocity: backward difference of the position over the step"),
    ("f_ve", "Real", "N", "Blocks' force from the sampled position (positive pushes toward negative position)"),
    ("f_hc", "Real", "N", "Haptic controller force: friction and gravity compensation"),
    ("f_reset_noise", "Real", "N", "Noise for the controller's reset rule; 0 by default"),
    ("x_true", "Real", "m", "True position of handle and hand"),
    ("v_true", "Real", "m/s", "True velocity of handle and hand"),
    ("f_applied", "Real", "N", "Force held over the last step after actuator saturation (device feels -f_applied)"),
)
OUTPUTS = (
    ("in_contact", "Boolean", "1", "Measured position is inside a block"),
    ("E_actuator", "Real", "J", "Work done by the actuators on the device since start"),
    ("W_hand", "Real", "J", "Work done by the hand on the device since start"),
    ("D_damping", "Real", "J", "Energy dissipated by the axes' viscous damping since start"),
    ("D_friction", "Real", "J", "Energy dissipated by the axes' Coulomb friction since start"),
    ("E_kinetic", "Real", "J", "Kinetic energy of device + hand"),
)
PARAMETERS = tuple((s.name, s.kind, s.unit, f"{s.description}{f' [{s.range_text()}]' if s.range_text() else ''} "
                    f"(source: {s.source})") for s in _core.PARAMETER_SPECS)
VARIABLES = tuple((f"f_cmd_{a}", "Real", "input", "N", f"Force the controller wants displayed ({a})") for a in AXES) \
    + tuple((f"{n}_{a}", k, "output", u, f"{d} ({a})") for n, k, u, d in AXIS_OUTPUTS for a in AXES) \
    + tuple((n, k, "output", u, d) for n, k, u, d in OUTPUTS) \
    + tuple((n, k, "parameter", u, d) for n, k, u, d in PARAMETERS)
UNITS, INPUT_NAMES, PARAMETER_NAMES, OUTPUT_NAMES = _glue.interface_tables(VARIABLES)
CORE = _core  # the bundled core: tdpa build reads its tables (parameter specs, state, outputs)


class _Outputs:
    """The core's outputs under the FMU's output names."""

    def __init__(self, outputs):
        self.__dict__.update(outputs.as_fmu_outputs())


def default_parameters() -> dict:
    """``{name: start value}`` of every parameter (the core's ``PARAMETER_SPECS``)."""
    return {s.name: s.default for s in _core.PARAMETER_SPECS}


def make_params(values: dict) -> "_core.Excalibur3Params":
    """The core's validated parameters for ``{name: value}`` (``ValueError`` naming a bad one)."""
    return _core.Excalibur3Params(**values).validate()


def initial(params) -> tuple:
    """``(state, outputs)`` right after initialisation: computed from the parameters (the start
    position, the measured velocity over ``DEFAULT_STEP``, the blocks' forces there)."""
    state = _core.initial_state(params, DEFAULT_STEP)
    return state, _Outputs(_core.outputs_of(params, state))


class ExcaliburBlocks(Fmi2Slave):

    author = "tdpa-fmu"
    description = ("The 3 axes of the Excalibur haptic device with a hand model, haptic controller and virtual "
                   "Lego-like blocks (Kim & Hannaford 2001, Sec. IV; nearest-face contact)")
    # 0.5 s at 1 ms: fmpy and fmuCheck then communicate at the device's 1 kHz by default
    default_experiment = _glue.DefaultExperiment(start_time=0.0, stop_time=0.5, step_size=DEFAULT_STEP)
    VARIABLES = VARIABLES
    STEP_WARNING = ("above", 0.01)

    _default_parameters = staticmethod(default_parameters)
    _make_params = staticmethod(make_params)
    _initial = staticmethod(initial)

    def _core_step(self, params, state, inputs, step_size):
        state, outputs = _core.plant3_step(params, state, f_cmd=[inputs[f"f_cmd_{a}"] for a in AXES], h=step_size)
        return state, _Outputs(outputs)

    def _state_from_dict(self, params, saved):
        for a in AXES:
            if len(saved.get(f"f_pending_{a}", ())) != params.delay_samples:
                raise ValueError(f"the {a} delay line holds {len(saved.get(f'f_pending_{a}', ()))} commands, not "
                                 f"delay_samples = {params.delay_samples}")
        return _core.Plant3State.from_dict(saved)


ExcaliburBlocks = _glue.keep_first_class(globals(), ExcaliburBlocks)
