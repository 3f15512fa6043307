"""A generic fixed-step co-simulation master for FMI 2.0 co-simulation FMUs, built on FMPy.

A *system* is a list of FMUs (each with an instance name and start values by variable name) and a
list of connections ``"instance.output -> instance.input"``. The master knows nothing about what
the FMUs model. It steps every instance on the communication grid ``t_k = start_time + k*h``
(``k`` an integer counter, never an accumulated ``t += h``; ``t_k`` is the decimal
``k/1000`` for ``h = 1e-3``, see :class:`tdpa.master.system.TimeGrid`), moves connection values between the
instances after every step, and records the values at every communication point into a NumPy
structured array (``time`` plus one ``"instance.variable"`` column per recorded variable) and/or an
FMPy-style CSV file.

This module is the facade; the parts read on their own:

- :mod:`tdpa.master.system`: the system definition and its validation (no FMI call);
- :mod:`tdpa.master.run`: :class:`Master`, the FMU life cycle, the FMU log and the errors;
- :mod:`tdpa.master.loops`: the ctypes bindings and the stepping loops;
- :mod:`tdpa.master.results`: the result arrays and the project's one CSV format.

Quick use::

    from tdpa.master import FmuSpec, System, connect, simulate_system

    system = System(
        fmus=[FmuSpec("Plant.fmu", "plant", {"k_wall": 9e4}),
              FmuSpec("Controller.fmu", "controller")],
        connections=[connect("plant.x -> controller.x"), connect("controller.f -> plant.f")],
    )
    result = simulate_system(system, stop_time=2.0, step_size=1e-3, order=["plant", "controller"])
    result["plant.x"]          # float64 array, result["time"][k] == k / 1000

For many runs of one system, use :class:`Master` directly (one extraction and instantiation,
``fmi2Reset`` between runs)::

    with Master(system) as master:
        a = master.run(stop_time=2.0, start_values={"controller.eps": 0.1})
        b = master.run(stop_time=2.0, start_values={"controller.eps": 0.2})

FMI call sequence
-----------------
Set-up (once per :class:`Master`, by :meth:`Master.setup` or the first :meth:`Master.run`)::

    for each instance (system order): FMU2Slave(...) (loads the binary); fmi2Instantiate

Initialisation (every run; ``t_end = start_time + N*h``)::

    for each instance (system order):
        fmi2SetupExperiment(toleranceDefined=false, startTime=start_time,
                            stopTimeDefined=true, stopTime=t_end)
        fmi2SetReal / fmi2SetInteger / fmi2SetBoolean(start values)   # one call per type
    for each instance:  fmi2EnterInitializationMode
    for each instance:  fmi2Get<T>(outputs)                # initial outputs of every instance
    gauss-seidel: for each instance in `order`:  fmi2Set<T>(its inputs from the current source
                  values); fmi2Get<T>(its outputs)       # so initial outputs flow down the order
    jacobi:       for each instance in `order`:  fmi2Set<T>(its inputs)
    for each instance in `order`:  fmi2ExitInitializationMode
    for each instance in `order`:  fmi2Get<T>(outputs)   # -> result row 0 (t = start_time)

Communication step ``k = 0 .. N-1`` from ``t_k`` to ``t_{k+1}``
(``noSetFMUStatePriorToCurrentPoint`` is always true; ``<T>`` is one call per connection group,
see below)::

    gauss-seidel (default), for each instance i in `order`:
        fmi2Set<T>(i, inputs)   # sources earlier in `order`: their fresh outputs at t_{k+1};
                                # sources later in `order` (or i itself): their outputs at t_k
        fmi2DoStep(i, t_k, h, true)
        fmi2Get<T>(i, outputs)  # outputs at t_{k+1}
    jacobi:
        for each instance i in `order`: fmi2Set<T>(i, inputs)   # all sources at t_k
        for each instance i in `order`: fmi2DoStep(i, t_k, h, true)
        for each instance i in `order`: fmi2Get<T>(i, outputs)
    -> result row k+1 (t = t_{k+1})

End of every run: ``fmi2Terminate`` for each instance. :meth:`Master.reset` (done automatically by
the next :meth:`Master.run`): ``fmi2Reset`` for each instance, then the next run re-applies every
start value (pythonfmu's ``fmi2Reset`` re-runs the model's ``__init__``, so tuned parameters
return to their defaults until they are set again). :meth:`Master.close`: ``fmi2Terminate`` for
instances still initialised, then ``fmi2FreeInstance`` for every instance.

The shared libraries are not unloaded (no ``dlclose``, unlike FMPy's ``freeInstance``). For
pythonfmu binaries ``dlclose`` is a no-op anyway (their C++ unique symbols keep them mapped);
the crashes once blamed on unloading came from two pythonfmu 0.7.0 bugs the FMUs now work
around (a double free of refused instances, an interpreter handle freed twice at exit). Not
unloading keeps the master safe with FMUs that have such bugs. Each FMU file is extracted once
per process (cached by path, size and modification time, removed at exit), so later masters
load the same library file instead of a new copy.

Inputs and outputs are moved in *connection groups*: all connections with the same (source
instance, target instance, type) form one group, i.e. one ``fmi2Set<T>`` call on the target per
step, whose value array is a zero-copy view of the source's output buffer. ``fmi2Get<T>`` reads,
per instance and type, every variable needed by a connection or by the recording in one call.

Coupling and delay
------------------
Gauss-Seidel in the declared order is the physical read-compute-write loop of a sampled
controller: with ``order=["plant", "controller"]`` and ``plant.x -> controller.x``,
``controller.f -> plant.f``, the plant steps over ``[t_k, t_{k+1}]`` holding the force computed at
``t_k``, then the controller computes ``f(t_{k+1})`` from the plant's *fresh* ``x(t_{k+1})``, and
the plant holds that force over the next step: one sample of loop delay (the zero-order hold).
Jacobi gives every instance only the values at ``t_k``, so the controller's ``f(t_{k+1})`` is
computed from ``x(t_k)``: for a loop of two FMUs, Jacobi equals Gauss-Seidel with one extra sample
of delay in the loop (two samples round trip instead of one), which matters for stability.
Example (``tests/loop/test_master.py``): an integrator ``x_{k+1} = x_k + h u_k`` in a loop with a sampled
gain ``u = -g x`` gives ``x_k = x_0 (1 - g h)^k`` with Gauss-Seidel and
``x_{k+1} = x_k - g h x_{k-1}`` with Jacobi.

Recording
---------
Row 0 holds the values after initialisation at ``start_time``, row ``k`` the values after step ``k``
at ``t_k``. ``time`` is float64; Real and Integer columns are float64 (Integer values are exact),
Boolean columns are ``bool``. With ``keep_in_memory`` (default) the result array
is preallocated for the known number of rows; with an ``output_file`` the CSV is written in chunks
of ``chunk_rows`` rows while the run progresses, so ``keep_in_memory=False`` keeps memory flat for
any number of steps. CSV format (FMPy-style): a header ``"time","inst.var",...`` then one line per
row, floats as their shortest round-trip ``repr`` (they read back bit-exactly), Booleans as
``0``/``1`` (:mod:`tdpa.master.results`). After a failure the
CSV holds the rows written so far.

Errors
------
:class:`SystemDefinitionError` (a ``ValueError``) for every problem found in the system, the
start values, the recording selection or the grid. All of it is checked from the model
descriptions before any FMU is instantiated; the message names the instance, the FMU file and the
variable and lists close matches. :class:`CoSimulationError` (a ``RuntimeError``) when an FMI call
fails (FMPy raises ``FMICallException`` for status discard/error/fatal): it names the instance,
the FMI function, the status and the time, and is raised after every instance has been freed (the
master is then closed). Any other exception during a run also frees everything before it
propagates. One exception, required by FMI 2.0: after a *fatal* status no function of that FMU
may be called again, so its instances are left allocated (pythonfmu 0.7.0 reports fatal when
the model's Python code raises, and freeing such an instance crashes the interpreter later);
after *discard* or *error* the failed instance is freed without ``fmi2Terminate``.
"""
from __future__ import annotations

import logging
import os
from typing import Callable, Mapping, Sequence, Union

import numpy as np
from tdpa.master.results import read_csv, write_csv
from tdpa.master.run import CoSimulationError, Master
from tdpa.master.system import (
    COUPLINGS,
    DEFAULT_CHUNK_ROWS,
    Connection,
    FmuSpec,
    System,
    SystemDefinitionError,
    connect,
)

__all__ = [
    "FmuSpec",
    "Connection",
    "System",
    "connect",
    "SystemDefinitionError",
    "CoSimulationError",
    "Master",
    "simulate_system",
    "read_csv",
    "write_csv",
    "COUPLINGS",
    "DEFAULT_CHUNK_ROWS",
]


def simulate_system(system: System, *, stop_time: float, step_size: float = 1e-3,
                    start_time: float = 0.0, coupling: str = "gauss-seidel",
                    order: Sequence[str] | None = None, record: Sequence[str] | None = None,
                    output_file: Union[str, os.PathLike, None] = None,
                    keep_in_memory: bool = True, chunk_rows: int = DEFAULT_CHUNK_ROWS,
                    start_values: Mapping | None = None, validate: bool = True,
                    logger: logging.Logger | Callable[[str, int, str, str], None] | None = None,
                    debug_logging: bool = False,
                    fmi_call_logger: Callable[[str], None] | None = None) -> np.ndarray | None:
    """Co-simulate a system of FMI 2.0 co-simulation FMUs on a fixed communication grid.

    Everything is validated before any FMU is instantiated; every instance is freed at the end,
    also on failure. The exact FMI call sequence is in the module docstring (:mod:`tdpa.master`).

    Args:
        system: the :class:`System` (FMUs with instance names and start values, connections
            ``"instance.output -> instance.input"``).
        stop_time: end of the simulation; ``(stop_time - start_time) / step_size`` must be an
            integer N (within 1e-9 relative), else :class:`SystemDefinitionError`.
        step_size: communication step size h (default 1 ms).
        start_time: start of the simulation; the grid is ``t_k = start_time + k*h``, k = 0..N,
            computed from the integer k on the decimal grid (no accumulation).
        coupling: ``"gauss-seidel"`` (default): instances step one after the other in ``order``
            and each sees the fresh outputs of those before it; ``"jacobi"``: all inputs are set
            from the outputs at t_k before any instance steps (one extra sample of delay in a
            loop of two FMUs).
        order: instance names in coupling order, each exactly once (default: the order of
            ``system.fmus``).
        record: ``"instance.variable"`` names to record (any Real, Integer or Boolean
            variable), in column order; None: every output of every instance (see
            :meth:`Master.default_record`); ``[]``: only ``time``.
        output_file: write the result as an FMPy-style CSV to this path (in chunks, during the
            run); None: no file.
        keep_in_memory: return the result array (preallocated for N+1 rows); False (requires
            ``output_file``): only the file is written, memory stays flat, returns None.
        chunk_rows: rows per chunk written to the CSV (and the buffer size when not kept in
            memory).
        start_values: ``{"instance.variable": value}`` for this run, over the FmuSpec ones.
        validate: validate the model descriptions against the FMI schema.
        logger: receives the FMUs' log messages: a ``logging.Logger`` or a callable
            ``logger(instance, status, category, message)``.
        debug_logging: switch the FMUs' logging on (pythonfmu only reports exception texts
            then).
        fmi_call_logger: callable receiving a line per FMI call (FMPy's ``fmiCallLogger``).

    Returns:
        A NumPy structured array with a float64 ``time`` column and one column per recorded
        ``"instance.variable"`` (float64 for Real/Integer, bool for Boolean); row 0 is the
        state after initialisation at ``start_time``, row k the values at t_k. None when
        ``keep_in_memory`` is false.

    Raises:
        SystemDefinitionError: for an ill-defined system, start value, selection or grid.
        CoSimulationError: when an FMI call fails (names instance, function and time).
    """
    with Master(system, validate=validate, logger=logger, debug_logging=debug_logging,
                fmi_call_logger=fmi_call_logger) as master:
        return master.run(stop_time=stop_time, step_size=step_size, start_time=start_time,
                          coupling=coupling, order=order, record=record, output_file=output_file,
                          keep_in_memory=keep_in_memory, chunk_rows=chunk_rows,
                          start_values=start_values)
