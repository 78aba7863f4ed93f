"""The tuner's JSON files (checkpoints, histories, records, results.json): strict JSON, with
non-finite floats written as the strings "nan", "inf" and "-inf".

Strict JSON has no NaN or Infinity, and a cost or a metric of a diverged run is one; a string
keeps it exact where null would lose which it was. `encode` makes a document of NumPy values
JSON-safe, `dumps` writes it, and `number` / `numbers` read such values back as floats (null,
as older results.json files wrote, reads as NaN).
"""
from __future__ import annotations

import json
import math

import numpy as np

from cylarm_common.paramspec import plain


def _number(v: float):
    if math.isfinite(v):
        return v
    return 'nan' if math.isnan(v) else ('inf' if v > 0 else '-inf')


def encode(obj):
    """`obj` as plain Python (NumPy scalars and arrays included) with non-finite floats as
    strings; dict keys become strings, as JSON has them."""
    obj = plain(obj)
    if isinstance(obj, dict):
        return {str(k): encode(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [encode(v) for v in obj]
    if isinstance(obj, float):
        return _number(obj)
    return obj


def dumps(obj, **kwargs) -> str:
    """Strict JSON text of `encode(obj)` (json.dumps keyword arguments pass through)."""
    return json.dumps(encode(obj), allow_nan=False, **kwargs)


def number(v) -> float:
    """A float written by `encode` ("nan", "inf", "-inf" or a number; null reads as NaN)."""
    return math.nan if v is None else float(v)


def numbers(values) -> np.ndarray:
    """Nested lists written by `encode`, as a float array."""
    if isinstance(values, (list, tuple)):
        return np.array([numbers(v) for v in values], dtype=float)
    return np.float64(number(values))
