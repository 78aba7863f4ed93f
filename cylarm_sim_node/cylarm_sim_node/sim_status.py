"""What the simulator reports about itself: its snapshot (SimStatus, for tests and tools) and
the diagnostic of each period built from two snapshots (Diagnostics: level, message and the key
values of msgs_docs/README.md, "Diagnostics"). Plain classes, testable without ROS; the node
turns the result into a diagnostic_msgs/DiagnosticStatus."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cylarm_common.interface import COMMAND_TOPIC

from .lockstep import IGNORE_REASONS, REJECT_REASONS
OK, WARN, ERROR = 0, 1, 2  # the levels of diagnostic_msgs/DiagnosticStatus


@dataclass(frozen=True)
class SimStatus:
    """One snapshot of the simulator, for tests and tools (copies, safe to keep)."""

    q: np.ndarray
    qd: np.ndarray
    t: float
    step_count: int
    applied_effort: np.ndarray
    last_command: np.ndarray | None
    rejected: dict
    last_rejection: str
    ignored: dict
    command_timeouts: int
    watchdog_ok: bool
    endstop_hits: np.ndarray
    done: bool
    fault: str  # why the state left the faithful range ('' if it did not)
    command_publishers: int
    episode_wall_time: float  # wall seconds from state 0 to the end of the episode (nan before)

    @property
    def ignored_commands(self) -> int:
        return sum(self.ignored.values())


@dataclass(frozen=True)
class LoopFigures:
    """What the node's loop measured besides the snapshot: answered and missed real-time
    periods, answer latencies (median, p99, max in us), steps the ticker skipped (None when
    no ticker steps) and whether any command ever arrived."""

    answered: int
    missed: int
    latencies_us: tuple
    steps_skipped: int | None
    ever_commanded: bool


class Diagnostics:
    """The diagnostic of each period: errors, then problems since the previous one, then the
    values; the real-time factor is the simulated time stepped over the wall time between two
    calls."""

    def __init__(self, mode: str, joints, dt: float, now: float):
        self.mode, self.joints, self.dt = mode, tuple(joints), dt
        self.rtf = float('nan')
        self._mark = (now, 0, dict.fromkeys(REJECT_REASONS, 0), 0, 0)

    def report(self, s: SimStatus, loop: LoopFigures, engine: str, now: float):
        """(level, message, values) for snapshot `s` taken at wall time `now`."""
        wall0, k0, rejected0, timeouts0, untagged0 = self._mark
        steps = s.step_count - k0 if s.step_count >= k0 else s.step_count  # a reset between
        if now > wall0:
            self.rtf = steps * self.dt / (now - wall0)
        untagged = s.ignored['untagged']
        self._mark = (now, s.step_count, dict(s.rejected), s.command_timeouts, untagged)
        new_rejections = {r: s.rejected[r] - rejected0[r] for r in REJECT_REASONS}
        errors, problems = [], []
        if s.fault:
            errors.append(s.fault + '; ~/reset recovers')
        if s.command_publishers > 1:
            errors.append(f'{s.command_publishers} publishers on {COMMAND_TOPIC}: the loop '
                          'needs exactly one command source')
        if not s.watchdog_ok:
            problems.append('command timeout, zero effort' if loop.ever_commanded
                            else 'no command yet')
        elif s.command_timeouts > timeouts0:
            problems.append('command timeout in the last period')
        if any(new_rejections.values()):
            problems.append(', '.join(f'{n} rejected ({r})' for r, n in new_rejections.items()
                                      if n) + f' in the last period: {s.last_rejection}')
        if untagged > untagged0:
            problems.append(f'{untagged - untagged0} untagged commands ignored in the last '
                            'period (another command source)')
        level = ERROR if errors else WARN if problems else OK
        message = '; '.join(errors + problems) if errors or problems else (
            'episode complete' if s.done else 'running')
        values = {
            'mode': self.mode,
            'engine': engine,
            'sim_time': f'{s.t:.6f}',
            'steps': str(s.step_count),
            'done': str(s.done).lower(),
            'fault': s.fault,
            'rejected_nonfinite': str(s.rejected['nonfinite']),
            'rejected_wrong_length': str(s.rejected['wrong_length']),
            'rejected_empty': str(s.rejected['empty']),
            'ignored_commands': str(s.ignored_commands),
        }
        values.update({f'ignored_{r}': str(s.ignored[r]) for r in IGNORE_REASONS})
        values.update({
            'command_publishers': str(s.command_publishers),
            'watchdog': 'ok' if s.watchdog_ok else 'timeout',
            'command_timeouts': str(s.command_timeouts),
            'periods_answered': str(loop.answered),
            'periods_missed': str(loop.missed),
        })
        for name, hits in zip(self.joints, s.endstop_hits):
            values[f'endstop_hits.{name}'] = str(int(hits))
        values['real_time_factor'] = f'{self.rtf:.3f}'
        values['episode_wall_time'] = f'{s.episode_wall_time:.6f}'
        median, p99, worst = loop.latencies_us
        values['answer_latency_median_us'] = f'{median:.0f}'
        values['answer_latency_p99_us'] = f'{p99:.0f}'
        values['answer_latency_max_us'] = f'{worst:.0f}'
        if loop.steps_skipped is not None:
            values['steps_skipped'] = str(loop.steps_skipped)
        return level, message, values
