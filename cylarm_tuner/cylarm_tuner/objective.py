"""The tuning cost: batched in-process episodes of the paper scenario, no ROS.

`TuningProblem(variant, scenarios, ...)` is a callable objective for ``woa``: candidates
X (P, dim) in the coordinates of ``SearchSpace.for_variant(variant)`` -> costs (P,).

One call decodes (and repairs) the whole population, builds ONE batched controller with
fields of shape (P, 1, ...) and runs ONE ``episode.run_costs`` (the compiled cost-only path)
against ONE batched plant configuration of shape (1, S, 3) holding every scenario, so the
episodes form a (P, S) batch.

Cost per candidate (paper Eq. 28 aggregated over the scenarios):

    J = agg_s f_s + chattering_weight * mean_s,j TV_sj

with f_s = sqrt(int sum_j e_j^2 dt) of scenario s (``metrics.cost``: joints summed, rad and m
mixed, as in the paper), agg = mean or max over the S scenarios, and TV_sj the total variation
sum_k |u_k - u_(k-1)| of the applied effort of joint j (``metrics.chattering``, at the control
period), averaged over scenarios and joints. chattering_weight = 0 (default) is the paper's
cost. Non-finite costs become +inf (they can never lead).

Scenarios: the names of ``scenarios.py`` (``--scenarios``; msgs_docs/scenarios.md lists them
with their parameters), each one or more plants.

Parallelism: one call evaluates its population in this process. Parallel work is the
campaign engine's (cylarm_tuner.engine: whole tunes as tasks on a Dask cluster, local or
remote). Every episode of a batch is computed element-wise, so a
candidate's cost does not depend on which other candidates share its batch: any split of a
population gives exactly the costs of the whole (tested bit for bit).
"""
from __future__ import annotations

import math

import numpy as np

from cylarm_controller_node import schema

from .episode import Scenario, run_costs
from .scenarios import batched_plant, parse_scenarios, plant_cases
from .space import SearchSpace

AGGREGATES = ('mean', 'max')


class TuningProblem:
    """Objective X (P, dim) -> costs (P,) for WOA (module docstring)."""

    def __init__(self, variant: str = 'ot2fsmc', scenarios='nominal', aggregate: str = 'mean',
                 chattering_weight: float = 0.0, duration: float = 20.0, seed: int = 0,
                 base_values: dict | None = None, cases: list | None = None):
        """``cases`` (PlantCase list) replaces the plants of ``scenarios`` (e.g. held-out
        plants that a tuning never saw)."""
        if aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {', '.join(AGGREGATES)}, got {aggregate!r}")
        if not (np.isfinite(chattering_weight) and chattering_weight >= 0):
            raise ValueError('chattering_weight must be finite and >= 0')
        dt = Scenario().dt
        if not (math.isfinite(duration) and duration >= dt):
            raise ValueError(f'duration must be finite and at least one control period '
                             f'({dt:g} s), got {duration:g}')
        self.space = SearchSpace.for_variant(variant)
        self.name = variant  # the variant or ablation tuned
        self.variant = self.space.variant  # the control law
        self.scenarios = parse_scenarios(scenarios) if cases is None else ['given']
        self.aggregate = aggregate
        self.chattering_weight = float(chattering_weight)
        self.duration = float(duration)
        self.seed = int(seed)
        # The untuned defaults: never a shipped (tuned) file, so a re-run reproduces it.
        base = (schema.defaults(self.variant, preset=False) if base_values is None
                else dict(base_values))
        base['variant'] = self.variant
        reasons = schema.validate(base)
        if reasons:
            raise ValueError('invalid base parameter set: ' + '; '.join(reasons))
        self.base_values = base
        self.cases = plant_cases(self.scenarios, self.seed) if cases is None else list(cases)
        self.plant = batched_plant(self.cases)
        self.scenario = Scenario(duration=self.duration, plant=self.plant)
        self.evaluations = 0

    # -----------------------------------------------------------------------------------------

    @property
    def labels(self) -> list[str]:
        return [c.label for c in self.cases]

    @property
    def n_scenarios(self) -> int:
        return len(self.cases)

    def values(self, X) -> dict:
        """Decoded (repaired) value dict of candidates X (P, dim), leading axis P."""
        return self.space.decode(np.atleast_2d(X), self.base_values)

    def _evaluate_batch(self, X) -> tuple[np.ndarray, np.ndarray]:
        """(cost (P, S), chattering (P, S, 3)) of candidates X, in this process."""
        values = self.values(X)
        for name in self.space.param_names:  # scenario axis: (P,) -> (P, 1), (P, n) -> (P, 1, n)
            v = np.asarray(values[name])
            values[name] = v[:, None] if v.ndim == 1 else v[:, None, :]
        # The cost-only compiled path: no trajectories are recorded.
        costs = run_costs(schema.controller_params(values), self.scenario)
        P, S = X.shape[0], self.n_scenarios
        cost = np.broadcast_to(costs.cost, (P, S))
        chat = np.broadcast_to(costs.chattering, (P, S, 3))
        return np.array(cost), np.array(chat)

    def evaluate(self, X) -> dict:
        """Costs and their parts: 'cost' (P,), 'scenario_cost' (P, S), 'chattering' (P, S, 3)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.ndim != 2 or X.shape[1] != self.space.dim:
            raise ValueError(f'expected X of shape (P, {self.space.dim}), got {X.shape}')
        cost, chat = self._evaluate_batch(X)
        agg = cost.mean(axis=1) if self.aggregate == 'mean' else cost.max(axis=1)
        total = agg + self.chattering_weight * chat.mean(axis=(1, 2)) if self.chattering_weight \
            else agg
        total = np.where(np.isfinite(total), total, np.inf)
        self.evaluations += X.shape[0]
        return {'cost': total, 'scenario_cost': cost, 'chattering': chat}

    def __call__(self, X) -> np.ndarray:
        return self.evaluate(X)['cost']

    # -----------------------------------------------------------------------------------------

    def describe(self) -> str:
        plants = f"{self.n_scenarios} plant{'s' if self.n_scenarios != 1 else ''}"
        return (f"variant {self.name}, scenarios {','.join(self.scenarios)} ({plants}), "
                f"aggregate {self.aggregate}, chattering weight {self.chattering_weight:g}, "
                f"{self.duration:g} s episodes")
