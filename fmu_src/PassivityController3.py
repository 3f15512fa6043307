"""FMI 2.0 co-simulation adapter of the M-port PO/PC over the three axes of a haptic device.

A table around ``tdpa_multiaxis_core`` (which builds on ``tdpa_passivity_core``; all the algorithm
lives there): per-axis variables ``<name>_x``, ``_y``, ``_z``, the parameters of the core's
``PARAMETER_SPECS``, and how the core is initialised, stepped and restored. The FMI work is
``tdpa_fmi_glue``'s ``CheckedSlave``. Every ``fmi2DoStep`` is one controller sample with
``dT`` = the communication step size; the glue logs one warning if that is not 1 ms.
"""
from __future__ import annotations

import importlib.util
import os
import sys

# loaded once (pythonfmu re-executes this source at every fmi2Instantiate; see PassivityController.py)
if "_glue" not in globals():
    _spec = importlib.util.spec_from_file_location("_PassivityController3_glue",
                                                   os.path.join(os.path.dirname(__file__), "tdpa_fmi_glue.py"))
    _glue = sys.modules[_spec.name] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_glue)
    _core = _glue.load_bundled(__file__, "tdpa_multiaxis_core.py", "core")
    Fmi2Slave = _glue.CheckedSlave

AXES = ("x", "y", "z")
# (stem, type, unit, description): one variable per axis, "<stem>_<axis>"
AXIS_INPUTS = (
    ("v", "Real", "m/s", "Device velocity along the axis"),
    ("f_ve", "Real", "N", "Virtual environment force along the axis (positive pushes toward negative position)"),
    ("f_hc", "Real", "N", "Haptic controller force along the axis, e.g. friction compensation; 0 when absent"),
    ("f_reset_noise", "Real", "N", "Noise added to the axis's component of the force the reset rule tests; 0"),
)
AXIS_OUTPUTS = (
    ("f_out", "Real", "N", "Force sent to the axis: clip(f_ve + f_hc + alpha v, -f_max, f_max)"),
    ("f_pc", "Real", "N", "PC force delivered on the axis (after its actuator limit)"),
    ("alpha", "Real", "N.s/m", "PC damping acting on the axis (summed PO: the one damping along v)"),
    ("E_obs", "Real", "J", "The axis's PO (per-axis PO); summed PO: the one PO"),
)
OUTPUTS = (
    ("E_obs", "Real", "J", "PO of the sum of the ports after the reset rule (per-axis PO: sum of the axis POs)"),
    ("E_pc", "Real", "J", "Total energy dissipated by the PC"),
    ("E_undelivered", "Real", "J", "Sum of the PC dissipation shortfalls caused by the actuator limits"),
    ("reset_count", "Integer", "1", "Number of reset episodes (per-axis PO: summed over the axes)"),
    ("reset_active", "Boolean", "1", "The reset rule fired in this sample (per-axis PO: on any axis)"),
)
VARIABLES = tuple((f"{n}_{a}", k, "input", u, f"{d} ({a})") for n, k, u, d in AXIS_INPUTS for a in AXES) \
    + tuple((f"{n}_{a}", k, "output", u, f"{d} ({a})") for n, k, u, d in AXIS_OUTPUTS for a in AXES) \
    + tuple((n, k, "output", u, d) for n, k, u, d in OUTPUTS) \
    + tuple((s.name, s.kind, "parameter", s.unit, s.description) for s in _core.PARAMETER_SPECS)
UNITS, INPUT_NAMES, PARAMETER_NAMES, OUTPUT_NAMES = _glue.interface_tables(VARIABLES)
CORE = _core  # the bundled core: tdpa build reads its tables (parameter specs, state, outputs)


class _Outputs:
    """The core's outputs under the FMU's output names."""

    def __init__(self, outputs):
        self.__dict__.update(outputs.as_fmu_outputs(AXES))


def default_parameters() -> dict:
    """``{name: start value}`` of every parameter (the core's ``PARAMETER_SPECS``)."""
    return {s.name: s.default for s in _core.PARAMETER_SPECS}


def make_params(values: dict) -> "_core.MultiAxisParams":
    """The core's validated parameters for ``{name: value}`` (``ValueError`` naming a bad one)."""
    return _core.MultiAxisParams(**values).validate()


def initial(params) -> tuple:
    """``(state, outputs)`` right after initialisation: no energy observed, no force held (the
    number of POs follows ``po_mode``)."""
    state = _core.initial_state(params, len(AXES))
    return state, _Outputs(_core.initial_outputs(state))


class PassivityController3(Fmi2Slave):

    author = "tdpa-fmu"
    description = ("M-port time domain passivity observer/controller over the 3 axes of a haptic device (Kim & "
                   "Hannaford 2001, Eqs. 1-2; series PC along the velocity vector or one PO/PC per axis)")
    # 0.5 s at 1 ms: fmpy and fmuCheck then run it at the 1 ms it samples at (as PassivityController)
    default_experiment = _glue.DefaultExperiment(start_time=0.0, stop_time=0.5, step_size=0.001)
    VARIABLES = VARIABLES
    STEP_WARNING = ("differs", 0.001)

    _default_parameters = staticmethod(default_parameters)
    _make_params = staticmethod(make_params)
    _initial = staticmethod(initial)

    def _core_step(self, params, state, inputs, step_size):
        vectors = {n: [inputs[f"{n}_{a}"] for a in AXES] for n, *_ in AXIS_INPUTS}
        state, outputs = _core.multiaxis_step(params, state, dt=step_size, **vectors)
        return state, _Outputs(outputs)

    def _state_from_dict(self, params, saved):
        state = _core.MultiAxisState.from_dict(saved)
        n_po = len(AXES) if params.po_mode == _core.PO_PER_AXIS else 1
        if state.n_axes != len(AXES) or len(state.E_obs) != n_po:
            raise ValueError(f"the state has {state.n_axes} axes and {len(state.E_obs)} POs, not {len(AXES)} "
                             f"and {n_po} (po_mode = {params.po_mode})")
        return state


PassivityController3 = _glue.keep_first_class(globals(), PassivityController3)
