"""Progress of a long run on stderr: elapsed time and ETA, one updating line on a terminal."""
from __future__ import annotations

import math
import sys
import time


def hms(s: float) -> str:
    """Seconds as m:ss or h:mm:ss ('?' if not finite), for progress lines."""
    if not math.isfinite(s):
        return '?'
    s = int(round(s))
    if s >= 3600:
        return f'{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}'
    return f'{s // 60}:{s % 60:02d}'


class Progress:
    """Iteration i/N, best cost, evaluations/s, elapsed, ETA: one updating line on a TTY, one
    line every few iterations otherwise."""

    def __init__(self, total: int, population: int, start_t: int, quiet=False, stream=None):
        self.total, self.population, self.start_t = total, population, start_t
        self.quiet = quiet
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.every = max(1, total // 20)
        self.t0 = time.perf_counter()
        self._open = False

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def update(self, state):
        """After an iteration: `state` has t, iterations and leader_cost (a woa.WOAState)."""
        if self.quiet:
            return
        done = state.t - self.start_t
        el = self.elapsed()
        rate = done * self.population / el if el > 0 else float('nan')
        eta = (state.iterations - state.t) * el / done if done else float('nan')
        line = (f'iteration {state.t}/{state.iterations}  best {state.leader_cost:.6g}  '
                f'{rate:.1f} eval/s  elapsed {hms(el)}  ETA {hms(eta)}')
        if self.tty:
            self.stream.write('\r' + line + '\x1b[K')
            self._open = True
            if state.t >= state.iterations:
                self.finish()
        elif state.t % self.every == 0 or state.t >= state.iterations:
            self.stream.write(line + '\n')
        self.stream.flush()

    def finish(self):
        if self._open:
            self.stream.write('\n')
            self.stream.flush()
            self._open = False

    def say(self, msg: str):
        if not self.quiet:
            self.finish()
            self.stream.write(msg + '\n')
            self.stream.flush()
