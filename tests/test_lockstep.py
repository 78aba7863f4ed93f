"""The simulator's protocols and its faithful-range check, without ROS."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cylarm_sim_node import faithful, plant
from cylarm_common.dynamics import NOMINAL, forward_dynamics
from cylarm_sim_node.lockstep import (AnswerStats, CommandCheck, CommandWatchdog, ListenerWait,
                                      Lockstep)
from cylarm_sim_node.sim_status import ERROR, OK, WARN, Diagnostics, LoopFigures, SimStatus


# ------------------------------------------------------------------ lock-step protocol
def test_tagged_commands_step_only_their_state():
    p = Lockstep(sync_window=False)
    p.published(0)
    assert p.on_command(0, subscribers=1) == 'step'
    p.published(10)
    assert p.on_command(0, 1) == 'stale'  # the answer to a re-sent copy of state 0
    assert p.on_command(None, 1) == 'untagged'  # another source, once tags are in use
    assert p.on_command(-1, 1) == 'stale'  # a malformed tag answers nothing
    assert p.on_command(10, 1) == 'step'
    assert p.on_command(10, 1) == 'stale'  # a second controller's answer: no second step
    assert p.ignored == {'stale': 3, 'untagged': 1, 'waiting': 0, 'not_awaited': 0}


@pytest.mark.parametrize('tag', [None, 0])
def test_start_up_handshake_with_sync_window(tag):
    p = Lockstep(sync_window=True, min_subscribers=2)
    p.published(0)
    assert p.counts_subscribers
    assert p.on_command(tag, subscribers=1) == 'waiting'
    assert p.on_command(tag, 2) == 'sync' and p.phase == 'sync'
    assert not p.counts_subscribers  # from here on the count is not looked at
    assert p.on_command(tag, 0) == 'not_awaited'
    assert p.sync_over() and p.phase == 'running'
    assert not p.sync_over()
    p.published(0)  # state 0 once more
    assert p.on_command(tag, 0) == 'step'
    p.published(10)
    p.end('done')
    assert p.on_command(None if tag is None else 10, 2) == 'not_awaited'
    assert Lockstep(sync_window=False).on_command(None, 0) == 'step'


def test_republish_whenever_a_period_passes_without_a_step():
    p = Lockstep(sync_window=False)
    assert p.republish_due(0)  # discovery: the state goes out every period
    assert p.republish_due(0)
    p.on_command(0, 0)
    assert not p.republish_due(5)  # steps were made in this period
    assert p.republish_due(5)  # none since: the controller is gone, re-send
    assert p.republish_due(5)
    p.end('fault')
    assert not p.republish_due(5)


def test_command_watchdog():
    w = CommandWatchdog(timeout=0.1)
    assert not w.ok and not w.check(0.0)  # no command yet is not a timeout event
    assert w.command(1.0) and w.ok
    assert not w.command(1.05)
    assert not w.check(1.1)
    assert w.check(1.2) and not w.ok and w.timeouts == 1
    assert not w.check(1.3) and w.timeouts == 1
    assert w.command(1.4) and w.ok


def test_answer_statistics():
    s = AnswerStats()
    s.published(0.0)
    s.answer(0.001)
    s.answer(0.002)  # a second answer to the same state is not counted
    s.step()
    s.published(0.01)
    s.step()  # unanswered
    s.published(0.02)
    s.answer(0.023)
    assert (s.answered, s.missed) == (2, 1)
    median, p99, worst = s.take_latencies_us()
    assert median == pytest.approx(2000.0) and 2000.0 < p99 <= 3000.0
    assert worst == pytest.approx(3000.0)
    assert all(math.isnan(x) for x in s.take_latencies_us())


def test_command_check_takes_one_finite_entry_per_joint_and_counts_the_rest():
    c = CommandCheck(('a', 'b', 'c'))
    tau, why = c.check([1, 2.5, -3])
    assert why is None and tau.dtype == float and tau.tolist() == [1.0, 2.5, -3.0]
    for data, reason, text in (
            ([], 'empty', 'no entries, expected 3 (joints a, b, c)'),
            ([1.0, 2.0], 'wrong_length', '2 entries, expected 3 (joints a, b, c)'),
            ([1.0, math.nan, math.inf], 'nonfinite', 'data[1] is nan, data[2] is inf')):
        assert c.check(data) == (None, reason)
        assert c.last_rejection == 'rejected command: ' + text
    assert c.check([0.0, 0.0]) == (None, 'wrong_length')
    assert c.rejected == {'nonfinite': 1, 'wrong_length': 2, 'empty': 1}


def test_listener_wait_starts_once_they_have_been_there_for_the_window():
    asked = []

    def count(n):
        return lambda: asked.append(n) or n
    w = ListenerWait(needed=2, window=0.5)
    assert not w.ready(count(1), 0.0)
    assert not w.ready(count(2), 1.0)       # there from t = 1 s
    assert not w.ready(count(0), 1.4)       # not asked again once they were there
    assert w.ready(count(0), 1.5)
    assert asked == [1, 2]
    w.restart()
    assert not w.ready(count(2), 2.0) and w.ready(count(2), 2.5)
    assert ListenerWait(needed=0, window=9.0).ready(count(0), 0.0)


def _snapshot(k, **changes):
    base = dict(q=np.zeros(3), qd=np.zeros(3), t=0.01 * k, step_count=k,
                applied_effort=np.zeros(3), last_command=None,
                rejected={'nonfinite': 0, 'wrong_length': 0, 'empty': 0}, last_rejection='',
                ignored={'stale': 0, 'untagged': 0, 'waiting': 0, 'not_awaited': 0},
                command_timeouts=0, watchdog_ok=True, endstop_hits=np.zeros(3, np.int64),
                done=False, fault='', command_publishers=1, episode_wall_time=math.nan)
    base.update(changes)
    return SimStatus(**base)


def test_diagnostics_name_what_happened_in_the_period_and_rate_it():
    loop = LoopFigures(answered=5, missed=1, latencies_us=(200.0, 900.0, 1000.0),
                       steps_skipped=None, ever_commanded=True)
    d = Diagnostics('realtime', ('j1', 'j2', 'j3'), dt=0.01, now=0.0)
    level, message, values = d.report(_snapshot(50), loop, 'native', now=1.0)
    assert (level, message) == (OK, 'running')
    assert values['real_time_factor'] == '0.500' and values['steps'] == '50'
    assert 'steps_skipped' not in values and values['endstop_hits.j2'] == '0'
    # a rejection and a timeout in the period: WARN naming both; not repeated in the next
    rejected = {'nonfinite': 2, 'wrong_length': 0, 'empty': 0}
    s = _snapshot(150, rejected=rejected, last_rejection='rejected command: data[0] is nan',
                  command_timeouts=1)
    level, message, values = d.report(s, loop, 'native', now=2.0)
    assert level == WARN and values['real_time_factor'] == '1.000'
    assert message == ('command timeout in the last period; 2 rejected (nonfinite) in the last '
                       'period: rejected command: data[0] is nan')
    level, message, _ = d.report(_snapshot(250, rejected=rejected, command_timeouts=1), loop,
                                 'native', now=3.0)
    assert (level, message) == (OK, 'running')
    # errors before problems; a reset in between counts the steps since it
    s = _snapshot(20, fault='step 21 would leave the faithful range: x', command_publishers=2,
                  watchdog_ok=False, rejected=rejected, command_timeouts=1)
    never = LoopFigures(answered=0, missed=0, latencies_us=(math.nan,) * 3, steps_skipped=3,
                        ever_commanded=False)
    level, message, values = d.report(s, never, 'mujoco', now=4.0)
    assert level == ERROR and values['real_time_factor'] == '0.200'
    assert message.split('; ') == [
        'step 21 would leave the faithful range: x', '~/reset recovers',
        '2 publishers on /effort_controller/commands: the loop needs exactly one command source',
        'no command yet']
    assert values['engine'] == 'mujoco' and values['steps_skipped'] == '3'


# ------------------------------------------------------------------ faithful range
def test_rk4_amplification_at_the_limit():
    """The documented figures: RK4's exp(x) error at x = 0.5 and its stability limit."""
    x = faithful.MAX_RATE_STEP
    rk4 = 1 + x + x ** 2 / 2 + x ** 3 / 6 + x ** 4 / 24
    assert abs(math.exp(x) - rk4) / math.exp(x) == pytest.approx(1.7e-4, rel=0.05)
    edge = -2.785  # |R(x)| = 1 on the negative real axis
    assert abs(1 + edge + edge ** 2 / 2 + edge ** 3 / 6 + edge ** 4 / 24) == pytest.approx(
        1.0, abs=2e-3)


def _reference_step(q, qd, dt):
    def f(_, x):
        return np.concatenate([x[3:], forward_dynamics(x[:3], x[3:], np.zeros(3))])
    sol = solve_ivp(f, (0.0, dt), np.concatenate([q, qd]), method='DOP853', rtol=1e-12,
                    atol=1e-12)
    return sol.y[:3, -1], sol.y[3:, -1]


@pytest.mark.parametrize('v1, faithful_expected', [(20.0, True), (49.0, True), (300.0, False)])
def test_the_range_separates_what_one_rk4_step_follows(v1, faithful_expected):
    """Inside the range one 10 ms step agrees with a tight DOP853 solution; far outside the
    velocities are wrong by more than 1 %."""
    cfg = plant.PlantConfig(q_min=[-np.inf] * 3, q_max=[np.inf] * 3)
    q, qd = np.array([0.0, 0.2, 0.0]), np.array([v1, 0.0, 0.0])
    why = faithful.why_unfaithful(q, qd, 0.01, NOMINAL)
    assert (why is None) == faithful_expected, why
    got = plant.step(plant.PlantState.initial(q, qd), np.zeros(3), 0.01, cfg)[0]
    ref_q, ref_qd = _reference_step(q, qd, 0.01)
    err = np.max(np.abs(got.qd - ref_qd)) / np.max(np.abs(ref_qd))
    assert (err < 1e-3) == faithful_expected, err


def test_non_finite_and_huge_states_are_outside():
    h = 0.01
    assert 'non-finite' in faithful.why_unfaithful([math.nan, 0, 0], [0, 0, 0], h, NOMINAL)
    assert 'non-finite' in faithful.why_unfaithful([0, 0, 0], [0, -math.inf, 0], h, NOMINAL)
    assert 'above' in faithful.why_unfaithful([2e6, 0, 0], [0, 0, 0], h, NOMINAL)
    assert faithful.why_unfaithful([1e5, 0.2, 0.1], [1.0, 1.0, 1.0], h, NOMINAL) is None
    # The Coriolis rate: 2 a |l2 v2| / (J13 + a l2^2), worked out by hand at l2 = 0.2, v2 = 10.
    a, J13 = 0.32 + 4 * 0.32, 0.04624 + 0.02545 + 0.03616
    lam = 2 * a * 0.2 * 10.0 / (J13 + a * 0.04)
    assert faithful.rate([0, 0.2, 0], [0, 10.0, 0], NOMINAL) == pytest.approx(lam)
