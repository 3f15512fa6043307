"""Mutation score of the native C models (the controller and the plant); not part of CI.

    nice python benchmarks/mutation_native.py                         # both models, every mutant
    nice python benchmarks/mutation_native.py --model plant --list    # the plant's mutants only
    nice python benchmarks/mutation_native.py --model controller --only 12 17

The same kinds of one-line mutants as mutmut makes of the Python cores (``mutation.py``), applied
to the functions of each C model that compute or check (``Model.functions``): a comparison's
boundary moved (``<`` and ``<=``, ``>`` and ``>=``) or flipped (``==`` and ``!=``), ``&&`` and
``||`` swapped, ``+`` and ``-``, ``*`` and ``/`` swapped, a unary minus dropped, the last term of
a sum dropped. For each one the source tree is copied to a scratch folder with that one line
changed, and the model's tests run there (with ``PYTHONPATH`` on the copy): they compile the C
model from the copy and compare it with its Python core bit for bit (the controller: the native
FMU at every threshold of ``tdpa.kit.cases.boundary_samples``; the plant: the model through
ctypes on the reference case, every scenario's closed loop, random parameters and inputs, and the
boundaries of every comparison). The unmutated copy must pass first, so a kill is the mutant's.
A mutant the compiler rejects (``-Werror``) is not counted. Prints one line per model with the
score and every survivor; exit status 1 unless every non-equivalent mutant is killed.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Model:
    """One C model: its file, the functions mutated, the tests that kill, the equivalent mutants
    as (text of the mutated line, reason): no input can tell them from the model."""

    file: str
    functions: tuple[str, ...]
    tests: tuple[str, ...]
    equivalent: tuple[tuple[str, str], ...]


MODELS = {
    "controller": Model(
        "fmu_src/native/controller/model.c",
        ("check_input", "clip", "reset_energy", "passivity_step"),
        # builds the native FMU alone from the tree it runs in, then compares it with the core bit for bit
        ("tests/fmus/test_native_boundaries.py",),
        (
            ("return x >= limit ? limit", "at x == limit both branches give limit == x"),
            ("(x <= -limit ? -limit", "at x == -limit both branches give -limit == x"),
            ("if (a <= DBL_MIN) a = DBL_MIN", "at a == DBL_MIN the floor sets the same DBL_MIN"),
            ("if (a >= p->a_max) a = p->a_max", "at a == a_max the cap sets the same a_max"),
            ("tau_or_dt = dt >= p->tau", "at dt == tau both branches give the same value"),
            ("next->n = state->n;", "the sample count is only saved and restored with the FMU state (which "
             "refuses a negative one); no output and no later result depends on it"),
            ("return 0.0 <= E ? 0.0 : E", "differs only for E = -0.0, giving +0.0: the same PO value, and "
             "every later result is the same number (-0.0 + x == 0.0 + x)"),
        ),
    ),
    "plant": Model(
        "fmu_src/native/plant/model.c",
        ("model_validate", "quantise", "reset_noise_force", "virtual_environment_force",
         "haptic_controller_force", "excalibur_initial_state", "excalibur_outputs_of",
         "excalibur_max_step_size", "accel", "integrate", "square", "excalibur_step"),
        # compiles plant/model.c from the tree it runs in and compares it with the core through ctypes
        ("tests/fmus/test_native_plant_model.py",),
        (
            ("if (p->m_device + p->m_hand < 0)", "m_device > 0 and m_hand >= 0 are checked first (glue_validate), "
             "so the total mass is > 0 whenever this line runs"),
            ("if (f <= 0.0) f = 0.0;", "at f == 0 both branches give +0.0: with pen > 0 and k_wall, b_wall >= 0, "
             "k_wall pen is +0.0 or positive, so a zero sum k_wall pen + b_wall v is +0.0"),
            ("q.f_app = f_use >= lim ? lim", "at f_use == f_max both branches give f_max == f_use"),
            ("(f_use <= -lim ? -lim", "at f_use == -f_max both branches give -f_max == f_use"),
        ),
    ),
}


_COMPARISON = [(r"<=", "<"), (r">=", ">"), (r"(?<![<-])<(?![<=])", "<="), (r"(?<![->])>(?![>=])", ">="),
               (r"==", "!="), (r"!=", "==")]
_LOGIC = [(r"&&", "||"), (r"\|\|", "&&")]
_ARITH = [(r" \+ ", " - "), (r" - ", " + "), (r" \* ", " / "), (r" / ", " * ")]
_UNARY = [(r"(?<=[(?:=,] )-(?=[A-Za-z_(])", ""), (r"(?<=[?:] )-(?=[A-Za-z_(])", "")]


def function_lines(lines: list[str], functions: tuple[str, ...]) -> list[int]:
    """Indices of the code lines inside ``functions`` (bodies between the signature's opening
    brace and the closing brace in column 0)."""
    out, inside, in_signature, in_comment = [], False, False, False
    for i, line in enumerate(lines):
        if not inside and re.match(r"^(static )?\w[\w\s\*]*\b(" + "|".join(functions) + r")\(", line):
            inside, in_signature = True, not line.rstrip().endswith("{")
            continue
        if in_signature:  # the signature's continuation lines
            in_signature = not line.rstrip().endswith("{")
            continue
        if inside:
            if line.startswith("}"):
                inside = False
                continue
            was_in_comment = in_comment
            if "/*" in line and "*/" not in line.split("/*", 1)[1]:
                in_comment = True
            if "*/" in line and (was_in_comment or "/*" not in line):
                in_comment = False
                continue
            code = line.split("/*")[0].split("//")[0]
            if not was_in_comment and code.strip() and "refuse(" not in code:
                out.append(i)
    return out


def mutants(lines: list[str], functions: tuple[str, ...]) -> list[tuple[int, str, str]]:
    """(line index, original line, mutated line) for every one-line mutant."""
    out = []
    for i in function_lines(lines, functions):
        line = lines[i]
        code, sep, comment = line.partition("/*")
        seen = set()
        strings = [range(m.start(), m.end()) for m in re.finditer(r'"(?:[^"\\]|\\.)*"', code)]
        for pattern, repl in _COMPARISON + _LOGIC + _ARITH + _UNARY:
            for m in re.finditer(pattern, code):
                if any(m.start() in r for r in strings):  # a message's words, not code
                    continue
                new = code[:m.start()] + repl + code[m.end():] + sep + comment
                if new != line and new not in seen:
                    seen.add(new)
                    out.append((i, line, new))
        # drop the last term of a sum or difference: "x = a + b * c;" -> "x = a;"
        m = re.match(r"^(\s*\w[\w>-]* = .+?)( [+-] [^;?:]+);\s*$", code)
        if m and not set("(),") & set(m.group(2)):
            new = m.group(1) + ";" + (" " + sep + comment if sep else "\n")
            if new.rstrip() != line.rstrip():
                out.append((i, line, new if new.endswith("\n") else new + "\n"))
    return out


def stage(work: Path) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(ROOT / "cosim", work / "tdpa", ignore=ignore)
    shutil.copytree(ROOT / "fmu_src", work / "tdpa" / "fmu_src", ignore=ignore)
    shutil.copytree(ROOT / "tests", work / "tests", ignore=ignore)
    shutil.copy2(ROOT / "pyproject.toml", work / "pyproject.toml")


def run_tests(work: Path, tests: tuple[str, ...], timeout_s: float) -> str:
    """'killed', 'survived', 'invalid' (the compiler refused the mutant) or 'timeout'."""
    env = {**os.environ, "PYTHONPATH": str(work), "PYTHONDONTWRITEBYTECODE": "1"}
    # one process (-n 0): a mutant's run is short, and the machine is shared
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-n", "0", "-p", "no:cacheprovider", "-p", "no:tdpa", *tests]
    try:
        proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return "timeout"
    if proc.returncode == 0:
        return "survived"
    # the FMU build raises NativeBuildError, the ctypes tests' compile a CalledProcessError
    if any(word in proc.stdout for word in ("NativeBuildError", "CalledProcessError")):
        return "invalid"
    return "killed"


def run_model(name: str, model: Model, picked: list[int] | None, timeout_s: float) -> int:
    """Every mutant of one model (or the ``picked`` ones); prints the score; the number not killed."""
    source = ROOT / model.file
    lines = source.read_text().splitlines(keepends=True)
    todo = mutants(lines, model.functions)
    picked = [k for k in range(len(todo)) if picked is None or k in picked]
    work = Path(tempfile.mkdtemp(prefix=f"tdpa-mutation-native-{name}-"))
    try:
        stage(work)
        target = work / "tdpa" / "fmu_src" / source.relative_to(ROOT / "fmu_src")
        baseline = run_tests(work, model.tests, timeout_s)
        if baseline != "survived":  # a kill must come from the mutant, not from the copy
            sys.exit(f"the tests fail on the unmutated copy in {work} ({baseline}): fix that first")
        results = {}
        for k in picked:
            i, old, new = todo[k]
            mutated = list(lines)
            mutated[i] = new
            target.write_text("".join(mutated))
            results[k] = run_tests(work, model.tests, timeout_s)
            print(f"  {name} mutant {k:3d} line {i + 1}: {results[k]:8s} {new.strip()}", flush=True)
        target.write_text("".join(lines))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    valid = [k for k in picked if results[k] != "invalid"]
    killed = [k for k in valid if results[k] in ("killed", "timeout")]
    survivors, equivalent = [], []
    for k in valid:
        if results[k] == "survived":
            reason = next((r for text, r in model.equivalent if text in todo[k][2]), None)
            (equivalent if reason else survivors).append((k, reason))
    counted = len(valid) - len(equivalent)
    score = 100.0 * len(killed) / counted if counted else 100.0
    print(f"{model.file}: {len(picked)} mutants, {len(picked) - len(valid)} rejected by the compiler, "
          f"{len(killed)} killed, {len(equivalent)} equivalent, {len(survivors)} not killed: "
          f"score {score:.1f} % of non-equivalent mutants")
    for k, _ in survivors:
        i, old, new = todo[k]
        print(f"  NOT KILLED {k} line {i + 1}:\n    - {old.strip()}\n    + {new.strip()}")
    for k, reason in equivalent:
        print(f"  equivalent {k} line {todo[k][0] + 1}: {todo[k][2].strip()}\n      because {reason}")
    return len(survivors)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", choices=[*MODELS, "all"], default="all")
    ap.add_argument("--list", action="store_true", help="print the mutants and stop")
    ap.add_argument("--only", type=int, nargs="*", help="run only these mutant numbers (with one --model)")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant (default 600)")
    args = ap.parse_args(argv)
    names = list(MODELS) if args.model == "all" else [args.model]
    if args.only is not None and len(names) > 1:
        ap.error("--only needs one --model")
    if args.list:
        for name in names:
            model = MODELS[name]
            lines = (ROOT / model.file).read_text().splitlines(keepends=True)
            for k, (i, old, new) in enumerate(mutants(lines, model.functions)):
                print(f"{name} {k:3d}  line {i + 1}: {old.strip()}\n         -> {new.strip()}")
        return 0
    failed = sum(run_model(name, MODELS[name], args.only, args.timeout) for name in names)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
