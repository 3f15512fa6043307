"""The models' readmes (``models/<Model>/readme.md``), generated from the adapters and cores.

Prose lives here, not in :mod:`tdpa.build`, so editing it rewrites the readmes but never
rebuilds an FMU (the FMU build hash covers what goes into the FMUs only).
"""
from __future__ import annotations

from pathlib import Path

from tdpa.fmu_src import tdpa_excalibur_core as plant_core
from tdpa.fmu_src import tdpa_passivity_core as pc_core

from .build import FMU_NAMES, _load_adapter, controller_reference_case, plant_reference_case

__all__ = ["controller_readme_text", "plant_readme_text", "write_readmes"]


def _cell(text) -> str:
    return str(text).replace("|", "\\|")


def _unit_cell(kind: str, unit: str) -> str:
    return unit if kind == "Real" else ""


def _variable_table(variables) -> list[str]:
    lines = ["| Variable | Causality | Type | Unit | Start | Description |", "|---|---|---|---|---|---|"]
    for name, kind, causality, unit, description, start in variables:
        lines.append(f"| `{name}` | {causality} | {kind} | {_unit_cell(kind, unit)} | {start} "
                     f"| {_cell(description)} |")
    return lines


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"{value:g}" if isinstance(value, float) else str(value)


def controller_readme_text() -> str:
    """models/PassivityController/readme.md: equations and the variable table (from the adapter)."""
    adapter = _load_adapter("PassivityController")
    defaults = pc_core.PassivityParams()
    rows = []
    for name, kind, causality, unit, description in adapter.VARIABLES:
        start = _fmt(getattr(defaults, name)) if causality == "parameter" else ("0" if causality == "input" else "")
        rows.append((name, kind, causality, unit, description, start))
    case = controller_reference_case()
    text = [
        "# PassivityController",
        "",
        "Time domain passivity observer (PO) and series passivity controller (PC) with impedance",
        "causality and the Kim & Hannaford (2001) reset heuristic, as an FMI 2.0 co-simulation FMU",
        "(pythonfmu). Each `fmi2DoStep` takes one sample with the inputs currently set and",
        "`dT` = the communication step size.",
        "",
        "Forces are those the computer side produces, positive when they push the device toward",
        "negative x (out of a wall at positive x); `f v > 0` is energy flowing into the observed network.",
        "",
        "## Equations (sample n)",
        "",
        "```",
        "f2(n)    = f_ve(n) + f_hc(n)",
        "E(n)     = E(n-1) + v(n) f2(n) dT + f_pc(n-1) v(n-1) dT      pairing = 0 (paper)",
        "E(n)     = E(n-1) + f_out(n-1) v(n) dT                        pairing = 1 (held)",
        "reset    : if reset_enabled and |f_ve| < eps for the last round(tau/dT) samples including n:",
        "           E(n) = 0 (reset_mode = 0)   or   E(n) = min(E(n), 0) (reset_mode = 1)",
        "alpha(n) = min(a_max, -E(n) / (dT v(n)^2))   if pc_enabled, E(n) < 0 and |v(n)| > v_min, else 0",
        "f_out(n) = clip(f2(n) + alpha(n) v(n), -f_max, f_max)",
        "f_pc(n)  = f_out(n) - clip(f2(n), -f_max, f_max)              (PC force actually delivered)",
        "E_obs    = E(n);  E_pc = sum f_pc v dT;  E_undelivered = sum (alpha v^2 - f_pc v) dT",
        "```",
        "",
        "Only the delivered dissipation is credited to the PO, so what the actuator limit eats stays owed.",
        "Before the first sample all outputs are 0 / false.",
        "",
        "## Variables",
        "",
        *_variable_table(rows),
        "",
        "## Behaviour",
        "",
        "- A NaN or infinite input, an input beyond 1e100 in magnitude, or a sample whose state or",
        "  outputs would not be finite: the step returns `fmi2Discard`, logs an error naming the",
        "  variable and its value (with logging on) and leaves the state unchanged.",
        "- `currentCommunicationPoint` must be the instance's time (the start time, then the end of the",
        "  last accepted step) to a relative 1e-9; otherwise `fmi2Discard` naming both times.",
        "- One warning is logged when the step size differs from 1 ms: `tau` and the PO's `dT` follow it.",
        "- Invalid parameters (`eps < 0`, `tau < 0`, `f_max <= 0`, `v_min < 0`, `a_max < 0`, unknown",
        "  `pairing`, `reset_mode`, `reset_signal` or `reset_order`): `fmi2ExitInitializationMode` logs",
        "  the parameter and value and fails (`fmi2Fatal`: pythonfmu 0.7.0 maps every Python exception",
        "  to fatal); the instance stays in initialisation mode.",
        "- FMU state get/set/serialise covers all variables, the time and the whole PO/PC state; a state",
        "  of another model or version, or with any bad field, is refused whole, nothing overwritten.",
        "- `fmi2Reset` returns to the state after instantiation (parameters at their start values);",
        "  the host reapplies its parameters before `fmi2ExitInitializationMode`.",
        "",
        "## Reference result",
        "",
        f"`reference.csv`: the core alone, {len(case['v'])} samples at dT = {case['dt']:g} s, parameters",
        f"{', '.join(f'{k} = {_fmt(v)}' for k, v in case['parameters'].items())} (others default),",
        "inputs from `tdpa.build.controller_reference_case()`: a free-space approach with friction",
        "compensation (the PC fires, then the reset), a contact whose force lags the position (energy",
        "generated, the PC force clipped at f_max, a stop with v = 0 and a debt) and a release.",
        "",
    ]
    return "\n".join(text)


def _plant_equations() -> str:
    doc = plant_core.__doc__ or ""
    start = doc.find("Continuous model")
    return (doc[start:] if start >= 0 else doc).strip()


def plant_readme_text() -> str:
    """models/ExcaliburWall/readme.md: equations (core docstring) and tables from PARAMETER_SPECS."""
    adapter = _load_adapter("ExcaliburWall")
    case = plant_reference_case()
    lines = [
        "# ExcaliburWall",
        "",
        "One axis of the Excalibur haptic device (Kim & Hannaford 2001, Sec. IV) along the wall normal:",
        "device and hand mass-spring-damper, actuator saturation, encoder quantisation, the sampled",
        "virtual wall and the haptic controller's compensation, as an FMI 2.0 co-simulation FMU",
        "(pythonfmu). `x` is positive into the wall; computer-side forces (`f_cmd`, `f_ve`, `f_hc`)",
        "are positive when they push the device out of the wall. Each `fmi2DoStep` integrates over the",
        "given communication step with `f_cmd` held (zero-order hold).",
        "",
        "## Equations",
        "",
        "```",
        _plant_equations(),
        "```",
        "",
        "## Inputs and outputs",
        "",
        "| Variable | Causality | Type | Unit | Description |",
        "|---|---|---|---|---|",
    ]
    for name, kind, causality, unit, description in adapter.VARIABLES:
        if causality != "parameter":
            lines.append(f"| `{name}` | {causality} | {kind} | {_unit_cell(kind, unit)} | {_cell(description)} |")
    lines += [
        "",
        "Outputs after initialisation are those of the initial state, with the previous encoder sample",
        f"taken one default step ({adapter.DEFAULT_STEP:g} s) earlier.",
        "",
        "## Parameters",
        "",
        "| Name | Unit | Default | Description | Source / reason |",
        "|---|---|---|---|---|",
    ]
    for s in plant_core.PARAMETER_SPECS:
        lines.append(f"| `{s.name}` | {_unit_cell(s.kind, s.unit)} | {_fmt(s.default)} | {_cell(s.description)} "
                     f"| {_cell(s.source)} |")
    lines += [
        "",
        "## Behaviour",
        "",
        "- A NaN or infinite `f_cmd`, a step longer than the RK4 sub-steps can integrate",
        "  (`max_step_size`: their step times the fastest eigenvalue of the plant, friction at its",
        "  steepest, within 2.5; 43 ms with the defaults) or one whose state or outputs would not be",
        "  finite: the step returns `fmi2Discard`, logs an error naming the variable and its value",
        "  (with logging on) and leaves the state unchanged.",
        "- `currentCommunicationPoint` must be the instance's time (the start time, then the end of the",
        "  last accepted step) to a relative 1e-9; otherwise `fmi2Discard` naming both times.",
        "- One warning is logged for a step above 10 ms, where the sampled wall no longer stands for",
        "  the 1 kHz device.",
        "- Invalid parameters (the ranges are in the table; the integers are bounded so that memory and",
        "  time per step stay bounded): `fmi2ExitInitializationMode` logs the parameter, its value and",
        "  the requirement, and fails (`fmi2Fatal`); the instance stays in initialisation mode. Reals",
        "  have lower bounds only: an extreme finite value is caught by the step's finiteness check.",
        "- FMU state get/set/serialise covers all variables, the time and the whole plant state",
        "  (the delay line is a ring buffer, saved in order); a state of another model or version, or",
        "  with any bad field, is refused whole. `fmi2Reset` returns to the state after instantiation",
        "  (the host reapplies its parameters).",
        "",
        "## Reference result",
        "",
        f"`reference.csv`: the core alone with default parameters, {len(case['f_cmd'])} steps of {case['h']:g} s,",
        "`f_cmd` from `tdpa.build.plant_reference_case()` (a sine, a burst beyond the actuator",
        "limit, a negative hold, then zero).",
        "",
    ]
    return "\n".join(lines)


def _write_if_changed(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def write_readmes(out_dir: Path | str = "models", *, names=None) -> dict[str, Path]:
    """Write ``out_dir/<name>/readme.md`` for each FMU (or ``names``)."""
    makers = {"PassivityController": controller_readme_text, "ExcaliburWall": plant_readme_text}
    names = FMU_NAMES if names is None else tuple(names)
    return {n: _write_if_changed(Path(out_dir) / n / "readme.md", makers[n]()) for n in names}
