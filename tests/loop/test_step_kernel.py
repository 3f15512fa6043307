"""The master's C stepping kernel against its Python loop: the same FMI calls, so bit-identical
results in both couplings, in memory and streamed to CSV, and the same error naming the first
failing call's instance, function, status and time."""
from __future__ import annotations

import pytest
from tdpa import experiments
from tdpa.loop import loop_fmu_files
from tdpa.master import kernel as step_kernel
from tdpa.master.run import CoSimulationError, Master
from tdpa.scenarios import SCENARIOS


@pytest.fixture(scope="module")
def loop_files(built_fmus):
    models = built_fmus["ExcaliburWall"].parent
    files = loop_fmu_files(models, "native")
    if not files["controller"].exists() or step_kernel.kernel_library() is None:
        pytest.skip("no C compiler on this machine: no native controller and no kernel")
    return files


def run(files, stepping, *, start_values=None, **kw):
    system = experiments.loop_system(files, start_values)
    with Master(system, stepping=stepping, debug_logging=True) as master:
        result = master.run(order=["plant", "controller"], **kw)
        assert master.last_stepping == stepping
    return result


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_kernel_and_python_loop_give_the_same_bits(loop_files, coupling):
    start_values = dict(SCENARIOS["fig6"].start_values)
    py = run(loop_files, "python", start_values=start_values, stop_time=0.4, coupling=coupling)
    c = run(loop_files, "kernel", start_values=start_values, stop_time=0.4, coupling=coupling)
    assert py.dtype == c.dtype and len(py) == 401
    assert py.tobytes() == c.tobytes()
    # the loop is a loop: contact, the PC acting, the reset firing were recorded
    assert py["plant.in_contact"].any() and (py["controller.alpha"] > 0).any()
    assert py["controller.reset_count"][-1] >= 1


def test_streamed_segments_are_the_same_csv(loop_files, tmp_path):
    out = {}
    for stepping in ("python", "kernel"):
        path = tmp_path / f"{stepping}.csv"
        assert run(loop_files, stepping, stop_time=0.3, output_file=path, keep_in_memory=False,
                   chunk_rows=37) is None
        out[stepping] = path.read_bytes()
    assert out["python"] == out["kernel"]
    assert out["kernel"].count(b"\n") == 302


def test_the_first_failing_call_is_named_alike(loop_files):
    """A wall so stiff that the controller's inputs pass its 1e100 limit at the first contact:
    both loops stop at the same controller fmi2DoStep with the same message."""
    errors = {}
    for stepping in ("python", "kernel"):
        with pytest.raises(CoSimulationError) as err:
            run(loop_files, stepping, start_values={"plant.k_wall": 1e300}, stop_time=0.1)
        errors[stepping] = err.value
    py, c = errors["python"], errors["kernel"]
    assert str(py) == str(c)
    assert (c.instance, c.function, c.status) == ("controller", "fmi2DoStep", 2)
    assert 0.0 < c.time < 0.1 and c.time == py.time and c.step == py.step
    assert "beyond the input limit" in str(c)


def test_a_call_logger_keeps_the_python_loop(loop_files):
    system = experiments.loop_system(loop_files)
    lines = []
    with Master(system, fmi_call_logger=lines.append) as master:
        master.run(stop_time=0.002)
        assert master.last_stepping == "python" and any("fmi2DoStep" in x for x in lines)
    with Master(system, fmi_call_logger=lines.append, stepping="kernel") as master:
        with pytest.raises(RuntimeError, match="stepping='kernel' cannot be used"):
            master.run(stop_time=0.002)


def test_stepping_is_checked():
    with pytest.raises(ValueError, match="stepping = 'fast'"):
        Master(None, stepping="fast")
