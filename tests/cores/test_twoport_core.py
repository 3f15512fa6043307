"""The two-port TDPA core, the channel core and the slave core: exact equations, boundaries from
both sides, limits kept owed, bad input refused with the state kept."""
from __future__ import annotations

import math
import random

import pytest
from tdpa.fmu_src import tdpa_channel_core as ch
from tdpa.fmu_src import tdpa_passivity_core as one_port
from tdpa.fmu_src import tdpa_slave_core as sl
from tdpa.fmu_src import tdpa_twoport_core as tp

DT = 1e-3


def step(side, state=None, **kw):
    params = tp.TwoPortParams(side=side, **kw.pop("params", {})).validate()
    return tp.twoport_step(params, state or tp.initial_state(), dt=DT, **kw)


def test_shares_the_one_port_cores_checks_and_errors():
    assert tp.PassivityInputError is one_port.PassivityInputError
    assert tp._input is one_port._input and tp.INPUT_LIMIT == one_port.INPUT_LIMIT
    assert [f.name for f in tp.TwoPortParams.__dataclass_fields__.values()] == [s.name for s in tp.PARAMETER_SPECS]


@pytest.mark.parametrize("side", [tp.SIDE_MASTER, tp.SIDE_SLAVE])
def test_pc_dissipates_exactly_the_deficit(side):
    # 5 N against 0.1 m/s: 5e-4 J leaves the channel this sample; the peer has reported 2e-4 J
    v, f = (0.1, -5.0) if side == tp.SIDE_MASTER else (0.1, 5.0)
    s, o = step(side, v=v, f=f, E_peer_recv=2e-4)
    assert o.W == pytest.approx(2e-4 - 5e-4, rel=1e-12)
    assert o.pc_active and o.E_out == pytest.approx(2e-4, rel=1e-12) and o.E_in == 0.0
    if side == tp.SIDE_MASTER:  # impedance type: f' = f + a v, a = deficit / (dT v^2)
        assert o.a == pytest.approx(3e-4 / (DT * v * v), rel=1e-12) and o.b == 0.0
        assert o.f_out == f + o.a * v and o.v_out == v and o.f_pc == o.f_out - f and o.v_pc == 0.0
    else:  # admittance type: v' = v - b f, b = deficit / (dT f^2)
        assert o.b == pytest.approx(3e-4 / (DT * f * f), rel=1e-12) and o.a == 0.0
        assert o.v_out == v - o.b * f and o.f_out == f and o.v_pc == o.v_out - v and o.f_pc == 0.0
    assert o.E_pc == pytest.approx(3e-4, rel=1e-12) and o.E_owed <= 1e-18


@pytest.mark.parametrize("side", [tp.SIDE_MASTER, tp.SIDE_SLAVE])
def test_pc_boundary_from_both_sides(side):
    sign = -1.0 if side == tp.SIDE_MASTER else 1.0
    out = 0.1 * 5.0 * DT  # the sample's output energy
    _, o = step(side, v=0.1, f=sign * 5.0, E_peer_recv=out)  # exactly enough arrived: no PC
    assert not o.pc_active and o.a == o.b == 0.0 and (o.f_out, o.v_out) == (sign * 5.0, 0.1)
    _, o = step(side, v=0.1, f=sign * 5.0, E_peer_recv=math.nextafter(out, 0.0))  # one ulp short: PC
    assert o.pc_active and o.a + o.b > 0.0


def test_energy_is_split_and_the_peer_energy_is_held():
    s, o = step(tp.SIDE_MASTER, v=0.1, f=5.0, E_peer_recv=1e-3)  # inflow: E_in grows, E_out does not
    assert o.E_in == 0.1 * 5.0 * DT and o.E_out == 0.0 and not o.pc_active
    s, o = step(tp.SIDE_MASTER, s, v=0.1, f=-2.0, E_peer_recv=0.0)  # stale packet: E_peer kept
    assert o.E_peer == 1e-3 and o.E_in == 0.1 * 5.0 * DT and o.E_out == 0.1 * 2.0 * DT
    # local inflow is not available for output: with no peer energy the whole output is cut
    s, o = step(tp.SIDE_MASTER, tp.initial_state(), v=0.1, f=5.0, E_peer_recv=0.0)
    s, o = step(tp.SIDE_MASTER, s, v=0.1, f=-5.0, E_peer_recv=0.0)
    assert o.pc_active and abs(o.E_out) <= 1e-18 and o.E_in == 0.1 * 5.0 * DT


@pytest.mark.parametrize("side, limits", [(tp.SIDE_MASTER, {"f_max": 3.0, "a_max": 20.0}),
                                          (tp.SIDE_SLAVE, {"v_max": 0.2, "b_max": 2e-3})])
def test_limits_keep_the_shortfall_owed(side, limits):
    params = tp.TwoPortParams(side=side, **limits).validate()
    rng = random.Random(7)
    state, e_peer = tp.initial_state(), 0.0
    owed_seen = False
    for _ in range(3000):
        e_peer += rng.random() * 1e-5 if rng.random() < 0.3 else 0.0
        state, o = tp.twoport_step(params, state, v=rng.uniform(-0.3, 0.3), f=rng.uniform(-8, 8),
                                   E_peer_recv=e_peer * rng.random(), dt=DT)
        assert o.E_out - o.E_peer <= o.E_undelivered + 1e-15
        assert o.E_owed == max(0.0, o.E_out - o.E_peer)
        owed_seen |= o.E_owed > 1e-9
        if side == tp.SIDE_MASTER:
            assert abs(o.f_out) <= 3.0 and o.a <= 20.0
        else:
            assert abs(o.v_out) <= 0.2 and o.b <= 2e-3
    assert owed_seen and state.E_undelivered > 0.0


@pytest.mark.parametrize("name, value", [("v", math.nan), ("f", math.inf), ("E_peer_recv", 1e101), ("dt", 0.0)])
def test_bad_input_is_refused_naming_it(name, value):
    s, _ = step(tp.SIDE_MASTER, v=0.1, f=-1.0, E_peer_recv=1.0)
    kw = {"v": 0.1, "f": -1.0, "E_peer_recv": 1.0, "dt": DT, name: value}
    with pytest.raises(tp.PassivityInputError, match=f"{name} = "):
        tp.twoport_step(tp.TwoPortParams().validate(), s, **kw)
    assert s == step(tp.SIDE_MASTER, v=0.1, f=-1.0, E_peer_recv=1.0)[0]  # immutable: nothing changed


@pytest.mark.parametrize("name, value", [("side", 2), ("side", -1), ("f_max", 0.0), ("a_max", -1.0),
                                         ("b_max", math.nan), ("v_max", math.inf), ("pc_enabled", 3)])
def test_bad_parameter_is_refused_naming_it(name, value):
    with pytest.raises(tp.PassivityParameterError, match=f"parameter {name} = "):
        tp.TwoPortParams(**{name: value}).validate()


# --- channel ---------------------------------------------------------------------------------

def run_channel(steps=1200, **params):
    p = ch.ChannelParams(**params).validate()
    s = ch.initial_state(p)
    outs = []
    for k in range(steps):
        s, o = ch.channel_step(p, s, v=float(k), E_in_master=float(k), f=-float(k), E_in_slave=float(k), h=p.dt)
        outs.append(o)
    return p, s, outs


@pytest.mark.parametrize("delay, samples", [(0.0, 0), (0.01, 10), (0.5, 500)])
def test_constant_delay_delivers_sample_k_minus_d(delay, samples):
    _, _, outs = run_channel(delay=delay)
    for k, o in enumerate(outs):
        expected = float(k - samples) if k >= samples else 0.0
        assert (o.v_slave, o.E_in_master_at_slave) == (expected, expected)
        assert (o.f_master, o.E_in_slave_at_master) == (-expected if k >= samples else 0.0, expected)


def test_loss_holds_the_last_value_and_is_seeded():
    p, s, outs = run_channel(steps=5000, delay=0.02, loss=0.1, seed=3)
    lost = [ch.delay_samples(p, ch.FORWARD, k) is None for k in range(5000)]
    assert 400 < sum(lost) < 600 and s.lost_forward == sum(lost)  # 10 % of 5000, binomial sd 21
    for k in range(21, 5000):  # packet k - 20 arrives at k unless lost: then the value before is held
        assert outs[k].v_slave == (outs[k - 1].v_slave if lost[k - 20] else float(k - 20))
    again = run_channel(steps=5000, delay=0.02, loss=0.1, seed=3)[2]
    other = run_channel(steps=5000, delay=0.02, loss=0.1, seed=4)[2]
    assert again == outs and other != outs


def test_jitter_and_varying_delay_never_rewind():
    for params in ({"delay": 0.05, "jitter": 0.03}, {"delay": 0.05, "delay_variation": 0.04, "delay_period": 0.3}):
        _, _, outs = run_channel(steps=2000, **params)
        sent = [o.E_in_master_at_slave for o in outs]
        assert all(b >= a for a, b in zip(sent, sent[1:], strict=False))  # newest packet only
        ages = [o.age_forward for o in outs[200:]]
        top = params["delay"] + params.get("jitter", 0.0) + params.get("delay_variation", 0.0)
        assert min(ages) >= params["delay"] - params.get("delay_variation", 0.0) - 1e-9
        assert max(ages) <= top + 1e-9 and max(ages) - min(ages) > 0.015  # bounded, and it does vary
        jumps = {round(b - a) for a, b in zip(sent[200:], sent[201:], strict=False)}
        assert jumps - {0, 1}  # a late packet is skipped over (jitter) or the delay shrinks (variation)


def test_channel_bounds_and_refusals():
    with pytest.raises(ch.ChannelParameterError, match="parameter delay = 2.5"):
        ch.ChannelParams(delay=2.5).validate()
    with pytest.raises(ch.ChannelParameterError, match="parameter delay = 1.5.*must be <= 2.0 s"):
        ch.ChannelParams(delay=1.5, jitter=0.6).validate()
    with pytest.raises(ch.ChannelParameterError, match="parameter dt = 0.0001.*4000 fit the buffer"):
        ch.ChannelParams(dt=1e-4, delay=0.5).validate()
    with pytest.raises(ch.ChannelParameterError, match="parameter loss = 1.5"):
        ch.ChannelParams(loss=1.5).validate()
    p = ch.ChannelParams(delay=0.5).validate()
    s = ch.initial_state(p)
    assert len(s.forward.arrival) == 501  # the ring holds the longest delay and no more
    with pytest.raises(ch.ChannelInputError, match="input step_size = 0.002"):
        ch.channel_step(p, s, v=0.0, E_in_master=0.0, f=0.0, E_in_slave=0.0, h=0.002)
    with pytest.raises(ch.ChannelInputError, match="input f = nan"):
        ch.channel_step(p, s, v=0.0, E_in_master=0.0, f=math.nan, E_in_slave=0.0, h=1e-3)
    saved = s.to_dict()
    s1, _ = ch.channel_step(p, s, v=1.0, E_in_master=0.0, f=0.0, E_in_slave=0.0, h=1e-3)
    with pytest.raises(ch.ChannelStateError, match="already stepped"):
        ch.channel_step(p, s, v=1.0, E_in_master=0.0, f=0.0, E_in_slave=0.0, h=1e-3)
    restored = ch.ChannelState.from_dict(p, saved)
    assert ch.channel_step(p, restored, v=1.0, E_in_master=0.0, f=0.0, E_in_slave=0.0, h=1e-3)[0].to_dict() \
        == s1.to_dict()


# --- slave -----------------------------------------------------------------------------------

def test_slave_settles_where_controller_and_wall_balance():
    p = sl.SlaveParams(x0=0.0).validate()
    s = sl.initial_state(p)
    # command 1 mm into the wall (10 samples at 0.1 m/s), then hold: the series springs kp, k_env
    for k in range(3000):
        s, o = sl.slave_step(p, s, v_cmd=0.1 if k < 10 else 0.0, h=DT)
    x_eq = p.kp * 1e-3 / (p.kp + p.k_env)
    assert o.x_d == pytest.approx(1e-3, rel=1e-12)
    assert o.x == pytest.approx(x_eq, rel=1e-6) and o.f == pytest.approx(o.f_env, rel=1e-6)
    assert o.f == pytest.approx(p.kp * (1e-3 - x_eq), rel=1e-6) and o.in_contact


def test_slave_refuses_bad_input():
    p = sl.SlaveParams().validate()
    s = sl.initial_state(p)
    with pytest.raises(sl.SlaveInputError, match="input v_cmd = nan"):
        sl.slave_step(p, s, v_cmd=math.nan, h=DT)
    with pytest.raises(sl.SlaveInputError, match="input step_size = 1.0 is too long"):
        sl.slave_step(p, s, v_cmd=0.0, h=1.0)
    with pytest.raises(sl.SlaveParameterError, match="parameter m_slave = 0.0"):
        sl.SlaveParams(m_slave=0.0).validate()
