"""The simulations of the comparison report: what a report run does (Settings), the plants it
runs on (the nominal plant, the +-4 % corners of Eq. 29-30, a Monte Carlo with a random sine
disturbance per plant) and its episodes (Results). No files, no figures, no options.

The Monte Carlo: each of the six masses and inertias independently uniform within +-4 %
(``scenarios.plant_cases('random:N', seed)``) and, on every joint j, d_j(t) = A_j sin(w_j t +
phi_j) with A_j uniform in [0, 0.3] (N m on joint 1, N on joints 2-3), w_j uniform in
[0.5, 5] rad/s and phi_j uniform in [0, 2 pi), drawn per plant from
numpy.random.default_rng([1, seed]) (one (N, 9) draw, so the first n plants of N are the n
plants of a smaller run with the same seed).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from cylarm_controller_node import schema
from cylarm_controller_node.laws import VARIANTS

from .episode import Episode, Scenario, run_episode
from .metrics import DEFAULT_SETTLE_TIME
from .scenarios import PlantCase, batched_plant, plant_cases

PROG = 'python -m cylarm_tuner.report'  # the report executable, as its files name it
DEFAULT_OUT_DIR = 'out/report'
DEFAULT_SAMPLES = 200
DEFAULT_DURATION = 20.0  # s, the paper's horizon (Eq. 28)

#: Monte Carlo disturbance (module docstring): d_j = A_j sin(w_j t + phi_j) per joint.
DISTURBANCE_MAX_AMPLITUDE = 0.3  # N m (joint 1), N (joints 2, 3)
DISTURBANCE_OMEGA_RANGE = (0.5, 5.0)  # rad/s, w_j drawn uniformly in it
DISTURBANCE_STREAM = 1  # the disturbance rng is default_rng([DISTURBANCE_STREAM, seed])


# ---------------------------------------------------------------------------------------------
# Settings

@dataclass(frozen=True)
class Settings:
    """What a report run does (the CLI options, resolved)."""

    out_dir: Path = Path(DEFAULT_OUT_DIR)
    samples: int = DEFAULT_SAMPLES
    seed: int = 0
    duration: float = DEFAULT_DURATION
    history: Path | None = None  # None: looked for (find_history)
    quick: bool = False
    command: str = PROG
    campaign: Path | None = None  # a campaign folder: campaign_report builds the report

    @property
    def settle_time(self) -> float:
        return min(DEFAULT_SETTLE_TIME, 0.5 * self.duration)


# ---------------------------------------------------------------------------------------------
# Plants

def deterministic_cases() -> list[PlantCase]:
    """The nominal plant, then the four +-4 % corners of Eq. 29-30 (no disturbance)."""
    return plant_cases('nominal,corners')


def monte_carlo_cases(n: int, seed: int = 0) -> list[PlantCase]:
    """N sampled plants (m, J uniform within +-4 %), each with its random sine disturbance."""
    plants = plant_cases(f'random:{int(n)}', seed)
    u = np.random.default_rng([DISTURBANCE_STREAM, int(seed)]).random((int(n), 9))
    amp = DISTURBANCE_MAX_AMPLITUDE * u[:, 0:3]
    lo, hi = DISTURBANCE_OMEGA_RANGE
    omega = lo + (hi - lo) * u[:, 3:6]
    phase = 2.0 * np.pi * u[:, 6:9]
    return [replace(c, label=f'mc {k + 1}', sine_amplitude=tuple(amp[k]),
                    sine_omega=tuple(omega[k]), sine_phase=tuple(phase[k]))
            for k, c in enumerate(plants)]


def disturbance_text() -> str:
    lo, hi = DISTURBANCE_OMEGA_RANGE
    return (f'd_j(t) = A_j sin(w_j t + phi_j) on every joint, A_j ~ U[0, '
            f'{DISTURBANCE_MAX_AMPLITUDE:g}] (N m, N, N), w_j ~ U[{lo:g}, {hi:g}] rad/s, '
            f'phi_j ~ U[0, 2 pi), per plant from numpy.random.default_rng([{DISTURBANCE_STREAM}, '
            f'seed])')


# ---------------------------------------------------------------------------------------------
# Simulation

def _first(ep: Episode) -> Episode:
    """The episode without the leading controller axis of length 1 (batch (1, S) -> (S,))."""
    parts = {f.name: getattr(ep, f.name) for f in fields(ep)}
    for name, v in parts.items():
        if name not in ('t', 'metrics'):
            parts[name] = v[0]
    parts['metrics'] = ep.metrics.item(0)
    return Episode(**parts)


def simulate(values: dict, cases: list[PlantCase], duration: float,
             settle_time: float = DEFAULT_SETTLE_TIME) -> Episode:
    """ONE batched episode of the parameter set `values` against every plant case: batch (S,)."""
    sc = Scenario(duration=duration, plant=batched_plant(cases), settle_time=settle_time)
    return _first(run_episode(schema.controller_params(values), sc))


@dataclass
class Results:
    """Everything simulated: per variant the nominal+corner episodes and the Monte Carlo metrics."""

    settings: Settings
    values: dict      # variant -> parameter set
    cases: list       # PlantCase: nominal, then the corners
    mc_cases: list    # PlantCase: the Monte Carlo plants
    episodes: dict    # variant -> Episode, batch (len(cases),); index 0 is nominal
    mc: dict          # variant -> Metrics, batch (len(mc_cases),)
    elapsed: float    # s of simulation


def simulate_cases(settings: Settings, variants=VARIANTS) -> Results:
    """Two batched episodes per variant: nominal + corners, and the Monte Carlo."""
    t0 = time.perf_counter()
    cases, mc_cases = deterministic_cases(), monte_carlo_cases(settings.samples, settings.seed)
    values = {v: schema.defaults(v) for v in variants}
    episodes, mc = {}, {}
    for v in variants:
        episodes[v] = simulate(values[v], cases, settings.duration, settings.settle_time)
        mc[v] = simulate(values[v], mc_cases, settings.duration, settings.settle_time).metrics
    return Results(settings, values, cases, mc_cases, episodes, mc, time.perf_counter() - t0)
