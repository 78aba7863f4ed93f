"""Rigid-body model of the cylindrical arm (paper Eq. 1-4, Table 2), batch-first.

Joint vector q = [theta1 (rad), l_c2 (m), l_c3 (m)]; every function takes arrays whose last axis
is the joint axis and whose leading axes are batch axes that broadcast.

    M(q) = diag(J13 + a q2^2, a, m3),  a = m2 + 4 m3,  J13 = J1 + J2 + J3          (Eq. 4)
    C(q, qd) qd = [2 a q2 qd1 qd2, -a q2 qd1^2, 0]
    G = [0, 0, -m3 g]
    M qdd + C qd + G = tau + d                                                   (Eq. 1-2)

Two slips of the paper are resolved here: Eq. 2 drops the parentheses around
(J13 + a q2^2) theta1'', and Eq. 4 writes G3 = -m2 g where Eq. 2 and the physics give -m3 g
(l_c3 is positive downward). The two coincide for Table 2, where m2 = m3 (docs/design.md §1).

The nodes and the tuner use `PlantParams`, `NOMINAL`, `gravity` and the compiled kernel behind
`forward_dynamics`. `mass_diag`, `coriolis`, `coriolis_matrix`, `kinetic_energy` and
`potential_energy` state Eq. 4 term by term for the tests, which check them and the kernel
against an independent Lagrangian derivation (tests/test_dynamics.py) and the URDF against
`mass_diag` (tests/test_urdf.py).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .arrays import floats
from . import dynamics_kernels

GRAVITY = 9.81  # m/s^2

#: Table 2 of the paper.
NOMINAL_MASSES = (0.46, 0.32, 0.32)  # kg
NOMINAL_INERTIAS = (0.04624, 0.02545, 0.03616)  # kg m^2
LINK_LENGTHS = (0.3, 0.3, 0.2)  # m; not in the dynamics, only in the URDF



@dataclass(frozen=True)
class PlantParams:
    """Masses m (..., 3) and inertias J (..., 3) of the three links; leading axes are a batch."""

    m: np.ndarray = field(default_factory=lambda: floats(NOMINAL_MASSES))
    J: np.ndarray = field(default_factory=lambda: floats(NOMINAL_INERTIAS))
    g: float = GRAVITY

    def __post_init__(self):
        object.__setattr__(self, 'm', floats(self.m))
        object.__setattr__(self, 'J', floats(self.J))

    def scaled(self, m_scale=1.0, J_scale=1.0) -> 'PlantParams':
        """The same plant with each mass and inertia multiplied by its scale factor.

        This is how parameter uncertainty (Eq. 29-30, +-4 % in the paper) enters: the plant is
        scaled, the controller keeps the nominal model.
        """
        return PlantParams(m=self.m * floats(m_scale), J=self.J * floats(J_scale), g=self.g)

    @property
    def a(self) -> np.ndarray:
        """a = m2 + 4 m3, the effective radial mass (link 3 rides at radius 2 l_c2)."""
        return self.m[..., 1] + 4.0 * self.m[..., 2]

    @property
    def J13(self) -> np.ndarray:
        """J13 = J1 + J2 + J3: all rotational inertia about the vertical axis."""
        return self.J[..., 0] + self.J[..., 1] + self.J[..., 2]


NOMINAL = PlantParams()


def mass_diag(q, params: PlantParams | None = None) -> np.ndarray:
    """Diagonal of M(q) (Eq. 4), shape (..., 3). M is diagonal and positive definite."""
    p = NOMINAL if params is None else params
    q = floats(q)
    a = p.a
    m11 = p.J13 + a * q[..., 1] ** 2
    return np.stack(np.broadcast_arrays(m11, a, p.m[..., 2]), axis=-1)


def coriolis(q, qd, params: PlantParams | None = None) -> np.ndarray:
    """C(q, qd) qd of Eq. 4, shape (..., 3)."""
    p = NOMINAL if params is None else params
    q, qd = floats(q), floats(qd)
    aq2 = p.a * q[..., 1]
    c1 = 2.0 * aq2 * qd[..., 0] * qd[..., 1]
    c2 = -aq2 * qd[..., 0] ** 2
    return np.stack(np.broadcast_arrays(c1, c2, np.zeros_like(c1)), axis=-1)


def coriolis_matrix(q, qd, params: PlantParams | None = None) -> np.ndarray:
    """C(q, qd) of Eq. 4 as a matrix, shape (..., 3, 3); C @ qd equals coriolis(q, qd)."""
    p = NOMINAL if params is None else params
    q, qd = floats(q), floats(qd)
    aq2 = p.a * q[..., 1]
    shape = np.broadcast_shapes(aq2.shape, qd.shape[:-1])
    C = np.zeros(shape + (3, 3))
    C[..., 0, 0] = aq2 * qd[..., 1]
    C[..., 0, 1] = aq2 * qd[..., 0]
    C[..., 1, 0] = -aq2 * qd[..., 0]
    return C


def gravity(params: PlantParams | None = None) -> np.ndarray:
    """G of Eq. 4 with G3 = -m3 g, shape (..., 3); it does not depend on q."""
    p = NOMINAL if params is None else params
    m3 = p.m[..., 2]
    zero = np.zeros_like(m3)
    return np.stack([zero, zero, -m3 * p.g], axis=-1)


def forward_dynamics(q, qd, tau, params: PlantParams | None = None, d=None) -> np.ndarray:
    """qdd = M(q)^-1 (tau + d - C(q, qd) qd - G) (Eq. 1-3); arrays of shape (..., 3).

    `params=None` is the nominal Table 2 plant; `d` is an additive disturbance effort.
    """
    p = NOMINAL if params is None else params
    q, qd, tau = floats(q), floats(qd), floats(tau)
    rhs = tau if d is None else tau + d
    shape = np.broadcast_shapes(q.shape, qd.shape, rhs.shape, p.m.shape)
    model = np.stack(np.broadcast_arrays(p.a, p.J13, p.m[..., 2]), axis=-1)
    rows = [np.ascontiguousarray(np.broadcast_to(x, shape)).reshape(-1, 3)
            for x in (q, qd, rhs, model)]
    qdd = np.empty(rows[0].shape)
    # The simulator's integrator runs the same compiled kernel (plant_kernels.advance).
    dynamics_kernels.forward_batch(*rows, float(p.g), qdd)
    return qdd.reshape(shape)


def kinetic_energy(q, qd, params: PlantParams | None = None) -> np.ndarray:
    """T = 1/2 qd^T M(q) qd, shape (...)."""
    return 0.5 * np.sum(mass_diag(q, params) * floats(qd) ** 2, axis=-1)


def potential_energy(q, params: PlantParams | None = None) -> np.ndarray:
    """V with grad V = G: V = -m3 g q3 (l_c3 positive downward)."""
    p = NOMINAL if params is None else params
    return -p.m[..., 2] * p.g * floats(q)[..., 2]
