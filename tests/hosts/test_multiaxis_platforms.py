"""The native 3-axis controller's binaries on other platforms, held equal to the M-port core bit
for bit: ``tests/drivers/fmu_driver.c`` (the platform tests' driver) runs a fixed call sequence
on the FMU's linux64 binary natively and on its sources compiled for aarch64 Linux under QEMU user
mode (FMI 2.0 names no aarch64 folder; aarch64 compilers contract a*b + c into a fused
multiply-add unless told not to, the likeliest way to lose bit equality). Every status, every
output's IEEE bits and every refusal's message is the core's. The win64 binary the FMU ships
is built with the same flags; running it needs a Wine prefix of its own here (the platform
tests' fixture is theirs), so it is not run by this module."""
from __future__ import annotations

import pytest
from multiaxis_cases import random_samples
from platform_cases import DISCARD, OK, Interface, Script, bits, compare
from tdpa.build import targets
from tdpa.build.multiaxis import MULTIAXIS_NATIVE_NAME
from tdpa.fmu_src import tdpa_multiaxis_core as ma
from test_platforms import build_from_sources, drivers, run_driver, shipped_binary  # noqa: F401 - drivers: a fixture

AXES = ("x", "y", "z")
INPUTS = tuple(f"{n}_{a}" for n in ("v", "f_ve", "f_hc", "f_reset_noise") for a in AXES)
DT = 1e-3
CONFIGS = ({"reset_enabled": True, "eps": 0.5, "tau": 0.003, "f_max": 20.0, "reset_signal": 1},
           {"po_mode": 1, "pairing": 1, "reset_enabled": True, "eps": 1e-160, "reset_mode": 1, "reset_order": 1,
            "a_max": 300.0, "v_min": 0.02})


@pytest.fixture(scope="module")
def fmu(built_multiaxis_fmus):
    if MULTIAXIS_NATIVE_NAME not in built_multiaxis_fmus:
        pytest.skip("no C compiler: tdpa build did not build the native 3-axis controller")
    return built_multiaxis_fmus[MULTIAXIS_NATIVE_NAME]


def multiaxis_script(iface: Interface) -> Script:
    """Both configurations over random samples with refused ones mixed in, each output after each
    step the core's."""
    s = Script(iface)
    for i, parameters in enumerate(CONFIGS):
        label = f"config{i}"
        params = ma.MultiAxisParams(**parameters).validate()
        state = ma.initial_state(params, 3)
        s.call(f"instantiate {label} {iface.token}", OK)
        for name, value in parameters.items():
            s.set(name, value)
        s.init()
        s.call("exit", OK)
        outs, k = ma.initial_outputs(state).as_fmu_outputs(), 0
        s.get_outputs(outs, f"{label} start")
        for n, sample in enumerate(random_samples(31 + i, 800)):
            where = f"{label} sample {n}"
            for name in INPUTS:
                s.set(name, sample[name], where=where)
            vectors = {m: [sample[f"{m}_{a}"] for a in AXES] for m in ("v", "f_ve", "f_hc", "f_reset_noise")}
            step = f"step {bits(k * DT)} {bits(DT)}"
            try:
                state, out = ma.multiaxis_step(params, state, dt=DT, **vectors)
            except ma.PassivityInputError as err:
                s.call(step, DISCARD, logs=[(DISCARD, f"refused: {err}")], where=where)
            else:
                s.call(step, OK, where=where)
                outs, k = out.as_fmu_outputs(), k + 1
            s.get_outputs(outs, where)
        s.call("terminate", OK)
        s.call("free", OK)
    return s


@pytest.fixture(scope="module")
def script(fmu) -> Script:
    s = multiaxis_script(Interface.of(fmu))
    statuses = [c.status for c in s.calls if c.line == "step"]
    assert statuses.count(DISCARD) >= 10 and statuses.count(OK) > 1500  # refusals and accepted steps both
    return s


@pytest.mark.parametrize("name", ["x86_64-linux", "aarch64-linux"])
def test_binary_equals_the_core_bit_for_bit(fmu, script, drivers, tmp_path, name):  # noqa: F811 - the fixture
    t = targets.target(name)
    if t.host:
        library = shipped_binary(fmu, t.fmi2_platform, t.library_suffix, tmp_path)
    else:
        library = build_from_sources(fmu, t, tmp_path)
    transcript = run_driver(t, drivers(t, 2), library, "\n".join(script.lines) + "\n")
    assert compare(script, transcript) == []


def test_contraction_on_aarch64_breaks_bit_equality_and_the_check_says_where(fmu, script, drivers,  # noqa: F811
                                                                             tmp_path):
    """The sources with FMA contraction allowed give other output bits (never another status):
    the comparison above can fail, and -ffp-contract=off is what keeps it from failing."""
    t = targets.target("aarch64-linux")
    contracting = tuple("-ffp-contract=fast" if f == "-ffp-contract=off" else f for f in targets.FP_FLAGS)
    fused = build_from_sources(fmu, t, tmp_path, fp_flags=contracting)
    problems = compare(script, run_driver(t, drivers(t, 2), fused, "\n".join(script.lines) + "\n"), limit=1000)
    assert problems, "an FMA-contracted build gave the core's bits: the check cannot tell"
    assert all(" != " in p for p in problems), problems[:3]
