"""A native C model for the model-independent FMI glue of ``fmu_src/native/``: its description
(:class:`NativeModel`, a table in Python) and the C header generated from it (``model_table.h``).

A model is its table plus its ``model.c`` (``fmu_src/native/README.md`` says what ``model.c``
provides). The table gives the variables in value-reference order, the parameters as the core's
parameter specs (name, kind, unit, default, range and the core's messages), the fields of the
model's state and outputs, and the FMU's names. From it :func:`header_text` writes the structs,
value references, defaults, ranges and field tables the glue reads; :mod:`tdpa.build.native`
writes the modelDescription.xml from the same table, so the C code, the XML and the Python core
cannot disagree. No FMI or build code here: this module depends on nothing but the standard library.
"""
from __future__ import annotations

import hashlib
import math
import sys
import uuid
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Field", "NativeModel", "NativeModelError", "GENERATED_HEADER", "adapter_facts", "fmi_ranges",
           "header_text", "model_token", "structs_text"]

GENERATED_HEADER = "model_table.h"
_C_TYPES = {"Real": "double", "Integer": "int", "Boolean": "int", "Int64": "long long"}
_KIND_CHARS = {"Real": "R", "Integer": "I", "Boolean": "B", "Int64": "L"}
_CAUSALITY_CHARS = {"input": "i", "output": "o", "parameter": "p"}


class NativeModelError(ValueError):
    """A native model's table is inconsistent (a name, kind or field that does not match)."""


@dataclass(frozen=True)
class Field:
    """One field of the model's state or outputs struct: ``kind`` ``"Real"``, ``"Integer"``,
    ``"Boolean"`` or ``"Int64"`` (a count that may pass 2**31); ``count`` > 1 makes it an array."""

    name: str
    kind: str
    count: int = 1


@dataclass(frozen=True)
class NativeModel:
    """Everything the glue, the build and the model description need to know about one model.

    The GUID (FMI 3: instantiationToken) is not written down: :func:`model_token` derives it from
    the table, so it changes whenever the interface does. ``variables`` are
    ``(name, kind, causality, unit, description)`` in value-reference order;
    every ``parameter`` variable is one of ``parameters`` (the core's specs, same order), every
    ``output`` one of ``output_fields``, and the inputs are the model's input struct in table
    order. ``source_dir`` holds ``model.c`` and the ``model_files`` it includes.
    """

    identifier: str  # FMI 2 modelIdentifier
    identifier_fmi3: str  # FMI 3 modelIdentifier
    state_magic: str  # 7 ASCII characters opening a serialised FMU state
    description: str
    author: str
    default_experiment: tuple[float, float, float]  # start, stop, step [s]
    variables: tuple[tuple[str, str, str, str, str], ...]
    parameters: tuple  # parameter specs: name, kind, default, minimum, strict_min, maximum, *_requirement()
    state_fields: tuple[Field, ...]
    output_fields: tuple[Field, ...]
    source_dir: Path
    model_files: tuple[str, ...] = ("model.c",)
    output_starts: dict = field(default_factory=dict)  # outputs before the first step (default 0)
    unchanged: str = "the state was left unchanged"  # ends the message of a refused step
    nominal_step: float = 0.0  # s; a step of another size gets step_warning once (0: never)
    step_warning: str = ""
    step_warning_above: bool = False  # warn only for a step above nominal_step (not one below it)
    # {output: parameters it depends on} after initialisation (initial="calculated"); others exact
    calculated: dict = field(default_factory=dict)
    # s, FMI 3 fixedInternalStepSize of a sampled model; 0: the model integrates over any step (no
    # fixedInternalStepSize, one model_step per communication step as in FMI 2)
    fixed_step: float = 0.001
    log_categories: tuple[tuple[str, str], ...] = (
        ("logStatusWarning", "Warnings (fmi2Warning)."),
        ("logStatusDiscard", "Refused steps (fmi2Discard)."),
        ("logStatusError", "Refused calls (fmi2Error)."),
    )
    # FMI 3.0 only: the variables <stem>_<axis> of these axes (consecutive, same kind, causality
    # and unit, so consecutive fields of their struct) are one array variable <stem> (or the name
    # fmi3_array_names gives it, e.g. where <stem> is also a scalar's name)
    fmi3_array_axes: tuple[str, ...] = ()
    fmi3_array_names: dict = field(default_factory=dict)
    # ``(name, bytes)`` of another model's files this model's C includes (sources/ has them under
    # that name; a C file among them is compiled only where it is included)
    included: tuple[tuple[str, bytes], ...] = ()

    def variables3(self) -> list[tuple]:
        """The FMI 3.0 variables in value-reference order, ``(name, kind, causality, unit,
        description, components)``: ``components`` the names of the table's variables it holds
        (itself for a scalar, an array's elements in order)."""
        out, i, axes = [], 0, self.fmi3_array_axes
        while i < len(self.variables):
            name, kind, causality, unit, description = self.variables[i]
            group = self.variables[i:i + len(axes)]
            stem = name[:-len(axes[0]) - 1] if axes and name.endswith(f"_{axes[0]}") else None
            if stem and len(group) == len(axes) and all(g[0] == f"{stem}_{a}" and g[1:4] == (kind, causality, unit)
                                                        for g, a in zip(group, axes, strict=True)):
                suffix = f" ({axes[0]})"
                text = description[:-len(suffix)] if description.endswith(suffix) else description
                out.append((self.fmi3_array_names.get(stem, stem), kind, causality, unit, text,
                            tuple(g[0] for g in group)))
                i += len(axes)
            else:
                out.append((name, kind, causality, unit, description, (name,)))
                i += 1
        return out

    def of(self, causality: str) -> list[tuple[str, str, str, str, str]]:
        return [v for v in self.variables if v[2] == causality]

    def c_sources(self) -> list[Path]:
        """The model's own files (model.c and the headers it includes)."""
        return [self.source_dir / name for name in self.model_files]

    def check(self) -> "NativeModel":
        """Return self, or raise :class:`NativeModelError` naming what does not match."""
        params = [v[0] for v in self.of("parameter")]
        if params != [s.name for s in self.parameters]:
            raise NativeModelError(f"{self.identifier}: the parameter variables {params} are not the parameter "
                                   f"specs {[s.name for s in self.parameters]} in order")
        for (name, kind, *_), spec in zip(self.of("parameter"), self.parameters, strict=True):
            if kind != spec.kind:
                raise NativeModelError(f"{self.identifier}: parameter {name} is a {kind} variable but a {spec.kind} "
                                       "spec")
        outputs = {f.name: f for f in self.output_fields}
        for name, kind, *_ in self.of("output"):
            if name not in outputs or outputs[name].kind != kind or outputs[name].count != 1:
                raise NativeModelError(f"{self.identifier}: output {name} ({kind}) is not a scalar field of "
                                       "output_fields")
        for name, kind, causality, *_ in self.variables:
            if kind not in ("Real", "Integer", "Boolean") or causality not in _CAUSALITY_CHARS:
                raise NativeModelError(f"{self.identifier}: variable {name}: kind {kind!r} / causality "
                                       f"{causality!r} is not supported by the glue")
        for part, fields_ in (("inputs", self.of("input")), ("parameters", self.parameters),
                              ("state_fields", self.state_fields), ("output_fields", self.output_fields)):
            if not fields_:
                raise NativeModelError(f"{self.identifier}: {part} is empty (C has no empty structs)")
        names3 = [v[0] for v in self.variables3()]
        if len(set(names3)) != len(names3):
            raise NativeModelError(f"{self.identifier}: the FMI 3.0 variable names {names3} are not unique "
                                   "(give an array another name in fmi3_array_names)")
        if len(self.state_magic) != 7 or not self.state_magic.isascii():
            raise NativeModelError(f"{self.identifier}: state_magic {self.state_magic!r} is not 7 ASCII characters")
        return self


def adapter_facts(cls) -> dict:
    """The :class:`NativeModel` fields a native model takes from its pythonfmu adapter class
    ``cls``: the description (marked as the native implementation), the author and the default
    experiment."""
    exp = cls.default_experiment
    return {"description": cls.description + " (native C99 implementation)", "author": cls.author,
            "default_experiment": (exp.start_time, exp.stop_time, exp.step_size)}


def fmi_ranges(specs) -> dict[str, tuple]:
    """``{parameter: (min, max)}`` (None: no bound) as an FMI model description declares them:
    FMI bounds are inclusive, so a Real that must be > m gets the next double above m as its min
    (above 0: the smallest positive normal double, since a subnormal literal overflows some XML
    readers' number parsers, C++'s std::stod among them), an Integer m + 1. Booleans have none."""
    ranges = {}
    for spec in specs:
        if spec.kind == "Boolean":
            continue
        lo = spec.minimum
        if lo is not None and spec.strict_min:
            if spec.kind != "Real":
                lo = int(lo) + 1
            else:
                lo = sys.float_info.min if lo == 0 else math.nextafter(float(lo), math.inf)
        ranges[spec.name] = (lo, spec.maximum)
    return ranges


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_double(x) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise NativeModelError(f"{x!r} is not a finite C double")
    return repr(x)


def _c_value(kind: str, value) -> str:
    return _c_double(value) if kind == "Real" else str(int(value))


def _struct(name: str, fields_) -> list[str]:
    lines = ["typedef struct {"]
    for f in fields_:
        lines.append(f"    {_C_TYPES[f.kind]} {f.name}{f'[{f.count}]' if f.count > 1 else ''};")
    return lines + [f"}} {name};", ""]


def _field_table(macro: str, struct: str, fields_) -> list[str]:
    rows = [f"{{{_c_string(f.name)}, '{_KIND_CHARS[f.kind]}', offsetof({struct}, {f.name}), {f.count}}}"
            for f in fields_]
    return [f"#define {macro} {{ \\", *(f"    {r}, \\" for r in rows), "}", ""]


def model_token(model: NativeModel, fmi_version: int = 2) -> str:
    """The GUID (FMI 2) or instantiationToken (FMI 3) of ``model``: a UUID of its generated
    header, so another interface (a variable, a default, a range, a state field) gets another."""
    digest = hashlib.sha256(f"tdpa-fmu native FMI {fmi_version}\n".encode()
                            + _header(model, fmi_version, "").encode()).digest()
    return "{" + str(uuid.UUID(bytes=digest[:16], version=4)) + "}"


def structs_text(model: NativeModel, prefix: str, name: str) -> str:
    """A header ``name`` with ``model``'s structs named ``<prefix>Inputs``, ``<prefix>Params``,
    ``<prefix>State``, ``<prefix>Outputs`` and its parameters' defaults as
    ``<PREFIX>_DEFAULT_PARAMS``: for a model whose C reuses ``model``'s model.c on them."""
    model.check()
    guard = name.upper().replace(".", "_")
    inputs = [Field(n, kind) for n, kind, *_ in model.of("input")]
    return "\n".join([
        f"/* {name}: {model.identifier}'s structs, generated by tdpa build (tdpa.build.native_model.structs_text)",
        " * from its table; do not edit. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        *_struct(f"{prefix}Inputs", inputs),
        *_struct(f"{prefix}Params", [Field(s.name, s.kind) for s in model.parameters]),
        *_struct(f"{prefix}State", model.state_fields),
        *_struct(f"{prefix}Outputs", model.output_fields),
        f"#define {prefix.upper()}_DEFAULT_PARAMS {{" + ", ".join(_c_value(s.kind, s.default) for s in model.parameters)
        + "}",
        "",
        "#endif",
        "",
    ])


def header_text(model: NativeModel, fmi_version: int = 2) -> str:
    """``model_table.h`` of ``model`` for the FMI ``fmi_version`` glue (2 or 3): the names, the
    structs, the value references, the parameters' defaults and ranges, the field tables."""
    return _header(model, fmi_version, model_token(model, fmi_version))


def _header(model: NativeModel, fmi_version: int, token: str) -> str:
    if fmi_version not in (2, 3):
        raise NativeModelError(f"FMI version {fmi_version!r}: the glue is FMI 2 or 3")
    model.check()
    identifier = model.identifier if fmi_version == 2 else model.identifier_fmi3
    # FMI 2.0: every table variable a scalar; FMI 3.0: arrays of consecutive fields (variables3)
    variables = [(*v, (v[0],)) for v in model.variables] if fmi_version == 2 else model.variables3()
    inputs = [Field(name, kind) for name, kind, *_ in model.of("input")]
    params = [Field(s.name, s.kind) for s in model.parameters]
    lines = [
        f"/* {GENERATED_HEADER} of {identifier}: generated by tdpa build (tdpa.build.native_model.header_text) from",
        " * the model's table; do not edit. The glue (native_model.h) reads the model through it. */",
        "#ifndef MODEL_TABLE_H",
        "#define MODEL_TABLE_H",
        "",
        f"#define MODEL_IDENTIFIER {_c_string(identifier)}",
        f"#define MODEL_TOKEN {_c_string(token)}",
        "#define MODEL_STATE_MAGIC {" + ", ".join(f"'{c}'" for c in model.state_magic) + ", 0}",
        f"#define MODEL_NOMINAL_STEP {_c_double(model.nominal_step)}",
        f"#define MODEL_STEP_WARNING {_c_string(model.step_warning)}",
        # the rule for the warning: 0 a step other than the nominal one, 1 only a longer one
        f"#define MODEL_STEP_WARNING_ABOVE {int(model.step_warning_above)}",
        f"#define MODEL_FIXED_STEP {_c_double(model.fixed_step)}",
        f"#define MODEL_UNCHANGED {_c_string(model.unchanged)}",
        "",
        "/* value references: the variables in table order */",
        "enum ModelValueReference {",
        *(f"    VR_{name} = {vr}," for vr, (name, *_) in enumerate(variables)),
        "};",
        f"#define MODEL_N_VARIABLES {len(variables)}",
        f"#define MODEL_N_PARAMETERS {len(params)}",
        f"#define MODEL_N_INPUT_FIELDS {len(inputs)}",
        f"#define MODEL_N_STATE_FIELDS {len(model.state_fields)}",
        f"#define MODEL_N_OUTPUT_FIELDS {len(model.output_fields)}",
        "",
        *_struct("ModelInputs", inputs),
        *_struct("ModelParams", params),
        *_struct("ModelState", model.state_fields),
        *_struct("ModelOutputs", model.output_fields),
        "/* the parameters' defaults (the core's), in ModelParams order */",
        "#define MODEL_DEFAULT_PARAMS {" + ", ".join(_c_value(s.kind, s.default) for s in model.parameters) + "}",
        "",
        "/* {name, kind, causality, offset in ModelData} */",
        "#define MODEL_VARIABLE_TABLE { \\",
    ]
    part = {"input": "in", "parameter": "params", "output": "out"}
    for name, kind, causality, _, _, components in variables:
        lines.append(f"    {{{_c_string(name)}, '{_KIND_CHARS[kind]}', '{_CAUSALITY_CHARS[causality]}', "
                     f"offsetof(ModelData, {part[causality]}.{components[0]})}}, \\")
    lines += ["}", ""]
    if fmi_version == 3:
        lines += ["/* values per variable: 1, or an array's length (its elements: consecutive fields) */",
                  "#define MODEL_VARIABLE_COUNT_TABLE {" + ", ".join(str(len(v[5])) for v in variables) + "}"]
        for name, kind, causality, _, _, components in variables:
            if len(components) > 1:  # refuses to compile unless the elements are consecutive
                struct = {"input": "ModelInputs", "parameter": "ModelParams", "output": "ModelOutputs"}[causality]
                first, last = (f"offsetof({struct}, {c})" for c in (components[0], components[-1]))
                lines.append(f"typedef char model_array_{name}_is_consecutive[({last} - {first} == "
                             f"{len(components) - 1} * sizeof({_C_TYPES[kind]})) ? 1 : -1];")
        lines += [""]
    lines += [ "/* {name, kind, offset, has_min, strict_min, has_max, min, max, not_finite, below, above}:",
              " * the core's ranges and messages */", "#define MODEL_PARAMETER_TABLE { \\"]
    for s in model.parameters:
        has_min, has_max = s.minimum is not None, s.maximum is not None
        lines.append(
            f"    {{{_c_string(s.name)}, '{_KIND_CHARS[s.kind]}', offsetof(ModelParams, {s.name}), {int(has_min)}, "
            f"{int(bool(s.strict_min))}, {int(has_max)}, {_c_double(s.minimum if has_min else 0.0)}, "
            f"{_c_double(s.maximum if has_max else 0.0)}, "
            f"{_c_string(s.finite_requirement() if s.kind == 'Real' else '')}, "
            f"{_c_string(s.min_requirement() if has_min else '')}, "
            f"{_c_string(s.max_requirement() if has_max else '')}}}, \\")
    lines += ["}", ""]
    lines += _field_table("MODEL_INPUT_FIELD_TABLE", "ModelInputs", inputs)
    lines += _field_table("MODEL_STATE_FIELD_TABLE", "ModelState", model.state_fields)
    lines += _field_table("MODEL_OUTPUT_FIELD_TABLE", "ModelOutputs", model.output_fields)
    lines += ["#endif", ""]
    return "\n".join(lines)
