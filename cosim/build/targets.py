"""Compile targets of the native FMUs: which compiler builds which platform's binary, with which
flags, and how a test runs that platform's programs on this machine.

Every target compiles with the same floating-point flags, :data:`FP_FLAGS`: they make the C
compiler evaluate each double operation exactly as written, so a native model gives the same
doubles as its Python core on every target. What each flag excludes:

- ``-ffp-contract=off``: no fused multiply-add. ``a*b + c`` rounded once instead of twice differs
  in the last bit; gcc contracts by default in its GNU C modes, and aarch64 has FMA instructions
  (x86-64 without ``-mfma`` does not, so there it makes no difference).
- ``-fno-fast-math``: no reassociation, reciprocals or finite-math assumptions (also when a user's
  ``CFLAGS`` or a toolchain default would add ``-ffast-math``).
- ``-fexcess-precision=standard``: every assignment and cast rounds to double (C99's rule); it
  only matters where ``FLT_EVAL_METHOD != 0`` (x87), and is stated so the rule is explicit.
- x86 targets add ``-msse2 -mfpmath=sse``: doubles in SSE2 registers, never in the 80-bit x87
  stack (the x86-64 default, stated for the same reason).

The Windows target also defines ``__USE_MINGW_ANSI_STDIO=1`` so ``printf``/``strtod`` are
MinGW-w64's correctly rounded ones rather than the C runtime's: the models format the shortest
round-trip repr of a double in their messages.

:func:`compile` turns C sources into a shared library (or, ``shared=False``, a program) for one
:class:`Target`; :func:`runner` says how to run that target's programs here (natively, under Wine
or under QEMU user mode) or why not. The targets' compilers and runners are Debian packages
(:attr:`Target.compiler_package`, :attr:`Target.runner_package`), which ``.ci/run`` installs.
"""
from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

from tdpa.build import common

__all__ = [
    "FP_FLAGS",
    "WARNING_FLAGS",
    "Target",
    "TARGETS",
    "HOST",
    "CompileError",
    "target",
    "find_compiler",
    "compiler_version",
    "target_flags",
    "compile",
    "runner",
    "split_available",
    "skipped_line",
]

# the floating-point contract of every target (see the module docstring)
FP_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math", "-fexcess-precision=standard")
WARNING_FLAGS = ("-Wall", "-Wextra", "-Werror")


@dataclass(frozen=True)
class Target:
    """One platform a native FMU ships a binary for."""

    name: str  # the FMI 3.0 platform tuple, e.g. "x86_64-linux"
    fmi2_platform: str | None  # the FMI 2.0 binaries/ folder ("linux64", "win64"); None: FMI 2 has no name for it
    compilers: tuple[str, ...]  # compiler commands to try, in order ($CC first on the host)
    compiler_package: str  # the Debian package with the compiler
    library_suffix: str  # ".so", ".dll"
    program_suffix: str  # "", ".exe"
    isa_flags: tuple[str, ...] = ()  # FP-relevant flags only this architecture accepts
    library_flags: tuple[str, ...] = ()  # how this platform links a shared library
    defines: tuple[str, ...] = ()
    libraries: tuple[str, ...] = ("-lm",)
    runner: tuple[str, ...] = ()  # command prefix that runs this target's programs here; () native
    runner_package: str | None = None  # the Debian package with the runner
    runner_files: tuple[tuple[str, str], ...] = ()  # (folder, Debian package) the runner also needs
    host: bool = False  # the machine's own platform: its compiler is $CC, gcc or cc (compilers unused)


_ELF_LIBRARY = ("-fPIC", "-shared", "-fvisibility=hidden", "-Wl,-z,defs")
_X86 = ("-msse2", "-mfpmath=sse")

TARGETS: tuple[Target, ...] = (
    Target("x86_64-linux", "linux64", ("gcc", "cc"), "gcc", ".so", "", _X86, _ELF_LIBRARY, host=True),
    Target("x86_64-windows", "win64", ("x86_64-w64-mingw32-gcc",), "gcc-mingw-w64-x86-64", ".dll", ".exe", _X86,
           ("-shared", "-static-libgcc", "-Wl,--no-insert-timestamp",
            "-Wl,--disable-auto-image-base"), ("-D__USE_MINGW_ANSI_STDIO=1",), (), ("wine",), "wine"),
    Target("aarch64-linux", None, ("aarch64-linux-gnu-gcc",), "gcc-aarch64-linux-gnu", ".so", "", (),
           _ELF_LIBRARY, (), ("-lm",), ("qemu-aarch64", "-L", "/usr/aarch64-linux-gnu"), "qemu-user",
           (("/usr/aarch64-linux-gnu", "libc6-dev-arm64-cross"),)),
)
HOST = TARGETS[0]


class CompileError(RuntimeError):
    """A C compiler failed (the message has the command and the compiler's errors)."""


def target(name: str) -> Target:
    """The :class:`Target` called ``name`` (an FMI 3.0 platform tuple or an FMI 2.0 folder name)."""
    for t in TARGETS:
        if name in (t.name, t.fmi2_platform):
            return t
    raise KeyError(f"unknown target {name!r}: expected one of {', '.join(t.name for t in TARGETS)}")


def find_compiler(t: Target = HOST) -> str | None:
    """The full path of ``t``'s C compiler, or None if there is none; on the host
    :func:`tdpa.build.common.find_compiler` (``$CC``, else ``gcc``, else ``cc``)."""
    if t.host:
        return common.find_compiler()
    for name in t.compilers:
        if shutil.which(name):
            return shutil.which(name)
    return None


def compiler_version(cc: str) -> str:
    """The first line of ``cc --version`` ("?" when it cannot be asked)."""
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return "?"
    return out.splitlines()[0] if out else "?"


def target_flags(t: Target, *, shared: bool = True, fp_flags: Sequence[str] = FP_FLAGS) -> tuple[str, ...]:
    """Every flag :func:`compile` passes for ``t`` (before the sources)."""
    return (*fp_flags, *t.isa_flags, *WARNING_FLAGS, *t.defines, *(t.library_flags if shared else ()))


def compile(sources: Iterable[Path | str], include_dirs: Iterable[Path | str], t: Target, out: Path | str, *,
            shared: bool = True, cc: str | None = None, fp_flags: Sequence[str] = FP_FLAGS,
            libraries: Sequence[str] | None = None) -> Path:
    """Compile C ``sources`` for target ``t`` into ``out``: a shared library (``shared``) or a
    program. ``fp_flags`` replaces :data:`FP_FLAGS` (only tests that show a flag matters do that);
    ``libraries`` replaces the target's link libraries.

    Raises:
        CompileError: there is no compiler for ``t`` or it failed.
    """
    cc = cc or find_compiler(t)
    if cc is None:
        raise CompileError(f"no C compiler for {t.name}: install {t.compiler_package} "
                           f"(it provides {t.compilers[0]})")
    out = Path(out)
    cmd = [cc, *target_flags(t, shared=shared, fp_flags=fp_flags), *(f"-I{d}" for d in include_dirs),
           "-o", str(out), *(str(s) for s in sources), *(t.libraries if libraries is None else libraries)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompileError(f"compiling {out.name} for {t.name} failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")
    return out


def runner(t: Target) -> tuple[list[str] | None, str]:
    """``(command prefix, "")`` that runs ``t``'s programs on this machine (``[]``: natively), or
    ``(None, why not)``."""
    if t.host:
        return [], ""
    if not t.runner:
        return None, f"{t.name} programs cannot run here"
    if shutil.which(t.runner[0]) is None:
        return None, f"no {t.runner[0]} to run {t.name} programs (install {t.runner_package})"
    for folder, package in t.runner_files:
        if not Path(folder).is_dir():
            return None, f"no {folder} for {t.runner[0]} (install {package})"
    return list(t.runner), ""


def split_available(targets: Iterable[Target]) -> tuple[list[tuple[Target, str]], list[Target]]:
    """``([(target, compiler path)], [targets without a compiler])``."""
    found, missing = [], []
    for t in targets:
        cc = find_compiler(t)
        if cc is None:
            missing.append(t)
        else:
            found.append((t, cc))
    return found, missing


def skipped_line(model: str, missing: Sequence[Target], platform_of=lambda t: t.name) -> str:
    """The one line ``tdpa build`` prints for the targets it could not build ("" if none)."""
    if not missing:
        return ""
    why = "; ".join(f"{platform_of(t)}: no {t.compilers[0]} (install {t.compiler_package})" for t in missing)
    return f"  {model}: skipped {', '.join(platform_of(t) for t in missing)} ({why}); the other platforms are built"
