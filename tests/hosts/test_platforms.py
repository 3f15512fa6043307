"""The native controller's, plant's and two-port controller's binaries for every platform, run on
this machine and held equal to the Python cores bit for bit.

``tests/hosts/drivers/fmu_driver.c`` is compiled for each target (:mod:`tdpa.build.targets`), for
FMI 2.0 or 3.0, and loads that target's binary of the FMU: x86-64 Linux natively, x86-64 Windows
under Wine, aarch64 Linux under QEMU user mode. It runs a fixed call sequence (the controller's:
``tests/hosts/platform_cases.py``, the reference case, extreme and refused inputs, refused calls;
the plant's: ``tests/hosts/plant_platform_cases.py``; the two-port's:
``tests/hosts/twoport_platform_cases.py``) and prints every status and every output's IEEE bits;
each line must be the one the core gives. The FMI 3.0 FMUs ship all three platforms; the FMI 2.0
FMUs ship linux64 and win64 (FMI 2.0 has no aarch64 folder name), so their aarch64 tests compile
the FMU's own ``sources/`` with the same machinery as ``tdpa build``. A test without its cross
compiler or emulator skips and says which Debian package brings it (``.ci/run`` installs them
all).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from plant_platform_cases import plant_script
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
from tdpa.build import native as native_build
from tdpa.build import native_facts, native_fmi3, targets
from tdpa.teleop_native import TWOPORT_NATIVE_NAME
from twoport_platform_cases import twoport_script

NATIVE = native_build.NATIVE_NAME
NAMES = {2: NATIVE, 3: native_build.NATIVE_FMI3_NAME}
PLANT_NAMES = {2: native_facts.PLANT_NATIVE_NAME, 3: native_facts.PLANT_NATIVE_FMI3_NAME}
DRIVER = Path(__file__).resolve().parent / "drivers" / "fmu_driver.c"
AARCH64 = targets.target("aarch64-linux")
WIN64 = targets.target("win64")
CASES = [(fmi, t.name) for fmi in (2, 3) for t in targets.TARGETS]
CASE_IDS = [f"fmi{fmi}-{name}" for fmi, name in CASES]


def native_pair(built_fmus, names: dict, what: str) -> dict:
    """``{2: path, 3: path}`` of the native FMUs ``names`` in the session's build; skips when
    ``tdpa build`` had no C compiler for ``what``."""
    folder = built_fmus["PassivityController"].parent
    paths = {fmi: folder / f"{name}.fmu" for fmi, name in names.items()}
    if not all(p.exists() for p in paths.values()):
        pytest.skip(f"no C compiler on this machine: tdpa build did not build the native {what}")
    return paths


@pytest.fixture(scope="module")
def fmus(built_fmus) -> dict:
    """``{2: PassivityControllerNative.fmu, 3: PassivityControllerFMI3.fmu}`` of the session's build."""
    return native_pair(built_fmus, NAMES, "controllers")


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
    a fresh one made here with ``wineboot`` (about 4 s, 0.7 GB) and removed after the session.
    The fresh prefix gets a persistent wineserver for the session: without one, the server
    exits a few seconds after each program and the next program waits about 2 s for a new one."""
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env.update(WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    own = "WINEPREFIX" not in os.environ
    if own:
        env["WINEPREFIX"] = str(tmp_path_factory.mktemp("wineprefix"))
    server = None
    made = False

    def prepared() -> dict:
        nonlocal server, made
        if own and not made and shutil.which("wineboot"):
            if server is None:
                server = subprocess.Popen(["wineserver", "--foreground", "--persistent"], env=env,
                                          stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL)
            # to a file, not a pipe: the services wineboot starts live on with the server and keep
            # a pipe open, so reading one to its end would never return
            log = Path(env["WINEPREFIX"]) / "wineboot.log"
            with open(log, "w") as out:
                proc = subprocess.run(["wineboot", "--init"], env=env, stdout=out, stderr=out, timeout=600,
                                      stdin=subprocess.DEVNULL)
            assert proc.returncode == 0, f"wineboot --init failed: {log.read_text()[-2000:]}"
            made = True
        return env

    yield prepared
    if server is not None:
        subprocess.run(["wineserver", "-k"], env=env, capture_output=True, timeout=60)
        server.wait(timeout=60)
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
    """The FMU's binary for ``platform``, unpacked into ``dest`` (the caller has checked that
    this machine has its compiler, so tdpa build must have shipped it)."""
    name = f"binaries/{platform}/{fmu.stem}{suffix}"
    with zipfile.ZipFile(fmu) as zf:
        assert name in zf.namelist(), f"{fmu.name} has no {name} although its compiler is installed"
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
    out = dest / f"{fmu.stem}-{t.name}{t.library_suffix}"
    return targets.compile(files, [native_build.fmi_include_dir(), dest / "sources"], t, out, fp_flags=fp_flags)


@pytest.fixture(scope="module")
def scripts(fmus) -> dict:
    """The fixed call sequence and the core's expectations, for each FMU."""
    return {fmi: controller_script(Interface.of(path)) for fmi, path in fmus.items()}


def binaries_of(fmus: dict, folder: Path):
    """``get(fmi, target name)``: the binary the FMU ``fmus[fmi]`` ships for that platform, or for
    FMI 2.0 on aarch64 a build of its sources (skips when this machine cannot build or run it)."""
    def get(fmi: int, name: str) -> Path:
        t = targets.target(name)
        need(t)
        dest = folder / f"fmi{fmi}"
        if fmi == 2 and t.fmi2_platform is None:
            return build_from_sources(fmus[2], t, dest / t.name)
        return shipped_binary(fmus[fmi], t.fmi2_platform if fmi == 2 else t.name, t.library_suffix, dest)

    return get


@pytest.fixture(scope="module")
def binary(fmus, tmp_path_factory):
    """The controller's binaries (:func:`binaries_of`)."""
    return binaries_of(fmus, tmp_path_factory.mktemp("binaries"))


def run_script(fmi: int, t: targets.Target, library: Path, s, drivers, wine_env) -> str:
    return run_driver(t, drivers(t, fmi), library, "\n".join(s.lines) + "\n", wine_env)


@pytest.mark.parametrize("fmi", [2, 3])
def test_the_script_reaches_the_cases_that_need_care(scripts, fmi):
    """The fixed sequence is not only the easy path: it holds refused inputs, refused calls, a
    warning, clipping, the a_max cap, a reset, a subnormal and an overflowing sample."""
    script = scripts[fmi]
    statuses = [c.status for c in script.calls if c.line == "step"]
    assert statuses.count(DISCARD) >= 10 and statuses.count(WARNING) == 1
    assert statuses.count(ERROR) == (1 if fmi == 2 else 2)  # the wrong time; FMI 3 also half a fixed step
    assert sum(c.status == ERROR for c in script.calls if c.line in ("exit", "real")) == 2
    text = " ".join(c.where for c in script.calls)
    assert "5e-324" in text and "1e+100" in text and "nan" in text and "inf" in text
    assert len(script.calls) > 5000


@pytest.mark.parametrize("fmi, name", CASES, ids=CASE_IDS)
def test_binary_equals_the_core_bit_for_bit(scripts, binary, drivers, wine_env, fmi, name):
    """Each platform's binary, run here (natively, under Wine or under QEMU): every status, every
    output's bits and every refusal's message is the core's. FMI 2.0 on aarch64 is the FMU's
    sources compiled for it (aarch64 compilers contract a*b+c into FMA unless told not to)."""
    s = scripts[fmi]
    assert compare(s, run_script(fmi, targets.target(name), binary(fmi, name), s, drivers, wine_env)) == []


@pytest.fixture(scope="module")
def host_blobs(fmus, binary, drivers, wine_env) -> dict:
    """``{fmi: serialised FMU state}`` saved on x86-64 Linux after half the reference case."""
    blobs = {}
    for fmi, fmu in fmus.items():
        saving = save_script(Interface.of(fmu))
        transcript = run_script(fmi, targets.HOST, binary(fmi, targets.HOST.name), saving, drivers, wine_env)
        assert compare(saving, transcript) == []
        (blobs[fmi],) = saved_blobs(transcript)
    return blobs


@pytest.mark.parametrize("fmi, name", CASES, ids=CASE_IDS)
def test_a_state_saved_on_linux_continues_on_every_platform(fmus, host_blobs, binary, drivers, wine_env, fmi,
                                                            name):
    """The serialised FMU state is the same bytes on every platform (a fixed little-endian
    layout), and a blob saved on x86-64 Linux, given to a fresh instance on this platform, goes on
    exactly as the core goes on from its state."""
    iface = Interface.of(fmus[fmi])
    both = save_script(iface)
    restoring = restore_script(iface, host_blobs[fmi])
    both.lines += restoring.lines
    both.calls += restoring.calls
    transcript = run_script(fmi, targets.target(name), binary(fmi, name), both, drivers, wine_env)
    assert compare(both, transcript) == []
    assert saved_blobs(transcript) == [host_blobs[fmi]]


# --- the native plant: the same driver, its own script ------------------------------------------

@pytest.fixture(scope="module")
def plant_fmus(built_fmus) -> dict:
    """``{2: ExcaliburWallNative.fmu, 3: ExcaliburWallFMI3.fmu}`` of the session's build."""
    return native_pair(built_fmus, PLANT_NAMES, "plants")


@pytest.fixture(scope="module")
def plant_scripts(plant_fmus) -> dict:
    return {fmi: plant_script(Interface.of(path)) for fmi, path in plant_fmus.items()}


@pytest.fixture(scope="module")
def plant_binary(plant_fmus, tmp_path_factory):
    return binaries_of(plant_fmus, tmp_path_factory.mktemp("plant_binaries"))


def test_the_plant_script_reaches_the_cases_that_need_care(plant_scripts):
    """Not only the easy path: refused commands and steps, the warning of each instance, a
    refused parameter at exit and in step mode, a wrong-time step, subnormal and huge commands;
    contact and saturation in every run."""
    for script in plant_scripts.values():
        statuses = [c.status for c in script.calls if c.line == "step"]
        assert statuses.count(DISCARD) >= 15 and statuses.count(WARNING) == 2 and statuses.count(ERROR) == 1
        assert sum(c.status == ERROR for c in script.calls if c.line in ("exit", "real")) == 2
        text = " ".join(c.where for c in script.calls)
        assert "5e-324" in text and "1e+300" in text and "nan" in text and "inf" in text and "h=0.09" in text
        assert len(script.calls) > 3000


@pytest.mark.parametrize("fmi, name", CASES, ids=CASE_IDS)
def test_plant_binary_equals_the_core_bit_for_bit(plant_scripts, plant_binary, drivers, wine_env, fmi, name):
    """The native plant's binary for each platform, run here through the same driver: every
    status, output bit and refusal message is the Python core's."""
    s = plant_scripts[fmi]
    assert compare(s, run_script(fmi, targets.target(name), plant_binary(fmi, name), s, drivers, wine_env)) == []


# --- the native two-port controller (FMI 2.0): the same driver, its own script ----------------

@pytest.fixture(scope="module")
def twoport(teleop_fmus, tmp_path_factory) -> tuple:
    """``(fmu, script, binaries)`` of TwoPortControllerNative.fmu from the session's teleoperator build."""
    path = teleop_fmus / f"{TWOPORT_NATIVE_NAME}.fmu"
    if not path.exists():
        pytest.skip("no C compiler on this machine: tdpa build did not build the native two-port controller")
    return path, twoport_script(Interface.of(path)), binaries_of({2: path}, tmp_path_factory.mktemp("twoport_binaries"))


@pytest.mark.parametrize("name", [t.name for t in targets.TARGETS])
def test_twoport_binary_equals_the_core_bit_for_bit(twoport, drivers, wine_env, name):
    """Both sides, with and without limits, edge and refused inputs, refused calls: every status,
    output bit and message of each platform's binary (aarch64: its sources) is the core's."""
    _, script, binary = twoport
    statuses = [c.status for c in script.calls if c.line == "step"]
    assert statuses.count(DISCARD) >= 20 and statuses.count(ERROR) == 1 and len(script.calls) > 10000
    assert compare(script, run_script(2, targets.target(name), binary(2, name), script, drivers, wine_env)) == []


def _fused_ops(library: Path) -> int:
    objdump = shutil.which("aarch64-linux-gnu-objdump")
    if objdump is None:
        pytest.skip("no aarch64-linux-gnu-objdump (install binutils-aarch64-linux-gnu)")
    text = subprocess.run([objdump, "-d", str(library)], capture_output=True, text=True, check=True).stdout
    return len(re.findall(r"\bf(?:n?madd|n?msub)\b", text))


@pytest.mark.parametrize("fmi", [2, 3])
def test_contraction_on_aarch64_breaks_bit_equality_and_the_check_says_where(fmus, scripts, drivers, fmi,
                                                                             tmp_path):
    """The FMU's sources with FMA contraction allowed (-ffp-contract=fast): the aarch64 binary
    has fused multiply-adds, and the comparison with the core fails on output bits (never on a
    status), so the check above can fail and the flag is what keeps it from failing."""
    contracting = tuple("-ffp-contract=fast" if f == "-ffp-contract=off" else f for f in targets.FP_FLAGS)
    exact = build_from_sources(fmus[fmi], AARCH64, tmp_path / "exact")
    fused = build_from_sources(fmus[fmi], AARCH64, tmp_path / "fused", fp_flags=contracting)
    assert _fused_ops(exact) == 0 and _fused_ops(fused) > 0
    transcript = run_driver(AARCH64, drivers(AARCH64, fmi), fused, "\n".join(scripts[fmi].lines) + "\n")
    problems = compare(scripts[fmi], transcript, limit=1000)
    assert problems, "an FMA-contracted build gave the core's bits: the check cannot tell"
    assert all(" != " in p for p in problems), problems[:3]  # value bits differ, statuses agree


def test_the_check_fails_on_a_changed_status_or_message(scripts):
    """compare() on a transcript made from the script itself passes, and fails on one changed
    status, one changed bit and one changed message."""
    script = scripts[2]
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


def test_the_fmus_ship_their_platforms_and_their_sources(fmus):
    """FMI 2.0: binaries/linux64 an x86-64 ELF library, binaries/win64 an x86-64 PE DLL; FMI 3.0:
    x86_64-linux, x86_64-windows and aarch64-linux (each where its compiler is installed); both
    carry sources/ with the build description for the other platforms."""
    for fmi, fmu in fmus.items():
        with zipfile.ZipFile(fmu) as zf:
            names = set(zf.namelist())
            assert "sources/buildDescription.xml" in names
            platforms = native_build.FMI2_TARGETS if fmi == 2 else native_fmi3.FMI3_TARGETS
            want = set()
            for t in platforms:
                name = f"binaries/{t.fmi2_platform if fmi == 2 else t.name}/{fmu.stem}{t.library_suffix}"
                if targets.find_compiler(t) is None:
                    assert name not in names
                    continue
                want.add(name)
                assert _machine(zf.read(name)) == ("aarch64" if t is AARCH64 else "x86-64"), name
            assert {n for n in names if n.startswith("binaries/")} == want
    if len(want) < len(native_fmi3.FMI3_TARGETS):
        missing = targets.split_available(native_fmi3.FMI3_TARGETS)[1]
        pytest.skip("no compiler for " + ", ".join(f"{t.name} (install {t.compiler_package})" for t in missing))


def test_every_target_gets_the_same_floating_point_flags():
    for t in targets.TARGETS:
        flags = targets.target_flags(t)
        assert flags[:len(targets.FP_FLAGS)] == targets.FP_FLAGS
        assert "-ffp-contract=off" in flags and "-ffast-math" not in flags
        assert not [f for f in flags if f.startswith("-O") and f != "-O2"]


def test_build_says_in_one_line_which_platforms_it_skipped(tmp_path, monkeypatch):
    """Without the cross compilers, tdpa build ships the host's platform only and says so in one
    line for both native controllers, naming each platform and the package of its compiler."""
    real = targets.find_compiler
    if real(targets.HOST) is None:
        pytest.skip("no C compiler on this machine")
    monkeypatch.setattr(targets, "find_compiler", lambda t=targets.HOST: real(t) if t.host else None)
    lines: list[str] = []
    paths = native_fmi3.build_native_controllers(tmp_path, say=lines.append)
    assert lines == [f"  {NATIVE} and {NAMES[3]}: skipped win64/x86_64-windows, aarch64-linux "
                     "(win64/x86_64-windows: no x86_64-w64-mingw32-gcc (install gcc-mingw-w64-x86-64); "
                     "aarch64-linux: no aarch64-linux-gnu-gcc (install gcc-aarch64-linux-gnu)); "
                     "the other platforms are built"]
    shipped = []
    for fmu in paths:
        with zipfile.ZipFile(fmu) as zf:
            shipped += [n for n in zf.namelist() if n.startswith("binaries/")]
    assert shipped == [f"binaries/linux64/{NATIVE}.so", f"binaries/x86_64-linux/{NAMES[3]}.so"]


def test_a_missing_compiler_or_emulator_is_named(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert targets.find_compiler(AARCH64) is None
    assert targets.runner(AARCH64) == (None, "no qemu-aarch64 to run aarch64-linux programs (install qemu-user)")
    with pytest.raises(targets.CompileError, match="install gcc-aarch64-linux-gnu"):
        targets.compile([DRIVER], [], AARCH64, "/nonexistent/out")

