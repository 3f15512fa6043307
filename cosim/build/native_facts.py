"""What the native FMUs are, as data: their names, compiler flags, the controller's table as a
:class:`tdpa.build.native_model.NativeModel`, the glue's files and the sources an FMU carries,
start values. The native builds (:mod:`tdpa.build.native`, :mod:`tdpa.build.native_fmi3`) and
the readme (:mod:`tdpa.build.readmes`, which the FMU also carries as its documentation) all read
them here, so neither imports the other."""
from __future__ import annotations

import dataclasses
import types
from pathlib import Path

from tdpa import fmu_src
from tdpa.build import targets
from tdpa.build.common import load_adapter
from tdpa.build.model_structure import initial_dependencies
from tdpa.build.native_model import GENERATED_HEADER, Field, NativeModel, adapter_facts, header_text

__all__ = ["NATIVE_NAME", "NATIVE_FMI3_NAME", "NATIVE_DIR", "CFLAGS", "FMI2_TARGETS", "FMI3_TARGETS",
           "BUILD_DESCRIPTION_OPTIONS", "LOG_CATEGORIES",
           "NativeBuildError", "controller_adapter", "controller_model", "glue_files", "fmu_sources", "c_files",
           "start_text", "start_values", "PLANT_NATIVE_NAME", "PLANT_NATIVE_FMI3_NAME", "plant_model"]

NATIVE_NAME = "PassivityControllerNative"
NATIVE_FMI3_NAME = "PassivityControllerFMI3"
NATIVE_DIR = Path(fmu_src.__file__).resolve().parent / "native"
# the model-independent glue: shared sources, then the FMI version's own
GLUE_SOURCES = ("glue_core.c", "fmu_state.c")
GLUE_HEADERS = ("native_model.h", "fmu_state.h")
FMI_GLUE = {2: "fmi2_glue.c", 3: "fmi3_glue.c"}
# the linux64 flags: exact doubles (tdpa.build.targets.FP_FLAGS: C99, no fast-math, no FMA
# contraction); every warning an error; only the FMI functions exported; no undefined symbol left
CFLAGS = targets.target_flags(targets.HOST)
# the FMI 2.0 platforms shipped (FMI 2.0 names no aarch64 folder: that binary is FMI 3's); FMI 3.0
# names them all
FMI2_TARGETS = tuple(t for t in targets.TARGETS if t.fmi2_platform)
FMI3_TARGETS = targets.TARGETS
# what the outputs' bit-exactness depends on, stated in the build description (a tool adds its own
# -fPIC / -shared): every target's floating-point flags (ISO C99, no fast-math, no contraction of
# a * b + c into a fused multiply-add)
BUILD_DESCRIPTION_OPTIONS = targets.FP_FLAGS
LOG_CATEGORIES = (
    ("logStatusWarning", "Warnings (fmi2Warning): a communication step other than 1 ms, once."),
    ("logStatusDiscard", "Refused steps (fmi2Discard): an input or result not finite or beyond 1e100."),
    ("logStatusError", "Refused calls (fmi2Error): call sequence, value reference, time, parameters, state."),
)


class NativeBuildError(RuntimeError):
    """A native model's table is inconsistent, or its sources did not compile."""


def controller_adapter() -> types.ModuleType:
    """The pythonfmu controller's adapter module: its VARIABLES table, its bundled core."""
    return load_adapter("PassivityController")


def _fields(cls, wide=()) -> tuple[Field, ...]:
    """The fields of a core dataclass as C fields: float Real, bool Boolean, int Integer (or
    Int64 for the names in ``wide``)."""
    kinds = {"float": "Real", "bool": "Boolean", "int": "Integer"}
    return tuple(Field(f.name, "Int64" if f.name in wide else kinds[str(f.type)]) for f in dataclasses.fields(cls))


def controller_model() -> NativeModel:
    """The PassivityController as a native model: the adapter's variables, its core's parameter
    specs, state and outputs (the core the adapter bundles, from the source folder), and
    ``fmu_src/native/controller/model.c``."""
    adapter = controller_adapter()
    core = adapter.CORE
    cls = adapter.PassivityController
    return NativeModel(
        identifier=NATIVE_NAME, identifier_fmi3=NATIVE_FMI3_NAME, state_magic="TDPAPCN",
        **adapter_facts(cls),
        variables=adapter.VARIABLES, parameters=core.PARAMETER_SPECS,
        state_fields=_fields(core.PassivityState, wide=("n",)), output_fields=_fields(core.PassivityOutputs),
        source_dir=NATIVE_DIR / "controller", model_files=("model.c", "model.h"),
        output_starts=dataclasses.asdict(core.initial_outputs(core.initial_state())),
        unchanged="the PO state was left unchanged", nominal_step=0.001,
        step_warning=("is not the 1 ms the defaults assume: each step is one sample with dT = the step, and the "
                      "reset rule counts tau in time"),
        log_categories=LOG_CATEGORIES,
    ).check()


def glue_files(fmi_version: int = 2) -> list[Path]:
    """The model-independent glue sources and headers for FMI ``fmi_version``."""
    return [NATIVE_DIR / n for n in (*GLUE_SOURCES, FMI_GLUE[fmi_version], *GLUE_HEADERS)]


def fmu_sources(model: NativeModel, fmi_version: int = 2) -> list[tuple[str, bytes]]:
    """``(name, bytes)`` of the FMU's ``sources/``: the glue, the model's files and its generated
    header, in one flat folder (the C files include each other by name)."""
    files = [(p.name, p.read_bytes()) for p in [*glue_files(fmi_version), *model.c_sources()]]
    files += list(model.included)
    names = [n for n, _ in files]
    if len(set(names)) != len(names) or GENERATED_HEADER in names:
        raise NativeBuildError(f"{model.identifier}: a model file has the name of a glue file: {names}")
    return files + [(GENERATED_HEADER, header_text(model, fmi_version).encode())]


def c_files(model: NativeModel, fmi_version: int = 2) -> list[str]:
    """The C files compiled into the binary (sources/ order)."""
    included = {n for n, _ in model.included}
    return [n for n, _ in fmu_sources(model, fmi_version) if n.endswith(".c") and n not in included]


def start_text(kind: str, value) -> str:
    """A start, min or max value as the model description writes it."""
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Integer":
        return str(int(value))
    return repr(float(value))


def start_values(model: NativeModel) -> dict[str, object]:
    """Start values: parameters their defaults, outputs ``output_starts`` (else 0), inputs 0."""
    starts = {s.name: s.default for s in model.parameters}
    starts.update(model.output_starts)
    return starts


# the native plant (tdpa.build.native_plant builds it): its model table
PLANT_NATIVE_NAME = "ExcaliburWallNative"
PLANT_NATIVE_FMI3_NAME = "ExcaliburWallFMI3"
PLANT_LOG_CATEGORIES = (
    ("logStatusWarning", "Warnings (fmi2Warning): a communication step above 10 ms, once."),
    ("logStatusDiscard", "Refused steps (fmi2Discard): a non-finite f_cmd or step, a step too long for the RK4 "
                         "sub-steps, or a result that would not be finite."),
    ("logStatusError", "Refused calls (fmi2Error): call sequence, value reference, time, parameters, state."),
)
_PLANT_STATE_REALS = ("x", "v", "x_meas", "v_meas", "f_applied", "E_actuator", "W_hand", "D_damping", "D_friction")


def plant_model() -> NativeModel:
    """The plant as a native model (the core the adapter bundles, from the source folder)."""
    adapter = load_adapter("ExcaliburWall")
    core = adapter.CORE
    cls = adapter.ExcaliburWall
    kinds = {"float": "Real", "bool": "Boolean"}
    p = core.ExcaliburParams()
    rule, h_warn = cls.STEP_WARNING
    return NativeModel(
        identifier=PLANT_NATIVE_NAME, identifier_fmi3=PLANT_NATIVE_FMI3_NAME, state_magic="TDPAEWN",
        **adapter_facts(cls),
        variables=adapter.VARIABLES, parameters=core.PARAMETER_SPECS,
        state_fields=(*(Field(n, "Real") for n in _PLANT_STATE_REALS), Field("n", "Int64"),
                      Field("n_pending", "Integer"), Field("oldest", "Integer"),
                      Field("f_pending", "Real", core.MAX_DELAY_SAMPLES)),
        output_fields=tuple(Field(f.name, kinds[str(f.type)]) for f in dataclasses.fields(core.PlantOutputs)),
        source_dir=NATIVE_DIR / "plant", model_files=("model.c", "model.h"),
        output_starts=dataclasses.asdict(core.outputs_of(p, core.initial_state(p, adapter.DEFAULT_STEP))),
        unchanged="the plant state was left unchanged",
        # the adapter's warning: once, for a step above 10 ms (tdpa_fmi_glue.CheckedSlave._warn_step_size)
        nominal_step=h_warn, step_warning_above=rule == "above",
        step_warning=(f"is above {h_warn!r} s, where the sampled loop no longer stands for the device's "
                      f"{1.0 / h_warn:g} Hz controller"),
        log_categories=PLANT_LOG_CATEGORIES,
        calculated=initial_dependencies(adapter),  # as the pythonfmu plant declares them
        fixed_step=0.0,  # RK4 over whatever step it is given: no fixed internal step in FMI 3
    ).check()
