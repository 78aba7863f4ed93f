"""Sliding-mode control laws for the cylindrical arm (paper Eq. 5-19), batch-first, no ROS.

With e = q_d - q (Eq. 5):

    S     = Kp e + Ki z + Kd e_dot,             z = int e dt                       (Eq. 5)
    u_eq  = M Kd^-1 (Kp e_dot + Ki e) + M qdd_d + C(q, qd) qd + G     (nominal model, Eq. 8)
    u_r   = K_r sw(S)                                                             (Eq. 14)
    u     = clip(u_eq + u_r, -u_max, u_max)

Eq. 8 of the paper omits the M qdd_d feed-forward and the text writes u = u_eq - u_r; both are
slips (docs/design.md §3). With the law above, on the nominal plant
S_dot_i = -(Kd_i / M_ii) (K_r,i sw(S_i) - d_i), so S reaches zero when K_r,i > sup |d_i|.

Variants differ only in K_r: `smc` a constant per joint, `t1fsmc` a type-1 fuzzy K_r with the
rules of Table 1, `t2fsmc` and `ot2fsmc` the interval type-2 fuzzy K_r (Eq. 15-19); ot2fsmc is
the t2fsmc law with the WOA-tuned parameter set.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cylarm_common.arrays import floats
from cylarm_common.dynamics import NOMINAL, PlantParams
from cylarm_common.jit import batch_index

from . import fuzzy
from . import kernels as K

VARIANTS = ('smc', 't1fsmc', 't2fsmc', 'ot2fsmc')
SWITCHING = ('sign', 'sat', 'tanh')
_GAIN_KIND = {'smc': K.SMC, 't1fsmc': K.T1, 't2fsmc': K.IT2, 'ot2fsmc': K.IT2}
_NO_FUZZY = np.zeros((1, K.FUZZY_SIZE))   # the fuzzy row an smc law never reads
_ROW0 = np.zeros(1, dtype=np.int64)       # batch 1: every arm reads packed row 0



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
            raise ValueError(f"unknown variant {self.variant!r}; expected one of {', '.join(VARIANTS)}")
        if self.switching not in SWITCHING:
            raise ValueError(
                f"unknown switching function {self.switching!r}; expected one of {', '.join(SWITCHING)}")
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
        object.__setattr__(self, '_kind', _GAIN_KIND[self.variant])
        object.__setattr__(self, '_switching', SWITCHING.index(self.switching))
        object.__setattr__(self, '_g', float(self.model.g))
        object.__setattr__(self, '_single', not batch and not self._fuzzy_batch)


@dataclass(frozen=True)
class ControllerState:
    """Explicit controller memory: the integral z of e and the last update time.

    `t_prev` is None before the first update; the first update then integrates over dt = 0.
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
    K.switch_batch(np.ascontiguousarray(S).reshape(-1), SWITCHING.index(kind),
                   np.ascontiguousarray(inv_phi).reshape(-1), out.reshape(-1))
    return out


def _rows(shape, *arrays):
    """Each array broadcast to `shape` as contiguous (n, 3) rows (a view when it already is)."""
    return [a.reshape(-1, 3) if a.shape == shape and a.flags.c_contiguous
            else np.ascontiguousarray(np.broadcast_to(a, shape)).reshape(-1, 3) for a in arrays]


def _indices(p: ControllerParams, batch: tuple):
    if batch == () or (p.batch_shape == () and p._fuzzy_batch == ()):
        n = int(np.prod(batch, dtype=np.int64))
        return (_ROW0, _ROW0) if n == 1 else (np.zeros(n, np.int64),) * 2
    return batch_index(p.batch_shape, batch), batch_index(p._fuzzy_batch, batch)


def equivalent_control(p: ControllerParams, e, e_dot, q, qd, rdd) -> np.ndarray:
    """u_eq = M Kd^-1 (Kp e_dot + Ki e) + M qdd_d + C(q, qd) qd + G on the nominal model."""
    arrays = [floats(a) for a in (e, e_dot, q, qd, rdd)]
    shape = np.broadcast_shapes(p.batch_shape + (3,), *(a.shape for a in arrays))
    rows = _rows(shape, *arrays)
    out = np.empty(rows[0].shape)
    ci = batch_index(p.batch_shape, shape[:-1])
    K.equivalent_batch(p._rows, ci, p.model.g, *rows, out)
    return out.reshape(shape)


def _output(out: np.ndarray) -> ControlOutput:
    """A ControlOutput over the rows of `out` (..., 7, 3) (kernels.U ... kernels.U_R)."""
    res = object.__new__(ControlOutput)   # frozen: bypass the per-field __setattr__ of __init__
    res.__dict__.update(zip(_OUTPUT_FIELDS, out if out.ndim == 2 else np.moveaxis(out, -2, 0)))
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
    dt = 0.0 if state.t_prev is None else float(t) - state.t_prev
    z = state.z
    if p._single and _one_arm(z, q, qd, r, r_dot, r_ddot):
        z = z.copy()    # a new array: states are immutable
        out = np.empty((7, 3))
        K.law_one(p._rows, p._fuzzy_rows, p._kind, p._switching, p._g, z, dt, q, qd, r, r_dot,
                  r_ddot, out)
        res = _LazyOutput(out)
        return res, _state(z, float(t))
    arrays = [floats(a) for a in (q, qd, r, r_dot, r_ddot)]
    shape = np.broadcast_shapes(z.shape, p.batch_shape + (3,), p._fuzzy_batch + (3,),
                                *(a.shape for a in arrays))
    rows = _rows(shape, *arrays)
    z = np.array(np.broadcast_to(z, shape), dtype=float)
    out = np.empty(shape[:-1] + (7, 3))
    ci, fi = _indices(p, shape[:-1])
    K.law_batch(p._rows, ci, p._fuzzy_rows, fi, p._kind, p._switching, p._g,
                z.reshape(-1, 3), dt, *rows, out.reshape(-1, 7, 3))
    res = _output(out)
    return res, _state(z, float(t))


_F64 = np.dtype(np.float64)


def _one_arm(z, q, qd, r, r_dot, r_ddot) -> bool:
    """True when all six are contiguous float64 arrays of shape (3,) (law_one's signature), in
    one expression: this check runs on every batch-1 update."""
    nd = np.ndarray
    return (type(z) is type(q) is type(qd) is type(r) is type(r_dot) is type(r_ddot) is nd
            and z.dtype is q.dtype is qd.dtype is r.dtype is r_dot.dtype is r_ddot.dtype is _F64
            and z.strides == q.strides == qd.strides == r.strides == r_dot.strides
            == r_ddot.strides == _STRIDE_1D
            and z.shape == q.shape == qd.shape == r.shape == r_dot.shape == r_ddot.shape == (3,))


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
_STRIDE_1D = (8,)   # a contiguous (3,) float64 array


def _state(z, t_prev) -> ControllerState:
    """ControllerState(z, t_prev) without the frozen dataclass's per-field __setattr__
    (the update's own arrays, already checked)."""
    st = object.__new__(ControllerState)
    st.__dict__.update(z=z, t_prev=t_prev)
    return st


class Controller:
    """Batch-1 controller with its memory in preallocated buffers: the controller node's fast path.

    Same law and kernel as `update`, without building state and output objects per call:
    `step` returns the (7, 3) buffer whose rows are kernels.U, E, E_DOT, S, K_R, U_EQ, U_R
    (overwritten by the next call). `z` and `t_prev` are the integral and the last update time.
    """

    def __init__(self, p: ControllerParams):
        if p.batch_shape or p._fuzzy_batch:
            raise ValueError('Controller is batch 1: parameters must have shape (3,)')
        self.params = p
        self.z = np.zeros(3)
        self.t_prev: float | None = None
        self.out = np.empty((7, 3))
        self._args = (p._rows, p._fuzzy_rows, p._kind, p._switching, float(p.model.g), self.z)

    def reset(self):
        """Restart the integral; the next step integrates over dt = 0."""
        self.z[:] = 0.0
        self.t_prev = None

    def step(self, t: float, q, qd, r, r_dot, r_ddot) -> np.ndarray:
        """One update; q, qd, r, r_dot, r_ddot: float64 arrays of shape (3,)."""
        dt = 0.0 if self.t_prev is None else t - self.t_prev
        K.law_one(*self._args, dt, q, qd, r, r_dot, r_ddot, self.out)
        self.t_prev = t
        return self.out

    @property
    def state(self) -> ControllerState:
        return ControllerState(z=self.z.copy(), t_prev=self.t_prev)
