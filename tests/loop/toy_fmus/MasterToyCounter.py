"""Toy FMU for the master's tests: counts steps, echoes Integer/Boolean inputs, records time.

- ``n = offset + (number of steps)``, ``even = (n % 2 == 0)``: Integer and Boolean outputs.
- ``n_echo``/``b_echo``: the Integer/Boolean inputs ``n_in``/``b_in`` sampled in ``do_step`` (and in
  ``exit_initialization_mode``).
- ``t_seen``: ``start_time`` after ``setup_experiment``, then the ``current_time`` of the last
  ``do_step`` call, so a test can check the exact communication grid the FMU saw.
- ``fail_at``: ``do_step`` raises once ``current_time >= fail_at`` (fmi2DoStep returns fatal);
  ``discard_at``: ``do_step`` returns False once ``current_time >= discard_at`` (discard);
  ``fail_in_init``: ``exit_initialization_mode`` raises (fmi2ExitInitializationMode fatal).
- ``acc`` (local, calculated) and ``tag`` (String output) exist to exercise validation errors.
"""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String


class MasterToyCounter(Fmi2Slave):
    description = "step counter with Integer/Boolean echo (master test toy)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.offset = 0
        self.fail_at = 1.0e300
        self.discard_at = 1.0e300
        self.fail_in_init = False
        self.n_in = 0
        self.b_in = False
        self.n = 0
        self.even = True
        self.n_echo = 0
        self.b_echo = False
        self.t_seen = -1.0
        self.acc = 0.0
        self.tag = "toy"
        P, F = Fmi2Causality.parameter, Fmi2Variability.fixed
        D = Fmi2Variability.discrete
        self.register_variable(Integer("offset", causality=P, variability=F))
        self.register_variable(Real("fail_at", causality=P, variability=F))
        self.register_variable(Real("discard_at", causality=P, variability=F))
        self.register_variable(Boolean("fail_in_init", causality=P, variability=F))
        self.register_variable(Integer("n_in", causality=Fmi2Causality.input, variability=D))
        self.register_variable(Boolean("b_in", causality=Fmi2Causality.input, variability=D))
        self.register_variable(Integer("n", causality=Fmi2Causality.output, variability=D))
        self.register_variable(Boolean("even", causality=Fmi2Causality.output, variability=D))
        self.register_variable(Integer("n_echo", causality=Fmi2Causality.output, variability=D))
        self.register_variable(Boolean("b_echo", causality=Fmi2Causality.output, variability=D))
        self.register_variable(Real("t_seen", causality=Fmi2Causality.output))
        self.register_variable(Real("acc", causality=Fmi2Causality.local))
        self.register_variable(String("tag", causality=Fmi2Causality.output, variability=D))

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.t_seen = start_time

    def enter_initialization_mode(self):
        self.n = self.offset
        self.even = self.n % 2 == 0

    def exit_initialization_mode(self):
        if self.fail_in_init:
            raise RuntimeError("MasterToyCounter failure requested in initialisation")
        self.n_echo = self.n_in
        self.b_echo = bool(self.b_in)

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_at:
            raise RuntimeError(f"MasterToyCounter failure requested at t={current_time!r}")
        if current_time >= self.discard_at:
            return False
        self.t_seen = current_time
        self.n += 1
        self.even = self.n % 2 == 0
        self.n_echo = self.n_in
        self.b_echo = bool(self.b_in)
        self.acc += step_size
        return True
