"""A tool run without drawing its figures (a `python -c` program, or in this process), for
tests whose subject is not the figures: drawing them is most of the CPU time of a small report,
and every figure function has tests of its own (test_report, test_pareto_report, test_mujoco).
"""
import importlib

from stops import RUN_MODULE

#: The functions that draw, each replaced by one that draws nothing and names no file.
DRAWING = (('cylarm_tuner.report_run', 'write_plots'),
           ('cylarm_tuner.engine_figures', 'write'),
           ('cylarm_tuner.campaign_report', 'write_campaign_plots'),
           ('cylarm_tuner.pareto_report', 'plot'))

#: Source to put first in a `python -c` program.
NO_FIGURES = 'import importlib\n' + ''.join(
    f"setattr(importlib.import_module('{module}'), '{name}', lambda *args: [])\n"
    for module, name in DRAWING)


def argv(python: str, module: str, *args: str) -> list[str]:
    """The command line that runs `module` with `args` under `python`, drawing nothing."""
    return [python, '-c', NO_FIGURES + RUN_MODULE, module, *args]


def off(monkeypatch) -> None:
    """The same replacement in this process, for a test that calls a tool's main() itself."""
    for module, name in DRAWING:
        monkeypatch.setattr(importlib.import_module(module), name, lambda *args: [])
