"""The offline tuner: search space, objective, the tune CLI (determinism, resume), push."""
from __future__ import annotations

import json
import signal
import sys
import threading
import time

import numpy as np
import pytest

from cylarm_controller_node import schema
from cylarm_controller_node.laws import VARIANTS
from cylarm_sim_node.plant import Disturbance, PlantConfig
from cylarm_tuner import push as push_mod
from cylarm_tuner import scenarios
from cylarm_tuner import tune as tune_mod
from cylarm_tuner import tuning
from cylarm_tuner.episode import Scenario, run_episode
from cylarm_tuner.objective import TuningProblem
from cylarm_tuner.space import MIN_SIGMA_GAP, SearchSpace
from cylarm_tuner.woa_state import state_from_dict
from stops import LLVM_CALLBACKS_IN_RAISING, Watched, at_moments, no_traceback, stopped_at

SHORT = 2.0  # s: short episodes keep the suite quick


# ---------------------------------------------------------------------------------------------
# Search space

@pytest.mark.parametrize('variant', VARIANTS)
def test_space_is_the_schemas_tunable_used_parameters(variant):
    space = SearchSpace.for_variant(variant)
    chosen = [p for p in schema.PARAMS if p.tunable and p.used_by(variant)]
    assert space.param_names == tuple(p.name for p in chosen)
    names, lo, hi = [], [], []
    for p in chosen:
        names += [p.name] if p.type == 'double' else [f'{p.name}[{i}]' for i in range(p.length)]
        lo += [p.search_range[0]] * p.size
        hi += [p.search_range[1]] * p.size
    assert space.names == tuple(names)
    assert space.dim == len(names) == space.lower.size == space.upper.size
    np.testing.assert_array_equal(space.lower, lo)
    np.testing.assert_array_equal(space.upper, hi)
    assert ('smc.kr' in space.slices) == (variant == 'smc')
    assert ('fuzzy.kr_scale' in space.slices) == (variant != 'smc')
    assert 'gains.kp[0]' in space.names and 'joints' not in space.slices


def test_ot2fsmc_tunes_the_t2fsmc_law():
    a, b = SearchSpace.for_variant('ot2fsmc'), SearchSpace.for_variant('t2fsmc')
    assert a.names == b.names and a.dim == 28
    assert SearchSpace.for_variant('smc').dim == 12
    with pytest.raises(ValueError):
        SearchSpace.for_variant('pid')


@pytest.mark.parametrize('variant', VARIANTS)
def test_defaults_round_trip(variant):
    space = SearchSpace.for_variant(variant)
    d = schema.defaults(variant)
    x = space.encode(d)
    assert x.shape == (space.dim,) and _inside(space, x)
    assert space.decode(x, d) == schema.defaults(variant)
    np.testing.assert_array_equal(space.encode(space.decode(x, d)), x)


def test_decode_encode_round_trip_on_valid_points():
    space = SearchSpace.for_variant('ot2fsmc')
    rng = np.random.default_rng(1)
    X = space.repair(rng.uniform(space.lower, space.upper, (200, space.dim)))  # valid points
    values = space.decode(X)
    assert np.asarray(values['gains.kp']).shape == (200, 3)
    assert np.asarray(values['fuzzy.e_sets.c']).shape == (200,)
    np.testing.assert_array_equal(space.encode(values), X)  # exact, on repaired points
    np.testing.assert_array_equal(space.repair(X), X)  # the repair is idempotent


@pytest.mark.parametrize('variant', VARIANTS)
def test_random_candidates_decode_to_valid_sets(variant):
    space = SearchSpace.for_variant(variant)
    rng = np.random.default_rng(7)
    X = rng.uniform(space.lower, space.upper, (400, space.dim))
    X[:50] = np.where(rng.random((50, space.dim)) < 0.5, space.lower, space.upper)  # corners
    X[50:60] = rng.uniform(-10.0, 100.0, (10, space.dim))  # out of the box: clipped first
    values = space.decode(X, schema.defaults(variant))
    for i in range(X.shape[0]):
        row = space.row(values, i)
        assert schema.validate(row) == [], (i, schema.validate(row))
        x = space.encode(row)
        assert _inside(space, x)
    schema.controller_params(values)  # the batched law builds (fuzzy.prepare checks too)


def test_repair_behaviour_is_as_documented():
    space = SearchSpace.for_variant('ot2fsmc')
    d = schema.defaults('ot2fsmc')
    x = space.encode(d)
    i, j, k, m = (space.slices[f'fuzzy.{s}_sets.sigma_{b}'].start
                  for s in ('e', 'de') for b in ('lower', 'upper'))
    lo, hi = space.slices['fuzzy.kr_sets.lower'], space.slices['fuzzy.kr_sets.upper']
    X = np.tile(x, (4, 1))
    X[0, [i, j]] = 0.4, 0.3  # swapped pair: sorted
    X[1, [i, j]] = 0.3, 0.302  # too narrow: upper raised to lower + gap
    X[2, [i, j]] = 0.6, 0.6  # at the top of the box: upper = bound, lower = bound - gap
    X[3, [k, m]] = 0.05, 0.05  # at the bottom: (0.05, 0.05 + gap)
    X[0, lo] = [0.9, 0.1, 0.5, 0.3, 0.7]
    X[0, hi] = [0.2, 0.0, 0.6, 0.4, 0.35]
    R = space.repair(X)
    np.testing.assert_array_equal(R[0, [i, j]], [0.3, 0.4])
    np.testing.assert_allclose(R[1, [i, j]], [0.3, 0.3 + MIN_SIGMA_GAP], rtol=0, atol=1e-15)
    np.testing.assert_allclose(R[2, [i, j]], [0.6 - MIN_SIGMA_GAP, 0.6], rtol=0, atol=1e-15)
    np.testing.assert_allclose(R[3, [k, m]], [0.05, 0.05 + MIN_SIGMA_GAP], rtol=0, atol=1e-15)
    a, b = np.sort([0.9, 0.1, 0.5, 0.3, 0.7]), np.sort([0.2, 0.0, 0.6, 0.4, 0.35])
    np.testing.assert_array_equal(R[0, lo], np.minimum(a, b))
    np.testing.assert_array_equal(R[0, hi], np.maximum(a, b))
    assert np.all(np.diff(R[0, lo]) >= 0) and np.all(np.diff(R[0, hi]) >= 0)
    assert np.all(R[0, lo] <= R[0, hi])
    for r in range(4):
        assert schema.validate(space.decode(R[r], d)) == []
    # untouched coordinates stay as they were
    others = [c for c in range(space.dim) if c not in (i, j, k, m) and not lo.start <= c < hi.stop]
    np.testing.assert_array_equal(R[:, others], X[:, others])


# ---------------------------------------------------------------------------------------------
# Objective

def _inside(space, x):
    return bool(np.all((x >= space.lower) & (x <= space.upper)))


def _random_X(space, n, seed=3):
    return np.random.default_rng(seed).uniform(space.lower, space.upper, (n, space.dim))


def test_batch_equals_separate_evaluations():
    prob = TuningProblem('ot2fsmc', 'nominal,corners,disturbance', duration=SHORT)
    assert prob.n_scenarios == 6
    X = _random_X(prob.space, 5)
    batch = prob.evaluate(X)
    assert batch['cost'].shape == (5,) and batch['scenario_cost'].shape == (5, 6)
    single = np.array([prob(X[i:i + 1])[0] for i in range(5)])
    np.testing.assert_allclose(batch['cost'], single, rtol=1e-12, atol=0)
    np.testing.assert_allclose(batch['cost'], batch['scenario_cost'].mean(axis=1), rtol=1e-15)


def test_a_split_population_gives_identical_costs():
    """Costs do not depend on which candidates share a batch (what lets the campaign engine
    split a population anywhere)."""
    prob = TuningProblem(duration=SHORT, scenarios='nominal,random:2')
    X = _random_X(prob.space, 9, seed=5)
    ref = prob(X)
    parts = np.concatenate([prob(c) for c in np.array_split(X, 3)])
    np.testing.assert_array_equal(parts, ref)
    np.testing.assert_array_equal(prob(X[::-1]), ref[::-1])


def test_surface_ablation_tunes_only_the_surface_gains():
    space = SearchSpace.for_variant('t2fsmc-surface')
    assert space.variant == 't2fsmc' and space.name == 't2fsmc-surface'
    assert space.param_names == ('gains.kp', 'gains.ki', 'gains.kd') and space.dim == 9
    values = space.decode(space.lower)
    untuned = schema.defaults('t2fsmc', preset=False)
    assert values['variant'] == 't2fsmc'
    assert all(values[k] == untuned[k] for k in untuned if k.startswith('fuzzy.'))
    smc = SearchSpace.for_variant('smc')  # the SMC set: Kp, Ki, Kd and its K_r
    assert smc.param_names == ('gains.kp', 'gains.ki', 'gains.kd', 'smc.kr')
    with pytest.raises(ValueError):
        SearchSpace.for_variant('smc-surface')


def test_default_set_costs_what_run_episode_says():
    """Independent path: the plain schema defaults through run_episode, plant by plant."""
    d = schema.defaults('ot2fsmc')
    prob = TuningProblem('ot2fsmc', ['nominal', 'corners', 'disturbance'], duration=SHORT)
    got = prob.evaluate(prob.space.encode(d)[None])
    ctrl = schema.controller_params(d)
    plants = [PlantConfig()]
    plants += [PlantConfig().with_uncertainty(ms, js) for ms in (0.96, 1.04) for js in (0.96, 1.04)]
    plants.append(PlantConfig(disturbance=Disturbance(
        sine_amplitude=[0.2, 0.5, 0.5], sine_omega=[2.0, 2.0, 2.0])))
    want = [float(run_episode(ctrl, Scenario(duration=SHORT, plant=p)).metrics.cost)
            for p in plants]
    np.testing.assert_allclose(got['scenario_cost'][0], want, rtol=1e-12, atol=0)
    assert prob.labels[:5] == ['nominal', 'm-4% J-4%', 'm-4% J+4%', 'm+4% J-4%', 'm+4% J+4%']


def test_aggregate_max_and_chattering_weight():
    space = SearchSpace.for_variant('ot2fsmc')
    X = _random_X(space, 3)
    mean = TuningProblem(scenarios='nominal,corners', duration=SHORT).evaluate(X)
    mx = TuningProblem(scenarios='nominal,corners', duration=SHORT, aggregate='max')(X)
    np.testing.assert_array_equal(mx, mean['scenario_cost'].max(axis=1))
    w = TuningProblem(scenarios='nominal,corners', duration=SHORT, chattering_weight=1e-3)(X)
    np.testing.assert_allclose(w, mean['cost'] + 1e-3 * mean['chattering'].mean(axis=(1, 2)),
                               rtol=1e-14)
    with pytest.raises(ValueError):
        TuningProblem(aggregate='median')
    with pytest.raises(ValueError):
        TuningProblem(scenarios='nominal,windy')


def test_random_scenarios_are_seeded_and_within_uncertainty():
    a = scenarios.plant_cases('random:4', seed=11)
    b = scenarios.plant_cases(['random:4'], seed=11)
    c = scenarios.plant_cases('random:4', seed=12)
    assert a == b and a != c and len(a) == 4
    scales = np.array([case.m_scale + case.J_scale for case in a])
    assert np.all((scales >= 0.96) & (scales <= 1.04))
    cfg = scenarios.batched_plant(a)
    assert cfg.params.m.shape == (1, 4, 3) and cfg.disturbance.sine_amplitude.shape == (1, 4, 3)


def test_non_finite_costs_become_inf(monkeypatch):
    prob = TuningProblem(duration=SHORT)
    monkeypatch.setattr(prob, '_evaluate_batch', lambda X: (
        np.array([[np.nan], [np.inf], [0.5]]), np.zeros((3, 1, 3))))
    np.testing.assert_array_equal(prob(np.zeros((3, prob.space.dim))), [np.inf, np.inf, 0.5])


# ---------------------------------------------------------------------------------------------
# The tune CLI

BASE_ARGS = ['--population', '6', '--iterations', '4', '--duration', str(SHORT), '--quiet',
             '--out', 'out/t.yaml']


@pytest.fixture
def fixed_date(monkeypatch):
    monkeypatch.setenv('SOURCE_DATE_EPOCH', '1700000000')


def _run_in(path, monkeypatch, args, hook=None):
    path.mkdir(exist_ok=True)
    monkeypatch.chdir(path)
    return tune_mod.main(args, hook=hook)


def test_tune_is_deterministic_and_writes_a_loadable_complete_file(tmp_path, monkeypatch,
                                                                    fixed_date):
    assert _run_in(tmp_path / 'a', monkeypatch, BASE_ARGS) == 0
    assert _run_in(tmp_path / 'b', monkeypatch, BASE_ARGS) == 0
    fa, fb = (tmp_path / d / 'out' / 't.yaml' for d in 'ab')
    assert fa.read_text() == fb.read_text()  # same best, same file (date pinned)
    for d in 'ab':
        assert (tmp_path / d / 'out' / 't.history.json').is_file()
        assert (tmp_path / d / 'out' / 't.ckpt.json').is_file()

    values = schema.load_params_file(fa)
    assert set(values) == {p.name for p in schema.PARAMS}  # the complete set
    assert values['variant'] == 'ot2fsmc'
    assert schema.validate(values) == []
    hist = json.loads((tmp_path / 'a' / 'out' / 't.history.json').read_text())
    assert len(hist['best_cost']) == 4 and hist['completed'] == 4
    assert all(x >= y for x, y in zip(hist['best_cost'], hist['best_cost'][1:]))
    assert hist['final_cost'] <= hist['default_cost']  # agent 0 is the default set
    # the file holds exactly the best: same numbers as the WOA leader, same cost
    ckpt = json.loads((tmp_path / 'a' / 'out' / 't.ckpt.json').read_text())
    state = state_from_dict(ckpt['woa'])
    assert state.coordinates == 'centred'  # the default
    space = SearchSpace.for_variant('ot2fsmc')
    best_x = 0.5 * (state.lower + state.upper) + state.leader * 0.5 * (state.upper - state.lower)
    best = space.decode(np.clip(best_x, state.lower, state.upper), schema.defaults('ot2fsmc'))
    assert {k: values[k] for k in space.param_names} == {k: best[k] for k in space.param_names}
    cost = run_episode(schema.controller_params(values), Scenario(duration=SHORT)).metrics.cost
    assert float(cost) == pytest.approx(hist['final_cost'], rel=1e-12)
    text = fa.read_text()
    for needle in ('cost ', 'seed 0', 'population 6', 'iterations 4/4', 'scenarios nominal',
                   'aggregate mean', 'reproduce: tune --variant ot2fsmc', 'date 2023-11-14'):
        assert needle in text


def test_interrupt_writes_best_so_far_and_resume_matches(tmp_path, monkeypatch, fixed_date,
                                                          capsys):
    args = BASE_ARGS[:] + ['--checkpoint-every', '2']
    args[args.index('--iterations') + 1] = '6'
    assert _run_in(tmp_path / 'full', monkeypatch, args) == 0
    full = (tmp_path / 'full' / 'out' / 't.yaml').read_text()

    seen = {}

    def ctrl_c_at_3(state):
        if state.t == 3:
            ck = json.loads((tmp_path / 'cut' / 'out' / 't.ckpt.json').read_text())
            seen['periodic'] = ck['woa']['t']  # the checkpoint of iteration 2 is on disk
            raise KeyboardInterrupt

    capsys.readouterr()
    assert _run_in(tmp_path / 'cut', monkeypatch, args, hook=ctrl_c_at_3) == 0  # a stop asked for
    err = capsys.readouterr().err
    assert seen['periodic'] == 2
    assert 'interrupted after 3/6' in err and 'tune --resume out/t.ckpt.json' in err
    cut = tmp_path / 'cut' / 'out'
    partial = schema.load_params_file(cut / 't.yaml')
    assert schema.validate(partial) == [] and 'INTERRUPTED' in (cut / 't.yaml').read_text()
    assert json.loads((cut / 't.ckpt.json').read_text())['woa']['t'] == 3

    with pytest.raises(SystemExit) as exc:  # result options come from the checkpoint
        tune_mod.main(['--resume', 'out/t.ckpt.json', '--seed', '5', '--quiet'])
    assert exc.value.code == 2
    assert tune_mod.main(['--resume', 'out/t.ckpt.json', '--quiet']) == 0
    assert (cut / 't.yaml').read_text() == full  # the same result, the same file
    h_full = json.loads((tmp_path / 'full' / 'out' / 't.history.json').read_text())
    h_cut = json.loads((cut / 't.history.json').read_text())
    assert h_cut['best_cost'] == h_full['best_cost']


def test_a_checkpoint_of_an_unknown_woa_state_version_is_refused_and_kept(tmp_path, monkeypatch,
                                                                       fixed_date, capsys):
    """A WOA state of another version (1: a bool `normalise`) is refused with one line naming
    the version; the checkpoint and the parameter file are left as they were."""
    args = BASE_ARGS + ['--checkpoint-every', '2']

    def stop_at_2(state):
        if state.t == 2:
            raise KeyboardInterrupt

    assert _run_in(tmp_path / 'old', monkeypatch, args, hook=stop_at_2) == 0
    ck = tmp_path / 'old' / 'out' / 't.ckpt.json'
    doc = json.loads(ck.read_text())
    del doc['woa']['coordinates']
    doc['woa'].update(version=1, normalise=True)
    ck.write_text(json.dumps(doc))
    before = {p.name: p.read_bytes() for p in ck.parent.iterdir()}
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        tune_mod.main(['--resume', 'out/t.ckpt.json', '--quiet'])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert 'WOA state version 1' in err[-1], err
    assert {p.name: p.read_bytes() for p in ck.parent.iterdir()} == before


def test_init_random_differs_and_bad_options_exit_2(tmp_path, monkeypatch, fixed_date):
    assert _run_in(tmp_path / 'r', monkeypatch, BASE_ARGS + ['--init', 'random',
                                                             '--scenarios', 'nominal,corners']) == 0
    hist = json.loads((tmp_path / 'r' / 'out' / 't.history.json').read_text())
    assert hist['scenario_labels'][0] == 'nominal' and len(hist['scenario_labels']) == 5
    for bad in (['--scenarios', 'windy'], ['--population', '0'], ['--resume', 'missing.json']):
        with pytest.raises(SystemExit) as exc:
            tune_mod.main(BASE_ARGS + bad)
        assert exc.value.code == 2


@pytest.mark.parametrize('bad, needle', [
    (['--duration', 'inf'], '--duration must be finite'),
    (['--duration', '1e-9'], 'at least one control period'),
    (['--duration', 'nan'], '--duration must be finite'),
    (['--chattering-weight', 'nan'], '--chattering-weight'),
    (['--push', 'bad name'], "--push: 'bad name' is not a ROS node name"),
    (['--out', 'blocker/t.yaml'], '--out: cannot write blocker/t.yaml'),
    (['--checkpoint', 'blocker/c.json'], '--checkpoint: cannot write blocker/c.json'),
    (['--out', '.'], '--out: . is a directory'),
    (['--resume', 'null.json'], 'cannot resume from null.json: not a tune checkpoint (a JSON null'),
    (['--resume', 'garbage.json'], 'cannot resume from garbage.json: not JSON'),
    (['--resume', 'partial.json'], 'cannot resume from partial.json: incomplete checkpoint'),
    (['--resume', 'badtype.json'], 'cannot resume from badtype.json: options: population is '
                                   'not an integer; scenarios is not a non-empty list'),
    (['--push', '/n', '--push-timeout', 'nan'], 'argument --push-timeout: nan s: a timeout must'),
    (['--push', '/n', '--push-timeout', '-1'], 'argument --push-timeout: -1 s: a timeout must'),
    (['--push', '/n', '--push-timeout', 'inf'], 'argument --push-timeout: inf s: a timeout must'),
    (['--push', '/n', '--push-timeout', '0'], 'argument --push-timeout: 0 s: a timeout must'),
])
def test_bad_options_give_one_line_and_exit_2_before_any_run(bad, needle, tmp_path, monkeypatch,
                                                             capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'blocker').write_text('a file where a folder would have to be\n')
    (tmp_path / 'null.json').write_text('null\n')
    (tmp_path / 'garbage.json').write_text('{"format": \n')
    (tmp_path / 'partial.json').write_text(json.dumps({'format': tuning.CHECKPOINT_FORMAT,
                                                       'version': tuning.CHECKPOINT_VERSION}))
    from dataclasses import asdict
    options = dict(asdict(tuning.TuneOptions()), population='6', scenarios='nominal')
    (tmp_path / 'badtype.json').write_text(json.dumps({'format': tuning.CHECKPOINT_FORMAT,
                                                       'version': tuning.CHECKPOINT_VERSION,
                                                       'options': options}))
    ran = []
    monkeypatch.setattr(tune_mod, 'run_woa', lambda *a, **k: ran.append(1))
    with pytest.raises(SystemExit) as exc:
        tune_mod.main(BASE_ARGS[:-2] + ['--out', 'out/t.yaml'] + bad)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('tune: error: ') and needle in err, err
    assert not ran and not (tmp_path / 'out' / 't.yaml').exists()


#: SIGTERM (to the process) or Ctrl-C (to its group) this many s after the CLI's own handler is
#: installed: its imports, the option checks, the default set's episode, the iterations with
#: their checkpoints, the final files and the interpreter's exit.
TUNE_MOMENTS = [(signal.SIGTERM, t) for t in (0.0, 0.4, 1.0, 1.8, 2.6, 3.5, 5.0)] + [
    (signal.SIGINT, t) for t in (0.7, 2.2, 4.0)]
TUNE_ARGS = ['--population', '4', '--iterations', '40', '--duration', '0.5',
             '--checkpoint-every', '1', '--out', 'out/s.yaml']


def test_the_kernels_load_before_a_stop_can_raise(tmp_path):
    """A stop in the episodes raises KeyboardInterrupt (NotedStop.raising), and none may land in
    LLVM's callbacks to Numba, where it is printed and lost: the tune then ran to its end (CI,
    SIGTERM 1.8 s after the handler, load average 13, in the test below). So the kernels are
    loaded before raising() is entered."""
    import subprocess
    out = subprocess.run([sys.executable, '-c', LLVM_CALLBACKS_IN_RAISING, 'cylarm_tuner.tune',
                          '--population', '4', '--iterations', '2', '--duration', '0.5',
                          '--out', 'out/s.yaml', '--quiet'],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stderr.splitlines()[-1] == 'LLVM callbacks within raising(): 0', out.stderr


def test_a_stop_at_any_moment_gives_one_line_status_0_and_resumes_to_the_same_file(
        tmp_path, monkeypatch, fixed_date):
    """Ctrl-C or SIGTERM anywhere from the first line to the last: status 0, no traceback, at
    most one line about the stop; then --resume (or, stopped before the first iteration, the
    same command) gives the file of an uninterrupted run."""
    assert _run_in(tmp_path / 'full', monkeypatch, TUNE_ARGS + ['--quiet']) == 0
    full = (tmp_path / 'full' / 'out' / 's.yaml').read_text()

    def one(k, sig, delay):
        (tmp_path / f'm{k}').mkdir()
        return stopped_at([sys.executable, '-m', 'cylarm_tuner.tune'] + TUNE_ARGS, sig, delay,
                          cwd=tmp_path / f'm{k}')

    ended = at_moments(one, [(k, *m) for k, m in enumerate(TUNE_MOMENTS)])
    for k, (rc, out) in enumerate(ended):
        where = f'{TUNE_MOMENTS[k]}:\n{out}'
        assert rc == 0 and no_traceback(out), where
        stops = [ln for ln in out.splitlines() if 'interrupted' in ln or 'stopped' in ln]
        assert len(stops) <= 1 and (not stops or out.splitlines()[-1] == stops[0]), where
        ckpt = tmp_path / f'm{k}' / 'out' / 's.ckpt.json'
        resume = ['--resume', 'out/s.ckpt.json'] if ckpt.exists() else TUNE_ARGS
        assert _run_in(tmp_path / f'm{k}', monkeypatch, resume + ['--quiet']) == 0, where
        assert (tmp_path / f'm{k}' / 'out' / 's.yaml').read_text() == full, where


def test_ctrl_c_while_the_push_waits_for_the_node_ends_with_one_line_and_status_0(
        tmp_path, ros_domain):
    proc = Watched([sys.executable, '-m', 'cylarm_tuner.tune', '--population', '2',
                    '--iterations', '1', '--duration', '0.5', '--out', 'out/p.yaml',
                    '--push', '/cylarm_controller_absent', '--push-timeout', '100'],
                   cwd=tmp_path)
    try:
        assert proc.wait_line('wrote out/p.yaml'), proc.lines
        time.sleep(0.5)  # in the wait for the node's parameter services
        proc.send(signal.SIGINT, group=True)
        rc, out = proc.finish()
    finally:
        proc.kill()
    assert rc == 0 and no_traceback(out), out
    assert out.splitlines()[-1] == (
        'tune: push to /cylarm_controller_absent interrupted (stopped while waiting for '
        '/cylarm_controller_absent: nothing was sent); the parameter file is written: '
        'out/p.yaml'), out
    assert schema.validate(schema.load_params_file(tmp_path / 'out' / 'p.yaml')) == []


# ---------------------------------------------------------------------------------------------
# Push (ROS)

def test_push_to_absent_node_fails_clearly_and_keeps_the_file(tmp_path, monkeypatch, capsys,
                                                               ros_domain):
    rc = _run_in(tmp_path, monkeypatch, ['--population', '2', '--iterations', '1', '--duration',
                                         '0.5', '--quiet', '--out', 'out/p.yaml', '--push',
                                         '/cylarm_controller_absent', '--push-timeout', '1'])
    assert rc == 3
    err = capsys.readouterr().err
    assert ('no parameter service for /cylarm_controller_absent within 1 s: is the controller '
            'running?') in err
    assert schema.validate(schema.load_params_file(tmp_path / 'out' / 'p.yaml')) == []


def test_file_loads_with_ros_args_params_file(tmp_path, monkeypatch, ros_domain):
    """The written file is what `--ros-args --params-file FILE` gives a node named
    cylarm_controller (rcl's own YAML parser, not PyYAML)."""
    import rclpy
    from rclpy.node import Node

    assert _run_in(tmp_path, monkeypatch, ['--population', '2', '--iterations', '1',
                                           '--duration', '0.5', '--quiet', '--out', 'f.yaml']) == 0
    path = tmp_path / 'f.yaml'
    ctx = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=ctx, domain_id=ros_domain)
    try:
        node = Node(schema.NODE_NAME, context=ctx,
                    automatically_declare_parameters_from_overrides=True)
        got = {p.name: p.value for p in node.get_parameters([q.name for q in schema.PARAMS])}
        got = {k: v if isinstance(v, (str, float, int, bool)) else list(v) for k, v in got.items()}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert got == schema.load_params_file(path)
    assert schema.validate(got) == []


def test_push_parameters_to_a_live_node(ros_context, executor, tmp_path, monkeypatch):
    """Push into the real controller node, whose on-set callback validates with the schema."""
    from cylarm_controller_node.controller_node import ControllerNode
    node = ControllerNode(context=ros_context)
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.02)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        space = SearchSpace.for_variant('ot2fsmc')
        values = space.decode(space.repair(_random_X(space, 1)[0]), schema.defaults('ot2fsmc'))
        assert 'joints' not in push_mod.live_values(values)  # read-only: never sent
        ok, reasons = push_mod.push_parameters('/cylarm_controller', values, timeout=5.0,
                                               context=ros_context)
        assert ok and reasons == []
        for name in space.param_names + ('variant',):
            got = node.get_parameter(name).value
            want = values[name]
            assert (list(got) if isinstance(want, list) else got) == want, name

        # all-or-nothing: a valid change and an invalid one in the same request -> neither
        before = {n: node.get_parameter(n).value for n in ('gains.ki', 'gains.kp')}
        bad = dict(values, **{'gains.ki': [1.0, 2.0, 3.0], 'gains.kp': [-1.0, 1.0, 1.0]})
        ok, reasons = push_mod.push_parameters('/cylarm_controller', bad, timeout=5.0,
                                               context=ros_context)
        assert not ok and 'gains.kp[0]' in reasons[0] and 'rejected' in reasons[0]
        for n, v in before.items():
            assert list(node.get_parameter(n).value) == list(v)

        # the CLI end to end: tune, write, push into the live node (own context, same domain)
        rc = _run_in(tmp_path, monkeypatch, ['--population', '2', '--iterations', '1',
                                             '--duration', '0.5', '--quiet', '--out', 'p.yaml',
                                             '--push', '/cylarm_controller'])
        assert rc == 0
        written = schema.load_params_file(tmp_path / 'p.yaml')
        assert list(node.get_parameter('gains.kp').value) == written['gains.kp']
        live = node.values
        assert all(live[n] == v for n, v in written.items()), 'controller differs from the file'
    finally:
        stop.set()
        thread.join(timeout=5.0)


# ---------------------------------------------------------------------------------------------
# The shipped OT2-FSMC set

def _shipped_header():
    path = schema.config_path('ot2fsmc')
    lines = [ln[2:] for ln in path.read_text().splitlines() if ln.startswith('# ')]
    return path, lines


def test_shipped_ot2fsmc_set_is_valid_and_scores_its_stated_cost():
    path, header = _shipped_header()
    values = schema.load_params_file(path)
    assert values['variant'] == 'ot2fsmc' and schema.validate(values) == []
    assert set(values) == {p.name for p in schema.PARAMS}  # a complete set
    stated = float(next(ln for ln in header if ln.startswith('cost ')).split()[1].rstrip(':'))
    # An independent path to the cost: the in-process runner on the file's values.
    from cylarm_tuner.episode import run_episode
    cmd = next(ln for ln in header if ln.startswith('reproduce: ')).split()
    weight = float(cmd[cmd.index('--chattering-weight') + 1])
    m = run_episode(schema.controller_params(values)).metrics
    got = float(m.cost) + weight * float(np.mean(m.chattering))  # the tuner's objective
    assert abs(got - stated) < 1e-9, (got, stated)
    untuned = float(run_episode(schema.controller_params(
        schema.defaults('ot2fsmc', preset=False))).metrics.cost)
    assert float(m.cost) < untuned  # better tracking than the untuned set, whatever the weight


def test_shipped_tune_command_shortened_is_deterministic(tmp_path, monkeypatch, fixed_date):
    """The file's own reproduce command, cut to 3 iterations and 2 s, gives the same file twice."""
    _, header = _shipped_header()
    cmd = next(ln for ln in header if ln.startswith('reproduce: ')).split()[2:]  # after 'tune'
    assert cmd[cmd.index('--population') + 1] == '30'
    assert int(cmd[cmd.index('--iterations') + 1]) >= 100
    cmd[cmd.index('--iterations') + 1] = '3'
    cmd[cmd.index('--duration') + 1] = '2'
    cmd[cmd.index('--out') + 1] = 'short.yaml'
    outs = []
    for d in 'ab':
        assert _run_in(tmp_path / d, monkeypatch, cmd + ['--quiet']) == 0
        outs.append((tmp_path / d / 'short.yaml').read_text())
    assert outs[0] == outs[1]


def test_json_non_finite_floats_round_trip_as_strings():
    import json

    from cylarm_tuner import jsonio
    doc = {'cost': np.array([1.5, np.inf, -np.inf, np.nan]), 'n': np.int64(3), 1: np.float64(2.0)}
    text = jsonio.dumps(doc)
    assert json.loads(text) == {'cost': [1.5, 'inf', '-inf', 'nan'], 'n': 3, '1': 2.0}
    back = jsonio.numbers(json.loads(text)['cost'])
    assert back[:3].tolist() == [1.5, np.inf, -np.inf] and np.isnan(back[3])
    assert np.isnan(jsonio.number(None))  # null, as older results.json files wrote


def test_files_written_whole_get_the_mode_of_any_new_file(tmp_path):
    """atomic_write's temporary file is private (mkstemp); the file it becomes is not."""
    import os

    from cylarm_tuner.files import atomic_write
    atomic_write(tmp_path / 'a.md', 'text\n')
    plain = tmp_path / 'b.md'
    plain.write_text('text\n')
    assert os.stat(tmp_path / 'a.md').st_mode & 0o777 == os.stat(plain).st_mode & 0o777
