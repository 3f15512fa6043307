"""Mutation score of the two Python cores under the fast core tests (mutmut); not part of CI.

    pip install mutmut            # 3.x
    nice python benchmarks/mutation.py                     # both cores, 1 worker
    nice python benchmarks/mutation.py --core passivity --jobs 2 --keep /tmp/mut

Each core (``fmu_src/tdpa_passivity_core.py``, ``fmu_src/tdpa_excalibur_core.py``) is mutated by
mutmut inside every function: operators swapped (``<`` and ``<=``, ``+`` and ``-``, ``*`` and
``/``, ``and`` and ``or``), numbers changed, arguments and assignments dropped, conditions
negated. String literals are not mutated (the refusals' words are checked whole by the tests
that match messages; "XX" variants of every literal would add hundreds of runs and no physics).
Only ``FAST_TESTS`` run, the tests that together take well under a minute.

mutmut imports the mutated copy from its ``mutants/`` folder. The cores are imported as
``tdpa.fmu_src.*``, so the script lays the package out as it is installed (``cosim/`` as
``tdpa/``, ``fmu_src/`` as ``tdpa/fmu_src/``) in a scratch folder and runs mutmut there; the
working tree is never touched. Every survivor of the first pass is run once more on its own
(a survivor is reported only if it survives twice).

The score is killed / (mutants - equivalent). A survivor either is killed by a new test or is
listed in ``EQUIVALENT`` below with the reason it cannot change what the core computes.
Prints one line per core, then every survivor with its diff; exit status 1 unless every
non-equivalent mutant is killed. The native model has its own script, ``mutation_native.py``.
"""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CORES = {"passivity": "tdpa_passivity_core.py", "excalibur": "tdpa_excalibur_core.py"}
FAST_TESTS = (
    "tests/cores/test_passivity_core.py",
    "tests/cores/test_controller_boundaries.py",
    "tests/cores/test_controller_reference.py",
    "tests/cores/test_plant_core.py",
    "tests/cores/test_plant_boundaries.py",
)
# mutmut's time limit is a multiple of the tests' time in its first, clean run: on a loaded machine
# a mutant can run out of it without hanging, so a timeout is not counted as a kill
KILLED = {"killed"}

# (core, function, text of the mutated line, reason): a survivor whose function matches and whose
# mutated line contains the text is equivalent, i.e. no input can tell it from the original
EQUIVALENT: tuple[tuple[str, str, str, str], ...] = (
    ("passivity", "_clip", "x >= limit", "at x == limit both branches give limit == x"),
    ("passivity", "_clip", "x <= -limit", "at x == -limit both branches give -limit == x"),
    ("passivity", "passivity_step", "if a <= DBL_MIN", "at a == DBL_MIN the floor sets a to the same DBL_MIN"),
    ("passivity", "passivity_step", "if a >= params.a_max", "at a == a_max the cap sets a to the same a_max"),
    ("passivity", "passivity_step", "_check_finite(E_obs=E, f_out=f_out",
     "alpha is finite whenever the step gets there: -E / den with den >= DBL_MIN is capped at a_max, "
     "and the other branches give a_max or DBL_MIN"),
    ("passivity", "passivity_step", "_check_finite(E_obs=E, alpha=a, f_pc=f_pc",
     "f_out is clip(...) of a finite or infinite sum (f2 is finite, a v cannot be NaN): within +-f_max"),
    ("passivity", "passivity_step", "_check_finite(E_obs=E, alpha=a, f_out=f_out, D_prev",
     "f_pc = f_out - clip(f2) with |f_out| <= f_max and |clip(f2)| <= |f_ve + f_hc| <= 2e100: at most "
     "f_max + 2e100, which rounds to at most the largest double"),
    ("passivity", "passivity_step", "_check_finite(E_obs=E, alpha=a, f_out=f_out, f_pc=f_pc, E_pc",
     "|D_prev| = |f_pc v dT| <= a v^2 dT, which is -E_obs, or a_max dT v^2 < a_max DBL_MIN, or "
     "DBL_MIN dT v^2 (a floored): finite whenever E_obs is, and E_pc is checked after it"),
    ("passivity", "run_sequence", "strict=None", "strict=None is falsy: zip stops at the shortest as with False"),
    ("passivity", "run_sequence", "zip(v, f_ve, f_hc, )", "zip's default is strict=False"),
    ("excalibur", "virtual_environment_force", "if f <= 0.0",
     "at f == 0 both branches give +0.0: with pen > 0 and k_wall, b_wall >= 0, k_wall pen is +0.0 or "
     "positive, so a zero sum k_wall pen + b_wall v is +0.0 (an exact cancellation rounds to +0.0)"),
    ("excalibur", "plant_step", "f_app = lim if f_use >= lim",
     "at f_use == f_max both branches give f_max == f_use (f_max > 0, so no signed zero)"),
    ("excalibur", "plant_step", "f_use <= -lim",
     "at f_use == -f_max both branches give -f_max == f_use"),
    ("excalibur", "validate", "total_mass_kg < 0",
     "m_device > 0 and m_hand >= 0 are checked first, so the total mass is > 0 whenever this line runs"),
    ("excalibur", "validate", "m_hand",
     "the refusal of a total mass <= 0 cannot be reached (see above): its words are never seen"),
)


def stage(work: Path, cores: list[str]) -> None:
    """The package as installed (tdpa/, tdpa/fmu_src/), the tests, and mutmut's configuration."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(ROOT / "cosim", work / "tdpa", ignore=ignore)
    shutil.copytree(ROOT / "fmu_src", work / "tdpa" / "fmu_src", ignore=ignore)
    shutil.copytree(ROOT / "tests", work / "tests", ignore=ignore)
    tests = [t for t in FAST_TESTS if (ROOT / t).exists()]
    only = ", ".join(f'"tdpa/fmu_src/{CORES[c]}"' for c in cores)
    (work / "pyproject.toml").write_text(textwrap.dedent(f"""\
        [tool.mutmut]
        source_paths = ["tdpa"]
        only_mutate = [{only}]
        disable_mutation_types = ["string"]
        pytest_add_cli_args = ["-p", "no:tdpa", "-p", "no:cacheprovider", "-q"]
        pytest_add_cli_args_test_selection = [{", ".join(f'"{t}"' for t in tests)}]
        """))


def mutmut(work: Path, *args: str, quiet: bool = True) -> str:
    proc = subprocess.run(["mutmut", *args], cwd=work, text=True, capture_output=quiet)
    if proc.returncode not in (0, None) and args[:1] == ("run",):
        sys.exit(f"mutmut {' '.join(args[:1])} failed with status {proc.returncode}:\n"
                 f"{(proc.stdout or '')[-2000:]}{(proc.stderr or '')[-2000:]}")
    return proc.stdout or ""


def results(work: Path) -> dict[str, str]:
    """{mutant: status} of every mutant (mutmut results --all true)."""
    out = {}
    for line in mutmut(work, "results", "--all", "true").splitlines():
        name, _, status = line.strip().rpartition(": ")
        if name:
            out[name] = status.strip()
    return out


def diff_lines(work: Path, name: str) -> tuple[list[str], list[str]]:
    text = mutmut(work, "show", name)
    minus = [ln[1:].strip() for ln in text.splitlines() if ln.startswith("-") and not ln.startswith("---")]
    plus = [ln[1:].strip() for ln in text.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    return minus, plus


def function_of(name: str) -> str:
    """``tdpa.fmu_src.core.xǁClassǁmethod__mutmut_3`` -> ``method``, ``x_func__mutmut_3`` -> ``func``."""
    tail = name.rsplit(".", 1)[-1]
    tail = re.sub(r"__mutmut_\d+$", "", tail)
    return tail.split("ǁ")[-1] if "ǁ" in tail else tail[2:]


def core_of(name: str) -> str:
    return next(c for c, f in CORES.items() if f".{f[:-3]}." in name)


def equivalent_reason(core: str, function: str, plus: list[str]) -> str | None:
    for c, fn, text, reason in EQUIVALENT:
        if c == core and fn == function and any(text in line for line in plus):
            return reason
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--core", choices=[*CORES, "both"], default="both")
    ap.add_argument("--jobs", type=int, default=1, help="mutmut's parallel children (default 1: a shared machine)")
    ap.add_argument("--keep", type=Path, help="scratch folder to use and keep (default: a temporary one)")
    ap.add_argument("--recheck", type=Path, metavar="DIR",
                    help="a folder kept by an earlier run: copy the tests anew and run its mutants that "
                         "were not killed again (after adding tests; mutmut reruns every mutant when the "
                         "tests changed, so this takes as long as a full run)")
    args = ap.parse_args(argv)
    if shutil.which("mutmut") is None:
        sys.exit("mutmut is not installed: pip install mutmut")
    cores = list(CORES) if args.core == "both" else [args.core]
    if args.recheck:
        work = args.recheck
        for sub in (work / "tests", work / "mutants" / "tests"):
            shutil.rmtree(sub, ignore_errors=True)
            shutil.copytree(ROOT / "tests", sub, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        first = [n for n, s in results(work).items() if s not in KILLED]
        print(f"running the {len(first)} mutants not killed in {work} again with the tests of the tree ...", flush=True)
        if first:
            mutmut(work, "run", "--max-children", str(args.jobs), *first)
        return report(work, cores, keep=True)
    work = args.keep or Path(tempfile.mkdtemp(prefix="tdpa-mutation-"))
    if work.exists() and any(work.iterdir()):
        shutil.rmtree(work)
    work.mkdir(parents=True, exist_ok=True)
    stage(work, cores)
    print(f"mutating {', '.join(CORES[c] for c in cores)} in {work} with {len(FAST_TESTS)} fast test files ...",
          flush=True)
    mutmut(work, "run", "--max-children", str(args.jobs))
    first = [n for n, s in results(work).items() if s not in KILLED]
    if first:  # a second, separate run of each survivor
        mutmut(work, "run", "--max-children", str(args.jobs), *first)
    return report(work, cores, keep=args.keep is not None)


def report(work: Path, cores: list[str], *, keep: bool) -> int:
    """Print the score of each core and every mutant not killed; 1 if any non-equivalent survived."""
    status = results(work)
    failed = 0
    for core in [c for c in cores if any(core_of(n) == c for n in status)]:
        names = [n for n in status if core_of(n) == core]
        killed = [n for n in names if status[n] in KILLED]
        survivors, equivalent = [], []
        for n in names:
            if status[n] in KILLED:
                continue
            minus, plus = diff_lines(work, n)
            # an equivalent mutant cannot be killed: a timeout of one is the machine's
            reason = equivalent_reason(core, function_of(n), plus) if status[n] in ("survived", "timeout") else None
            (equivalent if reason else survivors).append((n, status[n], minus, plus, reason))
        counted = len(names) - len(equivalent)
        score = 100.0 * len(killed) / counted if counted else 100.0
        print(f"{CORES[core]}: {len(names)} mutants, {len(killed)} killed, {len(equivalent)} equivalent, "
              f"{len(survivors)} not killed: score {score:.1f} % of non-equivalent mutants")
        for n, st, minus, plus, _ in survivors:
            print(f"  NOT KILLED ({st}) {n}")
            for line in minus:
                print(f"    - {line}")
            for line in plus:
                print(f"    + {line}")
        for n, _, _, plus, reason in equivalent:
            print(f"  equivalent {n}: {' / '.join(plus)[:100]}\n      because {reason}")
        failed += len(survivors)
    if not keep:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
