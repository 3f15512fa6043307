"""The generic co-simulation master (tdpa.master) on tiny toy FMUs with closed-form answers.

The toy FMUs (tests/loop/toy_fmus/, unique module names) are built once per module with pythonfmu:

- MasterToyIntegrator: x_{k+1} = x_k + h u_k, x_0 = parameter x0, plus an Integer step count;
- MasterToyGain: u = -g x, x sampled in do_step (and in exit_initialization_mode);
- MasterToyCounter: Integer/Boolean outputs and echoes, the current_time it saw, a failure on
  request.
"""
from __future__ import annotations

import functools
import logging
import math
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave
from pythonfmu.builder import FmuBuilder
from tdpa.master import (
    Connection,
    CoSimulationError,
    FmuSpec,
    Master,
    System,
    SystemDefinitionError,
    connect,
    read_csv,
    simulate_system,
    write_csv,
)

TOYS = Path(__file__).resolve().parent / "toy_fmus"
G, H, X0 = 2.0, 0.01, 2.0  # g*h = 0.02


@pytest.fixture(scope="module")
def toys(tmp_path_factory) -> dict[str, Path]:
    dest = tmp_path_factory.mktemp("master_toys")
    return {
        name: FmuBuilder.build_FMU(TOYS / f"MasterToy{name.capitalize()}.py", dest=dest,
                                   needsExecutionTool="false")
        for name in ("integrator", "gain", "counter")
    }


def loop_system(toys, *extra, start_values=None) -> System:
    sv = start_values or {}
    fmus = [FmuSpec(toys["integrator"], "integrator", {"x0": X0, **sv.get("integrator", {})}),
            FmuSpec(toys["gain"], "gain", {"g": G, **sv.get("gain", {})}), *extra]
    return System(fmus, [connect("integrator.x -> gain.x"), connect("gain.u -> integrator.u")])


@pytest.fixture
def spy(monkeypatch):
    """Counts FMU2Slave.instantiate / fmi2FreeInstance / terminate / reset calls by instance."""
    calls: dict[str, list[str]] = {"instantiate": [], "fmi2FreeInstance": [], "terminate": [],
                                   "reset": []}
    def make_wrapper(method):
        original = getattr(FMU2Slave, method)

        # functools.wraps: fmpy derives the ctypes argtypes of fmi2* methods from their signature
        @functools.wraps(original)
        def wrapper(self, *args, **kwargs):
            calls[method].append(self.instanceName)
            return original(self, *args, **kwargs)

        return wrapper

    for method in calls:
        monkeypatch.setattr(FMU2Slave, method, make_wrapper(method))
    return calls


# ------------------------------------------------------------------------------ closed forms


def test_gauss_seidel_loop_matches_closed_form(toys):
    n = 300
    k = np.arange(n + 1)
    expected_x = X0 * (1.0 - G * H) ** k

    # integrator first: the gain computes u(t_{k+1}) from the integrator's fresh x(t_{k+1})
    res = simulate_system(loop_system(toys), stop_time=n * H, step_size=H)
    assert len(res) == n + 1
    np.testing.assert_allclose(res["integrator.x"], expected_x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["gain.u"], -G * expected_x, rtol=0, atol=1e-12)
    assert np.array_equal(res["integrator.steps"], k)

    # gain first: same x (the integrator now gets the gain's fresh u = -g x_k), u lags by one
    res2 = simulate_system(loop_system(toys), stop_time=n * H, step_size=H,
                           order=["gain", "integrator"])
    np.testing.assert_allclose(res2["integrator.x"], expected_x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res2["gain.u"][1:], -G * expected_x[:-1], rtol=0, atol=1e-12)
    assert res2["gain.u"][0] == -G * X0


def test_jacobi_loop_is_one_extra_delay(toys):
    # Jacobi: x_{k+1} = x_k + h u_k with u_k = -g x_{k-1} (k >= 1), u_0 = -g x_0, so
    # x_{k+1} = x_k - g h x_{k-1}, x_0 = X0, x_1 = X0 (1 - g h).
    # Closed form: x_k = A r1^k + B r2^k with r^2 - r + g h = 0.
    n = 300
    gh = G * H
    r1, r2 = (1 + math.sqrt(1 - 4 * gh)) / 2, (1 - math.sqrt(1 - 4 * gh)) / 2
    x1 = X0 * (1 - gh)
    b = (x1 - r1 * X0) / (r2 - r1)
    a = X0 - b
    k = np.arange(n + 1)
    expected_x = a * r1**k + b * r2**k

    res = simulate_system(loop_system(toys), stop_time=n * H, step_size=H, coupling="jacobi")
    np.testing.assert_allclose(res["integrator.x"], expected_x, rtol=0, atol=1e-12)
    # the gain's output is one sample behind the integrator: u_k = -g x_{k-1}
    np.testing.assert_allclose(res["gain.u"][1:], -G * expected_x[:-1], rtol=0, atol=1e-12)
    assert res["gain.u"][0] == -G * X0
    # and it really differs from Gauss-Seidel
    gs = simulate_system(loop_system(toys), stop_time=n * H, step_size=H)
    assert np.max(np.abs(gs["integrator.x"] - res["integrator.x"])) > 1e-3


# ------------------------------------------------------------------------------ the grid


def test_grid_is_start_plus_k_times_h(toys):
    h, n = 0.1, 1000
    system = System([FmuSpec(toys["counter"], "counter")])
    res = simulate_system(system, stop_time=n * h, step_size=h)
    k = np.arange(n + 1)
    # the decimal grid: t_k is k/10 correctly rounded, from the integer k (never t += h, and not
    # k * 0.1, which is 0.30000000000000004 at k = 3)
    expected = np.array([kk / 10 for kk in range(n + 1)])
    assert res["time"][3] == 0.3 and 3 * h != 0.3
    assert np.array_equal(res["time"], expected)
    # the FMU saw exactly those communication points: t_seen at row k is t_{k-1}
    assert res["counter.t_seen"][0] == 0.0  # setupExperiment's start time
    assert np.array_equal(res["counter.t_seen"][1:], expected[:-1])
    assert np.array_equal(res["counter.n"], k)
    # (an accumulated t += h would have drifted off this grid)
    acc, drifted = 0.0, False
    for kk in range(1, n + 1):
        acc += h
        drifted |= acc != kk * h
    assert drifted

    t0 = 0.3
    res = simulate_system(system, start_time=t0, stop_time=t0 + 50 * h, step_size=h)
    assert np.array_equal(res["time"], np.array([(3 + kk) / 10 for kk in range(51)]))
    assert res["counter.t_seen"][0] == t0
    assert np.array_equal(res["counter.t_seen"][1:], res["time"][:-1])


def test_grid_ratio_must_be_an_integer(toys, spy):
    system = System([FmuSpec(toys["counter"], "counter")])
    with pytest.raises(SystemDefinitionError) as err:
        simulate_system(system, stop_time=1.05, step_size=0.1)
    msg = str(err.value)
    assert "1.05" in msg and "0.1" in msg and "10.5" in msg
    with pytest.raises(SystemDefinitionError, match="step_size must be positive"):
        simulate_system(system, stop_time=1.0, step_size=0.0)
    with pytest.raises(SystemDefinitionError, match="before start_time"):
        simulate_system(system, stop_time=0.5, start_time=1.0)
    with pytest.raises(SystemDefinitionError, match="finite"):
        simulate_system(system, stop_time=math.inf)
    assert spy["instantiate"] == []
    # within tolerance: 0.3 / 0.1 = 2.9999999999999996 is 3 steps
    res = simulate_system(system, stop_time=0.3, step_size=0.1)
    assert len(res) == 4
    # zero steps: only the state after initialisation
    res = simulate_system(system, stop_time=0.0, step_size=0.1)
    assert len(res) == 1 and res["time"][0] == 0.0


# ------------------------------------------------------------------------------ validation


def _three(toys, connections, integrator_sv=None, gain_sv=None, counter_sv=None):
    return System(
        [FmuSpec(toys["integrator"], "integrator", integrator_sv or {}),
         FmuSpec(toys["gain"], "gain", gain_sv or {}),
         FmuSpec(toys["counter"], "counter", counter_sv or {})],
        [connect(c) for c in connections])


@pytest.mark.parametrize("connections, start_values, fragments", [
    (["integrtor.x -> gain.x"], {}, ["unknown instance 'integrtor'", "'integrator'"]),
    (["integrator.xx -> gain.x"], {},
     ["MasterToyIntegrator.fmu", "instance 'integrator'", "'xx'", "close matches", "'x'"]),
    (["integrator.u -> gain.x"], {}, ["'integrator.u' is not an output", "'input'"]),
    (["integrator.x -> gain.u"], {}, ["'gain.u' is not an input", "'output'", "'x'"]),
    (["counter.n -> integrator.u"], {},
     ["type mismatch", "'counter.n' is Integer", "'integrator.u' is Real"]),
    (["counter.even -> counter.n_in"], {}, ["type mismatch", "Boolean", "Integer"]),
    (["counter.tag -> gain.x"], {}, ["'counter.tag' is of type String"]),
    (["integrator.x -> gain.x", "counter.t_seen -> gain.x"], {},
     ["'gain.x' is driven by 2 connections", "integrator.x -> gain.x",
      "counter.t_seen -> gain.x"]),
    ([], {"gain": {"gg": 1.0}}, ["start value 'gain.gg'", "MasterToyGain.fmu", "'g'"]),
    ([], {"integrator": {"x": 1.0}},
     ["start value 'integrator.x'", "causality 'output'", "cannot be given a start value"]),
    ([], {"counter": {"acc": 1.0}}, ["start value 'counter.acc'", "initial 'calculated'"]),
    ([], {"counter": {"offset": 1.5}}, ["start value 'counter.offset'", "1.5",
                                        "not a valid Integer"]),
    ([], {"counter": {"b_in": 2}}, ["'counter.b_in'", "not a valid Boolean"]),
    ([], {"integrator": {"x0": "1"}}, ["'integrator.x0'", "not a valid Real"]),
    (["integrator.x -> gain.x"], {"gain": {"x": 1.0}},
     ["start value 'gain.x'", "driven by connection 'integrator.x -> gain.x'"]),
])
def test_validation_errors(toys, spy, connections, start_values, fragments):
    with pytest.raises(SystemDefinitionError) as err:
        Master(_three(toys, connections, integrator_sv=start_values.get("integrator"),
                      gain_sv=start_values.get("gain"), counter_sv=start_values.get("counter")))
    msg = str(err.value)
    for fragment in fragments:
        assert fragment in msg, msg
    assert spy["instantiate"] == []  # nothing was instantiated


def test_validation_collects_every_problem_and_more_errors(toys, spy, tmp_path):
    with pytest.raises(SystemDefinitionError) as err:
        Master(_three(toys, ["integrator.xx -> gain.x", "integrator.x -> gain.u"]))
    assert len(err.value.problems) == 2
    # duplicate instance names, a missing file, a bad instance name
    with pytest.raises(SystemDefinitionError, match="duplicate instance name 'gain'"):
        Master(System([FmuSpec(toys["gain"], "gain"), FmuSpec(toys["gain"], "gain")]))
    with pytest.raises(SystemDefinitionError, match="instance 'nope': FMU file not found"):
        Master(System([FmuSpec(tmp_path / "Nope.fmu", "nope")]))
    with pytest.raises(SystemDefinitionError, match="invalid instance name 'a.b'"):
        Master(System([FmuSpec(toys["gain"], "a.b")]))
    with pytest.raises(SystemDefinitionError, match="no FMUs"):
        Master(System([]))
    # run-time selections
    with Master(loop_system(toys)) as m:
        with pytest.raises(SystemDefinitionError, match="unknown instance 'gian'.*'gain'"):
            m.run(stop_time=0.1, order=["integrator", "gian"])
        with pytest.raises(SystemDefinitionError, match="missing: 'gain'"):
            m.run(stop_time=0.1, order=["integrator"])
        with pytest.raises(SystemDefinitionError, match="coupling"):
            m.run(stop_time=0.1, coupling="newton")
        with pytest.raises(SystemDefinitionError, match="'gain.uu'.*close matches: 'u'"):
            m.run(stop_time=0.1, record=["gain.uu"])
        with pytest.raises(SystemDefinitionError, match="listed twice"):
            m.run(stop_time=0.1, record=["gain.u", "gain.u"])
        with pytest.raises(SystemDefinitionError, match="needs an output_file"):
            m.run(stop_time=0.1, keep_in_memory=False)
        with pytest.raises(SystemDefinitionError, match="start value 'gain.q'"):
            m.run(stop_time=0.1, start_values={"gain.q": 1.0})
        with pytest.raises(SystemDefinitionError, match="start value 'gain.q'"):
            m.setup({"gain.q": 1.0})
    with pytest.raises(SystemDefinitionError, match="String"):
        Master(_three(toys, [])).run(stop_time=0.1, record=["counter.tag"])
    assert spy["instantiate"] == []


def test_connect_parsing():
    assert connect(" plant.x ->controller.x ") == Connection("plant.x", "controller.x")
    assert connect("a.b.c -> d.e") == Connection("a.b.c", "d.e")  # variable names may have dots
    for bad in ["plant.x > controller.x", "plantx -> controller.x", "a.x -> b.y -> c.z",
                "a. -> b.y"]:
        with pytest.raises(SystemDefinitionError, match="cannot parse connection"):
            connect(bad)
    assert str(Connection("a.y", "b.u")) == "a.y -> b.u"


def test_connections_given_as_strings(toys):
    system = System(loop_system(toys).fmus, ["integrator.x -> gain.x", "gain.u -> integrator.u"])
    res = simulate_system(system, stop_time=10 * H, step_size=H)
    np.testing.assert_allclose(res["integrator.x"], X0 * (1 - G * H) ** np.arange(11), atol=1e-12)


# ------------------------------------------------------------------------------ failures


def test_failure_mid_run_names_instance_and_time_and_frees_everything(toys, spy):
    # counter raises in do_step at t = 0.5: fmi2DoStep returns fatal
    system = loop_system(toys, FmuSpec(toys["counter"], "counter", {"fail_at": 0.5}),
                         FmuSpec(toys["counter"], "sibling"))
    master = Master(system)
    with pytest.raises(CoSimulationError) as err:
        master.run(stop_time=1.0, step_size=0.1)
    e = err.value
    assert "instance 'counter'" in str(e) and "fmi2DoStep" in str(e) and "t=0.5" in str(e)
    assert (e.instance, e.function, e.status, e.time, e.step) == ("counter", "fmi2DoStep", 4,
                                                                   0.5, 5)
    assert sorted(spy["instantiate"]) == ["counter", "gain", "integrator", "sibling"]
    # every other FMU is terminated and freed; after fmi2Fatal, FMI 2.0 forbids any further
    # call to that FMU's instances (and freeing a pythonfmu instance whose Python code raised
    # crashes the interpreter later), so "counter" and "sibling" are left alone
    assert sorted(spy["terminate"]) == ["gain", "integrator"]
    assert sorted(spy["fmi2FreeInstance"]) == ["gain", "integrator"]
    assert master.closed
    with pytest.raises(RuntimeError, match="closed"):
        master.run(stop_time=1.0, step_size=0.1)
    master.close()  # idempotent
    assert len(spy["fmi2FreeInstance"]) == 2


def test_discard_mid_run_frees_every_instance(toys, spy):
    # do_step returning False: fmi2DoStep returns discard; the instance can still be freed
    system = loop_system(toys, FmuSpec(toys["counter"], "counter", {"discard_at": 0.3}),
                         FmuSpec(toys["counter"], "sibling"))
    with pytest.raises(CoSimulationError) as err:
        simulate_system(system, stop_time=1.0, step_size=0.1, coupling="jacobi")
    e = err.value
    assert (e.instance, e.function, e.status, e.step) == ("counter", "fmi2DoStep", 2, 3)
    assert "status 2 (discard)" in str(e) and "t=0.3 " in str(e)  # the decimal grid: 3/10
    assert sorted(spy["fmi2FreeInstance"]) == ["counter", "gain", "integrator", "sibling"]
    assert sorted(spy["terminate"]) == ["gain", "integrator", "sibling"]  # not the failed one


def test_failure_during_initialisation(toys, spy):
    system = System([FmuSpec(toys["integrator"], "integrator"),
                     FmuSpec(toys["counter"], "counter", {"fail_in_init": True})])
    master = Master(system)
    with pytest.raises(CoSimulationError) as err:
        master.run(stop_time=1.25, step_size=0.1, start_time=0.25)
    e = err.value
    assert (e.instance, e.function, e.time, e.step) == ("counter", "fmi2ExitInitializationMode",
                                                        0.25, None)
    assert "during initialisation at t=0.25" in str(e)
    assert spy["fmi2FreeInstance"] == ["integrator"] and spy["terminate"] == ["integrator"]
    assert master.closed


def test_failure_message_carries_the_fmu_log_with_debug_logging(toys, spy):
    system = System([FmuSpec(toys["counter"], "counter", {"fail_at": 0.2})])
    messages = []
    with pytest.raises(CoSimulationError) as err:
        simulate_system(system, stop_time=1.0, step_size=0.1, debug_logging=True,
                        logger=lambda *m: messages.append(m))
    assert "MasterToyCounter failure requested at t=0.2" in str(err.value)
    # the model's reason only, not pythonfmu's report around it
    assert "PyObject_CallMethod" not in str(err.value) and "\n" not in str(err.value)
    assert any(m[0] == "counter" and m[1] == 4 for m in messages)
    assert spy["fmi2FreeInstance"] == []  # fatal: never called again
    # without logging the text is lost, and the error says how to get it
    with pytest.raises(CoSimulationError, match="debug_logging=True"):
        simulate_system(system, stop_time=1.0, step_size=0.1)


def test_failure_during_instantiation_frees_the_earlier_instances(toys, spy, monkeypatch):
    original = FMU2Slave.instantiate
    count = {"n": 0}

    def failing(self, *args, **kwargs):
        count["n"] += 1
        if count["n"] == 2:
            raise Exception("Failed to instantiate model")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(FMU2Slave, "instantiate", failing)
    with pytest.raises(CoSimulationError, match="instance 'gain'.*fmi2Instantiate"):
        simulate_system(loop_system(toys), stop_time=0.1)
    assert spy["fmi2FreeInstance"] == ["integrator"]


def test_close_terminates_and_frees(toys, spy):
    with Master(loop_system(toys)) as m:
        m.run(stop_time=5 * H, step_size=H)
        assert m.instance_names == ["integrator", "gain"]
        assert m.outputs("integrator") == ["x", "steps"]
    assert sorted(spy["terminate"]) == ["gain", "integrator"]
    assert sorted(spy["fmi2FreeInstance"]) == ["gain", "integrator"]
    assert m.closed


# ------------------------------------------------------------------------------ recording, CSV


def test_recording_selection_and_dtypes(toys):
    system = loop_system(toys, FmuSpec(toys["counter"], "counter"))
    res = simulate_system(system, stop_time=3 * H, step_size=H)
    assert res.dtype.names == ("time", "integrator.x", "integrator.steps", "gain.u",
                               "counter.t_seen", "counter.n", "counter.n_echo", "counter.even",
                               "counter.b_echo")
    assert res.dtype["counter.n"] == np.float64 and res.dtype["counter.even"] == np.bool_
    # a selection, in the given order, may include non-outputs (parameters, inputs)
    record = ["gain.u", "counter.even", "integrator.x", "gain.g", "integrator.u"]
    sel = simulate_system(system, stop_time=3 * H, step_size=H, record=record)
    assert sel.dtype.names == ("time", *record)
    for name in ("gain.u", "counter.even", "integrator.x"):
        assert np.array_equal(sel[name], res[name])
    assert np.all(sel["gain.g"] == G)
    # the integrator's input after step k is what it integrated over step k: u_{k-1}
    assert np.array_equal(sel["integrator.u"][1:], res["gain.u"][:-1])
    only_time = simulate_system(system, stop_time=3 * H, step_size=H, record=[])
    assert only_time.dtype.names == ("time",) and len(only_time) == 4


def test_csv_round_trip_and_chunked_streaming(toys, tmp_path):
    system = loop_system(toys, FmuSpec(toys["counter"], "counter", {"offset": 1}))
    n = 100
    path = tmp_path / "run.csv"
    res = simulate_system(system, stop_time=n * H, step_size=H, output_file=path, chunk_rows=16)
    lines = path.read_text().splitlines()
    assert lines[0] == ('"time","integrator.x","integrator.steps","gain.u","counter.t_seen",'
                        '"counter.n","counter.n_echo","counter.even","counter.b_echo"')
    assert len(lines) == n + 2
    back = read_csv(path, dtype=res.dtype)
    assert back.dtype == res.dtype
    for name in res.dtype.names:
        assert np.array_equal(back[name], res[name]), name  # bit-exact (%.17g)
    # every column float64 without a dtype; fmpy's reader reads it too
    assert read_csv(path).dtype["counter.even"] == np.float64
    from fmpy.util import read_csv as fmpy_read_csv
    assert np.array_equal(fmpy_read_csv(str(path))["integrator.x"], res["integrator.x"])

    # streaming only (flat memory): tiny chunks, same file content
    path2 = tmp_path / "streamed.csv"
    for chunk_rows in (1, 7, n + 1, 10 * n):
        out = simulate_system(system, stop_time=n * H, step_size=H, output_file=path2,
                              keep_in_memory=False, chunk_rows=chunk_rows)
        assert out is None
        assert path2.read_text() == path.read_text(), chunk_rows

    path3 = tmp_path / "written.csv"
    write_csv(path3, res)
    assert path3.read_text() == path.read_text()


# ------------------------------------------------------------------------------ reuse


def test_reuse_with_reset_gives_identical_results(toys, spy):
    n = 50
    with Master(loop_system(toys)) as m:
        first = m.run(stop_time=n * H, step_size=H)
        second = m.run(stop_time=n * H, step_size=H)
        assert np.array_equal(first, second)
        assert sorted(spy["reset"]) == ["gain", "integrator"]
        # a per-run override, then back: the spec start values are re-applied after fmi2Reset
        # (pythonfmu's reset re-runs __init__, which would restore x0 = 1, g = 1)
        other = m.run(stop_time=n * H, step_size=H, start_values={"gain.g": 3.0})
        np.testing.assert_allclose(other["integrator.x"], X0 * (1 - 3.0 * H) ** np.arange(n + 1),
                                   rtol=0, atol=1e-12)
        third = m.run(stop_time=n * H, step_size=H)
        assert np.array_equal(first, third)
        # setup() overrides persist over runs
        m.setup({"integrator.x0": 5.0})
        a = m.run(stop_time=n * H, step_size=H)
        b = m.run(stop_time=n * H, step_size=H, coupling="jacobi")
        c = m.run(stop_time=n * H, step_size=H)
        assert a["integrator.x"][0] == 5.0 and b["integrator.x"][0] == 5.0
        assert np.array_equal(a, c)
        assert len(spy["instantiate"]) == 2  # extracted and instantiated once
    assert len(spy["fmi2FreeInstance"]) == 2


# ------------------------------------------------------------------------------ Integer, Boolean


def test_integer_and_boolean_connections(toys):
    system = System(
        [FmuSpec(toys["counter"], "a", {"offset": 3}), FmuSpec(toys["counter"], "b")],
        [connect("a.n -> b.n_in"), connect("a.even -> b.b_in")])
    n = 20
    k = np.arange(n + 1)
    res = simulate_system(system, stop_time=n * 0.1, step_size=0.1)
    assert np.array_equal(res["a.n"], 3 + k)
    assert np.array_equal(res["b.n"], k)  # two instances of one FMU are independent
    # Gauss-Seidel a-first: b samples a's fresh outputs
    assert np.array_equal(res["b.n_echo"], 3 + k)
    assert np.array_equal(res["b.b_echo"], (3 + k) % 2 == 0)
    assert res["b.b_echo"].dtype == np.bool_
    # Jacobi: one sample behind
    jac = simulate_system(system, stop_time=n * 0.1, step_size=0.1, coupling="jacobi")
    assert np.array_equal(jac["b.n_echo"][1:], 3 + k[:-1])
    assert np.array_equal(jac["b.b_echo"][1:], (3 + k[:-1]) % 2 == 0)


def test_logging_logger_receives_fmu_messages(toys, caplog):
    system = System([FmuSpec(toys["counter"], "counter", {"fail_at": 0.1})])
    log = logging.getLogger("test_master.fmu")
    with caplog.at_level(logging.INFO, logger="test_master.fmu"):
        with pytest.raises(CoSimulationError):
            simulate_system(system, stop_time=1.0, step_size=0.1, logger=log, debug_logging=True)
    assert any(r.levelno == logging.CRITICAL and "[counter]" in r.getMessage()
               for r in caplog.records)


def test_fmi_call_logger_sees_the_documented_sequence(toys):
    calls = []
    simulate_system(loop_system(toys), stop_time=2 * H, step_size=H,
                    fmi_call_logger=calls.append)
    names = [c.split("(")[0] for c in calls]
    integrator_reads = ["fmi2GetReal", "fmi2GetInteger"]  # x, steps
    step = (["fmi2SetReal", "fmi2DoStep", *integrator_reads]  # integrator, first in order
            + ["fmi2SetReal", "fmi2DoStep", "fmi2GetReal"])  # gain, from the fresh x
    assert names == (
        ["fmi2Instantiate"] * 2
        + ["fmi2SetupExperiment", "fmi2SetReal"] * 2  # start values x0, g
        + ["fmi2EnterInitializationMode"] * 2
        + integrator_reads + ["fmi2GetReal"]  # initial outputs
        + ["fmi2SetReal", *integrator_reads, "fmi2SetReal", "fmi2GetReal"]  # propagation
        + ["fmi2ExitInitializationMode"] * 2
        + integrator_reads + ["fmi2GetReal"]  # row 0
        + step * 2
        + ["fmi2Terminate"] * 2
        + ["fmi2FreeInstance"] * 2)
    assert "doStep" not in " ".join(calls[:names.index("fmi2DoStep")])
    do_steps = [c for c in calls if c.startswith("fmi2DoStep")]
    assert "currentCommunicationPoint=0.0," in do_steps[0]
    assert f"currentCommunicationPoint={H}," in do_steps[2]


# ------------------------------------------------------------------------------ without FMUs


def _description(*variables):
    """A stand-in for FMPy's ModelDescription: what tdpa.master.system reads of it."""
    from types import SimpleNamespace

    return SimpleNamespace(fmiVersion="2.0", coSimulation=SimpleNamespace(modelIdentifier="m"), guid="g",
                           modelVariables=[SimpleNamespace(name=n, causality=c, variability="continuous",
                                                           initial=None, type=t, valueReference=vr)
                                           for vr, (n, c, t) in enumerate(variables)])


def test_the_system_definition_is_checked_from_model_descriptions_alone():
    """tdpa.master.system needs no FMU file: every check runs on the model descriptions."""
    from tdpa.master.system import Definition

    descriptions = {
        "plant": _description(("x", "output", "Real"), ("f", "input", "Real"), ("k", "parameter", "Real"),
                              ("n", "output", "Integer")),
        "ctrl": _description(("x", "input", "Real"), ("f", "output", "Real"), ("on", "parameter", "Boolean"),
                             ("mode", "parameter", "Enumeration")),
    }

    def read(path, validate):
        return descriptions[Path(path).stem]

    good = System([FmuSpec("plant.fmu", "plant", {"k": 9e4}), FmuSpec("ctrl.fmu", "ctrl", {"on": 1})],
                  ["plant.x -> ctrl.x", "ctrl.f -> plant.f"])
    d = Definition(good, read_description=read)
    assert [i.name for i in d.instances] == ["plant", "ctrl"]
    # one group per (source, target, type): plant.x -> ctrl.x and ctrl.f -> plant.f
    assert d.groups == {(0, 1, "Real"): [(0, 0)], (1, 0, "Real"): [(1, 1)]}
    assert d.default_record() == ["plant.x", "plant.n", "ctrl.f"]
    plan = d.plan(stop_time=0.01, step_size=1e-3, start_time=0.0, coupling="jacobi", order=None,
                  record=None, output_file=None, keep_in_memory=True, chunk_rows=16,
                  start_values={"plant.k": 7e4}, overrides={})
    assert plan.grid.n_steps == 10 and plan.grid.times(0, 11).tolist() == [k / 1000 for k in range(11)]
    assert plan.start_values[(0, "k")][1] == 7e4 and plan.start_values[(1, "on")][1] is True
    assert plan.dtype.names == ("time", "plant.x", "plant.n", "ctrl.f")
    bad = System([FmuSpec("plant.fmu", "plant", {"k": "stiff"}), FmuSpec("ctrl.fmu", "ctrl", {"mode": 1})],
                 ["plant.n -> ctrl.x", "plant.x -> ctrl.f"])
    with pytest.raises(SystemDefinitionError) as err:
        Definition(bad, read_description=read)
    assert len(err.value.problems) == 4, err.value.problems
    msg = str(err.value)
    assert "type mismatch" in msg and "'ctrl.f' is not an input" in msg
    assert "'stiff' is not a valid Real" in msg and "type Enumeration" in msg  # no Enumeration support


def test_results_csv_floats_are_the_shortest_round_trip_repr(toys, tmp_path):
    system = loop_system(toys)
    path = tmp_path / "run.csv"
    res = simulate_system(system, stop_time=30 * H, step_size=H, output_file=path)
    text = path.read_text()
    times = [line.split(",")[0] for line in text.splitlines()[1:]]
    assert times[:4] == ["0.0", "0.01", "0.02", "0.03"] and times[-1] == "0.3"
    for line in text.splitlines()[1:]:
        for cell in line.split(","):
            assert cell == repr(float(cell)), cell  # never 0.0030000000000000001
    assert np.array_equal(read_csv(path, dtype=res.dtype), res)


# ------------------------------------------------------------------------------ names, result size


def test_one_name_parser_for_the_master_the_command_line_and_sweeps():
    """tdpa.master.system.split_name is the one "instance.variable" parser: the master (dotted FMI
    variable names allowed), the scenarios' --set (this loop's instances, no dots) and a sweep's
    names (--grid/--point/--list) all use it, with one-line messages naming the name."""
    from tdpa.master.system import VariableNameError, split_name
    from tdpa.scenarios import StartValueError
    from tdpa.scenarios import split_name as loop_split
    from tdpa.sweep import SweepDefinitionError, parse_point

    assert split_name(" a.b.c ") == ("a", "b.c")
    assert split_name("plant.k_wall", ["controller", "plant"], dotted=False) == ("plant", "k_wall")
    for bad in ["eps", "plant.", ".eps", "", None, 3]:
        with pytest.raises(VariableNameError, match="is not instance.variable") as err:
            split_name(bad)
        assert "\n" not in str(err.value) and repr(bad.strip() if isinstance(bad, str) else bad) in str(err.value)
    with pytest.raises(VariableNameError, match=r"^'plant\.a\.b' is not instance\.variable \(e\.g\. x\.y\)$"):
        split_name("plant.a.b", dotted=False, example="x.y")
    with pytest.raises(VariableNameError,
                       match=r"^'robot\.eps': unknown instance 'robot'; the instances are controller, plant$"):
        split_name("robot.eps", ("controller", "plant"))
    # the loop's and the sweep's rules are this one function's (dotted=False, INSTANCES)
    for name in ["eps", "plant.", "plant.a.b", " plant.k_wall ", "controller.eps"]:
        try:
            want = split_name(name, dotted=False)
        except VariableNameError:
            with pytest.raises(StartValueError, match="is not instance.variable"):
                loop_split(name)
            with pytest.raises(SweepDefinitionError, match="must be instance.variable"):
                parse_point(f"{name}=1")
        else:
            assert loop_split(name) == want
            assert parse_point(f"{name}=1") == {name.strip(): 1}
    with pytest.raises(StartValueError, match="unknown instance 'robot'; the instances are controller, plant"):
        loop_split("robot.eps")


def test_master_problems_name_a_malformed_name(toys):
    with Master(loop_system(toys)) as m:
        with pytest.raises(SystemDefinitionError, match=r"^record 'gainu' is not instance\.variable$"):
            m.run(stop_time=0.1, record=["gainu"])
        with pytest.raises(SystemDefinitionError, match=r"^start value 'gain' is not instance\.variable$"):
            m.run(stop_time=0.1, start_values={"gain": 1.0})
    with pytest.raises(SystemDefinitionError, match=r"cannot parse connection 'plantx -> c\.x': 'plantx' is not"):
        connect("plantx -> c.x")


def test_a_result_too_large_for_memory_is_refused_before_any_fmu_is_instantiated(toys, spy, tmp_path):
    """stop_time = 1e9 s at 1 ms would preallocate 1e12 rows: a SystemDefinitionError naming the
    stop time, the steps and the bytes (and the way out, streaming to CSV), not NumPy's
    _ArrayMemoryError after the FMUs are up."""
    from tdpa.master import system as system_mod

    with Master(loop_system(toys)) as m:
        with pytest.raises(SystemDefinitionError) as err:
            m.run(stop_time=1e9, step_size=1e-3)
        msg = str(err.value)
        assert "\n" not in msg and msg.startswith("stop_time=1000000000.0: 1000000000000 steps of 0.001 s")
        assert "bytes" in msg and "GiB" in msg and "keep_in_memory=False" in msg
        assert spy["instantiate"] == []
        # the limit is on the allocation: streaming allocates one chunk, which must fit too
        with pytest.raises(SystemDefinitionError, match=r"^chunk_rows=10000000000000: a chunk of"):
            m.run(stop_time=1e9, step_size=1e-3, output_file=tmp_path / "r.csv", keep_in_memory=False,
                  chunk_rows=10**13)
        # at the limit it runs
        row = m.run(stop_time=0.0).dtype.itemsize
        old = system_mod.MAX_RESULT_BYTES
        try:
            system_mod.MAX_RESULT_BYTES = 11 * row
            assert len(m.run(stop_time=1.0, step_size=0.1)) == 11
            with pytest.raises(SystemDefinitionError, match="12 rows"):
                m.run(stop_time=1.1, step_size=0.1)
        finally:
            system_mod.MAX_RESULT_BYTES = old
