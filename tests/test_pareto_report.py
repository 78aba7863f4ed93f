"""pareto_report: a sweep of campaigns that differ only in the chattering weight gives, per
variant and seed, the front of its tuned sets on each scenario, the share of the common box each
front leaves undominated, the chattering at equal tracking error and the paper's claims; folders
that cannot form a sweep are refused with one line."""
from __future__ import annotations

import itertools
import json
from dataclasses import replace

import numpy as np
import pytest

from cylarm_tuner import campaign_files, campaign_run, pareto_report
from cylarm_tuner import pareto_analysis as pa
from cylarm_tuner.report_sim import monte_carlo_cases, simulate
from cylarm_tuner.scenarios import plant_cases

SPEC = campaign_files.CampaignSpec(variants=('smc', 't2fsmc'), seeds=(0, 1, 2), population=3,
                                   iterations=2, duration=6.0)   # steady state from 5 s
WEIGHTS = (0.0, 1e-4, 1e-3)


def _campaign(out, spec):
    date = campaign_files.open_folder(str(out), spec)
    for v in spec.variants:   # in process: the engine has its own tests
        for s in spec.seeds:
            o = spec.tune_options(str(out), v, s)
            campaign_run.write_tune(o, campaign_run.run_tune(vars(o), date))
    return out


@pytest.fixture(scope='module')
def sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp('sweep')
    return [str(_campaign(root / f'w{w:g}', replace(SPEC, chattering_weight=w)))
            for w in WEIGHTS]


def _brute_front(points):
    """The points no other point dominates, by comparing every pair."""
    keep = [p for p in points
            if not any(q[0] <= p[0] and q[1] <= p[1] and q != p for q in points)]
    return sorted(set(keep))


def test_each_set_is_judged_on_every_scenario_by_its_own_episode(sweep):
    spec, weights, recs = pareto_report.load_sweep(sweep)
    assert weights == list(WEIGHTS) and len(recs) == len(WEIGHTS) * 6
    by = pa.figures(recs, spec, samples=3, holdout_seed=1000)
    assert tuple(by) == pa.SCENARIOS and 'delay' in by and 'held-out' in by
    r = recs[1e-4, 't2fsmc', 2]
    for scenario, cases in (('held-out', monte_carlo_cases(3, 1000)),
                            ('noise', plant_cases(['noise'], 2)),      # its tuning seed
                            ('uncertainty20', plant_cases(['uncertainty20'], 2))):
        m = simulate(r['best_values'], cases, spec.duration).metrics
        assert by[scenario][1e-4, 't2fsmc', 2] == pytest.approx(
            (float(np.mean(m.cost)), float(np.mean(m.cost_steady)),
             float(np.mean(m.chattering))), rel=1e-9), scenario


@pytest.fixture(scope='module')
def judged(sweep):
    spec, weights, recs = pareto_report.load_sweep(sweep)
    by = pa.figures(recs, spec, samples=3, holdout_seed=1000)
    return spec, weights, by, {sc: pa.analyse(p, spec) for sc, p in by.items()}


def test_fronts_are_the_nondominated_sets_of_the_tuned_sets(judged):
    spec, _w, by, analyses = judged
    for scenario in ('held-out', 'payload'):
        points, result = by[scenario], analyses[scenario]
        for v, s in itertools.product(spec.variants, spec.seeds):
            own = [points[w, v, s][1:] for w in WEIGHTS]
            assert [tuple(p) for p in result['fronts'][v][s]] == _brute_front(own), (v, s)
            assert 0.0 <= result['undominated'][v][s] < 1.0
        # the reference point bounds every point, and the ideal is the best of each objective
        every = np.array([p[1:] for p in points.values()])
        assert np.all(result['reference'] > every.max(axis=0))
        np.testing.assert_array_equal(result['ideal'], every.min(axis=0))
        assert [c['question'] for c in result['comparisons']] == [
            'Does OT2-FSMC (T2-FSMC tuned) beat a tuned SMC?']


def test_equal_tracking_compares_the_least_chattering_at_one_reachable_error():
    fa = {0: np.array([[0.1, 9.0], [0.3, 2.0]]), 1: np.array([[0.2, 5.0], [0.4, 1.0]])}
    fb = {0: np.array([[0.15, 8.0]]), 1: np.array([[0.05, 7.0], [0.25, 3.0]])}
    level, ca, cb = pa.equal_tracking(fa, fb)
    raw = list(fa.values()) + list(fb.values())
    assert level == max(min(p[0] for p in f) for f in raw) == 0.2
    brute = [min(y for x, y in f if x <= level) for f in raw]   # every point, not the front
    assert [ca[0], ca[1], cb[0], cb[1]] == brute == [9.0, 5.0, 8.0, 7.0]


def test_the_claims_are_answered_pair_by_pair_from_the_lowest_weight(judged):
    spec, weights, by, analyses = judged
    items = pa.claims(by, analyses, weights, floor_doc={'bound': {'f': 0.09}})
    assert [c['claim'] for c in items] == (['reduces tracking error', 'eliminates chattering']
                                           + ['robust against uncertainty'] * 6)
    assert {(c['a'], c['b']) for c in items} == {('t2fsmc', 'smc')}
    f = {v: [by['nominal'][0.0, v, s][0] for s in spec.seeds] for v in spec.variants}
    track = items[0]
    assert track['above_floor_pct']['smc'] == pytest.approx(100 * (np.median(f['smc']) / 0.09
                                                                   - 1))
    assert track['comparison']['median_difference'] == pytest.approx(
        np.median(np.subtract(f['t2fsmc'], f['smc'])))
    delay = next(c for c in items if c['where'].startswith('delay'))
    ratio = {v: [by['delay'][0.0, v, s][0] / by['nominal'][0.0, v, s][0] for s in spec.seeds]
             for v in spec.variants}
    assert delay['comparison']['median_difference'] == pytest.approx(
        np.median(np.subtract(ratio['t2fsmc'], ratio['smc'])))
    for c in items:   # n = 3 seeds cannot decide anything: each says what sample would
        assert c['comparison']['p'] >= 0.05 and 'would decide' in c['verdict'], c['verdict']


def test_a_front_that_dominates_another_leaves_less_of_the_box():
    ref, ideal = np.array([1.0, 1.0]), np.array([0.0, 0.0])
    worse = np.array([[0.5, 0.5]])
    better = np.array([[0.4, 0.5], [0.5, 0.2]])
    assert pa.undominated(worse, ref, ideal) == pytest.approx(0.75)
    assert pa.undominated(better, ref, ideal) < 0.75


def test_the_command_line_writes_one_plot_per_scenario(sweep, tmp_path, capsys):
    out = tmp_path / 'p'
    assert pareto_report.main(['--campaigns', *sweep, '--out-dir', str(out),
                               '--samples', '3', '--quiet']) == 0
    outerr = capsys.readouterr()
    assert 'reduces tracking error: OT2-FSMC' in outerr.out and outerr.err == ''
    doc = json.loads((out / 'pareto.json').read_text())
    assert doc['weights'] == list(WEIGHTS) and tuple(doc['scenarios']) == pa.SCENARIOS
    assert '--quiet' not in doc['command']   # the same files whether quiet or not
    assert set(doc['scenarios']['delay']['fronts']) == {'smc', 't2fsmc'}
    md = (out / 'pareto.md').read_text()
    assert '| variant | seeds |' in md and "## The paper's claims" in md
    for sc in pa.SCENARIOS:
        assert (out / f'fronts_{sc}.png').stat().st_size > 10_000
        assert f'## {sc}\n' in md


def _floor_of(tmp_path, duration: float) -> str:
    """A floor file for episodes of `duration` (only what the report reads of one)."""
    from cylarm_tuner import floor
    path = tmp_path / f'floor{duration:g}.json'
    path.write_text(json.dumps({'format': floor.FORMAT, 'version': floor.VERSION,
                                'scenario': {'duration': duration}, 'bound': {'f': 0.09}}))
    return str(path)


def _incomplete(tmp_path, folder: str) -> str:
    """A copy of campaign `folder` with the record of smc seed 2 removed."""
    import shutil
    copy = tmp_path / 'incomplete'
    shutil.copytree(folder, copy)
    (copy / 'tunes' / 'smc' / 'seed2.record.json').unlink()
    return str(copy)


def test_what_cannot_form_a_sweep_is_refused_with_one_line(sweep, tmp_path, capsys):
    other = _campaign(tmp_path / 'other', replace(SPEC, population=4, chattering_weight=0.5))
    cases = [([sweep[0]], 'at least two campaigns'),
             ([sweep[0], str(other)], '(population); only the chattering weight may differ'),
             ([sweep[0], sweep[0]], 'two campaigns with the same chattering weight'),
             ([sweep[0], str(tmp_path / 'none')], 'none'),
             ([*sweep, '--floor', str(tmp_path / 'nofloor.json')], 'nofloor.json'),
             ([*sweep, '--floor', _floor_of(tmp_path, 7.0)], 'the floor of 7 s episodes'),
             ([*sweep, '--seed', '-1'], '--seed must be >= 0'),
             ([sweep[0], _incomplete(tmp_path, sweep[1])], 'an incomplete campaign (smc 2 of 3'),
             ([str(_campaign(tmp_path / f's{w}', replace(SPEC, duration=2.0, seeds=(0,),
                                                         chattering_weight=w)))
               for w in (0.0, 1.0)], 'end before the steady state starts')]
    for folders, words in cases:
        out = tmp_path / 'never'
        assert pareto_report.main(['--campaigns', *folders, '--out-dir', str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and err.startswith('pareto_report: error: '), err
        assert words in err, err
        assert not out.exists()
