"""The readmes of the 3-axis FMUs (``PassivityController3``, its native C twin
``PassivityController3Native``, ``ExcaliburBlocks``),
``models/<name>/readme.md`` and the FMUs' ``documentation/index.html``: the core's docstring (its
equations and the contact model) and the variable table from the adapter, with the start values
from the core's parameter table."""
from __future__ import annotations

import inspect

from tdpa.build.common import load_adapter

__all__ = ["MULTIAXIS_NATIVE_NAME", "multiaxis_readme_text"]

MULTIAXIS_NATIVE_NAME = "PassivityController3Native"

_TITLES = {
    "PassivityController3": ("M-port passivity observer/controller over the 3 axes of a haptic device, as an FMI "
                             "2.0 co-simulation FMU (pythonfmu). Each `fmi2DoStep` takes one sample with "
                             "`dT` = the communication step size."),
    MULTIAXIS_NATIVE_NAME: (
        "The PassivityController3 in C99 (`fmu_src/native/multiaxis/model.c`, a line-for-line mirror of "
        "`tdpa_multiaxis_core.py`) on the project's model-independent native FMI 2.0 glue (`fmu_src/native/`), "
        "as an FMI 2.0 co-simulation source FMU with binaries for linux64 and, where MinGW-w64 is installed, "
        "win64. Same variables, value references, parameters, messages and results as the pythonfmu FMU, bit "
        "for bit; it can save, restore and serialise its FMU state. `PassivityController3FMI3.fmu` is the same "
        "C model on the FMI 3.0 glue with the ports as arrays of 3 (`v`, `f_ve`, `f_hc`, `f_reset_noise`, "
        "`f_out`, `f_pc`, `alpha` and the per-axis POs as `E_obs_axis`; `fixedInternalStepSize` 1 ms)."),
    "ExcaliburBlocks": ("The 3 axes of the Excalibur haptic device with a hand, a haptic controller and virtual "
                        "Lego-like blocks, as an FMI 2.0 co-simulation FMU (pythonfmu). Each `fmi2DoStep` "
                        "integrates over the given communication step with `f_cmd_*` held."),
}


def _start(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"{value:g}" if isinstance(value, float) else str(value)


def multiaxis_readme_text(name: str) -> str:
    """The readme of the 3-axis FMU ``name``."""
    adapter = load_adapter("PassivityController3" if name == MULTIAXIS_NATIVE_NAME else name)
    starts = {s.name: _start(s.default) for s in adapter._core.PARAMETER_SPECS}
    lines = [f"# {name}", "", _TITLES[name], "", "## Model", "", "```", inspect.getdoc(adapter._core), "```", "",
             "## Variables", "", "| Variable | Causality | Type | Unit | Start | Description |",
             "|---|---|---|---|---|---|"]
    for var, kind, causality, unit, description in adapter.VARIABLES:
        start = starts[var] if causality == "parameter" else ("0" if causality == "input" else "")
        lines.append(f"| `{var}` | {causality} | {kind} | {unit if kind == 'Real' else ''} | {start} "
                     f"| {description.replace('|', chr(92) + '|')} |")
    lines += ["", "The 3-axis loop, its scenarios and the study: `tdpa multiaxis` (README, section "
              "\"Multi-axis: the M-port PO on the 3-axis Excalibur\").", ""]
    return "\n".join(lines)
