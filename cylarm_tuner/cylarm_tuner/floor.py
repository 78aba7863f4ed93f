"""The floor of f (Eq. 28) on the paper scenario: a certified lower bound and an achievable f.

A lower bound that no controller can beat, and an achievable f from optimal control of the real
plant (issue 20, item 1), written to one JSON file:

    python -m cylarm_tuner.floor --out docs/report/floor.json [--window 1.0] [--duration 20]
        [--tol 1e-10] [--max-iter 3000]

Scenario: episode.Scenario() (the paper reference, q0 = qd0 = 0, dt = 0.01 s, the plant's
+-limits.effort clip and end stops, the plant's disturbance: none in the paper scenario; a
disturbance would widen the effort interval below by its bound), nominal plant, one RK4 step
per period (plant.py). f^2 = sum_j ISE_j with ISE_j = sum_{k<K} e_j(t_k)^2 dt, e_k sampled
before the effort of period k is applied (metrics.compute).

Lower bound (docs/design.md, "The floor of f"). A relaxation of the real problem, solved to
optimality per joint and certified:

1. Reachability. From q0, qd0 and any effort in the box, interval arithmetic (outward rounded)
   through the plant's RK4 step and end stops encloses, at every period k, every stage of every
   admissible trajectory, hence the interval [lo_kj, hi_kj] of joint j's four stage
   accelerations. Joint j's update over period k is exactly
   x_{k+1} = x_k + dt v_k + dt^2/2 alpha_k, v_{k+1} = v_k + dt beta_k with alpha_k, beta_k
   weighted means of the stage accelerations (RK4), so both lie in [lo_kj, hi_kj]. Joint 3's
   stages are all tau3/m3 + g (no coupling), so alpha = beta there: its relaxation is exact.
2. Per joint, "double integrator, alpha_k and beta_k free in [lo_kj, hi_kj], minimise the
   sampled ISE over the first n_j samples" contains the real joint j (as long as it does not
   touch an end stop, 3.), so its minimum bounds ISE_j; the joints decouple (the intervals hold
   for any trajectory of the others), so the sum bounds f^2. n_j runs while the intervals are
   finite (joints 1-2: the plant lets joint 1 spin up and fling joint 2, so their intervals grow
   quickly) and up to --window.
3. End stops: a trajectory whose first contact of joint j is at sample k* follows the
   relaxation before it; its ISE_j is at least the minimum over the relaxation of the samples
   before k*, plus the clipped sample's, subject to the raw position reaching the stop
   (Lagrangian dual bound). Joint j's bound is the smaller of the no-contact and contact cases.
4. Each convex QP is solved by CasADi's qrqp, then certified by convexity: for a feasible z
   and the gradient g there, f(z') >= f(z) + min over the box of g (z' - z), closed form. The
   bound reported is that certified value, so an inexact solve can only weaken it.

Achievable f: direct multiple shooting of the same RK4 step (CasADi, IPOPT), effort held over
each period within the limits, positions kept inside the end stops; the optimal effort
sequence is then replayed through the project's own plant (episode.replay), and its f must
agree with CasADi's within 1e-9.
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports below exits 0
    from cylarm_common.exits import exit_on_signals
    exit_on_signals('floor: stopped before it started; nothing written')

import sys
import time

import numpy as np

from cylarm_common.exits import EXIT_FAILED, EXIT_OK, NotedStop, noted

from .floor_bound import (DEFAULT_WINDOW, joint_floor, lower_bound,  # noqa: F401 (the API)
                          plant_constants, reach)
from .floor_ocp import optimal_control

FORMAT, VERSION = 'cylarm_tuner.floor', 1
REPLAY_TOL = 1e-9   # |f(replay) - f(CasADi)| allowed

# ------------------------------------------------------------------------------------------
# Figures for the report

#: The shipped parameter sets compared with the floor (cylarm_controller_node/config/*.yaml):
#: the tuned sets, and the untuned type-2 defaults for scale.
SHIPPED = ('smc', 't1fsmc', 'ot2fsmc', 't2fsmc')


def percent_above(fs: dict, floor_f: float, achievable_f: float) -> dict:
    """{name: {'f', 'above_floor_pct', 'above_achievable_pct'}} for the f of each name in `fs`
    (on the floor's scenario): 100 (f / floor - 1) and 100 (f / achievable - 1)."""
    if not (floor_f > 0 and achievable_f > 0):
        raise ValueError('the floor and the achievable f must be positive')
    return {name: {'f': float(f), 'above_floor_pct': 100.0 * (f / floor_f - 1.0),
                   'above_achievable_pct': 100.0 * (f / achievable_f - 1.0)}
            for name, f in fs.items()}


def shipped_costs(sc=None, variants=SHIPPED) -> dict:
    """f of each shipped parameter set on scenario `sc` (the project's episode code)."""
    from cylarm_controller_node import schema
    from .episode import Scenario, run_costs
    sc = Scenario() if sc is None else sc
    return {v: float(run_costs(schema.controller_params(schema.defaults(v)), sc).cost)
            for v in variants}


def load(path) -> dict:
    """A floor file written by this module (ValueError naming what is wrong)."""
    from .jsonio import load as load_json
    doc = load_json(path, 'a floor file')
    if doc.get('format') != FORMAT or doc.get('version') != VERSION:
        raise ValueError(f'{path}: not a {FORMAT} file of version {VERSION}')
    return doc


def scenario_of(doc: dict):
    """The episode.Scenario a floor file was computed on (the paper scenario, its duration)."""
    from .episode import Scenario
    s = doc['scenario']
    return Scenario(duration=float(s['duration']))


def effort_of(doc: dict) -> np.ndarray:
    return np.array(doc['achievable']['effort'], dtype=float)


# ------------------------------------------------------------------------------------------

PROG = 'python -m cylarm_tuner.floor'


def _document(sc, window, tol, max_iter, lb, oc, rp, costs, command) -> dict:
    c = plant_constants(sc)
    ise_rp = np.asarray(rp.metrics.ise, float)
    return {
        'format': FORMAT, 'version': VERSION, 'command': command,
        'scenario': {
            'name': 'paper', 'duration': float(sc.duration), 'dt': float(sc.dt),
            'q0': list(map(float, sc.q0)), 'qd0': list(map(float, sc.qd0)),
            'plant': 'nominal (Table 2)', 'effort_limit': c['limit'].tolist(),
            'q_min': c['q_min'].tolist(), 'q_max': c['q_max'].tolist(),
            'disturbance_bound': c['dist'].tolist(), 'substeps': int(sc.plant.substeps)},
        'bound': {
            'f': lb['f'], 'ise': lb['ise'], 'cost_joint': lb['cost_joint'],
            'window_s': float(window),
            'joints': [{'samples': jr['samples'], 'window_s': jr['window_s'],
                        'no_contact': float(jr['no_contact']),
                        'contact': jr['contact'], 'bound': float(jr['bound'])}
                       for jr in lb['joints']],
            'method': 'per-joint relaxation: interval enclosure of the RK4 stage accelerations '
                      'of every admissible trajectory, sampled double integrator, convex QP '
                      '(CasADi qrqp) certified by its convexity gap; end-stop contacts as a '
                      'separate case (docs/design.md, "The floor of f")'},
        'achievable': {
            'f': float(rp.metrics.cost), 'ise': ise_rp.tolist(),
            'cost_joint': np.sqrt(ise_rp).tolist(), 'casadi_f': oc['f'],
            'nlp_objective': oc['nlp_objective'],
            'solver': {'name': 'IPOPT through CasADi, direct multiple shooting',
                       'status': oc['status'], 'iterations': oc['iterations'], 'tol': tol,
                       'max_iter': max_iter},   # no time: the file is the same wherever it runs
            'endstop_hits': np.asarray(rp.endstop_hits).tolist(),
            'effort': oc['u'].tolist()},
        'variants': percent_above(costs, lb['f'], float(rp.metrics.cost)),
    }


def _dump(doc) -> str:
    """JSON with one line per effort period (floats round-trip exactly)."""
    import json
    from .jsonio import encode
    doc = encode(doc)
    effort = doc['achievable']['effort']
    body = dict(doc)
    body['achievable'] = dict(doc['achievable'], effort='@EFFORT@')
    text = json.dumps(body, indent=1, allow_nan=False)
    rows = ',\n  '.join(json.dumps(row) for row in effort)
    return text.replace('"@EFFORT@"', '[\n  ' + rows + '\n ]') + '\n'


def duration_problem(duration: float, dt: float) -> str | None:
    """Why `duration` cannot be the floor's episode length (None when it can): a whole number
    of periods dt, at least 2."""
    if abs(duration / dt - round(duration / dt)) > 1e-9 or duration < 2 * dt:
        return (f'--duration must be a whole number of periods ({dt:g} s), at least 2, '
                f'got {duration:g}')
    return None


def main(argv=None, stop: NotedStop | None = None) -> int:
    """The CLI; `stop` is the caller's NotedStop when it holds the signals already (a signal
    noted before the floor starts then stops it at once, and the caller hears of one noted
    while it runs)."""
    from .cli import OneLineParser, finite_at_least
    from .files import check_writable
    ap = OneLineParser(prog=PROG, description=__doc__.splitlines()[0],
                       epilog='Exit status: 0 done (or stopped by Ctrl-C/SIGTERM: nothing '
                       'written), 1 the optimal control failed, disagreed with the replay or '
                       'the file could not be written, 2 bad options.')
    ap.add_argument('--out', required=True, help='the JSON file to write')
    ap.add_argument('--window', type=finite_at_least(0.0), default=DEFAULT_WINDOW,
                    help=f'seconds the lower bound looks at (default {DEFAULT_WINDOW:g}; the '
                    'bound cannot fall as it grows, the solve gets slower)')
    ap.add_argument('--duration', type=finite_at_least(0.0), default=20.0,
                    help='seconds of the paper scenario (default 20)')
    ap.add_argument('--tol', type=finite_at_least(0.0), default=1e-10,
                    help="IPOPT's tolerance (default 1e-10)")
    ap.add_argument('--max-iter', type=int, default=3000, help='IPOPT iterations (default 3000)')
    ap.add_argument('--quiet', action='store_true',
                    help='only the last line (wrote / interrupted / what failed)')
    a = ap.parse_args(argv)
    from .episode import Scenario
    dt = Scenario().dt
    if not a.tol > 0:
        ap.error(f'--tol must be > 0, got {a.tol:g}')
    if a.max_iter < 1:
        ap.error(f'--max-iter must be >= 1, got {a.max_iter}')
    if duration_problem(a.duration, dt):
        ap.error(duration_problem(a.duration, dt))
    if a.window < 2 * dt or a.window > a.duration:
        ap.error(f'--window must be between 2 periods ({2 * dt:g} s) and --duration '
                 f'({a.duration:g} s), got {a.window:g}')
    out = a.out
    problem = check_writable(out)
    if problem:
        ap.error(f'--out: {problem}')
    sc = Scenario(duration=a.duration)
    command = ' '.join([PROG] + [x for x in (sys.argv[1:] if argv is None else list(argv))
                                 if x != '--quiet'])   # --quiet changes nothing in the file

    def say(msg, last=False):
        if last or not a.quiet:
            print(f'floor: {msg}', file=sys.stderr, flush=True)

    with noted(stop) as held:
        return _solve(a, sc, out, command, say, held)


def _solve(a, sc, out, command, say, stop) -> int:
    from .episode import replay
    from .files import atomic_write
    if stop.requested:
        say('interrupted; nothing written', last=True)
        return EXIT_OK
    t0 = time.monotonic()
    lb = lower_bound(sc, a.window)
    per_joint = ', '.join(f'{x:.4g}' for x in lb['ise'])
    say(f'lower bound f >= {lb["f"]:.6f} (ISE per joint {per_joint}; '
        f'{time.monotonic() - t0:.1f} s)')
    if stop.requested:
        say('interrupted; nothing written', last=True)
        return EXIT_OK
    last = [0.0]

    def progress(it, obj, infeas):
        now = time.monotonic()
        if it == 1 or now - last[0] >= 5.0:
            last[0] = now
            say(f'optimal control: iteration {it}, f^2 = {obj:.8g}, constraint violation '
                f'{infeas:.1e}')
    say(f'optimal control of {sc.steps} periods (IPOPT, tol {a.tol:g}) ...')
    oc = optimal_control(sc, tol=a.tol, max_iter=a.max_iter, progress=progress,
                         stop=lambda: stop.requested)
    if oc['stopped'] or stop.requested:
        say('interrupted; nothing written', last=True)
        return EXIT_OK
    if not oc['success']:
        say(f'optimal control did not converge ({oc["status"]}, {oc["iterations"]} '
            f'iterations): nothing written', last=True)
        return EXIT_FAILED
    rp = replay(oc['u'], sc)
    diff = abs(float(rp.metrics.cost) - oc['f'])
    say(f'achievable f = {rp.metrics.cost:.8f} replayed through the plant (CasADi '
        f'{oc["f"]:.8f}, |difference| {diff:.1e}; {oc["iterations"]} iterations, '
        f'{oc["seconds"]:.0f} s)')
    if not diff <= REPLAY_TOL or np.any(rp.endstop_hits):
        say(f'the replay disagrees with CasADi (|difference| {diff:.1e} > {REPLAY_TOL:g} '
            f'or end-stop contacts {np.asarray(rp.endstop_hits).tolist()}): nothing written',
            last=True)
        return EXIT_FAILED
    if not lb['f'] <= rp.metrics.cost:
        say(f'the lower bound {lb["f"]:.8f} is above the achievable f: nothing written',
            last=True)
        return EXIT_FAILED
    costs = shipped_costs(sc)
    doc = _document(sc, a.window, a.tol, a.max_iter, lb, oc, rp, costs, command)
    try:
        atomic_write(out, _dump(doc))
    except OSError as exc:
        say(f'cannot write {out}: {exc.strerror or exc}', last=True)
        return EXIT_FAILED
    for name, row in doc['variants'].items():
        say(f'{name}: f = {row["f"]:.6f}, {row["above_floor_pct"]:.2f} % above the floor, '
            f'{row["above_achievable_pct"]:.3f} % above the achievable f')
    say(f'wrote {out}', last=True)
    return EXIT_OK


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
