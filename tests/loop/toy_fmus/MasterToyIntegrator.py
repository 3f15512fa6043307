"""Toy FMU for the master's tests: a discrete integrator ``x_{k+1} = x_k + h * u_k``.

``x`` starts at the parameter ``x0`` (copied in ``enter_initialization_mode``, so a start value
set before initialisation is honoured). ``u`` is sampled in ``do_step``.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class MasterToyIntegrator(Fmi2Slave):
    description = "x[k+1] = x[k] + h*u[k] (master test toy)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x0 = 1.0
        self.u = 0.0
        self.x = 0.0
        self.steps = 0
        self.register_variable(
            Real("x0", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        )
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output))
        self.register_variable(
            Integer("steps", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete)
        )

    def enter_initialization_mode(self):
        self.x = self.x0
        self.steps = 0

    def do_step(self, current_time, step_size):
        self.x = self.x + step_size * self.u
        self.steps += 1
        return True
