"""The campaign: same terms for every variant, resumable to the same bytes, on an embedded or a
real Dask cluster (scheduler and workers as separate processes), surviving a killed worker."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cylarm_controller_node import schema
from cylarm_tuner import campaign as campaign_mod
from cylarm_tuner import tune as tune_mod
from cylarm_tuner.engine import Engine, SeparateProcesses

TINY = ['--variants', 'smc,t2fsmc,t2fsmc-surface', '--seeds', '0-1', '--population', '4',
        '--iterations', '3', '--duration', '0.5', '--quiet', '--out', 'camp']


@pytest.fixture(autouse=True)
def fixed_date(monkeypatch):
    monkeypatch.setenv('SOURCE_DATE_EPOCH', '1700000000')


def _files(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob('*'))
            if p.is_file()}


def _campaign_in(path: Path, monkeypatch, args) -> int:
    path.mkdir(parents=True, exist_ok=True)
    monkeypatch.chdir(path)
    return campaign_mod.main(args)


@pytest.fixture(scope='module')
def embedded(tmp_path_factory):
    """The tiny campaign, run once on the embedded local cluster: its files."""
    root = tmp_path_factory.mktemp('embedded')
    mp = pytest.MonkeyPatch()
    try:
        mp.setenv('SOURCE_DATE_EPOCH', '1700000000')
        assert _campaign_in(root, mp, TINY) == 0
    finally:
        mp.undo()
    return _files(root / 'camp')


def test_a_campaign_writes_what_tune_writes_plus_records_and_a_summary(embedded, tmp_path,
                                                                      monkeypatch):
    names = set(embedded)
    for v in ('smc', 't2fsmc', 't2fsmc-surface'):
        for s in (0, 1):
            for ext in ('yaml', 'history.json', 'record.json'):
                assert f'tunes/{v}/seed{s}.{ext}' in names
    assert {'campaign.json', 'summary.json'} <= names
    # the same options through the tune CLI give the same parameter file, byte for byte
    rec = json.loads(embedded['tunes/t2fsmc-surface/seed1.record.json'])
    header = embedded['tunes/t2fsmc-surface/seed1.yaml'].decode().splitlines()
    cmd = next(ln for ln in header if ln.startswith('# reproduce: ')).split()[3:]
    monkeypatch.chdir(tmp_path)
    assert tune_mod.main(cmd + ['--quiet']) == 0
    assert (tmp_path / rec['files']['params']).read_bytes() == \
        embedded['tunes/t2fsmc-surface/seed1.yaml']
    hist = json.loads((tmp_path / rec['files']['history']).read_text())
    hist.pop('elapsed_s')
    assert hist == json.loads(embedded['tunes/t2fsmc-surface/seed1.history.json'])
    # every variant on the same terms, from its untuned defaults
    for v in ('smc', 't2fsmc', 't2fsmc-surface'):
        r = json.loads(embedded[f'tunes/{v}/seed0.record.json'])
        o = r['options']
        assert (o['population'], o['iterations'], o['scenarios'], o['init']) == \
            (4, 3, ['nominal'], 'defaults')
        assert r['best_cost'] <= r['default_cost']
    untuned = schema.defaults('t2fsmc', preset=False)
    abl = json.loads(embedded['tunes/t2fsmc-surface/seed0.record.json'])
    assert abl['tuned'] == ['gains.kp', 'gains.ki', 'gains.kd']
    assert all(abl['best_values'][k] == untuned[k] for k in untuned if k.startswith('fuzzy.'))
    summary = json.loads(embedded['summary.json'])
    assert summary['complete']
    smc = summary['variants']['smc']
    assert smc['best_cost'] == min(smc['costs'].values()) and smc['done'] == 2


def test_a_stopped_campaign_resumes_to_the_same_bytes(embedded, tmp_path, monkeypatch, capsys):
    real_write = campaign_mod.write_tune
    calls = []

    def write_then_stop(opts, texts):
        real_write(opts, texts)
        calls.append(opts.out)
        if len(calls) == 2:
            raise KeyboardInterrupt  # Ctrl-C after two finished tunes

    monkeypatch.setattr(campaign_mod, 'write_tune', write_then_stop)
    assert _campaign_in(tmp_path, monkeypatch, TINY[:-3] + ['--out', 'camp']) == 0
    assert 'stopped: 2 of 6 tunes done' in capsys.readouterr().err
    monkeypatch.setattr(campaign_mod, 'write_tune', real_write)
    assert campaign_mod.main([a for a in TINY if a != '--quiet']) == 0
    err = capsys.readouterr().err
    assert 'campaign camp: 2 of 6 tunes done, 4 to run' in err  # finished tunes are not rerun
    assert 'campaign: 6/6 done, 0 running, 0 left; best smc ' in err and 'ETA' in err
    assert _files(tmp_path / 'camp') == embedded
    # a third run has nothing to do and changes nothing
    assert campaign_mod.main(TINY) == 0
    assert _files(tmp_path / 'camp') == embedded


@pytest.mark.parametrize('bad, needle', [
    (['--variants', 'smc,pid'], '--variants: pid'),
    (['--variants', 'smc,smc'], '--variants: empty or repeated'),
    (['--seeds', '3-1'], "'3-1': seeds are >= 0"),
    (['--seeds', 'x'], "'x' is not a seed"),
    (['--duration', 'inf'], 'duration must be finite'),
    (['--scenarios', 'windy'], 'unknown scenario'),
    (['--population', '0'], '--population and --iterations must be >= 1'),
    (['--out', 'blocker/camp'], '--out: cannot write'),
    (['--report', 'blocker/rep'], '--report: cannot write'),
    (['--scheduler', 'no port'], "--scheduler no port: missing port number in address"),
])
def test_bad_options_exit_2_with_one_line(bad, needle, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'blocker').write_text('a file\n')
    with pytest.raises(SystemExit) as exc:
        campaign_mod.main(TINY + bad)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('campaign: error: ') and needle in err, err


def test_other_settings_in_an_existing_folder_are_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    spec = campaign_mod.CampaignSpec(variants=('smc',), seeds=(0,), population=4, iterations=3,
                                     duration=0.5)
    campaign_mod._start('camp', spec)
    with pytest.raises(SystemExit) as exc:
        campaign_mod.main(['--variants', 'smc', '--seeds', '0', '--population', '5',
                           '--iterations', '3', '--duration', '0.5', '--out', 'camp'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert 'population 4 there, 5 here' in err and err.count('\n') == 1


def test_seeds_parse():
    assert campaign_mod.parse_seeds('0-3,7,2') == (0, 1, 2, 3, 7)
    assert campaign_mod.parse_seeds('5') == (5,)


# ---------------------------------------------------------------------------------------------
# A real cluster: `dask scheduler` and two `dask worker` processes (engine.SeparateProcesses)

@pytest.fixture(scope='module')
def cluster(tmp_path_factory):
    with SeparateProcesses(2, log_dir=tmp_path_factory.mktemp('dask')) as address:
        yield address


def test_a_campaign_on_a_real_cluster_gives_the_embedded_bytes(embedded, cluster, tmp_path,
                                                                monkeypatch):
    assert _campaign_in(tmp_path, monkeypatch, TINY + ['--scheduler', cluster]) == 0
    assert _files(tmp_path / 'camp') == embedded


def test_a_worker_killed_mid_task_costs_that_task_only(cluster, tmp_path):
    marker = tmp_path / 'killed-once'

    def die_once(x):  # a closure: Dask sends it by value to the worker processes
        import os
        import signal
        if x == 1 and not os.path.exists(marker):
            with open(marker, 'w') as f:
                f.write(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)  # the worker process dies mid-task
        return x * x, os.getpid()

    with Engine(cluster) as engine:
        got = dict(engine.map(die_once, {f'k{x}': (x,) for x in range(4)}))
    assert marker.exists()
    killed = int(marker.read_text())
    assert {k: v[0] for k, v in got.items()} == {'k0': 0, 'k1': 1, 'k2': 4, 'k3': 9}
    assert got['k1'][1] != killed  # rerun elsewhere (another worker, or the restarted one)


def test_campaign_executable_is_installed_for_ros2_run():
    exe = Path(sys.prefix) / 'lib' / 'cylarm_tuner' / 'campaign'
    assert exe.is_file() and os.access(exe, os.X_OK)
    out = subprocess.run([str(exe), '--help'], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and '--scheduler ADDRESS' in out.stdout


def test_sigterm_stops_a_campaign_with_status_0_and_keeps_finished_tunes(tmp_path):
    import signal
    proc = subprocess.Popen(
        # 50 tunes of about a quarter second each: SIGTERM lands while most are still to run.
        [sys.executable, '-m', 'cylarm_tuner.campaign', '--variants', 'smc', '--seeds', '0-49',
         '--population', '10', '--iterations', '40', '--duration', '20', '--workers', '1',
         '--out', 'camp'], cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list((tmp_path / 'camp').glob('tunes/smc/*.record.json')):
            assert time.monotonic() < deadline and proc.poll() is None, 'no tune finished'
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err and 'run the same command again to resume' in err, err
    finished = campaign_mod.records(tmp_path / 'camp')
    assert 1 <= len(finished) < 50


def test_a_lost_cluster_stops_the_campaign_and_it_resumes_to_the_same_bytes(tmp_path,
                                                                           monkeypatch):
    args = ['--variants', 'smc', '--seeds', '0-3', '--population', '3', '--iterations', '40',
            '--duration', '1', '--out', 'camp']
    assert _campaign_in(tmp_path / 'ref', monkeypatch, args + ['--quiet']) == 0
    (tmp_path / 'lost').mkdir()
    cluster = SeparateProcesses(2)
    address = cluster.__enter__()
    try:
        proc = subprocess.Popen([sys.executable, '-m', 'cylarm_tuner.campaign'] + args
                                + ['--scheduler', address], cwd=tmp_path / 'lost',
                                stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 120
            while not list((tmp_path / 'lost' / 'camp').glob('tunes/smc/*.record.json')):
                assert time.monotonic() < deadline and proc.poll() is None, 'no tune finished'
                time.sleep(0.1)
            cluster.procs[0].kill()  # the scheduler (the first process started) is lost
            _, err = proc.communicate(timeout=60)
        finally:
            proc.kill()
    finally:
        cluster.__exit__()
    if proc.returncode == 0:  # the last tune finished before the loss reached the client
        assert 'complete' in err
    else:
        assert proc.returncode == 1, err
        assert 'Traceback' not in err and 'the cluster went away' in err, err
    assert _campaign_in(tmp_path / 'lost', monkeypatch, args + ['--quiet']) == 0  # embedded
    assert _files(tmp_path / 'lost' / 'camp') == _files(tmp_path / 'ref' / 'camp')
