"""The comparison report: a --quick run writes everything, the verdict logic, the Monte Carlo."""
from __future__ import annotations

import json
import math
import signal
import sys

import numpy as np
import pytest

from cylarm_controller_node import schema
from cylarm_controller_node.laws import VARIANTS
from cylarm_common.dynamics import NOMINAL, PlantParams
from cylarm_sim_node.plant import Disturbance, PlantConfig
from cylarm_tuner import report, report_plots, report_run, report_sim, report_stats
from cylarm_tuner.scenarios import batched_plant
from cylarm_tuner.episode import Scenario, run_episode
import no_figures
from stops import LLVM_CALLBACKS_IN_RAISING, at_moments, no_traceback, stopped_at

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
PLOTS = ([f'tracking_joint{j}.png' for j in (1, 2, 3)]
         + [f'control_joint{j}.png' for j in (1, 2, 3)]
         + ['membership.png', 'convergence.png', 'robustness.png'])


def _history(path):
    cost = [0.11 - 0.005 * (1 - 0.8 ** i) for i in range(15)]
    path.write_text(json.dumps({'variant': 'ot2fsmc', 'population': 8, 'seed': 0,
                                'scenarios': ['nominal'], 'best_cost': cost,
                                'default_cost': 0.11}))
    return path


def _assert_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, path
    assert len(data) > 5000, path  # a real picture, not an empty canvas


# ---------------------------------------------------------------------------------------------
# The CLI, end to end

@pytest.fixture(scope='module')
def quick_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('report')
    hist = _history(tmp / 'tune.history.json')
    out = tmp / 'out'
    assert report.main(['--quick', '--out-dir', str(out), '--history', str(hist)]) == 0
    return out, hist


def test_quick_run_writes_every_file(quick_run):
    out, _ = quick_run
    for name in PLOTS:
        _assert_png(out / name)
    # engine_figures.py adds native-vs-MuJoCo figures (tests/test_mujoco.py checks them)
    names = {p.name for p in out.iterdir()} - {'mujoco_still.png'}
    engines = {f'engines_joint{j}.png' for j in (1, 2, 3)}
    assert names - engines == set(PLOTS) | {'report.md', 'results.json'}


def test_quick_report_md_has_tables_verdicts_and_command(quick_run):
    out, hist = quick_run
    md = (out / 'report.md').read_text()
    assert f'python -m cylarm_tuner.report --quick --out-dir {out} --history {hist}' in md
    assert '| controller | f | f_transient |' in md  # the nominal metrics table
    assert 'max\\|e\\| ss' in md  # a pipe inside a cell is escaped, the table stays a table
    for label in ('SMC', 'T1-FSMC', 'T2-FSMC', 'OT2-FSMC'):
        assert f'| {label} | 0.' in md
        assert f'| {label} | 4 corners, d = 0 |' in md and f'| {label} | MC N=20, disturbed |' in md
    claims = [line for line in md.splitlines() if line.startswith('- claim: ')]
    doc = json.loads((out / 'results.json').read_text())
    assert len(claims) == len(doc['verdicts']) >= 5
    for line, v in zip(claims, doc['verdicts']):
        assert line.endswith(')') and (': HOLDS (' in line) != (': DOES NOT HOLD (' in line)
        assert (': HOLDS (' in line) == v['holds']
    for name in PLOTS:
        assert f']({name})' in md


def test_quick_results_json_holds_every_number(quick_run):
    out, _ = quick_run
    doc = json.loads((out / 'results.json').read_text())  # strict JSON: no NaN
    assert doc['settings']['samples'] == report.QUICK_SAMPLES
    assert doc['settings']['duration_s'] == report.QUICK_DURATION
    assert len(doc['plants']['deterministic']) == 5 and len(doc['plants']['monte_carlo']) == 20
    assert set(doc['stats']) == set(VARIANTS) == set(doc['per_case'])
    for v in VARIANTS:
        st = doc['stats'][v]
        mc = doc['per_case'][v]['monte_carlo']
        assert len(mc['cost']) == 20 and np.shape(mc['chattering']) == (20, 3)
        assert st['monte_carlo']['f']['worst'] == pytest.approx(max(mc['cost']))
        assert st['nominal']['f'] == pytest.approx(doc['per_case'][v]['deterministic']['cost'][0])
        assert all(math.isfinite(x) for x in mc['cost'])
    # the verdicts in the file are the ones recomputed from its own statistics
    assert [v.as_dict() for v in report_stats.verdicts(doc['stats'])] == doc['verdicts']


def test_quick_run_prints_table_and_verdicts(tmp_path, capsys, monkeypatch):
    """Without a history anywhere, convergence.png is skipped and report.md says so."""
    monkeypatch.setattr(report_run, 'HISTORY_NAME', 'no-such-history.json')
    monkeypatch.setattr(report_run, 'FALLBACK_HISTORY', tmp_path / 'missing.history.json')
    out = tmp_path / 'r'
    report.main(['--quick', '--samples', '2', '--duration', '1', '--out-dir', str(out)])
    printed = capsys.readouterr().out
    assert 'controller  f ' in printed and 'chattering TV' in printed  # table.metrics_table
    assert printed.count('claim: ') >= 5
    assert not (out / 'convergence.png').exists()
    assert 'convergence.png skipped: no WOA history found' in (out / 'report.md').read_text()
    _assert_png(out / 'robustness.png')


def test_cli_rejects_bad_options(tmp_path):
    for argv in (['--samples', '0'], ['--duration', '-1'],
                 ['--history', str(tmp_path / 'nope.json')]):
        with pytest.raises(SystemExit) as exc:
            report.settings_from_args(argv)
        assert exc.value.code == 2


def test_quick_defaults_yield_to_explicit_options():
    s = report.settings_from_args(['--quick', '--samples', '7'])
    assert (s.samples, s.duration, s.quick) == (7, report.QUICK_DURATION, True)
    s = report.settings_from_args([])
    assert (s.samples, s.duration, s.settle_time) == (200, 20.0, 5.0)


def test_find_history(tmp_path):
    hist = _history(tmp_path / 'h.json')
    assert report_run.find_history(hist) == (hist, '')
    path, why = report_run.find_history(tmp_path / 'x.json')
    assert path is None and 'does not exist' in why
    assert report_run.find_history(None, [tmp_path / 'a.json', hist]) == (hist, '')
    path, why = report_run.find_history(None, [tmp_path / 'a.json'])
    assert path is None and 'a.json' in why


def test_plot_convergence(tmp_path):
    hist = _history(tmp_path / 'h.json')
    name = report_plots.plot_convergence(report_run.load_history(hist), hist, tmp_path)
    _assert_png(tmp_path / name)
    (tmp_path / 'bad.json').write_text('{"best_cost": []}')
    with pytest.raises(ValueError):
        report_run.load_history(tmp_path / 'bad.json')


# ---------------------------------------------------------------------------------------------
# Verdicts on synthetic numbers (no simulation)

def _stats(f_nominal, tv_nominal, f_mc_median, tv_mc, f_corner_worst, f_mc_worst):
    """A stats dict of the shape summarise() returns, with only what verdicts() reads."""
    return {v: {'nominal': {'f': f_nominal[v], 'chattering': list(tv_nominal[v])},
                'corners': {'f': {'worst': f_corner_worst[v]}},
                'monte_carlo': {'f': {'median': f_mc_median[v], 'worst': f_mc_worst[v]},
                                'chattering_mean': list(tv_mc[v])}}
            for v in VARIANTS}


def test_ordering_holds_only_when_strict():
    ok = report_stats.ordering('a < b < c', [('A', 1.0), ('B', 2.0), ('C', 3.0)])
    assert ok.holds and ok.line() == 'claim: a < b < c: HOLDS (A 1 < B 2 < C 3)'
    tie = report_stats.ordering('a < b < c', [('A', 2.0), ('B', 2.0), ('C', 3.0)])
    assert not tie.holds and tie.evidence == 'A 2 = B 2 < C 3'
    assert 'DOES NOT HOLD' in tie.line()
    wrong = report_stats.ordering('a < b', [('A', 3.0), ('B', 2.0)])
    assert not wrong.holds and wrong.evidence == 'A 3 > B 2'
    assert not report_stats.ordering('a < b', [('A', float('nan')), ('B', 2.0)]).holds


def test_all_below_vectors_list_each_joint():
    v = report_stats.all_below('x', [('F', [1, 2, 3], 'S', [2, 3, 4])])
    assert v.holds and v.evidence == 'F 1/2/3 vs S 2/3/4 (<, <, <)'
    v = report_stats.all_below('x', [('F', [1, 5, 3], 'S', [2, 3, 4]), ('G', 1.0, 'S', 2.0)])
    assert not v.holds and v.evidence == 'F 1/5/3 vs S 2/3/4 (<, >, <); G 1 < S 2'


def test_verdicts_follow_the_numbers():
    f_good = {'smc': 0.12, 't1fsmc': 0.115, 't2fsmc': 0.11, 'ot2fsmc': 0.10}
    f_bad = {'smc': 0.12, 't1fsmc': 0.115, 't2fsmc': 0.11, 'ot2fsmc': 0.13}  # OT2 worse
    tv_good = {'smc': (300, 200, 100), 't1fsmc': (250, 150, 90), 't2fsmc': (200, 100, 80),
               'ot2fsmc': (150, 90, 70)}
    tv_bad = dict(tv_good, ot2fsmc=(150, 250, 70))  # OT2 chatters more on joint 2
    out = report_stats.verdicts(_stats(f_good, tv_good, f_bad, tv_bad, f_good, f_bad))
    by_claim = {v.claim: v for v in out}
    nominal = next(v for c, v in by_claim.items() if 'nominal plant (Eq. 28)' in c)
    assert nominal.holds and nominal.evidence == 'OT2-FSMC 0.1 < T2-FSMC 0.11 < SMC 0.12'
    chat_nom = next(v for c, v in by_claim.items() if 'chatter' in c and 'nominal' in c)
    assert chat_nom.holds
    mc = next(v for c, v in by_claim.items() if 'median over the Monte Carlo' in c)
    assert not mc.holds and 'OT2-FSMC 0.13 > T2-FSMC 0.11 < SMC 0.12' == mc.evidence
    chat_mc = next(v for c, v in by_claim.items() if 'chatter' in c and 'Monte Carlo' in c)
    assert not chat_mc.holds and 'OT2-FSMC 150/250/70 vs SMC 300/200/100 (<, >, <)' in \
        chat_mc.evidence
    corner = next(v for c, v in by_claim.items() if 'corner' in c)
    assert corner.holds
    worst = next(v for c, v in by_claim.items() if 'worst plant of the Monte Carlo' in c)
    assert not worst.holds
    t1 = next(v for c, v in by_claim.items() if 'type-1' in c)
    assert t1.holds  # 0.11 < 0.115 nominal, and 0.11 < 0.115 in the MC too
    # swap the numbers: every verdict flips where the inequality flips
    flipped = report_stats.verdicts(_stats(f_bad, tv_bad, f_good, tv_good, f_bad, f_good))
    assert [v.holds for v in flipped] == [False, False, True, True, False, True, True]


def test_distribution():
    d = report_stats.distribution(np.arange(1.0, 101.0))
    assert d == {'mean': 50.5, 'median': 50.5, 'p95': pytest.approx(95.05), 'worst': 100.0}


# ---------------------------------------------------------------------------------------------
# The Monte Carlo

def test_sampled_plants_lie_in_the_uncertainty_box():
    cases = report_sim.monte_carlo_cases(200, seed=0)
    m = np.array([c.m_scale for c in cases])
    J = np.array([c.J_scale for c in cases])
    for scale in (m, J):
        assert scale.shape == (200, 3)
        assert np.all(scale >= 0.96) and np.all(scale <= 1.04)
        assert scale.min() < 0.965 and scale.max() > 1.035  # it samples the whole box
    plant = batched_plant(cases).params  # the masses the simulation integrates
    for got, nominal in ((plant.m, NOMINAL.m), (plant.J, NOMINAL.J)):
        assert np.all(np.abs(got / nominal - 1.0) <= 0.04 + 1e-12)
    A = np.array([c.sine_amplitude for c in cases])
    w = np.array([c.sine_omega for c in cases])
    phi = np.array([c.sine_phase for c in cases])
    assert np.all((0 <= A) & (A <= 0.3)) and np.all((0.5 <= w) & (w <= 5.0))
    assert np.all((0 <= phi) & (phi < 2 * np.pi))
    # seeded, and a smaller run is a prefix of a larger one
    assert report_sim.monte_carlo_cases(5, seed=0) == cases[:5]
    assert report_sim.monte_carlo_cases(5, seed=1) != cases[:5]


@pytest.mark.parametrize('variant', ['smc', 't2fsmc'])
def test_monte_carlo_batch_equals_separate_runs(variant):
    values = schema.defaults(variant)
    cases = report_sim.monte_carlo_cases(6, seed=3)
    batch = report_sim.simulate(values, cases, duration=2.0)
    assert batch.q.shape == (6, 200, 3) and batch.metrics.cost.shape == (6,)
    ctrl = schema.controller_params(values)
    for k in (0, 2, 5):
        c = cases[k]
        cfg = PlantConfig(
            params=PlantParams(m=NOMINAL.m * np.array(c.m_scale),
                               J=NOMINAL.J * np.array(c.J_scale)),
            disturbance=Disturbance(sine_amplitude=c.sine_amplitude, sine_omega=c.sine_omega,
                                    sine_phase=c.sine_phase))
        one = run_episode(ctrl, Scenario(duration=2.0, plant=cfg))
        assert one.q.shape == (200, 3)
        np.testing.assert_allclose(batch.q[k], one.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.u[k], one.u, rtol=0, atol=1e-12)
        for name in ('cost', 'chattering', 'rmse', 'energy_net'):
            np.testing.assert_allclose(getattr(batch.metrics, name)[k],
                                       getattr(one.metrics, name), rtol=1e-12, atol=1e-12)


def test_notes_check_the_history_against_the_shipped_set():
    results = report_sim.simulate_cases(report_sim.Settings(samples=2, duration=0.2))
    stats = report_stats.summarise(results)
    f = stats['ot2fsmc']['nominal']['f']
    hist = {'scenarios': ['nominal'], 'aggregate': 'mean', 'chattering_weight': 0.0,
            'duration': 0.2, 'final_cost': f, 'best_cost': [f]}
    notes = ' '.join(report_stats.notes_for(results, stats, hist, ''))
    assert 'belongs to the shipped ot2fsmc parameter set' in notes
    notes = ' '.join(report_stats.notes_for(results, stats, dict(hist, final_cost=f / 2), ''))
    assert 'does NOT describe the shipped ot2fsmc parameter set' in notes
    notes = ' '.join(report_stats.notes_for(results, stats, dict(hist, scenarios=['corners']), ''))
    assert 'WOA history' not in notes  # another cost: nothing to compare
    notes = report_stats.notes_for(results, stats, None, 'no WOA history found (looked for x)')
    assert 'convergence.png skipped: no WOA history found (looked for x)' in notes


# ---------------------------------------------------------------------------------------------
# Campaign statistics (hand-computable cases and scipy directly)

def test_describe_by_hand():
    from cylarm_tuner.campaign_stats import describe
    d = describe([3.0, 1.0, 2.0, 10.0])
    assert d == {'n': 4, 'median': 2.5, 'mean': 4.0, 'std': pytest.approx(math.sqrt(50 / 3)),
                 'worst': 10.0, 'best': 1.0}
    assert describe([5.0])['std'] == 0.0


def test_rank_biserial_by_hand():
    from cylarm_tuner.campaign_stats import rank_biserial_paired, rank_biserial_unpaired
    # d = a - b = (-1, -2, +3, 0): zero dropped; ranks of |d| 1, 2, 3 -> W- = 3, W+ = 3
    assert rank_biserial_paired([1, 2, 6, 4], [2, 4, 3, 4]) == 0.0
    # d = (-1, -2, -3, +0.5): ranks 2, 3, 4, 1 -> W- = 9, W+ = 1 -> r = -8/10
    assert rank_biserial_paired([0, 0, 0, 1.5], [1, 2, 3, 1]) == pytest.approx(-0.8)
    assert rank_biserial_paired([1, 2, 3], [2, 3, 4]) == -1.0  # every pair lower
    # a = (1, 2), b = (3, 2): pairs a > b: 0, ties: 1 -> U = 0.5 -> r = 2 * 0.5 / 4 - 1
    assert rank_biserial_unpaired([1, 2], [3, 2]) == pytest.approx(-0.75)


def test_paired_and_unpaired_tests_are_scipys():
    from scipy import stats as sps

    from cylarm_tuner import campaign_stats as cs
    rng = np.random.default_rng(4)
    a, b = rng.normal(0.100, 0.002, 10), rng.normal(0.102, 0.002, 10)
    c = cs.paired('A', a, 'B', b)
    want = sps.wilcoxon(a, b)
    assert (c.statistic, c.p, c.n) == (float(want.statistic), float(want.pvalue), 10)
    assert c.median_difference == float(np.median(a - b))
    u = cs.unpaired('A', a, 'B', b[:7])
    want = sps.mannwhitneyu(a, b[:7], alternative='two-sided')
    assert (u.statistic, u.p) == (float(want.statistic), float(want.pvalue))
    # compare(): paired when the seeds match, unpaired otherwise
    assert cs.compare('A', dict(enumerate(a)), 'B', dict(enumerate(b))).test.startswith('Wil')
    assert cs.compare('A', dict(enumerate(a)), 'B', dict(enumerate(b[:7]))).test.startswith('Mann')
    same = cs.paired('A', a, 'B', a)
    assert same.p == 1.0 and same.r == 0.0


def test_verdicts_say_yes_no_and_not_significant():
    from cylarm_tuner import campaign_stats as cs
    lower = np.arange(10) * 0.01
    yes = cs.verdict(cs.paired('A', lower, 'B', lower + 1.0))
    assert yes.startswith('yes: A is lower than B') and 'p = 0.00195' in yes  # 2 / 2^10
    no = cs.verdict(cs.paired('A', lower + 1.0, 'B', lower))
    assert no.startswith('no: A is higher than B, significantly')
    mixed = cs.verdict(cs.paired('A', lower, 'B', lower + np.array([1, -1] * 5)))
    assert mixed.startswith('no: the difference is not significant at n = 10')
    # n = 5: even all five lower cannot reach p < 0.05 two-sided (2 / 2^5 = 0.0625)
    five = cs.verdict(cs.paired('A', lower[:5], 'B', lower[:5] + 1))
    assert 'not significant at n = 5' in five and 'r = -1.00' in five


def test_power_uses_the_signed_rank_test_scipy_computes_for_samples_with_ties():
    from scipy import stats as sps

    from cylarm_tuner import campaign_stats as cs
    rng = np.random.default_rng(7)
    d = np.round(rng.normal(0.3, 1.0, (30, 25)), 1)     # ties and zeros, as a bootstrap has
    want = [sps.wilcoxon(x, zero_method='wilcox', method='approx', correction=False).pvalue
            for x in d]
    np.testing.assert_allclose(cs._wilcoxon_p_normal(d), want, rtol=1e-12)


def test_seeds_to_decide_matches_the_textbook_sample_size():
    """A population of differences N(0.5, 1): the signed-rank test needs about
    (z_0.975 + z_0.8)^2 / (0.5^2 * 3/pi) = 32.9 pairs for 80 % power (its efficiency against
    the t test is 3/pi for normal data); a larger effect needs fewer, a symmetric one none."""
    from cylarm_tuner import campaign_stats as cs
    rng = np.random.default_rng(3)
    d = rng.normal(0.5, 1.0, 2000)
    n = cs.seeds_to_decide(d, np.zeros_like(d), draws=1000)
    assert 26 <= n <= 40, n
    assert cs.seeds_to_decide(d + 0.5, np.zeros_like(d), draws=1000) <= 12   # 8.2 by the same rule
    sym = np.concatenate([d - 0.5, 0.5 - d])
    assert cs.seeds_to_decide(sym, np.zeros_like(sym)) is None
    assert cs.seeds_to_decide(np.ones(10), np.ones(10)) is None


def test_an_undecided_verdict_says_what_sample_would_decide():
    from cylarm_tuner import campaign_stats as cs
    rng = np.random.default_rng(5)
    a = rng.normal(0.0, 1.0, 10)
    b = a - 0.4 - rng.normal(0.0, 1.0, 10)               # a is higher, on a spread of 1
    c = cs.paired('A', a, 'B', b)
    assert c.p >= cs.ALPHA
    note = cs.undecided(c, a, b)
    assert note.startswith('about ') and 'seeds would decide it at 80% power' in note
    assert cs.undecided(cs.paired('A', b - 5, 'B', b), b - 5, b) == ''   # decided already


# ---------------------------------------------------------------------------------------------
# The report of a campaign, and installing its best sets

@pytest.fixture(scope='module')
def tiny_campaign(tmp_path_factory):
    from cylarm_tuner import campaign_files, campaign_run
    root = tmp_path_factory.mktemp('campaign')
    spec = campaign_files.CampaignSpec(variants=('smc', 't1fsmc', 't2fsmc', 't2fsmc-surface'),
                                 seeds=(0, 1, 2), population=3, iterations=2, duration=0.5)
    out = str(root / 'camp')
    date = campaign_files.open_folder(out, spec)
    for v in spec.variants:  # in process: the engine has its own tests (test_campaign.py)
        for s in spec.seeds:
            o = spec.tune_options(out, v, s)
            campaign_run.write_tune(o, campaign_run.run_tune(vars(o), date))
    return root / 'camp', spec


def test_report_from_a_campaign(tiny_campaign, tmp_path, capsys):
    from cylarm_tuner import campaign_report
    camp, spec = tiny_campaign
    assert report.main(['--campaign', str(camp), '--out-dir', str(tmp_path), '--samples',
                        '4']) == 0
    out = capsys.readouterr().out
    assert 'Does OT2-FSMC (T2-FSMC tuned) beat a tuned SMC? [held-out plants]' in out
    for name in ('distributions.png', 'convergence.png', 'membership.png',
                 'tracking_joint1.png', 'control_joint3.png'):
        _assert_png(tmp_path / name)
    doc = json.loads((tmp_path / 'results.json').read_text())
    rows = {r['name']: r for r in doc['rows']}
    assert set(rows) == {'smc', 't1fsmc', 't2fsmc', 't2fsmc-surface', 'smc untuned',
                         't1fsmc untuned', 't2fsmc untuned'}
    assert doc['held_out'] == {'samples': 4, 'seed': campaign_report.HOLDOUT_SEED}
    # the tuning figures are the records' own numbers
    rec = json.loads((camp / 'tunes' / 'smc' / 'seed1.record.json').read_text())
    assert rows['smc']['per_seed']['1']['f_tuning'] == rec['best_scenario_cost'][0]
    # held-out f of one set: independently, run_episode on the same plants
    from cylarm_tuner.report_sim import monte_carlo_cases, simulate
    cases = monte_carlo_cases(4, campaign_report.HOLDOUT_SEED)
    ep = simulate(rec['best_values'], cases, spec.duration)
    assert rows['smc']['per_seed']['1']['f_heldout'] == pytest.approx(
        float(np.mean(ep.metrics.cost)), rel=1e-12)
    assert rows['smc']['per_seed']['1']['worst_plant'] == pytest.approx(
        float(np.max(ep.metrics.cost)), rel=1e-12)
    # f on the scenarios where the controllers can differ: independently, simulate on the
    # plants of each (noise seeded by the tuning seed, 1 here; the untuned set by its own seed)
    from cylarm_controller_node import schema
    from cylarm_tuner import scenarios
    for h in ('nominal', 'noise', 'friction', 'uncertainty20'):
        ep = simulate(rec['best_values'], scenarios.plant_cases(h, seed=1), spec.duration)
        assert rows['smc']['per_seed']['1'][f'f_{h}'] == pytest.approx(
            float(np.mean(ep.metrics.cost)), rel=1e-12), h
    ep = simulate(schema.defaults('t2fsmc', preset=False), scenarios.plant_cases('delay'),
                  spec.duration)
    assert rows['t2fsmc untuned']['per_seed']['0']['f_delay'] == pytest.approx(
        float(np.mean(ep.metrics.cost)), rel=1e-12)
    assert doc['hard_scenarios'][0] == 'nominal' and len(doc['hard_scenarios']) == 7
    hard = {(c['question'], c['where']) for c in doc['hard_comparisons']}
    assert len(hard) == 4 * 6 and all('not significant at n = 3' in c['verdict']
                                      for c in doc['hard_comparisons'])
    st = rows['t2fsmc']['stats']['f_heldout']
    vals = [rows['t2fsmc']['per_seed'][str(s)]['f_heldout'] for s in spec.seeds]
    assert st['median'] == float(np.median(vals)) and st['worst'] == max(vals)
    qs = {(c['question'], c['where']) for c in doc['comparisons']}
    assert ('Does the type-2 fuzzy part add anything over tuning the surface alone?',
            'held-out plants') in qs and len(qs) == 12
    assert all('not significant at n = 3' in c['verdict'] for c in doc['comparisons'])
    md = (tmp_path / 'report.md').read_text()
    assert 'campaign --variants smc,t1fsmc,t2fsmc,t2fsmc-surface' in md
    assert 'from the campaign (tuning seeds 0-2, 3 per variant)' in md
    assert f'seed {campaign_report.HOLDOUT_SEED}, disjoint from the tuning seeds' in md
    assert '## Scenarios where the controllers can differ' in md
    assert '| variant | nominal | noise | delay | friction | uncertainty20 | payload |' in md


def test_report_refuses_a_tuning_seed_as_held_out_seed(tiny_campaign, tmp_path, capsys):
    camp, _ = tiny_campaign
    assert report.main(['--campaign', str(camp), '--out-dir', str(tmp_path), '--seed', '1',
                        '--samples', '2']) == 2
    assert 'held-out seed 1 is a tuning seed' in capsys.readouterr().err


def test_install_best_writes_each_best_set_with_its_campaign(tiny_campaign, tmp_path):
    from cylarm_tuner import campaign_files, install_best
    camp, spec = tiny_campaign
    assert install_best.main(['--campaign', str(camp), '--config-dir', str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        'ot2fsmc.history.json', 'ot2fsmc.yaml', 'smc.history.json', 'smc.yaml',
        't1fsmc.history.json', 't1fsmc.yaml']
    summ = campaign_files.summary(spec, campaign_files.records(camp, spec))['variants']['t2fsmc']
    # the WOA history beside each set is that tune's own
    assert (tmp_path / 'ot2fsmc.history.json').read_text() == \
        (camp / 'tunes' / 't2fsmc' / f"seed{summ['best_seed']}.history.json").read_text()
    text = (tmp_path / 'ot2fsmc.yaml').read_text()
    values = schema.load_params_file(tmp_path / 'ot2fsmc.yaml')
    assert values['variant'] == 'ot2fsmc' and schema.validate(values) == []
    tuned = schema.load_params_file(camp / 'tunes' / 't2fsmc' / f"seed{summ['best_seed']}.yaml")
    assert {k: v for k, v in values.items() if k != 'variant'} == \
        {k: v for k, v in tuned.items() if k != 'variant'}
    assert '# campaign: campaign --variants smc,t1fsmc,t2fsmc,t2fsmc-surface' in text
    assert f"seed {summ['best_seed']}" in text and '# reproduce: tune --variant t2fsmc' in text
    stated = float(next(ln for ln in text.splitlines() if ln.startswith('# cost ')).split()[2]
                   .rstrip(':'))
    assert summ['best_cost'] == min(summ['costs'].values())
    assert stated == pytest.approx(summ['best_cost'], abs=1e-9)  # the header has 10 digits


def test_the_report_of_an_incomplete_campaign_says_how_many_seeds_each_variant_has(
        tiny_campaign, tmp_path, monkeypatch):
    import shutil

    no_figures.off(monkeypatch)  # it reads the text only
    camp, _ = tiny_campaign
    shutil.copytree(camp, tmp_path / 'camp')
    (tmp_path / 'camp' / 'tunes' / 't2fsmc' / 'seed2.record.json').unlink()
    assert report.main(['--campaign', str(tmp_path / 'camp'), '--out-dir',
                        str(tmp_path / 'r'), '--samples', '2']) == 0
    md = (tmp_path / 'r' / 'report.md').read_text()
    assert ('tuning seeds 0-2, an incomplete campaign: smc 3, t1fsmc 3, t2fsmc 2, '
            't2fsmc-surface 3 of 3 seeds done') in md
    assert 'per variant' not in md.split('## ')[0]


def test_help_lists_the_options_of_a_recorded_run():
    text = report.build_parser().format_help()
    for option in ('--bag FILE', '--reference', '--joints', '--variant', '--settle-time',
                   '--allow-truncated', '--no-plots'):
        assert option in text, option


def test_an_option_of_a_recorded_run_without_a_bag_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        report.settings_from_args(['--joints', 'a', 'b', 'c'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and '--joints: an option of --bag' in err, err


def test_an_unwritable_out_dir_is_refused_before_the_run(tmp_path, capsys):
    (tmp_path / 'blocker').write_text('a file where a folder would have to be\n')
    with pytest.raises(SystemExit) as exc:
        report.settings_from_args(['--quick', '--out-dir', str(tmp_path / 'blocker' / 'r')])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and '--out-dir: cannot write' in err, err


#: SIGTERM (to the process) or Ctrl-C (to its group) this many s after the CLI's own handler is
#: installed: imports, the episodes, the files, the interpreter's exit
REPORT_MOMENTS = [(signal.SIGTERM, t) for t in (0.0, 0.8, 2.0, 3.5, 6.0)] + [
    (signal.SIGINT, t) for t in (1.4, 4.5)]


def test_the_kernels_load_before_a_stop_can_raise(tmp_path):
    """As tune's (test_tuner): no KeyboardInterrupt of a stop may land in LLVM's callbacks to
    Numba, where it is printed and lost."""
    import subprocess
    # without the figures: drawn after raising(), they load no kernel
    out = subprocess.run([sys.executable, '-c', no_figures.NO_FIGURES + LLVM_CALLBACKS_IN_RAISING,
                          'cylarm_tuner.report',
                          '--quick', '--samples', '2', '--duration', '1', '--out-dir', 'r'],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stderr.splitlines()[-1] == 'LLVM callbacks within raising(): 0', out.stderr


def test_a_stop_at_any_moment_gives_one_line_status_0_and_no_half_report(tmp_path):
    def one(k, sig, delay):
        return stopped_at([sys.executable, '-m', 'cylarm_tuner.report', '--quick', '--samples',
                           '2', '--duration', '1', '--out-dir', str(tmp_path / f'r{k}')],
                          sig, delay)

    ended = at_moments(one, [(k, *m) for k, m in enumerate(REPORT_MOMENTS)])
    for k, (rc, out) in enumerate(ended):
        where = f'{REPORT_MOMENTS[k]}:\n{out}'
        assert rc == 0 and no_traceback(out), where
        stops = [ln for ln in out.splitlines() if 'stopped' in ln]
        assert len(stops) <= 1, where
        folder = tmp_path / f'r{k}'
        if stops:  # stopped before the files: none of them
            assert out.splitlines()[-1] == stops[0], where
            assert not (folder / 'report.md').exists() and not (folder / 'results.json').exists()
        else:  # the whole report
            assert json.loads((folder / 'results.json').read_text())['verdicts'], where
            assert (folder / 'report.md').read_text().endswith('.png)\n'), where


@pytest.mark.parametrize('text, needle', [
    ('[1, 2]', 'a JSON list, not a WOA history'),
    ('{"best_cost": ["a"]}', 'best_cost is not a list of numbers'),
    ('{"best_cost": []}', 'best_cost is empty'),
    ('{"best_cost": [0.1, ', 'not JSON'),
])
def test_a_history_that_cannot_be_plotted_is_named_in_one_line(text, needle, tmp_path):
    path = tmp_path / 'h.json'
    path.write_text(text)
    with pytest.raises(ValueError, match=needle) as exc:
        report_run.load_history(path)
    assert str(path) in str(exc.value) and '\n' not in str(exc.value)
