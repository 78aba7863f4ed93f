"""Text tables: fixed-width for the terminal or markdown for reports (`render`), and the
episode metrics table, one row per controller (`metrics_table`)."""
from __future__ import annotations

import numpy as np

from .metrics import Metrics

def _f(v, fmt) -> str:
    """A figure, or n/a where it is undefined (nan: a steady state the run never reached)."""
    return 'n/a' if np.isnan(v) else format(float(v), fmt)


def _j(x, fmt) -> str:
    x = np.asarray(x, dtype=float).reshape(-1)
    return 'n/a' if np.isnan(x).all() else '/'.join(_f(v, fmt) for v in x)


COLUMNS = (
    ('f', lambda m: format(float(m.cost), '.4f')),
    ('f_transient', lambda m: format(float(m.cost_transient), '.4f')),
    ('f_steady', lambda m: _f(m.cost_steady, '.2e')),
    ('RMSE q1/q2/q3', lambda m: _j(m.rmse, '.2e')),
    ('max|e| ss q1/q2/q3', lambda m: _j(m.max_error_steady, '.1e')),
    ('chattering TV', lambda m: _j(m.chattering, '.0f')),
    ('energy net', lambda m: _j(m.energy_net, '.2f')),
    ('saturated %', lambda m: _j(100 * np.asarray(m.saturated), '.1f')),
    ('end-stop hits', lambda m: _j(m.endstop_hits, 'g')),
)


def render(header: list[str], rows: list[list[str]], markdown: bool = False) -> str:
    """A table of string cells: fixed-width columns under a dashed rule, or markdown."""
    if markdown:
        lines = [header, ['---'] * len(header)] + rows
        return '\n'.join('| ' + ' | '.join(c.replace('|', '\\|') for c in r) + ' |'
                         for r in lines)
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    line = lambda cells: '  '.join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()  # noqa: E731
    return '\n'.join([line(header), line(['-' * w for w in widths])] + [line(r) for r in rows])


def metrics_table(rows: dict[str, Metrics], markdown: bool = False) -> str:
    """Rows keyed by label, columns as COLUMNS."""
    body = [[label] + [fn(m) for _, fn in COLUMNS] for label, m in rows.items()]
    return render(['controller'] + [c[0] for c in COLUMNS], body, markdown)
