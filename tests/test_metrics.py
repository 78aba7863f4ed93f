"""Tests for cylarm_tuner.metrics against explicit-loop computations and hand-built sequences."""
import math

import numpy as np
import pytest

from cylarm_tuner import metrics

DT = 0.01


def loop_metrics(e, u, dt, limit, gravity_load, settle_time):
    """The metrics of one episode (e, u of shape (K, 3)) with plain Python loops."""
    K = len(e)
    k_settle = min(K, int(round(settle_time / dt)))
    out = {'ise': [0.0] * 3, 'iae': [0.0] * 3, 'tv': [0.0] * 3, 'energy': [0.0] * 3,
           'sat': [0] * 3, 'max_ss': [0.0] * 3}
    total = tr = ss = 0.0
    for k in range(K):
        for j in range(3):
            x = float(e[k][j])
            out['ise'][j] += x * x * dt
            out['iae'][j] += abs(x) * dt
            total += x * x * dt
            if k < k_settle:
                tr += x * x * dt
            else:
                ss += x * x * dt
                out['max_ss'][j] = max(out['max_ss'][j], abs(x))
            w = float(u[k][j]) - gravity_load[j]
            out['energy'][j] += w * w * dt
            if abs(float(u[k][j])) >= limit[j]:
                out['sat'][j] += 1
            if k > 0:
                out['tv'][j] += abs(float(u[k][j]) - float(u[k - 1][j]))
    return {
        'cost': math.sqrt(total), 'cost_transient': math.sqrt(tr), 'cost_steady': math.sqrt(ss),
        'cost_joint': [math.sqrt(x) for x in out['ise']],
        'rmse': [math.sqrt(x / dt / K) for x in out['ise']],
        'iae': out['iae'], 'ise': out['ise'], 'chattering': out['tv'],
        'energy_net': out['energy'], 'saturated': [n / K for n in out['sat']],
        'max_error_steady': out['max_ss'],
    }


def _random_episode(rng, K=1000):
    t = np.arange(K) * DT
    e = np.column_stack([0.25 * np.exp(-t) * np.cos(3 * t), 0.1 * np.exp(-2 * t),
                         0.01 * np.sin(5 * t)]) + 1e-3 * rng.standard_normal((K, 3))
    u = np.clip(rng.uniform(-12, 12, (K, 3)), -10, 10)
    return e, u


def test_against_explicit_loops():
    rng = np.random.default_rng(41)
    e, u = _random_episode(rng)
    g = (0.0, 0.0, -0.32 * 9.81)
    m = metrics.compute(e, u, DT, effort_limit=10.0, gravity_load=g, settle_time=5.0)
    ref = loop_metrics(e, u, DT, [10.0] * 3, g, 5.0)
    for key, value in ref.items():
        np.testing.assert_allclose(getattr(m, key), value, rtol=1e-11, atol=1e-15, err_msg=key)
    assert np.shape(m.cost) == () and np.shape(m.cost_joint) == (3,)
    # the parts are consistent: f^2 = sum of per-joint ISE = transient^2 + steady^2
    assert m.cost ** 2 == pytest.approx(np.sum(m.cost_joint ** 2), rel=1e-12)
    assert m.cost ** 2 == pytest.approx(m.cost_transient ** 2 + m.cost_steady ** 2, rel=1e-12)
    np.testing.assert_array_equal(m.endstop_hits, [0, 0, 0])


def test_cost_of_known_signals():
    """Closed forms: constant error, and a sampled sine (right-rectangle sums)."""
    K = 2000  # 20 s
    e = np.zeros((K, 3))
    e[:, 0] = 0.1  # 0.1 rad for 20 s: int e^2 = 0.2
    e[:, 2] = -0.02  # int e^2 = 0.008, int |e| = 0.4
    m = metrics.compute(e, np.zeros((K, 3)), DT)
    assert m.cost == pytest.approx(math.sqrt(0.2 + 0.008), rel=1e-12)
    np.testing.assert_allclose(m.cost_joint, [math.sqrt(0.2), 0.0, math.sqrt(0.008)], rtol=1e-12)
    np.testing.assert_allclose(m.rmse, [0.1, 0.0, 0.02], rtol=1e-12)
    np.testing.assert_allclose(m.iae, [2.0, 0.0, 0.4], rtol=1e-12)
    np.testing.assert_allclose(m.ise, [0.2, 0.0, 0.008], rtol=1e-12)
    # transient [0, 5 s) and steady [5 s, 20 s]
    assert m.cost_transient == pytest.approx(math.sqrt(0.25 * 0.208), rel=1e-12)
    assert m.cost_steady == pytest.approx(math.sqrt(0.75 * 0.208), rel=1e-12)
    np.testing.assert_allclose(m.max_error_steady, [0.1, 0.0, 0.02], rtol=1e-15)
    # a whole number of periods of a sine: int sin^2 = T/2 (exact for the rectangle rule too)
    t = np.arange(K) * DT
    e2 = np.column_stack([np.sin(2 * np.pi * t / 4.0)] * 3)
    m2 = metrics.compute(e2, np.zeros((K, 3)), DT)
    np.testing.assert_allclose(m2.ise, 10.0, rtol=1e-12)
    np.testing.assert_allclose(m2.rmse, 1 / math.sqrt(2), rtol=1e-12)


def test_chattering_total_variation():
    K = 101
    u = np.zeros((K, 3))
    u[:, 0] = np.where(np.arange(K) % 2 == 0, 1.0, -1.0)  # alternating +-1: 2 per flip
    u[:, 1] = np.linspace(0.0, 5.0, K)                    # monotone ramp: TV = 5
    u[:, 2] = 3.0                                         # constant: 0
    m = metrics.compute(np.zeros((K, 3)), u, DT)
    np.testing.assert_allclose(m.chattering, [2.0 * (K - 1), 5.0, 0.0], rtol=1e-12)
    # a single step of height h counts h
    u2 = np.zeros((K, 3))
    u2[50:, :] = [1.0, -2.0, 0.5]
    np.testing.assert_allclose(metrics.compute(np.zeros((K, 3)), u2, DT).chattering,
                               [1.0, 2.0, 0.5], rtol=1e-15)


def test_energy_net_of_gravity_load():
    K = 2000
    m3g = 0.32 * 9.81
    u = np.zeros((K, 3))
    u[:, 2] = -m3g  # exactly the holding effort G3 = -m3 g
    g = (0.0, 0.0, -m3g)
    m = metrics.compute(np.zeros((K, 3)), u, DT, gravity_load=g)
    np.testing.assert_allclose(m.energy_net, 0.0, atol=1e-20)
    # without the gravity correction it would be (m3 g)^2 * 20 s, about 197 N^2 s
    m0 = metrics.compute(np.zeros((K, 3)), u, DT)
    assert m0.energy_net[2] == pytest.approx(m3g ** 2 * 20.0, rel=1e-12)
    assert 196 < m0.energy_net[2] < 198  # docs/design.md §6
    # extra effort on top of the load counts as (u - G)^2
    u[:, 0] = 0.5
    u[:, 2] += 1.0
    m1 = metrics.compute(np.zeros((K, 3)), u, DT, gravity_load=g)
    np.testing.assert_allclose(m1.energy_net, [0.25 * 20, 0.0, 1.0 * 20], rtol=1e-12)


def test_saturated_fraction():
    u = np.array([[10.0, 0.0, 2.0], [9.99, -5.0, -2.0], [-10.0, 5.0, 1.0], [0.0, 5.0, 2.0]])
    m = metrics.compute(np.zeros((4, 3)), u, DT, effort_limit=[10.0, 5.0, 2.0])
    np.testing.assert_allclose(m.saturated, [0.5, 0.75, 0.75], rtol=1e-15)
    m_scalar = metrics.compute(np.zeros((4, 3)), u, DT, effort_limit=10.0)
    np.testing.assert_allclose(m_scalar.saturated, [0.5, 0.0, 0.0], rtol=1e-15)


def test_settle_time_split_edges():
    rng = np.random.default_rng(42)
    e, u = _random_episode(rng, K=300)
    # settle after the end: everything is transient, the steady part is empty, so its
    # figures are undefined (nan), not a perfect 0
    m = metrics.compute(e, u, DT, settle_time=10.0)
    assert np.isnan(m.cost_steady)
    assert m.cost_transient == pytest.approx(float(m.cost), rel=1e-12)
    assert np.isnan(m.max_error_steady).all() and m.max_error_steady.shape == (3,)
    batch = metrics.compute(np.stack([e, e]), np.stack([u, u]), DT, settle_time=10.0)
    assert batch.cost_steady.shape == (2,) and np.isnan(batch.cost_steady).all()
    assert batch.max_error_steady.shape == (2, 3)
    # settle at 0: everything is steady
    m0 = metrics.compute(e, u, DT, settle_time=0.0)
    assert m0.cost_transient == 0.0
    assert m0.cost_steady == pytest.approx(float(m0.cost), rel=1e-12)
    np.testing.assert_allclose(m0.max_error_steady, np.abs(e).max(axis=0), rtol=1e-15)
    # an arbitrary split: sample k belongs to the steady part iff k >= round(settle / dt)
    m1 = metrics.compute(e, u, DT, settle_time=1.234)
    k = 123
    assert m1.cost_transient == pytest.approx(math.sqrt(np.sum(e[:k] ** 2) * DT), rel=1e-12)
    assert m1.cost_steady == pytest.approx(math.sqrt(np.sum(e[k:] ** 2) * DT), rel=1e-12)


def test_batch_axes():
    rng = np.random.default_rng(43)
    B = (2, 4)
    K = 300
    e = 0.1 * rng.standard_normal(B + (K, 3))
    u = rng.uniform(-11, 11, B + (K, 3)).clip(-10, 10)
    limit = rng.choice([5.0, 10.0], B + (3,))
    g = np.zeros(B + (3,))
    g[..., 2] = -rng.uniform(3.0, 3.3, B)
    hits = rng.integers(0, 3, B + (3,))
    m = metrics.compute(e, u, DT, effort_limit=limit, gravity_load=g, settle_time=1.0,
                        endstop_hits=hits)
    assert np.shape(m.cost) == B and np.shape(m.cost_transient) == B
    assert np.shape(m.rmse) == B + (3,) and np.shape(m.chattering) == B + (3,)
    for i in range(B[0]):
        for j in range(B[1]):
            ref = loop_metrics(e[i, j], u[i, j], DT, limit[i, j], g[i, j], 1.0)
            item = m.item((i, j))
            for key, value in ref.items():
                np.testing.assert_allclose(getattr(item, key), value, rtol=1e-11, atol=1e-15,
                                           err_msg=key)
            np.testing.assert_array_equal(item.endstop_hits, hits[i, j])
    d = m.as_dict()
    assert set(d) == {f for f in metrics.Metrics.__dataclass_fields__}
