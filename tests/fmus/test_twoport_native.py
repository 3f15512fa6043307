"""The native C two-port controller equals the Python core bit for bit (both sides, with and
without limits, at the floating-point edges), refuses what the core refuses with the core's words,
and passes the two-port kit."""
from __future__ import annotations

import math
import random

import pytest
from tdpa.fmu_src import tdpa_twoport_core as core
from tdpa.kit import twoport as kit

NATIVE = "TwoPortControllerNative.fmu"
OUTPUTS = [f for f in core.TwoPortOutputs.__dataclass_fields__]


@pytest.fixture(scope="module")
def native(teleop_fmus):
    path = teleop_fmus / NATIVE
    if not path.exists():
        pytest.skip("no C compiler: tdpa build did not build the native two-port controller")
    return path


def _sequence(seed: int, n: int = 1500):
    rng = random.Random(seed)
    edges = [0.0, -0.0, 5e-324, -5e-324, 1e-160, 1e-300, 1e100, -1e100]
    e_peer = 0.0
    for _ in range(n):
        e_peer += rng.random() * 2e-5 if rng.random() < 0.4 else 0.0
        v, f = rng.uniform(-0.4, 0.4), rng.uniform(-10.0, 10.0)
        if rng.random() < 0.05:
            v = rng.choice(edges)
        if rng.random() < 0.05:
            f = rng.choice(edges)
        yield v, f, e_peer * rng.random() if rng.random() < 0.3 else e_peer


@pytest.mark.parametrize("side, limits", [(0, {}), (1, {}), (0, {"f_max": 4.0, "a_max": 30.0}),
                                          (1, {"v_max": 0.1, "b_max": 5e-3}), (0, {"pc_enabled": False})])
def test_native_equals_the_core_bit_for_bit(native, open_fmu, side, limits):
    fmu = open_fmu(native)
    parameters = {"side": side, **limits}
    assert fmu.initialize(parameters) == 0
    params = core.TwoPortParams.from_fmu_values(parameters).validate()
    state = core.initial_state()
    assert fmu.get(OUTPUTS) == {k: getattr(core.initial_outputs(state), k) for k in OUTPUTS}
    active = 0
    for k, (v, f, e) in enumerate(_sequence(7 + side + len(limits))):
        fmu.set({"v": v, "f": f, "E_peer_recv": e})
        try:
            state, out = core.twoport_step(params, state, v=v, f=f, E_peer_recv=e, dt=1e-3)
        except core.PassivityInputError as err:
            assert fmu.step(k * 1e-3, 1e-3) == 2  # discard: the same refusal
            assert str(err) in fmu.messages[-1][2]
            continue
        assert fmu.step(k * 1e-3, 1e-3) == 0
        got = fmu.get(OUTPUTS)
        want = {n: getattr(out, n) for n in OUTPUTS}
        assert all(math.copysign(1, got[n]) == math.copysign(1, want[n]) and got[n] == want[n]
                   for n in OUTPUTS if n != "pc_active"), (k, got, want)
        assert got["pc_active"] == want["pc_active"]
        active += out.pc_active
    assert active > 50 or not params.pc_enabled


@pytest.mark.parametrize("name, value", [("side", 2), ("f_max", 0.0), ("b_max", -1.0)])
def test_native_refuses_parameters_with_the_cores_words(native, open_fmu, name, value):
    fmu = open_fmu(native)
    assert fmu.initialize({name: value}) != 0
    with pytest.raises(core.PassivityParameterError) as err:
        core.TwoPortParams(**{name: value}).validate()
    assert any(str(err.value) in m for m in fmu.error_messages()), (str(err.value), fmu.error_messages())


def test_native_passes_the_two_port_kit(native):
    report = kit.run_twoport_kit(native)
    assert report.passed, report.results
