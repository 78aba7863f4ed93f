"""Tests for cylarm_tuner.episode: the runner against a loop written here, batch equivalence
(one batched call == separate batch-1 calls), the paper scenario for every variant."""
import numpy as np
import pytest

from cylarm_controller_node import laws, reference, schema
from cylarm_common import dynamics as dyn
from cylarm_sim_node import plant
from cylarm_tuner import episode

N = 8
NUMERIC = tuple(p.name for p in schema.PARAMS if p.type in ('double', 'double_array'))


def stack_values(dicts):
    """One value dict whose numeric entries have a leading axis of len(dicts)."""
    out = dict(dicts[0])
    for name in NUMERIC:
        out[name] = np.stack([np.asarray(d[name], dtype=float) for d in dicts])
    return out


def perturbed_t2fsmc_sets(rng, n=N):
    """n valid parameter sets around defaults('t2fsmc'): gains, smc.kr, scales, set shapes."""
    base = schema.defaults('t2fsmc')
    sets = []
    while len(sets) < n:
        v = dict(base)
        for name in ('gains.kp', 'gains.ki', 'gains.kd'):
            v[name] = list(np.asarray(base[name]) * rng.uniform(0.7, 1.3, 3))
        v['smc.kr'] = list(rng.uniform(0.5, 3.0, 3))
        v['fuzzy.kr_scale'] = list(rng.uniform(1.0, 4.0, 3))
        v['fuzzy.e_scale'] = list(rng.uniform(0.1, 0.4, 3))
        v['fuzzy.de_scale'] = list(rng.uniform(0.5, 2.0, 3))
        for s in ('e_sets', 'de_sets'):
            lo = float(rng.uniform(0.1, 0.3))
            v[f'fuzzy.{s}.c'] = float(rng.uniform(0.3, 0.7))
            v[f'fuzzy.{s}.sigma_lower'] = lo
            v[f'fuzzy.{s}.sigma_upper'] = lo + float(rng.uniform(0.05, 0.2))
        lower = np.sort(rng.uniform(0.0, 0.9, 5))
        upper = np.minimum(1.0, lower + rng.uniform(0.0, 0.1, 5))
        v['fuzzy.kr_sets.lower'] = list(lower)
        v['fuzzy.kr_sets.upper'] = list(np.maximum.accumulate(upper))
        assert schema.validate(v) == [], schema.validate(v)
        sets.append(v)
    return sets


def assert_same_episode(batched, single, index, atol=1e-12):
    for name in ('q', 'qd', 'u', 'S', 'K_r', 'u_eq', 'u_r', 'r', 'e'):
        a = np.asarray(getattr(batched, name))[index]
        b = np.broadcast_to(getattr(single, name), a.shape)
        np.testing.assert_allclose(a, b, rtol=0, atol=atol, err_msg=name)
    for key, value in batched.metrics.item(index).as_dict().items():
        np.testing.assert_allclose(value, single.metrics.as_dict()[key], rtol=1e-12, atol=1e-12,
                                   err_msg=key)


# ------------------------------------------------------------------------------------------
# The runner is the loop its docstring describes


def test_runner_equals_explicit_loop():
    """Sample q at t_k, compute u from r(t_k), hold it over [t_k, t_k + dt]: written out here."""
    sc = episode.Scenario(duration=2.0, q0=(0.1, 0.15, 0.05), qd0=(0.0, 0.1, 0.0))
    ctrl = schema.controller_params(schema.defaults('t2fsmc'))
    ep = episode.run_episode(ctrl, sc)
    K = 200
    assert sc.steps == K and ep.t.shape == (K,) and ep.q.shape == (K, 3)
    np.testing.assert_allclose(ep.t, np.arange(K) * 0.01, rtol=0, atol=1e-15)
    ps = plant.PlantState.initial(sc.q0, sc.qd0)
    cs = laws.ControllerState.initial()
    ref = reference.paper()
    for k in range(K):
        t = k * 0.01
        r, rd, rdd = ref(t)
        np.testing.assert_array_equal(ep.q[k], ps.q)
        np.testing.assert_array_equal(ep.qd[k], ps.qd)
        np.testing.assert_allclose(ep.r[k], r, rtol=0, atol=1e-15)
        np.testing.assert_allclose(ep.r_dot[k], rd, rtol=0, atol=1e-15)
        out, cs = laws.update(ctrl, cs, t, ps.q, ps.qd, r, rd, rdd)
        ps, applied = plant.step(ps, out.u, 0.01, sc.plant)
        np.testing.assert_allclose(ep.u[k], applied, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ep.S[k], out.S, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ep.e, ep.r - ep.q)
    # metrics of the episode are those of its own records (cost of Eq. 28 written out)
    cost = np.sqrt(sum(float(np.sum(ep.e[k] ** 2)) * 0.01 for k in range(K)))
    assert ep.metrics.cost == pytest.approx(cost, rel=1e-12)
    np.testing.assert_array_equal(ep.metrics.endstop_hits, ps.endstop_hits)


def test_scenario_steps():
    assert episode.Scenario().steps == 2000
    assert episode.Scenario(duration=0.3, dt=0.1).steps == 3  # 0.3 / 0.1 = 2.9999...
    assert episode.Scenario(duration=5.0, dt=0.002).steps == 2500


# ------------------------------------------------------------------------------------------
# Batch equivalence


@pytest.mark.parametrize('variant', ['t2fsmc', 'smc', 't1fsmc'])
def test_parameter_batch_equals_separate_runs(variant):
    rng = np.random.default_rng(31)
    sets = perturbed_t2fsmc_sets(rng)
    for v in sets:
        v['variant'] = variant
    batched = stack_values(sets)
    assert np.shape(batched['fuzzy.e_sets.c']) == (N,)
    assert np.shape(batched['fuzzy.kr_sets.lower']) == (N, 5)
    sc = episode.Scenario(duration=5.0)
    ep_b = episode.run_episode(schema.controller_params(batched), sc)
    assert ep_b.q.shape == (N, 500, 3)
    assert ep_b.metrics.cost.shape == (N,)
    assert ep_b.metrics.endstop_hits.shape == (N, 3)
    costs = []
    for i, v in enumerate(sets):
        ep_i = episode.run_episode(schema.controller_params(v), sc)
        assert_same_episode(ep_b, ep_i, i)
        costs.append(float(ep_i.metrics.cost))
    assert len(set(costs)) == N  # the parameter sets really differ


def test_plant_batch_equals_separate_runs():
    rng = np.random.default_rng(32)
    MS = rng.uniform(0.96, 1.04, (N, 3))
    JS = rng.uniform(0.96, 1.04, (N, 3))
    amp = rng.uniform(0.0, 0.3, (N, 3))
    dist = plant.Disturbance(sine_amplitude=amp, sine_omega=[1.0, 2.0, 3.0])
    cfg = plant.PlantConfig(params=dyn.NOMINAL.scaled(MS, JS), disturbance=dist)
    ctrl = schema.controller_params(schema.defaults('t2fsmc'))
    ep_b = episode.run_episode(ctrl, episode.Scenario(duration=5.0, plant=cfg))
    assert ep_b.q.shape == (N, 500, 3)
    for i in range(N):
        cfg_i = plant.PlantConfig(
            params=dyn.NOMINAL.scaled(MS[i], JS[i]),
            disturbance=plant.Disturbance(sine_amplitude=amp[i], sine_omega=[1.0, 2.0, 3.0]))
        ep_i = episode.run_episode(ctrl, episode.Scenario(duration=5.0, plant=cfg_i))
        assert_same_episode(ep_b, ep_i, i)


def test_population_by_scenario_grid():
    """Controller fields (P, 1, 3) against plant fields (1, S, 3) give episodes (P, S)."""
    rng = np.random.default_rng(33)
    P, S = 3, 2
    sets = perturbed_t2fsmc_sets(rng, P)
    batched = stack_values(sets)
    for name in NUMERIC:
        batched[name] = np.expand_dims(batched[name], 1)
    MS = rng.uniform(0.96, 1.04, (S, 3))
    cfg = plant.PlantConfig(params=dyn.NOMINAL.scaled(MS[None], 1.0))
    sc = episode.Scenario(duration=2.0, plant=cfg)
    ep = episode.run_episode(schema.controller_params(batched), sc)
    assert ep.q.shape == (P, S, 200, 3)
    assert ep.metrics.cost.shape == (P, S)
    for i in range(P):
        for j in range(S):
            ep_ij = episode.run_episode(schema.controller_params(sets[i]), episode.Scenario(
                duration=2.0, plant=plant.PlantConfig(params=dyn.NOMINAL.scaled(MS[j], 1.0))))
            assert_same_episode(ep, ep_ij, (i, j))


@pytest.mark.parametrize('what', ['sine_omega', 'sine_phase', 'step_time', 'q_max', 'phi',
                                  'model'])
def test_batch_over_any_documented_array_field(what):
    """Batching only one array field still gives a batched episode with (N, 3) hit counters.

    Regression (fixed in b8a2f79): batch_shape omitted these fields, so sine_omega/phase/
    step_time crashed in plant._rk4 and q_max/phi/model left endstop_hits (3,).
    """
    vals = np.array([[1.0], [2.0], [3.0]]) * np.ones(3)  # (3, 3), differs per element
    ctrl_v = schema.defaults('smc')
    dist_kw = dict(sine_amplitude=[0.2] * 3, sine_omega=[1.0] * 3, step_magnitude=[0.1] * 3,
                   step_time=[0.5] * 3)
    cfg_kw = {}
    if what in ('sine_omega', 'sine_phase'):
        dist_kw[what] = vals
    elif what == 'step_time':
        dist_kw[what] = 0.3 * vals
    elif what == 'q_max':
        cfg_kw['q_max'] = np.array([np.inf, 1.0, 1.0]) * vals
    elif what == 'phi':
        ctrl_v['switching.function'] = 'sat'
        ctrl_v['switching.phi'] = 0.05 * vals
    else:
        ctrl_v['model.m'] = np.asarray(ctrl_v['model.m']) * (1 + 0.01 * vals)
    cfg = plant.PlantConfig(disturbance=plant.Disturbance(**dist_kw), **cfg_kw)
    ep = episode.run_episode(schema.controller_params(ctrl_v),
                             episode.Scenario(duration=0.5, plant=cfg))
    assert ep.q.shape == (3, 50, 3)
    assert ep.metrics.cost.shape == (3,)
    assert ep.metrics.endstop_hits.shape == (3, 3)


# ------------------------------------------------------------------------------------------
# The paper scenario for every variant


@pytest.mark.parametrize('variant', schema.VARIANTS)
def test_paper_scenario_every_variant(variant):
    values = schema.defaults(variant)
    ep = episode.run_episode(schema.controller_params(values), episode.Scenario())
    assert ep.q.shape == (2000, 3)
    for name in ('q', 'qd', 'u', 'S', 'K_r', 'u_eq', 'u_r'):
        assert np.all(np.isfinite(getattr(ep, name))), name
    limit = np.asarray(values['limits.effort'])
    assert np.all(np.abs(ep.u) <= limit)
    np.testing.assert_array_equal(ep.metrics.endstop_hits, [0, 0, 0])
    m = ep.metrics
    for key, value in m.as_dict().items():
        assert np.all(np.isfinite(value)), key
    # it tracks: over the last 10 s the error is small against the 0.25 m initial error
    # (smc's joint 2 is still reaching at 5 s: K_r - 0 over M22/Kd = 3.2 s per unit of S)
    assert np.all(np.abs(ep.e[1000:]).max(axis=0) < 0.01), np.abs(ep.e[1000:]).max(axis=0)
    assert m.cost_steady < m.cost_transient
