"""The 3-axis FMUs (the pythonfmu ones, the native C controller and plant) in the C hosts, run from a
clean environment: the FMU Compliance Checker passes them with 0 warnings and 0 errors, and it and
fmusim give the cores' numbers."""
from __future__ import annotations

import re

import numpy as np
import pytest
from multiaxis_cases import AXES, PLANT_F_CMD, N, controller_core_rows, controller_inputs, plant_core_rows
from tdpa.build.common import MULTIAXIS_FMU_NAMES
from tdpa.build.multiaxis import BLOCKS_NATIVE_NAME, MULTIAXIS_NATIVE_NAME
from test_c_hosts import FMUCHECK, FMUSIM, H, needs_fmucheck, needs_fmusim, read_csv, run_clean, write_inputs

NAMES = (*MULTIAXIS_FMU_NAMES, MULTIAXIS_NATIVE_NAME, BLOCKS_NATIVE_NAME)
PLANTS = ("ExcaliburBlocks", BLOCKS_NATIVE_NAME)


@pytest.fixture(scope="module")
def models(built_multiaxis_fmus):
    return built_multiaxis_fmus["PassivityController3"].parent


def _fmu(models, name):
    path = models / f"{name}.fmu"
    if not path.exists():
        pytest.skip(f"no C compiler: tdpa build did not build {name}")
    return path


def assert_host_equals(host: dict, core: dict) -> None:
    """Equal to 1e-9 of each column's scale: a host interpolates the input file, which moves an
    input in its last bits, and the PO's sums cancel (a PO near 0 has few significant digits)."""
    assert len(host["time"]) == len(next(iter(core.values())))
    for name, values in core.items():
        scale = max(1.0, float(np.max(np.abs(values))))
        assert np.max(np.abs(host[name] - values)) <= 1e-9 * scale, name


@needs_fmucheck
@pytest.mark.parametrize("name", NAMES)
def test_fmucheck_passes_and_gives_the_cores_numbers(models, name, tmp_path):
    if name not in PLANTS:
        inputs, core, steps = controller_inputs(), controller_core_rows({}), N
    else:
        inputs, core, steps = {f"f_cmd_{a}": PLANT_F_CMD[a] for a in AXES}, plant_core_rows({}), 300
    csv_in = write_inputs(tmp_path / "in.csv", inputs)
    (tmp_path / "unpacked").mkdir()
    done = run_clean([FMUCHECK, "-h", H, "-s", repr(steps * H), "-n", 0, "-l", 3, "-i", csv_in,
                      "-o", tmp_path / "check.csv", "-t", tmp_path / "unpacked", _fmu(models, name)], cwd=tmp_path)
    text = done.stdout + done.stderr
    assert done.returncode == 0, text[-3000:]
    assert re.search(r"Checker reported:\s+0 Warning\(s\)\s+0 Error\(s\)", text), text[-3000:]
    assert_host_equals(read_csv(tmp_path / "check.csv"), core)


@needs_fmusim
@pytest.mark.parametrize("name, start", [("PassivityController3", {"po_mode": 1, "reset_enabled": True}),
                                         (MULTIAXIS_NATIVE_NAME, {"po_mode": 1, "reset_enabled": True}),
                                         (MULTIAXIS_NATIVE_NAME, {"reset_enabled": True, "f_max": 3.0}),
                                         ("ExcaliburBlocks", {"k_wall": 70e3, "x0_z": 0.001}),
                                         (BLOCKS_NATIVE_NAME, {"k_wall": 70e3, "x0_z": 0.001})])
def test_fmusim_from_a_clean_environment_gives_the_cores_numbers(models, name, start, tmp_path):
    if name not in PLANTS:
        inputs, core, steps = controller_inputs(), controller_core_rows(start), N
    else:
        inputs, core, steps = {f"f_cmd_{a}": PLANT_F_CMD[a] for a in AXES}, plant_core_rows(start), 300
    csv_in = write_inputs(tmp_path / "in.csv", inputs)
    values = [x for k, v in start.items() for x in ("--start-value", k, str(v).lower())]
    done = run_clean([FMUSIM, "--interface-type", "cs", "--output-interval", H, "--stop-time", repr(steps * H),
                      "--log-level", "warning", "--input-file", csv_in, *values, "--output-file", tmp_path / "sim.csv",
                      _fmu(models, name)], cwd=tmp_path)
    assert done.returncode == 0 and not done.stderr.strip(), done.stdout + done.stderr
    host = read_csv(tmp_path / "sim.csv")
    assert_host_equals(host, core)
    defaults = controller_core_rows({}) if name not in PLANTS else plant_core_rows({})
    assert any(not np.array_equal(core[k], defaults[k]) for k in core)  # the start values reached the FMU
