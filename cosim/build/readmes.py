"""The models' readmes (``models/<Model>/readme.md``), generated from the adapters and cores.

Prose lives here, not in :mod:`tdpa.build.fmus`, so editing it rewrites the readmes but never
rebuilds an FMU (the FMU build hash covers what goes into the FMUs only).
"""
from __future__ import annotations

import functools
from pathlib import Path

from tdpa.build.common import FMU_NAMES, MULTIAXIS_FMU_NAMES, TELEOP_FMU_NAMES, load_adapter
from tdpa.build.fmu_docs import markdown_html
from tdpa.build.multiaxis_readmes import MULTIAXIS_NATIVE_NAME, multiaxis_readme_text
from tdpa.build.native_facts import (
    BUILD_DESCRIPTION_OPTIONS,
    FMI2_TARGETS,
    NATIVE_NAME,
    c_files,
    controller_model,
    start_text,
    start_values,
)
from tdpa.build.native_model import fmi_ranges
from tdpa.build.reference_results import controller_reference_case, plant_reference_case
from tdpa.build.targets import target_flags
from tdpa.build.teleop_readmes import readme_text as teleop_readme_text
from tdpa.fmu_src import tdpa_excalibur_core as plant_core

__all__ = ["controller_readme_text", "plant_readme_text", "native_readme_text", "write_readmes", "documentation_html"]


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


def _parameter_table(specs) -> list[str]:
    lines = ["| Name | Unit | Default | Range | Description | Source / reason |", "|---|---|---|---|---|---|"]
    for s in specs:
        lines.append(f"| `{s.name}` | {_unit_cell(s.kind, s.unit)} | {_fmt(s.default)} | {_cell(s.range_text())} "
                     f"| {_cell(s.description)} | {_cell(s.source)} |")
    return lines


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"{value:g}" if isinstance(value, float) else str(value)


def controller_readme_text() -> str:
    """models/PassivityController/readme.md: equations, the variable table (from the adapter) and
    the parameter table (from the core's PARAMETER_SPECS)."""
    adapter = load_adapter("PassivityController")
    specs = adapter.CORE.SPEC_BY_NAME
    rows = []
    for name, kind, causality, unit, description in adapter.VARIABLES:
        start = _fmt(specs[name].default) if causality == "parameter" else \
            ("0" if causality == "input" else "")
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
        "## Parameters",
        "",
        *_parameter_table(adapter.CORE.PARAMETER_SPECS),
        "",
        "## Sampling",
        "",
        "The controller is a sampled system designed for 1 kHz: run it with a communication step of",
        "1 ms (the default experiment: 0.5 s at 1 ms). Each step is one sample with `dT` = the step, so",
        "another step changes the PO's `dT` and the number of samples the reset rule waits; the FMU then",
        "logs one warning, whatever the logging level. Its inputs must be the plant's samples at the",
        "same communication points.",
        "",
        "## Behaviour",
        "",
        "- A NaN or infinite input, an input beyond 1e100 in magnitude, or a sample whose state or",
        "  outputs would not be finite: the step returns `fmi2Discard`, logs an error naming the",
        "  variable and its value and leaves the state unchanged.",
        "- `currentCommunicationPoint` must be the instance's time (the start time, then the end of the",
        "  last accepted step) to a relative 1e-9; otherwise `fmi2Error` naming both times.",
        "- One warning is logged when the step size differs from 1 ms: `tau` and the PO's `dT` follow it.",
        "- Errors and warnings are logged whether or not logging is on.",
        "- Invalid parameters (`eps < 0`, `tau < 0`, `f_max <= 0`, `v_min < 0`, `a_max < 0`, unknown",
        "  `pairing`, `reset_mode`, `reset_signal` or `reset_order`): `fmi2ExitInitializationMode` logs",
        "  the parameter and value and fails (`fmi2Error`); the instance stays in initialisation mode,",
        "  and valid values may be set and tried again.",
        "- FMU state get/set/serialise covers all variables, the time and the whole PO/PC state; a state",
        "  of another model or version, or with any bad field, is refused whole, nothing overwritten.",
        "- `fmi2Reset` returns to the state after instantiation (parameters at their start values);",
        "  the host reapplies its parameters before `fmi2ExitInitializationMode`.",
        "",
        "## Reference result",
        "",
        f"`reference.csv`: the core alone, {len(case['v'])} samples at dT = {case['dt']:g} s, parameters",
        f"{', '.join(f'{k} = {_fmt(v)}' for k, v in case['parameters'].items())} (others default),",
        "inputs from `tdpa.build.reference_results.controller_reference_case()`: a free-space approach with friction",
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
    adapter = load_adapter("ExcaliburWall")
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
        "## Sampling",
        "",
        "The device runs its controller at 1 kHz: communicate at 1 ms (the default experiment: 0.5 s at",
        "1 ms). A step up to 10 ms is integrated exactly as asked; above it the FMU logs one warning,",
        "whatever the logging level, because a sampled wall that coarse no longer stands for the device.",
        "",
        "## Behaviour",
        "",
        "- A NaN or infinite `f_cmd`, a step longer than the RK4 sub-steps can integrate",
        "  (`max_step_size`: their step times the fastest eigenvalue of the plant, friction at its",
        "  steepest, within 2.5; 43 ms with the defaults) or one whose state or outputs would not be",
        "  finite: the step returns `fmi2Discard`, logs an error naming the variable and its value",
        "  and leaves the state unchanged.",
        "- `currentCommunicationPoint` must be the instance's time (the start time, then the end of the",
        "  last accepted step) to a relative 1e-9; otherwise `fmi2Error` naming both times.",
        "- One warning is logged for a step above 10 ms, where the sampled wall no longer stands for",
        "  the 1 kHz device.",
        "- Invalid parameters (the ranges are in the table; the integers are bounded so that memory and",
        "  time per step stay bounded): `fmi2ExitInitializationMode` logs the parameter, its value and",
        "  the requirement, and fails (`fmi2Error`); the instance stays in initialisation mode. Reals",
        "  have lower bounds only: an extreme finite value is caught by the step's finiteness check.",
        "- FMU state get/set/serialise covers all variables, the time and the whole plant state",
        "  (the delay line is a ring buffer, saved in order); a state of another model or version, or",
        "  with any bad field, is refused whole. `fmi2Reset` returns to the state after instantiation",
        "  (the host reapplies its parameters).",
        "",
        "## Reference result",
        "",
        f"`reference.csv`: the core alone with default parameters, {len(case['f_cmd'])} steps of {case['h']:g} s,",
        "`f_cmd` from `tdpa.build.reference_results.plant_reference_case()` (a sine, a burst beyond the actuator",
        "limit, a negative hold, then zero).",
        "",
    ]
    return "\n".join(lines)


def _target_commands(model) -> list[str]:
    """The compile command of each FMI 2.0 platform the native FMU ``model`` ships."""
    files = " ".join(f"sources/{n}" for n in c_files(model))
    lines = []
    for t in FMI2_TARGETS:
        lines += [f"{t.compilers[0]} {' '.join(target_flags(t))} -I <fmpy>/c-code -I sources \\",
                  f"    -o binaries/{t.fmi2_platform}/{NATIVE_NAME}{t.library_suffix} {files} {' '.join(t.libraries)}"
                  .rstrip()]
    return lines


def _native_variable_table(model, ranges: dict, starts: dict) -> list[str]:
    """The "## Variables" section of a native FMU's readme: value reference, causality, type,
    unit, start and range of every variable of ``model`` (a :class:`NativeModel`)."""
    lines = ["## Variables", "",
             "| Variable | vr | Causality | Type | Unit | Start | Range | Description |",
             "|---|---|---|---|---|---|---|---|"]
    for vr, (name, kind, causality, unit, description) in enumerate(model.variables):
        lo, hi = ranges.get(name, (None, None)) if causality == "parameter" else (None, None)
        rng = "" if lo is None else (f">= {start_text(kind, lo)}" if hi is None else
                                     f"{start_text(kind, lo)} .. {start_text(kind, hi)}")
        lines.append(f"| `{name}` | {vr} | {causality} | {kind} | {_unit_cell(kind, unit)} | "
                     f"{start_text(kind, starts.get(name, 0.0))} | {rng} | {_cell(description)} |")
    return lines


def native_readme_text() -> str:
    """models/PassivityControllerNative/readme.md: what the C FMU is, its equations, the variable
    table (from the model's table: the adapter's variables, the core's PARAMETER_SPECS),
    exactness, behaviour and how it is built."""
    model = controller_model()
    starts = start_values(model)
    ranges = fmi_ranges(model.parameters)
    lines = [
        f"# {NATIVE_NAME}",
        "",
        "The PassivityController (time domain passivity observer and series passivity controller with",
        "the Kim & Hannaford 2001 reset heuristic) as a native FMI 2.0 co-simulation FMU: a small C99",
        "library with its sources inside, no Python needed where it is loaded. Same variables, value",
        "references, units, start values and behaviour as the pythonfmu `PassivityController.fmu`; its own",
        f"modelIdentifier `{NATIVE_NAME}` and GUID, so both load in one process.",
        "",
        "- `fmu_src/native/controller/model.c` / `model.h`: `passivity_step` and the model hooks, a",
        "  line-for-line mirror of `fmu_src/tdpa_passivity_core.py`;",
        "- `model_table.h`, generated by `tdpa build` from the core's `PARAMETER_SPECS`, its state and",
        "  output dataclasses and the adapter's variables: structs, value references, defaults, ranges;",
        "- the model-independent glue of `fmu_src/native/` (`fmi2_glue.c`: instance, call sequence, time",
        "  check, logging; `fmu_state.c`: the serialised FMU state; `glue_core.c`: tables, parameter",
        "  ranges, messages, the communication step), described in `fmu_src/native/README.md`.",
        "",
        "## Equations (sample n, dT = the communication step)",
        "",
        "```",
        "f2(n)    = f_ve(n) + f_hc(n)",
        "f_r(n)   = f_ve(n) (reset_signal = 0)  or  f2(n) (reset_signal = 1)",
        "quiet    : |f_r(n) + f_reset_noise(n)| < eps;  quiet_time = quiet_time + dT while quiet, else 0",
        "fire     = reset_enabled and quiet and quiet_time >= tau - dT/2 (round(tau/dT) samples)",
        "reset    : E = 0 (reset_mode = 0) or E = min(E, 0) (reset_mode = 1), applied to E(n-1) before",
        "           the update (reset_order = 1) or to E(n) after it (reset_order = 0, the paper)",
        "E(n)     = E(n-1) + v(n) f2(n) dT + f_pc(n-1) v(n-1) dT          pairing = 0 (paper)",
        "E(n)     = E(n-1) + f_out(n-1) v(n) dT                            pairing = 1 (held)",
        "alpha(n) = 0 unless pc_enabled, E(n) < 0 and |v(n)| > v_min (v(n) != 0); then, in doubles:",
        "           den      = dT v(n)^2, evaluated as (dT v(n)) v(n)",
        "           a        = -E(n) / den if den >= DBL_MIN, else a_max  (a subnormal den lost digits)",
        "           a        = max(a, DBL_MIN)               (a subnormal damping would not pay the debt)",
        "           alpha(n) = min(a, a_max)",
        "           DBL_MIN = 2.2250738585072014e-308, the smallest positive normal double",
        "f_out(n) = clip(f2(n) + alpha(n) v(n), -f_max, f_max)",
        "f_pc(n)  = f_out(n) - clip(f2(n), -f_max, f_max)",
        "E_pc = sum f_pc v dT;  E_undelivered = sum (alpha v^2 - f_pc v) dT;  reset_count: rising edges",
        "```",
        "",
        *_native_variable_table(model, ranges, starts),
        "",
        "## Exactness",
        "",
        "Every output is the same double as the Python core's for the same inputs and parameters, bit",
        "for bit (`tests/fmus/test_native_controller.py` compares with `==` on seeded random input sequences in",
        "every configuration, through fmpy, fmusim and the closed loop). This holds because the C code",
        "performs the same IEEE 754 double operations in the same order (`v * f2 * dT` is `(v * f2) * dT`",
        "in both), and it is compiled without fast-math and without FMA contraction (`-ffp-contract=off`).",
        "A compiler that contracts `a * b + c` into one fused multiply-add, or `-ffast-math`, breaks it.",
        "",
        "## Sampling",
        "",
        "The controller is a sampled system designed for 1 kHz: run it with a communication step of",
        "1 ms (the default experiment: 0.5 s at 1 ms). Each step is one sample with `dT` = the step, so",
        "another step changes the PO's `dT` and the number of samples the reset rule waits; the FMU then",
        "logs one warning, whatever the logging level. Its inputs must be the plant's samples at the",
        "same communication points.",
        "",
        "## Behaviour",
        "",
        "- NaN, infinite or |x| > 1e100 inputs, or a sample whose results would not be finite:",
        "  `fmi2Discard`, a message naming the variable and its value, state and outputs as before the step.",
        "- Invalid parameters: `fmi2ExitInitializationMode` returns `fmi2Error` naming the parameter, its",
        "  value and the valid range; the instance stays in initialization mode.",
        "- `currentCommunicationPoint` must equal the instance's own time (start time plus the steps taken,",
        "  to 1e-9 relative): otherwise `fmi2Error` with both times.",
        "- A communication step other than 1 ms is allowed (tau and dT follow the step), with one warning.",
        "- Calls out of the FMI 2.0 sequence, unknown value references, setting an output or a parameter",
        "  after initialisation: `fmi2Error` and a message; the instance is unchanged.",
        "- FMU state: get/set/free and serialise/deserialise over the whole instance; the serialised",
        "  layout is fixed (magic `TDPAPCN`, layout version 1, total size, GUID, fields, FNV-1a checksum);",
        "  a foreign, truncated or corrupt blob is refused with `fmi2Error` and the reason.",
        "- `fmi2Reset`: as after `fmi2Instantiate`, parameters back to their start values.",
        "- Every message is a warning, a discard or an error, and reaches the host's logger whether or",
        "  not logging is on; categories `logStatusWarning`, `logStatusDiscard`, `logStatusError`.",
        "",
        "## Build",
        "",
        "`tdpa build` compiles it for each platform whose compiler is present (`tdpa.build.targets`), all with",
        "the same floating-point flags, the FMI 2.0 headers taken from fmpy's `c-code` folder:",
        "",
        "```sh",
        *_target_commands(model),
        "```",
        "",
        "Without a C compiler `tdpa build` says so in one line and builds the other FMUs; without the",
        "MinGW-w64 cross compiler it ships linux64 only and says so in one line.",
        "`tests/hosts/test_platforms.py` runs each binary through a C test driver (natively, under Wine) and an",
        "aarch64 Linux build of `sources/` under QEMU, every output bit-equal to the Python core's.",
        "",
        "`sources/buildDescription.xml` states the options the outputs' bit-exactness depends on,",
        f"`compilerOptions=\"{' '.join(BUILD_DESCRIPTION_OPTIONS)}\"` (a tool adds its own `-fPIC -shared`",
        "and may add CPU options such as `-march=haswell`: with these the doubles stay the same;",
        "without `-ffp-contract=off` such a build contracts into fused multiply-adds and they do not).",
        "",
        "## On another platform",
        "",
        "The FMU is also a source FMU (`sources/` with `buildDescription.xml`, and `SourceFiles` in",
        "modelDescription.xml): macOS (`darwin64`) and any other platform build it from there. Compile the",
        "`.c` files with the FMI 2.0 headers on the include path into",
        "`binaries/<platform>/" + NATIVE_NAME + ".<so|dll|dylib>`, keeping IEEE doubles and no FMA",
        "contraction (`-ffp-contract=off` for gcc/clang, which contract by default on arm64 such as Apple",
        "silicon; `/fp:precise` for MSVC; on 32-bit x86 also `-msse2 -mfpmath=sse`, so no x87 extended",
        "precision), or let fmpy do it:",
        "",
        "```python",
        "from fmpy import extract",
        "from fmpy.build import build_platform_binary",
        "",
        f"d = extract('{NATIVE_NAME}.fmu')",
        "build_platform_binary(d, cmake_options={'CMAKE_C_FLAGS:STRING': '-ffp-contract=off'})",
        "```",
        "",
    ]
    return "\n".join(lines)


def native_plant_readme_text() -> str:
    """models/ExcaliburWallNative/readme.md: the C plant, its variable table (from its model table),
    exactness, behaviour and build."""
    from tdpa.build.native_facts import CFLAGS, PLANT_NATIVE_NAME, plant_model

    model = plant_model()
    starts = start_values(model)
    ranges = fmi_ranges(model.parameters)
    lines = [
        f"# {PLANT_NATIVE_NAME}",
        "",
        "The ExcaliburWall plant (one axis of the Excalibur haptic device, hand, haptic controller and",
        "sampled virtual wall, Kim & Hannaford 2001, Sec. IV) as a native FMI 2.0 co-simulation FMU: a",
        "small C99 library with its sources inside, no Python needed where it is loaded. Same variables,",
        "value references, units, start values, ranges and behaviour as the pythonfmu `ExcaliburWall.fmu`",
        f"(equations: `models/ExcaliburWall/readme.md`); its own modelIdentifier `{PLANT_NATIVE_NAME}` and GUID.",
        "",
        "- `fmu_src/native/plant/model.c` / `model.h`: `excalibur_step` (RK4 sub-steps, the energy",
        "  integrals, the sampled loop, the delay line, the noise) and the model hooks, a line-for-line",
        "  mirror of `fmu_src/tdpa_excalibur_core.py`;",
        "- `model_table.h`, generated by `tdpa build` from the core's `PARAMETER_SPECS` and the adapter's",
        "  variables; the model-independent glue of `fmu_src/native/` (`fmu_src/native/README.md`).",
        "",
        *_native_variable_table(model, ranges, starts),
        "",
        "## Exactness",
        "",
        "Every output is the same double as the Python core's, bit for bit",
        "(`tests/fmus/test_native_plant_model.py` on the reference case, every scenario's closed loop and random",
        "parameter sets; `tests/loop/test_native_loop.py` through the master, fmusim and libcosim). The C code",
        "makes the same IEEE 754 operations in the same",
        "order and the same libm calls: `tanh`, `exp`, `sqrt`, and `pow(d, 2)` for Python's `d ** 2`",
        "(not `d * d`, which differs in the last bit now and then); Python's `round()` is round-half-even",
        "to an integer, so the encoder reading uses `nearbyint` and has no negative zero. Compiled without",
        "fast-math and FMA contraction (`-ffp-contract=off`).",
        "",
        "## Behaviour",
        "",
        "- A non-finite `f_cmd` or step size, a step at or below 0 s or too long for the RK4 sub-steps, or a",
        "  step whose state or outputs would not be finite: `fmi2Discard`, the core's message naming the",
        "  variable and its value, state and outputs as before the step.",
        "- Invalid parameters: `fmi2ExitInitializationMode` returns `fmi2Error` with the core's message; the",
        "  instance stays in initialization mode.",
        "- A communication step above 10 ms is allowed, with one warning; `currentCommunicationPoint` must be",
        "  the instance's own time (to 1e-9 relative).",
        "- FMU state: get/set/free and serialise/deserialise (magic `TDPAEWN`), the delay line included.",
        "",
        "## Build",
        "",
        "```sh",
        f"gcc {' '.join(CFLAGS)} -I <fmpy>/c-code -I sources \\",
        f"    -o binaries/linux64/{PLANT_NATIVE_NAME}.so {' '.join('sources/' + n for n in c_files(model))} -lm",
        "```",
        "",
    ]
    return "\n".join(lines)


def _write_if_changed(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def write_readmes(out_dir: Path | str = "models", *, names=None) -> dict[str, Path]:
    """Write ``out_dir/<name>/readme.md`` for each pythonfmu FMU (or ``names``, which may also
    name ``PassivityControllerNative``)."""
    makers = {"PassivityController": controller_readme_text, "ExcaliburWall": plant_readme_text,
              "PassivityControllerNative": native_readme_text, "ExcaliburWallNative": native_plant_readme_text}
    names = FMU_NAMES if names is None else tuple(names)
    return {n: _write_if_changed(Path(out_dir) / n / "readme.md", makers[n]()) for n in names}


def documentation_html(name: str) -> bytes:
    """``documentation/index.html`` of the FMU ``name``: its readme as an HTML page, UTF-8."""
    makers = {"PassivityController": controller_readme_text, "ExcaliburWall": plant_readme_text,
              NATIVE_NAME: native_readme_text,
              **{n: functools.partial(teleop_readme_text, n) for n in TELEOP_FMU_NAMES},
              **{n: functools.partial(multiaxis_readme_text, n)
                 for n in (*MULTIAXIS_FMU_NAMES, MULTIAXIS_NATIVE_NAME)}}
    if name not in makers:
        raise ValueError(f"no readme for {name!r}; known: {', '.join(makers)}")
    return markdown_html(makers[name](), f"{name}: model documentation").encode("utf-8")
