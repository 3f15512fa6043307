"""The teleoperator's FMUs in the C hosts from a clean environment: fmuCheck reports 0 warnings and
0 errors and simulates each with its defaults, fmusim with start values, both equal to the FMU's
core run on the same inputs (helpers from ``test_c_hosts.py``)."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
from tdpa.build import pyhost
from tdpa.build.common import TELEOP_FMU_NAMES
from tdpa.fmu_src import tdpa_channel_core as channel_core
from tdpa.fmu_src import tdpa_slave_core as slave_core
from tdpa.fmu_src import tdpa_twoport_core as twoport_core
from test_c_hosts import (
    FMUCHECK,
    FMUSIM,
    H,
    _outputs,
    assert_equal_to_tol,
    machine_problem,
    needs_fmucheck,
    needs_fmusim,
    read_csv,
    run_clean,
    write_inputs,
)

STEPS = 150


def _inputs():
    k = range(STEPS)
    return {
        "TwoPortController": {"v": [0.1 * math.sin(0.05 * n) for n in k], "f": [-5.0 * math.cos(0.03 * n) for n in k],
                              "E_peer_recv": [2e-5 * n if n % 7 else 0.0 for n in k]},
        "DelayChannel": {"v": [0.01 * n for n in k], "E_in_master": [1e-4 * n for n in k],
                         "f": [-0.02 * n for n in k], "E_in_slave": [2e-4 * n for n in k]},
        "SlaveWall": {"v_cmd": [0.1 if n < 100 else 0.0 for n in k]},
    }


START = {"TwoPortController": {"side": 1, "b_max": 0.002},
         "DelayChannel": {"delay": 0.03, "jitter": 0.01, "loss": 0.1, "seed": 5},
         "SlaveWall": {"x0": -0.005, "k_env": 20000.0}}


def core_rows(name: str, inputs: dict, start: dict) -> dict:
    """``{output: array}`` of the FMU's core on ``inputs`` (row 0 = after initialisation)."""
    columns = list(inputs)
    samples = [dict(zip(columns, values, strict=True)) for values in zip(*inputs.values(), strict=True)]
    if name == "TwoPortController":
        p = twoport_core.TwoPortParams.from_fmu_values(start).validate()
        s = twoport_core.initial_state()
        outs = [twoport_core.initial_outputs(s)]
        for u in samples:
            s, o = twoport_core.twoport_step(p, s, dt=H, **u)
            outs.append(o)
    elif name == "DelayChannel":
        p = channel_core.ChannelParams(**start).validate()
        s = channel_core.initial_state(p)
        outs = [channel_core.initial_outputs(p, s)]
        for u in samples:
            s, o = channel_core.channel_step(p, s, h=H, **u)
            outs.append(o)
    else:
        p = slave_core.SlaveParams(**start).validate()
        s = slave_core.initial_state(p)
        outs = [slave_core.outputs_of(p, s)]
        for u in samples:
            s, o = slave_core.slave_step(p, s, h=H, **u)
            outs.append(o)
    return {"time": np.arange(STEPS + 1) * H,
            **{f: np.array([float(getattr(o, f)) for o in outs]) for f in outs[0].__dataclass_fields__}}


@pytest.fixture(scope="module")
def hosts_setup(teleop_fmus, tmp_path_factory):
    reason = machine_problem(pyhost.build_python())
    if reason is not None:
        pytest.skip(reason)
    tmp = tmp_path_factory.mktemp("teleop_host_inputs")
    return teleop_fmus, {name: write_inputs(tmp / f"{name}.csv", columns) for name, columns in _inputs().items()}


@needs_fmucheck
@needs_fmusim
@pytest.mark.parametrize("name", [*TELEOP_FMU_NAMES, "TwoPortControllerNative"])
def test_fmucheck_and_fmusim_from_a_clean_environment_equal_the_core(name, hosts_setup, tmp_path):
    models, input_files = hosts_setup
    fmu, inputs = models / f"{name}.fmu", input_files[name.removesuffix("Native")]
    if not fmu.exists():
        pytest.skip("no C compiler: the native two-port controller was not built")
    stop = STEPS * H
    (tmp_path / "unpacked").mkdir()
    done = run_clean([FMUCHECK, "-h", H, "-s", repr(stop), "-n", 0, "-l", 3, "-i", inputs,
                      "-o", tmp_path / "check.csv", "-t", tmp_path / "unpacked", fmu], cwd=tmp_path)
    text = done.stdout + done.stderr
    assert done.returncode == 0, text[-3000:]
    assert re.search(r"Checker reported:\s+0 Warning\(s\)\s+0 Error\(s\)", text), text[-3000:]
    assert "0 warning(s) and error(s)" in text
    name = name.removesuffix("Native")  # the native controller equals the same core
    defaults = core_rows(name, _inputs()[name], {})
    assert_equal_to_tol(read_csv(tmp_path / "check.csv"), defaults, _outputs(fmu), STEPS + 1, name)
    start = [a for n, v in START[name].items() for a in ("--start-value", n, str(v))]
    done = run_clean([FMUSIM, "--interface-type", "cs", "--output-interval", H, "--stop-time", repr(stop),
                      "--log-level", "warning", "--input-file", inputs, *start,
                      "--output-file", tmp_path / "sim.csv", fmu], cwd=tmp_path)
    assert done.returncode == 0 and not done.stderr.strip(), done.stdout + done.stderr
    sim = read_csv(tmp_path / "sim.csv")
    assert_equal_to_tol(sim, core_rows(name, _inputs()[name], START[name]), _outputs(fmu), STEPS + 1, name)
    assert any(not (sim[c] == defaults[c]).all() for c in _outputs(fmu))  # the start values reached the FMU
