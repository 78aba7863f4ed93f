"""Array helpers the math modules and the nodes share."""
from __future__ import annotations

import math

import numpy as np


def floats(x) -> np.ndarray:
    """`x` as a float64 array; no copy when it is one already."""
    return np.asarray(x, dtype=float)


def all_finite(a: np.ndarray) -> bool:
    """Whether every element of the float array `a` (a few values: a joint vector) is finite,
    with one sum on the common path: a nan or inf makes the sum non-finite, and only then (or
    when the sum overflows) are the elements checked one by one. Python's sum, so an overflow
    raises no NumPy warning."""
    return math.isfinite(sum(a.tolist())) or bool(np.isfinite(a).all())
