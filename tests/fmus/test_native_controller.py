"""The native C PassivityController FMU: the same interface as the pythonfmu controller, the
declared parameter ranges as the core's boundaries from both sides, the same doubles as the Python
core (every switch combination, extreme inputs, variable steps), the refusals of the controller's
state blob, no allocation in fmi2DoStep and no mutable global state, and that it loads and runs
without Python (fmuCheck, fmusim, a recompiled source FMU, the closed loop, the CLI). Its FMI
behaviour as every controller must have it is the conformance kit's (tests/fmus/test_kit.py)."""
from __future__ import annotations

import csv
import ctypes
import dataclasses
import math
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Discard, fmi2Error, fmi2OK, fmi2Warning
from fmpy.validation import validate_fmu
from tdpa.build import common as files
from tdpa.build import native as native_build
from tdpa.build import native_facts
from tdpa.build.model_structure import SMALLEST_POSITIVE
from tdpa.fmu_src import tdpa_passivity_core as core

NATIVE = "PassivityControllerNative"
PYTHON = "PassivityController"
TESTS = Path(__file__).resolve().parents[1]
REALS = ("f_out", "E_obs", "alpha", "f_pc", "E_pc", "E_undelivered")
OUTPUTS = tuple(f.name for f in dataclasses.fields(core.PassivityOutputs))
CLEAN_ENV = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp")}
DT = 1e-3


@pytest.fixture(scope="module")
def native(built_fmus) -> Path:
    """The native FMU that build_fmus (the session's build, tests/conftest.py) built alongside."""
    path = built_fmus[PYTHON].parent / f"{NATIVE}.fmu"
    if not path.exists():
        pytest.skip("no C compiler on this machine: tdpa build did not build the native controller")
    return path


def host_tool(env_var: str, name: str) -> str:
    """The C FMI host from ``$env_var`` or PATH; skips the test when it is absent."""
    path = os.environ.get(env_var) or shutil.which(name)
    if not path or not os.access(path, os.X_OK):
        pytest.skip(f"{name} not found (set {env_var} or put it on PATH, e.g. ../shared/tools/fmi-hosts/bin)")
    return path


# --- driving the FMU and the core side by side -----------------------------------------------

class Driver:
    """An FmuInstance (tests/conftest.py) plus raw calls that return the status."""

    def __init__(self, inst):
        self.inst = inst
        self.fmu = inst.fmu
        v = inst.variables
        self.in_vr = [v[n].valueReference for n in ("v", "f_ve", "f_hc", "f_reset_noise")]
        self.real_vr = [v[n].valueReference for n in REALS]
        self.int_vr = [v["reset_count"].valueReference]
        self.bool_vr = [v["reset_active"].valueReference]

    def raw(self, name, *args) -> int:
        return self.fmu._functions[name](self.fmu.component, *args)

    def step(self, t, h) -> int:
        return self.raw("fmi2DoStep", t, h, 1)

    def set_inputs(self, v, f_ve, f_hc, noise):
        self.fmu.setReal(self.in_vr, [v, f_ve, f_hc, noise])

    def outputs(self) -> dict:
        out = dict(zip(REALS, self.fmu.getReal(self.real_vr), strict=False))
        out["reset_count"] = self.fmu.getInteger(self.int_vr)[0]
        out["reset_active"] = bool(self.fmu.getBoolean(self.bool_vr)[0])
        return {n: out[n] for n in OUTPUTS}

    def last_message(self) -> str:
        return self.inst.messages[-1][2] if self.inst.messages else ""


def open_native(open_fmu, path, parameters=None, start_time=0.0, name="native", logging_on=True) -> Driver:
    inst = open_fmu(path, name, logging_on)
    assert inst.initialize(parameters or {}, start_time=start_time) == fmi2OK, inst.messages
    return Driver(inst)


def random_inputs(seed: int, n: int = 400, *, noise: float = 0.0, extremes: bool = False) -> list[tuple]:
    """(v, f_ve, f_hc, f_reset_noise) samples: quiet and contact blocks, v = 0 now and then,
    forces beyond any f_max; with ``extremes`` also subnormal, tiny, huge, NaN, inf and
    beyond-limit values, and samples whose results overflow."""
    rng = np.random.default_rng(seed)
    seq = []
    quiet = bool(rng.integers(2))
    while len(seq) < n:
        for _ in range(int(rng.integers(3, 30))):
            v = 0.0 if rng.random() < 0.08 else float(rng.normal(0.0, 0.2))
            f_ve = float(rng.uniform(-0.15, 0.15)) if quiet else float(rng.normal(0.0, 120.0))
            f_hc = -math.copysign(float(rng.uniform(0.0, 1.5)), v) if (v != 0.0 and rng.random() < 0.7) else 0.0
            seq.append((v, f_ve, f_hc, float(rng.normal(0.0, noise)) if noise else 0.0))
        quiet = not quiet
    seq = seq[:n]
    if extremes:
        specials = [
            (5e-324, 1.0, 0.0, 0.0), (-1e-310, -50.0, 0.0, 0.0), (1e-170, 3.0, -1.0, 0.0),  # subnormal, tiny
            (1e99, 1e99, 1e99, 0.0), (-1e100, 1e100, -1e100, 1e100),  # huge but allowed
            (1e100, 1e100, 1e100, 0.0),  # allowed inputs whose results overflow
            (float("nan"), 0.0, 0.0, 0.0), (0.1, float("inf"), 0.0, 0.0), (0.1, 0.0, -float("inf"), 0.0),
            (0.1, 0.0, 0.0, float("nan")), (2e100, 0.0, 0.0, 0.0), (0.1, -1.0000000000000002e100, 0.0, 0.0),
            (1.0, 1e-320, -1e-320, 5e-324),
        ]
        for s in specials + specials:
            seq.insert(int(rng.integers(0, len(seq))), s)
    return seq


def run_both(drv: Driver, parameters: dict, seq, *, t0: float = 0.0, dt: float = DT, state=None):
    """Step the FMU and the core through ``seq`` (time from an integer counter); every output is
    compared with ``==``; a sample the core refuses must be discarded by the FMU with the same
    message and no change. Returns (core state, refused samples, outputs per accepted sample)."""
    p = core.PassivityParams(**parameters).validate()
    state = core.initial_state() if state is None else state
    k, refused, outs = 0, 0, []
    before = drv.outputs()
    for n, (v, f_ve, f_hc, noise) in enumerate(seq):
        t = t0 + k * dt
        drv.set_inputs(v, f_ve, f_hc, noise)
        status = drv.step(t, dt)
        try:
            state, o = core.passivity_step(p, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=dt, f_reset_noise=noise)
        except core.PassivityInputError as err:
            assert status == fmi2Discard, (n, seq[n], status)
            assert drv.last_message() == f"{NATIVE} step at t = {t!r} s refused: {err}"
            assert drv.outputs() == before, n
            refused += 1
            continue
        assert status == fmi2OK, (n, seq[n], drv.inst.messages[-3:])
        expected = dataclasses.asdict(o)
        got = drv.outputs()
        assert got == expected, f"sample {n} {seq[n]}: FMU {got} != core {expected}"
        before = got
        outs.append(got)
        k += 1
    return state, refused, outs


# every combination of the switches; the real parameters vary with the index so that clipping at
# f_max, the a_max cap, v_min and the reset-noise input all occur in many of them
CONFIGS = []
for i in range(64):
    bits = [(i >> b) & 1 for b in range(6)]
    CONFIGS.append({
        "pc_enabled": bool(bits[0]), "reset_enabled": bool(bits[1]), "pairing": bits[2], "reset_mode": bits[3],
        "reset_signal": bits[4], "reset_order": bits[5],
        "f_max": (200.0, 40.0, 90.0)[i % 3], "a_max": (core.A_MAX_NO_CAP, 400.0)[(i // 3) % 2],
        "v_min": (0.0, 0.02)[(i // 5) % 2], "eps": (0.2, 0.5)[(i // 7) % 2], "tau": (0.01, 0.004)[(i // 2) % 2],
    })


def _id(c):
    return ("pc{pc_enabled:d}-reset{reset_enabled:d}-pair{pairing}-mode{reset_mode}"
            "-sig{reset_signal}-ord{reset_order}").format(**c)


# --- interface -------------------------------------------------------------------------------

def test_interface_is_the_pythonfmu_controllers(native, built_fmus):
    nat, py = (read_model_description(str(p)) for p in (native, built_fmus[PYTHON]))
    assert len(nat.modelVariables) == len(py.modelVariables) == 23
    for a, b in zip(nat.modelVariables, py.modelVariables, strict=False):
        assert (a.name, a.valueReference, a.causality, a.variability, a.type, a.unit, a.description, a.initial) == \
               (b.name, b.valueReference, b.causality, b.variability, b.type, b.unit, b.description, b.initial)
        conv = {"Real": float, "Integer": int, "Boolean": lambda s: s in ("true", "1")}[a.type]
        assert conv(a.start) == conv(b.start), a.name
    assert nat.coSimulation.modelIdentifier == NATIVE != py.coSimulation.modelIdentifier
    assert nat.guid != py.guid
    assert not nat.coSimulation.needsExecutionTool
    assert nat.coSimulation.canGetAndSetFMUstate and nat.coSimulation.canSerializeFMUstate
    assert float(nat.defaultExperiment.stepSize) == 0.001
    assert {u.name for u in nat.unitDefinitions} == {u.name for u in py.unitDefinitions}
    assert [u.index for u in nat.outputs] == [u.index for u in py.outputs]


def test_start_values_are_what_the_instance_reports(native, open_fmu):
    inst = open_fmu(native)
    md = inst.md
    for v in md.modelVariables:
        got = inst.get([v.name])[v.name]
        want = {"Real": float, "Integer": int, "Boolean": lambda s: s == "true"}[v.type](v.start)
        assert got == want, v.name
    assert {v.name: v for v in md.modelVariables}["a_max"].start == repr(core.A_MAX_NO_CAP)


BOUNDS = [  # (parameter, lowest valid value, a value just below it); f_max > 0 declares the smallest
    # positive normal double (a subnormal min breaks C++ parsers), the core refuses 0
    ("eps", 0.0, -5e-324), ("tau", 0.0, -5e-324), ("f_max", SMALLEST_POSITIVE, 0.0), ("v_min", 0.0, -5e-324),
    ("a_max", 0.0, -5e-324), ("pairing", 0, -1), ("reset_mode", 0, -1), ("reset_signal", 0, -1),
    ("reset_order", 0, -1),
]


@pytest.mark.parametrize("name,lowest,below", BOUNDS, ids=[b[0] for b in BOUNDS])
def test_parameter_min_is_the_cores_boundary_from_both_sides(native, open_fmu, name, lowest, below):
    md = read_model_description(str(native))
    var = {v.name: v for v in md.modelVariables}[name]
    assert type(lowest)(var.min) == lowest
    core.PassivityParams(**{name: lowest}).validate()
    with pytest.raises(core.PassivityParameterError) as err:
        core.PassivityParams(**{name: below}).validate()
    inst = open_fmu(native)
    assert inst.initialize({name: below}) == fmi2Error
    assert inst.error_messages()[-1] == f"{NATIVE} refused its parameters: {err.value}"
    inst.set({name: lowest})  # still in initialization mode: fix it and go on
    assert inst.call(inst.fmu.exitInitializationMode) == fmi2OK


@pytest.mark.parametrize("name,highest,above", [("pairing", 1, 2), ("reset_mode", 1, 2), ("reset_signal", 1, 2),
                                                ("reset_order", 1, 7)])
def test_integer_parameter_max_from_both_sides(native, open_fmu, name, highest, above):
    var = {v.name: v for v in read_model_description(str(native)).modelVariables}[name]
    assert int(var.max) == highest
    core.PassivityParams(**{name: highest}).validate()
    with pytest.raises(core.PassivityParameterError) as err:
        core.PassivityParams(**{name: above}).validate()
    inst = open_fmu(native)
    assert inst.initialize({name: above}) == fmi2Error
    assert inst.error_messages()[-1] == f"{NATIVE} refused its parameters: {err.value}"


def test_fmpy_validation_is_clean(native):
    assert validate_fmu(str(native)) == []


# --- bit-for-bit equality with the core ------------------------------------------------------

@pytest.mark.parametrize("config", CONFIGS, ids=[_id(c) for c in CONFIGS])
def test_outputs_equal_the_core_bit_for_bit(native, open_fmu, config):
    i = CONFIGS.index(config)
    seq = random_inputs(seed=900 + i, noise=(0.0, 0.05)[i % 2])
    drv = open_native(open_fmu, native, config)
    assert drv.outputs() == dataclasses.asdict(core.initial_outputs(core.initial_state()))
    _, refused, outs = run_both(drv, config, seq)
    assert refused == 0 and len(outs) == len(seq)
    if config["reset_enabled"]:
        assert outs[-1]["reset_count"] > 0  # the reset rule did fire
    if config["pc_enabled"]:
        assert any(o["alpha"] > 0 for o in outs)


@pytest.mark.parametrize("index", [0, 13, 27, 42, 63])
def test_extreme_inputs_equal_the_core_or_are_discarded_like_it(native, open_fmu, index):
    config = CONFIGS[index]
    seq = random_inputs(seed=50 + index, n=300, extremes=True, noise=0.01)
    drv = open_native(open_fmu, native, config)
    _, refused, outs = run_both(drv, config, seq)
    assert refused == 2 * 6  # NaN, inf, -inf, NaN noise, 2e100, -1.0000000000000002e100: twice each
    assert len(outs) == len(seq) - refused


def test_a_sample_whose_result_would_overflow_is_discarded_like_the_core(native, open_fmu):
    """Inputs within the limit but a step size so long that v f2 dT overflows."""
    drv = open_native(open_fmu, native, {})
    state, _, _ = run_both(drv, {}, random_inputs(seed=5, n=20))
    drv.set_inputs(1e100, 1e100, 0.0, 0.0)
    before = drv.outputs()
    with pytest.raises(core.PassivityInputError) as err:
        core.passivity_step(core.PassivityParams(), state, v=1e100, f_ve=1e100, dt=1e300)
    assert drv.step(20 * DT, 1e300) == fmi2Discard
    assert drv.last_message() == f"{NATIVE} step at t = {20 * DT!r} s refused: {err.value}"
    assert "result E_obs = inf would result from these inputs" in drv.last_message()
    assert drv.outputs() == before
    for h in (0.0, -DT, float("nan"), float("inf")):  # a step size the core refuses
        with pytest.raises(core.PassivityInputError) as err:
            core.passivity_step(core.PassivityParams(), state, v=1e100, f_ve=1e100, dt=h)
        assert drv.step(20 * DT, h) == fmi2Discard
        assert drv.last_message() == f"{NATIVE} step at t = {20 * DT!r} s refused: {err.value}"
    run_both(drv, {}, random_inputs(seed=6, n=20), t0=20 * DT, state=state)  # time did not move either


@pytest.mark.parametrize("a_max", [core.A_MAX_NO_CAP, 150.0])
def test_the_cases_that_need_care_occur(native, open_fmu, a_max):
    """The reference case (tdpa.build.fmus): the PC force clipped at f_max with the shortfall owed, a stop
    with v = 0 and a debt, the reset; with a_max the cap; then v so small that dT v^2 underflows."""
    from tdpa.build.reference_results import controller_reference_case

    case = controller_reference_case()
    config = {**case["parameters"], "a_max": a_max}
    seq = [(v, f_ve, f_hc, 0.0) for v, f_ve, f_hc in zip(case["v"], case["f_ve"], case["f_hc"], strict=False)]
    assert seq[58][0] == 0.0  # stopped with a debt: insert a v so small that dT v^2 underflows
    seq[58:58] = [(1e-170, seq[58][1], 0.0, 0.0), (-5e-324, seq[58][1], 0.0, 0.0)]
    drv = open_native(open_fmu, native, config)
    _, _, outs = run_both(drv, config, seq)
    f_max = config["f_max"]
    assert any(abs(o["f_out"]) == f_max for o in outs)  # clipped
    assert any(o["alpha"] > 0 and o["E_undelivered"] > p["E_undelivered"] for p, o in zip(outs, outs[1:], strict=False))
    assert any(v == 0.0 and o["E_obs"] < 0 for (v, *_), o in zip(seq, outs, strict=False))  # v = 0 with a debt
    assert outs[-1]["reset_count"] >= 1
    assert outs[58]["alpha"] == outs[59]["alpha"] == a_max  # den underflows to 0: a = a_max
    if a_max != core.A_MAX_NO_CAP:
        assert sum(o["alpha"] == a_max for o in outs) > 3  # capped


def test_variable_step_warns_once_and_follows_the_step(native, open_fmu):
    config = {"reset_enabled": True}
    drv = open_native(open_fmu, native, config)
    p = core.PassivityParams(**config).validate()
    state = core.initial_state()
    rng = np.random.default_rng(3)
    t, statuses = 0.0, []
    for v, f_ve, f_hc, noise in random_inputs(seed=4, n=200):
        h = float(rng.uniform(0.5e-3, 4e-3))
        drv.set_inputs(v, f_ve, f_hc, noise)
        statuses.append(drv.step(t, h))
        state, o = core.passivity_step(p, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=h, f_reset_noise=noise)
        assert drv.outputs() == dataclasses.asdict(o)
        t += h
    assert statuses[0] == fmi2Warning and set(statuses[1:]) == {fmi2OK}
    warnings = [m for s, c, m in drv.inst.messages if s == fmi2Warning]
    assert len(warnings) == 1 and "is not the 1 ms" in warnings[0]
    assert drv.inst.messages[0][1] == "logStatusWarning"


# --- FMU state, instances -----------------------------------------------------------------------

# The state round trip, reset, two instances, refusals, call order, the communication time and
# logging with logging off of every controller FMU are the conformance kit's
# (tests/fmus/test_kit.py); the native glue's own answers to each illegal call, its time check and
# its log categories are tested on a second model (tests/fmus/test_native_glue.py). Here: what
# the controller's blob layout claims, and the two controllers in one process.

def _fnv1a(data: bytes) -> int:
    h = 14695981039346656037
    for x in data:
        h = ((h ^ x) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def _resealed(blob: bytes) -> bytes:
    """``blob`` with a correct checksum (to reach the checks behind it)."""
    return blob[:-8] + _fnv1a(blob[:-8]).to_bytes(8, "little")


def _patched(blob: bytes, offset: int, data: bytes) -> bytes:
    return _resealed(blob[:offset] + data + blob[offset + len(data):])


def _bad_blobs(blob: bytes, foreign: bytes) -> dict[str, tuple[bytes, str]]:
    flipped = bytearray(blob)
    flipped[100] ^= 0x10
    return {
        "foreign": (foreign, "wrong magic bytes"),
        "empty": (b"", "too short"),
        "truncated": (blob[:-1], "truncated"),
        "header only": (blob[:20], "truncated"),
        "padded": (blob + b"\0", "truncated or padded"),
        "corrupt": (bytes(flipped), "checksum"),
        "version": (_patched(blob, 8, (2).to_bytes(4, "little")), "layout version"),
        "guid": (_patched(blob, 17, b"0"), "another GUID"),
        "mode": (_patched(blob, 56, (3).to_bytes(4, "little")), "FMI mode"),
        "nan time": (_patched(blob, 60, b"\x00" * 6 + b"\xf8\x7f"), "non-finite"),
        # the accepted parameters: after header 56, mode 4, time 8, inputs 32, the set parameters 64;
        # pairing after pc_enabled 4, reset_enabled 4, eps 8, tau 8
        "bad pairing": (_patched(blob, 56 + 4 + 8 + 32 + 64 + 24, (5).to_bytes(4, "little")),
                        "parameters the FMU would not have accepted"),
    }


def test_foreign_truncated_and_corrupt_blobs_are_refused_and_change_nothing(native, built_fmus, open_fmu):
    config = dict(CONFIGS[7], pairing=0)
    head, tail = random_inputs(seed=21, n=80), random_inputs(seed=22, n=80)
    py = open_fmu(built_fmus[PYTHON], "python")
    assert py.initialize() == fmi2OK
    foreign = py.fmu.serializeFMUstate(py.fmu.getFMUstate())
    # opened last: fmpy's logger proxy (one per process) now delivers to this instance's list
    drv = open_native(open_fmu, native, config)
    state, _, _ = run_both(drv, config, head)
    blob = drv.fmu.serializeFMUstate(drv.fmu.getFMUstate())
    assert drv.fmu.deSerializeFMUstate(blob)  # the good blob is accepted
    bad = _bad_blobs(blob, foreign)
    assert _fnv1a(blob[:-8]).to_bytes(8, "little") == blob[-8:]  # the test's checksum is the FMU's
    before = drv.outputs()
    for what, (data, reason) in bad.items():
        with pytest.raises(FMICallException) as exc:
            drv.fmu.deSerializeFMUstate(data)
        assert exc.value.status == fmi2Error, what
        msg = drv.inst.error_messages()[-1]
        assert f"fmi2DeSerializeFMUstate refused a blob of {len(data)} bytes" in msg and reason in msg, (what, msg)
        assert drv.outputs() == before
    # the instance continues exactly as if nothing had happened
    _, _, outs = run_both(drv, config, tail, t0=80 * DT, state=state)
    assert len(outs) == len(tail)


def test_native_and_pythonfmu_controllers_in_one_process(native, built_fmus, open_fmu):
    """Both controllers loaded in one process, stepped in turn: the same outputs at every step."""
    config = CONFIGS[61]
    seq = random_inputs(seed=61, n=200, noise=0.02)
    a = open_native(open_fmu, native, config, name="n1")
    py = open_native(open_fmu, built_fmus[PYTHON], config, name="py")
    for k, (v, f_ve, f_hc, noise) in enumerate(seq):
        for d in (a, py):
            d.set_inputs(v, f_ve, f_hc, noise)
            assert d.step(k * DT, DT) == fmi2OK
        assert a.outputs() == py.outputs(), k


# --- a C library that loads anywhere ---------------------------------------------------------

@pytest.fixture(scope="module")
def binary(native, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("native_bin")
    with zipfile.ZipFile(native) as zf:
        zf.extract(f"binaries/linux64/{NATIVE}.so", d)
    return d / "binaries" / "linux64" / f"{NATIVE}.so"


def test_the_library_needs_no_python(binary, built_fmus, tmp_path):
    for tool in ("nm", "ldd"):
        if not shutil.which(tool):
            pytest.skip(f"{tool} not found")
    defined = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True, text=True,
                             check=True).stdout.split()
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(binary)], capture_output=True, text=True,
                               check=True).stdout
    exported = {s for s in defined if s.startswith("fmi2")}
    assert "fmi2DoStep" in exported and "fmi2DeSerializeFMUstate" in exported
    assert not [s for s in defined if s.startswith(("passivity_", "Py", "_Py"))]  # only the FMI API is exported
    assert "Py" not in undefined
    libs = subprocess.run(["ldd", str(binary)], capture_output=True, text=True, check=True).stdout
    assert "libpython" not in libs and "libc.so" in libs
    # the check can fail: the pythonfmu controller's own binary (behind its C-host loader,
    # tdpa.build.pyhost) does reference Python
    d = tmp_path / "py"
    inner = f"binaries/linux64/{PYTHON}.pythonfmu.so"
    with zipfile.ZipFile(built_fmus[PYTHON]) as zf:
        zf.extract(inner, d)
    py_undefined = subprocess.run(["nm", "-D", "--undefined-only", str(d / inner)],
                                  capture_output=True, text=True, check=True).stdout
    assert "Py" in py_undefined



def _tool_output(*cmd) -> str:
    if not shutil.which(cmd[0]):
        pytest.skip(f"{cmd[0]} (binutils) not found")
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, check=True).stdout


def our_objects(sources: Path, tmp: Path) -> set[str]:
    """Names of the data objects our C sources define: ``nm`` on each compiled alone (-c, the
    build's flags), so the toolchain's own objects in the library (crtstuff, _DYNAMIC ...)
    are not counted as ours."""
    cc = native_build.find_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    flags = [f for f in native_build.CFLAGS if f not in ("-shared", "-Wl,-z,defs")]
    names = set()
    for source in sorted(sources.glob("*.c")):
        obj = tmp / (source.name + ".o")
        subprocess.run([cc, *flags, "-c", "-I", str(native_build.fmi_include_dir()), "-I", str(sources),
                        "-o", str(obj), str(source)], check=True, capture_output=True)
        for line in _tool_output("nm", "--defined-only", obj).splitlines():
            _, kind, symbol = line.split()
            if kind in "bBdDrRgGsSvVC":
                names.add(symbol)
    return names


def writable_state(library: Path, ours: set[str]) -> tuple[dict[str, str], dict[str, str]]:
    """Our data objects that ``nm`` lists in ``library`` as writable data or bss (``b``, ``B``,
    ``d``, ``D``), split into ``(mutable, relro)``: ``{symbol: section}``. ``relro`` are those in
    the GNU_RELRO segment, which the loader makes read-only once relocated (const tables of
    pointers land there, in .data.rel.ro); ``mutable`` are the rest, writable while it runs."""
    sections = []
    for m in re.finditer(r"^\s*\[\s*\d+\]\s+(\S+)\s+\S+\s+([0-9a-f]+)\s+[0-9a-f]+\s+([0-9a-f]+)",
                         _tool_output("readelf", "-S", "-W", library), re.M):
        sections.append((m[1], int(m[2], 16), int(m[3], 16)))
    relro = [(int(m[1], 16), int(m[2], 16)) for m in re.finditer(
        r"GNU_RELRO\s+0x[0-9a-f]+\s+0x([0-9a-f]+)\s+0x[0-9a-f]+\s+0x[0-9a-f]+\s+0x([0-9a-f]+)",
        _tool_output("readelf", "-l", "-W", library))]
    mutable, protected = {}, {}
    for line in _tool_output("nm", "--defined-only", library).splitlines():
        fields = line.split()
        if len(fields) != 3 or fields[1] not in "bBdD" or fields[2] not in ours:
            continue
        addr = int(fields[0], 16)
        section = next((n for n, start, size in sections if start <= addr < start + size), "?")
        read_only = any(start <= addr < start + size for start, size in relro)
        (protected if read_only else mutable)[fields[2]] = section
    return mutable, protected


def test_no_global_or_static_mutable_state(binary, native, tmp_path):
    """No global or static mutable state. Of our sources' objects, ``nm`` finds in the library
    only the const tables (the generated variable, parameter and field tables and the log
    categories) as data (type ``d``: arrays of pointers, so in .data.rel.ro), and those lie in
    GNU_RELRO, read-only after relocation; no ``b``/``B`` (bss) and no other ``d``/``D``. A
    deliberately broken copy of the sources with a global counter and a static flag is caught."""
    sources = tmp_path / "sources"
    with zipfile.ZipFile(native) as zf:
        for name in zf.namelist():
            if name.startswith("sources/") and name.endswith((".c", ".h")):
                zf.extract(name, tmp_path)
    ours = our_objects(sources, tmp_path)
    tables = {"MODEL_VARIABLES", "MODEL_PARAMETERS", "MODEL_INPUT_FIELDS", "MODEL_STATE_FIELDS",
              "MODEL_OUTPUT_FIELDS", "CATEGORIES"}
    assert tables <= ours  # nm sees our static tables
    mutable, relro = writable_state(binary, ours)
    assert mutable == {}, f"writable global/static objects: {mutable}"
    assert relro == {name: ".data.rel.ro" for name in tables}, relro
    # the check finds mutable state where there is some
    broken = tmp_path / "broken"
    shutil.copytree(sources, broken)
    glue = broken / "fmi2_glue.c"
    glue.write_text(glue.read_text() + "\nint tdpa_calls;\nint tdpa_seen = 1;\n")
    library = tmp_path / "broken.so"
    native_build.compile_library(sorted(broken.glob("*.c")), [broken], library)
    mutable, _ = writable_state(library, our_objects(broken, tmp_path))
    assert sorted(mutable) == ["tdpa_calls", "tdpa_seen"], mutable
    assert mutable["tdpa_calls"] == ".bss" and mutable["tdpa_seen"] == ".data"


def test_do_step_allocates_nothing(native, tmp_path):
    """No allocation in fmi2DoStep. The instance gets counting allocateMemory and
    freeMemory callbacks; over 1000 fmi2DoStep calls (accepted ones, refused ones with NaN or
    overflowing inputs, a wrong-time error, a step of another size with its warning, all with
    logging on) neither count changes. The counter does count: fmi2Instantiate allocates, an FMU
    state allocates and frees, fmi2FreeInstance frees all."""
    from fmpy.fmi1 import calloc, free
    from fmpy.fmi2 import (
        FMU2Slave,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.logging import addLoggerProxy

    counts = {"allocate": 0, "free": 0}
    messages = []

    def allocate(nobj, size):
        counts["allocate"] += 1
        return calloc(nobj, size)

    def release(ptr):
        if ptr:
            counts["free"] += 1
        free(ptr)

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message: messages.append(
        (status, message.decode(errors="replace") if message else "")))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(allocate)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(release)
    addLoggerProxy(ctypes.byref(callbacks))
    md = read_model_description(str(native))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(native), str(tmp_path / "unzipped")),
                    modelIdentifier=NATIVE, instanceName="counted")
    fmu.instantiate(callbacks=callbacks, loggingOn=True)
    assert counts["allocate"] >= 1 and counts["free"] == 0  # the instance (and its name) come from the host
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs = [vr[n] for n in ("v", "f_ve", "f_hc", "f_reset_noise")]
    outputs = [vr[n] for n in REALS]
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setBoolean([vr["reset_enabled"]], [True])
    fmu.exitInitializationMode()
    before = dict(counts)
    do_step = fmu._functions["fmi2DoStep"]
    seq = random_inputs(seed=91, n=1000, noise=0.05)
    statuses = []
    t = 0.0
    for k, sample in enumerate(seq):
        h = DT
        if k % 10 == 3:
            sample = (float("nan"), *sample[1:])  # refused: not a finite number
        elif k % 97 == 5:
            sample = (1e100, 1e100, 1e100, 0.0)  # refused: the results would overflow
        elif k == 500:
            h = 2 * DT  # another step size: one warning
        fmu.setReal(inputs, list(sample))
        at = t + 1.0 if k % 250 == 7 else t  # not the instance's time: an error
        status = do_step(fmu.component, at, h, 1)
        statuses.append(status)
        if status in (fmi2OK, fmi2Warning):
            t += h
        fmu.getReal(outputs)
    assert len(statuses) == 1000
    assert statuses.count(fmi2Discard) >= 100 and statuses.count(fmi2Error) == 4
    assert statuses.count(fmi2Warning) == 1 and statuses.count(fmi2OK) >= 850
    assert sum("refused" in m for _, m in messages) >= 100  # the refusals were logged
    assert counts == before, (before, counts)  # no allocation, no free in fmi2DoStep
    state = fmu.getFMUstate()  # this does allocate, and the counter sees it
    assert counts["allocate"] > before["allocate"]
    fmu.freeFMUstate(state)
    fmu.terminate()
    fmu.freeInstance()
    assert counts["free"] == counts["allocate"]  # and everything allocated was freed


def test_fmu_compliance_checker_is_clean_in_a_clean_environment(native, tmp_path):
    checker = host_tool("FMUCHECK", "fmuCheck.linux64")
    cmd = [checker, "-h", "0.001", "-s", "0.2", "-n", "0", "-l", "3", "-o", str(tmp_path / "out.csv"),
           "-t", str(tmp_path)]
    done = subprocess.run([*cmd, str(native)], env=CLEAN_ENV, capture_output=True, text=True, timeout=120)
    text = done.stdout + done.stderr
    assert done.returncode == 0, text[-2000:]
    assert "0 Warning(s)" in text and "0 Error(s)" in text, text[-2000:]
    assert (tmp_path / "out.csv").read_text().splitlines()[0].startswith('"time","f_out"')
    # the checker does find fault: the same FMU with a GUID that is not the binary's
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(native) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(read_model_description(str(native)).guid.encode(), b"{0-0-0-0-0}")
            zout.writestr(item, data)
    bad = subprocess.run([*cmd, str(broken)], env=CLEAN_ENV, capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 or "0 Error(s)" not in bad.stdout + bad.stderr


def test_fmusim_runs_it_and_its_csv_is_the_cores(native, tmp_path):
    fmusim = host_tool("FMUSIM", "fmusim")
    config = {"reset_enabled": True, "f_max": 40.0, "pairing": 1, "reset_order": 1}
    n = 300
    seq = [(v, f_ve, f_hc, noise) for v, f_ve, f_hc, noise in random_inputs(seed=71, n=n + 1, noise=0.05)]
    seq = [tuple(0.0 if x == 0 else x for x in s) for s in seq]  # no -0.0 (fmusim interpolates: -0.0 + 0.0)
    inputs = tmp_path / "inputs.csv"
    with inputs.open("w") as fh:
        fh.write('"time","v","f_ve","f_hc","f_reset_noise"\n')
        for k, s in enumerate(seq):
            fh.write(",".join(repr(x) for x in (k * DT, *s)) + "\n")
    out = tmp_path / "out.csv"
    starts = [a for k, v in config.items() for a in ("--start-value", k, str(v).lower())]
    done = subprocess.run([fmusim, "--interface-type", "cs", "--output-interval", "0.001", "--stop-time",
                           repr(n * DT), "--log-level", "warning", *starts, "--input-file", str(inputs),
                           "--output-file", str(out), str(native)], env=CLEAN_ENV, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    rows = list(csv.reader(out.open()))
    columns = [*REALS, "reset_count", "reset_active"]  # modelDescription order
    assert rows[0] == ["time", *columns]
    # the core on fmusim's grid: t_k = k * 1 ms, step t_(k+1) - t_k, inputs of row k; fmusim
    # prints doubles with %.16g, so the comparison is of those strings
    p = core.PassivityParams(**config).validate()
    state, expected = core.initial_state(), [core.initial_outputs(core.initial_state())]
    for k in range(n):
        v, f_ve, f_hc, noise = seq[k]
        state, o = core.passivity_step(p, state, v=v, f_ve=f_ve, f_hc=f_hc, dt=(k + 1) * DT - k * DT,
                                       f_reset_noise=noise)
        expected.append(o)
    assert len(rows) - 1 == len(expected)
    for k, (row, o) in enumerate(zip(rows[1:], expected, strict=False)):
        want = ["%.16g" % getattr(o, name) if name in REALS else str(int(getattr(o, name))) for name in columns]
        assert row[1:] == want, k
    assert expected[-1].reset_count > 0 and any(o.f_out in (40.0, -40.0) for o in expected)


def test_source_fmu_recompiles_with_fmpy_and_gives_the_same_outputs(native, tmp_path, open_fmu):
    if not shutil.which("cmake"):
        pytest.skip("cmake not found: fmpy.build.build_platform_binary needs it")
    from fmpy.build import build_platform_binary

    d = Path(extract(str(native), str(tmp_path / "unzipped")))
    shutil.rmtree(d / "binaries")
    build_platform_binary(d, cmake_options={"CMAKE_C_FLAGS:STRING": "-ffp-contract=off"})
    assert (d / "binaries" / "linux64" / f"{NATIVE}.so").exists()
    rebuilt = tmp_path / f"{NATIVE}.fmu"
    shutil.make_archive(str(rebuilt.with_suffix("")), "zip", d)
    shutil.move(str(rebuilt.with_suffix(".zip")), rebuilt)
    config = CONFIGS[22]
    drv = open_native(open_fmu, rebuilt, config, name="rebuilt")
    _, refused, outs = run_both(drv, config, random_inputs(seed=81, n=300, extremes=True))
    assert refused > 0 and len(outs) > 250


# --- the closed loop ---------------------------------------------------------------------------

@pytest.mark.parametrize("scenario", ["fig4", "fig5", "fig6"])
def test_closed_loop_trajectories_are_identical(native, scenario):
    from tdpa.experiments import run_scenario

    models = native.parent
    py = run_scenario(scenario, models_dir=models).result
    nat = run_scenario(scenario, models_dir=models, controller="native").result
    assert py.dtype.names == nat.dtype.names
    for name in py.dtype.names:
        assert np.array_equal(py[name], nat[name]), name
    assert py["controller.reset_count"][-1] == nat["controller.reset_count"][-1]


def test_the_paper_job_passes_the_controller_choice_on(native, tmp_path, monkeypatch):
    """tdpa paper --controller native reaches the scenario runs and the map sweeps (the runs
    themselves are the ones the tests above show identical)."""
    from tdpa import paper, paper_maps, sweep
    from tdpa.cli import main

    seen = []

    class Stop(Exception):
        pass

    def record(*args, **kwargs):
        seen.append(kwargs.get("controller"))
        raise Stop

    monkeypatch.setattr(paper, "run_scenario", record)
    monkeypatch.setattr(sweep, "dask_available", lambda: False)  # no cluster started for a run that stops
    monkeypatch.setattr(paper_maps, "sweep_robust", record)
    with pytest.raises(Stop):
        main(["--models", str(native.parent), "paper", "--controller", "native", "--out", str(tmp_path)])
    with pytest.raises(Stop):
        paper.run_maps(out_dir=tmp_path, models_dir=native.parent, workers=0, controller="native")
    assert seen == ["native", "native"]


def test_tdpa_sweep_native_gives_the_same_table(native, tmp_path):
    from tdpa.cli import main
    from tdpa.sweep import read_table

    tables = {}
    for c in ("python", "native"):
        out = tmp_path / f"{c}.csv"
        assert main(["--models", str(native.parent), "sweep", "fig6", "--point", "controller.eps=0.02",
                     "--point", "controller.eps=2", "--stop-time", "0.8", "--workers", "0", "--quiet",
                     "--controller", c, "--out", str(out)]) == 0
        _, rows = read_table(out)
        tables[c] = [{k: v for k, v in r.items() if k not in ("run_s", "worker")} for r in rows]
    assert tables["python"] == tables["native"] and len(tables["native"]) == 2
    assert not any(r["error"] for r in tables["native"])


def test_controller_choice_names_a_missing_fmu(built_fmus, tmp_path, monkeypatch, capsys):
    from tdpa.cli import main
    from tdpa.loop import fmu_files

    with pytest.raises(ValueError, match="unknown controller 'matlab'"):
        fmu_files("matlab")
    for f in Path(built_fmus[PYTHON]).parent.glob("*.fmu"):
        if f.name != f"{NATIVE}.fmu":
            shutil.copy(f, tmp_path / f.name)
    monkeypatch.setattr(native_build, "find_compiler", lambda: None)  # a machine without a C compiler
    assert main(["--models", str(tmp_path), "run", "fig6", "--controller", "native", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"tdpa run: error: --controller native: {tmp_path / (NATIVE + '.fmu')} was not built "
                       "(tdpa build needs a C compiler for it)")


# --- the build ---------------------------------------------------------------------------------

def test_build_says_one_line_without_a_compiler(tmp_path, monkeypatch):
    lines = []
    monkeypatch.setattr(native_build, "find_compiler", lambda: None)
    assert native_build.build_native(tmp_path, say=lines.append) is None
    assert len(lines) == 1 and "no C compiler" in lines[0]
    assert not (tmp_path / f"{NATIVE}.fmu").exists()


def test_build_hash_covers_the_sources_and_the_interface(tmp_path, monkeypatch):
    from tdpa.build import common

    base = native_build.native_source_hash()
    copy = tmp_path / "fmu_src"
    shutil.copytree(common.SRC_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(common, "SRC_DIR", copy)
    monkeypatch.setattr(native_facts, "NATIVE_DIR", copy / "native")
    assert native_build.native_source_hash() == base  # the copy is the same
    core_file = copy / "tdpa_passivity_core.py"
    text = core_file.read_text()
    stamp = core_file.stat().st_mtime_ns
    assert text.count('actuator limit", 0.0)') == 1
    # each edit keeps the file's size and time stamp, as an edit within the same second does:
    # the build must read the source, not a cached .pyc that passes Python's (mtime, size) check
    core_file.write_text(text.replace('actuator limit", 0.0)', 'actuator limit", 0.1)'))
    os.utime(core_file, ns=(stamp, stamp))
    assert native_build.native_source_hash() != base  # a range in the core's table
    core_file.write_text(text)
    os.utime(core_file, ns=(stamp, stamp))
    assert native_build.native_source_hash() == base
    model_c = copy / "native" / "controller" / "model.c"
    model_c.write_text(model_c.read_text() + "\n/* changed */\n")
    assert native_build.native_source_hash() != base


def test_an_up_to_date_fmu_is_not_rebuilt(native):
    stamp = native.stat().st_mtime_ns
    assert native_build.build_native(native.parent) == native
    assert native.stat().st_mtime_ns == stamp


def test_the_fmu_carries_its_sources_and_build_description(native):
    with zipfile.ZipFile(native) as zf:
        names = set(zf.namelist())
        bd = zf.read("sources/buildDescription.xml").decode()
    c_files = ["glue_core.c", "fmu_state.c", "fmi2_glue.c", "model.c"]
    headers = ["native_model.h", "fmu_state.h", "model.h", "model_table.h"]
    assert {*(f"sources/{n}" for n in c_files + headers), f"binaries/linux64/{NATIVE}.so",
            "modelDescription.xml"} <= names
    assert not any(n.endswith(("fmi2Functions.h", "fmi2TypesPlatform.h", "fmi2FunctionTypes.h")) for n in names)
    assert 'language="C99"' in bd and "fmi2_glue.c" in bd
    md = read_model_description(str(native))
    assert md.buildConfigurations[0].sourceFileSets[0].sourceFiles == c_files


def test_the_readme_is_the_generated_one():
    from tdpa.build import readmes

    repo = TESTS.parent
    assert (repo / "models" / NATIVE / "readme.md").read_text() == readmes.native_readme_text()


def test_the_readme_states_the_subnormal_damping_rule():
    from tdpa.build import readmes

    text = readmes.native_readme_text()
    for rule in ("den      = dT v(n)^2", "a        = -E(n) / den if den >= DBL_MIN, else a_max",
                 "a        = max(a, DBL_MIN)", "alpha(n) = min(a, a_max)", repr(core.DBL_MIN)):
        assert rule in text, rule


def test_readme_is_the_documentation_the_fmu_carries(native, monkeypatch):
    """documentation/index.html is the readme (equations, variables with units, sampling, the
    compiler flags), so the readme is among the hash inputs and an edit to it rebuilds the FMU;
    no whole Python file is hashed."""
    from tdpa.build import fmu_docs, readmes

    with zipfile.ZipFile(native) as z:
        page = z.read(fmu_docs.DOC_ENTRY).decode()
    assert page == readmes.documentation_html(NATIVE).decode()
    for fact in ("<h2>Equations", "<h2>Sampling", "-ffp-contract=off", "<td>m/s</td>", "<td>N.s/m</td>"):
        assert fact in page, fact
    parts = native_build.hash_inputs()
    assert not [name for name, _ in parts if name.endswith(".py")]
    base = native_build.native_source_hash()
    monkeypatch.setattr(readmes, "native_readme_text", lambda: "# PassivityControllerNative\n\nedited prose\n")
    assert native_build.native_source_hash() != base
    # what shapes the FMU does change the hash: the code that writes it
    monkeypatch.setattr(native_build, "_FMU_SHAPING", native_build._FMU_SHAPING[:-1])
    assert native_build.native_source_hash() != base


def test_two_builds_give_byte_identical_fmus(native, tmp_path):
    # this build and the session's, each from nothing (force) into its own folder
    a = native_build.build_native(tmp_path / "a", force=True)
    assert a.read_bytes() == native.read_bytes()
    with zipfile.ZipFile(a) as zf:
        assert {i.date_time for i in zf.infolist()} == {files.ZIP_DATE}
        assert zf.read(files.HASH_ENTRY).decode().strip() == native_build.native_source_hash()


def test_readme_native_host_commands_run_as_written(native, tmp_path):
    """README's fmuCheck / fmusim block for the native FMU, run as written from a folder whose
    models/ is the test build (H pointing at wherever the hosts are found)."""
    import re

    checker = Path(host_tool("FMUCHECK", "fmuCheck.linux64"))
    fmusim = Path(host_tool("FMUSIM", "fmusim"))
    if checker.parent != fmusim.parent:
        pytest.skip("fmuCheck.linux64 and fmusim are in different folders; README's block assumes one $H")
    readme = (TESTS.parent / "README.md").read_text()
    start = readme.index("The native controller, `models/PassivityControllerNative.fmu`, needs no Python")
    block = re.search(r"```sh\n(.*?)\n```", readme[start:], re.S).group(1)
    assert block.startswith("H=../shared/tools/fmi-hosts/bin")
    block = block.replace("H=../shared/tools/fmi-hosts/bin", f"H={checker.parent}", 1)
    (tmp_path / "models").symlink_to(native.parent)
    with (tmp_path / "inputs.csv").open("w") as fh:
        fh.write('"time","v","f_ve","f_hc","f_reset_noise"\n')
        for k in range(101):
            fh.write(f"{k * DT!r},0.2,{0.0 if k < 50 else 5.0},-1.0,0.0\n")
    done = subprocess.run(["bash", "-euc", block], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env={**CLEAN_ENV, "PATH": os.environ["PATH"]})
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    text = done.stdout + done.stderr
    assert "0 Warning(s)" in text and "0 Error(s)" in text
    rows = list(csv.reader((tmp_path / "native.csv").open()))
    assert len(rows) == 102 and float(rows[-1][0]) == pytest.approx(0.1)
    assert float(rows[20][2]) == 0.0 and float(rows[60][2]) != 0.0  # E_obs: reset in the quiet start, then not
