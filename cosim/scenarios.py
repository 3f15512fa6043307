"""The paper's experiments as data: named scenarios over one shared default closed loop.

A scenario is a set of start values keyed ``"instance.variable"`` (instances are named
``controller`` and ``plant``) applied over the FMUs' own defaults, plus the run length and the
coupling. The FMUs' defaults already are the paper's setup (90 kN/m wall, 200 mm/s approach,
PC on, reset off), so each scenario states only what differs. Nothing here runs anything.
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from tdpa.loop import INSTANCES
from tdpa.variables import VariableNameError, convert_start_value
from tdpa.variables import split_name as _split_name

__all__ = [
    "Scenario",
    "StartValueError",
    "F_MAX_N",
    "SAMPLE_TIME_S",
    "SCENARIOS",
    "TABLE1_CELLS",
    "eps_of",
    "RESET_NOISE_N",
    "READINGS",
    "READING_CELLS",
    "get_scenario",
    "check_start_values",
    "check_value",
    "parameter_kinds",
    "parse_assignment",
    "parse_set",
    "STOP_TIME_S",
    "round_value",
    "parse_value",
    "split_name",
]

SAMPLE_TIME_S = 1e-3  # the paper's 1 kHz loop
F_MAX_N = 200.0  # Excalibur peak force; Table 1 expresses eps as a fraction of it
STOP_TIME_S = 3.0  # the default run length (the figures' 3 s)
SIGNIFICANT_DIGITS = 12


def round_value(value) -> Any:
    """A float rounded to 12 significant digits (other values unchanged): what a generated value
    (``eps_frac * F_MAX_N``, a ``lin:``/``log:`` grid point) means, without the last bits of
    binary rounding (``2e-05``, not ``2.0000000000000002e-05``)."""
    if isinstance(value, float) and math.isfinite(value):
        return float(f"{value:.{SIGNIFICANT_DIGITS}g}")
    return value


@dataclass(frozen=True)
class Scenario:
    """One experiment.

    Attributes:
        name: identifier used on the command line.
        description: one line for listings and reports.
        start_values: ``{"instance.variable": value}`` over the FMUs' defaults.
        stop_time_s: run length.
        step_size_s: communication step.
        coupling: ``"gauss-seidel"`` (default) or ``"jacobi"`` (one extra sample of loop delay).
        paper: what the paper reports for this experiment, ``{metric: text}``, for the report.
    """

    name: str
    description: str
    start_values: Mapping[str, float | int | bool] = field(default_factory=dict)
    stop_time_s: float = STOP_TIME_S
    step_size_s: float = SAMPLE_TIME_S
    coupling: str = "gauss-seidel"
    paper: Mapping[str, str] = field(default_factory=dict)

    def with_values(self, overrides: Mapping[str, float | int | bool], **changes) -> "Scenario":
        """A copy with more start values (overrides win) and other fields changed."""
        return replace(self, start_values={**self.start_values, **overrides}, **changes)


PAPER_RESET = {"controller.reset_enabled": True, "controller.eps": 0.2, "controller.tau": 0.01}

# Table 1 of the paper: eps as a fraction of F_MAX, tau as multiples of T; "..." cells not run.
TABLE1_CELLS: tuple[tuple[str, float, int, str], ...] = (
    ("case1", 1e-7, 1, "viscous feeling and PC on in free motion"),
    ("case2", 1e-7, 100, "viscous feeling and PC on in free motion"),
    ("good", 1e-3, 10, "good performance"),
    ("case3", 1e-1, 100, "too much resetting (no resetting even during contact; PC could not operate)"),
    ("case4", 1e-1, 1, "too much resetting (resets on single noisy samples; no faster stable contact)"),
)


# Table 1's Case 1 ("the resetting was continuous and the PC was operating all the time") cannot
# happen under the literal reading (f_ve is exactly 0 in free motion, so the reset fires in every
# flight and the PC is off there). The candidate readings, as start values over any scenario;
# the default (no overrides) stays the literal one.
ENCODER_COUNT_M = 8e-6  # Sec. IV: "The HI senses position in 0.008mm increments"
K_WALL_N_PER_M = 90e3  # Sec. IV: "very high stiffness (k = 90 kN/m)"
# I3's noise amplitude: a tenth of the force of one encoder count at the wall (0.72 N), i.e. a
# force-computation noise well below the smallest force the wall itself can produce. Chosen from
# that argument before any run, not tuned.
RESET_NOISE_N = 0.1 * ENCODER_COUNT_M * K_WALL_N_PER_M
READINGS: dict[str, tuple[str, Mapping[str, float | int | bool]]] = {
    "literal": ("the reset tests |f_ve| after the PO update (the paper's order and words; the default)", {}),
    "I1": ("the reset tests |f_ve + f_hc| (the force the computer sends, friction compensation included)",
           {"controller.reset_signal": 1}),
    "I2": ("the reset clears the PO before this sample's update (keeps the sample's energy)",
           {"controller.reset_order": 1}),
    "I3": (f"seeded uniform noise of +-{RESET_NOISE_N:.3g} N on the force the reset tests",
           {"plant.reset_noise": RESET_NOISE_N}),
}
# the scenarios every reading is run on: the five Table 1 cells and Figs. 4-6
READING_CELLS: tuple[str, ...] = ("table1-case1", "table1-case2", "table1-good", "table1-case3",
                                  "table1-case4", "fig4", "fig5", "fig6")


def eps_of(fraction: float) -> float:
    """Table 1's force threshold ``fraction x F_MAX`` [N], rounded to 12 significant digits
    (``1e-7 * 200`` is 1.9999999999999998e-05 in binary floating point: 2e-05 here)."""
    return round_value(fraction * F_MAX_N)


def _table1() -> dict[str, Scenario]:
    out = {}
    for case, eps_frac, tau_samples, outcome in TABLE1_CELLS:
        name = f"table1-{case}"
        out[name] = Scenario(
            name=name,
            description=f"PC + reset, eps = {eps_frac:g} x Fmax, tau = {tau_samples} x T (Table 1)",
            start_values={"controller.reset_enabled": True,
                          "controller.eps": eps_of(eps_frac),
                          "controller.tau": tau_samples * SAMPLE_TIME_S},
            paper={"outcome": outcome},
        )
    return out


# Build-up experiment (Section III.1, first case): the operator starts inside a heavily damped
# virtual object 50 mm in front of the wall, pushes through it (the PO banks b v^2 credit),
# leaves it 10 mm before the wall and hits the wall.
BUILDUP_PLANT = {"plant.obj_enabled": True, "plant.gap": 0.05, "plant.v_approach": 0.05}

SCENARIOS: dict[str, Scenario] = {
    "fig4": Scenario(
        "fig4", "No PC, k = 90 kN/m: unstable contact, PO grows more negative (Fig. 4)",
        {"controller.pc_enabled": False},
        paper={"settled": "no (oscillation, force pulses)",
               "passive_bounces": "2 (the system gets active after the third bounce)",
               "po_trend": "PO initially positive, then more negative with each contact"}),
    "fig5": Scenario(
        "fig5", "PC on, no reset: stable after the PO build-up is spent (Fig. 5)",
        {},
        paper={"settled": "yes", "bounces": "about 13", "bounces_before_pc": "after about 8 bounces",
               "passive_bounces": "1 (the first bounce behaves passively)"}),
    "fig6": Scenario(
        "fig6", "PC + reset (eps = 0.2 N, tau = 10 ms): shorter transient (Fig. 6)",
        dict(PAPER_RESET),
        paper={"settled": "yes", "bounces": "about 8",
               "pc_onset_advance_s": "about 0.2 s sooner than Fig. 5",
               "resets": "after the first and second bounce"}),
    **_table1(),
    "buildup-noreset": Scenario(
        "buildup-noreset", "Damped object worked first, then the wall; PC without reset (Sec. III.1)",
        dict(BUILDUP_PLANT), stop_time_s=4.0,
        paper={"pc_onset": "delayed until the banked dissipation is spent"}),
    "buildup-reset": Scenario(
        "buildup-reset", "Damped object worked first, then the wall; PC + reset (Sec. III.1)",
        {**BUILDUP_PLANT, **PAPER_RESET}, stop_time_s=4.0,
        paper={"pc_onset": "PC operates as soon as the wall contact becomes active"}),
}


def get_scenario(name: str) -> Scenario:
    """The named scenario; a clear error lists the known names."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None


# --------------------------------------------------------------------------------------------
# "instance.variable" names and their values: the one parser and validator (the command line's
# --set, a sweep's --grid/--point/--list, the start values of a run all go through here)
# --------------------------------------------------------------------------------------------

class StartValueError(ValueError):
    """A start value's ``instance.variable`` name or its value is invalid; the message names both
    and says why. Raised before anything is built or run."""


def split_name(name: str) -> tuple[str, str]:
    """``"plant.k_wall"`` -> ``("plant", "k_wall")``; a :class:`StartValueError` unless the name is
    ``instance.variable`` with one of :data:`INSTANCES` (:func:`tdpa.variables.split_name`, the one
    name parser, on this loop's instances; their variables have no dots)."""
    try:
        return _split_name(name, INSTANCES, dotted=False, example="controller.eps or plant.k_wall")
    except VariableNameError as err:
        raise StartValueError(str(err)) from None


def parse_value(text: str, name: str | None = None) -> float | int | bool:
    """``true``/``false`` -> bool, an integer literal -> int, else float (``70e3`` works); the
    error names ``name`` when given."""
    low = str(text).strip().lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(low)
    except ValueError:
        pass
    try:
        return float(low)
    except ValueError:
        where = f"{name}: " if name else ""
        raise StartValueError(f"{where}value {text!r} is not a number or true/false") from None


def parse_assignment(item: str, option: str = "--set") -> tuple[str, str]:
    """``"plant.k_wall=70e3"`` -> ``("plant.k_wall", "70e3")`` (the value text unparsed, so a sweep
    can read ``lin:``/``log:`` axes); errors name ``option`` and the item."""
    if "=" not in str(item):
        raise StartValueError(f"{option} {item}: expected instance.variable=value")
    name, text = str(item).split("=", 1)
    try:
        split_name(name)
    except StartValueError as err:
        raise StartValueError(f"{option} {item}: {err}") from None
    return name.strip(), text.strip()


def parse_set(items, option: str = "--set") -> dict[str, float | int | bool]:
    """Parse ``["controller.eps=0.1", "plant.k_wall=70e3"]`` into start values (names and value
    syntax checked; :func:`check_start_values` checks them against the models)."""
    out = {}
    for item in items or ():
        name, text = parse_assignment(item, option)
        if name in out:
            raise StartValueError(f"{option} {item}: {name} is given twice")
        try:
            out[name] = parse_value(text)
        except StartValueError as err:
            raise StartValueError(f"{option} {item}: {err}") from None
    return out


def _cores():
    from tdpa.fmu_src import tdpa_excalibur_core as plant_core
    from tdpa.fmu_src import tdpa_passivity_core as pc_core
    return pc_core, plant_core


def parameter_kinds(instance: str) -> dict[str, str]:
    """``{parameter: "Real" | "Integer" | "Boolean"}`` of an instance's FMU (from its core)."""
    pc_core, plant_core = _cores()
    return {s.name: s.kind for s in (plant_core if instance == "plant" else pc_core).PARAMETER_SPECS}


def check_value(name: str, value) -> float | int | bool:
    """``value`` for the parameter ``name`` (``instance.variable``) converted to its FMI type, or a
    :class:`StartValueError` naming the key and value (unknown variable, wrong type)."""
    inst, var = split_name(name)
    kinds = parameter_kinds(inst)
    if var not in kinds:
        close = difflib.get_close_matches(var, kinds, n=1)
        hint = f"did you mean {close[0]!r}?" if close else f"its parameters are {', '.join(kinds)}"
        raise StartValueError(f"{name.strip()!r}: the {inst} has no parameter {var!r}; {hint}")
    kind = kinds[var]
    converted = convert_start_value(kind, value)
    if converted is None:
        raise StartValueError(f"{name} = {value!r}: not a valid {kind} value")
    return converted


def check_start_values(values: Mapping[str, object], option: str | None = None,
                       given: Mapping[str, object] | None = None) -> dict[str, float | int | bool]:
    """Check ``{"instance.variable": value}`` parameter start values as the FMUs will, before
    anything is built: the names, the types, and the cores' ``validate()`` (what the FMUs call
    in ``fmi2ExitInitializationMode``) over the FMUs' defaults. Returns the values converted to
    their FMI types; raises :class:`StartValueError` naming the first bad key and value, as
    ``option key=value`` when the key is one of ``given`` (the values the user gave)."""
    pc_core, plant_core = _cores()
    given = values if given is None else given
    prefix = lambda key: f"{option} " if option and key in given else ""  # noqa: E731
    out = {}
    for name, value in values.items():
        try:
            out[name] = check_value(name, value)
        except StartValueError as err:
            raise StartValueError(f"{prefix(name)}{err}") from None
    per_instance = {inst: {} for inst in INSTANCES}
    for name, value in out.items():
        inst, var = split_name(name)
        per_instance[inst][var] = value
    checks = (("plant", plant_core.ExcaliburParams, plant_core.PlantParameterError),
              ("controller", pc_core.PassivityParams, pc_core.PassivityParameterError))
    for inst, params, error in checks:
        try:
            params(**per_instance[inst]).validate()
        except error as err:
            key = f"{inst}.{err.name}"
            named = f"{key}={values[key]!r}" if key in values else key
            raise StartValueError(f"{prefix(key)}{named}: {err}") from None
    return out


