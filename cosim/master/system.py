"""The system definition of the co-simulation master and its validation.

A :class:`System` lists FMU instances (:class:`FmuSpec`) and connections
``"instance.output -> instance.input"`` (:class:`Connection`). :class:`Definition` checks a system
against the FMUs' model descriptions, and :meth:`Definition.plan` checks one run's grid, coupling,
order, recording selection and start values, before any FMU is instantiated. Nothing here makes an
FMI call: the checks run on model descriptions alone (``read_description`` may supply them, so
they can be tested without FMU files). Every problem is a :class:`SystemDefinitionError`.
"""
from __future__ import annotations

import difflib
import math
import numbers
import os
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence, Union

import numpy as np
from tdpa.master.fmi3 import as_fmi2_types
from tdpa.master.results import result_dtype
from tdpa.variables import StartValue, VariableNameError, convert_start_value, quote_list, split_name

__all__ = [
    "FmuSpec",
    "Connection",
    "System",
    "connect",
    "SystemDefinitionError",
    "VariableNameError",
    "split_name",
    "Definition",
    "Instance",
    "RunPlan",
    "TimeGrid",
    "COUPLINGS",
    "DEFAULT_CHUNK_ROWS",
    "GRID_RTOL",
    "MAX_RESULT_BYTES",
]

COUPLINGS = ("gauss-seidel", "jacobi")
DEFAULT_CHUNK_ROWS = 65536
GRID_RTOL = 1e-9  # tolerance on (stop_time - start_time) / step_size being an integer
# the largest result array (or, streaming, chunk buffer) a run allocates; a run that would need
# more is refused before any FMU is instantiated, instead of failing in NumPy's allocator
MAX_RESULT_BYTES = 2 * 1024**3

CALL_TYPES = ("Real", "Integer", "Boolean")  # the FMI 2 get/set call types the master moves


@dataclass(frozen=True)
class FmuSpec:
    """One FMU instance of a :class:`System`.

    Attributes:
        path: path of the ``.fmu`` file (several specs may share one file: it is read and
            extracted once).
        instance_name: unique instance name (no ``.``), used in ``"instance.variable"`` strings.
        start_values: variable name -> start value (float, int or bool), applied before
            ``fmi2EnterInitializationMode`` on every run.
    """

    path: Union[str, os.PathLike]
    instance_name: str
    start_values: Mapping[str, StartValue] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """A connection ``source -> target``, both ``"instance.variable"`` strings.

    ``source`` must be an output and ``target`` an input of the same type (Real, Integer or
    Boolean). Each input can be driven by at most one connection.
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
        try:
            split_name(end)
        except VariableNameError as err:
            raise SystemDefinitionError(f"cannot parse connection {text!r}: {err}") from None
    return Connection(source, target)


@dataclass
class System:
    """A co-simulation system.

    Attributes:
        fmus: the FMU instances (their order is the default coupling order).
        connections: :class:`Connection` objects (or strings ``"a.y -> b.u"``, parsed with
            :func:`connect`).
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


def _close_matches(name: str, candidates: Iterable[str]) -> list[str]:
    return difflib.get_close_matches(name, list(candidates), n=5, cutoff=0.6)


class Instance:
    """One instance of a validated system: its model description and variables.

    ``fmu`` (the FMPy object) and ``state`` (none | loaded | instantiated | initializing |
    stepping | terminated | failed | dead | freed) belong to the run (:mod:`tdpa.master.run`).
    """

    __slots__ = ("index", "name", "spec", "path", "md", "variables", "fmu", "state")

    def __init__(self, index: int, spec: FmuSpec, path: str, md: Any):
        self.index = index
        self.name = spec.instance_name
        self.spec = spec
        self.path = path
        self.md = md
        self.variables = {v.name: v for v in md.modelVariables}
        self.fmu: Any = None
        self.state = "none"

    @property
    def label(self) -> str:
        return f"FMU '{Path(self.path).name}' (instance '{self.name}')"

    def outputs(self) -> list[Any]:
        return [v for v in self.md.modelVariables if v.causality == "output"]


class TimeGrid:
    """The communication grid ``t_k = start + k*step`` on the decimal grid.

    When ``start`` and ``step`` are short decimals (as ``1e-3`` is), ``t_k`` is the integer
    ``n0 + k*nh`` divided by ``10**d``: the correctly rounded decimal ``k/1000``, never an
    accumulated sum and never ``k * 0.001`` (which is ``0.0030000000000000001`` at k = 3).
    Otherwise ``t_k = start + k*step``.
    """

    def __init__(self, start: float, step: float, n_steps: int):
        self.start, self.step, self.n_steps = start, step, n_steps
        self._scaled: tuple[int, int, int] | None = None
        exps = [Decimal(repr(x)).as_tuple().exponent for x in (start, step)]
        if all(isinstance(e, int) for e in exps):
            d = max(0, -min(exps))
            if d <= 22:  # 10**d is an exact float
                den = 10**d
                n0, nh = (int(Decimal(repr(x)) * den) for x in (start, step))
                self._scaled = (n0, nh, den)
        # the numpy path needs exact float64 numerators
        self._exact_floats = self._scaled is not None and max(
            abs(self._scaled[0]), abs(self._scaled[0] + n_steps * self._scaled[1])) < 2**53

    def time(self, k: int) -> float:
        """``t_k``."""
        if self._scaled is None:
            return self.start + k * self.step
        n0, nh, den = self._scaled
        return (n0 + k * nh) / den  # int / int: correctly rounded

    def times(self, k_lo: int, k_hi: int) -> np.ndarray:
        """``t_k`` for ``k_lo <= k < k_hi`` (float64)."""
        if self._scaled is None:
            return self.start + np.arange(k_lo, k_hi, dtype=np.int64) * self.step
        if self._exact_floats:
            n0, nh, den = self._scaled
            return (n0 + np.arange(k_lo, k_hi, dtype=np.int64) * nh) / float(den)
        return np.array([self.time(k) for k in range(k_lo, k_hi)], dtype=np.float64)


class RunPlan:
    """Everything a run needs, validated before any FMI call."""

    __slots__ = ("grid", "coupling", "order", "columns", "dtype", "output_file", "keep_in_memory",
                 "chunk_rows", "start_values")


class Definition:
    """A system checked against its FMUs' model descriptions (no FMU is extracted or loaded).

    Args:
        system: the :class:`System`.
        validate: validate the model descriptions against the FMI schema.
        read_description: ``read_description(path, validate=...)`` -> FMPy ``ModelDescription``
            (default: ``fmpy.read_model_description``); each distinct file is read once.

    Raises:
        SystemDefinitionError: listing every problem found.
    """

    def __init__(self, system: System, *, validate: bool = True,
                 read_description: Callable[..., Any] | None = None):
        check_file = read_description is None  # a given reader may serve descriptions alone
        if read_description is None:
            from fmpy import read_model_description as read_description
        self.instances: list[Instance] = []
        self.by_name: dict[str, Instance] = {}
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
                mds[path] = self._read(name, path, validate, read_description, check_file, problems)
            if mds[path] is not None:
                valid_specs.append((spec, path))
        if problems:
            raise SystemDefinitionError(problems)

        for index, (spec, path) in enumerate(valid_specs):
            inst = Instance(index, spec, path, mds[path])
            self.instances.append(inst)
            self.by_name[inst.name] = inst
        self._connect(list(getattr(system, "connections", None) or []), problems)

        # start values of the specs
        self.spec_start: dict[tuple[int, str], tuple[Any, StartValue]] = {}
        for inst in self.instances:
            for var_name, value in dict(inst.spec.start_values or {}).items():
                entry = self._check_start_value(inst, var_name, value, problems)
                if entry is not None:
                    self.spec_start[(inst.index, var_name)] = entry
        if problems:
            raise SystemDefinitionError(problems)

    @staticmethod
    def _read(name: str, path: str, validate: bool, read_description, check_file: bool,
              problems: list[str]):
        if check_file and not os.path.isfile(path):
            problems.append(f"instance '{name}': FMU file not found: {path}")
            return None
        try:
            md = read_description(path, validate=validate)
        except Exception as e:  # fmpy raises plain Exception/ValidationError
            problems.append(f"instance '{name}': cannot read the model description of {path}: {e}")
            return None
        if md.fmiVersion not in ("2.0", "3.0"):
            problems.append(f"instance '{name}': {path} is an FMI {md.fmiVersion} FMU; only FMI "
                            "2.0 and 3.0 are supported")
            return None
        if md.fmiVersion == "3.0":  # the master's type names (tdpa.master.fmi3)
            as_fmi2_types(md)
        if md.coSimulation is None:
            problems.append(f"instance '{name}': {path} does not support co-simulation")
            return None
        return md

    def _connect(self, items: list, problems: list[str]) -> None:
        """Resolve the connections into ``driven`` and the connection ``groups``."""
        connections: list[Connection] = []
        for c in items:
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
            src = self.resolve(c.source, f"connection '{c}': source", problems)
            tgt = self.resolve(c.target, f"connection '{c}': target", problems)
            if src is None or tgt is None:
                continue
            (si, sv), (ti, tv) = src, tgt
            bad = False
            if sv.causality != "output":
                problems.append(f"connection '{c}': source '{c.source}' is not an output "
                                f"(causality '{sv.causality}') of {si.label}; its outputs: "
                                f"{quote_list(v.name for v in si.outputs())}")
                bad = True
            if tv.causality != "input":
                inputs = [v.name for v in ti.md.modelVariables if v.causality == "input"]
                problems.append(f"connection '{c}': target '{c.target}' is not an input "
                                f"(causality '{tv.causality}') of {ti.label}; its inputs: "
                                f"{quote_list(inputs)}")
                bad = True
            for end, v in ((c.source, sv), (c.target, tv)):
                if v.type not in CALL_TYPES:
                    problems.append(f"connection '{c}': '{end}' is of type {v.type}; only Real, "
                                    "Integer and Boolean connections are supported")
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
                problems.append(f"input '{self.instances[ti].name}.{tname}' is driven by "
                                f"{len(cs)} connections: {quote_list(str(c) for c in cs)}")
        self.driven = {key: cs[0] for key, cs in drivers.items()}
        # connection groups: (source instance, target instance, call type) -> [(src vr, tgt vr)]
        self.groups: dict[tuple[int, int, str], list[tuple[int, int]]] = {}
        for si, sv, ti, tv in resolved:
            self.groups.setdefault((si.index, ti.index, sv.type), []).append(
                (sv.valueReference, tv.valueReference))

    # ---------------------------------------------------------------- names

    def instance(self, name: str) -> Instance:
        """The instance called ``name``."""
        inst = self.by_name.get(name)
        if inst is None:
            raise SystemDefinitionError(f"unknown instance '{name}' (instances: "
                                        f"{quote_list(self.by_name)})")
        return inst

    def _unknown_instance(self, what: str, label: str, inst_name: Any) -> str:
        close = _close_matches(str(inst_name), self.by_name)
        hint = f"; did you mean {quote_list(close)}?" if close else ""
        return (f"{what} '{label}': unknown instance '{inst_name}' (instances: "
                f"{quote_list(self.by_name)}){hint}")

    def resolve(self, name: str, what: str, problems: list[str]) -> tuple[Instance, Any] | None:
        """``"inst.var"`` -> ``(Instance, variable)``, or None with the problem appended."""
        try:
            inst_name, var_name = split_name(name)
        except VariableNameError as err:
            problems.append(f"{what} {err}")
            return None
        inst = self.by_name.get(inst_name)
        if inst is None:
            problems.append(self._unknown_instance(what, name, inst_name))
            return None
        var = inst.variables.get(var_name)
        if var is None:
            problems.append(f"{what} '{name}': {self._unknown_variable(inst, var_name)}")
            return None
        return inst, var

    @staticmethod
    def _unknown_variable(inst: Instance, var_name: str) -> str:
        close = _close_matches(var_name, inst.variables)
        if close:
            hint = f"close matches: {quote_list(close)}"
        else:
            hint = f"its variables: {quote_list(inst.variables)}"
        return f"{inst.label} has no variable '{var_name}'; {hint}"

    # ---------------------------------------------------------------- start values

    def _check_start_value(self, inst: Instance, var_name: str, value: Any, problems: list[str]):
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
        driver = self.driven.get((inst.index, var_name))
        if driver is not None:
            problems.append(f"{what}: input '{inst.name}.{var_name}' is driven by connection "
                            f"'{driver}', which would overwrite the start value")
            return None
        kind = var.type
        if kind not in CALL_TYPES:
            problems.append(f"{what}: '{var_name}' of {inst.label} is of type {kind}; only Real, "
                            "Integer and Boolean start values are supported")
            return None
        converted = convert_start_value(kind, value)
        if converted is None:
            problems.append(f"{what}: {value!r} is not a valid {kind} value for '{var_name}' of "
                            f"{inst.label}")
            return None
        return var, converted

    def check_start_values(self, start_values: Mapping | None,
                           problems: list[str]) -> dict[tuple[int, str], tuple[Any, StartValue]]:
        """``{"inst.var": v}`` -> ``{(index, var): (variable, value)}``, problems appended."""
        result: dict[tuple[int, str], tuple[Any, StartValue]] = {}
        if not start_values:
            return result
        if not isinstance(start_values, Mapping):
            problems.append(f"start values must be a mapping, got {start_values!r}")
            return result
        for key, value in start_values.items():
            try:
                parts = split_name(key)
            except VariableNameError as err:
                problems.append(f"start value {err}")
                continue
            inst = self.by_name.get(parts[0])
            if inst is None:
                problems.append(self._unknown_instance("start value", key, parts[0]))
                continue
            entry = self._check_start_value(inst, parts[1], value, problems)
            if entry is not None:
                result[(inst.index, parts[1])] = entry
        return result

    # ---------------------------------------------------------------- recording

    def default_record(self) -> list[str]:
        """Every Real/Integer/Boolean output of every instance, instance by instance (system
        order), by type (Real, Integer, Boolean), then in model-description order."""
        names = []
        for inst in self.instances:
            outs = inst.outputs()
            for t in CALL_TYPES:
                names += [f"{inst.name}.{v.name}" for v in outs if v.type == t]
        return names

    def check_record(self, record, problems: list[str]) -> list:
        """The recording selection as ``[(Instance, variable)]`` (None: :meth:`default_record`)."""
        if record is None:
            record = self.default_record()
        elif isinstance(record, str):
            problems.append(f"record must be a list of 'instance.variable' strings, got "
                            f"the string {record!r}")
            return []
        columns, seen = [], set()
        for name in record:
            resolved = self.resolve(name, "record", problems)
            if resolved is None:
                continue
            inst, var = resolved
            key = f"{inst.name}.{var.name}"
            if var.type not in CALL_TYPES:
                problems.append(f"record '{key}': type {var.type} cannot be recorded (only Real, "
                                "Integer and Boolean)")
                continue
            if key in seen:
                problems.append(f"record '{key}' is listed twice")
                continue
            seen.add(key)
            columns.append((inst, var))
        return columns

    # ---------------------------------------------------------------- a run

    def plan(self, *, stop_time, step_size, start_time, coupling, order, record, output_file,
             keep_in_memory, chunk_rows, start_values, overrides) -> RunPlan:
        """Check one run's settings (see :func:`tdpa.master.simulate_system`).

        ``start_values`` (this run's) win over ``overrides`` (checked entries, from
        :meth:`check_start_values`), which win over the specs' start values.
        """
        problems: list[str] = []
        plan = RunPlan()
        plan.grid = _check_grid(stop_time, step_size, start_time, problems)
        c = coupling.strip().lower().replace("_", "-") if isinstance(coupling, str) else coupling
        if c not in COUPLINGS:
            problems.append(f"coupling must be one of {quote_list(COUPLINGS)}, got {coupling!r}")
        plan.coupling = c
        plan.order = self._check_order(order, problems)
        plan.columns = self.check_record(record, problems)
        plan.dtype = result_dtype(plan.columns)
        if output_file is None and not keep_in_memory:
            problems.append("keep_in_memory=False needs an output_file (the result would be lost)")
        plan.output_file = None if output_file is None else os.fspath(output_file)
        plan.keep_in_memory = bool(keep_in_memory)
        if not isinstance(chunk_rows, numbers.Integral) or isinstance(chunk_rows, bool) \
                or chunk_rows < 1:
            problems.append(f"chunk_rows must be a positive integer, got {chunk_rows!r}")
        else:
            plan.chunk_rows = int(chunk_rows)
        if plan.grid is not None and not problems:
            _check_result_size(plan, stop_time, problems)
        merged = dict(self.spec_start)
        merged.update(overrides)
        merged.update(self.check_start_values(start_values, problems))
        plan.start_values = merged
        if problems:
            raise SystemDefinitionError(problems)
        return plan

    def _check_order(self, order, problems: list[str]) -> list[Instance]:
        if order is None:
            return list(self.instances)
        if isinstance(order, str):
            order = [order]
        names = list(order)
        for n in names:
            if n not in self.by_name:
                close = _close_matches(str(n), self.by_name)
                hint = f"; did you mean {quote_list(close)}?" if close else ""
                problems.append(f"order: unknown instance {n!r} (instances: "
                                f"{quote_list(self.by_name)}){hint}")
        dups = sorted({n for n in names if names.count(n) > 1}, key=str)
        if dups:
            problems.append(f"order: instances listed more than once: {quote_list(dups)}")
        missing = [n for n in self.by_name if n not in names]
        if missing:
            problems.append(f"order must list every instance exactly once; missing: "
                            f"{quote_list(missing)}")
        return [self.by_name[n] for n in names if n in self.by_name]


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _check_result_size(plan: RunPlan, stop_time, problems: list[str]) -> None:
    """The rows the run allocates (all ``n_steps + 1`` kept in memory, else one chunk) times the
    row size must stay within :data:`MAX_RESULT_BYTES`."""
    n_steps = plan.grid.n_steps
    rows = n_steps + 1 if plan.keep_in_memory else min(plan.chunk_rows, n_steps + 1)
    size = rows * plan.dtype.itemsize
    if size <= MAX_RESULT_BYTES:
        return
    need = f"{rows} rows x {plan.dtype.itemsize} bytes = {size} bytes ({size / 2**30:.3g} GiB)"
    limit = f"the {MAX_RESULT_BYTES / 2**30:g} GiB limit (tdpa.master.system.MAX_RESULT_BYTES)"
    if plan.keep_in_memory:
        problems.append(
            f"stop_time={stop_time!r}: {n_steps} steps of {plan.grid.step!r} s would keep a result of "
            f"{need} in memory, more than {limit}; shorten stop_time, record fewer variables, or "
            "stream the result to CSV (output_file=..., keep_in_memory=False)")
    else:
        problems.append(f"chunk_rows={plan.chunk_rows!r}: a chunk of {need} is more than {limit}; "
                        "use a smaller chunk_rows")


def _check_grid(stop_time, step_size, start_time, problems: list[str]) -> TimeGrid | None:
    for label, value in (("stop_time", stop_time), ("step_size", step_size),
                         ("start_time", start_time)):
        if not _is_number(value) or not math.isfinite(value):
            problems.append(f"{label} must be a finite number, got {value!r}")
            return None
    t0, h, t1 = float(start_time), float(step_size), float(stop_time)
    if h <= 0.0:
        problems.append(f"step_size must be positive, got {step_size!r}")
        return None
    if t1 < t0:
        problems.append(f"stop_time ({stop_time!r}) is before start_time ({start_time!r})")
        return None
    ratio = (t1 - t0) / h
    n = int(round(ratio))
    if abs(ratio - n) > GRID_RTOL * max(1.0, abs(ratio)):
        problems.append(
            f"(stop_time - start_time) / step_size = ({stop_time!r} - {start_time!r}) / "
            f"{step_size!r} = {ratio!r} is not an integer (relative tolerance {GRID_RTOL:g}): "
            "stop_time must lie on the grid start_time + k*step_size")
    return TimeGrid(t0, h, n)
