"""Fault injection against node processes started the way `ros2 run` starts them (the
executables under <prefix>/lib/<package>/), in the test run's private domain: kill -9 and
restart, SIGSTOP/SIGCONT, SIGINT/SIGTERM during an active loop, bad command lines.

Each test asserts that the nodes are alive (or exited with the documented status), that what
they published is finite, and that the loop goes on by itself.
"""
from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from conftest import spin_until
from cylarm_common.interface import COMMAND_TOPIC, QOS, STATE_TOPIC, stamp_ns
from cylarm_tuner.ros_processes import executable

SIM = ('cylarm_sim_node', 'sim_node')
CONTROLLER = ('cylarm_controller_node', 'controller_node')
START_TIMEOUT = 120.0  # s: a bound for waits that include a node process's start


class Loop:
    """Node processes plus an in-process watcher of their topics."""

    def __init__(self, executor, context, tmp_path):
        self.ex = executor
        self.tmp = tmp_path
        self.node = Node('fault_watcher', context=context)
        self.stamps, self.commands, self.diagnostics = [], [], {}
        self.finite = True
        self.node.create_subscription(JointState, STATE_TOPIC, self._on_state, QOS)
        self.node.create_subscription(Float64MultiArray, COMMAND_TOPIC, self._on_command, QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, QOS)
        executor.add_node(self.node)
        self.procs = []

    def _on_state(self, msg):
        self.stamps.append(stamp_ns(msg.header.stamp))
        self.finite &= bool(np.isfinite(msg.position).all() and np.isfinite(msg.velocity).all()
                            and np.isfinite(msg.effort).all())

    def _on_command(self, msg):
        self.commands.append(time.monotonic())
        self.finite &= bool(np.isfinite(msg.data).all())

    def _on_diag(self, msg):
        for s in msg.status:
            self.diagnostics[s.name] = {kv.key: kv.value for kv in s.values}

    def start(self, which, *ros_args):
        log = open(self.tmp / f'{which[1]}-{len(self.procs)}.log', 'w+')
        p = subprocess.Popen([executable(*which), '--ros-args', *ros_args], stdout=log,
                             stderr=subprocess.STDOUT, text=True)
        p.log = log
        self.procs.append(p)
        return p

    def sim(self, mode):
        return self.start(SIM, '-p', f'mode:={mode}', '-p', 'diagnostic_period:=0.2',
                          '-p', 'lockstep_republish_period:=0.2')

    def controller(self):
        return self.start(CONTROLLER, '-p', 'state_timeout:=0.3')

    def spin(self, seconds):
        spin_until(self.ex, lambda: False, timeout=seconds)

    def progress(self, more=30, timeout=START_TIMEOUT) -> bool:
        """True when `more` new states arrived within `timeout` s (generous: it includes the
        start of a node process, 1-3 s here when quiet and far more on a loaded machine)."""
        n = len(self.stamps)
        return spin_until(self.ex, lambda: len(self.stamps) >= n + more, timeout=timeout)

    def stop(self, p, sig=signal.SIGINT) -> str:
        """Stop `p` with `sig`; its output. Fails if it does not exit 0."""
        p.send_signal(sig)
        try:
            rc = p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            rc = 'hung'
        out = output(p)
        assert rc == 0, f'{p.args[0]} exited {rc} on {sig!r}:\n{out}'
        assert 'Traceback' not in out and 'RCLError' not in out, out
        return out

    def close(self):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait()
            p.log.close()


def output(p) -> str:
    p.log.flush()
    p.log.seek(0)
    return p.log.read()


@pytest.fixture
def loop(executor, ros_context, tmp_path):
    lp = Loop(executor, ros_context, tmp_path)
    yield lp
    lp.close()


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_controller_kill_9_and_restart(loop, mode):
    sim, ctl = loop.sim(mode), loop.controller()
    assert loop.progress(50), 'the loop did not start'
    ctl.kill()
    ctl.wait()
    if mode == 'lockstep':  # stalled, but the last state is re-sent for whoever comes next
        assert spin_until(loop.ex, lambda: len(set(loop.stamps[-3:])) == 1, timeout=30.0), \
            'the stalled simulator did not re-send its last state'
    else:
        assert spin_until(loop.ex, lambda: loop.diagnostics.get('cylarm_sim', {}).get(
            'watchdog') == 'timeout', timeout=30.0)
    n_cmd = len(loop.commands)
    loop.controller()
    assert spin_until(loop.ex, lambda: len(loop.commands) > n_cmd + 30,
                      timeout=START_TIMEOUT), \
        'the loop did not resume with the restarted controller'
    assert loop.progress(30)
    assert sim.poll() is None and loop.finite
    loop.stop(sim)


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_simulator_kill_9_and_restart(loop, mode):
    sim, ctl = loop.sim(mode), loop.controller()
    assert loop.progress(50)
    sim.kill()
    sim.wait()
    loop.spin(0.5)
    loop.sim(mode)
    assert loop.progress(50), 'the loop did not resume with the restarted simulator'
    n = len(loop.commands)
    assert spin_until(loop.ex, lambda: len(loop.commands) > n + 20, timeout=60.0)
    assert ctl.poll() is None and loop.finite
    assert 'Traceback' not in output(ctl)
    loop.stop(ctl)


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
@pytest.mark.parametrize('which', ['sim', 'controller'])
def test_sigstop_sigcont(loop, mode, which):
    sim, ctl = loop.sim(mode), loop.controller()
    assert loop.progress(50)
    target = sim if which == 'sim' else ctl
    target.send_signal(signal.SIGSTOP)
    loop.spin(1.0)
    target.send_signal(signal.SIGCONT)
    assert loop.progress(50), f'no progress after SIGCONT of the {which}'
    n = len(loop.commands)
    assert spin_until(loop.ex, lambda: len(loop.commands) > n + 20, timeout=60.0)
    assert sim.poll() is None and ctl.poll() is None and loop.finite
    loop.stop(sim)
    loop.stop(ctl)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_stop_during_an_active_loop_exits_0(loop, sig):
    for _ in range(3):
        sim, ctl = loop.sim('lockstep'), loop.controller()
        assert loop.progress(100)
        first, second = (sim, ctl) if len(loop.procs) % 4 == 2 else (ctl, sim)
        loop.stop(first, sig)
        loop.stop(second, sig)


@pytest.mark.parametrize('which, args, words', [
    (CONTROLLER, ['-p', 'state_timeout:=.nan'], 'state_timeout'),
    (CONTROLLER, ['-p', 'gains.kd:=[0.0000001, 0.5, 0.3]'], 'Kp/Kd'),
    (CONTROLLER, ['--params-file', '{tmp}/garbage.yaml'], 'garbage.yaml'),
    (CONTROLLER, ['--params-file', '{tmp}/missing.yaml'], 'missing.yaml'),
    (SIM, ['-p', 'mode:=fast'], 'mode'),
    (SIM, ['-p', 'initial.qd:=[1000.0, 0.0, 0.0]'], 'faithfully'),
    (SIM, ['--params-file', '{tmp}/wrong_type.yaml'], 'dt'),
    (SIM, ['--params-file'], '--params-file'),
    (SIM, ['-p', 'actuator.delay_periods:=11'], 'actuator.delay_periods'),
    (SIM, ['-p', 'noise.qd_sigma:=[0.0, -1.0, 0.0]'], 'noise.qd_sigma[1] = -1 is out of bounds'),
], ids=['nan', 'kd', 'garbage', 'missing', 'mode', 'initial_qd', 'wrong_type', 'no_file',
        'delay', 'noise'])
def test_bad_command_lines_exit_2_with_one_line(ros_domain, tmp_path, which, args, words):
    (tmp_path / 'garbage.yaml').write_text('a: [\n  - b: }\n')
    (tmp_path / 'wrong_type.yaml').write_text('cylarm_sim:\n  ros__parameters:\n    dt: fast\n')
    argv = [executable(*which), '--ros-args'] + [a.format(tmp=tmp_path) for a in args]
    res = subprocess.run(argv, capture_output=True, text=True, timeout=30)
    out = res.stdout + res.stderr
    assert res.returncode == 2, out
    assert 'Traceback' not in out, out
    ours = [line for line in out.splitlines() if line.startswith(('cylarm_sim:',
                                                                 'cylarm_controller:'))]
    assert len(ours) == 1 and words in ours[0], out
