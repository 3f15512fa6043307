"""The run of the co-simulation master: the FMU life cycle, the FMU log and the errors.

:class:`Master` holds a validated :class:`~tdpa.master.system.Definition`, extracts and instantiates
the FMUs once, runs the system many times (``fmi2Reset`` between runs) with the loops of
:mod:`tdpa.master.loops`, records into the arrays and CSV of :mod:`tdpa.master.results`, and frees every
instance on close or failure. The FMI call sequence is documented in :mod:`tdpa.master`.
"""
from __future__ import annotations

import atexit
import collections
import logging
import os
import shutil
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence, Union

import numpy as np
from fmpy import calloc, extract, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from tdpa.master.fmi3 import Fmi3Slave
from tdpa.master.kernel import KernelProgram, kernel_problem
from tdpa.master.loops import StepFailure, bind, call_all, fmi_function, record_runs, steps_gauss_seidel, steps_jacobi
from tdpa.master.results import CsvWriter
from tdpa.master.system import DEFAULT_CHUNK_ROWS, Definition, Instance, RunPlan, System, SystemDefinitionError

if TYPE_CHECKING:
    from fmpy.model_description import ModelDescription

__all__ = ["Master", "CoSimulationError"]

_STATUS_LABELS = ("ok", "warning", "discard", "error", "fatal", "pending")
_LOG_LEVELS = (logging.INFO, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL,
               logging.INFO)

Logger = Union[logging.Logger, Callable[[str, int, str, str], None], None]


class CoSimulationError(RuntimeError):
    """An FMI call failed (or an instance could not be created) during a co-simulation.

    The message names the instance, the FMI function, the status and the time, and the FMU's
    reason: the first line of its first error message (with ``debug_logging``).

    Attributes:
        instance: instance name.
        function: the FMI function, e.g. ``"fmi2DoStep"``.
        status: the FMI status returned (2 discard, 3 error, 4 fatal) or None.
        time: the communication point (``t_k`` of the failed step, or the start time during
            initialisation) or None.
        step: the index ``k`` of the failed communication step, or None outside the loop.
        fmu_log: the instance's recent FMU log messages (``(status, category, message)``).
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


# Callbacks still referenced by instances left allocated after fmi2Fatal.
_KEEP_ALIVE: list[Any] = []

# Each FMU file is extracted once per process: {(path, size, mtime_ns): folder}.
_EXTRACTED: dict[tuple[str, int, int], str] = {}


def _extracted_fmu(path: str) -> str:
    """The folder ``path`` is extracted to, extracting it on first use in this process.

    Shared libraries are never unloaded (see :mod:`tdpa.master`). Reusing one extraction per
    FMU file makes later masters load the same library file again (``dlopen`` returns the loaded
    handle) instead of mapping a new copy per master. The folders are removed at exit.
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


def _apply_start_values(inst: Instance, start_values) -> None:
    by_type: dict[str, tuple[list[int], list]] = {}
    for (index, _name), (var, value) in start_values.items():
        if index != inst.index:
            continue
        vrs, values = by_type.setdefault(var.type, ([], []))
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


class Master:
    """Fixed-step co-simulation master for a :class:`System` of FMI 2.0 co-simulation FMUs.

    The constructor reads every model description (each distinct file once) and validates the
    system: nothing is extracted or instantiated yet. :meth:`setup` (or the first :meth:`run`)
    extracts each FMU file once and instantiates every instance; :meth:`run` simulates and can
    be called many times (it resets the instances between runs); :meth:`close` (or leaving a
    ``with`` block) terminates and frees everything. See :mod:`tdpa.master` for the exact FMI
    call sequence.

    Args:
        system: the :class:`System`.
        validate: validate the model descriptions against the FMI schema
            (``fmpy.read_model_description(validate=...)``); the system checks are always done.
        logger: receives the FMUs' log messages: a ``logging.Logger`` (levels mapped from the FMI
            status) or a callable ``logger(instance, status, category, message)`` with ``str``
            arguments and an ``int`` status. Messages are passed unformatted (printf arguments
            are not expanded): FMPy's formatting proxy keeps one process-wide logger.
        debug_logging: ``loggingOn`` for ``fmi2Instantiate``. pythonfmu FMUs send their log
            messages (even an exception's text) only when this is on; the first error message
            of a failing instance is included in the :class:`CoSimulationError`.
        fmi_call_logger: callable receiving a line per FMI call (FMPy's ``fmiCallLogger``);
            slows the step loop down.
        stepping: ``"auto"`` (default): the C stepping kernel (:mod:`tdpa.master.kernel`) when
            it is available and no ``fmi_call_logger`` is set, else the Python loop;
            ``"python"``: the Python loop of :mod:`tdpa.master.loops` (the reference); ``"kernel"``:
            the kernel or a ``RuntimeError`` saying why not. Both give the same results.
    """

    def __init__(self, system: System, *, validate: bool = True, logger: Logger = None,
                 debug_logging: bool = False, fmi_call_logger: Callable[[str], None] | None = None,
                 stepping: str = "auto"):
        if stepping not in ("auto", "python", "kernel"):
            raise ValueError(f"stepping = {stepping!r}: expected 'auto', 'python' or 'kernel'")
        self._stepping = stepping
        self.last_stepping: str | None = None  # "kernel" or "python": the loop of the last run
        self._closed = False
        self._unzipdirs: dict[str, str] = {}
        self._instantiated = False
        self._used = False  # an FMI call beyond instantiation since the last reset
        self._overrides: dict = {}
        self._logger = logger
        self._debug_logging = bool(debug_logging)
        self._fmi_call_logger = fmi_call_logger
        self._fmu_log: collections.deque = collections.deque(maxlen=200)
        self._definition = Definition(system, validate=bool(validate))
        self._instances = self._definition.instances

        # one callback structure per master: FMU log messages go to this master only
        self._log_callback = fmi2CallbackLoggerTYPE(self._on_fmu_log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._log_callback
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks.componentEnvironment = None

    # ---------------------------------------------------------------- public helpers

    @property
    def instance_names(self) -> list[str]:
        """Instance names in system order."""
        return [inst.name for inst in self._instances]

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran (also after a failed run)."""
        return self._closed

    def model_description(self, instance: str) -> ModelDescription:
        """FMPy's ``ModelDescription`` of an instance."""
        return self._definition.instance(instance).md

    def outputs(self, instance: str) -> list[str]:
        """Names of an instance's output variables, in model-description order."""
        return [v.name for v in self._definition.instance(instance).outputs()]

    def default_record(self) -> list[str]:
        """What ``record=None`` records: every Real/Integer/Boolean output of every instance,
        instance by instance (system order), by type (Real, Integer, Boolean), then in
        model-description order."""
        return self._definition.default_record()

    # ---------------------------------------------------------------- life cycle

    def __enter__(self) -> Master:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def setup(self, start_values: Mapping | None = None) -> Master:
        """Extract and instantiate every FMU (if not done yet) and set start-value overrides.

        Args:
            start_values: ``{"instance.variable": value}`` overrides applied on every following
                run, over the :class:`FmuSpec` start values. Replaces earlier overrides.

        Returns:
            The master (for chaining). Instances that have already run are reset.
        """
        self._check_open()
        problems: list[str] = []
        overrides = self._definition.check_start_values(start_values, problems)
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
        current: Instance | None = None
        try:
            for inst in self._instances:
                current = inst
                if inst.path not in self._unzipdirs:
                    self._unzipdirs[inst.path] = _extracted_fmu(inst.path)
                slave = FMU2Slave
                if inst.md.fmiVersion == "3.0":  # behind the FMI 2-shaped calls (tdpa.master.fmi3)
                    slave = partial(Fmi3Slave, on_log=lambda *a: self._on_fmu_log(None, *a))
                inst.fmu = slave(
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
        and the extracted folders are kept for the process (see :mod:`tdpa.master`).
        """
        if self._closed:
            return
        self._abort()

    def _mark_failed(self, inst: Instance | None, status: int | None) -> None:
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
        """The FMU's reason: the first line of its first message with status discard or worse.

        pythonfmu reports an exception escaping the model as "Fatal py exception encountered:
        [doStep] PyObject_CallMethod" followed by the exception (or "unknown error" when the
        model logged its reason itself, just before): of that report only the exception counts.
        """
        messages = self._instance_log(name)
        for _status, _category, text in [m for m in messages if m[0] >= 2] or messages[-1:]:
            lines = [line.strip() for line in text.splitlines() if line.strip()]
            if lines and lines[0].startswith("Fatal py exception"):
                lines = [line for line in lines[1:] if line != "unknown error"][-1:]
            if lines:
                return f"; FMU log: {lines[0]}"
        if not self._debug_logging:
            return " (run with debug_logging=True to receive the FMU's log messages)"
        return ""

    def _fmi_error(self, e: FMICallException, inst: Instance | None, t: float | None,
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
        """Simulate the system once (see :func:`tdpa.master.simulate_system` for the arguments).

        ``start_values`` here apply to this run only, over the :meth:`setup` overrides and the
        :class:`FmuSpec` start values. Instantiates on first use and resets the instances if
        they have run before. On any failure every instance is freed and the master is closed.

        Returns:
            The structured result array, or None when ``keep_in_memory`` is false.
        """
        self._check_open()
        plan = self._definition.plan(
            stop_time=stop_time, step_size=step_size, start_time=start_time, coupling=coupling,
            order=order, record=record, output_file=output_file, keep_in_memory=keep_in_memory,
            chunk_rows=chunk_rows, start_values=start_values, overrides=self._overrides)
        self._ensure_instances()
        if self._used:
            self.reset()
        self._fmu_log.clear()
        return self._execute(plan)

    def _initialise(self, plan: RunPlan, gets, sets) -> None:
        """Setup, start values, initialisation mode and the initial exchange (module doc)."""
        insts, grid = self._instances, plan.grid
        current: Instance | None = None
        try:
            for inst in insts:
                current = inst
                self._used = True
                inst.fmu.setupExperiment(startTime=grid.start, stopTime=grid.time(grid.n_steps))
                _apply_start_values(inst, plan.start_values)
            for inst in insts:
                current = inst
                inst.fmu.enterInitializationMode()
                inst.state = "initializing"
            for inst in insts:
                current = inst
                call_all(gets[inst.index])
            for inst in plan.order:
                current = inst
                call_all(sets[inst.index])
                if plan.coupling == "gauss-seidel":
                    call_all(gets[inst.index])
            for inst in plan.order:
                current = inst
                inst.fmu.exitInitializationMode()
                inst.state = "stepping"
            for inst in plan.order:
                current = inst
                call_all(gets[inst.index])
        except FMICallException as e:
            self._mark_failed(current, e.status)
            raise self._fmi_error(e, current, grid.start, None, " during initialisation") from e

    def _kernel_program(self, plan: RunPlan, gs, jacobi, storage, runs, buffers) -> KernelProgram | None:
        """The C kernel's program for this run, or None for the Python loop (``stepping``)."""
        program = None
        if self._stepping != "python":
            program = (KernelProgram.gauss_seidel(gs, storage, runs, buffers) if plan.coupling == "gauss-seidel"
                       else KernelProgram.jacobi(*jacobi, storage, runs, buffers))
            if program is None and self._stepping == "kernel":
                why = kernel_problem() or "an FMI call logger routes every call through fmpy's wrapper"
                raise RuntimeError(f"stepping='kernel' cannot be used: {why}")
        self.last_stepping = "python" if program is None else "kernel"
        return program

    def _execute(self, plan: RunPlan) -> np.ndarray | None:
        insts, grid, order = self._instances, plan.grid, plan.order
        h, n_steps = grid.step, grid.n_steps
        gets, sets, buffers, runs = bind(insts, plan.columns, self._definition.groups)

        n_rows = n_steps + 1
        capacity = n_rows if plan.keep_in_memory else min(plan.chunk_rows, n_rows)
        storage = np.zeros(capacity, dtype=plan.dtype)
        rec_runs = record_runs(storage, runs, buffers)

        current: Instance | None = None
        writer = None
        try:
            self._initialise(plan, gets, sets)
            for dst, src in rec_runs:
                dst[0] = src

            # ---- step loop, in segments of chunk_rows rows
            gs = tuple((inst, tuple(sets[inst.index]), fmi_function(inst.fmu, "fmi2DoStep"),
                        inst.fmu.component, tuple(gets[inst.index])) for inst in order)
            jac_sets = tuple((inst, c) for inst in order for c in sets[inst.index])
            jac_steps = tuple((inst, fmi_function(inst.fmu, "fmi2DoStep"), inst.fmu.component)
                              for inst in order)
            jac_gets = tuple((inst, c) for inst in order for c in gets[inst.index])
            program = self._kernel_program(plan, gs, (jac_sets, jac_steps, jac_gets), storage, runs, buffers)
            if plan.output_file is not None:
                writer = CsvWriter(plan.output_file, plan.dtype)
            base = 0  # global row index of storage[0]
            flushed = 0  # rows [0, flushed) are complete (and written)
            while flushed < n_rows:
                if plan.keep_in_memory:
                    r_end = min(n_steps, flushed + plan.chunk_rows - 1)
                else:
                    base = flushed
                    r_end = min(n_steps, base + capacity - 1)
                k_lo = max(flushed - 1, 0)
                times = grid.times(flushed, r_end + 1)  # t_k of the rows of this segment
                if r_end > k_lo:
                    # the steps k_lo .. r_end-1 start at t_k_lo .. t_(r_end-1)
                    starts = times[:r_end - flushed].tolist() if flushed == k_lo else \
                        [grid.time(k_lo), *times[:r_end - flushed].tolist()]
                    if program is not None:
                        program.run(starts, h, k_lo, base)
                    elif plan.coupling == "gauss-seidel":
                        steps_gauss_seidel(gs, rec_runs, starts, h, k_lo, base)
                    else:
                        steps_jacobi(jac_sets, jac_steps, jac_gets, rec_runs, starts, h, k_lo, base)
                segment = storage[flushed - base:r_end + 1 - base]
                segment["time"] = times
                if writer is not None:
                    writer.write(segment)
                flushed = r_end + 1

            # ---- end of run
            for inst in insts:
                current = inst
                inst.fmu.terminate()
                inst.state = "terminated"
            current = None
        except StepFailure as f:
            self._mark_failed(f.instance, f.error.status)
            self._abort()
            raise self._fmi_error(f.error, f.instance, grid.time(f.k), f.k, "") from f.error
        except FMICallException as e:  # fmi2Terminate
            self._mark_failed(current, e.status)
            self._abort()
            raise self._fmi_error(e, current, grid.time(n_steps), None,
                                  " at the end of the run") from e
        except BaseException:
            self._abort()
            raise
        finally:
            if writer is not None:
                writer.close()
        return storage if plan.keep_in_memory else None
