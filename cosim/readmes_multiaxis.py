"""The readmes of the 3-axis FMUs (``models/PassivityController3/readme.md``,
``models/ExcaliburBlocks/readme.md``): the core's docstring (its equations and the contact model)
and the variable table from the adapter, with the start values from the core's parameter table."""
from __future__ import annotations

import inspect

from .build import _load_adapter
from .readmes import _fmt, _variable_table

__all__ = ["multiaxis_readme_text", "READMES"]

_TITLES = {
    "PassivityController3": ("M-port passivity observer/controller over the 3 axes of a haptic device, as an FMI "
                             "2.0 co-simulation FMU (pythonfmu). Each `fmi2DoStep` takes one sample with "
                             "`dT` = the communication step size."),
    "ExcaliburBlocks": ("The 3 axes of the Excalibur haptic device with a hand, a haptic controller and virtual "
                        "Lego-like blocks, as an FMI 2.0 co-simulation FMU (pythonfmu). Each `fmi2DoStep` "
                        "integrates over the given communication step with `f_cmd_*` held."),
}


def multiaxis_readme_text(name: str) -> str:
    """The readme of the 3-axis FMU ``name``."""
    adapter = _load_adapter(name)
    starts = {s.name: _fmt(s.default) for s in adapter._core.PARAMETER_SPECS}
    rows = [(n, k, c, u, d, starts[n] if c == "parameter" else ("0" if c == "input" else ""))
            for n, k, c, u, d in adapter.VARIABLES]
    lines = [f"# {name}", "", _TITLES[name], "", "## Model", "", "```",
             inspect.getdoc(adapter._core), "```", "", "## Variables", "", *_variable_table(rows), "",
             "The 3-axis loop, its scenarios and the study: `tdpa multiaxis` (README, section "
             "\"Multi-axis: the M-port PO on the 3-axis Excalibur\").", ""]
    return "\n".join(lines)


READMES = {name: (lambda n=name: multiaxis_readme_text(n)) for name in _TITLES}
