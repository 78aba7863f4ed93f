"""pareto_report: a sweep of campaigns that differ only in the chattering weight gives, per
variant and seed, the front of its tuned sets on held-out plants, and the share of the common
box each front leaves undominated; folders that cannot form a sweep are refused with one line."""
from __future__ import annotations

import itertools
import json
from dataclasses import replace

import numpy as np
import pytest

from cylarm_tuner import campaign_files, campaign_run, pareto_report
from cylarm_tuner.report_sim import monte_carlo_cases, simulate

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


def test_fronts_of_the_sweep_are_the_nondominated_sets_of_its_tuned_sets(sweep):
    spec, weights, recs = pareto_report.load_sweep(sweep)
    assert weights == list(WEIGHTS) and len(recs) == len(WEIGHTS) * 6
    points = pareto_report.objectives(recs, spec, samples=3, seed=1000)
    # one point: its two objectives, independently from the held-out plants' episode
    r = recs[1e-4, 't2fsmc', 2]
    m = simulate(r['best_values'], monte_carlo_cases(3, 1000), spec.duration).metrics
    assert points[1e-4, 't2fsmc', 2] == pytest.approx(
        (float(np.mean(m.cost_steady)), float(np.mean(m.chattering))), rel=1e-12)
    result = pareto_report.analyse(points, spec)
    for v, s in itertools.product(spec.variants, spec.seeds):
        own = [points[w, v, s] for w in WEIGHTS]
        assert [tuple(p) for p in result['fronts'][v][s]] == _brute_front(own), (v, s)
        share = result['undominated'][v][s]
        assert 0.0 <= share < 1.0
    # the reference point bounds every point, and the ideal is the best of each objective
    every = np.array(list(points.values()))
    assert np.all(result['reference'] > every.max(axis=0))
    np.testing.assert_array_equal(result['ideal'], every.min(axis=0))
    assert [c['question'] for c in result['comparisons']] == [
        'Does OT2-FSMC (T2-FSMC tuned) beat a tuned SMC?']


def test_a_front_that_dominates_another_leaves_less_of_the_box():
    ref, ideal = np.array([1.0, 1.0]), np.array([0.0, 0.0])
    worse = np.array([[0.5, 0.5]])
    better = np.array([[0.4, 0.5], [0.5, 0.2]])
    assert pareto_report.undominated(worse, ref, ideal) == pytest.approx(0.75)
    assert pareto_report.undominated(better, ref, ideal) < 0.75


def test_the_command_line_writes_the_front_files(sweep, tmp_path, capsys):
    out = tmp_path / 'p'
    assert pareto_report.main(['--campaigns', *sweep, '--out-dir', str(out),
                               '--samples', '3']) == 0
    assert 'Does OT2-FSMC (T2-FSMC tuned) beat a tuned SMC?' in capsys.readouterr().out
    doc = json.loads((out / 'pareto.json').read_text())
    assert doc['weights'] == list(WEIGHTS) and set(doc['fronts']) == {'smc', 't2fsmc'}
    assert '| variant | seeds |' in (out / 'pareto.md').read_text()
    assert (out / 'fronts.png').stat().st_size > 10_000


def test_what_cannot_form_a_sweep_is_refused_with_one_line(sweep, tmp_path, capsys):
    other = _campaign(tmp_path / 'other', replace(SPEC, population=4, chattering_weight=0.5))
    cases = [([sweep[0]], 'at least two campaigns'),
             ([sweep[0], str(other)], '(population); only the chattering weight may differ'),
             ([sweep[0], sweep[0]], 'two campaigns with the same chattering weight'),
             ([sweep[0], str(tmp_path / 'none')], 'none'),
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
