"""FMI 2.0 co-simulation adapter of one side of the two-port TDPA (``tdpa_twoport_core``).

A table around the core (all the algorithm lives there; the parameters come from its
``PARAMETER_SPECS``); the FMI work is ``tdpa_fmi_glue``'s ``CheckedSlave``, the loading is as in
``PassivityController.py``. The parameter ``side`` makes one instance the master's impedance-type
PO/PC or the slave's admittance-type one. Every ``fmi2DoStep`` is one sample taken with the
inputs currently set and ``dT`` equal to the communication step size.
"""
from __future__ import annotations

import importlib.util
import os
import sys

if "_glue" not in globals():
    _spec = importlib.util.spec_from_file_location("_TwoPortController_glue",
                                                   os.path.join(os.path.dirname(__file__), "tdpa_fmi_glue.py"))
    _glue = sys.modules[_spec.name] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_glue)
    _core = _glue.load_bundled(__file__, "tdpa_twoport_core.py", "core")
    # pythonfmu's builder and wrapper look for a subclass of a class named Fmi2Slave
    Fmi2Slave = _glue.CheckedSlave

INPUTS = (
    ("v", "Real", "m/s", "Velocity at the port: master side the master device's; slave side the command received"),
    ("f", "Real", "N", "Force at the port: master side the slave force received; slave side the slave controller's"),
    ("E_peer_recv", "Real", "J", "The peer's input energy in the packet received over the channel"),
)
OUTPUTS = (
    ("f_out", "Real", "N", "Force after the PC (master: displayed, f + a v clipped; slave: f passed through)"),
    ("v_out", "Real", "m/s", "Velocity after the PC (slave: command v - b f clipped; master: v passed through)"),
    ("E_in", "Real", "J", "Energy that entered the channel at this port (send it to the peer)"),
    ("E_out", "Real", "J", "Energy that left the channel at this port, after the PC"),
    ("E_peer", "Real", "J", "The peer's input energy as held (largest received)"),
    ("W", "Real", "J", "Passivity observer of this sample before its PC: E_peer - E_out(n-1) - output of sample n"),
    ("E_owed", "Real", "J", "max(0, E_out - E_peer): dissipation the limits left unpaid, now"),
    ("a", "Real", "N.s/m", "Master side: the PC damping a (0 at the slave)"),
    ("b", "Real", "m/(N.s)", "Slave side: the PC admittance b (0 at the master)"),
    ("f_pc", "Real", "N", "Master side: force the PC added, after the limits (0 at the slave)"),
    ("v_pc", "Real", "m/s", "Slave side: velocity the PC added, after the limits (0 at the master)"),
    ("E_pc", "Real", "J", "Total dissipation the PC delivered"),
    ("E_undelivered", "Real", "J", "Sum of per-sample dissipation the limits did not let the PC deliver"),
    ("pc_active", "Boolean", "1", "The PC acted in this sample"),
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


def make_params(values: dict) -> "_core.TwoPortParams":
    """The core's validated parameters for ``{name: value}`` (``ValueError`` naming a bad one)."""
    return _core.TwoPortParams.from_fmu_values(values).validate()


def initial(params) -> tuple:
    """``(state, outputs)`` right after initialisation for ``params``."""
    state = _core.initial_state()
    return state, _core.initial_outputs(state)


class TwoPortController(Fmi2Slave):

    author = "tdpa-fmu"
    description = ("One side of the two-port time domain passivity control of a delayed channel (Ryu & Preusche "
                   "2007): impedance-type PC at the master, admittance-type at the slave")
    # 0.5 s at 1 ms: 500 communication points, so fmpy (which doubles the step until at most 1000
    # remain) and fmuCheck (500 output points) run it at the 1 ms it samples at
    default_experiment = _glue.DefaultExperiment(start_time=0.0, stop_time=0.5, step_size=0.001)
    VARIABLES = VARIABLES
    STEP_WARNING = None

    _default_parameters = staticmethod(default_parameters)
    _make_params = staticmethod(make_params)
    _initial = staticmethod(initial)

    def _core_step(self, params, state, inputs, step_size):
        return _core.twoport_step(params, state, dt=step_size, **inputs)

    def _state_from_dict(self, params, saved):
        return _core.TwoPortState.from_dict(saved)


TwoPortController = _glue.keep_first_class(globals(), TwoPortController)
