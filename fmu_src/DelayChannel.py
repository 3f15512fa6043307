"""FMI 2.0 co-simulation adapter of the communication channel of a teleoperator (``tdpa_channel_core``).

Both directions in one FMU: forward the master's velocity and input energy, backward the slave's
force and input energy, each with delay (constant, time-varying), jitter and packet loss with
hold-last-value, seeded and deterministic. Every ``fmi2DoStep`` is one sample of the channel and
must be the parameter ``dt`` long. The FMI work is ``tdpa_fmi_glue``'s ``CheckedSlave``.
"""
from __future__ import annotations

import importlib.util
import os
import sys

if "_glue" not in globals():
    _spec = importlib.util.spec_from_file_location("_DelayChannel_glue",
                                                   os.path.join(os.path.dirname(__file__), "tdpa_fmi_glue.py"))
    _glue = sys.modules[_spec.name] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_glue)
    _core = _glue.load_bundled(__file__, "tdpa_channel_core.py", "core")
    # pythonfmu's builder and wrapper look for a subclass of a class named Fmi2Slave
    Fmi2Slave = _glue.CheckedSlave

INPUTS = (
    ("v", "Real", "m/s", "Master velocity to send forward"),
    ("E_in_master", "Real", "J", "Master input energy to send forward"),
    ("f", "Real", "N", "Slave force to send back"),
    ("E_in_slave", "Real", "J", "Slave input energy to send back"),
)
OUTPUTS = (
    ("v_slave", "Real", "m/s", "Master velocity as delivered at the slave (held while nothing new arrives)"),
    ("E_in_master_at_slave", "Real", "J", "Master input energy as delivered at the slave"),
    ("f_master", "Real", "N", "Slave force as delivered at the master"),
    ("E_in_slave_at_master", "Real", "J", "Slave input energy as delivered at the master"),
    ("age_forward", "Real", "s", "Age of the forward packet held: its delay while fresh, growing while held"),
    ("age_backward", "Real", "s", "Age of the backward packet held"),
    ("lost_forward", "Integer", "1", "Packets lost so far, forward"),
    ("lost_backward", "Integer", "1", "Packets lost so far, backward"),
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


def make_params(values: dict) -> "_core.ChannelParams":
    """The core's validated parameters for ``{name: value}`` (``ValueError`` naming a bad one)."""
    return _core.ChannelParams(**values).validate()


def initial(params) -> tuple:
    """``(state, outputs)`` right after initialisation for ``params``."""
    state = _core.initial_state(params)
    return state, _core.initial_outputs(params, state)


class DelayChannel(Fmi2Slave):

    author = "tdpa-fmu"
    description = ("Communication channel of a teleoperator: delay, time-varying delay, jitter and packet loss "
                   "in both directions, seeded")
    # 0.5 s at 1 ms: 500 communication points, so fmpy (which doubles the step until at most 1000
    # remain) and fmuCheck (500 output points) run it at the 1 ms it samples at
    default_experiment = _glue.DefaultExperiment(start_time=0.0, stop_time=0.5, step_size=0.001)
    VARIABLES = VARIABLES
    STEP_WARNING = None

    _default_parameters = staticmethod(default_parameters)
    _make_params = staticmethod(make_params)
    _initial = staticmethod(initial)

    def _core_step(self, params, state, inputs, step_size):
        return _core.channel_step(params, state, h=step_size, **inputs)

    def _state_from_dict(self, params, saved):
        return _core.ChannelState.from_dict(params, saved)


DelayChannel = _glue.keep_first_class(globals(), DelayChannel)
