"""Plain-text tables of episode metrics, one row per controller."""
from __future__ import annotations

import numpy as np

from .metrics import Metrics

JOINTS = ('q1', 'q2', 'q3')


def _j(x, fmt) -> str:
    return '/'.join(format(float(v), fmt) for v in np.asarray(x).reshape(-1))


COLUMNS = (
    ('f', lambda m: format(float(m.cost), '.4f')),
    ('f_transient', lambda m: format(float(m.cost_transient), '.4f')),
    ('f_steady', lambda m: format(float(m.cost_steady), '.2e')),
    ('RMSE q1/q2/q3', lambda m: _j(m.rmse, '.2e')),
    ('max|e| ss q1/q2/q3', lambda m: _j(m.max_error_steady, '.1e')),
    ('chattering TV', lambda m: _j(m.chattering, '.0f')),
    ('energy net', lambda m: _j(m.energy_net, '.2f')),
    ('saturated %', lambda m: _j(100 * np.asarray(m.saturated), '.1f')),
    ('end-stop hits', lambda m: _j(m.endstop_hits, 'g')),
)


def metrics_table(rows: dict[str, Metrics]) -> str:
    """A fixed-width table: rows keyed by label, columns as COLUMNS."""
    header = ['controller'] + [c[0] for c in COLUMNS]
    body = [[label] + [fn(m) for _, fn in COLUMNS] for label, m in rows.items()]
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]
    line = lambda cells: '  '.join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()  # noqa: E731
    return '\n'.join([line(header), line(['-' * w for w in widths])] + [line(r) for r in body])
