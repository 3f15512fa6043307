"""The 3-axis FMUs (``PassivityController3``, ``ExcaliburBlocks``): built by the pythonfmu step
(:func:`tdpa.build.fmus.build_pythonfmu`) with their readmes, ``models/<name>/readme.md``: the
core's docstring (its equations and the contact model) and the variable table from the adapter,
with the start values from the core's parameter table."""
from __future__ import annotations

import inspect
from pathlib import Path

from tdpa.build.common import MULTIAXIS_FMU_NAMES, load_adapter
from tdpa.build.fmus import build_pythonfmu

__all__ = ["multiaxis_readme_text", "write_multiaxis_readmes", "build_multiaxis_fmus"]

_TITLES = {
    "PassivityController3": ("M-port passivity observer/controller over the 3 axes of a haptic device, as an FMI "
                             "2.0 co-simulation FMU (pythonfmu). Each `fmi2DoStep` takes one sample with "
                             "`dT` = the communication step size."),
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
    adapter = load_adapter(name)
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


def write_multiaxis_readmes(out_dir: Path | str = "models") -> dict[str, Path]:
    """Write ``out_dir/<name>/readme.md`` of both 3-axis FMUs (only when the text changed)."""
    written = {}
    for name in MULTIAXIS_FMU_NAMES:
        path = Path(out_dir) / name / "readme.md"
        path.parent.mkdir(parents=True, exist_ok=True)
        text = multiaxis_readme_text(name)
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        written[name] = path
    return written


def build_multiaxis_fmus(out_dir: Path | str = "models", *, force: bool = False) -> dict[str, Path]:
    """Build both 3-axis FMUs into ``out_dir`` (when stale or ``force``) and write their readmes;
    returns ``{name: path}``."""
    built = build_pythonfmu(out_dir, names=MULTIAXIS_FMU_NAMES, force=force)
    write_multiaxis_readmes(out_dir)
    return built
