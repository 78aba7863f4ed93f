"""The simulator's protocols and statistics as plain classes (no ROS, no clock of their own):
the lock-step handshake and command/state correlation, the commands' validation, the real-time
command watchdog and the real-time answer statistics. sim_node.py wires them to timers and
topics; msgs_docs/README.md describes the behaviour.
"""
from __future__ import annotations

import numpy as np

from cylarm_common.arrays import all_finite

IGNORE_REASONS = ('stale', 'untagged', 'waiting', 'not_awaited')
REJECT_REASONS = ('nonfinite', 'wrong_length', 'empty')



class ListenerWait:
    """Real-time mode: the episode starts once the state topic has had `needed` subscribers
    for `window` s (a state published before a subscriber has matched this publisher never
    reaches it, and this side may count it first: discovery is not symmetric)."""

    def __init__(self, needed: int, window: float):
        self.needed, self.window = needed, window
        self.since = None  # when the `needed` subscribers were first there

    def restart(self) -> None:
        self.since = None

    def ready(self, subscribers, now: float) -> bool:
        """`subscribers()` counts them (asked only until they are there)."""
        if self.needed == 0:
            return True
        if self.since is None:
            if subscribers() < self.needed:
                return False
            self.since = now
        return now - self.since >= self.window

class CommandCheck:
    """Which effort commands the simulator takes: one finite entry per joint. Rejections are
    counted by reason (REJECT_REASONS); `last_rejection` says what the last one was."""

    def __init__(self, joints):
        self.joints = tuple(joints)
        self.rejected = dict.fromkeys(REJECT_REASONS, 0)
        self.last_rejection = ''

    def check(self, data) -> tuple:
        """(tau, None) for a command it takes, else (None, reason) with the count and text."""
        n, expected = len(data), len(self.joints)
        named = f"expected {expected} (joints {', '.join(self.joints)})"
        if n == 0:
            return self._reject('empty', f'rejected command: no entries, {named}')
        if n != expected:
            return self._reject('wrong_length', f'rejected command: {n} entries, {named}')
        tau = np.array(data, dtype=float)
        if not all_finite(tau):
            bad = ', '.join(f'data[{i}] is {tau[i]}' for i in np.flatnonzero(~np.isfinite(tau)))
            return self._reject('nonfinite', f'rejected command: {bad}')
        return tau, None

    def _reject(self, reason: str, text: str) -> tuple:
        self.rejected[reason] += 1
        self.last_rejection = text
        return None, reason


class Lockstep:
    """Which command steps which state.

    Phases: 'discovery' (state re-sent until a controller answers and enough listeners are
    matched), 'sync' (the answers to the re-sent copies drain, and listeners the simulator
    has matched finish matching it: then the state goes out once more),
    'running', 'done' (duration reached) and 'fault' (the state left the faithful range).
    A tagged command steps only the state whose stamp it names, so duplicates, late answers
    and a second controller never step twice. Untagged commands are taken as before while no
    tagged one was seen, and refused ('untagged') from the first tagged one on.
    """

    def __init__(self, sync_window: bool, min_subscribers: int = 0):
        self.sync_window = sync_window
        self.min_subscribers = min_subscribers
        self.ignored = dict.fromkeys(IGNORE_REASONS, 0)
        self.tagged = False
        self.restart()

    def restart(self, stamp_ns: int | None = 0):
        self.phase = 'discovery'
        self.stamp_ns = stamp_ns
        self._steps_at_tick = None

    def published(self, stamp_ns: int):
        """The state stamped `stamp_ns` is now the one awaiting an answer."""
        self.stamp_ns = stamp_ns

    def on_command(self, tag: int | None, subscribers: int) -> str:
        """'step', 'sync' (start the sync window) or an ignore reason, for a valid command
        carrying `tag` (None: untagged) while the state topic has `subscribers`."""
        if tag is not None:
            self.tagged = True
            if tag != self.stamp_ns:
                return self._ignore('stale')
        elif self.tagged:
            return self._ignore('untagged')
        if self.phase == 'running':
            return self._step()
        if self.phase != 'discovery':
            return self._ignore('not_awaited')
        if subscribers < self.min_subscribers:
            return self._ignore('waiting')
        if self.sync_window:
            self.phase = 'sync'
            self._ignore('not_awaited')
            return 'sync'
        self.phase = 'running'
        return self._step()

    @property
    def counts_subscribers(self) -> bool:
        """Whether the next on_command looks at `subscribers` (only before the episode starts:
        the caller may skip asking the graph otherwise)."""
        return self.phase == 'discovery'

    def _step(self) -> str:
        self.stamp_ns = None  # answered: nothing more steps until the next state is out
        return 'step'

    def _ignore(self, reason: str) -> str:
        self.ignored[reason] += 1
        return reason

    def sync_over(self) -> bool:
        """End of the sync window: True if the current state is to be published again."""
        if self.phase != 'sync':
            return False
        self.phase = 'running'
        return True

    def end(self, phase: str):
        self.phase = phase

    def republish_due(self, steps: int) -> bool:
        """Called every republish period: True if no step was made since the last call (a
        controller that (re)appears then gets the current state within one period)."""
        stalled = self._steps_at_tick is None or steps == self._steps_at_tick
        self._steps_at_tick = steps
        return stalled and self.phase in ('discovery', 'running')


class CommandWatchdog:
    """Real-time mode: without a valid command for `timeout` s the effort is zero."""

    def __init__(self, timeout: float):
        self.timeout = timeout
        self.ok = False  # 'timeout' until the first command
        self.timeouts = 0
        self.last = None  # time of the last valid command

    def command(self, now: float) -> bool:
        """A valid command at `now`; True if it ends a timeout."""
        self.last = now
        resumed = not self.ok
        self.ok = True
        return resumed

    def check(self, now: float) -> bool:
        """True if the timeout starts now."""
        if self.last is not None and now - self.last <= self.timeout:
            return False
        started = self.ok
        if started:
            self.ok = False
            self.timeouts += 1
        return started


class AnswerStats:
    """Real-time mode: was each state answered before the next step, and how fast."""

    def __init__(self):
        self.answered = self.missed = 0
        self._published_at = None
        self._latencies: list[float] = []

    def published(self, now: float):
        self._published_at = now

    def answer(self, now: float):
        if self._published_at is not None:
            self._latencies.append(now - self._published_at)
            self.answered += 1
            self._published_at = None

    def step(self):
        """The next step is due: the last state, if still unanswered, was missed."""
        if self._published_at is not None:
            self.missed += 1
            self._published_at = None

    def take_latencies_us(self) -> tuple[float, float, float]:
        """(median, p99, max) of the answer latencies since the last call, in us (nan if none)."""
        lat = np.array(self._latencies) * 1e6
        self._latencies = []
        if not lat.size:
            return float('nan'), float('nan'), float('nan')
        return float(np.median(lat)), float(np.percentile(lat, 99)), float(lat.max())
