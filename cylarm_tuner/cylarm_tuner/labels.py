"""Display names: of a parameter set by its variant, and of a campaign report's rows."""
from __future__ import annotations

#: A variant's shipped parameter set (the report's tables, verdicts and figures).
LAW_LABELS = {'smc': 'SMC', 't1fsmc': 'T1-FSMC', 't2fsmc': 'T2-FSMC', 'ot2fsmc': 'OT2-FSMC'}
#: A campaign variant's tuned sets (the campaign report's rows).
TUNED_LABELS = {'smc': 'SMC tuned', 't1fsmc': 'T1-FSMC tuned',
                't2fsmc': 'OT2-FSMC (T2-FSMC tuned)', 'ot2fsmc': 'OT2-FSMC (ot2fsmc tuned)',
                't1fsmc-surface': 'T1-FSMC surface only', 't2fsmc-surface': 'T2-FSMC surface only',
                'ot2fsmc-surface': 'OT2-FSMC surface only'}


def row_label(name: str) -> str:
    """Display name of a campaign report row: a campaign variant, or '<law> untuned'."""
    law, _, untuned = name.partition(' ')
    return f'{LAW_LABELS[law]} untuned' if untuned else TUNED_LABELS.get(name, name)
