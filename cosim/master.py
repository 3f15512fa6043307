"""A generic fixed-step co-simulation master for FMI 2.0 co-simulation FMUs, built on FMPy.

A *system* is a list of FMUs (each with an instance name and start values by variable name) and a
list of connections ``"instance.output -> instance.input"``. The master knows nothing about what
the FMUs model. It steps every instance on the communication grid ``t_k = start_time + k*h``
(``k`` an integer counter, never an accumulated ``t += h``), moves connection values between the
instances after every step, and records the values at every communication point into a NumPy
structured array (``time`` plus one ``"instance.variable"`` column per recorded variable) and/or an
FMPy-style CSV file.

Quick use::

    from tdpa.master import FmuSpec, System, connect, simulate_system

    system = System(
        fmus=[FmuSpec("Plant.fmu", "plant", {"k_wall": 9e4}),
              FmuSpec("Controller.fmu", "controller")],
        connections=[connect("plant.x -> controller.x"), connect("controller.f -> plant.f")],
    )
    result = simulate_system(system, stop_time=2.0, step_size=1e-3, order=["plant", "controller"])
    result["plant.x"]          # float64 array, result["time"][k] == 0.0 + k * 1e-3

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
Example (``tests/test_master.py``): an integrator ``x_{k+1} = x_k + h u_k`` in a loop with a sampled
gain ``u = -g x`` gives ``x_k = x_0 (1 - g h)^k`` with Gauss-Seidel and
``x_{k+1} = x_k - g h x_{k-1}`` with Jacobi.

Recording
---------
Row 0 holds the values after initialisation at ``start_time``, row ``k`` the values after step ``k``
at ``t_k``. ``time`` is float64; Real and Integer (and Enumeration) columns are float64 (Integer
values are exact), Boolean columns are ``bool``. With ``keep_in_memory`` (default) the result array
is preallocated for the known number of rows; with an ``output_file`` the CSV is written in chunks
of ``chunk_rows`` rows while the run progresses, so ``keep_in_memory=False`` keeps memory flat for
any number of steps. CSV format (FMPy-style): a header ``"time","inst.var",...`` then one line per
row, floats as ``%.17g`` (they read back bit-exactly), Booleans as ``0``/``1``. After a failure the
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

import atexit
import collections
import ctypes
import difflib
import logging
import math
import numbers
import os
import shutil
import time as _time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence, Union

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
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

StartValue = Union[float, int, bool]
COUPLINGS = ("gauss-seidel", "jacobi")
DEFAULT_CHUNK_ROWS = 65536
GRID_RTOL = 1e-9  # tolerance on (stop_time - start_time) / step_size being an integer

_STATUS_LABELS = ("ok", "warning", "discard", "error", "fatal", "pending")
_LOG_LEVELS = (logging.INFO, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL,
               logging.INFO)

# declared type -> FMI 2 call type (Enumerations travel through fmi2Get/SetInteger)
_CALL_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean"}
_CALL_TYPES = ("Real", "Integer", "Boolean")
_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}
_BUFFER_DTYPE = {"Real": np.float64, "Integer": np.intc, "Boolean": np.intc}
_STORAGE_DTYPE = {"Real": np.float64, "Integer": np.float64, "Boolean": np.bool_}
_INT_MIN, _INT_MAX = -(2**31), 2**31 - 1


# --------------------------------------------------------------------------------------------
# System definition
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FmuSpec:
    """One FMU instance of a :class:`System`.

    Parameters:
        path           path of the ``.fmu`` file (several specs may share one file: it is read
                       and extracted once)
        instance_name  unique instance name (no ``.``), used in ``"instance.variable"`` strings
        start_values   variable name -> start value (float, int or bool), applied before
                       ``fmi2EnterInitializationMode`` on every run
    """

    path: Union[str, os.PathLike]
    instance_name: str
    start_values: Mapping[str, StartValue] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """A connection ``source -> target``, both ``"instance.variable"`` strings.

    ``source`` must be an output and ``target`` an input of the same type (Real, Integer,
    Enumeration or Boolean). Each input can be driven by at most one connection.
    """

    source: str
    target: str

    def __str__(self) -> str:
        return f"{self.source} -> {self.target}"


def connect(text: str) -> Connection:
    """Parse ``"instance.output -> instance.input"`` into a :class:`Connection`."""
    if not isinstance(text, str):
        raise SystemDefinitionError(f"cannot parse connection {text!r}: expected a string "
                                    "'instance.output -> instance.input'")
    parts = text.split("->")
    if len(parts) != 2:
        raise SystemDefinitionError(f"cannot parse connection {text!r}: expected "
                                    "'instance.output -> instance.input'")
    source, target = (p.strip() for p in parts)
    for end in (source, target):
        if _split_name(end) is None:
            raise SystemDefinitionError(f"cannot parse connection {text!r}: {end!r} is not of "
                                        "the form 'instance.variable'")
    return Connection(source, target)


@dataclass
class System:
    """A co-simulation system.

    Parameters:
        fmus         the FMU instances (their order is the default coupling order)
        connections  :class:`Connection` objects (or strings ``"a.y -> b.u"``, parsed with
                     :func:`connect`)
    """

    fmus: list[FmuSpec]
    connections: list[Connection] = field(default_factory=list)


class SystemDefinitionError(ValueError):
    """The system, its start values, the recording selection or the grid is ill-defined.

    Raised before any FMU is instantiated. ``problems`` lists every problem found (the message
    shows them all).
    """

    def __init__(self, problems: Union[str, Sequence[str]]):
        if isinstance(problems, str):
            problems = [problems]
        self.problems = list(problems)
        if len(self.problems) == 1:
            message = self.problems[0]
        else:
            message = f"{len(self.problems)} problems in the system definition:\n" + "\n".join(
                f"  - {p}" for p in self.problems)
        super().__init__(message)


class CoSimulationError(RuntimeError):
    """An FMI call failed (or an instance could not be created) during a co-simulation.

    Attributes:
        instance  instance name
        function  the FMI function, e.g. ``"fmi2DoStep"``
        status    the FMI status returned (2 discard, 3 error, 4 fatal) or None
        time      the communication point (``t_k`` of the failed step, or the start time during
                  initialisation) or None
        step      the index ``k`` of the failed communication step, or None outside the loop
        fmu_log   the instance's recent FMU log messages (``(status, category, message)``)
    """

    def __init__(self, message: str, *, instance: str | None = None, function: str | None = None,
                 status: int | None = None, time: float | None = None, step: int | None = None,
                 fmu_log: Sequence[tuple[int, str, str]] = ()):
        super().__init__(message)
        self.instance = instance
        self.function = function
        self.status = status
        self.time = time
        self.step = step
        self.fmu_log = list(fmu_log)


def _split_name(name: Any) -> tuple[str, str] | None:
    if not isinstance(name, str):
        return None
    inst, sep, var = name.strip().partition(".")
    if not sep or not inst or not var:
        return None
    return inst, var


def _quote_list(names: Iterable[str], limit: int = 12) -> str:
    names = list(names)
    text = ", ".join(repr(n) for n in names[:limit])
    if len(names) > limit:
        text += f", ... ({len(names) - limit} more)"
    return text or "(none)"


def _close_matches(name: str, candidates: Iterable[str]) -> list[str]:
    return difflib.get_close_matches(name, list(candidates), n=5, cutoff=0.6)


class _Instance:
    """Internal per-instance record (model description, variables, the FMPy object)."""

    __slots__ = ("index", "name", "spec", "path", "md", "variables", "fmu", "state")

    def __init__(self, index: int, spec: FmuSpec, path: str, md: Any):
        self.index = index
        self.name = spec.instance_name
        self.spec = spec
        self.path = path
        self.md = md
        self.variables = {v.name: v for v in md.modelVariables}
        self.fmu: FMU2Slave | None = None
        # none | loaded | instantiated | initializing | stepping | terminated | failed | freed
        self.state = "none"

    @property
    def label(self) -> str:
        return f"FMU '{Path(self.path).name}' (instance '{self.name}')"

    def outputs(self) -> list[Any]:
        return [v for v in self.md.modelVariables if v.causality == "output"]


class _RunPlan:
    """Everything a run needs, validated before any FMI call."""

    __slots__ = ("start_time", "step_size", "n_steps", "t_end", "coupling", "order", "columns",
                 "dtype", "output_file", "keep_in_memory", "chunk_rows", "start_values")


# --------------------------------------------------------------------------------------------
# The master
# --------------------------------------------------------------------------------------------


class Master:
    """Fixed-step co-simulation master for a :class:`System` of FMI 2.0 co-simulation FMUs.

    The constructor reads every model description (each distinct file once) and validates the
    system: nothing is extracted or instantiated yet. :meth:`setup` (or the first :meth:`run`)
    extracts each FMU file once and instantiates every instance; :meth:`run` simulates and can
    be called many times (it resets the instances between runs); :meth:`close` (or leaving a
    ``with`` block) terminates and frees everything. See the module docstring for the exact
    FMI call sequence.

    Parameters:
        system          the :class:`System`
        validate        validate the model descriptions against the FMI schema
                        (``fmpy.read_model_description(validate=...)``); the system checks are
                        always done
        logger          receives the FMUs' log messages: a ``logging.Logger`` (levels mapped from
                        the FMI status) or a callable ``logger(instance, status, category,
                        message)`` with ``str`` arguments and an ``int`` status. Messages are
                        passed unformatted (printf arguments are not expanded): FMPy's
                        formatting proxy keeps one process-wide logger and is not used.
        debug_logging   ``loggingOn`` for ``fmi2Instantiate``. pythonfmu FMUs send their log
                        messages (even an exception's text) only when this is on; the most
                        recent messages of a failing instance are included in the
                        :class:`CoSimulationError`.
        fmi_call_logger callable receiving a line per FMI call (FMPy's ``fmiCallLogger``); slows
                        the step loop down
    """

    def __init__(self, system: System, *, validate: bool = True,
                 logger: logging.Logger | Callable[[str, int, str, str], None] | None = None,
                 debug_logging: bool = False,
                 fmi_call_logger: Callable[[str], None] | None = None):
        self._closed = False
        self._instances: list[_Instance] = []
        self._by_name: dict[str, _Instance] = {}
        self._unzipdirs: dict[str, str] = {}
        self._instantiated = False
        self._used = False  # an FMI call beyond instantiation since the last reset
        self._overrides: dict[tuple[int, str], tuple[Any, StartValue]] = {}
        self._logger = logger
        self._debug_logging = bool(debug_logging)
        self._fmi_call_logger = fmi_call_logger
        self._fmu_log: collections.deque = collections.deque(maxlen=200)
        self._validate = bool(validate)
        self.last_run_wall_time: float | None = None
        """Wall-clock seconds of the last run's initialisation and step loop."""
        self.last_run_steps: int | None = None
        """Number of communication steps of the last run."""

        self._define(system)

        # one callback structure per master: FMU log messages go to this master only
        self._log_callback = fmi2CallbackLoggerTYPE(self._on_fmu_log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._log_callback
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks.componentEnvironment = None

    # ---------------------------------------------------------------- definition & validation

    def _define(self, system: System) -> None:
        problems: list[str] = []
        specs = list(getattr(system, "fmus", None) or [])
        if not specs:
            raise SystemDefinitionError("the system has no FMUs")
        seen: set[str] = set()
        mds: dict[str, Any] = {}
        valid_specs: list[tuple[FmuSpec, str]] = []
        for spec in specs:
            if not isinstance(spec, FmuSpec):
                problems.append(f"expected an FmuSpec, got {spec!r}")
                continue
            name = spec.instance_name
            if not isinstance(name, str) or not name or "." in name or name != name.strip():
                problems.append(f"invalid instance name {name!r} (FMU {spec.path}): a non-empty "
                                "string without '.' or surrounding spaces is required")
                continue
            if name in seen:
                problems.append(f"duplicate instance name '{name}'")
                continue
            seen.add(name)
            path = os.path.abspath(os.fspath(spec.path))
            if path not in mds:
                if not os.path.isfile(path):
                    problems.append(f"instance '{name}': FMU file not found: {path}")
                    mds[path] = None
                else:
                    try:
                        md = read_model_description(path, validate=self._validate)
                    except Exception as e:  # fmpy raises plain Exception/ValidationError
                        problems.append(f"instance '{name}': cannot read the model description "
                                        f"of {path}: {e}")
                        md = None
                    else:
                        if md.fmiVersion != "2.0":
                            problems.append(f"instance '{name}': {path} is an FMI "
                                            f"{md.fmiVersion} FMU; only FMI 2.0 is supported")
                            md = None
                        elif md.coSimulation is None:
                            problems.append(f"instance '{name}': {path} does not support "
                                            "co-simulation")
                            md = None
                    mds[path] = md
            if mds[path] is not None:
                valid_specs.append((spec, path))
        if problems:
            raise SystemDefinitionError(problems)

        for index, (spec, path) in enumerate(valid_specs):
            inst = _Instance(index, spec, path, mds[path])
            self._instances.append(inst)
            self._by_name[inst.name] = inst

        # connections
        connections: list[Connection] = []
        for c in list(getattr(system, "connections", None) or []):
            if isinstance(c, str):
                try:
                    c = connect(c)
                except SystemDefinitionError as e:
                    problems.append(str(e))
                    continue
            if not isinstance(c, Connection):
                problems.append(f"expected a Connection, got {c!r}")
                continue
            connections.append(c)
        drivers: dict[tuple[int, str], list[Connection]] = {}
        resolved = []
        for c in connections:
            src = self._resolve(c.source, f"connection '{c}': source", problems)
            tgt = self._resolve(c.target, f"connection '{c}': target", problems)
            if src is None or tgt is None:
                continue
            (si, sv), (ti, tv) = src, tgt
            bad = False
            if sv.causality != "output":
                problems.append(f"connection '{c}': source '{c.source}' is not an output "
                                f"(causality '{sv.causality}') of {si.label}; its outputs: "
                                f"{_quote_list(v.name for v in si.outputs())}")
                bad = True
            if tv.causality != "input":
                inputs = [v.name for v in ti.md.modelVariables if v.causality == "input"]
                problems.append(f"connection '{c}': target '{c.target}' is not an input "
                                f"(causality '{tv.causality}') of {ti.label}; its inputs: "
                                f"{_quote_list(inputs)}")
                bad = True
            for end, v in ((c.source, sv), (c.target, tv)):
                if v.type not in _CALL_TYPE:
                    problems.append(f"connection '{c}': '{end}' is of type {v.type}; only Real, "
                                    "Integer, Enumeration and Boolean connections are supported")
                    bad = True
            if not bad and sv.type != tv.type:
                problems.append(f"connection '{c}': type mismatch: source '{c.source}' is "
                                f"{sv.type}, target '{c.target}' is {tv.type}")
                bad = True
            drivers.setdefault((ti.index, tv.name), []).append(c)
            if not bad:
                resolved.append((si, sv, ti, tv))
        for (ti, tname), cs in drivers.items():
            if len(cs) > 1:
                problems.append(f"input '{self._instances[ti].name}.{tname}' is driven by "
                                f"{len(cs)} connections: {_quote_list(str(c) for c in cs)}")
        self._connections = connections
        self._driven = {key: cs[0] for key, cs in drivers.items()}

        # connection groups: (source instance, target instance, call type) -> [(src vr, tgt vr)]
        groups: dict[tuple[int, int, str], list[tuple[int, int]]] = {}
        for si, sv, ti, tv in resolved:
            key = (si.index, ti.index, _CALL_TYPE[sv.type])
            groups.setdefault(key, []).append((sv.valueReference, tv.valueReference))
        self._groups = groups

        # start values of the specs
        self._spec_start: dict[tuple[int, str], tuple[Any, StartValue]] = {}
        for inst in self._instances:
            for var_name, value in dict(inst.spec.start_values or {}).items():
                entry = self._check_start_value(inst, var_name, value, problems)
                if entry is not None:
                    self._spec_start[(inst.index, var_name)] = entry
        if problems:
            raise SystemDefinitionError(problems)

    def _resolve(self, name: str, what: str, problems: list[str]):
        parts = _split_name(name)
        if parts is None:
            problems.append(f"{what} {name!r} is not of the form 'instance.variable'")
            return None
        inst_name, var_name = parts
        inst = self._by_name.get(inst_name)
        if inst is None:
            close = _close_matches(inst_name, self._by_name)
            hint = f"; did you mean {_quote_list(close)}?" if close else ""
            problems.append(f"{what} '{name}': unknown instance '{inst_name}' (instances: "
                            f"{_quote_list(self._by_name)}){hint}")
            return None
        var = inst.variables.get(var_name)
        if var is None:
            problems.append(f"{what} '{name}': {self._unknown_variable(inst, var_name)}")
            return None
        return inst, var

    @staticmethod
    def _unknown_variable(inst: _Instance, var_name: str) -> str:
        close = _close_matches(var_name, inst.variables)
        if close:
            hint = f"close matches: {_quote_list(close)}"
        else:
            hint = f"its variables: {_quote_list(inst.variables)}"
        return f"{inst.label} has no variable '{var_name}'; {hint}"

    def _check_start_value(self, inst: _Instance, var_name: str, value: Any,
                           problems: list[str]):
        what = f"start value '{inst.name}.{var_name}'"
        var = inst.variables.get(var_name) if isinstance(var_name, str) else None
        if var is None:
            problems.append(f"{what}: {self._unknown_variable(inst, str(var_name))}")
            return None
        settable = (var.variability != "constant" and (
            var.causality in ("parameter", "input")
            or (var.causality == "local" and var.initial in ("exact", "approx"))))
        if not settable:
            problems.append(f"{what}: '{var_name}' of {inst.label} cannot be given a start value "
                            f"(causality '{var.causality}', variability '{var.variability}', "
                            f"initial '{var.initial}'); only parameters, inputs and variables "
                            "with initial 'exact' or 'approx' can")
            return None
        driver = self._driven.get((inst.index, var_name))
        if driver is not None:
            problems.append(f"{what}: input '{inst.name}.{var_name}' is driven by connection "
                            f"'{driver}', which would overwrite the start value")
            return None
        kind = var.type
        ok, converted = False, None
        if kind == "Real":
            if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
                ok, converted = True, float(value)
        elif kind in ("Integer", "Enumeration"):
            if isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)):
                ok, converted = True, int(value)
            elif isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)) \
                    and float(value).is_integer():
                ok, converted = True, int(value)
            if ok and not _INT_MIN <= converted <= _INT_MAX:
                ok = False
        elif kind == "Boolean":
            if isinstance(value, (bool, np.bool_)):
                ok, converted = True, bool(value)
            elif isinstance(value, numbers.Real) and value in (0, 1):
                ok, converted = True, bool(value)
        else:
            problems.append(f"{what}: '{var_name}' of {inst.label} is of type {kind}; only Real, "
                            "Integer, Enumeration and Boolean start values are supported")
            return None
        if not ok:
            problems.append(f"{what}: {value!r} is not a valid {kind} value for '{var_name}' of "
                            f"{inst.label}")
            return None
        return var, converted

    def _check_start_values(self, start_values: Mapping | None, problems: list[str]):
        """``{"inst.var": v}`` or ``{"inst": {"var": v}}`` -> {(index, var): (variable, value)}."""
        result: dict[tuple[int, str], tuple[Any, StartValue]] = {}
        if not start_values:
            return result
        if not isinstance(start_values, Mapping):
            problems.append(f"start values must be a mapping, got {start_values!r}")
            return result
        items: list[tuple[str, str, Any, str]] = []
        for key, value in start_values.items():
            if isinstance(value, Mapping):
                for var_name, v in value.items():
                    items.append((key, var_name, v, f"{key}.{var_name}"))
            else:
                parts = _split_name(key)
                if parts is None:
                    problems.append(f"start value {key!r}: expected 'instance.variable'")
                    continue
                items.append((parts[0], parts[1], value, key))
        for inst_name, var_name, value, label in items:
            inst = self._by_name.get(inst_name)
            if inst is None:
                close = _close_matches(str(inst_name), self._by_name)
                hint = f"; did you mean {_quote_list(close)}?" if close else ""
                problems.append(f"start value '{label}': unknown instance '{inst_name}' "
                                f"(instances: {_quote_list(self._by_name)}){hint}")
                continue
            entry = self._check_start_value(inst, var_name, value, problems)
            if entry is not None:
                result[(inst.index, var_name)] = entry
        return result

    # ---------------------------------------------------------------- public helpers

    @property
    def instance_names(self) -> list[str]:
        """Instance names in system order."""
        return [inst.name for inst in self._instances]

    @property
    def connections(self) -> list[Connection]:
        """The system's connections."""
        return list(self._connections)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran (also after a failed run)."""
        return self._closed

    def model_description(self, instance: str):
        """FMPy's ``ModelDescription`` of an instance."""
        return self._instance(instance).md

    def outputs(self, instance: str) -> list[str]:
        """Names of an instance's output variables, in model-description order."""
        return [v.name for v in self._instance(instance).outputs()]

    def default_record(self) -> list[str]:
        """What ``record=None`` records: every Real/Integer/Enumeration/Boolean output of every
        instance, instance by instance (system order), by type (Real, Integer, Boolean), then in
        model-description order."""
        names = []
        for inst in self._instances:
            outs = [v for v in inst.outputs() if v.type in _CALL_TYPE]
            for t in _CALL_TYPES:
                names += [f"{inst.name}.{v.name}" for v in outs if _CALL_TYPE[v.type] == t]
        return names

    def result_dtype(self, record: Sequence[str] | None = None) -> np.dtype:
        """The dtype of :meth:`run`'s result for a recording selection."""
        problems: list[str] = []
        columns = self._check_record(record, problems)
        if problems:
            raise SystemDefinitionError(problems)
        return self._dtype(columns)

    def _instance(self, name: str) -> _Instance:
        inst = self._by_name.get(name)
        if inst is None:
            raise SystemDefinitionError(f"unknown instance '{name}' (instances: "
                                        f"{_quote_list(self._by_name)})")
        return inst

    def _check_record(self, record, problems):
        if record is None:
            record = self.default_record()
        elif isinstance(record, str):
            problems.append(f"record must be a list of 'instance.variable' strings, got "
                            f"the string {record!r}")
            return []
        columns, seen = [], set()
        for name in record:
            resolved = self._resolve(name, "record", problems)
            if resolved is None:
                continue
            inst, var = resolved
            key = f"{inst.name}.{var.name}"
            if var.type not in _CALL_TYPE:
                problems.append(f"record '{key}': type {var.type} cannot be recorded (only Real, "
                                "Integer, Enumeration and Boolean)")
                continue
            if key in seen:
                problems.append(f"record '{key}' is listed twice")
                continue
            seen.add(key)
            columns.append((inst, var))
        return columns

    @staticmethod
    def _dtype(columns) -> np.dtype:
        return np.dtype([("time", np.float64)] + [
            (f"{inst.name}.{var.name}", _STORAGE_DTYPE[_CALL_TYPE[var.type]])
            for inst, var in columns])

    # ---------------------------------------------------------------- life cycle

    def __enter__(self) -> "Master":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def setup(self, start_values: Mapping | None = None) -> "Master":
        """Extract and instantiate every FMU (if not done yet) and set start-value overrides.

        Parameters:
            start_values  overrides applied on every following run, over the
                          :class:`FmuSpec` start values: ``{"instance.variable": value}`` or
                          ``{"instance": {"variable": value}}``. Replaces earlier overrides.

        Returns:
            the master (for chaining). Instances that have already run are reset.
        """
        self._check_open()
        problems: list[str] = []
        overrides = self._check_start_values(start_values, problems)
        if problems:
            raise SystemDefinitionError(problems)
        self._ensure_instances()
        if self._used:
            self.reset()
        self._overrides = overrides
        return self

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this Master is closed (after close() or a failed run); create "
                               "a new one")

    def _ensure_instances(self) -> None:
        if self._instantiated:
            return
        current: _Instance | None = None
        try:
            for inst in self._instances:
                current = inst
                if inst.path not in self._unzipdirs:
                    self._unzipdirs[inst.path] = _extracted_fmu(inst.path)
                inst.fmu = FMU2Slave(
                    guid=inst.md.guid,
                    unzipDirectory=self._unzipdirs[inst.path],
                    modelIdentifier=inst.md.coSimulation.modelIdentifier,
                    instanceName=inst.name,
                    fmiCallLogger=self._fmi_call_logger,
                )
                inst.state = "loaded"
                inst.fmu.instantiate(callbacks=self._callbacks, loggingOn=self._debug_logging)
                inst.state = "instantiated"
        except BaseException as e:
            self._abort()
            if not isinstance(e, Exception):
                raise
            function = getattr(e, "function", "fmi2Instantiate")
            raise CoSimulationError(
                f"instance '{current.name}' ({Path(current.path).name}): could not be loaded or "
                f"instantiated ({function}): {e}{self._log_hint(current.name)}",
                instance=current.name, function=function,
                fmu_log=self._instance_log(current.name)) from e
        self._instantiated = True

    def reset(self) -> None:
        """``fmi2Reset`` every instance; the next run re-applies all start values.

        :meth:`run` calls this itself when the instances have been used. After ``fmi2Reset``
        a pythonfmu model has re-run its ``__init__``.
        """
        self._check_open()
        if not self._instantiated:
            return
        current = None
        try:
            for inst in self._instances:
                current = inst
                inst.fmu.reset()
                inst.state = "instantiated"
        except BaseException as e:
            self._mark_failed(current, getattr(e, "status", None))
            self._abort()
            if isinstance(e, FMICallException):
                raise self._fmi_error(e, current, None, None, " during reset") from e
            raise
        self._used = False

    def close(self) -> None:
        """Terminate instances still initialised and free (``fmi2FreeInstance``) every instance.
        Idempotent; also called on leaving a ``with`` block. The shared libraries stay loaded
        and the extracted folders are kept for the process (see the module docstring)."""
        if self._closed:
            return
        self._abort()

    def _mark_failed(self, inst: _Instance | None, status: int | None) -> None:
        """Record that an FMI call of ``inst`` returned ``status`` (None: not an FMI status)."""
        if inst is None:
            return
        if status is not None and status >= 4:
            # fmi2Fatal: "it is not possible to call any other function for any of the FMU
            # instances" (FMI 2.0). pythonfmu 0.7.0 returns fatal when the model's Python code
            # raises, and fmi2FreeInstance on such an instance corrupts the interpreter.
            for other in self._instances:
                if other.path == inst.path:
                    other.state = "dead"
            # the dead instances keep pointers to this master's callbacks: keep them alive
            _KEEP_ALIVE.append((self._callbacks, self._log_callback))
        elif inst.state != "dead":
            inst.state = "failed"

    def _abort(self) -> None:
        """Terminate and free every instance, ignoring secondary errors, and close the master.

        Instances in ``stepping`` state get ``fmi2Terminate`` then ``fmi2FreeInstance``; an
        instance whose call failed with discard or error gets ``fmi2FreeInstance`` only; after
        a fatal status no function of that FMU is called again (its instances are left
        allocated, as FMI 2.0 requires).
        """
        for inst in self._instances:
            fmu = inst.fmu
            if fmu is None or inst.state == "dead":
                inst.fmu = None
                continue
            if inst.state == "stepping":
                try:
                    fmu.terminate()
                except Exception:
                    pass
            try:
                # fmi2FreeInstance only: the shared library stays loaded (see _extracted_fmu)
                if inst.state not in ("loaded", "freed") and fmu.component is not None:
                    fmu.fmi2FreeInstance(fmu.component)
            except Exception:
                pass
            inst.state = "freed"
            inst.fmu = None
        self._unzipdirs.clear()
        self._instantiated = False
        self._closed = True

    # ---------------------------------------------------------------- FMU logging

    def _on_fmu_log(self, component, instance_name, status, category, message) -> None:
        try:
            inst = instance_name.decode("utf-8", "replace") if instance_name else ""
            cat = category.decode("utf-8", "replace") if category else ""
            msg = message.decode("utf-8", "replace") if message else ""
            self._fmu_log.append((inst, int(status), cat, msg))
            lg = self._logger
            if lg is None:
                return
            if isinstance(lg, logging.Logger):
                level = _LOG_LEVELS[status] if 0 <= status < len(_LOG_LEVELS) else logging.ERROR
                lg.log(level, "[%s] %s%s", inst, f"{cat}: " if cat else "", msg)
            else:
                lg(inst, int(status), cat, msg)
        except Exception:  # never let an exception cross the C boundary
            pass

    def _instance_log(self, name: str) -> list[tuple[int, str, str]]:
        return [(s, c, m) for i, s, c, m in self._fmu_log if i == name]

    def _log_hint(self, name: str) -> str:
        messages = self._instance_log(name)
        important = [m for m in messages if m[0] >= 2] or messages
        if important:
            return "; FMU log: " + " | ".join(m[2] for m in important[-3:])
        if not self._debug_logging:
            return " (run with debug_logging=True to receive the FMU's log messages)"
        return ""

    def _fmi_error(self, e: FMICallException, inst: _Instance | None, t: float | None,
                   k: int | None, where: str) -> CoSimulationError:
        name = inst.name if inst is not None else "?"
        label = _STATUS_LABELS[e.status] if 0 <= e.status < len(_STATUS_LABELS) else "illegal"
        when = f" at t={t!r}" if t is not None else ""
        if k is not None:
            when += f" (communication step {k})"
        return CoSimulationError(
            f"instance '{name}': {e.function} failed with status {e.status} ({label})"
            f"{where}{when}{self._log_hint(name)}",
            instance=name, function=e.function, status=e.status, time=t, step=k,
            fmu_log=self._instance_log(name))

    # ---------------------------------------------------------------- running

    def run(self, *, stop_time: float, step_size: float = 1e-3, start_time: float = 0.0,
            coupling: str = "gauss-seidel", order: Sequence[str] | None = None,
            record: Sequence[str] | None = None,
            output_file: Union[str, os.PathLike, None] = None, keep_in_memory: bool = True,
            chunk_rows: int = DEFAULT_CHUNK_ROWS,
            start_values: Mapping | None = None) -> np.ndarray | None:
        """Simulate the system once (see :func:`simulate_system` for the parameters).

        ``start_values`` here apply to this run only, over the :meth:`setup` overrides and the
        :class:`FmuSpec` start values. Instantiates on first use and resets the instances if
        they have run before. On any failure every instance is freed and the master is closed.

        Returns:
            the structured result array, or None when ``keep_in_memory`` is false
        """
        self._check_open()
        plan = self._plan(stop_time=stop_time, step_size=step_size, start_time=start_time,
                          coupling=coupling, order=order, record=record, output_file=output_file,
                          keep_in_memory=keep_in_memory, chunk_rows=chunk_rows,
                          start_values=start_values)
        self._ensure_instances()
        if self._used:
            self.reset()
        self._fmu_log.clear()
        return self._execute(plan)

    def _plan(self, *, stop_time, step_size, start_time, coupling, order, record, output_file,
              keep_in_memory, chunk_rows, start_values) -> _RunPlan:
        problems: list[str] = []
        plan = _RunPlan()
        # grid
        grid_ok = True
        for label, value in (("stop_time", stop_time), ("step_size", step_size),
                             ("start_time", start_time)):
            if not isinstance(value, numbers.Real) or isinstance(value, bool) \
                    or not math.isfinite(value):
                problems.append(f"{label} must be a finite number, got {value!r}")
                grid_ok = False
        if grid_ok:
            t0, h, t1 = float(start_time), float(step_size), float(stop_time)
            if h <= 0.0:
                problems.append(f"step_size must be positive, got {step_size!r}")
            elif t1 < t0:
                problems.append(f"stop_time ({stop_time!r}) is before start_time "
                                f"({start_time!r})")
            else:
                ratio = (t1 - t0) / h
                n = int(round(ratio))
                if abs(ratio - n) > GRID_RTOL * max(1.0, abs(ratio)):
                    problems.append(
                        f"(stop_time - start_time) / step_size = ({stop_time!r} - "
                        f"{start_time!r}) / {step_size!r} = {ratio!r} is not an integer "
                        f"(relative tolerance {GRID_RTOL:g}): stop_time must lie on the grid "
                        "start_time + k*step_size")
                plan.start_time, plan.step_size, plan.n_steps = t0, h, n
                plan.t_end = t0 + n * h
        # coupling
        c = coupling.strip().lower().replace("_", "-") if isinstance(coupling, str) else coupling
        if c not in COUPLINGS:
            problems.append(f"coupling must be one of {_quote_list(COUPLINGS)}, got "
                            f"{coupling!r}")
        plan.coupling = c
        # order
        if order is None:
            plan.order = list(self._instances)
        else:
            if isinstance(order, str):
                order = [order]
            names = list(order)
            unknown = [n for n in names if n not in self._by_name]
            for n in unknown:
                close = _close_matches(str(n), self._by_name)
                hint = f"; did you mean {_quote_list(close)}?" if close else ""
                problems.append(f"order: unknown instance {n!r} (instances: "
                                f"{_quote_list(self._by_name)}){hint}")
            dups = sorted({n for n in names if names.count(n) > 1}, key=str)
            if dups:
                problems.append(f"order: instances listed more than once: {_quote_list(dups)}")
            missing = [n for n in self._by_name if n not in names]
            if missing:
                problems.append(f"order must list every instance exactly once; missing: "
                                f"{_quote_list(missing)}")
            plan.order = [self._by_name[n] for n in names if n in self._by_name]
        # recording
        plan.columns = self._check_record(record, problems)
        plan.dtype = self._dtype(plan.columns)
        if output_file is None and not keep_in_memory:
            problems.append("keep_in_memory=False needs an output_file (the result would be "
                            "lost)")
        plan.output_file = None if output_file is None else os.fspath(output_file)
        plan.keep_in_memory = bool(keep_in_memory)
        if not isinstance(chunk_rows, numbers.Integral) or isinstance(chunk_rows, bool) \
                or chunk_rows < 1:
            problems.append(f"chunk_rows must be a positive integer, got {chunk_rows!r}")
        else:
            plan.chunk_rows = int(chunk_rows)
        # start values: specs < setup() overrides < this run's
        merged = dict(self._spec_start)
        merged.update(self._overrides)
        merged.update(self._check_start_values(start_values, problems))
        plan.start_values = merged
        if problems:
            raise SystemDefinitionError(problems)
        return plan

    def _layout(self, columns):
        """Read buffers per (instance, call type), recording runs and connection groups."""
        layouts: dict[tuple[int, str], list[int]] = {}
        col_pos = []
        for inst, var in columns:
            key = (inst.index, _CALL_TYPE[var.type])
            lay = layouts.setdefault(key, [])
            col_pos.append((key, len(lay)))
            lay.append(var.valueReference)
        groups = []
        for (si, ti, t), pairs in self._groups.items():
            src_vrs = [p[0] for p in pairs]
            tgt_vrs = [p[1] for p in pairs]
            lay = layouts.setdefault((si, t), [])
            offset = _find_sublist(lay, src_vrs)
            if offset < 0:
                offset = len(lay)
                lay.extend(src_vrs)
            groups.append((si, ti, t, tgt_vrs, offset))
        runs: list[list] = []  # [first column, n columns, (instance, type), first position]
        for j, (key, pos) in enumerate(col_pos):
            if runs and runs[-1][2] == key and runs[-1][3] + runs[-1][1] == pos:
                runs[-1][1] += 1
            else:
                runs.append([j, 1, key, pos])
        return layouts, groups, runs

    def _execute(self, plan: _RunPlan) -> np.ndarray | None:
        wall0 = _time.perf_counter()
        insts = self._instances
        t0, h, n_steps, t_end = plan.start_time, plan.step_size, plan.n_steps, plan.t_end
        layouts, groups, runs = self._layout(plan.columns)

        # bind buffers and calls (no FMI call yet)
        buffers: dict[tuple[int, str], tuple[Any, Any, int]] = {}
        gets: dict[int, list[Callable[[], int]]] = {inst.index: [] for inst in insts}
        sets: dict[int, list[Callable[[], int]]] = {inst.index: [] for inst in insts}
        for inst in insts:
            for t in _CALL_TYPES:
                vrs = layouts.get((inst.index, t))
                if not vrs:
                    continue
                n = len(vrs)
                vr_arr = (ctypes.c_uint * n)(*vrs)
                values = (_CTYPE[t] * n)()
                buffers[(inst.index, t)] = (vr_arr, values, n)
                fget = _fmi_function(inst.fmu, f"fmi2Get{t}")
                gets[inst.index].append(partial(fget, inst.fmu.component, vr_arr, n, values))
        for si, ti, t, tgt_vrs, offset in groups:
            n = len(tgt_vrs)
            src_values = buffers[(si, t)][1]
            view = (_CTYPE[t] * n).from_buffer(src_values, offset * ctypes.sizeof(_CTYPE[t]))
            tgt = insts[ti]
            fset = _fmi_function(tgt.fmu, f"fmi2Set{t}")
            sets[ti].append(partial(fset, tgt.fmu.component, (ctypes.c_uint * n)(*tgt_vrs), n,
                                    view))
        order = plan.order

        # storage
        n_rows = n_steps + 1
        capacity = n_rows if plan.keep_in_memory else min(plan.chunk_rows, n_rows)
        storage = np.zeros(capacity, dtype=plan.dtype)
        names = plan.dtype.names
        rec_runs = []
        for j0, ncols, key, pos in runs:
            first = storage[names[j0 + 1]]
            dst = np.lib.stride_tricks.as_strided(
                first, shape=(capacity, ncols), strides=(storage.itemsize, first.itemsize))
            src = np.frombuffer(buffers[key][1], dtype=_BUFFER_DTYPE[key[1]])[pos:pos + ncols]
            rec_runs.append((dst, src))
        rec_runs = tuple(rec_runs)

        current: _Instance | None = None
        writer = None
        try:
            # ---- initialisation
            try:
                for inst in insts:
                    current = inst
                    self._used = True
                    inst.fmu.setupExperiment(startTime=t0, stopTime=t_end)
                    self._apply_start_values(inst, plan.start_values)
                for inst in insts:
                    current = inst
                    inst.fmu.enterInitializationMode()
                    inst.state = "initializing"
                for inst in insts:
                    current = inst
                    _call_all(gets[inst.index])
                for inst in order:
                    current = inst
                    _call_all(sets[inst.index])
                    if plan.coupling == "gauss-seidel":
                        _call_all(gets[inst.index])
                for inst in order:
                    current = inst
                    inst.fmu.exitInitializationMode()
                    inst.state = "stepping"
                for inst in order:
                    current = inst
                    _call_all(gets[inst.index])
            except FMICallException as e:
                self._mark_failed(current, e.status)
                raise self._fmi_error(e, current, t0, None, " during initialisation") from e
            current = None
            for dst, src in rec_runs:
                dst[0] = src

            # ---- step loop, in segments of chunk_rows rows
            gs = tuple((inst, tuple(sets[inst.index]), _fmi_function(inst.fmu, "fmi2DoStep"),
                        inst.fmu.component, tuple(gets[inst.index])) for inst in order)
            jac_sets = tuple((inst, c) for inst in order for c in sets[inst.index])
            jac_steps = tuple((inst, _fmi_function(inst.fmu, "fmi2DoStep"), inst.fmu.component)
                              for inst in order)
            jac_gets = tuple((inst, c) for inst in order for c in gets[inst.index])
            if plan.output_file is not None:
                writer = _CsvWriter(plan.output_file, plan.dtype)
            base = 0  # global row index of storage[0]
            flushed = 0  # rows [0, flushed) are complete (and written)
            while flushed < n_rows:
                if plan.keep_in_memory:
                    r_end = min(n_steps, flushed + plan.chunk_rows - 1)
                else:
                    base = flushed
                    r_end = min(n_steps, base + capacity - 1)
                k_lo = max(flushed - 1, 0)
                if r_end > k_lo:
                    if plan.coupling == "gauss-seidel":
                        _steps_gauss_seidel(gs, rec_runs, t0, h, k_lo, r_end, base)
                    else:
                        _steps_jacobi(jac_sets, jac_steps, jac_gets, rec_runs, t0, h, k_lo,
                                      r_end, base)
                segment = storage[flushed - base:r_end + 1 - base]
                segment["time"] = t0 + np.arange(flushed, r_end + 1, dtype=np.int64) * h
                if writer is not None:
                    writer.write(segment)
                flushed = r_end + 1

            # ---- end of run
            for inst in insts:
                current = inst
                inst.fmu.terminate()
                inst.state = "terminated"
            current = None
        except _StepFailure as f:
            self._mark_failed(f.instance, f.error.status)
            self._abort()
            t = t0 + f.k * h
            raise self._fmi_error(f.error, f.instance, t, f.k, "") from f.error
        except FMICallException as e:  # fmi2Terminate
            self._mark_failed(current, e.status)
            self._abort()
            raise self._fmi_error(e, current, t_end, None, " at the end of the run") from e
        except BaseException:
            self._abort()
            raise
        finally:
            if writer is not None:
                writer.close()
        self.last_run_wall_time = _time.perf_counter() - wall0
        self.last_run_steps = n_steps
        return storage if plan.keep_in_memory else None

    @staticmethod
    def _apply_start_values(inst: _Instance, start_values) -> None:
        by_type: dict[str, tuple[list[int], list]] = {}
        for (index, _name), (var, value) in start_values.items():
            if index != inst.index:
                continue
            vrs, values = by_type.setdefault(_CALL_TYPE[var.type], ([], []))
            vrs.append(var.valueReference)
            values.append(value)
        fmu = inst.fmu
        for t, (vrs, values) in by_type.items():
            if t == "Real":
                fmu.setReal(vrs, values)
            elif t == "Integer":
                fmu.setInteger(vrs, values)
            else:
                fmu.setBoolean(vrs, [1 if v else 0 for v in values])


# --------------------------------------------------------------------------------------------
# Step loops (module level, local variables only: no attribute or dictionary look-ups per step)
# --------------------------------------------------------------------------------------------


class _StepFailure(Exception):
    def __init__(self, instance: _Instance, k: int, error: FMICallException):
        super().__init__(str(error))
        self.instance, self.k, self.error = instance, k, error


def _fmi_name(call) -> str:
    func = getattr(call, "func", call)
    return getattr(func, "__name__", repr(func))


def _call_all(calls) -> None:
    for c in calls:
        status = c()
        if status > 1:
            raise FMICallException(_fmi_name(c), status)


def _steps_gauss_seidel(gs, rec_runs, t0, h, k_lo, k_hi, base) -> None:
    k, inst = k_lo, None
    try:
        for k in range(k_lo, k_hi):
            t = t0 + k * h
            for inst, pre, do_step, component, post in gs:
                for c in pre:
                    status = c()
                    if status > 1:
                        raise FMICallException(_fmi_name(c), status)
                status = do_step(component, t, h, 1)
                if status > 1:
                    raise FMICallException(_fmi_name(do_step), status)
                for c in post:
                    status = c()
                    if status > 1:
                        raise FMICallException(_fmi_name(c), status)
            row = k + 1 - base
            for dst, src in rec_runs:
                dst[row] = src
    except FMICallException as e:
        raise _StepFailure(inst, k, e) from e


def _steps_jacobi(jac_sets, jac_steps, jac_gets, rec_runs, t0, h, k_lo, k_hi, base) -> None:
    k, inst = k_lo, None
    try:
        for k in range(k_lo, k_hi):
            t = t0 + k * h
            for inst, c in jac_sets:
                status = c()
                if status > 1:
                    raise FMICallException(_fmi_name(c), status)
            for inst, do_step, component in jac_steps:
                status = do_step(component, t, h, 1)
                if status > 1:
                    raise FMICallException(_fmi_name(do_step), status)
            for inst, c in jac_gets:
                status = c()
                if status > 1:
                    raise FMICallException(_fmi_name(c), status)
            row = k + 1 - base
            for dst, src in rec_runs:
                dst[row] = src
    except FMICallException as e:
        raise _StepFailure(inst, k, e) from e


def _fmi_function(fmu: FMU2Slave, name: str):
    """The FMI function ``name`` of ``fmu``, called as ``f(component, *args) -> status``.

    Without an FMI call logger this is the ctypes function itself (FMPy's ``_call`` wrapper adds
    a dictionary look-up and logging checks per call); the caller checks the status. With a
    logger it is FMPy's method, which logs and raises ``FMICallException`` itself.
    """
    if getattr(fmu, "fmiCallLogger", None) is None:
        f = getattr(fmu, "_functions", {}).get(name)
        if f is not None:
            return f
    return getattr(fmu, name)


# Callbacks still referenced by instances left allocated after fmi2Fatal.
_KEEP_ALIVE: list[Any] = []

# Each FMU file is extracted once per process: {(path, size, mtime_ns): folder}.
_EXTRACTED: dict[tuple[str, int, int], str] = {}


def _extracted_fmu(path: str) -> str:
    """The folder ``path`` is extracted to, extracting it on first use in this process.

    Shared libraries are never unloaded (see the module docstring). Reusing one extraction per FMU file makes
    later masters load the same library file again (``dlopen`` returns the loaded handle)
    instead of mapping a new copy per master. The folders are removed at interpreter exit.
    """
    st = os.stat(path)
    key = (path, st.st_size, st.st_mtime_ns)
    folder = _EXTRACTED.get(key)
    if folder is None or not os.path.isdir(folder):
        folder = str(extract(path))
        _EXTRACTED[key] = folder
    return folder


@atexit.register
def _remove_extracted() -> None:
    for folder in _EXTRACTED.values():
        shutil.rmtree(folder, ignore_errors=True)
    _EXTRACTED.clear()


def _find_sublist(haystack: list[int], needle: list[int]) -> int:
    n = len(needle)
    for i in range(len(haystack) - n + 1):
        if haystack[i:i + n] == needle:
            return i
    return -1


# --------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------


class _CsvWriter:
    def __init__(self, path: str, dtype: np.dtype):
        self._file = open(path, "w", newline="\n")
        self._file.write(",".join(f'"{n}"' for n in dtype.names) + "\n")
        self._format = ",".join("%d" if dtype[n] == np.bool_ else "%.17g" for n in dtype.names)

    def write(self, rows: np.ndarray) -> None:
        if len(rows):
            self._file.write("\n".join(map(self._format.__mod__, rows.tolist())) + "\n")

    def close(self) -> None:
        self._file.close()


def write_csv(path: Union[str, os.PathLike], result: np.ndarray) -> None:
    """Write a structured result array as an FMPy-style CSV file (``%.17g`` floats, Booleans as
    ``0``/``1``), the same format :func:`simulate_system` writes."""
    writer = _CsvWriter(os.fspath(path), result.dtype)
    try:
        writer.write(result)
    finally:
        writer.close()


def read_csv(path: Union[str, os.PathLike], dtype: np.dtype | None = None) -> np.ndarray:
    """Read a CSV file written by the master (or by FMPy) into a structured array.

    Parameters:
        path   the CSV file: a header of quoted column names, then comma-separated numbers
        dtype  the structured dtype to return (e.g. ``result.dtype`` of the run that wrote it,
               to get Boolean columns back as ``bool``); None: every column float64

    Returns:
        a structured array with one field per column
    """
    with open(path, "r") as f:
        header = f.readline()
    names = [n.strip().strip('"') for n in header.rstrip("\r\n").split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=np.float64)
    if dtype is None:
        dtype = np.dtype([(n, np.float64) for n in names])
    else:
        dtype = np.dtype(dtype)
        if list(dtype.names) != names:
            raise ValueError(f"{path}: columns {names} do not match dtype fields "
                             f"{list(dtype.names)}")
    if data.shape[1] != len(names):
        raise ValueError(f"{path}: {len(names)} header columns but {data.shape[1]} values a row")
    result = np.empty(data.shape[0], dtype=dtype)
    for j, name in enumerate(names):
        result[name] = data[:, j]
    return result


# --------------------------------------------------------------------------------------------
# Façade
# --------------------------------------------------------------------------------------------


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

    Parameters:
        system          the :class:`System` (FMUs with instance names and start values,
                        connections ``"instance.output -> instance.input"``)
        stop_time       end of the simulation; ``(stop_time - start_time) / step_size`` must be
                        an integer N (within 1e-9 relative), else :class:`SystemDefinitionError`
        step_size       communication step size h (default 1 ms)
        start_time      start of the simulation; the grid is ``t_k = start_time + k*h``,
                        k = 0..N, computed from the integer k (no accumulation)
        coupling        ``"gauss-seidel"`` (default): instances step one after the other in
                        ``order`` and each sees the fresh outputs of those before it;
                        ``"jacobi"``: all inputs are set from the outputs at t_k before any
                        instance steps (one extra sample of delay in a loop of two FMUs)
        order           instance names in coupling order, each exactly once (default: the order
                        of ``system.fmus``)
        record          ``"instance.variable"`` names to record (any non-String variable), in
                        column order; None: every output of every instance (see
                        :meth:`Master.default_record`); ``[]``: only ``time``
        output_file     write the result as an FMPy-style CSV to this path (in chunks, during
                        the run); None: no file
        keep_in_memory  return the result array (preallocated for N+1 rows); False (requires
                        ``output_file``): only the file is written, memory stays flat, returns
                        None
        chunk_rows      rows per chunk written to the CSV (and the buffer size when not kept in
                        memory)
        start_values    start values for this run, over the FmuSpec ones:
                        ``{"instance.variable": value}`` or ``{"instance": {"variable": value}}``
        validate        validate the model descriptions against the FMI schema
        logger          receives the FMUs' log messages: a ``logging.Logger`` or a callable
                        ``logger(instance, status, category, message)``
        debug_logging   switch the FMUs' logging on (pythonfmu only reports exception texts
                        then)
        fmi_call_logger callable receiving a line per FMI call (FMPy's ``fmiCallLogger``)

    Returns:
        a NumPy structured array with a float64 ``time`` column and one column per recorded
        ``"instance.variable"`` (float64 for Real/Integer/Enumeration, bool for Boolean); row 0
        is the state after initialisation at ``start_time``, row k the values at t_k. None when
        ``keep_in_memory`` is false.

    Raises:
        SystemDefinitionError  for an ill-defined system, start value, selection or grid
        CoSimulationError      when an FMI call fails (names instance, function and time)
    """
    with Master(system, validate=validate, logger=logger, debug_logging=debug_logging,
                fmi_call_logger=fmi_call_logger) as master:
        return master.run(stop_time=stop_time, step_size=step_size, start_time=start_time,
                          coupling=coupling, order=order, record=record, output_file=output_file,
                          keep_in_memory=keep_in_memory, chunk_rows=chunk_rows,
                          start_values=start_values)
