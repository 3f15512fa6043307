"""One conversion of start values: the scenarios (``--set``), a sweep's points and the master
accept and refuse the same values, at the edges of every FMI type, and convert them alike."""
from __future__ import annotations

import math

import pytest
from tdpa.experiments import loop_system
from tdpa.loop import loop_fmu_files
from tdpa.master import Master, SystemDefinitionError
from tdpa.scenarios import StartValueError, check_value
from tdpa.sweep import SweepDefinitionError
from tdpa.sweep.points import check_points
from tdpa.variables import FMI_INTEGER_RANGE, convert_start_value

LOW, HIGH = FMI_INTEGER_RANGE

# (instance.variable, FMI type, value, converted value or None for refused)
EDGES = [
    ("controller.eps", "Real", 0.2, 0.2),
    ("controller.eps", "Real", 3, 3.0),
    ("controller.eps", "Real", True, None),  # a Boolean is not a Real
    ("controller.eps", "Real", math.nan, "nan"),  # an FMI Real; the model's validate() refuses it
    ("controller.pairing", "Integer", 1, 1),
    ("controller.pairing", "Integer", 1.0, 1),
    ("controller.pairing", "Integer", 1.5, None),
    ("controller.pairing", "Integer", HIGH, HIGH),
    ("controller.pairing", "Integer", HIGH + 1, None),  # one past the 32-bit range
    ("controller.pairing", "Integer", LOW, LOW),
    ("controller.pairing", "Integer", LOW - 1, None),
    ("controller.pairing", "Integer", math.inf, None),
    ("controller.pairing", "Integer", False, None),
    ("controller.reset_enabled", "Boolean", True, True),
    ("controller.reset_enabled", "Boolean", 1, True),
    ("controller.reset_enabled", "Boolean", 0.0, False),
    ("controller.reset_enabled", "Boolean", 2, None),
]


def _same(a, b) -> bool:
    if b == "nan":
        return isinstance(a, float) and math.isnan(a)
    return a == b and type(a) is type(b)


@pytest.mark.parametrize("name, kind, value, expected", EDGES, ids=[f"{n}={v!r}" for n, _k, v, _e in EDGES])
def test_the_conversion_at_the_edges(name, kind, value, expected):
    converted = convert_start_value(kind, value)
    assert (converted is None) if expected is None else _same(converted, expected)


@pytest.mark.parametrize("name, kind, value, expected", EDGES, ids=[f"{n}={v!r}" for n, _k, v, _e in EDGES])
def test_scenarios_sweeps_and_the_master_agree(built_fmus, name, kind, value, expected):
    # the scenarios' type check (the command line's --set goes through it)
    try:
        scenario_value = check_value(name, value)
    except StartValueError:
        scenario_value = None
    # a sweep's points, checked against the model descriptions
    files = loop_fmu_files(next(iter(built_fmus.values())).parent)
    try:
        check_points([{name: value}], fmu_files=files)
        sweep_accepts = True
    except SweepDefinitionError:
        sweep_accepts = False
    # the master's definition of the loop with that start value
    try:
        Master(loop_system(files, {name: value})).close()
        master_accepts = True
    except SystemDefinitionError:
        master_accepts = False
    accepted = expected is not None
    assert (scenario_value is not None, sweep_accepts, master_accepts) == (accepted,) * 3
    if accepted:
        assert _same(scenario_value, expected)
