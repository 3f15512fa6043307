"""Names and start values of FMU variables: the one parser of ``"instance.variable"`` and the one
conversion of a start value to its FMI type.

The master (connections, start values, the recording selection), the scenarios and the command
line's ``--set``, and a sweep's ``--grid``/``--point``/``--list`` all go through these two
functions, so a name or a value is accepted or refused the same way everywhere. No FMI import
and no import of the rest of the package: the build code and the loop's data use it too.
"""
from __future__ import annotations

import math
import numbers
from typing import Any, Iterable, Union

__all__ = ["VariableNameError", "split_name", "quote_list", "StartValue", "FMI_INTEGER_RANGE",
           "convert_start_value"]

StartValue = Union[float, int, bool]

# FMI 2 and 3 Integer (fmi2Integer / fmi3Int32) start values are 32-bit
FMI_INTEGER_RANGE = (-(2**31), 2**31 - 1)


class VariableNameError(ValueError):
    """A name is not ``instance.variable`` (or its instance is not one of those allowed). The
    message is one line naming the name; ``name`` is the name as given."""

    def __init__(self, message: str, name: Any):
        super().__init__(message)
        self.name = name


def split_name(name: Any, instances: Iterable[str] | None = None, *, dotted: bool = True,
               example: str = "") -> tuple[str, str]:
    """``" inst.var "`` -> ``("inst", "var")``: the one parser of ``"instance.variable"`` names.

    Args:
        name: the name (surrounding blanks are ignored).
        instances: when given, the instance must be one of these.
        dotted: whether the variable may contain dots (FMI structured names such as ``a.b[1]``);
            the instance never can.
        example: shown in the message of a malformed name, e.g. ``"controller.eps"``.

    Raises:
        VariableNameError: ``'eps' is not instance.variable`` or
            ``'robot.eps': unknown instance 'robot'; the instances are controller, plant``.
    """
    text = name.strip() if isinstance(name, str) else name
    inst, sep, var = text.partition(".") if isinstance(text, str) else ("", "", "")
    if not sep or not inst or not var or (not dotted and "." in var):
        hint = f" (e.g. {example})" if example else ""
        raise VariableNameError(f"{text!r} is not instance.variable{hint}", name)
    if instances is not None:
        instances = list(instances)
        if inst not in instances:
            raise VariableNameError(f"{text!r}: unknown instance {inst!r}; the instances are "
                                    f"{', '.join(instances)}", name)
    return inst, var


def quote_list(names: Iterable[str], limit: int = 12) -> str:
    """``'a', 'b', ... (n more)`` for messages."""
    names = list(names)
    text = ", ".join(repr(n) for n in names[:limit])
    if len(names) > limit:
        text += f", ... ({len(names) - limit} more)"
    return text or "(none)"


def _is_bool(value: Any) -> bool:
    # numpy's bool is not a Python bool; accept it without importing numpy
    return isinstance(value, bool) or type(value).__name__ == "bool_"


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not _is_bool(value)


def convert_start_value(kind: str, value: Any) -> StartValue | None:
    """``value`` as a start value of FMI type ``kind`` ("Real", "Integer", "Boolean"), or None
    when it is not one.

    - Real: any real number (not a Boolean), NaN and infinities included: they are FMI Reals,
      and whether a parameter may take them is the model's rule (the cores' ``validate()``, the
      FMU at ``fmi2ExitInitializationMode``), which names the parameter and its requirement.
    - Integer: an integral real number within the 32-bit FMI range :data:`FMI_INTEGER_RANGE`
      (``3.0`` is 3; ``2**31`` is refused).
    - Boolean: a Boolean, or the numbers 0 and 1.
    """
    if kind == "Real":
        return float(value) if _is_number(value) else None
    if kind == "Integer":
        if not _is_number(value) or not math.isfinite(value) or not float(value).is_integer():
            return None
        converted = int(value)
        low, high = FMI_INTEGER_RANGE
        return converted if low <= converted <= high else None
    if kind == "Boolean":
        if _is_bool(value):
            return bool(value)
        if _is_number(value) and value in (0, 1):
            return bool(value)
    return None
