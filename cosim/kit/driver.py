"""One controller FMU instance driven through ``fmpy.fmi2.FMU2Slave`` (an FMI 3.0 FMU through
:class:`tdpa.master.fmi3.Fmi3Slave`, the same calls), variables by the kit's names.

The kit speaks the reference core's names (``v``, ``f_ve``, ``f_out``, ``eps``, ...); a name map
turns them into the FMU's own. Every FMI call returns its status instead of raising, and the
messages the FMU logs are kept, so a check can say what the FMU answered.
"""
from __future__ import annotations

from ctypes import byref
from dataclasses import dataclass

from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2OK,
    fmi2Real,
    fmi2ValueReference,
)
from fmpy.logging import addLoggerProxy

__all__ = ["STATUS_NAMES", "status_name", "FmuFacts", "Instance"]

STATUS_NAMES = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal", 5: "fmi2Pending"}


def status_name(status: int) -> str:
    return STATUS_NAMES.get(status, f"status {status}")


def call(f, *args, **kwargs) -> int:
    """``f(*args, **kwargs)`` (an fmpy FMI call) as an FMI status: never raises on a non-OK one."""
    try:
        f(*args, **kwargs)
    except FMICallException as err:
        return err.status
    return fmi2OK


def instantiate_logged(*, guid: str, unzip_dir: str, model_identifier: str, instance_name: str,
                       logging_on: bool, on_log, fmi_version: str = "2.0") -> tuple[FMU2Slave, fmi2CallbackFunctions]:
    """An instantiated ``FMU2Slave`` (``fmi_version`` "3.0": a :class:`tdpa.master.fmi3.Fmi3Slave`)
    whose log messages reach ``on_log(status, category, text)`` (``category`` and ``text``
    decoded). Keep the returned callbacks alive as long as the instance."""
    if fmi_version == "3.0":
        from tdpa.master.fmi3 import Fmi3Slave

        def log3(name, status, category, message):
            on_log(status, category.decode(errors="replace") if category else None,
                   message.decode(errors="replace") if message else "")

        fmu = Fmi3Slave(guid=guid, unzipDirectory=unzip_dir, modelIdentifier=model_identifier,
                        instanceName=instance_name, on_log=log3)
        fmu.instantiate(loggingOn=logging_on)
        return fmu, None

    def logger(env, name, status, category, message):
        on_log(status, category.decode(errors="replace") if category else None,
               message.decode(errors="replace") if message else "")

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(callbacks))  # formats the variadic message, as fmpy does
    fmu = FMU2Slave(guid=guid, unzipDirectory=unzip_dir, modelIdentifier=model_identifier,
                    instanceName=instance_name)
    fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
    return fmu, callbacks


@dataclass(frozen=True)
class FmuFacts:
    """What the kit needs to know about an FMU to drive it (picklable, so a probe process gets it)."""

    unzip_dir: str
    guid: str
    model_identifier: str
    names: dict  # kit name -> FMU variable name, for the variables the FMU has
    value_references: dict  # kit name -> value reference
    types: dict  # kit name -> "Real" | "Integer" | "Boolean"
    can_get_set_state: bool
    can_serialize_state: bool
    fixed: tuple = ()  # kit names of the parameters with variability fixed
    outputs: tuple = ()  # kit names of the controller outputs the FMU has, in the core's order
    fmi_version: str = "2.0"
    fixed_step: float | None = None  # FMI 3 fixedInternalStepSize [s]


class Instance:
    """One instance (``fmi2Instantiate`` with logging on).

    ``set``/``get`` take kit names; calls return an FMI status (``fmi2OK`` = 0) and never raise
    on a non-OK status. ``messages`` holds what the FMU logged, as ``(status, text)``.
    """

    def __init__(self, facts: FmuFacts, instance_name: str = "kit"):
        self.facts = facts
        self.messages: list[tuple[int, str]] = []
        self.categories: list[str | None] = []  # the category of each message (None: NULL)

        def on_log(status, category, text):
            self.messages.append((status, text))
            self.categories.append(category)

        self.fmu, self._callbacks = instantiate_logged(
            guid=facts.guid, unzip_dir=facts.unzip_dir, model_identifier=facts.model_identifier,
            instance_name=instance_name, logging_on=True, on_log=on_log, fmi_version=facts.fmi_version)
        self._freed = False
        self.time = 0.0
        vr, ty = facts.value_references, facts.types
        self._order = tuple(n for n in facts.outputs if n in vr)
        self._out = {k: [n for n in self._order if ty[n] == k] for k in ("Real", "Integer", "Boolean")}
        self._out_vrs = {k: [vr[n] for n in names] for k, names in self._out.items()}
        # FMI 2.0: the value-reference and value arrays of the outputs made once, not per sample
        # (the kit reads them after every step)
        self._getters = []
        if facts.fmi_version != "3.0":
            for kind, c_type, get in (("Real", fmi2Real, self.fmu.fmi2GetReal),
                                      ("Integer", fmi2Integer, self.fmu.fmi2GetInteger),
                                      ("Boolean", fmi2Boolean, self.fmu.fmi2GetBoolean)):
                vrs = self._out_vrs[kind]
                if vrs:
                    self._getters.append((kind == "Boolean", self._out[kind], get,
                                          (fmi2ValueReference * len(vrs))(*vrs), len(vrs), (c_type * len(vrs))()))

    # ------------------------------------------------------------------ calls with a status

    call = staticmethod(call)

    def last_error(self) -> str:
        """The last message the FMU logged with status error or worse ('' if none)."""
        errors = [text for status, text in self.messages if status >= 2]
        return errors[-1] if errors else ""

    def set(self, values: dict) -> int:
        """Set variables by kit name, one fmi2Set call per type (as a host sets a step's inputs);
        the first non-OK status, or fmi2OK."""
        vr, ty = self.facts.value_references, self.facts.types
        by_type: dict[str, tuple[list, list]] = {}
        for name, value in values.items():
            vrs, vals = by_type.setdefault(ty[name], ([], []))
            vrs.append(vr[name])
            vals.append(value)
        for kind, (vrs, vals) in by_type.items():
            if kind == "Real":
                status = self.call(self.fmu.setReal, vrs, [float(v) for v in vals])
            elif kind == "Integer":
                status = self.call(self.fmu.setInteger, vrs, [int(v) for v in vals])
            else:
                status = self.call(self.fmu.setBoolean, vrs, [bool(v) for v in vals])
            if status != fmi2OK:
                return status
        return fmi2OK

    def outputs(self) -> dict:
        """The controller outputs the FMU has, by kit name, in the core's order."""
        out = {}
        if self._getters:
            component = self.fmu.component
            for boolean, names, get, vrs, n, values in self._getters:
                get(component, vrs, n, values)  # raises on a status worse than warning, as getReal
                out.update(zip(names, (bool(b) for b in values) if boolean else values, strict=True))
            return {n: out[n] for n in self._order}
        names, vrs = self._out, self._out_vrs
        if vrs["Real"]:
            out.update(zip(names["Real"], self.fmu.getReal(vrs["Real"]), strict=True))
        if vrs["Integer"]:
            out.update(zip(names["Integer"], self.fmu.getInteger(vrs["Integer"]), strict=True))
        if vrs["Boolean"]:
            out.update(zip(names["Boolean"], (bool(b) for b in self.fmu.getBoolean(vrs["Boolean"])), strict=True))
        return {n: out[n] for n in self._order}  # the core's order, for reports

    def initialize(self, parameters: dict, start_time: float = 0.0) -> tuple[int, str]:
        """setupExperiment, parameters, enter and exit initialisation mode.

        Returns ``(status, stage)``: the first non-OK status and the call that gave it, or
        ``(fmi2OK, "")``.
        """
        self.time = start_time
        for stage, action in (
            ("fmi2SetupExperiment", lambda: self.call(self.fmu.setupExperiment, startTime=start_time)),
            ("fmi2Set (parameters)", lambda: self.set(parameters)),
            ("fmi2EnterInitializationMode", lambda: self.call(self.fmu.enterInitializationMode)),
            ("fmi2ExitInitializationMode", lambda: self.call(self.fmu.exitInitializationMode)),
        ):
            status = action()
            if status != fmi2OK:
                return status, stage
        return fmi2OK, ""

    def step(self, inputs: dict, dt: float) -> int:
        """Set ``inputs``, fmi2DoStep from the instance's time over ``dt``; the time advances
        only on fmi2OK (the host retries a refused step from the same point)."""
        status = self.set(inputs)
        if status != fmi2OK:
            return status
        status = self.call(self.fmu.doStep, currentCommunicationPoint=self.time, communicationStepSize=dt)
        if status == fmi2OK:
            if dt != self._dt:  # a new step size starts a new grid at the current time
                self._t0, self._k, self._dt = self._time, 0, dt
            self._k += 1
            self._time = self._t0 + self._k * dt
        return status

    @property
    def time(self) -> float:
        """The instance's communication point: ``t0 + k dt`` from a step counter (never
        ``t += dt``); setting it (a start time, a restored FMU state) starts the grid there."""
        return self._time

    @time.setter
    def time(self, value: float) -> None:
        self._time, self._t0, self._k, self._dt = value, value, 0, None

    def free(self) -> None:
        """fmi2FreeInstance only: the library stays loaded (the probe process ends soon)."""
        if not self._freed:
            self._freed = True
            self.fmu.fmi2FreeInstance(self.fmu.component)
