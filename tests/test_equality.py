"""The compiled kernels against the NumPy implementation they replaced (tests/numpy_oracle).

Every public result (fuzzy gains and type-reduced intervals, controller outputs, plant steps,
episode trajectories and metrics, the tuner's cost-only path) must equal the oracle to 1e-12
relative to the magnitude of the quantity (atol = 1e-12 max |oracle|, rtol = 1e-12): the two
differ only in the order of a few additions (the kernels merge the 25 firings into 5 sums and
run Karnik-Mendel as running sums), i.e. by a few ulps, which an error e = r - q near zero
turns into a larger relative difference of e itself.
"""
from __future__ import annotations

import numpy as np
import pytest

import numpy_oracle as oracle
from numpy_oracle import episode as oracle_episode
from numpy_oracle import fuzzy as oracle_fuzzy
from numpy_oracle import laws as oracle_laws
from numpy_oracle import plant as oracle_plant

from cylarm_controller_node import fuzzy, laws, schema
from cylarm_sim_node import plant
from cylarm_tuner import episode

TOL = 1e-12


def assert_equal_to_oracle(got, want, what=''):
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, (what, got.shape, want.shape)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=what)
    finite = np.isfinite(want)
    scale = np.max(np.abs(want[finite])) if finite.any() else 0.0
    np.testing.assert_allclose(got, want, rtol=TOL, atol=TOL * scale, err_msg=what)


def random_fuzzy(rng, ordered=True, batch=()):
    """A valid random FuzzyParams (kr sets ascending or in any order)."""
    lo = rng.uniform(0, 1, batch + (5,))
    if ordered:
        lo = np.sort(lo, axis=-1)
    up = lo + rng.uniform(0, 0.3, batch + (5,))
    s_e = rng.uniform(0.1, 0.4, batch)
    s_d = rng.uniform(0.1, 0.4, batch)
    return dict(e_scale=rng.uniform(0.05, 0.5, batch + (3,)),
                de_scale=rng.uniform(0.2, 2.0, batch + (3,)),
                kr_scale=rng.uniform(0.5, 3.0, batch + (3,)), e_c=rng.uniform(0.2, 0.8, batch),
                e_sigma_lower=s_e, e_sigma_upper=s_e * rng.uniform(1.0, 2.0, batch),
                de_c=rng.uniform(0.2, 0.8, batch), de_sigma_lower=s_d,
                de_sigma_upper=s_d * rng.uniform(1.0, 2.0, batch), kr_lower=lo, kr_upper=up)


def both(d):
    return fuzzy.prepare(fuzzy.FuzzyParams(**d)), oracle_fuzzy.prepare(fuzzy.FuzzyParams(**d))


def test_rule_table_is_additive():
    """The factorisation the kernels use: Table 1 set = ROW_PART[row] + COL_PART[column]."""
    np.testing.assert_array_equal(fuzzy.RULE_TABLE,
                                  fuzzy.ROW_PART[:, None] + fuzzy.COL_PART[None, :])


@pytest.mark.parametrize('ordered', [True, False])
def test_fuzzy_gains_equal_oracle(ordered):
    rng = np.random.default_rng(1 if ordered else 2)
    for trial in range(20):
        batch = () if trial % 2 else (4,)
        new, old = both(random_fuzzy(rng, ordered, batch))
        e = rng.normal(0, 0.3, batch + (3,)) * (1.5 if trial % 3 else 0.1)
        e_dot = rng.normal(0, 1.0, batch + (3,))
        assert_equal_to_oracle(fuzzy.it2_gain(new, e, e_dot), oracle_fuzzy.it2_gain(old, e, e_dot))
        for g, w in zip(fuzzy.it2_gain_detail(new, e, e_dot),
                        oracle_fuzzy.it2_gain_detail(old, e, e_dot)):
            assert_equal_to_oracle(g, w, 'it2_gain_detail')
        assert_equal_to_oracle(fuzzy.t1_gain(new, e, e_dot), oracle_fuzzy.t1_gain(old, e, e_dot))


def test_fuzzy_edge_cases_equal_oracle():
    """Broadcast grids, saturated inputs, nothing fired, NaN inputs."""
    rng = np.random.default_rng(3)
    d = random_fuzzy(rng)
    u = np.linspace(-2, 2, 41)
    e = u[:, None, None] * d['e_scale']
    e_dot = u[None, :, None] * d['de_scale']
    narrow = dict(d, e_sigma_lower=0.003, e_sigma_upper=0.004, de_sigma_lower=0.003,
                  de_sigma_upper=0.004)
    nan_e = np.array([[np.nan, 0.0, 0.1], [0.0, np.nan, 0.0]])
    for params, x, xd in ((d, e, e_dot), (narrow, e, e_dot), (d, nan_e, 0.0)):
        new, old = both(params)
        assert_equal_to_oracle(fuzzy.it2_gain(new, x, xd), oracle_fuzzy.it2_gain(old, x, xd))
        assert_equal_to_oracle(fuzzy.t1_gain(new, x, xd), oracle_fuzzy.t1_gain(old, x, xd))
        got, want = fuzzy.it2_gain_detail(new, x, xd), oracle_fuzzy.it2_gain_detail(old, x, xd)
        for g, w in zip(got, want):
            assert_equal_to_oracle(g, w)


def test_km_type_reduction_equals_oracle():
    rng = np.random.default_rng(4)
    for n in (1, 2, 5, 25, 40):
        yl = rng.normal(size=(60, n))
        yr = yl + rng.uniform(0, 1, (60, n))
        fl = rng.uniform(0, 1, (60, n)) * (rng.uniform(size=(60, n)) > 0.3)
        fu = fl + rng.uniform(0, 1, (60, n))
        fu[:5] = fl[:5] = 0.0                                  # nothing fired
        yl[5:10] = np.round(yl[5:10])                          # ties
        for g, w in zip(fuzzy.km_type_reduction(yl, yr, fl, fu),
                        oracle_fuzzy.km_type_reduction(yl, yr, fl, fu)):
            assert_equal_to_oracle(g, w, f'N = {n}')
    # broadcasting of the leading axes
    yl, yr = np.array([0.1, 0.5, 0.2]), np.array([0.3, 0.9, 0.4])
    fl, fu = rng.uniform(0, 0.5, (4, 1, 3)), rng.uniform(0.5, 1, (1, 2, 3))
    for g, w in zip(fuzzy.km_type_reduction(yl, yr, fl, fu),
                    oracle_fuzzy.km_type_reduction(yl, yr, fl, fu)):
        assert_equal_to_oracle(g, w)


def _inputs(rng, shape):
    q = rng.normal(0, 0.2, shape)
    qd = rng.normal(0, 1.0, shape)
    return (q, qd, q + rng.normal(0, 0.05, shape), qd + rng.normal(0, 0.3, shape),
            rng.normal(0, 1.0, shape))


@pytest.mark.parametrize('variant', schema.VARIANTS)
@pytest.mark.parametrize('switching', laws.SWITCHING)
def test_update_equals_oracle(variant, switching):
    rng = np.random.default_rng(5)
    v = schema.defaults(variant)
    v['switching.function'] = switching
    v['gains.kp'] = np.asarray(v['gains.kp']) * rng.uniform(0.8, 1.2, (6, 3))
    new, old = schema.controller_params(v), oracle.controller_params(v)
    for batch in ((6,), (2, 6)):
        q, qd, r, rd, rdd = _inputs(rng, batch + (3,))
        z = rng.normal(0, 0.1, batch + (3,))
        out, st = laws.update(new, laws.ControllerState(z, 0.3), 0.31,
                              q, qd, r, rd, rdd)
        want, st_w = oracle_laws.update(old, laws.ControllerState(z, 0.3),
                                        0.31, q, qd, r, rd, rdd)
        for name in ('u', 'e', 'e_dot', 'S', 'K_r', 'u_eq', 'u_r'):
            assert_equal_to_oracle(getattr(out, name), np.broadcast_to(getattr(want, name),
                                                                       batch + (3,)), name)
        assert_equal_to_oracle(st.z, st_w.z)
        assert st.t_prev == st_w.t_prev
    # batch 1, first update (dt = 0), as the controller node calls it
    q, qd, r, rd, rdd = (a[0] for a in _inputs(rng, (1, 3)))
    single = schema.controller_params(schema.defaults(variant) | {'switching.function': switching})
    single_old = oracle.controller_params(schema.defaults(variant)
                                          | {'switching.function': switching})
    out, _ = laws.update(single, laws.ControllerState.initial(), 2.0, q, qd, r, rd, rdd)
    want, _ = oracle_laws.update(single_old, laws.ControllerState.initial(), 2.0, q, qd, r, rd, rdd)
    for name in ('u', 'S', 'K_r', 'u_eq', 'u_r'):
        assert_equal_to_oracle(getattr(out, name), getattr(want, name), name)
    e, e_dot = r - q, rd - qd
    assert_equal_to_oracle(laws.equivalent_control(single, e, e_dot, q, qd, rdd),
                           oracle_laws.equivalent_control(single_old, e, e_dot, q, qd, rdd))
    S = rng.normal(0, 0.1, (5, 3))
    assert_equal_to_oracle(laws.switch(S, switching, 20.0), oracle_laws.switch(S, switching, 20.0))


def _configs(rng):
    yield plant.PlantConfig()
    yield plant.PlantConfig(substeps=3, q_max=[np.inf, 0.25, 0.3]).with_uncertainty(
        rng.uniform(0.96, 1.04, (8, 3)), 1.02)
    yield plant.PlantConfig(disturbance=plant.Disturbance(
        sine_amplitude=[0.2, 0.5, 0.5], sine_omega=[2.0, 2.0, 2.0], sine_phase=[0.0, 0.3, 0.0],
        step_magnitude=[0.1, 0.0, 0.3], step_time=[0.005, 0.0, 1.0]),
        q_min=[-np.inf, -0.1, 0.05])


def test_plant_step_equals_oracle():
    rng = np.random.default_rng(6)
    hits = 0
    for cfg, batch in zip(_configs(rng), ((8,), (8,), ())):
        s = s_old = plant.PlantState.initial(batch=batch)
        for k in range(200):
            tau = rng.normal(0, 6.0, batch + (3,))
            s, applied = plant.step(s, tau, 0.01, cfg)
            s_old, applied_old = oracle_plant.step(s_old, tau, 0.01, cfg)
            assert_equal_to_oracle(applied, applied_old)
        assert_equal_to_oracle(s.q, s_old.q)
        assert_equal_to_oracle(s.qd, s_old.qd)
        np.testing.assert_array_equal(s.endstop_hits, s_old.endstop_hits)
        assert s.t == s_old.t
        hits += s.endstop_hits.sum()
    cfg = plant.PlantConfig(q_min=[-np.inf, 0.05, 0.05])   # batch 1 (the simulator's call)
    s = s_old = plant.PlantState.initial()
    for k in range(100):
        tau = rng.normal(0, 6.0, 3)
        s, applied = plant.step(s, tau, 0.01, cfg)
        s_old, applied_old = oracle_plant.step(s_old, tau, 0.01, cfg)
        np.testing.assert_array_equal(applied, applied_old)
        np.testing.assert_array_equal(s.q, s_old.q)
        np.testing.assert_array_equal(s.endstop_hits, s_old.endstop_hits)
    hits += s.endstop_hits.sum()
    assert hits > 0   # the end-stops were exercised


def _population(variant, n, rng):
    v = dict(schema.defaults(variant))
    for name in ('gains.kp', 'gains.ki', 'gains.kd'):
        v[name] = np.asarray(v[name]) * rng.uniform(0.8, 1.2, (n, 1, 3))
    return v


EPISODE_FIELDS = ('q', 'qd', 'u', 'S', 'K_r', 'u_eq', 'u_r', 'r', 'r_dot', 't')


@pytest.mark.parametrize('variant', schema.VARIANTS)
def test_episode_equals_oracle(variant):
    """(P, S) batch: 3 parameter sets against 2 plants (one disturbed), 8 s."""
    rng = np.random.default_rng(7)
    v = _population(variant, 3, rng)
    from cylarm_tuner.scenarios import batched_plant, plant_cases
    sc = episode.Scenario(duration=8.0, plant=batched_plant(plant_cases('nominal,disturbance')))
    got = episode.run_episode(schema.controller_params(v), sc)
    want = oracle_episode.run_episode(oracle.controller_params(v), sc)
    for name in EPISODE_FIELDS:
        # smc's constant K_r was recorded without the batch axes; it now has them like the rest
        want_value = np.broadcast_to(getattr(want, name), getattr(got, name).shape)
        assert_equal_to_oracle(getattr(got, name), want_value, name)
    for name, value in want.metrics.as_dict().items():
        assert_equal_to_oracle(getattr(got.metrics, name), value, name)
    costs = episode.run_costs(schema.controller_params(v), sc)
    assert_equal_to_oracle(costs.cost, want.metrics.cost, 'cost-only f')
    assert_equal_to_oracle(costs.chattering, want.metrics.chattering, 'cost-only chattering')
    np.testing.assert_array_equal(costs.endstop_hits, want.metrics.endstop_hits)


def test_paper_episode_equals_oracle_batch_1():
    """The 20 s paper scenario, batch 1, with its defaults: f and the trajectories."""
    for variant in ('smc', 't2fsmc'):
        v = schema.defaults(variant)
        got = episode.run_episode(schema.controller_params(v))
        want = oracle_episode.run_episode(oracle.controller_params(v))
        for name in EPISODE_FIELDS:
            assert_equal_to_oracle(getattr(got, name), getattr(want, name), name)
        assert_equal_to_oracle(got.metrics.cost, want.metrics.cost)
