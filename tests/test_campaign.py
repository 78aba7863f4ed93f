"""The campaign: same terms for every variant, resumable to the same bytes, on an embedded or a
real Dask cluster (scheduler and workers as separate processes), surviving a killed worker."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cylarm_controller_node import schema
from cylarm_tuner import campaign as campaign_mod
from cylarm_tuner import campaign_files, campaign_run
from cylarm_tuner import tune as tune_mod
from cylarm_tuner.engine import ClusterFailed, Engine
import no_figures
from dask_processes import SeparateProcesses
from stops import Watched, at_moments, group_alive, no_traceback, stopped_at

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
    real_write = campaign_run.write_tune
    calls = []

    def write_then_stop(opts, texts):
        real_write(opts, texts)
        calls.append(opts.out)
        if len(calls) == 2:
            raise KeyboardInterrupt  # Ctrl-C after two finished tunes

    monkeypatch.setattr(campaign_run, 'write_tune', write_then_stop)
    assert _campaign_in(tmp_path, monkeypatch, TINY[:-3] + ['--out', 'camp']) == 0
    assert 'stopped: 2 of 6 tunes done' in capsys.readouterr().err
    monkeypatch.setattr(campaign_run, 'write_tune', real_write)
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
    (['--pareto', 'par'], '--pareto needs --sweep'),
    (['--sweep', '1e-3,x'], "--sweep: '1e-3,x' is not a comma list"),
    (['--sweep', '1e-3,1e-3'], 'weights must be finite, >= 0, distinct'),
    (['--sweep', 'nan'], 'weights must be finite'),
    (['--sweep', '0'], "not the campaign's own --chattering-weight 0"),
    (['--sweep', '1e-3', '--pareto', 'par'], 'the 0.5 s episodes end before the steady state'),
    (['--sweep', '1e-3', '--pareto', 'blocker/par', '--duration', '6'], '--pareto: cannot write'),
    (['--samples', '0'], '--samples must be >= 1'),
    (['--sweep', '1e-3', '--pareto', 'par', '--duration', '6.005'],
     '--pareto: the floor of f: --duration must be a whole number of periods'),
    (['--seeds', '1000000', '--report', 'rep'], "1000000 is the seed of the reports' held-out"),
    (['--preset', 'huge'], "argument --preset: invalid choice: 'huge'"),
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
    spec = campaign_files.CampaignSpec(variants=('smc',), seeds=(0,), population=4, iterations=3,
                                     duration=0.5)
    campaign_files.open_folder('camp', spec)
    with pytest.raises(SystemExit) as exc:
        campaign_mod.main(['--variants', 'smc', '--seeds', '0', '--population', '5',
                           '--iterations', '3', '--duration', '0.5', '--out', 'camp'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert 'population 4 there, 5 here' in err and err.count('\n') == 1


SWEEP = ['--variants', 'smc,t2fsmc', '--seeds', '0-1', '--population', '3', '--iterations', '2',
         '--duration', '6', '--sweep', '1e-3', '--out', 'camp', '--report', 'rep',
         '--pareto', 'par', '--samples', '2', '--workers', '1']


def test_one_command_runs_the_sweep_and_both_reports_then_resumes_without_recomputing(
        tmp_path):
    """The comparison as one command (the presets' path, at a test's size): the campaign, its
    sweep, the report, the floor and the fronts; run again, it has no tune to run, and the
    floor file is reused for episodes of the same length. Without the figures, which are
    tested with the report and the fronts (test_report, test_pareto_report)."""
    env = dict(os.environ, SOURCE_DATE_EPOCH='1700000000')
    first = subprocess.run(no_figures.argv(sys.executable, 'cylarm_tuner.campaign', *SWEEP),
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    assert 'Traceback' not in first.stderr
    for f in ('camp/summary.json', 'camp/sweep/w0.001/summary.json', 'rep/report.md',
              'rep/results.json', 'par/floor.json', 'par/pareto.md', 'par/pareto.json'):
        assert (tmp_path / f).is_file(), f
    sweep_spec = json.loads((tmp_path / 'camp/sweep/w0.001/campaign.json').read_text())['spec']
    assert sweep_spec['chattering_weight'] == 1e-3 and sweep_spec['population'] == 3
    assert "## The paper's claims" in (tmp_path / 'par/pareto.md').read_text()
    tunes = _files(tmp_path / 'camp')
    # again, without the reports (they are the report commands' own tests): nothing to run
    bare = [sys.executable, '-m', 'cylarm_tuner.campaign'] + [
        a for a in SWEEP if a not in ('--report', 'rep', '--pareto', 'par')]
    again = subprocess.run(bare, cwd=tmp_path, env=env, capture_output=True, text=True,
                           timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert ' to run on the ' not in again.stderr, again.stderr
    assert _files(tmp_path / 'camp') == tunes
    assert campaign_mod._floor_matches(tmp_path / 'par/floor.json', 6.0)
    assert not campaign_mod._floor_matches(tmp_path / 'par/floor.json', 7.0)


def test_a_sweep_folder_made_with_other_settings_is_refused_before_any_tune(tmp_path,
                                                                            monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    other = campaign_files.CampaignSpec(variants=('smc', 't2fsmc'), seeds=(0, 1), population=4,
                                        iterations=2, duration=6.0, chattering_weight=1e-3)
    campaign_files.open_folder('camp/sweep/w0.001', other)
    with pytest.raises(SystemExit) as exc:
        campaign_mod.main(SWEEP)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert 'population 4 there, 3 here' in err and err.count('\n') == 1, err
    assert not (tmp_path / 'camp' / 'tunes').exists()


def test_every_weight_of_a_sweep_has_a_folder_of_its_own():
    weights = campaign_mod.parse_weights('1e-5,1.000001e-5,-0', 1e-3)
    assert weights == (1e-5, 1.000001e-5, 0.0) and str(weights[2]) == '0.0'   # -0 is 0
    spec = campaign_files.CampaignSpec(chattering_weight=1e-3)
    folders = [out for _s, out in campaign_mod.sweep_jobs(spec, 'o', weights)]
    assert folders == ['o', 'o/sweep/w1e-05', 'o/sweep/w1.000001e-05', 'o/sweep/w0.0']
    with pytest.raises(ValueError, match='distinct'):
        campaign_mod.parse_weights('-0,0', 1e-3)


def test_the_presets_are_the_readme_comparison_and_options_override_them():
    _ap, full = campaign_mod.parse_args(['--preset', 'full'])
    assert (full.seeds, full.population, full.iterations, full.duration) == ('0-9', 30, 200, 20.0)
    assert (full.report, full.pareto) == ('docs/report', 'docs/pareto')
    _ap, quick = campaign_mod.parse_args(['--preset', 'quick', '--seeds', '0-1'])
    assert quick.seeds == '0-1' and quick.population == campaign_mod.PRESETS['quick'][
        'population']
    assert (quick.report, quick.pareto) == ('out/quick/report', 'out/quick/pareto')
    # the quick reports go beside its --out: two quick campaigns never share a report
    _ap, other = campaign_mod.parse_args(['--preset', 'quick', '--out', 'px'])
    assert (other.report, other.pareto) == ('px/report', 'px/pareto')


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


def test_clients_connect_while_another_client_of_the_cluster_cancels(cluster):
    """A client that cancels futures makes the scheduler broadcast "cancelled-keys" to every
    client, which breaks the handshake of one that connects in those milliseconds (distributed's
    Client raises AssertionError: about 3 in 100 connections here): every Engine connects."""
    import threading

    from distributed import Client
    busy, done = Client(cluster, timeout=10), threading.Event()

    def churn():  # tasks no worker can run (a resource none has): none occupies a worker
        k = 0     # of the module's cluster after the test, as started ones would for 60 s
        while not done.is_set():
            busy.cancel([busy.submit(time.sleep, 60, key=f'churn-{k}-{i}', pure=False,
                                     resources={'nowhere': 1}) for i in range(3)])
            k += 1
    thread = threading.Thread(target=churn, daemon=True)
    thread.start()
    try:
        for _ in range(40):
            Engine(cluster).close()
    finally:
        done.set()
        thread.join()
        busy.close()


def test_a_handshake_broken_by_a_broadcast_is_made_again(monkeypatch):
    """Each client whose start failed is closed before the next attempt (left to the garbage
    collector, its close could run in another client's starting thread and deadlock), and
    each attempt waits longer than the one before (a burst of cancellations passes)."""
    import distributed

    from cylarm_tuner import engine as engine_mod
    attempts, closed, failing = [], [], [engine_mod.CONNECT_ATTEMPTS - 1]

    class Flaky:
        def __init__(self, address, timeout):
            attempts.append(address)
            self.start(timeout=timeout)

        def start(self, **kwargs):
            if len(attempts) <= failing[0]:
                raise AssertionError  # distributed's `assert len(msg) == 1`

        def close(self):
            closed.append(len(attempts))

    monkeypatch.setattr(distributed, 'Client', Flaky)
    pauses = []
    monkeypatch.setattr(engine_mod.time, 'sleep', pauses.append)
    assert isinstance(engine_mod._client('tcp://a:1', 1.0), Flaky)
    assert len(attempts) == engine_mod.CONNECT_ATTEMPTS
    assert closed == list(range(1, engine_mod.CONNECT_ATTEMPTS))  # every failed one, at once
    assert len(pauses) == engine_mod.CONNECT_ATTEMPTS - 1 and pauses[0] > 0
    assert all(b > a for a, b in zip(pauses, pauses[1:]))
    attempts.clear()
    failing[0] = 99
    monkeypatch.setattr(engine_mod, 'CONNECT_ATTEMPTS', 2)
    with pytest.raises(engine_mod.SchedulerUnreachable, match='handshake of Dask in 2 attempts'):
        engine_mod._client('tcp://a:1', 1.0)


def test_a_result_that_cannot_be_fetched_is_a_lost_cluster_and_a_tasks_error_is_its_own():
    """The scheduler lost between a task's end and the fetch of its result: ClusterFailed
    (the campaign's one line "the cluster went away"); an OSError the task raised itself
    stays that OSError."""
    from cylarm_tuner import engine as engine_mod

    class Finished:
        def __init__(self, status):
            self.status = status

        def result(self):
            raise OSError('Timed out trying to connect to tcp://127.0.0.1:1 after 10 s')

    with pytest.raises(ClusterFailed, match='the cluster went away .*Timed out'):
        engine_mod._result(Finished('finished'))
    with pytest.raises(OSError, match='Timed out'):
        engine_mod._result(Finished('error'))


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


#: (cluster, event, s after it) of a SIGTERM: 'start' is the campaign's own handler installed
#: (imports, option checks, the embedded cluster's start follow), 'running' its line that the
#: tunes run (the tunes, their files, the last one, the close and the interpreter's exit follow).
#: 'shared' runs on the module's cluster, whose warm workers finish TINY's tunes in a fraction
#: of a second, hence the finer steps; the embedded cluster's starts cost the most, so fewer.
MOMENTS = ([('embedded', 'start', t) for t in (0.0, 0.4, 1.2, 2.2)]
           + [('embedded', 'running', t) for t in (0.3, 1.5)]
           + [('shared', 'start', t) for t in (0.3, 1.0)]
           + [('shared', 'running', t) for t in (0.0, 0.03, 0.06, 0.1, 0.15, 0.2, 0.3, 0.4,
                                                 0.55, 0.7, 0.9, 1.2)])
RUNNING = ' to run on the '  # the campaign's line once its cluster is up


def _campaign_argv(extra) -> list:
    return [sys.executable, '-m', 'cylarm_tuner.campaign'] + [a for a in TINY
                                                              if a != '--quiet'] + extra


def _stopped_cleanly(rc: int, out: str, where: str):
    """Status 0, no traceback, and besides the progress lines at most one line, the last,
    saying that it stopped (or the campaign completed before the signal came)."""
    assert rc == 0, f'{where}: exit {rc}\n{out}'
    assert no_traceback(out), f'{where}:\n{out}'
    lines = out.splitlines()
    assert all(ln.startswith(('campaign', 'stopped')) for ln in lines), f'{where}:\n{out}'
    stops = [ln for ln in lines if 'stopped' in ln]
    assert len(stops) <= 1 and (not stops or stops[0] == lines[-1]), f'{where}:\n{out}'
    assert stops or lines[-1] == 'campaign camp: complete', f'{where}:\n{out}'


def test_sigterm_at_20_moments_never_gives_a_traceback_and_resumes_to_the_same_bytes(
        embedded, cluster, tmp_path, monkeypatch):
    """A job scheduler's SIGTERM (to the campaign process alone) at 20 moments from its first
    line to its last: status 0, no traceback, one line; the same command then completes the
    campaign to the bytes of an uninterrupted one (the embedded fixture)."""
    def one(k, where, event, delay):
        (tmp_path / f'm{k}').mkdir()
        return stopped_at(_campaign_argv(['--workers', '1'] if where == 'embedded'
                                         else ['--scheduler', cluster]),
                          signal.SIGTERM, delay, after=RUNNING if event == 'running' else None,
                          cwd=tmp_path / f'm{k}')

    ended = at_moments(one, [(k, *m) for k, m in enumerate(MOMENTS)], workers=4)
    for k, (rc, out) in enumerate(ended):
        _stopped_cleanly(rc, out, f'SIGTERM at {MOMENTS[k]}')
    for k in range(len(MOMENTS)):
        monkeypatch.chdir(tmp_path / f'm{k}')
        assert campaign_mod.main(TINY + ['--scheduler', cluster]) == 0
        assert _files(tmp_path / f'm{k}' / 'camp') == embedded, MOMENTS[k]


def test_ctrl_c_to_the_process_group_stops_the_workers_without_a_traceback(tmp_path):
    """A terminal's Ctrl-C reaches every process of the group, the embedded cluster's workers
    included: only the campaign handles it (its workers never see it), ends with one line and
    status 0, and leaves no process behind."""
    def one(k, delay):
        (tmp_path / f'g{k}').mkdir()
        proc = Watched(_campaign_argv(['--workers', '1']), cwd=tmp_path / f'g{k}')
        try:
            assert proc.wait_line(RUNNING), '\n'.join(proc.lines)
            time.sleep(delay)
            proc.send(signal.SIGINT, group=True)
            rc, out = proc.finish()
            deadline = time.monotonic() + 30
            while group_alive(proc.proc.pid):
                assert time.monotonic() < deadline, group_alive(proc.proc.pid)
                time.sleep(0.1)
            return rc, out
        finally:
            proc.kill()

    delays = (0.0, 1.0, 2.0)  # the worker's first task, the tunes, the close
    ended = at_moments(one, list(enumerate(delays)))
    for d, (rc, out) in zip(delays, ended):
        _stopped_cleanly(rc, out, f'Ctrl-C {d} s after the cluster was up')


@pytest.mark.parametrize('server', ['silent', 'http'])
def test_a_port_that_is_no_dask_scheduler_is_refused_within_the_timeout(server, tmp_path):
    """A listening port that accepts and stays silent, or answers HTTP, is not a scheduler: exit
    2 with one line, as a closed port gets (distributed's own connect would wait for ever for
    the handshake)."""
    import http.server
    import socket
    import threading

    if server == 'silent':
        srv = socket.create_server(('127.0.0.1', 0))
        held = []
        threading.Thread(target=lambda: [held.append(srv.accept()) for _ in range(50)],
                         daemon=True).start()
        port, close = srv.getsockname()[1], srv.close
    else:
        srv = http.server.ThreadingHTTPServer(('127.0.0.1', 0),
                                              http.server.BaseHTTPRequestHandler)
        threading.Thread(target=srv.serve_forever, daemon=True).start()
        port, close = srv.server_address[1], (lambda: (srv.shutdown(), srv.server_close()))
    address = f'tcp://127.0.0.1:{port}'
    try:
        res = subprocess.run([sys.executable, '-m', 'cylarm_tuner.campaign'] + TINY
                             + ['--scheduler', address, '--connect-timeout', '1'],
                             cwd=tmp_path, capture_output=True, text=True, timeout=90)
    finally:
        close()
    assert res.returncode == 2, res.stderr
    assert res.stderr == (f'campaign: error: --scheduler {address}: no Dask scheduler answered '
                          f'at {address} within 1 s (see campaign --help)\n')
    assert not list((tmp_path / 'camp').rglob('*'))   # refused: nothing written


def test_ctrl_c_while_a_silent_scheduler_is_asked_stops_at_once(tmp_path):
    """The handshake looks at the stop every 0.1 s: exit 0 within a second of the signal, not
    at the end of --connect-timeout, and a campaign that never started writes nothing."""
    import socket
    import threading

    srv = socket.create_server(('127.0.0.1', 0))
    held = []
    threading.Thread(target=lambda: [held.append(srv.accept()) for _ in range(50)],
                     daemon=True).start()
    address = f'tcp://127.0.0.1:{srv.getsockname()[1]}'
    try:
        proc = subprocess.Popen([sys.executable, '-m', 'cylarm_tuner.campaign'] + TINY
                                + ['--scheduler', address, '--connect-timeout', '60'],
                                cwd=tmp_path, stderr=subprocess.PIPE, text=True)
        time.sleep(0.5)
        deadline = time.monotonic() + 60
        while not held and time.monotonic() < deadline:   # it is asking the scheduler now
            time.sleep(0.05)
        assert held, 'the campaign never connected'
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=30)
        took = time.monotonic() - t0
    finally:
        srv.close()
    assert proc.returncode == 0, err
    assert took < 5, took
    assert err == ('stopped: 0 of 6 tunes done and kept in camp; run the same command again to '
                   'resume\n'), err
    assert not list((tmp_path / 'camp').rglob('*'))


def test_a_closed_port_is_refused_in_the_same_words(tmp_path, monkeypatch, capsys):
    import socket
    with socket.socket() as s:  # a port nobody listens on
        s.bind(('127.0.0.1', 0))
        address = f'tcp://127.0.0.1:{s.getsockname()[1]}'
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        campaign_mod.main(TINY + ['--scheduler', address, '--connect-timeout', '1'])
    assert exc.value.code == 2
    assert f'no Dask scheduler answered at {address} within 1 s' in capsys.readouterr().err


@pytest.mark.parametrize('bad', ['nan', 'inf', '0', '-1', 'soon'])
def test_connect_timeout_must_be_a_finite_positive_time(bad, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        campaign_mod.main(TINY + ['--connect-timeout', bad])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'argument --connect-timeout' in err, err


def _map_slow_task_within(engine, bound=90.0):
    """engine.map of one task that takes a minute, in a thread of its own so that a map that
    never ends fails the test (and the thread, a daemon, does not hold up the test run)."""
    import threading

    def slow(x):  # a closure: Dask sends it by value (the scheduler cannot import this file)
        import time
        time.sleep(60)
        return x

    ended = []

    def run():
        try:
            ended.append(list(engine.map(slow, {'a': (1,)})))
        except BaseException as exc:  # noqa: B902 (handed to the test's thread)
            ended.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(bound)
    assert ended, f'the map did not end within {bound:g} s'
    if isinstance(ended[0], BaseException):
        raise ended[0]
    return ended[0]


def test_a_cluster_without_workers_is_lost_after_the_timeout():
    with SeparateProcesses(0) as address:
        with Engine(address, connect_timeout=2, no_worker_timeout=2) as engine:
            with pytest.raises(ClusterFailed, match=r'went away \(no worker for 2 s\)'):
                _map_slow_task_within(engine)


def test_a_scheduler_that_stops_answering_mid_map_is_lost_after_the_timeout():
    cluster = SeparateProcesses(1)
    address = cluster.__enter__()
    try:
        with Engine(address, connect_timeout=2) as engine:
            cluster.procs[0].send_signal(signal.SIGSTOP)  # the scheduler: alive, silent
            try:
                with pytest.raises(ClusterFailed, match='scheduler did not answer within 2 s'):
                    _map_slow_task_within(engine)
            finally:
                cluster.procs[0].send_signal(signal.SIGCONT)
    finally:
        for proc in cluster.procs:  # its worker sits in the minute-long task: no graceful end
            proc.kill()
        cluster.__exit__()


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


# ---------------------------------------------------------------------------------------------
# Campaign folders whose JSON is valid but not whole: one line naming the file, exit 2

@pytest.fixture(scope='module')
def one_tune(tmp_path_factory):
    """A campaign folder of two tunes with one finished (in process), to be damaged."""
    from dataclasses import asdict
    out = tmp_path_factory.mktemp('one_tune') / 'camp'
    spec = campaign_files.CampaignSpec(variants=('smc', 't2fsmc'), seeds=(0,), population=3,
                                     iterations=2, duration=0.5)
    date = campaign_files.open_folder(str(out), spec)
    o = spec.tune_options(str(out), 'smc', 0)
    campaign_run.write_tune(o, campaign_run.run_tune(asdict(o), date))
    return out


ONE_TUNE = ['--variants', 'smc,t2fsmc', '--seeds', '0', '--population', '3', '--iterations', '2',
            '--duration', '0.5', '--quiet']


def _without(key, where=None):
    def damage(doc):
        (doc if where is None else doc[where]).pop(key)
        return json.dumps(doc)
    return damage


DAMAGES = {  # name: (file, text from its JSON document, what the one line must say)
    'no spec': ('campaign.json', _without('spec'), 'campaign.json: lacks spec'),
    'no date': ('campaign.json', _without('date'), 'campaign.json: lacks date'),
    'no spec.init': ('campaign.json', _without('init', 'spec'),
                     'campaign.json: spec: lacks init'),
    'seeds not integers': ('campaign.json', lambda d: json.dumps(
        {**d, 'spec': {**d['spec'], 'seeds': ['a']}}),
        'campaign.json: spec: seeds is not a non-empty list of integers'),
    'unknown scenario': ('campaign.json', lambda d: json.dumps(
        {**d, 'spec': {**d['spec'], 'scenarios': ['noise', 'windy']}}),
        "campaign.json: spec: scenarios: unknown scenario 'windy'"),
    'truncated': ('campaign.json', lambda d: json.dumps(d, indent=1)[:120],
                  'campaign.json: not JSON ('),
    'a list': ('campaign.json', lambda d: '[]', 'campaign.json: a JSON list, not a campaign'),
    'bare record': ('tunes/smc/seed0.record.json',
                    lambda d: json.dumps({'format': campaign_files.RECORD_FORMAT}),
                    'seed0.record.json: lacks variant, law, seed, best_cost'),
    'record of another seed': ('tunes/smc/seed0.record.json',
                               lambda d: json.dumps({**d, 'seed': 7}),
                               'seed0.record.json: the record of smc seed 7, not of smc seed 0'),
    'empty parameter set': ('tunes/smc/seed0.record.json',
                            lambda d: json.dumps({**d, 'best_values': {}}),
                            'seed0.record.json: best_values is not a parameter set of smc'),
}


@pytest.fixture(params=sorted(DAMAGES))
def damaged(request, one_tune, tmp_path):
    import shutil
    name, make, needle = request.param, *DAMAGES[request.param][1:]
    out = tmp_path / 'camp'
    shutil.copytree(one_tune, out)
    path = out / DAMAGES[name][0]
    path.write_text(make(json.loads(path.read_text())))
    return out, str(path), needle


def _one_line_naming(err: str, path: str, needle: str, prog: str):
    assert err.count('\n') == 1 and err.startswith(f'{prog}: error: '), err
    assert path in err and needle in err, err


def test_a_damaged_folder_is_refused_by_the_campaign(damaged, monkeypatch, capsys):
    out, path, needle = damaged
    with pytest.raises(SystemExit) as exc:
        campaign_mod.main(ONE_TUNE + ['--out', str(out)])
    assert exc.value.code == 2
    _one_line_naming(capsys.readouterr().err, path, needle, 'campaign')


def test_a_damaged_folder_is_refused_by_the_report(damaged, tmp_path, capsys):
    from cylarm_tuner import report
    out, path, needle = damaged
    assert report.main(['--campaign', str(out), '--out-dir', str(tmp_path / 'r'),
                        '--samples', '2']) == 2
    _one_line_naming(capsys.readouterr().err, path, needle, report.PROG)
    assert not (tmp_path / 'r' / 'report.md').exists()


def test_a_damaged_folder_is_refused_by_install_best(damaged, tmp_path, capsys):
    from cylarm_tuner import install_best
    out, path, needle = damaged
    with pytest.raises(SystemExit) as exc:
        install_best.main(['--campaign', str(out), '--config-dir', str(tmp_path / 'cfg')])
    assert exc.value.code == 2
    _one_line_naming(capsys.readouterr().err, path, needle, 'python -m cylarm_tuner.install_best')
    assert not (tmp_path / 'cfg').exists()


def test_the_campaign_library_runs_on_any_engine_and_gives_the_cli_bytes(embedded, tmp_path,
                                                                          monkeypatch):
    """Campaign(spec, out).run(engine) with an engine that runs its tasks in this process: the
    folder the command line writes on Dask, byte for byte; a second run has nothing to do."""
    from cylarm_tuner.campaign_files import CampaignSpec
    from cylarm_tuner.campaign_run import Campaign

    class InProcess:
        def map(self, task, tasks, stop):
            for key, args in tasks.items():
                yield key, task(*args)
    spec = CampaignSpec(variants=('smc', 't2fsmc', 't2fsmc-surface'), seeds=(0, 1),
                        population=4, iterations=3, duration=0.5)
    heard = []
    monkeypatch.chdir(tmp_path)   # the records name their files as the folder was given
    out = 'camp'
    final = Campaign(spec, out).run(InProcess(), on_tune=heard.append)
    assert final['complete'] and sorted(heard) == sorted(
        f'{v}-seed{s}' for v in spec.variants for s in spec.seeds)
    assert _files(tmp_path / out) == embedded
    again = Campaign(spec, out)
    assert again.todo == {} and again.run(InProcess()) == final
