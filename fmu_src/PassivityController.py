"""FMI 2.0 co-simulation adapter of the PO/PC with the Kim & Hannaford reset heuristic.

A thin pythonfmu shell around ``tdpa_passivity_core`` (all the algorithm lives there): its
variable table, its parameters and how it steps and saves its core. The FMI glue (variable
registration, FMI 2.0 call-sequence checks, FMU state, failing a call safely, the exit-time
release of pythonfmu's interpreter handle) is ``tdpa_fmi_glue``, whose docstring lists the
pythonfmu 0.7.0 behaviour it relies on. Every ``fmi2DoStep`` is one controller sample taken with
the inputs currently set and ``dT`` equal to the communication step size; no time is kept here.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from pythonfmu import DefaultExperiment


def _load(file_name: str, role: str):
    """Load ``file_name``, bundled next to this file, as ``_PassivityController_<role>``.

    By path, so the FMU runs its own bundled copy rather than whatever the host can import; under
    a name private to this FMU, so other FMUs may bundle modules of the same file name; put in
    ``sys.modules`` before it runs because ``dataclasses`` looks the module up there.
    """
    spec = importlib.util.spec_from_file_location(f"_PassivityController_{role}", Path(__file__).with_name(file_name))
    module = sys.modules[spec.name] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# pythonfmu 0.7.0 re-executes this file's source in this module's namespace at every
# fmi2Instantiate (to find the Fmi2Slave class); by then __file__ may point into an extraction
# folder the host has deleted (fmpy's simulate_fmu removes it after each run), and re-loading
# from there fails and crashes the next instantiation. Keep what was loaded first.
_glue = globals().get("_glue") or _load("tdpa_fmi_glue.py", "glue")
_core = globals().get("_core") or _load("tdpa_passivity_core.py", "core")
_DEFAULTS = _core.PassivityParams()

# (name, type, causality, unit, description): the FMU's public interface, in registration order.
# build.py reads the units from here; "1" means dimensionless.
VARIABLES = (
    ("v", "Real", "input", "m/s", "Device velocity v(n)"),
    ("f_ve", "Real", "input", "N", "Virtual environment force f_ve(n) (positive pushes out of the wall)"),
    ("f_hc", "Real", "input", "N", "Haptic controller force f_hc(n), e.g. friction compensation; 0 when absent"),
    ("f_reset_noise", "Real", "input", "N", "Noise added to the force the reset rule tests (Table 1 reading I3); 0 when absent"),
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
    ("reset_signal", "Integer", "parameter", "1", "Force the reset rule tests: 0 f_ve (the paper), 1 f_ve + f_hc (Table 1 reading I1)"),
    ("reset_order", "Integer", "parameter", "1", "When the reset applies: 0 after the PO update (the paper), 1 before it (Table 1 reading I2)"),
)
UNITS, INPUT_NAMES, PARAMETER_NAMES, OUTPUT_NAMES = _glue.interface_tables(VARIABLES)

# pythonfmu's wrapper finds the model class by the text "class X(Fmi2Slave):" in this file
Fmi2Slave = _glue.CheckedSlave


class PassivityController(Fmi2Slave):

    author = "tdpa-fmu"
    description = "Time domain passivity observer/controller (series PC, impedance causality) with the Kim & Hannaford (2001) reset heuristic"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=0.001)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v = 0.0
        self.f_ve = 0.0
        self.f_hc = 0.0
        self.f_reset_noise = 0.0
        for name in PARAMETER_NAMES:
            setattr(self, name, getattr(_DEFAULTS, name))
        self._params = _DEFAULTS
        self._state = _core.initial_state()
        self._publish(_core.initial_outputs(self._state))
        self._register_variables(VARIABLES)

    def _publish(self, out):
        for name in OUTPUT_NAMES:
            setattr(self, name, getattr(out, name))

    def _params_from_variables(self):
        return _core.PassivityParams(**{name: getattr(self, name) for name in PARAMETER_NAMES})

    def exit_initialization_mode(self):
        try:
            self._params = self._params_from_variables().validate()
        except _core.PassivityParameterError as err:
            # raising is the only way to fail this call (pythonfmu ignores the return value): fmi2Fatal
            self._refuse(f"PassivityController refused its parameters: {err}", err)
        self._state = _core.initial_state()
        self._publish(_core.initial_outputs(self._state))
        super().exit_initialization_mode()

    def do_step(self, current_time, step_size):
        if not self._may_step(current_time):
            return False
        try:
            state, out = _core.passivity_step(
                self._params, self._state, v=self.v, f_ve=self.f_ve, f_hc=self.f_hc, dt=step_size,
                f_reset_noise=self.f_reset_noise)
        except _core.PassivityInputError as err:
            # fmi2Discard: the state is untouched and the host may retry with good inputs
            return self._discard(f"PassivityController step at t = {current_time!r} s refused: {err}")
        self._state = state
        self._publish(out)
        return True

    def _save_core(self):
        return self._state.to_dict()

    def _restore_core(self, saved):
        self._params = self._params_from_variables()
        self._state = _core.PassivityState.from_dict(saved)
