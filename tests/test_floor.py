"""Tests for cylarm_tuner.floor (the floor of f, issue 20 item 1) and episode.replay: the lower
bound is below every f the project computes on the paper scenario and below the achievable f,
the shipped optimal effort sequence replays to its f through the project's plant, the bound's
relaxation holds against independent references (brute force over the real plant on a tiny
horizon, random admissible trajectories, a grid search of the QP), bad options are refused."""
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from cylarm_controller_node import schema
from cylarm_sim_node import plant
from cylarm_tuner import episode, floor

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / 'docs' / 'report' / 'floor.json'
RESULTS = ROOT / 'docs' / 'report' / 'results.json'


@pytest.fixture(scope='module')
def doc():
    return floor.load(SHIPPED)


@pytest.fixture(scope='module')
def bound():
    return floor.lower_bound(episode.Scenario(), floor.DEFAULT_WINDOW)


def test_replay_is_the_closed_loop_episode():
    """An episode's applied efforts, replayed open loop, give its states and f bit for bit."""
    sc = episode.Scenario(duration=2.0)
    ep = episode.run_episode(schema.controller_params(schema.defaults('smc')), sc)
    rp = episode.replay(ep.u, sc)
    np.testing.assert_array_equal(rp.q[:-1], ep.q)
    np.testing.assert_array_equal(rp.u, ep.u)
    assert rp.metrics.cost == ep.metrics.cost
    with pytest.raises(ValueError, match='shape'):
        episode.replay(ep.u[:-1], sc)


def test_shipped_effort_replays_to_its_f(doc):
    """The shipped optimal effort sequence, through the project's own plant, gives the f the
    file states (and CasADi's within floor.REPLAY_TOL), without touching an end stop."""
    sc = floor.scenario_of(doc)
    assert sc.steps == 2000 and doc['scenario']['duration'] == 20.0
    rp = episode.replay(floor.effort_of(doc), sc)
    a = doc['achievable']
    assert rp.metrics.cost == pytest.approx(a['f'], rel=1e-12)
    assert abs(rp.metrics.cost - a['casadi_f']) <= floor.REPLAY_TOL
    np.testing.assert_allclose(rp.metrics.ise, a['ise'], rtol=1e-10)
    assert not np.any(rp.endstop_hits)
    assert np.all(np.abs(rp.u) <= 10.0)


def test_bound_is_the_shipped_one_and_below_the_achievable(doc, bound):
    assert bound['f'] == pytest.approx(doc['bound']['f'], rel=1e-9)
    assert bound['f'] < doc['achievable']['f']
    for j in range(3):   # joint by joint too
        assert bound['ise'][j] <= doc['achievable']['ise'][j]


def test_bound_below_every_f_the_project_computes(doc, bound):
    """The shipped parameter sets run by the episode code, and the tuning-scenario figures of
    results.json (its campaign tuned on the nominal paper scenario, 20 s), are above it."""
    costs = floor.shipped_costs(episode.Scenario())
    assert set(costs) == set(floor.SHIPPED)
    for name, f in costs.items():
        assert bound['f'] < f, name
        assert doc['variants'][name]['f'] == pytest.approx(f, rel=1e-12)
    res = json.loads(RESULTS.read_text())
    spec = res['campaign']['spec']
    assert spec['scenarios'] == ['nominal'] and spec['duration'] == 20.0
    fs = [s['f_tuning'] for row in res['rows'] for s in row['per_seed'].values()]
    assert len(fs) >= 40
    assert bound['f'] < min(fs)


def _vertices_replay(sc, n_periods, levels=(-10.0, 0.0, 10.0)):
    """Every effort sequence with u_j[k] in `levels` for n_periods periods (all joints at once),
    through the plant in one batch: the sampled errors (N, n_periods + 1, 3)."""
    per_joint = list(itertools.product(levels, repeat=n_periods))   # (3^n,) sequences
    idx = np.array(list(itertools.product(range(len(per_joint)), repeat=3)))
    seq = np.array(per_joint)                                        # (M, n)
    u = np.stack([seq[idx[:, j]] for j in range(3)], axis=-1)         # (N, n, 3)
    state = plant.PlantState.initial(batch=(len(u),))
    t = np.arange(n_periods + 1) * sc.dt
    r = sc.reference(t)[0]
    e = np.empty((len(u), n_periods + 1, 3))
    e[:, 0] = r[0] - state.q
    for k in range(n_periods):
        state, _ = plant.step(state, u[:, k], sc.dt, sc.plant)
        e[:, k + 1] = r[k + 1] - state.q
    return e


def test_brute_force_over_the_real_plant_never_beats_the_bound():
    """Tiny horizon: every {-10, 0, 10}^3 effort of 3 periods (19683 trajectories of the real
    plant); each joint's sampled ISE is at least that joint's bound over those 4 samples."""
    sc = episode.Scenario()
    lb = floor.lower_bound(sc, window=4 * sc.dt)
    e = _vertices_replay(sc, 3)
    ise = (e * e).sum(axis=1) * sc.dt          # (N, 3), samples 0..3
    for j in range(3):
        assert lb['joints'][j]['samples'] == 4
        assert ise[:, j].min() >= lb['ise'][j] * (1 - 1e-12), j
    # and the bound is not vacuous: the best vertex is within a few % of it on joints 2, 3
    assert ise[:, 1].min() <= 1.05 * lb['ise'][1] and ise[:, 2].min() <= 1.05 * lb['ise'][2]


def test_random_admissible_trajectories_stay_inside_the_relaxation(bound):
    """Random efforts (uniform, bang-bang, joint 1 spun at full torque to fling joint 2) of the
    real plant: every period's alpha_k and beta_k (read off the samples) lies in the enclosure,
    and no trajectory's windowed ISE of a joint is below that joint's bound."""
    sc = episode.Scenario(duration=1.0)
    n = max(j['samples'] for j in bound['joints'])
    R = floor.reach(sc, n)
    rng = np.random.default_rng(20)
    N = 300
    u = rng.uniform(-10, 10, (N, sc.steps, 3))
    u[:100] = 10.0 * np.sign(u[:100])
    u[100:150, :, 0] = 10.0                       # joint 1 spun up
    u[150:200, :, 0] = 10.0 * np.sign(np.sin(np.arange(sc.steps) * 0.7))[None]   # chattered
    state = plant.PlantState.initial(batch=(N,))
    q, qd = [state.q], [state.qd]
    for k in range(n):
        state, _ = plant.step(state, u[:, k], sc.dt, sc.plant)
        q.append(state.q)
        qd.append(state.qd)
    q, qd, h = np.stack(q, 1), np.stack(qd, 1), sc.dt
    alpha = 2.0 * (q[:, 1:] - q[:, :-1] - h * qd[:, :-1]) / h ** 2
    beta = (qd[:, 1:] - qd[:, :-1]) / h
    free = ~np.any(state.endstop_hits, axis=1)   # contacts change the update; checked apart
    lo, hi = R.acc[None, :n, :, 0], R.acc[None, :n, :, 1]
    slack = 1e-6 * (1.0 + np.abs(R.acc[None, :n, :, 1]))   # rounding of the differences
    ok = np.isfinite(hi)
    for x in (alpha, beta):
        assert np.all(((x >= lo - slack) & (x <= hi + slack)) | ~ok | ~free[:, None, None])
    r = sc.reference(np.arange(n + 1) * h)[0]
    e = r[None] - q
    for j, jr in enumerate(bound['joints']):
        m = jr['samples']
        ise = (e[:, :m, j] ** 2).sum(axis=1) * h
        assert ise.min() >= jr['bound'] * (1 - 1e-12), j


def test_joint_qp_against_a_grid_search():
    """The certified QP value of one joint on a tiny horizon against an exhaustive grid of its
    accelerations (tied: 3 periods; untied: 2 periods, alpha and beta apart)."""
    h = 0.01
    r = np.array([0.25, 0.25, 0.249, 0.248])
    acc = np.array([[-6.25, 6.25], [-6.0, 7.0], [-5.0, 8.0]])
    res = floor.joint_floor(r, 0.0, 0.0, h, acc, tied=True)
    z = np.stack(np.meshgrid(*[np.linspace(a, b, 61) for a, b in acc], indexing='ij'), -1)
    z = z.reshape(-1, 3)   # x_k / h^2 = sum_{j<k} (k - j - 1/2) a_j
    x = np.stack([0 * z[:, 0], 0.5 * z[:, 0], 1.5 * z[:, 0] + 0.5 * z[:, 1],
                  2.5 * z[:, 0] + 1.5 * z[:, 1] + 0.5 * z[:, 2]], -1)
    best = (h * (r - h * h * x) ** 2).sum(axis=1).min()
    assert best * (1 - 1e-3) <= res['bound'] <= best
    r3 = r[:3]
    res2 = floor.joint_floor(r3, 0.0, 0.0, h, acc[:2], tied=False)
    g = [np.linspace(*acc[0], 41), np.linspace(*acc[1], 41)]
    a0, a1, b0, b1 = (v.ravel() for v in np.meshgrid(g[0], g[1], g[0], g[1], indexing='ij'))
    x = np.stack([0 * a0, 0.5 * a0, 0.5 * a0 + b0 + 0.5 * a1], -1)   # alpha_0, alpha_1, beta_0
    best2 = (h * (r3 - h * h * x) ** 2).sum(axis=1).min()
    assert best2 * (1 - 1e-3) <= res2['bound'] <= best2


def test_percent_above():
    rows = floor.percent_above({'a': 0.11, 'b': 0.1}, 0.1, 0.105)
    assert rows['a']['above_floor_pct'] == pytest.approx(10.0)
    assert rows['a']['above_achievable_pct'] == pytest.approx(100 * (0.11 / 0.105 - 1))
    assert rows['b']['above_floor_pct'] == pytest.approx(0.0)
    with pytest.raises(ValueError):
        floor.percent_above({'a': 0.1}, 0.0, 0.1)


def test_command_writes_a_file_that_replays(tmp_path, capsys):
    """A short scenario end to end: the file loads, replays and keeps bound <= achievable."""
    out = tmp_path / 'floor.json'
    assert floor.main(['--out', str(out), '--duration', '0.5', '--window', '0.3']) == 0
    d = floor.load(out)
    assert d['scenario']['duration'] == 0.5 and d['bound']['window_s'] == 0.3
    rp = episode.replay(floor.effort_of(d), floor.scenario_of(d))
    assert rp.metrics.cost == pytest.approx(d['achievable']['f'], rel=1e-12)
    assert d['bound']['f'] <= d['achievable']['f'] <= d['variants']['ot2fsmc']['f']
    err = capsys.readouterr().err
    assert 'lower bound f >=' in err and f'wrote {out}' in err
    assert 'seconds' not in json.dumps(d['achievable'])   # the same bytes wherever it runs
    # --quiet: the last line only; the same file
    again = tmp_path / 'quiet.json'
    assert floor.main(['--out', str(again), '--duration', '0.5', '--window', '0.3',
                       '--quiet']) == 0
    assert capsys.readouterr().err == f'floor: wrote {again}\n'
    assert json.loads(again.read_text())['bound'] == d['bound']


def test_a_stop_the_caller_noted_before_stops_the_floor_at_once(tmp_path, capsys):
    from cylarm_common.exits import NotedStop
    out = tmp_path / 'never.json'
    with NotedStop() as stop:
        stop.signum = 2                 # as a Ctrl-C noted by the caller (campaign) would be
        assert floor.main(['--out', str(out), '--duration', '0.5', '--window', '0.3'],
                          stop) == 0
    assert capsys.readouterr().err == 'floor: interrupted; nothing written\n'
    assert not out.exists()


@pytest.mark.parametrize('args, message', [
    (['--window', '-1'], "argument --window: '-1' is not a finite number >= 0"),
    (['--window', 'nan'], "argument --window: 'nan' is not a finite number >= 0"),
    (['--window', '30'], '--window must be between 2 periods'),
    (['--duration', '0.015'], '--duration must be a whole number of periods'),
    (['--tol', '0'], '--tol must be > 0'),
    (['--max-iter', '0'], '--max-iter must be >= 1'),
    (['--max-iter', 'x'], "argument --max-iter: invalid int value: 'x'"),
    ([], 'the following arguments are required: --out'),
])
def test_bad_options_are_one_line(tmp_path, capsys, args, message):
    argv = args if not args else ['--out', str(tmp_path / 'f.json')] + args
    with pytest.raises(SystemExit) as exc:
        floor.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err, err
    assert not (tmp_path / 'f.json').exists()


def test_out_that_cannot_be_written_is_refused_first(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        floor.main(['--out', str(tmp_path)])
    assert exc.value.code == 2
    assert 'is a directory' in capsys.readouterr().err


def test_load_refuses_other_files(tmp_path):
    p = tmp_path / 'x.json'
    p.write_text('{"format": "something else"}')
    with pytest.raises(ValueError, match='not a cylarm_tuner.floor file'):
        floor.load(p)


def test_ctrl_c_during_the_optimal_control_writes_nothing(tmp_path):
    """SIGINT while IPOPT runs: IPOPT is asked to stop, status 0, one line, no file."""
    import signal
    import subprocess
    import sys
    out = tmp_path / 'floor.json'
    proc = subprocess.Popen([sys.executable, '-m', 'cylarm_tuner.floor', '--out', str(out)],
                            stderr=subprocess.PIPE, text=True)
    lines = []
    try:
        for line in proc.stderr:
            lines.append(line)
            if 'optimal control of' in line:
                proc.send_signal(signal.SIGINT)
                break
        rest = proc.communicate(timeout=60)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, ''.join(lines) + rest
    assert rest.strip().splitlines()[-1] == 'floor: interrupted; nothing written', rest
    assert not out.exists()
