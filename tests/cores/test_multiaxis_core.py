"""The M-port PO/PC: the one-port core's numbers along one axis, the summed PO's energy balance,
the reset on the force norm, the per-axis actuator limit, and bad input named by its axis."""
import dataclasses
import math

import pytest
from tdpa.build.reference_results import controller_reference_case
from tdpa.fmu_src import tdpa_multiaxis_core as ma
from tdpa.fmu_src import tdpa_passivity_core as pc

CASE = controller_reference_case()
VARIANTS = [
    {},
    {"reset_enabled": True, "f_max": 30.0},
    {"reset_enabled": True, "f_max": 30.0, "pairing": 1},
    {"reset_enabled": True, "reset_mode": 1, "reset_order": 1, "reset_signal": 1, "f_max": 30.0},
    {"reset_enabled": True, "v_min": 0.05, "a_max": 500.0, "f_max": 30.0},
]


def one_port_run(params, v, f_ve, f_hc, noise=None):
    state = pc.initial_state()
    outs = []
    for n in range(len(v)):
        state, out = pc.passivity_step(params, state, v=v[n], f_ve=f_ve[n], f_hc=f_hc[n], dt=CASE["dt"],
                                       f_reset_noise=0.0 if noise is None else noise[n])
        outs.append(out)
    return outs


def embed(values, axis, m=3):
    return [[x if i == axis else 0.0 for i in range(m)] for x in values]


@pytest.mark.parametrize("po_mode", [ma.PO_SUMMED, ma.PO_PER_AXIS])
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("m, axis", [(1, 0), (3, 0), (3, 2)])
def test_motion_along_one_axis_is_the_one_port_core_bit_for_bit(variant, po_mode, m, axis):
    ref = one_port_run(pc.PassivityParams(**variant).validate(), CASE["v"], CASE["f_ve"], CASE["f_hc"])
    params = ma.MultiAxisParams(po_mode=po_mode, **variant).validate()
    state = ma.initial_state(params, m)
    v, f_ve, f_hc = (embed(CASE[k], axis, m) for k in ("v", "f_ve", "f_hc"))
    fired = 0
    for n, r in enumerate(ref):
        state, out = ma.multiaxis_step(params, state, v=v[n], f_ve=f_ve[n], f_hc=f_hc[n], dt=CASE["dt"])
        assert out.f_out[axis] == r.f_out and out.f_pc[axis] == r.f_pc and out.alpha[axis] == r.alpha
        assert (out.E_obs, out.E_pc, out.E_undelivered) == (r.E_obs, r.E_pc, r.E_undelivered)
        if po_mode == ma.PO_SUMMED or m == 1:  # per axis, the idle axes' POs reset on their own
            assert (out.reset_count, out.reset_active) == (r.reset_count, r.reset_active)
        assert all(out.f_out[i] == 0.0 for i in range(m) if i != axis)
        fired += r.alpha > 0
    assert fired > 10  # the sequence exercises the PC


def test_per_axis_po_is_one_one_port_core_per_axis():
    params = ma.MultiAxisParams(po_mode=ma.PO_PER_AXIS, reset_enabled=True, f_max=30.0).validate()
    # three different axis signals: the reference sequence, reversed, and scaled
    seqs = [(CASE["v"], CASE["f_ve"], CASE["f_hc"]),
            (CASE["v"][::-1], CASE["f_ve"][::-1], CASE["f_hc"][::-1]),
            ([0.5 * x for x in CASE["v"]], [2.0 * x for x in CASE["f_ve"]], CASE["f_hc"])]
    refs = [one_port_run(params.one_port, *s) for s in seqs]
    state = ma.initial_state(params, 3)
    for n in range(len(CASE["v"])):
        state, out = ma.multiaxis_step(params, state, v=[s[0][n] for s in seqs], f_ve=[s[1][n] for s in seqs],
                                       f_hc=[s[2][n] for s in seqs], dt=CASE["dt"])
        assert out.f_out == tuple(r[n].f_out for r in refs)
        assert out.E_obs_axis == tuple(r[n].E_obs for r in refs)
        assert out.E_obs == refs[0][n].E_obs + refs[1][n].E_obs + refs[2][n].E_obs
        assert out.reset_count == sum(r[n].reset_count for r in refs)


def test_summed_pc_dissipates_the_debt_along_the_velocity_vector():
    params = ma.MultiAxisParams().validate()
    dt = 1e-3
    v = [0.1, -0.2, 0.05]
    f_ve = [3.0, 1.0, -2.0]  # sum f v = 0.3 - 0.2 - 0.1 = 0: nothing observed yet
    state = ma.initial_state(params)
    state, out = ma.multiaxis_step(params, state, v=v, f_ve=f_ve, dt=dt)
    assert out.alpha == (0.0, 0.0, 0.0)
    f_ve = [-30.0, 10.0, -4.0]  # generates 3 + 2 + 0.2 = 5.2 W over 1 ms
    state, out = ma.multiaxis_step(params, state, v=v, f_ve=f_ve, dt=dt)
    assert out.E_obs == pytest.approx(-5.2e-3, rel=1e-12)
    speed2 = sum(x * x for x in v)
    assert out.alpha[0] == pytest.approx(5.2e-3 / (dt * speed2), rel=1e-12)
    # the PC force is a v: parallel to the velocity, and its power pays the whole debt
    for i in range(3):
        assert out.f_pc[i] == pytest.approx(out.alpha[0] * v[i], rel=1e-12)
    assert out.E_pc == pytest.approx(5.2e-3, rel=1e-12)
    # next sample: the delivered dissipation is credited, the PO is back at zero
    state, out = ma.multiaxis_step(params, state, v=v, f_ve=[3.0, 1.0, -2.0], dt=dt)
    assert out.E_obs == pytest.approx(0.0, abs=1e-15)


def test_actuator_limit_per_axis_credits_only_what_is_delivered():
    params = ma.MultiAxisParams(f_max=10.0).validate()
    dt = 1e-3
    state = ma.initial_state(params)
    # a debt, then a sample where the x axis is already at its limit: only y and z deliver
    state, out = ma.multiaxis_step(params, state, v=[0.1, 0.1, 0.0], f_ve=[-5.0, -5.0, 0.0], dt=dt)
    assert out.E_undelivered == 0.0 and out.E_pc == pytest.approx(1e-3, rel=1e-12)
    state, out = ma.multiaxis_step(params, state, v=[0.1, 0.1, 0.1], f_ve=[12.0, -10.0, -10.0], dt=dt)
    assert out.E_obs == pytest.approx(-0.8e-3, rel=1e-9)
    assert out.f_out[0] == 10.0 and out.f_pc[0] == 0.0
    wanted = out.alpha[0] * 0.03 * dt
    delivered = (out.f_pc[1] * 0.1 + out.f_pc[2] * 0.1) * dt
    assert out.E_undelivered == pytest.approx(wanted - delivered, rel=1e-12)
    assert out.E_undelivered > 0.0
    before = out.E_obs
    state, out = ma.multiaxis_step(params, state, v=[0.0, 0.0, 0.0], f_ve=[0.0, 0.0, 0.0], dt=dt)
    assert out.E_obs == pytest.approx(before + delivered, rel=1e-12)  # the shortfall stays owed


@pytest.mark.parametrize("component, resets", [(0.14, True), (0.1415, False)])
def test_summed_reset_tests_the_norm_of_the_force_vector(component, resets):
    # eps = 0.2 N: |(c, c, 0)| = c sqrt(2) is 0.198 (quiet) or 0.2001 (not); per axis, each
    # component alone is below eps either way
    dt = 1e-3
    for po_mode, expected in ((ma.PO_SUMMED, resets), (ma.PO_PER_AXIS, True)):
        params = ma.MultiAxisParams(reset_enabled=True, eps=0.2, tau=0.005, po_mode=po_mode).validate()
        state = ma.initial_state(params)
        state, out = ma.multiaxis_step(params, state, v=[0.1, 0.1, 0.0], f_ve=[5.0, 5.0, 0.0], dt=dt)
        assert out.E_obs > 0.0
        for _ in range(5):
            state, out = ma.multiaxis_step(params, state, v=[0.0, 0.0, 0.0], f_ve=[component, component, 0.0],
                                           dt=dt)
        assert out.reset_active is expected
        assert (out.E_obs == 0.0) is expected


@pytest.mark.parametrize("kw, name", [
    ({"v": [0.0, math.nan, 0.0]}, "v_y"),
    ({"f_ve": [0.0, 0.0, math.inf]}, "f_ve_z"),
    ({"f_hc": [1e101, 0.0, 0.0]}, "f_hc_x"),
    ({"v": [0.0, 0.0]}, "v"),
    ({"f_ve": 3.0}, "f_ve"),
    ({"dt": 0.0}, "dt"),
])
def test_bad_input_names_the_axis_and_leaves_the_state(kw, name):
    params = ma.MultiAxisParams().validate()
    state = ma.initial_state(params)
    state, _ = ma.multiaxis_step(params, state, v=[0.1, 0.0, 0.0], f_ve=[-5.0, 0.0, 0.0], dt=1e-3)
    saved = state.to_dict()
    args = {"v": [0.1, 0.0, 0.0], "f_ve": [0.0, 0.0, 0.0], "dt": 1e-3, **kw}
    with pytest.raises(ma.PassivityInputError) as err:
        ma.multiaxis_step(params, state, **args)
    assert err.value.name == name and f"{name} = " in str(err.value)
    assert state.to_dict() == saved
    assert ma.MultiAxisState.from_dict(saved) == state


@pytest.mark.parametrize("field, value", [("po_mode", 2), ("po_mode", True), ("eps", -1.0), ("f_max", 0.0),
                                          ("tau", math.nan)])
def test_bad_parameter_is_named(field, value):
    with pytest.raises(ma.PassivityParameterError, match=f"parameter {field} = "):
        ma.MultiAxisParams(**{field: value}).validate()


def test_parameter_table_is_the_params_fields_with_the_one_port_defaults():
    assert [s.name for s in ma.PARAMETER_SPECS] == [f.name for f in dataclasses.fields(ma.MultiAxisParams)]
    defaults = ma.MultiAxisParams()
    assert all(getattr(defaults, s.name) == s.default for s in ma.PARAMETER_SPECS)
    one = pc.PassivityParams()
    assert all(getattr(one, f.name) == getattr(defaults, f.name) for f in dataclasses.fields(pc.PassivityParams))


@pytest.mark.parametrize("spec", [s for s in ma.PARAMETER_SPECS if s.kind != "Boolean"], ids=lambda s: s.name)
def test_each_declared_bound_is_the_one_the_core_enforces_from_both_sides(spec):
    def valid(value):
        try:
            ma.MultiAxisParams(**{spec.name: value}).validate()
        except ma.PassivityParameterError:
            return False
        return True

    if spec.minimum is not None:
        assert valid(spec.minimum) is not spec.strict_min
        below = spec.minimum - 1 if spec.kind == "Integer" else math.nextafter(spec.minimum, -math.inf)
        assert not valid(below)
        if spec.strict_min:
            assert valid(spec.minimum + 1 if spec.kind == "Integer" else math.nextafter(spec.minimum, math.inf))
    else:
        assert valid(-1e300)
    if spec.maximum is not None:
        assert valid(spec.maximum) and not valid(spec.maximum + 1)
    else:
        assert valid(1e300)
