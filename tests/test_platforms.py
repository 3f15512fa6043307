"""The native controller's binaries for every platform, run on this machine and held equal to the
Python core bit for bit.

``tests/drivers/fmu_driver.c`` is compiled for each target (:mod:`tdpa.targets`) and loads that
target's binary of the FMU: x86-64 Linux natively, x86-64 Windows under Wine, aarch64 Linux under
QEMU user mode. It runs the fixed call sequence of ``tests/platform_cases.py`` (the reference case,
extreme and refused inputs, refused calls) and prints every status and every output's IEEE bits;
each line must be the one the core gives. The FMI 2.0 FMU ships linux64 and win64 (FMI 2.0 has no
aarch64 folder name), so the aarch64 test compiles the FMU's own ``sources/`` with the same
machinery as ``tdpa build``. A test without its cross compiler or emulator skips and says which
Debian package brings it (``.ci/run`` installs them all).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from platform_cases import (
    DISCARD,
    ERROR,
    WARNING,
    Interface,
    compare,
    controller_script,
    restore_script,
    save_script,
    saved_blobs,
)
from tdpa import native_build, targets

NATIVE = native_build.NATIVE_NAME
DRIVER = Path(__file__).resolve().parent / "drivers" / "fmu_driver.c"
AARCH64 = targets.target("aarch64-linux")
WIN64 = targets.target("win64")


@pytest.fixture(scope="module")
def native(built_fmus) -> Path:
    path = built_fmus["PassivityController"].parent / f"{NATIVE}.fmu"
    if not path.exists():
        pytest.skip("no C compiler on this machine: tdpa build did not build the native controller")
    return path


def need(t: targets.Target) -> list[str]:
    """The command prefix that runs ``t``'s programs; skips (saying what to install) if there is
    no compiler or runner for ``t`` here."""
    if targets.find_compiler(t) is None:
        pytest.skip(f"no C compiler for {t.name}: install {t.compiler_package}")
    prefix, why = targets.runner(t)
    if prefix is None:
        pytest.skip(why)
    return prefix


@pytest.fixture(scope="session")
def wine_env(tmp_path_factory):
    """Environment for Wine: no display, no debug output, no Mono or Gecko installers (so it runs
    as root in CI without a desktop or a question), and a prefix: ``$WINEPREFIX`` if set, else
    a fresh one made here with ``wineboot`` (about 15 s, 0.7 GB) and removed after the session."""
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env.update(WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    own = "WINEPREFIX" not in os.environ
    if own:
        env["WINEPREFIX"] = str(tmp_path_factory.mktemp("wineprefix"))
    made = False

    def prepared() -> dict:
        nonlocal made
        if own and not made and shutil.which("wineboot"):
            proc = subprocess.run(["wineboot", "--init"], env=env, capture_output=True, text=True, timeout=600,
                                  stdin=subprocess.DEVNULL)
            assert proc.returncode == 0, f"wineboot --init failed: {proc.stderr[-2000:]}"
            made = True
        return env

    yield prepared
    if made:
        subprocess.run(["wineserver", "-k"], env=env, capture_output=True, timeout=60)
        shutil.rmtree(env["WINEPREFIX"], ignore_errors=True)


@pytest.fixture(scope="session")
def drivers(tmp_path_factory):
    """``driver(target, fmi)``: the test driver compiled for ``target`` (FMI 2 or 3), once."""
    made: dict = {}
    folder = tmp_path_factory.mktemp("drivers")

    def driver(t: targets.Target, fmi: int = 2) -> Path:
        key = (t.name, fmi)
        if key not in made:
            out = folder / f"fmu_driver{fmi}-{t.name}{t.program_suffix}"
            libraries = () if t.program_suffix == ".exe" else ("-ldl",)
            made[key] = targets.compile([DRIVER], [native_build.fmi_include_dir()], t, out, shared=False,
                                        libraries=libraries, fp_flags=(*targets.FP_FLAGS, f"-DDRIVER_FMI={fmi}"))
        return made[key]

    return driver


def run_driver(t: targets.Target, driver: Path, library: Path, script: str, env=None) -> str:
    """The driver's output for ``script`` (``env``: the wine_env fixture, for Windows programs)."""
    prefix = need(t)
    proc = subprocess.run([*prefix, str(driver), str(library.resolve())], input=script, capture_output=True,
                          text=True, timeout=600, env=env() if env is not None and t.runner[:1] == ("wine",) else None)
    assert proc.returncode == 0, f"driver exited {proc.returncode}: {proc.stdout[-2000:]}{proc.stderr[-2000:]}"
    return proc.stdout


def shipped_binary(fmu: Path, platform: str, suffix: str, dest: Path) -> Path:
    name = f"binaries/{platform}/{NATIVE}{suffix}"
    with zipfile.ZipFile(fmu) as zf:
        if name not in zf.namelist():
            pytest.skip(f"{fmu.name} has no {name} (tdpa build had no compiler for it)")
        zf.extract(name, dest)
    return dest / name


def build_from_sources(fmu: Path, t: targets.Target, dest: Path, fp_flags=targets.FP_FLAGS) -> Path:
    """Compile the FMU's own ``sources/`` (its buildDescription's files) for ``t``."""
    need(t)
    with zipfile.ZipFile(fmu) as zf:
        sources = [n for n in zf.namelist() if n.startswith("sources/")]
        zf.extractall(dest, sources)
        description = zf.read("sources/buildDescription.xml").decode()
    files = [dest / "sources" / n for n in re.findall(r'SourceFile name="([^"]+)"', description)]
    out = dest / f"{NATIVE}-{t.name}{t.library_suffix}"
    return targets.compile(files, [native_build.fmi_include_dir(), dest / "sources"], t, out, fp_flags=fp_flags)


@pytest.fixture(scope="module")
def script(native):
    return controller_script(Interface.of(native))


@pytest.fixture(scope="module")
def fmi2_binary(native, tmp_path_factory):
    """``binary(target name)``: the FMU's linux64 or win64 binary, or an aarch64 build of its
    sources (skips when this machine cannot build or run it)."""
    folder = tmp_path_factory.mktemp("fmi2_binaries")

    def binary(name: str) -> Path:
        t = targets.target(name)
        need(t)
        if t.fmi2_platform is None:
            return build_from_sources(native, t, folder / t.name)
        return shipped_binary(native, t.fmi2_platform, t.library_suffix, folder)

    return binary


def run_script(t: targets.Target, library: Path, s, drivers, wine_env) -> str:
    return run_driver(t, drivers(t, 2), library, "\n".join(s.lines) + "\n", wine_env)


def test_the_script_reaches_the_cases_that_need_care(script):
    """The fixed sequence is not only the easy path: it holds refused inputs, refused calls, a
    warning, clipping, the a_max cap, a reset, a subnormal and an overflowing sample."""
    statuses = [c.status for c in script.calls if c.line == "step"]
    assert statuses.count(DISCARD) >= 10 and statuses.count(ERROR) == 1 and statuses.count(WARNING) == 1
    assert sum(c.status == ERROR for c in script.calls if c.line in ("exit", "real")) == 2
    text = " ".join(c.where for c in script.calls)
    assert "5e-324" in text and "1e+100" in text and "nan" in text and "inf" in text
    assert len(script.calls) > 5000


@pytest.mark.parametrize("platform", ["linux64", "win64"])
def test_fmi2_binary_equals_the_core_bit_for_bit(native, script, drivers, wine_env, platform, tmp_path):
    """The shipped binary of each FMI 2.0 platform, run here (natively or under Wine): every
    status, every output's bits and every refusal's message is the core's."""
    t = targets.target(platform)
    need(t)
    library = shipped_binary(native, platform, t.library_suffix, tmp_path)
    transcript = run_driver(t, drivers(t, 2), library, "\n".join(script.lines) + "\n", wine_env)
    assert compare(script, transcript) == []


def test_aarch64_build_of_the_fmus_sources_equals_the_core_bit_for_bit(native, script, drivers, tmp_path):
    """The FMU's sources compiled for aarch64 Linux (which contracts a*b+c into FMA unless told
    not to) with the flags every target gets, run under QEMU: bit-equal to the core."""
    library = build_from_sources(native, AARCH64, tmp_path)
    transcript = run_driver(AARCH64, drivers(AARCH64, 2), library, "\n".join(script.lines) + "\n")
    assert compare(script, transcript) == []


@pytest.mark.parametrize("name", [t.name for t in targets.TARGETS])
def test_a_state_saved_on_linux_continues_on_every_platform(native, drivers, wine_env, fmi2_binary, name):
    """fmi2SerializeFMUstate gives the same bytes on every platform (a fixed little-endian
    layout), and a blob saved on x86-64 Linux, given to a fresh instance on this platform, goes on
    exactly as the core goes on from its state."""
    iface = Interface.of(native)
    saving = save_script(iface)
    host = run_script(targets.HOST, fmi2_binary(targets.HOST.name), saving, drivers, wine_env)
    assert compare(saving, host) == []
    (blob,) = saved_blobs(host)
    t = targets.target(name)
    library = fmi2_binary(name)
    own = run_script(t, library, saving, drivers, wine_env)
    assert compare(saving, own) == [] and saved_blobs(own) == [blob]
    restoring = restore_script(iface, blob)
    assert compare(restoring, run_script(t, library, restoring, drivers, wine_env)) == []


def _fused_ops(library: Path) -> int:
    objdump = shutil.which("aarch64-linux-gnu-objdump")
    if objdump is None:
        pytest.skip("no aarch64-linux-gnu-objdump (install binutils-aarch64-linux-gnu)")
    text = subprocess.run([objdump, "-d", str(library)], capture_output=True, text=True, check=True).stdout
    return len(re.findall(r"\bf(?:n?madd|n?msub)\b", text))


def test_contraction_on_aarch64_breaks_bit_equality_and_the_check_says_where(native, script, drivers, tmp_path):
    """The same sources with FMA contraction allowed (-ffp-contract=fast): the binary has fused
    multiply-adds, and the comparison with the core fails on output bits (never on a status), so
    the check above can fail and the flag is what keeps it from failing."""
    contracting = tuple("-ffp-contract=fast" if f == "-ffp-contract=off" else f for f in targets.FP_FLAGS)
    exact = build_from_sources(native, AARCH64, tmp_path / "exact")
    fused = build_from_sources(native, AARCH64, tmp_path / "fused", fp_flags=contracting)
    assert _fused_ops(exact) == 0 and _fused_ops(fused) > 0
    transcript = run_driver(AARCH64, drivers(AARCH64, 2), fused, "\n".join(script.lines) + "\n")
    problems = compare(script, transcript, limit=1000)
    assert problems, "an FMA-contracted build gave the core's bits: the check cannot tell"
    assert all(" != " in p for p in problems), problems[:3]  # value bits differ, statuses agree


def test_the_check_fails_on_a_changed_status_or_message(native, script):
    """compare() on a transcript made from the script itself passes, and fails on one changed
    status, one changed bit and one changed message."""
    lines = []
    for call in script.calls:
        lines += [f"log {st} cat x {end}" for st, end in call.logs]
        lines += [f"{call.line} {call.status}", *call.values]
    good = "\n".join(lines)
    assert compare(script, good) == []
    i = next(k for k, line in enumerate(lines) if line.startswith("r "))
    flipped = lines.copy()
    head, vr, b = flipped[i].split()
    flipped[i] = f"{head} {vr} {int(b, 16) ^ 1:016x}"
    assert compare(script, "\n".join(flipped))
    j = lines.index("step 0")
    assert compare(script, "\n".join(lines[:j] + ["step 1"] + lines[j + 1:]))
    k = next(k for k, line in enumerate(lines) if line.startswith("log 2"))
    assert compare(script, "\n".join(lines[:k] + [lines[k].replace("nan", "inf")] + lines[k + 1:]))


def _machine(data: bytes) -> str:
    if data[:4] == b"\x7fELF":
        return {62: "x86-64", 183: "aarch64"}.get(int.from_bytes(data[18:20], "little"), "?")
    if data[:2] == b"MZ":
        pe = int.from_bytes(data[0x3C:0x40], "little")
        return {0x8664: "x86-64"}.get(int.from_bytes(data[pe + 4:pe + 6], "little"), "?")
    return "?"


def test_the_fmu_ships_linux64_and_win64_and_its_sources(native):
    """binaries/linux64 is an x86-64 ELF library, binaries/win64 an x86-64 PE DLL (where MinGW-w64
    is installed), and sources/ carries the build description for the other platforms."""
    with zipfile.ZipFile(native) as zf:
        names = set(zf.namelist())
        assert _machine(zf.read(f"binaries/linux64/{NATIVE}.so")) == "x86-64"
        if targets.find_compiler(WIN64) is None:
            assert f"binaries/win64/{NATIVE}.dll" not in names
            pytest.skip(f"no MinGW-w64: install {WIN64.compiler_package}")
        assert _machine(zf.read(f"binaries/win64/{NATIVE}.dll")) == "x86-64"
        assert "sources/buildDescription.xml" in names
        assert not [n for n in names if n.startswith("binaries/") and "linux64" not in n and "win64" not in n]


def test_every_target_gets_the_same_floating_point_flags():
    for t in targets.TARGETS:
        flags = targets.target_flags(t)
        assert flags[:len(targets.FP_FLAGS)] == targets.FP_FLAGS
        assert "-ffp-contract=off" in flags and "-ffast-math" not in flags
        assert not [f for f in flags if f.startswith("-O") and f != "-O2"]


def test_build_says_in_one_line_which_platforms_it_skipped(tmp_path, monkeypatch):
    """Without the cross compilers, tdpa build ships linux64 only and says so in one line naming
    win64 and the package that brings its compiler."""
    real = targets.find_compiler
    monkeypatch.setattr(targets, "find_compiler", lambda t=targets.HOST: real(t) if t.host else None)
    if real(targets.HOST) is None:
        pytest.skip("no C compiler on this machine")
    lines: list[str] = []
    fmu = native_build.build_native(tmp_path, say=lines.append)
    assert lines == [f"  {NATIVE}: skipped win64 (win64: no x86_64-w64-mingw32-gcc (install "
                     "gcc-mingw-w64-x86-64)); the other platforms are built"]
    with zipfile.ZipFile(fmu) as zf:
        assert [n for n in zf.namelist() if n.startswith("binaries/")] == [f"binaries/linux64/{NATIVE}.so"]


def test_a_missing_compiler_or_emulator_is_named(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert targets.find_compiler(AARCH64) is None
    assert targets.runner(AARCH64) == (None, "no qemu-aarch64 to run aarch64-linux programs (install qemu-user)")
    with pytest.raises(targets.CompileError, match="install gcc-aarch64-linux-gnu"):
        targets.compile([DRIVER], [], AARCH64, "/nonexistent/out")

