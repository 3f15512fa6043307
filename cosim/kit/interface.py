"""What the kit knows before loading an FMU: the ``model_description`` check (the variables the
kit drives, found in the FMU's XML with the core's causality, variability, type and unit) and the
configurations it can cover with them. FMI 3.0 co-simulation FMUs are read with their Float64 and
Int32 variables as the kit's Real and Integer (:func:`tdpa.master.fmi3.as_fmi2_types`).
"""
from __future__ import annotations

import dataclasses

from tdpa.fmu_src import tdpa_passivity_core as core
from tdpa.master.fmi3 import as_fmi2_types

from . import cases
from .cases import CONFIGS, INTERFACE, REQUIRED, Config
from .checks import FAIL, PASS, Result

__all__ = ["model_description", "covered_groups", "select_configs"]


def model_description(fmu_path: str, names: dict, md=None) -> tuple[Result, dict]:
    """The ``model_description`` check; also returns ``{kit name: fmpy ModelVariable}`` of the
    variables found (empty when the FMU cannot be read)."""
    from fmpy import read_model_description

    try:
        md = md or read_model_description(fmu_path)
    except Exception as err:  # a zip or XML error: the FMU is unusable, say why in one line
        return Result("model_description", FAIL, f"cannot read the model description: {err}"), {}
    unknown = sorted(set(names) - set(INTERFACE))
    problems = []
    if unknown:
        problems.append(f"--map names no variable the kit knows: {', '.join(unknown)} "
                        f"(known: {', '.join(INTERFACE)})")
    if md.fmiVersion not in ("2.0", "3.0") or md.coSimulation is None:
        problems.append(f"not an FMI 2.0 or 3.0 co-simulation FMU (fmiVersion {md.fmiVersion!r}, "
                        f"co-simulation {'yes' if md.coSimulation else 'no'})")
    if md.fmiVersion == "3.0":  # Float64 / Int32 as the kit's Real / Integer
        as_fmi2_types(md)
    by_name = {v.name: v for v in md.modelVariables}
    found, absent = {}, []
    for kit_name, (causality, kind, unit) in INTERFACE.items():
        fmu_name = names.get(kit_name, kit_name)
        var = by_name.get(fmu_name)
        label = kit_name if fmu_name == kit_name else f"{kit_name} (as {fmu_name})"
        if var is None:
            (problems if kit_name in REQUIRED else absent).append(
                f"required variable {label} is missing" if kit_name in REQUIRED else kit_name)
            continue
        if var.causality != causality or var.type != kind:
            # the kit cannot drive it as that variable: judged, then treated as absent
            problems.append(f"{label}: {var.causality} {var.type}, expected {causality} {kind}")
            continue
        found[kit_name] = var
        allowed = {"input": ("continuous", "discrete"), "parameter": ("fixed", "tunable"),
                   "output": ("continuous", "discrete") if kind == "Real" else ("discrete",)}[causality]
        if var.variability not in allowed:
            problems.append(f"{label}: variability {var.variability}, expected {' or '.join(allowed)}")
        got_unit = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
        if unit is not None and got_unit != unit:
            problems.append(f"{label}: unit {got_unit!r}, expected {unit!r}")
    result_ok = not problems
    summary = (f"{len(found)} of {len(INTERFACE)} kit variables found with the core's causality, "
               f"variability, type and unit" + (f"; absent (their configurations are skipped): "
                                                f"{', '.join(absent)}" if absent else ""))
    if not result_ok:
        return Result("model_description", FAIL, problems[0], details=problems[1:]), found
    return Result("model_description", PASS, summary), found


def covered_groups(found: set, asked, assumed: dict | None = None) -> set:
    """The configuration groups to cover: ``asked`` (``None`` or ``"auto"`` in it: every group
    the FMU has the variables for, or has built in (``assumed``), opt-in ones excepted), always
    with ``base``."""
    found = set(found) | set(assumed or ())
    groups = {"base"}
    if asked is None or "auto" in asked:
        groups |= {g for g, needs in cases.GROUPS.items() if g not in cases.OPT_IN_GROUPS and set(needs) <= found}
    return groups | (set(asked or ()) - {"auto"})


def select_configs(found: set, asked, assumed: dict | None = None) -> tuple[list[Config], list[str]]:
    """The configurations to run and the problems with ``asked`` (group names the FMU lacks
    variables for) and with ``assumed`` (parameters the FMU has, or values the core refuses).

    A configuration runs when the FMU has every parameter it sets, or has it built in with the
    same value (``assumed``)."""
    assumed = dict(assumed or {})
    problems = [f"--assume {n}: the FMU has this parameter; the kit sets it" for n in sorted(set(assumed) & found)]
    try:
        dataclasses.replace(core.PassivityParams(), **assumed).validate()
    except (core.PassivityParameterError, TypeError) as err:
        problems.append(f"--assume: {err}")
        assumed = {}
    groups = covered_groups(found, asked, assumed)
    found = set(found) | set(assumed)
    if asked is not None:
        for g in asked:
            if g == "auto":
                continue
            if g not in cases.GROUPS:
                problems.append(f"unknown configuration group {g!r} (known: {', '.join(cases.GROUPS)})")
            else:
                missing = [n for n in cases.GROUPS[g] if n not in found]
                if missing:
                    problems.append(f"configuration group {g} needs variable(s) {', '.join(missing)}, "
                                    f"which the FMU lacks")
    chosen = [c for c in CONFIGS if set(c.groups) <= groups
              and set(c.overrides) <= found and (not c.noise or "f_reset_noise" in found)
              and all(c.overrides[n] == v for n, v in assumed.items() if n in c.overrides)]
    return chosen, problems
