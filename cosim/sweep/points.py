"""The points of a parameter sweep: grids, lists, single points, and their validation.

A point is ``{"instance.variable": value, ...}`` (and optionally ``"scenario": name``) applied
over a scenario's start values. Points come from a cartesian grid (:func:`parse_grid`,
:func:`grid_points`), a CSV of rows (:func:`read_points_csv`) or ``--point`` strings
(:func:`parse_point`). :func:`validate_points` checks every name and value against the FMUs'
model descriptions before anything runs. Generated values (``lin:``, ``log:``, products such as
``f * F_MAX``) are rounded to 12 significant digits (:func:`tdpa.scenarios.round_value`), so tables and file
names show ``2e-05``, not ``2.0000000000000002e-05``.
"""
from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from tdpa.experiments import loop_system
from tdpa.loop import loop_fmu_files
from tdpa.master import Master, SystemDefinitionError
from tdpa.master.results import read_table
from tdpa.scenarios import SCENARIOS, parse_value, round_value
from tdpa.variables import VariableNameError, convert_start_value, split_name

__all__ = [
    "SCENARIO_PARAM",
    "SweepDefinitionError",
    "round_value",
    "canon",
    "parse_axis_values",
    "parse_grid",
    "grid_points",
    "parse_point",
    "read_points_csv",
    "param_names",
    "row_key",
    "validate_points",
    "check_points",
]

SCENARIO_PARAM = "scenario"


class SweepDefinitionError(ValueError):
    """The sweep is ill-defined (a parameter name, value, grid or output table); raised before
    any run starts."""


def canon(value: Any) -> Any:
    """The value as it keys a row: bools stay bools, strings stay, numbers become floats rounded
    to 12 significant digits."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, str):
        return value
    return round_value(float(value))


def parse_axis_values(name: str, text: str) -> list:
    """Values of one axis.

    Args:
        name: the parameter (``scenario`` axes take scenario names).
        text: ``"1e-5,1e-3,0.2"``, ``"lin:0.15:0.25:11"`` (11 evenly spaced values) or
            ``"log:2e-5:20:7"`` (7 log-spaced values).
    """
    text = text.strip()
    if name == SCENARIO_PARAM:
        values = [v.strip() for v in text.split(",") if v.strip()]
        for v in values:
            if v not in SCENARIOS:
                raise SweepDefinitionError(f"--grid scenario={text}: unknown scenario {v!r}; known: "
                                           f"{', '.join(SCENARIOS)}")
        return values
    low = text.lower()
    if low.startswith(("lin:", "log:")):
        parts = low.split(":")
        usage = f"--grid {name}={text}: expected {parts[0]}:START:STOP:COUNT"
        if len(parts) != 4:
            raise SweepDefinitionError(usage)
        try:
            a, b, n = float(parts[1]), float(parts[2]), int(parts[3])
        except ValueError:
            raise SweepDefinitionError(f"{usage} with numbers and an integer count") from None
        if n < 1:
            raise SweepDefinitionError(f"--grid {name}={text}: COUNT must be >= 1")
        if parts[0] == "log":
            if a <= 0 or b <= 0:
                raise SweepDefinitionError(f"--grid {name}={text}: log spacing needs positive bounds")
            return [round_value(float(v)) for v in np.geomspace(a, b, n)]
        return [round_value(float(v)) for v in np.linspace(a, b, n)]
    try:
        return [parse_value(v) for v in text.split(",") if v.strip()]
    except ValueError as e:
        raise SweepDefinitionError(f"--grid {name}={text}: {e}") from None


def _check_name(name: str, where: str) -> str:
    """``name`` stripped, if it is ``scenario`` or ``instance.variable`` (:func:`tdpa.variables.split_name`);
    else a :class:`SweepDefinitionError` naming ``where``."""
    name = name.strip()
    if name == SCENARIO_PARAM:
        return name
    try:
        split_name(name, dotted=False)
    except VariableNameError:
        raise SweepDefinitionError(f"{where}: parameter {name!r} must be instance.variable (e.g. "
                                   "controller.eps or plant.k_wall) or 'scenario'") from None
    return name


def parse_grid(items: Iterable[str]) -> dict[str, list]:
    """``["controller.eps=1e-5,1e-3", "controller.tau=0.001,0.01"]`` -> ``{name: [values]}``
    (axis order kept: the first axis varies slowest in :func:`grid_points`)."""
    axes: dict[str, list] = {}
    for item in items or ():
        if "=" not in item:
            raise SweepDefinitionError(f"--grid {item!r}: expected instance.variable=v1,v2,...")
        name, text = item.split("=", 1)
        name = _check_name(name, f"--grid {item!r}")
        if name in axes:
            raise SweepDefinitionError(f"--grid: axis {name!r} is given twice")
        values = parse_axis_values(name, text)
        if not values:
            raise SweepDefinitionError(f"--grid {item!r}: no values")
        if len(set(map(canon, values))) != len(values):
            raise SweepDefinitionError(f"--grid {item!r}: repeated values")
        axes[name] = values
    return axes


def grid_points(axes: Mapping[str, Sequence]) -> list[dict]:
    """The cartesian product of the axes, the first axis varying slowest."""
    names = list(axes)
    return [dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(axes[n] for n in names))]


def parse_point(text: str) -> dict:
    """``"controller.eps=0.1,controller.tau=0.01"`` -> ``{"controller.eps": 0.1, ...}``."""
    point = {}
    for part in text.replace(";", ",").split(","):
        part = part.strip()
        if not part:
            continue
        if "=" not in part:
            raise SweepDefinitionError(f"--point {text!r}: {part!r} is not instance.variable=value")
        name, value = part.split("=", 1)
        name = _check_name(name, f"--point {text!r}")
        if name in point:
            raise SweepDefinitionError(f"--point {text!r}: {name!r} is given twice")
        try:
            point[name] = value.strip() if name == SCENARIO_PARAM else parse_value(value)
        except ValueError as e:
            raise SweepDefinitionError(f"--point {text!r}: {e}") from None
    if not point:
        raise SweepDefinitionError(f"--point {text!r}: no parameters")
    return point


def read_points_csv(path: Path | str) -> list[dict]:
    """Points from a CSV file (read with :func:`tdpa.master.results.read_table`, the project's one CSV
    format): a header of parameter names (``instance.variable`` or ``scenario``), one point a
    row; blank rows are skipped, a row with a missing value or a value that is not a number or
    ``true``/``false`` is an error."""
    path = Path(path)
    header, rows = read_table(path, text_columns=(SCENARIO_PARAM,))
    if not header:
        raise SweepDefinitionError(f"--list {path}: the file is empty")
    names = [_check_name(h, f"--list {path}") for h in header]
    if len(set(names)) != len(names):
        raise SweepDefinitionError(f"--list {path}: repeated column names in {[h.strip() for h in header]}")
    # the lines with a value on them (line numbers for the messages); read_table leaves out a
    # row whose number of cells is not the header's, and a row of blank cells is skipped
    lines = [n for n, ln in enumerate(path.read_text().splitlines(), start=1)
             if n > 1 and ln.replace(",", "").replace('"', "").strip()]
    cells = [[row[h] for h in header] for row in rows]
    cells = [c for c in cells if any(v is not None and str(v).strip() for v in c)]
    if len(lines) != len(cells):
        raise SweepDefinitionError(f"--list {path}: {len(lines) - len(cells)} of {len(lines)} rows do not "
                                   f"have {len(names)} values (one per column)")
    points = []
    for lineno, row in zip(lines, cells, strict=True):
        try:
            points.append({n: _point_value(n, c) for n, c in zip(names, row, strict=True)})
        except ValueError as e:
            raise SweepDefinitionError(f"--list {path}, line {lineno}: {e}") from None
    if not points:
        raise SweepDefinitionError(f"--list {path}: no rows")
    return points


def _point_value(name: str, cell: Any) -> Any:
    """A --list cell (as :func:`tdpa.master.results.parse_cell` read it) as the point's value."""
    if name == SCENARIO_PARAM:
        return "" if cell is None else str(cell).strip()
    if cell is None:
        return parse_value("")  # the error: value '' is not a number or true/false
    return parse_value(cell) if isinstance(cell, str) else cell


def param_names(points: Sequence[Mapping]) -> list[str]:
    """The parameter names of the points (without ``scenario``), in first-seen order."""
    names: list[str] = []
    for p in points:
        for n in p:
            if n != SCENARIO_PARAM and n not in names:
                names.append(n)
    return names


def row_key(scenario: str, stop_time_s: float, coupling: str, params: Mapping,
            param_names: Sequence[str]) -> tuple:
    """The resume key of a row: scenario, stop time, coupling and every parameter value."""
    return (scenario, float(stop_time_s), coupling, tuple(
        None if params.get(n) is None else canon(params[n]) for n in param_names))


def check_points(points: Sequence[Mapping], *, fmu_files: Mapping[str, Path | str]
                 ) -> tuple[list[str], dict[str, str]]:
    """:func:`validate_points` on the loop of ``fmu_files`` (``{instance: FMU file}``).

    Returns:
        ``(names, units)``: the parameter names, and ``{name: unit}`` from the model
        descriptions for those with a unit.
    """
    if not points:
        raise SweepDefinitionError("the sweep has no points")
    names = param_names(points)
    sample: dict[str, Any] = {}
    for p in points:
        for n, v in p.items():
            if n == SCENARIO_PARAM:
                if v not in SCENARIOS:
                    raise SweepDefinitionError(f"point {dict(p)}: unknown scenario {v!r}; known: "
                                               f"{', '.join(SCENARIOS)}")
                continue
            sample.setdefault(n, v)
    for n in names:
        try:
            split_name(n, fmu_files, dotted=False)
        except VariableNameError as err:
            raise SweepDefinitionError(f"parameter {err}") from None
    try:
        master = Master(loop_system(fmu_files, sample))
    except SystemDefinitionError as e:
        raise SweepDefinitionError(f"invalid sweep parameter: {e}") from None
    try:
        variables = {inst: {v.name: v for v in master.model_description(inst).modelVariables}
                     for inst in master.instance_names}
    finally:
        master.close()
    for i, p in enumerate(points):
        for n, v in p.items():
            if n == SCENARIO_PARAM:
                continue
            inst, var = split_name(n)
            kind = variables[inst][var].type
            if convert_start_value(kind, v) is None:
                raise SweepDefinitionError(f"parameter {n!r} in point {i + 1} ({dict(p)}): {v!r} is "
                                           f"not a valid {kind} value")
    units = {}
    for n in names:
        inst, var = split_name(n)
        unit = getattr(variables[inst][var], "unit", None)
        if unit:
            units[n] = unit
    return names, units


def validate_points(points: Sequence[Mapping], *, models_dir: Path | str = "models") -> list[str]:
    """Check every parameter of every point against the FMUs' model descriptions (no FMU is
    instantiated).

    Returns:
        The parameter names (without ``scenario``) in first-seen order.

    Raises:
        SweepDefinitionError: naming the first bad parameter (unknown instance or variable, not
            settable, driven by a connection, or a value of the wrong type) and the point.
    """
    return check_points(points, fmu_files=loop_fmu_files(models_dir))[0]
