"""Toy FMU for the master's tests: a sampled gain ``u = -g * x``.

The input ``x`` is sampled in ``do_step`` (and once in ``exit_initialization_mode``), like a
controller that reads its sensor at the communication point and holds its output until the next.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class MasterToyGain(Fmi2Slave):
    description = "u = -g*x, sampled in do_step (master test toy)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.g = 1.0
        self.x = 0.0
        self.u = 0.0
        self.register_variable(
            Real("g", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)
        )
        self.register_variable(Real("x", causality=Fmi2Causality.input))
        self.register_variable(Real("u", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.u = -self.g * self.x

    def do_step(self, current_time, step_size):
        self.u = -self.g * self.x
        return True
