"""The main job (`python -m cylarm_tuner.closed_loop`) as a user runs it, with its node
processes: a node that dies mid-episode and a SIGTERM to the job end it with one line, the
documented exit status and no node left behind.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def _children(pid: int) -> list[int]:
    """PIDs of the live processes whose parent is `pid`."""
    out = []
    for d in Path('/proc').iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / 'stat').read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(')') + 2:].split()
        if int(fields[1]) == pid and fields[0] != 'Z':
            out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return False
    return state[state.rindex(')') + 2] != 'Z'


def _start(tmp_path, *args):
    return subprocess.Popen(
        [sys.executable, '-m', 'cylarm_tuner.closed_loop', '--variants', 'smc', '--mode',
         'realtime', '--bag-dir', str(tmp_path), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_running_episode(proc, tmp_path, timeout=60.0) -> list[int]:
    """Until both nodes run and the simulator has stepped for a moment; their PIDs."""
    log = tmp_path / 'logs' / 'smc.sim.log'
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()
        kids = _children(proc.pid)
        if len(kids) == 2 and log.exists() and 'realtime mode' in log.read_text():
            return kids  # a real-time simulator steps from its start on
        time.sleep(0.1)
    raise AssertionError('the episode did not start')


def _finish(proc, timeout=60.0):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f'the main job did not end: {err}')
    return proc.returncode, out, err


def _node_pid(kids, name):
    for pid in kids:
        if name in Path(f'/proc/{pid}/cmdline').read_bytes().decode(errors='replace'):
            return pid
    raise AssertionError(f'no {name} among {kids}')


def test_a_node_killed_mid_episode_ends_the_job_with_one_line_and_status_1(tmp_path, ros_domain):
    proc = _start(tmp_path)
    kids = _wait_for_running_episode(proc, tmp_path)
    sim = _node_pid(kids, 'sim_node')
    time.sleep(0.5)
    os.kill(sim, signal.SIGKILL)
    status, out, err = _finish(proc)
    assert status == 1, err
    assert 'Traceback' not in err and 'Traceback' not in out
    errors = [ln for ln in err.splitlines() if 'error' in ln]
    assert len(errors) == 1, err
    line = errors[0]
    assert line.startswith('closed_loop: error: smc: sim_node exited'), line
    assert str(tmp_path / 'logs' / 'smc.sim.log') in line
    assert str(tmp_path / 'logs' / 'smc.controller.log') in line
    assert not any(_alive(p) for p in kids), 'a node outlived the job'
    assert (tmp_path / 'logs' / 'smc.controller.log').read_text()  # the node's log is kept


def test_sigterm_to_the_job_alone_stops_both_nodes(tmp_path, ros_domain):
    """A job scheduler's SIGTERM reaches the main job, not its process group."""
    proc = _start(tmp_path)
    kids = _wait_for_running_episode(proc, tmp_path)
    proc.send_signal(signal.SIGTERM)
    status, out, err = _finish(proc)
    assert status == 0, err
    assert 'Traceback' not in err
    assert err.strip().splitlines()[-1].startswith('closed_loop: SIGTERM'), err
    assert not any(_alive(p) for p in kids), 'a node outlived the job'


def test_a_killed_job_takes_its_nodes_with_it(tmp_path, ros_domain):
    """SIGKILL cannot be handled: the nodes end with the job all the same (PR_SET_PDEATHSIG)."""
    proc = _start(tmp_path)
    kids = _wait_for_running_episode(proc, tmp_path)
    proc.kill()
    proc.communicate()
    end = time.monotonic() + 15.0
    while any(_alive(p) for p in kids) and time.monotonic() < end:
        time.sleep(0.1)
    assert not any(_alive(p) for p in kids), 'a node outlived the killed job'


def test_the_answer_to_the_final_state_taken_first_does_not_end_the_episode():
    """The controller's answer to the final state may be taken before the state itself (two
    publishers): the episode is over when the state arrives, or a grace period after the
    answer (then the state is reported missing). Taking the answer for the end lost the final
    state in 1 of 9 runs of the main job."""
    from types import SimpleNamespace

    from cylarm_tuner.ros_episode import EpisodeEnd
    now = [0.0]
    rec = SimpleNamespace(rows=[(0, None, None, None)], answered=set())
    end = EpisodeEnd(2000, rec, grace=10.0, clock=lambda: now[0])
    assert not end.over()
    rec.answered.add(2000)  # the answer first
    assert not end.over()
    now[0] = 9.0
    assert not end.over()
    rec.rows.append((2000, None, None, None))  # then the state
    assert end.over()
    # the state never comes: over once the grace period has passed
    rec2 = SimpleNamespace(rows=[(0, None, None, None)], answered={2000})
    end2 = EpisodeEnd(2000, rec2, grace=10.0, clock=lambda: now[0])
    now[0] = 100.0
    assert not end2.over()
    now[0] = 110.5
    assert end2.over()


def test_the_drain_waits_for_the_final_answer_and_its_status_not_for_a_count():
    """After the final state, the episode waits for the controller's answer to it and, with a
    bag, that answer's status; not for one command per state received (a state re-sent before
    the controller listened is never answered: waiting for that count cost the drain's whole
    timeout)."""
    from types import SimpleNamespace

    from cylarm_tuner.ros_episode import _drain

    class Executor:   # each spin delivers the next message, as the subscriptions would
        def __init__(self, rec, arrivals):
            self.rec, self.arrivals, self.spins = rec, list(arrivals), 0

        def spin_once(self, timeout_sec):
            self.spins += 1
            if self.arrivals:
                self.arrivals.pop(0)(self.rec)

    final = 2000
    answer = lambda r: r.answered.add(final)  # noqa: E731
    status = lambda r: setattr(r, 'final_status_received', True)  # noqa: E731
    rec = SimpleNamespace(answered={0}, status_sub=object(), final_status_received=False,
                          states_received=[0, 0, final], commands=[[0.0] * 3])
    ex = Executor(rec, [answer, status])
    _drain(ex, rec, final, timeout=60.0)
    assert ex.spins == 2   # the answer, then its status: no more
    rec = SimpleNamespace(answered={0, final}, status_sub=None, final_status_received=False,
                          states_received=[0, 0, final], commands=[[0.0] * 3])
    ex = Executor(rec, [])
    _drain(ex, rec, final, timeout=60.0)   # no bag: the answer is all
    assert ex.spins == 0
