"""FMI 2.0 co-simulation adapter of the PO/PC with the Kim & Hannaford reset heuristic.

A table around ``tdpa_passivity_core`` (all the algorithm lives there): the variables, and how
the core is initialised, stepped and restored. The FMI work (call sequence, time, refusals,
FMU state, the pythonfmu 0.7.0 workarounds) is ``tdpa_fmi_glue``'s ``CheckedSlave``. Every
``fmi2DoStep`` is one controller sample taken with the inputs currently set and ``dT`` equal to
the communication step size; the glue logs one warning if that is not the default 1 ms.
"""
from __future__ import annotations

import importlib.util
import os
import sys

# pythonfmu 0.7.0 re-executes this file's source in this module's namespace at every
# fmi2Instantiate; by then __file__ may point into an extraction folder the host has deleted
# (fmpy's simulate_fmu removes it after each run): keep what the first import loaded.
if "_glue" not in globals():
    _spec = importlib.util.spec_from_file_location("_PassivityController_glue",
                                                   os.path.join(os.path.dirname(__file__), "tdpa_fmi_glue.py"))
    _glue = sys.modules[_spec.name] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_glue)
    _core = _glue.load_bundled(__file__, "tdpa_passivity_core.py", "core")
    # pythonfmu's builder and wrapper look for a subclass of a class named Fmi2Slave
    Fmi2Slave = _glue.CheckedSlave

# (name, type, causality, unit, description): the FMU's public interface, in registration order:
# the inputs and outputs, then the parameters of the core's PARAMETER_SPECS (their defaults are the
# start values, their ranges the FMU's min/max). build.py reads the units from here; "1" means
# dimensionless.
VARIABLES = (
    ("v", "Real", "input", "m/s", "Device velocity v(n)"),
    ("f_ve", "Real", "input", "N", "Virtual environment force f_ve(n) (positive pushes out of the wall)"),
    ("f_hc", "Real", "input", "N", "Haptic controller force f_hc(n), e.g. friction compensation; 0 when absent"),
    ("f_reset_noise", "Real", "input", "N",
     "Noise added to the force the reset rule tests (Table 1 reading I3); 0 when absent"),
    ("f_out", "Real", "output", "N", "Force sent to the device: clip(f_ve + f_hc + alpha v, -f_max, f_max)"),
    ("E_obs", "Real", "output", "J", "Passivity observer value after the reset rule of this sample"),
    ("alpha", "Real", "output", "N.s/m", "Passivity controller damping a(n)"),
    ("f_pc", "Real", "output", "N", "PC force actually delivered (after the actuator limit)"),
    ("E_pc", "Real", "output", "J", "Total energy dissipated by the PC"),
    ("E_undelivered", "Real", "output", "J",
     "Sum of per-sample PC dissipation shortfalls caused by the actuator limit (each stays in the PO)"),
    ("reset_count", "Integer", "output", "1", "Number of reset episodes (rising edges of reset_active)"),
    ("reset_active", "Boolean", "output", "1", "The reset rule fired in this sample"),
) + tuple((s.name, s.kind, "parameter", s.unit, s.description) for s in _core.PARAMETER_SPECS)
UNITS, INPUT_NAMES, PARAMETER_NAMES, OUTPUT_NAMES = _glue.interface_tables(VARIABLES)
CORE = _core  # the bundled core: tdpa build reads its tables (parameter specs, state, outputs)




def default_parameters() -> dict:
    """``{name: start value}`` of every parameter (the defaults of the core's PARAMETER_SPECS)."""
    return {s.name: s.default for s in _core.PARAMETER_SPECS}


def make_params(values: dict) -> "_core.PassivityParams":
    """The core's validated parameters for ``{name: value}`` (``ValueError`` naming a bad one)."""
    return _core.PassivityParams(**values).validate()


def initial(params) -> tuple:
    """``(state, outputs)`` right after initialisation: the PO/PC at rest, whatever the parameters."""
    state = _core.initial_state()
    return state, _core.initial_outputs(state)


class PassivityController(Fmi2Slave):

    author = "tdpa-fmu"
    description = ("Time domain passivity observer/controller (series PC, impedance causality; Hannaford & Ryu "
                   "2002) with the Kim & Hannaford (2001) reset heuristic")
    # 0.5 s at 1 ms: 500 communication points, so fmpy (which doubles the step until at most 1000
    # remain) and fmuCheck (500 output points) run it at the 1 ms it samples at
    default_experiment = _glue.DefaultExperiment(start_time=0.0, stop_time=0.5, step_size=0.001)
    VARIABLES = VARIABLES
    STEP_WARNING = ("differs", 0.001)

    _default_parameters = staticmethod(default_parameters)
    _make_params = staticmethod(make_params)
    _initial = staticmethod(initial)

    def _core_step(self, params, state, inputs, step_size):
        return _core.passivity_step(params, state, dt=step_size, **inputs)

    def _state_from_dict(self, params, saved):
        return _core.PassivityState.from_dict(saved)


PassivityController = _glue.keep_first_class(globals(), PassivityController)
