"""The one array conversion the math modules share."""
from __future__ import annotations

import numpy as np


def floats(x) -> np.ndarray:
    """`x` as a float64 array; no copy when it is one already."""
    return np.asarray(x, dtype=float)
