"""The tuning cost: batched in-process episodes of the paper scenario, no ROS.

`TuningProblem(variant, scenarios, ...)` is a callable objective for ``woa``: candidates
X (P, dim) in the coordinates of ``SearchSpace.for_variant(variant)`` -> costs (P,).

One call decodes (and repairs) the whole population, builds ONE batched controller with
fields of shape (P, 1, ...) and runs ONE ``episode.run_episode`` against ONE batched plant
configuration of shape (1, S, 3) holding every scenario, so the episodes form a (P, S) batch.

Cost per candidate (paper Eq. 28 aggregated over the scenarios):

    J = agg_s f_s + chattering_weight * mean_s,j TV_sj

with f_s = sqrt(int sum_j e_j^2 dt) of scenario s (``metrics.cost``: joints summed, rad and m
mixed, as in the paper), agg = mean or max over the S scenarios, and TV_sj the total variation
sum_k |u_k - u_(k-1)| of the applied effort of joint j (``metrics.chattering``, at the control
period), averaged over scenarios and joints. chattering_weight = 0 (default) is the paper's
cost. Non-finite costs become +inf (they can never lead).

Scenarios (a list, or a comma-separated string, of these specs; plants always start at q = 0
and track the paper reference of design notes section 3 for ``duration`` s):

* ``nominal``: the Table 2 plant.
* ``corners``: the parameter-uncertainty box of Eq. 29-30 (+-4 %) at its 2 x 2 corners: all
  three masses scaled together by 0.96 or 1.04 and, independently, all three inertias by 0.96
  or 1.04 (4 plants: m-J-, m-J+, m+J-, m+J+). Scaling each of the six parameters separately
  would give 64 corners; but the dynamics depend on the masses only through a = m2 + 4 m3 and
  m3 and on the inertias only through J13 = J1 + J2 + J3, which are monotone in the common
  scales, so the 4 corners bound them.
* ``random:N``: N plants with each mass and inertia independently uniform within +-4 % of
  nominal, drawn from ``numpy.random.default_rng(seed)`` (rows of a (N, 6) draw: m1 m2 m3 J1 J2
  J3 scale factors), so a seed fixes them.
* ``disturbance``: the nominal plant with d(t) = A sin(omega t) added to every joint, A = 0.2
  N m on joint 1 and 0.5 N on joints 2 and 3, omega = 2 rad/s (DISTURBANCE_*). Reaching needs
  K_r > |d| (design notes section 4), so this scenario rewards a large enough fuzzy gain.

Parallelism: with ``workers`` > 1 the population is split into contiguous chunks
(``numpy.array_split``; at most one chunk per MIN_CHUNK candidates, so populations below
2 * MIN_CHUNK run in-process) that a persistent pool of forked processes evaluates side by
side. Every episode of a batch is computed element-wise, so a candidate's cost does not depend
on which other candidates share its batch: any ``workers`` gives exactly the costs of
workers=1 (tested bit for bit). The pool is created on first use and lives until ``close()``
(or the end of the process); workers ignore SIGINT, so Ctrl-C reaches only the parent, which
then discards the pool.

``workers=None`` (the default) is 'auto': up to min(2, cpu_count) workers, chosen by
measurement, because splitting only pays when the cores really run in parallel. An episode
step costs a fixed Python overhead (~150 us, a few dozen NumPy calls) plus a part that grows
with the batch, so two processes each running half the batch need two truly parallel cores to
win; on a machine whose two vCPUs share one core's throughput they are slower than one process
(measured here: see bench/bench_tune.py). Auto times the first eligible call in-process and the
second one on the pool, and keeps the faster (``self.mode`` says which and why). Timing decides
only where the arithmetic runs, never its result.
"""
from __future__ import annotations

import multiprocessing
import os
import signal
import time
import weakref
from dataclasses import dataclass

import numpy as np

from cylarm_controller_node import schema
from cylarm_sim_node.dynamics import NOMINAL, PlantParams
from cylarm_sim_node.plant import Disturbance, PlantConfig

from .episode import Scenario, run_costs
from .space import SearchSpace

UNCERTAINTY = 0.04  # Eq. 29-30: masses and inertias within +-4 % of nominal
DISTURBANCE_AMPLITUDE = (0.2, 0.5, 0.5)  # N m, N, N
DISTURBANCE_OMEGA = (2.0, 2.0, 2.0)  # rad/s
DISTURBANCE_PHASE = (0.0, 0.0, 0.0)  # rad
AGGREGATES = ('mean', 'max')
MIN_CHUNK = 4  # candidates per worker at least; smaller populations run in-process
DEFAULT_WORKERS = min(2, os.cpu_count() or 1)


@dataclass(frozen=True)
class PlantCase:
    """One plant scenario: scale factors of the masses and inertias, and a sine disturbance."""

    label: str
    m_scale: tuple = (1.0, 1.0, 1.0)
    J_scale: tuple = (1.0, 1.0, 1.0)
    sine_amplitude: tuple = (0.0, 0.0, 0.0)
    sine_omega: tuple = (0.0, 0.0, 0.0)
    sine_phase: tuple = (0.0, 0.0, 0.0)


def parse_scenarios(scenarios) -> list[str]:
    """'nominal,corners' or ['nominal', 'random:8'] -> a validated list of specs."""
    if isinstance(scenarios, str):
        scenarios = [s for s in scenarios.split(',')]
    specs = [s.strip() for s in scenarios if s.strip()]
    if not specs:
        raise ValueError('no scenario given')
    for s in specs:
        kind, _, arg = s.partition(':')
        if kind in ('nominal', 'corners', 'disturbance') and not arg:
            continue
        if kind == 'random':
            try:
                n = int(arg)
            except ValueError:
                n = 0
            if n >= 1:
                continue
            raise ValueError(f'scenario {s!r}: expected random:N with N >= 1')
        raise ValueError(f'unknown scenario {s!r}; expected nominal, corners, random:N or '
                         f'disturbance')
    return specs


def plant_cases(scenarios, seed=0) -> list[PlantCase]:
    """The plant scenarios of the specs, in order (module docstring)."""
    cases = []
    lo, hi = 1.0 - UNCERTAINTY, 1.0 + UNCERTAINTY
    rng = np.random.default_rng(seed)
    for s in parse_scenarios(scenarios):
        kind, _, arg = s.partition(':')
        if kind == 'nominal':
            cases.append(PlantCase('nominal'))
        elif kind == 'corners':
            for ms in (lo, hi):
                for js in (lo, hi):
                    label = f"m{'-' if ms < 1 else '+'}4% J{'-' if js < 1 else '+'}4%"
                    cases.append(PlantCase(label, m_scale=(ms,) * 3, J_scale=(js,) * 3))
        elif kind == 'random':
            draws = rng.uniform(lo, hi, size=(int(arg), 6))
            for k, d in enumerate(draws):
                cases.append(PlantCase(f'random {k + 1}', m_scale=tuple(d[:3]),
                                       J_scale=tuple(d[3:])))
        else:  # disturbance
            cases.append(PlantCase('disturbance', sine_amplitude=DISTURBANCE_AMPLITUDE,
                                   sine_omega=DISTURBANCE_OMEGA, sine_phase=DISTURBANCE_PHASE))
    return cases


def batched_plant(cases) -> PlantConfig:
    """ONE PlantConfig whose fields have shape (1, S, 3), scenario s = cases[s]."""
    def field(name):
        return np.array([getattr(c, name) for c in cases], dtype=float)[None]
    params = PlantParams(m=NOMINAL.m * field('m_scale'), J=NOMINAL.J * field('J_scale'),
                         g=NOMINAL.g)
    dist = Disturbance(sine_amplitude=field('sine_amplitude'), sine_omega=field('sine_omega'),
                       sine_phase=field('sine_phase'))
    return PlantConfig(params=params, disturbance=dist)


# ---------------------------------------------------------------------------------------------
# The pool: workers inherit the problem at fork time; only candidate chunks and costs travel.

_WORKER_PROBLEM = None


def _worker_init(problem):
    global _WORKER_PROBLEM
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's business
    _WORKER_PROBLEM = problem


def _worker_eval(X):
    return _WORKER_PROBLEM._evaluate_batch(X)


def _terminate(pool):
    pool.terminate()
    pool.join()


class TuningProblem:
    """Objective X (P, dim) -> costs (P,) for WOA (module docstring)."""

    def __init__(self, variant: str = 'ot2fsmc', scenarios='nominal', aggregate: str = 'mean',
                 chattering_weight: float = 0.0, duration: float = 20.0, seed: int = 0,
                 workers: int | None = None, base_values: dict | None = None,
                 min_chunk: int = MIN_CHUNK):
        if aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {', '.join(AGGREGATES)}, got {aggregate!r}")
        if not (np.isfinite(chattering_weight) and chattering_weight >= 0):
            raise ValueError('chattering_weight must be finite and >= 0')
        if not duration > 0:
            raise ValueError('duration must be > 0')
        self.variant = variant
        self.space = SearchSpace.for_variant(variant)
        self.scenarios = parse_scenarios(scenarios)
        self.aggregate = aggregate
        self.chattering_weight = float(chattering_weight)
        self.duration = float(duration)
        self.seed = int(seed)
        self.auto = workers is None
        self.workers = DEFAULT_WORKERS if workers is None else max(1, int(workers))
        # auto: None until decided; then 'pool' or 'serial' (see the module docstring)
        self._auto_times: dict = {}
        self.mode = 'auto (undecided)' if self.auto and self.workers > 1 else (
            f'{self.workers} workers' if self.workers > 1 else 'in-process')
        self.min_chunk = max(1, int(min_chunk))
        # The untuned defaults: for ot2fsmc not its shipped (tuned) file, so a re-run reproduces it.
        base = (schema.defaults(variant, preset=False) if base_values is None
                else dict(base_values))
        base['variant'] = variant
        reasons = schema.validate(base)
        if reasons:
            raise ValueError('invalid base parameter set: ' + '; '.join(reasons))
        self.base_values = base
        self.cases = plant_cases(self.scenarios, self.seed)
        self.plant = batched_plant(self.cases)
        self.scenario = Scenario(duration=self.duration, plant=self.plant)
        self.evaluations = 0
        self._pool = None
        self._finalizer = None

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

    def _chunks(self, P: int) -> int:
        return max(1, min(self.workers, P // self.min_chunk))

    def evaluate(self, X) -> dict:
        """Costs and their parts: 'cost' (P,), 'scenario_cost' (P, S), 'chattering' (P, S, 3)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.ndim != 2 or X.shape[1] != self.space.dim:
            raise ValueError(f'expected X of shape (P, {self.space.dim}), got {X.shape}')
        n = self._chunks(X.shape[0])
        probe = None
        if n > 1 and self.auto:
            if 'serial' not in self._auto_times:
                probe, n = 'serial', 1
            elif 'pool' not in self._auto_times:
                probe = 'pool'
                self._ensure_pool()  # start-up is not part of the measured evaluation
            elif self._auto_times['pool'] >= self._auto_times['serial']:
                n = 1
        t0 = time.perf_counter()
        if n == 1:
            cost, chat = self._evaluate_batch(X)
        else:
            parts = self._map(np.array_split(X, n))
            cost = np.concatenate([c for c, _ in parts])
            chat = np.concatenate([t for _, t in parts])
        if probe is not None:
            self._auto_times[probe] = (time.perf_counter() - t0) / X.shape[0]
            if probe == 'pool':
                self._decide()
        agg = cost.mean(axis=1) if self.aggregate == 'mean' else cost.max(axis=1)
        total = agg + self.chattering_weight * chat.mean(axis=(1, 2)) if self.chattering_weight \
            else agg
        total = np.where(np.isfinite(total), total, np.inf)
        self.evaluations += X.shape[0]
        return {'cost': total, 'scenario_cost': cost, 'chattering': chat}

    def __call__(self, X) -> np.ndarray:
        return self.evaluate(X)['cost']

    # -----------------------------------------------------------------------------------------

    def _decide(self):
        ts, tp = self._auto_times['serial'], self._auto_times['pool']
        use_pool = tp < ts
        self.mode = (f"auto: {self.workers if use_pool else 1} worker"
                     f"{'s' if use_pool else ''} ({self.workers} workers {1e3 * tp:.1f} ms vs "
                     f"in-process {1e3 * ts:.1f} ms per candidate)")
        if not use_pool:
            self.close()

    def _ensure_pool(self):
        if self._pool is None:
            ctx = multiprocessing.get_context('fork')
            self._pool = ctx.Pool(self.workers, initializer=_worker_init, initargs=(self,))
            self._finalizer = weakref.finalize(self, _terminate, self._pool)

    def _map(self, chunks):
        self._ensure_pool()
        try:
            return self._pool.map_async(_worker_eval, chunks).get()
        except BaseException:
            self.close()  # a Ctrl-C or a worker error leaves the pool in an unknown state
            raise

    def close(self):
        """Stop the worker pool (if any); the problem stays usable and restarts it on demand."""
        if self._finalizer is not None:
            self._finalizer()
        self._pool = None
        self._finalizer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __getstate__(self):  # the pool does not travel (forked workers never pickle it)
        state = dict(self.__dict__)
        state['_pool'] = None
        state['_finalizer'] = None
        return state

    def describe(self) -> str:
        plants = f"{self.n_scenarios} plant{'s' if self.n_scenarios != 1 else ''}"
        return (f"variant {self.variant}, scenarios {','.join(self.scenarios)} ({plants}), "
                f"aggregate {self.aggregate}, chattering weight {self.chattering_weight:g}, "
                f"{self.duration:g} s episodes")
