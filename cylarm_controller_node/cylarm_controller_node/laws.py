"""Sliding-mode control laws for the cylindrical arm (paper Eq. 5-19), batch-first, no ROS.

With e = q_d - q (Eq. 5):

    S     = Kp e + Ki z + Kd e_dot,             z = int e dt                       (Eq. 5)
    u_eq  = M Kd^-1 (Kp e_dot + Ki e) + M qdd_d + C(q, qd) qd + G     (nominal model, Eq. 8)
    u_r   = K_r sw(S)                                                             (Eq. 14)
    u     = clip(u_eq + u_r, -u_max, u_max)

Eq. 8 of the paper omits the M qdd_d feed-forward and the text writes u = u_eq - u_r; both are
slips (docs/design.md §3). With the law above, on the nominal plant
S_dot_i = -(Kd_i / M_ii) (K_r,i sw(S_i) - d_i), so S reaches zero when K_r,i > sup |d_i|.

The laws (LAWS) differ only in K_r: `smc` a constant per joint, `t1fsmc` a type-1 fuzzy K_r
with the rules of Table 1, `t2fsmc` the interval type-2 fuzzy K_r (Eq. 15-19). A variant is a
law or a preset of one (PRESETS): `ot2fsmc` is the t2fsmc law with the WOA-tuned parameter set.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from cylarm_common import lanes
from cylarm_common.arrays import floats
from cylarm_common.dynamics import NOMINAL, PlantParams
from cylarm_common.jit import seal
from cylarm_common.lanes import batch_index

from . import fuzzy
from . import kernels as K

LAWS = ('smc', 't1fsmc', 't2fsmc')
PRESETS = {'ot2fsmc': 't2fsmc'}  # variant -> its law: a preset is a law's parameter set
VARIANTS = LAWS + tuple(PRESETS)
SWITCHING = ('sign', 'sat', 'tanh')
_GAIN_KIND = {'smc': K.SMC, 't1fsmc': K.T1, 't2fsmc': K.IT2}


def law_of(variant: str) -> str:
    """The law a variant runs: itself, or the law of a preset."""
    return PRESETS.get(variant, variant)
_NO_FUZZY = np.zeros((1, K.FUZZY_SIZE))   # the fuzzy row an smc law never reads


@dataclass(frozen=True)
class ControllerParams:
    """One law and its parameters; numeric fields may carry leading batch axes.

    kp, ki, kd, kr, phi, effort_limit: (..., 3); fuzzy: prepared fuzzy
    system (required for the fuzzy variants); model: the nominal plant the law inverts.
    """

    variant: str
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    kr: np.ndarray = field(default_factory=lambda: np.zeros(3))
    switching: str = 'sign'
    phi: np.ndarray = field(default_factory=lambda: floats((0.05, 0.05, 0.05)))
    effort_limit: np.ndarray = field(default_factory=lambda: floats((10.0, 10.0, 10.0)))
    fuzzy: fuzzy.PreparedFuzzy | None = None
    model: PlantParams = NOMINAL

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; expected one of "
                             f"{', '.join(VARIANTS)}")
        if self.switching not in SWITCHING:
            raise ValueError(
                f"unknown switching function {self.switching!r}; expected one of "
                f"{', '.join(SWITCHING)}")
        if self.variant != 'smc' and self.fuzzy is None:
            raise ValueError(f'variant {self.variant!r} needs fuzzy parameters')
        for name in ('kp', 'ki', 'kd', 'kr', 'phi', 'effort_limit'):
            object.__setattr__(self, name, floats(getattr(self, name)))
        # The law block the kernels read (kernels.py rows): the gains, and hoisted out of the
        # update 1/phi, Kp/Kd and Ki/Kd (M Kd^-1 Kp and M Kd^-1 Ki need only these ratios), and
        # the nominal model as [a, J13, m3].
        m = self.model
        rows = [self.kp, self.ki, self.kd, self.kr, 1.0 / self.phi, self.effort_limit,
                self.kp / self.kd, self.ki / self.kd,
                np.stack(np.broadcast_arrays(m.a, m.J13, m.m[..., 2]), axis=-1)]
        batch = np.broadcast_shapes(*(r.shape for r in rows))[:-1]
        packed = np.stack([np.broadcast_to(r, batch + (3,)) for r in rows], axis=-2)
        object.__setattr__(self, 'packed', packed)
        object.__setattr__(self, 'batch_shape', batch)
        object.__setattr__(self, '_rows', packed.reshape(-1, K.CTRL_ROWS, 3))
        use_fuzzy = self.variant != 'smc'
        object.__setattr__(self, '_fuzzy_rows', fuzzy.packed_rows(self.fuzzy) if use_fuzzy
                           else _NO_FUZZY)
        object.__setattr__(self, '_fuzzy_batch', self.fuzzy.batch_shape if use_fuzzy else ())
        object.__setattr__(self, '_kind', _GAIN_KIND[law_of(self.variant)])
        object.__setattr__(self, '_switching', SWITCHING.index(self.switching))
        object.__setattr__(self, '_g', float(self.model.g))
        object.__setattr__(self, '_single', not batch and not self._fuzzy_batch)
        # Batch 1: kernels.law_one's parameter vector (of the first arm, for a batch).
        object.__setattr__(self, '_one', np.concatenate((
            self._rows[0].ravel(), self._fuzzy_rows[0],
            (float(self._kind), float(self._switching), self._g))))


class ControllerState(NamedTuple):
    """Explicit controller memory: the integral z of e and the last update time.

    `t_prev` is None before the first update; the first update then integrates over dt = 0.
    Immutable, as a named tuple: `update` makes one per call, and a tuple is the cheapest
    immutable object Python makes.
    """

    z: np.ndarray
    t_prev: float | None = None

    @staticmethod
    def initial(batch=()) -> 'ControllerState':
        shape = tuple(batch) + (3,)
        return ControllerState(z=np.zeros(shape), t_prev=None)

    def reset(self) -> 'ControllerState':
        return ControllerState.initial(self.z.shape[:-1])


@dataclass(frozen=True)
class ControlOutput:
    """What one update computed, per joint (..., 3): the effort u and its parts."""

    u: np.ndarray
    e: np.ndarray
    e_dot: np.ndarray
    S: np.ndarray
    K_r: np.ndarray
    u_eq: np.ndarray
    u_r: np.ndarray


def switch(S, kind: str, inv_phi=1.0) -> np.ndarray:
    """sw(S): sign (Eq. 14), or the boundary layers sat(S/phi) and tanh(S/phi)."""
    if kind not in SWITCHING:
        raise ValueError(f'unknown switching function {kind!r}')
    S = floats(S)
    inv_phi = np.broadcast_to(floats(inv_phi), S.shape)
    out = np.empty(S.shape)
    K.switched(np.array(S, order='C').reshape(-1), SWITCHING.index(kind),
               np.array(inv_phi, order='C').reshape(-1), out.reshape(-1))
    return out


def _lanes(shape, *arrays):
    """Each array broadcast to `shape` (..., 3), in the kernels' lane layout (3n,)."""
    return [lanes.joints(np.broadcast_to(a, shape)) for a in arrays]


def _blocks(p: ControllerParams, batch: tuple):
    """The law blocks (CTRL_ROWS, 3n) and fuzzy columns (FUZZY_SIZE, n) of the arms of `batch`."""
    return (lanes.blocks(p._rows, batch_index(p.batch_shape, batch)),
            lanes.columns(p._fuzzy_rows, batch_index(p._fuzzy_batch, batch)))


def equivalent_control(p: ControllerParams, e, e_dot, q, qd, rdd) -> np.ndarray:
    """u_eq = M Kd^-1 (Kp e_dot + Ki e) + M qdd_d + C(q, qd) qd + G on the nominal model."""
    arrays = [floats(a) for a in (e, e_dot, q, qd, rdd)]
    shape = np.broadcast_shapes(p.batch_shape + (3,), *(a.shape for a in arrays))
    out = np.empty(3 * int(np.prod(shape[:-1], dtype=np.int64)))
    cp = lanes.blocks(p._rows, batch_index(p.batch_shape, shape[:-1]))
    K.equivalent(cp, float(p.model.g), *_lanes(shape, *arrays), out)
    return lanes.arms(out, out.shape[0] // 3).reshape(shape)


def _output(out: np.ndarray, shape: tuple) -> ControlOutput:
    """A ControlOutput of `shape` (..., 3) per field over the rows of the lanes `out` (7, 3n)
    (kernels.U ... kernels.U_R)."""
    res = object.__new__(ControlOutput)   # frozen: bypass the per-field __setattr__ of __init__
    n = out.shape[1] // 3
    res.__dict__.update((name, lanes.arms(row, n).reshape(shape))
                        for name, row in zip(_OUTPUT_FIELDS, out))
    return res


_OUTPUT_FIELDS = ('u', 'e', 'e_dot', 'S', 'K_r', 'u_eq', 'u_r')


def update(p: ControllerParams, state: ControllerState, t: float, q, qd, r, r_dot, r_ddot
           ) -> tuple[ControlOutput, ControllerState]:
    """One control update at time t from the measured q, qd and the reference r, r_dot, r_ddot.

    The integral advances by the time since the previous update (right rectangle rule), so a
    caller whose updates come at irregular stamps integrates correctly. With e = q_d - q:
    S = Kp e + Ki z + Kd e_dot (Eq. 5), u = clip(u_eq + K_r sw(S)) (Eq. 8, 14), computed by the
    compiled kernels.law for every arm of the batch.
    """
    t = float(t)
    z, t_prev = state
    dt = 0.0 if t_prev is None else t - t_prev
    if p._single:
        # Batch 1 tries the kernel with the arrays as given: the sealed kernel refuses (TypeError)
        # any but contiguous writeable float64 ones, and (ValueError) lengths other than 3.
        try:
            z = z.copy()    # a new array: states are immutable
            out = _empty((7, 3))
            (_kernels.get('law_one') or _sealed('law_one'))(p._one, z, dt, q, qd, r, r_dot,
                                                            r_ddot, out)
        except (AttributeError, TypeError, ValueError):
            z = state.z     # lists, ints, strided views, a (1, 3) batch: the general path
        else:
            res = _new(_LazyOutput)     # _LazyOutput(out), without the __init__ call
            _set(res, '_out', out)
            return res, _new_tuple(ControllerState, (z, t))
    arrays = [floats(a) for a in (q, qd, r, r_dot, r_ddot)]
    shape = np.broadcast_shapes(np.shape(z), p.batch_shape + (3,), p._fuzzy_batch + (3,),
                                *(a.shape for a in arrays))
    z_lanes, *rows = _lanes(shape, floats(z), *arrays)
    out = np.empty((7, z_lanes.shape[0]))
    (_kernels.get('law') or _sealed('law'))(*_blocks(p, shape[:-1]), p._kind, p._switching,
                                            p._g, z_lanes, dt, *rows, out)
    n = z_lanes.shape[0] // 3
    return _output(out, shape), ControllerState(lanes.arms(z_lanes, n).reshape(shape), t)


_empty = np.empty
_new = object.__new__
_set = object.__setattr__
_new_tuple = tuple.__new__

#: The law kernels Python calls, each compiled (or loaded) for its one signature and sealed to
#: it (jit.seal) on first use: {name: kernel}.
_kernels = {}
_SIGNATURES = {'law': K.LAW_SIGNATURE, 'law_one': K.ONE_SIGNATURE,
               'law_one_sine': K.ONE_SINE_SIGNATURE}


def _sealed(name: str):
    kernel = getattr(K, name)
    seal(kernel, _SIGNATURES[name])
    _kernels[name] = kernel
    return kernel


class _LazyOutput(ControlOutput):
    """A batch-1 ControlOutput over the rows of one (7, 3) buffer, each row view made on first
    access (most callers read only u)."""

    def __init__(self, out):
        self.__dict__['_out'] = out

    def __getattr__(self, name):
        row = _OUTPUT_ROW.get(name)
        if row is None:
            raise AttributeError(name)
        value = self.__dict__[name] = self.__dict__['_out'][row]
        return value


_OUTPUT_ROW = {name: row for row, name in enumerate(_OUTPUT_FIELDS)}


class Controller:
    """Batch-1 controller with its memory in preallocated buffers: the controller node's fast path.

    Same law and kernel as `update`, without building state and output objects per call:
    `step` returns the (7, 3) buffer whose rows are kernels.U, E, E_DOT, S, K_R, U_EQ, U_R
    (overwritten by the next call). `z` and `t_prev` are the integral and the last update time.
    With a `reference` (reference.py), `step_reference` takes the reference from it; a sine
    reference is then computed in the law's own kernel call (kernels.law_one_sine).
    """

    def __init__(self, p: ControllerParams, reference=None):
        if p.batch_shape or p._fuzzy_batch:
            raise ValueError('Controller is batch 1: parameters must have shape (3,)')
        self.params = p
        self.reference = reference
        self.z = np.zeros(3)
        self.t_prev: float | None = None
        self.out = np.empty((7, 3))
        self._law = _kernels.get('law_one') or _sealed('law_one')
        self._args = (p._one, self.z)
        coeffs = getattr(reference, 'coefficients', None)
        self._sine = None if coeffs is None else (_kernels.get('law_one_sine')
                                                  or _sealed('law_one_sine'))
        self._sine_args = (p._one, coeffs)

    def reset(self):
        """Restart the integral; the next step integrates over dt = 0."""
        self.z[:] = 0.0
        self.t_prev = None

    def step(self, t: float, q, qd, r, r_dot, r_ddot) -> np.ndarray:
        """One update; q, qd, r, r_dot, r_ddot: contiguous writeable float64 arrays of shape (3,)
        (TypeError for others: the kernel is sealed)."""
        dt = 0.0 if self.t_prev is None else t - self.t_prev
        self._law(*self._args, dt, q, qd, r, r_dot, r_ddot, self.out)
        self.t_prev = t
        return self.out

    def step_reference(self, t: float, tau: float, q, qd) -> np.ndarray:
        """`step` against the reference given at construction, at its time tau (t less the
        reference's origin); the same numbers as step(t, q, qd, *reference.rows(tau))."""
        dt = 0.0 if self.t_prev is None else t - self.t_prev
        if self._sine is not None:
            self._sine(*self._sine_args, tau, self.z, dt, q, qd, self.out)
        else:
            self._law(*self._args, dt, q, qd, *self.reference.rows(tau), self.out)
        self.t_prev = t
        return self.out

    @property
    def state(self) -> ControllerState:
        return ControllerState(z=self.z.copy(), t_prev=self.t_prev)
