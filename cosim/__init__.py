"""tdpa: time domain passivity control (PO/PC with the Kim & Hannaford reset) as FMI
co-simulation FMUs, with a generic FMPy master and the paper's experiments.

The names users import, loaded on first use (``import tdpa`` itself loads nothing else):

- :func:`simulate_system`, :class:`System`, :class:`FmuSpec`, :func:`connect`, :class:`Master`,
  :class:`CoSimulationError`, :class:`SystemDefinitionError`: the generic master
  (:mod:`tdpa.master`);
- :func:`run_scenario`: one of the paper's scenarios on the built FMUs (:mod:`tdpa.experiments`);
- :func:`build_fmus`: everything ``tdpa build`` writes (:mod:`tdpa.build`);
- :func:`run_kit`, :class:`KitOptions`: the conformance kit for controller FMUs (:mod:`tdpa.kit`).

Subpackages: :mod:`tdpa.master` (the co-simulation), :mod:`tdpa.build` (FMUs and packages),
:mod:`tdpa.sweep` (parameter studies), :mod:`tdpa.kit` (conformance checks); modules:
:mod:`tdpa.loop` (the closed loop as data), :mod:`tdpa.scenarios`, :mod:`tdpa.experiments`,
:mod:`tdpa.metrics`, :mod:`tdpa.paper`, :mod:`tdpa.plots`, :mod:`tdpa.stability`,
:mod:`tdpa.variables`, :mod:`tdpa.cli`.
"""
from __future__ import annotations

import importlib

__all__ = ["simulate_system", "System", "FmuSpec", "connect", "Master", "CoSimulationError",
           "SystemDefinitionError", "run_scenario", "build_fmus", "run_kit", "KitOptions"]

_WHERE = {
    "simulate_system": ("tdpa.master", "simulate_system"),
    "System": ("tdpa.master", "System"),
    "FmuSpec": ("tdpa.master", "FmuSpec"),
    "connect": ("tdpa.master", "connect"),
    "Master": ("tdpa.master", "Master"),
    "CoSimulationError": ("tdpa.master", "CoSimulationError"),
    "SystemDefinitionError": ("tdpa.master", "SystemDefinitionError"),
    "run_scenario": ("tdpa.experiments", "run_scenario"),
    "build_fmus": ("tdpa.build", "build_fmus"),
    "run_kit": ("tdpa.kit", "run_kit"),
    "KitOptions": ("tdpa.kit", "Options"),
}


def __getattr__(name: str):
    if name in _WHERE:
        module, attr = _WHERE[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'tdpa' has no attribute {name!r}")
