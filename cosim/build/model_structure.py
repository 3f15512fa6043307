"""The model structure an FMU declares: which outputs depend on which inputs, which are computed
from parameters at initialisation, and the numbers every parser reads.

pythonfmu 0.7.0 writes every output ``initial="exact"`` with its start value and lists the
outputs without ``dependencies``, so an importer assumes that every output depends directly on
every input (a false algebraic loop between plant and controller) and that an output computed
from parameters keeps its default value in Initialization Mode. ``tdpa build`` rewrites that
part of each model description with :func:`declare_structure`:

- every output of both FMUs is computed in ``fmi2DoStep`` only (setting an input never changes
  an output before the next step): ``dependencies=""``, no direct feedthrough;
- an output whose value after initialisation depends on parameters (the plant's ``x``,
  ``v_true``, ``f_hc``, ``E_kinetic``, ...) is ``initial="calculated"``, without a start value,
  and listed in ``InitialUnknowns`` with those parameters as its dependencies; the glue makes it
  follow the parameters already in Initialization Mode. :func:`initial_dependencies` finds them
  by evaluating the adapter's own ``initial(params)`` with each parameter moved off its default
  (several values each, both directions); outputs no parameter moves stay ``initial="exact"``.

:data:`SMALLEST_POSITIVE` is the lower bound written for a Real that must be > 0 (FMI bounds
are inclusive): the smallest positive *normal* double. A subnormal literal such as ``5e-324``
makes C++ ``std::stod`` throw ``out_of_range``; :func:`unparsable_numbers` finds such numbers.
"""
from __future__ import annotations

import importlib.metadata
import math
import struct
import sys
import xml.etree.ElementTree as ET

__all__ = ["PROJECT_VERSION", "SMALLEST_POSITIVE", "initial_dependencies", "declare_structure", "unparsable_numbers",
           "NUMERIC_ATTRIBUTES"]

SMALLEST_POSITIVE = sys.float_info.min  # 2.2250738585072014e-308, DBL_MIN
# the version every FMU declares (fmiModelDescription's version): the project's
PROJECT_VERSION = importlib.metadata.version("tdpa-fmu")

# the attributes of a model description that hold numbers (FMI 2.0), and those of them that are integers
NUMERIC_ATTRIBUTES = frozenset({"start", "min", "max", "nominal", "startTime", "stopTime", "tolerance", "stepSize",
                                "factor", "offset", "valueReference", "index", "kg", "m", "s", "A", "K", "mol",
                                "cd", "rad", "numberOfEventIndicators", "maxOutputDerivativeOrder"})
_INTEGER_ATTRIBUTES = frozenset({"valueReference", "index", "kg", "m", "s", "A", "K", "mol", "cd", "rad",
                                 "numberOfEventIndicators", "maxOutputDerivativeOrder"})
_NOT_NUMBERS = ("String", "Boolean", "Enumeration")  # their start is text, a boolean or an item


def _candidates(value) -> list:
    """Values to move a parameter to, off its default ``value`` in both directions."""
    if isinstance(value, bool):
        return [not value]
    if isinstance(value, int):
        return [value + 1, value - 1, value * 2 + 3]
    moved = [value * 2.0, value * 0.5, value + 1e-3, value - 1e-3, value + 1.0, value - 1.0, -value]
    return [v for v in moved if v != value]


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return struct.pack("<d", float(a)) == struct.pack("<d", float(b))
    return a == b


def initial_dependencies(adapter) -> dict[str, tuple[str, ...]]:
    """``{output: parameters it depends on}`` after initialisation, for the outputs of the
    adapter module ``adapter`` (its ``default_parameters``, ``make_params``, ``initial`` and
    ``OUTPUT_NAMES``) that any parameter moves; the others are absent.

    A parameter moves an output when changing it alone changes the output, from the defaults
    and from every point one parameter away from them (so an effect that shows only once
    another parameter has moved, such as a stiffness once the start is in contact, is found)."""
    defaults = adapter.default_parameters()

    def outputs(values):
        try:
            _, out = adapter.initial(adapter.make_params(values))
        except ValueError:  # not a valid set of parameters
            return None
        return {name: getattr(out, name) for name in adapter.OUTPUT_NAMES}

    bases = [defaults] + [dict(defaults, **{name: value}) for name in defaults
                          for value in _candidates(defaults[name])[:1]]
    found: dict[str, list[str]] = {}
    for base_values in bases:
        base = outputs(base_values)
        if base is None:
            continue
        for name, value in base_values.items():
            for candidate in _candidates(value):
                moved = outputs(dict(base_values, **{name: candidate}))
                for out, v in (moved or {}).items():
                    if not _same(v, base[out]) and name not in found.setdefault(out, []):
                        found[out].append(name)
    order = list(defaults)
    return {out: tuple(sorted(params, key=order.index)) for out, params in found.items() if params}


def declare_structure(root: ET.Element, calculated: dict[str, tuple[str, ...]]) -> None:
    """Rewrite the ``ModelStructure`` of the FMI 2.0 model description ``root`` in place: every
    output without direct feedthrough, the outputs in ``calculated`` (``{output: parameters}``)
    ``initial="calculated"`` and in ``InitialUnknowns`` with those parameters' indices."""
    variables = list(root.iter("ScalarVariable"))
    index = {sv.get("name"): i for i, sv in enumerate(variables, start=1)}
    unknown = sorted(set(calculated) - set(index)) + sorted({p for ps in calculated.values() for p in ps} - set(index))
    if unknown:
        raise ValueError(f"model description has no variable(s) {', '.join(unknown)}")
    for sv in variables:
        if sv.get("name") in calculated:
            if sv.get("causality") != "output":
                raise ValueError(f"{sv.get('name')} is a {sv.get('causality')}, not an output")
            sv.set("initial", "calculated")
            for child in sv:
                child.attrib.pop("start", None)
    structure = root.find("ModelStructure")
    if structure is None:
        structure = ET.SubElement(root, "ModelStructure")
    outputs = structure.find("Outputs")
    for unknown_elem in (outputs if outputs is not None else ()):
        unknown_elem.set("dependencies", "")
    for old in structure.findall("InitialUnknowns"):
        structure.remove(old)
    if calculated:
        initial = ET.SubElement(structure, "InitialUnknowns")  # after Outputs and Derivatives
        for name in sorted(calculated, key=index.get):
            deps = " ".join(str(index[p]) for p in sorted(calculated[name], key=index.get))
            ET.SubElement(initial, "Unknown", index=str(index[name]), dependencies=deps)


def unparsable_numbers(xml_text: bytes | str) -> list[str]:
    """The numeric attributes of a model description that a C library would not read back as
    written: not a number, a subnormal or zero-underflowing literal (``strtod`` sets ``ERANGE``,
    ``std::stod`` throws), an overflow to infinity, or a non-integer where an integer is due.
    One line each, naming the element, the attribute and the value."""
    root = ET.fromstring(xml_text)
    problems = []
    for elem in root.iter():
        owner = elem.get("name") or ""
        for attr, text in elem.attrib.items():
            if attr not in NUMERIC_ATTRIBUTES or elem.tag in _NOT_NUMBERS:
                continue
            where = f"<{elem.tag}{' of ' + owner if owner else ''}> {attr}={text!r}"
            if attr in _INTEGER_ATTRIBUTES or elem.tag == "Integer":
                try:
                    value = int(text)
                except ValueError:
                    problems.append(f"{where}: not an integer")
                    continue
                if not -2**31 <= value < 2**31:
                    problems.append(f"{where}: beyond a 32-bit int")
                continue
            try:
                value = float(text)
            except ValueError:
                problems.append(f"{where}: not a number")
                continue
            if math.isinf(value) or math.isnan(value):
                problems.append(f"{where}: overflows a double (strtod: ERANGE)" if math.isinf(value)
                                else f"{where}: not a number")
            elif value != 0.0 and abs(value) < sys.float_info.min:
                problems.append(f"{where}: subnormal (strtod: ERANGE, std::stod: out_of_range)")
            elif value == 0.0 and any(ch in "123456789" for ch in text.split("e")[0].split("E")[0]):
                problems.append(f"{where}: underflows to 0 (strtod: ERANGE)")
    return problems
