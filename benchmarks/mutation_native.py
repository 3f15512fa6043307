"""Mutation score of the native C model of the controller; not part of CI.

    nice python benchmarks/mutation_native.py                 # every mutant, one at a time
    nice python benchmarks/mutation_native.py --list          # the mutants only
    nice python benchmarks/mutation_native.py --only 12 17    # some of them

The same kinds of one-line mutants as mutmut makes of the Python cores (``mutation.py``), applied
to the C model's checks and step (``check_input``, ``clip``, ``reset_energy``,
``passivity_step``): a comparison's boundary moved (``<`` and ``<=``, ``>`` and ``>=``) or
flipped (``==`` and ``!=``), ``&&`` and ``||`` swapped, ``+`` and ``-``, ``*`` and ``/`` swapped,
a unary minus dropped, the last term of a sum dropped. For each one the source tree is copied to
a scratch folder with that one line changed, and ``TESTS`` run there: they rebuild the native FMU
from the copy and compare it with the Python core bit for bit. A mutant the compiler rejects
(``-Werror``) is not counted. Prints the score and every survivor; exit status 1 unless every
non-equivalent mutant is killed.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODEL_FILES = ("fmu_src/native/controller/model.c", "fmu_src/native/model.c", "fmu_src/native/passivity_model.c")
FUNCTIONS = ("check_input", "clip", "reset_energy", "passivity_step")
# builds the native FMU alone from the tree it runs in, then compares it with the core bit for bit
TESTS = ("tests/fmus/test_native_boundaries.py",)

# (text of the mutated line, reason): equivalent mutants, which no input can tell from the model
EQUIVALENT = (
    ("return x >= limit ? limit", "at x == limit both branches give limit == x"),
    ("(x <= -limit ? -limit", "at x == -limit both branches give -limit == x"),
    ("if (a <= DBL_MIN) a = DBL_MIN", "at a == DBL_MIN the floor sets the same DBL_MIN"),
    ("if (a >= p->a_max) a = p->a_max", "at a == a_max the cap sets the same a_max"),
    ("tau_or_dt = dt >= p->tau", "at dt == tau both branches give the same value"),
    ("next->n = state->n;", "the sample count is only saved and restored with the FMU state (which "
     "refuses a negative one); no output and no later result depends on it"),
    ("return 0.0 <= E ? 0.0 : E", "differs only for E = -0.0, giving +0.0: the same PO value, and every "
     "later result is the same number (-0.0 + x == 0.0 + x)"),
)


_COMPARISON = [(r"<=", "<"), (r">=", ">"), (r"(?<![<-])<(?![<=])", "<="), (r"(?<![->])>(?![>=])", ">="),
               (r"==", "!="), (r"!=", "==")]
_LOGIC = [(r"&&", "||"), (r"\|\|", "&&")]
_ARITH = [(r" \+ ", " - "), (r" - ", " + "), (r" \* ", " / "), (r" / ", " * ")]
_UNARY = [(r"(?<=[(?:=,] )-(?=[A-Za-z_(])", ""), (r"(?<=[?:] )-(?=[A-Za-z_(])", "")]


def model_file(root: Path) -> Path:
    for rel in MODEL_FILES:
        if (root / rel).exists():
            return root / rel
    sys.exit(f"no C model found (looked for {', '.join(MODEL_FILES)})")


def function_lines(lines: list[str]) -> list[int]:
    """Indices of the code lines inside FUNCTIONS (bodies between the signature and the closing brace)."""
    out, inside, in_comment = [], False, False
    for i, line in enumerate(lines):
        if not inside and re.match(r"^(static )?\w[\w\s\*]*\b(" + "|".join(FUNCTIONS) + r")\(", line):
            inside = True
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


def mutants(lines: list[str]) -> list[tuple[int, str, str]]:
    """(line index, original line, mutated line) for every one-line mutant."""
    out = []
    for i in function_lines(lines):
        line = lines[i]
        code, sep, comment = line.partition("/*")
        seen = set()
        for pattern, repl in _COMPARISON + _LOGIC + _ARITH + _UNARY:
            for m in re.finditer(pattern, code):
                new = code[:m.start()] + repl + code[m.end():] + sep + comment
                if new != line and new not in seen and '"' not in code[m.start() - 1:m.end() + 1]:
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


def run_tests(work: Path, timeout_s: float) -> str:
    """'killed', 'survived', 'invalid' (the compiler refused the mutant) or 'timeout'."""
    env = {**os.environ, "PYTHONPATH": str(work), "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-p", "no:tdpa", *TESTS]
    try:
        proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return "timeout"
    if proc.returncode == 0:
        return "survived"
    if "NativeBuildError" in proc.stdout or "error:" in proc.stdout and "gcc" in proc.stdout:
        return "invalid"
    return "killed"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--list", action="store_true", help="print the mutants and stop")
    ap.add_argument("--only", type=int, nargs="*", help="run only these mutant numbers")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant (default 600)")
    args = ap.parse_args(argv)
    source = model_file(ROOT)
    lines = source.read_text().splitlines(keepends=True)
    todo = mutants(lines)
    if args.list:
        for k, (i, old, new) in enumerate(todo):
            print(f"{k:3d}  line {i + 1}: {old.strip()}\n         -> {new.strip()}")
        return 0
    picked = [k for k in range(len(todo)) if not args.only or k in args.only]
    work = Path(tempfile.mkdtemp(prefix="tdpa-mutation-native-"))
    try:
        stage(work)
        target = work / "tdpa" / "fmu_src" / source.relative_to(ROOT / "fmu_src")
        baseline = run_tests(work, args.timeout)
        if baseline != "survived":  # a kill must come from the mutant, not from the copy
            sys.exit(f"the tests fail on the unmutated copy in {work} ({baseline}): fix that first")
        results = {}
        for k in picked:
            i, old, new = todo[k]
            mutated = list(lines)
            mutated[i] = new
            target.write_text("".join(mutated))
            results[k] = run_tests(work, args.timeout)
            print(f"  mutant {k:3d} line {i + 1}: {results[k]:8s} {new.strip()}", flush=True)
        target.write_text("".join(lines))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    valid = [k for k in picked if results[k] != "invalid"]
    killed = [k for k in valid if results[k] in ("killed", "timeout")]
    survivors, equivalent = [], []
    for k in valid:
        if results[k] == "survived":
            reason = next((r for text, r in EQUIVALENT if text in todo[k][2]), None)
            (equivalent if reason else survivors).append((k, reason))
    counted = len(valid) - len(equivalent)
    score = 100.0 * len(killed) / counted if counted else 100.0
    print(f"{source.relative_to(ROOT)}: {len(picked)} mutants, {len(picked) - len(valid)} rejected by the "
          f"compiler, {len(killed)} killed, {len(equivalent)} equivalent, {len(survivors)} not killed: "
          f"score {score:.1f} % of non-equivalent mutants")
    for k, _ in survivors:
        i, old, new = todo[k]
        print(f"  NOT KILLED {k} line {i + 1}:\n    - {old.strip()}\n    + {new.strip()}")
    for k, reason in equivalent:
        print(f"  equivalent {k} line {todo[k][0] + 1}: {todo[k][2].strip()}\n      because {reason}")
    return 1 if survivors else 0


if __name__ == "__main__":
    sys.exit(main())
