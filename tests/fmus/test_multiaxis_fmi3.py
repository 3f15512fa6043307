"""The 3-axis controller as an FMI 3.0 FMU with its ports as arrays of 3: fmpy reads the arrays,
their values equal the M-port core bit for bit through fmi3GetFloat64 / fmi3SetFloat64 (both PO
modes, refused samples), a call whose nValues is not what its value references hold is refused
and changes nothing, and fmusim runs it from a clean environment with array start values."""
from __future__ import annotations

import csv
import math
import subprocess
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave
from multiaxis_cases import random_samples
from tdpa.build.multiaxis import MULTIAXIS_FMI3_NAME
from tdpa.fmu_src import tdpa_multiaxis_core as ma

AXES = ("x", "y", "z")
PORTS = ("v", "f_ve", "f_hc", "f_reset_noise")
ARRAYS_OUT = ("f_out", "f_pc", "alpha", "E_obs_axis")
SCALARS_OUT = ("E_obs", "E_pc", "E_undelivered")
H = 1e-3
FMUSIM = Path("/work/shared/tools/fmi-hosts/bin/fmusim")


@pytest.fixture(scope="module")
def fmu(built_multiaxis_fmus):
    if MULTIAXIS_FMI3_NAME not in built_multiaxis_fmus:
        pytest.skip("no C compiler: tdpa build did not build the FMI 3.0 3-axis controller")
    return built_multiaxis_fmus[MULTIAXIS_FMI3_NAME]


class Instance:
    """One FMI 3.0 instance through fmpy's FMU3Slave, variables by name; statuses as fmpy raises them."""

    def __init__(self, path: Path, parameters: dict):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.kind = {v.name: v.type for v in self.md.modelVariables}
        self.slave = FMU3Slave(guid=self.md.guid, unzipDirectory=extract(str(path)),
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="i")
        self.slave.instantiate()
        self.slave.enterInitializationMode(startTime=0.0)
        for name, value in parameters.items():
            setter = {"Float64": self.slave.setFloat64, "Int32": self.slave.setInt32,
                      "Boolean": self.slave.setBoolean}[self.kind[name]]
            setter([self.vr[name]], [value])
        self.slave.exitInitializationMode()

    def outputs(self) -> dict:
        got = self.slave.getFloat64([self.vr[n] for n in ARRAYS_OUT + SCALARS_OUT], nValues=15)
        out = {f"{'E_obs' if n == 'E_obs_axis' else n}_{a}": got[3 * i + j]
               for i, n in enumerate(ARRAYS_OUT) for j, a in enumerate(AXES)}
        out.update(zip(SCALARS_OUT, got[12:], strict=True))
        out["reset_count"] = self.slave.getInt32([self.vr["reset_count"]])[0]
        out["reset_active"] = self.slave.getBoolean([self.vr["reset_active"]])[0]
        return out

    def free(self):
        self.slave.terminate()
        self.slave.freeInstance()


def test_fmpy_reads_the_ports_as_arrays_of_3(fmu):
    md = read_model_description(str(fmu))
    dims = {v.name: [int(d.start) for d in v.dimensions] for v in md.modelVariables}
    assert all(dims[n] == [3] for n in PORTS + ARRAYS_OUT)
    assert all(dims[n] == [] for n in SCALARS_OUT + ("reset_count", "reset_active", "po_mode", "time"))
    assert float(md.coSimulation.fixedInternalStepSize) == 0.001


@pytest.mark.parametrize("parameters", [{"reset_enabled": True, "eps": 0.5, "f_max": 20.0},
                                        {"po_mode": 1, "reset_enabled": True, "pairing": 1, "tau": 0.003}])
def test_the_arrays_carry_the_cores_numbers_bit_for_bit(fmu, parameters):
    inst = Instance(fmu, parameters)
    params = ma.MultiAxisParams(**parameters).validate()
    state = ma.initial_state(params, 3)
    assert inst.outputs() == ma.initial_outputs(state).as_fmu_outputs()
    refused = 0
    t = 0.0
    for k, sample in enumerate(random_samples(41 + len(parameters), 500)):
        inst.slave.setFloat64([inst.vr[n] for n in PORTS], [sample[f"{n}_{a}"] for n in PORTS for a in AXES])
        vectors = {n: [sample[f"{n}_{a}"] for a in AXES] for n in PORTS}
        try:
            state, out = ma.multiaxis_step(params, state, dt=H, **vectors)
        except ma.PassivityInputError:
            with pytest.raises(Exception, match=r"status 2 \(discard\)"):
                inst.slave.doStep(t, H)
            refused += 1
            continue
        inst.slave.doStep(t, H)
        t = (k + 1 - refused) * H
        got, want = inst.outputs(), out.as_fmu_outputs()
        assert all(got[n] == want[n] and math.copysign(1, got[n]) == math.copysign(1, want[n]) for n in want), k
    assert refused > 0
    inst.free()


def test_a_wrong_nvalues_is_refused_and_changes_nothing(fmu):
    inst = Instance(fmu, {})
    vr = [inst.vr["v"], inst.vr["E_obs"]]
    inst.slave.setFloat64([inst.vr["v"]], [0.1, 0.2, 0.3])
    with pytest.raises(Exception, match=r"status 3 \(error\)"):
        inst.slave.setFloat64(vr, [9.0, 9.0])  # 2 values for 4
    with pytest.raises(Exception, match=r"status 3 \(error\)"):
        inst.slave.getFloat64(vr, nValues=2)
    assert list(inst.slave.getFloat64([inst.vr["v"]], nValues=3)) == [0.1, 0.2, 0.3]
    assert len(inst.slave.getFloat64(vr, nValues=4)) == 4
    inst.free()


@pytest.mark.skipif(not FMUSIM.exists(), reason="no fmusim in /work/shared/tools/fmi-hosts/bin")
def test_fmusim_from_a_clean_environment_with_array_start_values(fmu, tmp_path):
    """Constant ports given as array start values (an environment that generates energy on every
    axis): fmusim's recording of every output equals the core's, to the digits of its CSV."""
    v, f_ve = [0.1, -0.2, 0.05], [-30.0, 40.0, -5.0]
    starts = {"v": v, "f_ve": f_ve, "f_max": [20.0]}
    args = [x for name, values in starts.items() for x in ("--start-value", name, " ".join(map(repr, values)))]
    done = subprocess.run([str(FMUSIM), "--interface-type", "cs", "--output-interval", repr(H), "--stop-time", "0.05",
                           "--log-level", "warning", *args, "--output-file", str(tmp_path / "sim.csv"), str(fmu)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env={"PATH": "/usr/bin:/bin", "HOME": str(Path.home())})
    assert done.returncode == 0 and not done.stderr.strip(), done.stdout + done.stderr
    rows = list(csv.DictReader((tmp_path / "sim.csv").open()))
    params = ma.MultiAxisParams(f_max=20.0).validate()
    state = ma.initial_state(params, 3)
    want = [ma.initial_outputs(state).as_fmu_outputs()]
    for _ in range(len(rows) - 1):
        state, out = ma.multiaxis_step(params, state, v=v, f_ve=f_ve, dt=H)
        want.append(out.as_fmu_outputs())
    assert len(rows) == 51
    for row, w in zip(rows, want, strict=True):  # an array is one column of space-separated values
        for n in ARRAYS_OUT:
            values = [float(x) for x in row[n].split()]
            key = "E_obs" if n == "E_obs_axis" else n
            assert values == pytest.approx([w[f"{key}_{a}"] for a in AXES], rel=1e-14, abs=1e-300), (row["time"], n)
        assert float(row["E_pc"]) == pytest.approx(w["E_pc"], rel=1e-14, abs=1e-300)
    alphas = [float(r["alpha"].split()[0]) for r in rows]
    f_out = [float(x) for r in rows for x in r["f_out"].split()]
    assert max(alphas) > 0 and max(abs(f) for f in f_out) == 20.0  # the PC acted, and was clipped
