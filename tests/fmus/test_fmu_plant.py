"""The ExcaliburWall FMUs through fmpy, the pythonfmu one and the native C one as FMI 2.0
(ExcaliburWallNative) and FMI 3.0 (ExcaliburWallFMI3) alike: interface from PARAMETER_SPECS,
equality with the core, state, reset, bad inputs and parameters refused with the core's messages,
the reference result; and both FMUs in one process."""
from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import fmi2Discard, fmi2Error, fmi2OK
from fmpy.util import read_csv
from fmpy.validation import validate_fmu
from tdpa.build import reference_results
from tdpa.fmu_src import tdpa_excalibur_core as core
from tdpa.fmu_src import tdpa_fmi_glue as glue
from tdpa.fmu_src import tdpa_passivity_core as pc_core
from tdpa.master.fmi3 import as_fmi2_types

NAME = "ExcaliburWall"
NATIVE = "ExcaliburWallNative"
FMI3 = "ExcaliburWallFMI3"
REPO = Path(__file__).resolve().parents[2]
REFERENCE_CSV = REPO / "models" / NAME / "reference.csv"
SPECS = {s.name: s for s in core.PARAMETER_SPECS}
H0 = 1e-3  # the default experiment step, used for the initial measured velocity

# inputs and outputs of the FMU (name: causality, type, unit)
EXPECTED_IO = {
    "f_cmd": ("input", "Real", "N"),
    "x": ("output", "Real", "m"),
    "v": ("output", "Real", "m/s"),
    "f_ve": ("output", "Real", "N"),
    "f_hc": ("output", "Real", "N"),
    "x_true": ("output", "Real", "m"),
    "v_true": ("output", "Real", "m/s"),
    "f_applied": ("output", "Real", "N"),
    "E_actuator": ("output", "Real", "J"),
    "in_contact": ("output", "Boolean", None),
    "W_hand": ("output", "Real", "J"),
    "D_damping": ("output", "Real", "J"),
    "D_friction": ("output", "Real", "J"),
    "E_kinetic": ("output", "Real", "J"),
    "f_reset_noise": ("output", "Real", "N"),
}
OUTPUTS = tuple(n for n, (c, _, _) in EXPECTED_IO.items() if c == "output")

PARAMETER_SETS = [
    {},
    {"delay_samples": 2, "v_filter_cutoff": 150.0, "obj_enabled": True, "obj_x_start": -0.004, "obj_x_end": -0.001},
    {"encoder_resolution": 0.0, "b_wall": 50.0, "k_wall": 30e3, "n_substeps": 3},
    {"f_gravity_comp": 0.5, "gap": 0.001, "f_max": 50.0, "fc_deadband": 0.0},
]
# the outputs whose value after initialisation some parameter moves (tdpa.build.model_structure)
CALCULATED = {"x", "v", "f_ve", "f_hc", "x_true", "v_true", "E_kinetic", "f_reset_noise"}


@pytest.fixture(scope="module", params=[NAME, NATIVE, FMI3])
def fmu(built_fmus, request) -> Path:
    """Each plant FMU: the pythonfmu one, and the native ones (FMI 2.0, 3.0) tdpa build builds
    alongside."""
    path = built_fmus[NAME].parent / f"{request.param}.fmu"
    if not path.exists():
        pytest.skip("no C compiler on this machine: tdpa build did not build the native plant")
    return path


def random_f_cmd(seed: int, n: int = 250, variable_dt: bool = False) -> list[tuple]:
    """(f_cmd, h) steps: blocks of noisy holds, some beyond the 200 N actuator limit."""
    rng = np.random.default_rng(seed)
    seq = []
    while len(seq) < n:
        level = float(rng.choice([0.0, rng.normal(0.0, 30.0), rng.uniform(150.0, 260.0) * rng.choice([-1, 1])]))
        for _ in range(int(rng.integers(3, 25))):
            h = float(rng.uniform(0.5e-3, 2e-3)) if variable_dt else 1e-3
            seq.append((level + float(rng.normal(0.0, 2.0)), h))
    return seq[:n]


def params_of(parameters: dict):
    return core.ExcaliburParams.from_fmu_values(parameters).validate()


def core_outputs(parameters: dict, seq, state=None) -> list[dict]:
    p = params_of(parameters)
    s = core.initial_state(p, H0) if state is None else state
    outs = []
    for f_cmd, h in seq:
        s, _ = core.plant_step(p, s, f_cmd=f_cmd, h=h)
        outs.append(reference_results.plant_outputs(p, s))
    return outs


def fmu_outputs(inst, seq, t0: float = 0.0) -> list[dict]:
    t = t0
    outs = []
    for f_cmd, h in seq:
        inst.set({"f_cmd": f_cmd})
        assert inst.step(t, h) == fmi2OK, inst.messages
        t += h
        outs.append(inst.get(OUTPUTS))
    return outs


def assert_same(got: list[dict], expected: list[dict]) -> None:
    assert len(got) == len(expected)
    for n, (g, e) in enumerate(zip(got, expected, strict=False)):
        assert g == e, f"step {n}: FMU {g} != core {e}"


# --- interface ------------------------------------------------------------------------------

def test_validation_is_clean(fmu):
    assert validate_fmu(str(fmu)) == []


def test_interface_comes_from_the_issue_and_parameter_specs(fmu):
    md = read_model_description(str(fmu))
    if md.fmiVersion == "3.0":  # Float64 / Int32 under the FMI 2.0 names, and the independent time
        as_fmi2_types(md)
        assert [(v.name, v.causality) for v in md.modelVariables if v.causality == "independent"] == \
            [("time", "independent")]
        assert md.coSimulation.fixedInternalStepSize is None  # any step, as in FMI 2.0
    variables = {v.name: v for v in md.modelVariables if v.causality != "independent"}
    io = {n: (v.causality, v.type, v.unit) for n, v in variables.items() if v.causality != "parameter"}
    assert io == EXPECTED_IO
    params = {n: v for n, v in variables.items() if v.causality == "parameter"}
    assert list(params) == [s.name for s in core.PARAMETER_SPECS]
    defined = {u.name for u in md.unitDefinitions}
    for name, v in variables.items():
        assert v.description, name
        if v.type == "Real":
            assert v.unit in defined, name
        if v.causality == "output":  # calculated: computed from parameters at initialisation
            assert v.initial == ("calculated" if name in CALCULATED else "exact"), name
    for name, v in params.items():
        s = SPECS[name]
        assert v.type == s.kind and v.variability == "fixed", name
        assert v.unit == (s.unit if s.kind == "Real" else None), name
        assert s.description in v.description and s.source in v.description, name
        start = {"Real": float, "Integer": int, "Boolean": lambda x: x == "true"}[v.type](v.start)
        assert start == s.default, name
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 0.5, H0)
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


def test_pythonfmu_plant_runs_its_bundled_core(built_fmus, open_fmu):
    """The pythonfmu plant runs the core it carries (the native one carries C sources)."""
    inst = open_fmu(built_fmus[NAME])
    assert inst.initialize() == fmi2OK
    adapter = Path(sys.modules[NAME].__file__)
    assert adapter.parent.name == "resources"
    for module, source in (("_ExcaliburWall_core", Path(core.__file__)),
                           ("_ExcaliburWall_glue", Path(core.__file__).with_name("tdpa_fmi_glue.py"))):
        bundled = Path(sys.modules[module].__file__)
        assert bundled.parent == adapter.parent and bundled.name == source.name
        assert bundled.resolve() != source.resolve()


# --- equality with the core -----------------------------------------------------------------

@pytest.mark.parametrize("variable_dt", [False, True], ids=["fixed_dt", "variable_dt"])
@pytest.mark.parametrize("index", range(len(PARAMETER_SETS)))
def test_fmu_equals_core_step_by_step(fmu, open_fmu, index, variable_dt):
    parameters = PARAMETER_SETS[index]
    seq = random_f_cmd(seed=200 + index, variable_dt=variable_dt)
    inst = open_fmu(fmu)
    assert inst.initialize(parameters) == fmi2OK
    p = params_of(parameters)
    assert inst.get(OUTPUTS) == reference_results.plant_outputs(p, core.initial_state(p, H0))
    got = fmu_outputs(inst, seq)
    assert_same(got, core_outputs(parameters, seq))
    assert any(o["in_contact"] for o in got) or index == 3  # the runs reach the wall


# --- FMU state, reset, instances ------------------------------------------------------------

def test_get_set_and_serialised_state_round_trip(fmu, open_fmu):
    parameters = {"delay_samples": 1, "v_filter_cutoff": 200.0, "k_wall": 50e3}
    seq = random_f_cmd(seed=9, n=160)
    head, tail = seq[:80], seq[80:]
    t_mid = sum(h for _, h in head)
    inst = open_fmu(fmu)
    assert inst.initialize(parameters) == fmi2OK
    fmu_outputs(inst, head)
    at_snapshot = inst.get(OUTPUTS)
    state = inst.fmu.getFMUstate()
    first = fmu_outputs(inst, tail, t_mid)
    inst.fmu.setFMUstate(state)
    assert inst.get(OUTPUTS) == at_snapshot
    assert_same(fmu_outputs(inst, tail, t_mid), first)
    assert_same(first, core_outputs(parameters, seq)[80:])

    blob = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    if fmu.stem == NAME:  # pythonfmu's blob
        saved_core = glue.unpack_state(blob)["core"]
        assert set(saved_core) == {f.name for f in dataclasses.fields(core.PlantState)}
        assert len(saved_core["f_pending"]) == 1  # the delay line is part of the state
    other = open_fmu(fmu, "other")
    assert other.initialize({"k_wall": 1.0}) == fmi2OK
    restored = other.fmu.deSerializeFMUstate(blob)
    other.fmu.setFMUstate(restored)
    other.fmu.freeFMUstate(restored)
    assert other.get(list(parameters)) == parameters
    assert_same(fmu_outputs(other, tail, t_mid), first)


def test_reset_then_reapplied_parameters_repeat_the_run(fmu, open_fmu):
    parameters = {"k_wall": 40e3, "b_wall": 20.0, "delay_samples": 1}
    seq = random_f_cmd(seed=13, n=150)
    inst = open_fmu(fmu)
    assert inst.initialize(parameters) == fmi2OK
    first = fmu_outputs(inst, seq)
    assert inst.call(inst.fmu.reset) == fmi2OK
    assert inst.get(list(parameters)) == {k: SPECS[k].default for k in parameters}  # start values again
    assert inst.initialize(parameters) == fmi2OK
    assert_same(fmu_outputs(inst, seq), first)
    assert_same(first, core_outputs(parameters, seq))


def test_two_instances_are_independent(fmu, open_fmu):
    pa, pb = {}, {"k_wall": 20e3, "delay_samples": 2}
    sa, sb = random_f_cmd(seed=23, n=120), random_f_cmd(seed=24, n=120, variable_dt=True)
    a, b = open_fmu(fmu, "a"), open_fmu(fmu, "b")
    assert a.initialize(pa) == fmi2OK and b.initialize(pb) == fmi2OK
    ta = tb = 0.0
    oa, ob = [], []
    for (fa, ha), (fb, hb) in zip(sa, sb, strict=False):
        a.set({"f_cmd": fa})
        b.set({"f_cmd": fb})
        assert a.step(ta, ha) == fmi2OK and b.step(tb, hb) == fmi2OK
        ta, tb = ta + ha, tb + hb
        oa.append(a.get(OUTPUTS))
        ob.append(b.get(OUTPUTS))
    assert_same(oa, core_outputs(pa, sa))
    assert_same(ob, core_outputs(pb, sb))


def test_controller_and_plant_in_one_process(built_fmus, open_fmu):
    """Both FMUs loaded together (unique module names), in a closed loop, equal the two cores."""
    plant, ctrl = open_fmu(built_fmus[NAME], "plant"), open_fmu(built_fmus["PassivityController"], "pc")
    assert plant.initialize() == fmi2OK and ctrl.initialize({"reset_enabled": True}) == fmi2OK
    p, pp = params_of({}), pc_core.PassivityParams(reset_enabled=True)
    ps, cs = core.initial_state(p, H0), pc_core.initial_state()
    f_cmd, t, h = 0.0, 0.0, 1e-3
    contact = False
    for k in range(150):  # Gauss-Seidel: the plant steps, the controller samples its fresh outputs
        plant.set({"f_cmd": f_cmd})
        assert plant.step(t, h) == fmi2OK
        y = plant.get(["v", "f_ve", "f_hc"])
        ctrl.set(y)
        assert ctrl.step(t, h) == fmi2OK
        ps, po = core.plant_step(p, ps, f_cmd=f_cmd, h=h)
        cs, co = pc_core.passivity_step(pp, cs, v=po.v, f_ve=po.f_ve, f_hc=po.f_hc, dt=h)
        assert y == {"v": po.v, "f_ve": po.f_ve, "f_hc": po.f_hc}, k
        f_cmd = ctrl.get(["f_out"])["f_out"]
        assert f_cmd == co.f_out, k
        contact = contact or po.in_contact
        t += h
    assert contact


# --- bad inputs and parameters --------------------------------------------------------------

@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_non_finite_f_cmd_is_refused_and_the_state_kept(fmu, open_fmu, bad):
    parameters = {"delay_samples": 1}
    seq = random_f_cmd(seed=33, n=90)
    head, tail = seq[:45], seq[45:]
    t = sum(h for _, h in head)
    inst = open_fmu(fmu)
    assert inst.initialize(parameters) == fmi2OK
    fmu_outputs(inst, head)
    before = inst.get(OUTPUTS)
    inst.set({"f_cmd": bad})
    assert inst.step(t, tail[0][1]) == fmi2Discard
    # the core's own message (pythonfmu logs it as an error, the native glue as a discard)
    with pytest.raises(core.PlantInputError) as why:
        core.plant_step(params_of(parameters), core.initial_state(params_of(parameters)), f_cmd=bad, h=1e-3)
    refusals = [text for status, _, text in inst.messages if status >= fmi2Discard]
    assert len(refusals) == 1 and refusals[0].endswith(f"refused: {why.value}"), inst.messages
    assert inst.get(OUTPUTS) == before
    assert_same(fmu_outputs(inst, tail, t), core_outputs(parameters, seq)[45:])


@pytest.mark.parametrize("name, value", [
    ("m_device", 0.0), ("encoder_resolution", -1.0), ("n_substeps", 0), ("k_wall", -5.0),
    ("delay_samples", -1), ("obj_x_end", -0.1),
])
def test_bad_parameter_fails_initialisation_with_a_message(fmu, open_fmu, name, value):
    inst = open_fmu(fmu)
    assert inst.initialize({name: value}) == fmi2Error
    with pytest.raises(core.PlantParameterError) as why:
        params_of({name: value})
    assert f"parameter {name} = {value!r} is invalid" in str(why.value)
    assert any(m.endswith(f"refused its parameters: {why.value}") for m in inst.error_messages()), inst.messages


# --- reference results ----------------------------------------------------------------------

def _assert_rows_match_csv(rows: list[dict], path: Path, name: str) -> None:
    ref = read_csv(path)
    assert list(ref.dtype.names) == list(reference_results.reference_columns(name))
    assert len(ref) == len(rows)
    for col in ref.dtype.names:
        got = np.array([float(r[col]) for r in rows])
        scale = max(1.0, float(np.max(np.abs(ref[col]))))
        np.testing.assert_allclose(got, ref[col], rtol=1e-12, atol=1e-12 * scale, err_msg=col)


def test_regression_reference_csv_is_what_the_core_computes():
    """Regression (golden file): fails on any change of the plant physics or defaults (rerun
    tdpa.build.fmus.write_reference_results()); paired with the independent energy balance of
    test_reference_case_reaches_contact_and_saturation."""
    _assert_rows_match_csv(reference_results.plant_reference_rows(), REFERENCE_CSV, NAME)


def test_regression_fmu_reproduces_the_reference_csv(fmu, open_fmu):
    """Regression (golden file): the built FMU reproduces the committed reference.csv."""
    case = reference_results.plant_reference_case()
    inst = open_fmu(fmu)
    assert inst.initialize(case["parameters"]) == fmi2OK
    rows = [{"time": 0.0, **inst.get(OUTPUTS)}]
    for k, f_cmd in enumerate(case["f_cmd"]):
        inst.set({"f_cmd": f_cmd})
        assert inst.step(k * case["h"], case["h"]) == fmi2OK
        rows.append({"time": (k + 1) * case["h"], **inst.get(OUTPUTS)})
    _assert_rows_match_csv(rows, REFERENCE_CSV, NAME)


def test_reference_case_reaches_contact_and_saturation():
    """The reference case, computed here by the core (not read from the committed CSV): contact
    and free motion both occur, the actuator saturates exactly while the command is beyond the
    limit (one step late: the output after step k is f_applied of step k), and, independently of
    any stored number, the energy balance closes: actuator work + hand work = change of kinetic
    energy + dissipation. The golden-file regression tests above are paired with this check."""
    case = reference_results.plant_reference_case()
    rows = reference_results.plant_reference_rows(case)
    limit = SPECS["f_max"].default
    contact = [bool(r["in_contact"]) for r in rows]
    assert any(contact) and not all(contact)
    saturated = [k for k, r in enumerate(rows) if abs(r["f_applied"]) == limit]
    assert saturated == [k + 1 for k, f in enumerate(case["f_cmd"]) if abs(f) > limit]
    first, last = rows[0], rows[-1]
    supplied = last["E_actuator"] + last["W_hand"]
    spent = last["E_kinetic"] - first["E_kinetic"] + last["D_damping"] + last["D_friction"]
    assert min(abs(last["E_actuator"]), abs(last["W_hand"]), last["D_damping"], last["D_friction"]) > 1e-3
    assert abs(supplied - spent) < 1e-6 * (abs(last["E_actuator"]) + abs(last["W_hand"]))


def test_descriptions_and_readmes_cite_published_sources(built_fmus):
    """No citation of a document a user does not have."""
    for name in ("ExcaliburWall", "PassivityController"):
        md = read_model_description(str(built_fmus[name]))
        texts = [md.description or ""] + [v.description or "" for v in md.modelVariables]
        texts.append((REPO / "models" / name / "readme.md").read_text())
        assert not [t for t in texts if "tdpa-background" in t or "background sec" in t], name
    md = read_model_description(str(built_fmus["ExcaliburWall"]))
    assert "Adams, Moreyra & Hannaford 1999" in md.description
    sources = " ".join(s.source for s in core.PARAMETER_SPECS)
    assert "Kim & Hannaford 2001" in sources and "Colgate & Schenkel 1997" in sources


def test_parameter_descriptions_state_the_ranges(built_fmus):
    md = read_model_description(str(built_fmus["ExcaliburWall"]))
    described = {v.name: v.description for v in md.modelVariables if v.causality == "parameter"}
    assert "[0 ... 1000]" in described["delay_samples"] and "[1 ... 1000]" in described["n_substeps"]
    assert "[0 ... 2147483647]" in described["noise_seed"] and "[> 0]" in described["m_device"]
