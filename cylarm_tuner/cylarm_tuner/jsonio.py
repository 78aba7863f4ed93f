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


def load(path, what: str) -> dict:
    """The JSON object of the file ``path``, which should be ``what`` (for the message);
    ValueError naming the file when it is not JSON or holds something else than an object."""
    with open(path) as f:
        try:
            doc = json.load(f)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f'{path}: not JSON ({exc}); it should be {what}') from None
    if not isinstance(doc, dict):
        raise ValueError(f'{path}: a JSON {type(doc).__name__}, not {what}')
    return doc


def _is_number(v) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)) or v in ('nan', 'inf', '-inf')


#: What a field of a file may hold (``check_fields``): kind -> test.
KINDS = {
    'text': lambda v: isinstance(v, str),
    'texts': lambda v: isinstance(v, list) and bool(v) and all(isinstance(x, str) for x in v),
    'integer': lambda v: isinstance(v, int) and not isinstance(v, bool),
    'integers': lambda v: isinstance(v, list) and bool(v) and all(
        isinstance(x, int) and not isinstance(x, bool) for x in v),
    'number': _is_number,
    'numbers': lambda v: isinstance(v, list) and all(_is_number(x) for x in v),
    'object': lambda v: isinstance(v, dict),
}
_KIND_TEXT = {'text': 'a string', 'texts': 'a non-empty list of strings', 'integer': 'an integer',
              'integers': 'a non-empty list of integers', 'number': 'a number',
              'numbers': 'a list of numbers', 'object': 'an object'}


def check_fields(doc: dict, kinds: dict, where: str):
    """ValueError naming ``where`` and each field of ``kinds`` (name -> a kind of KINDS) that
    ``doc`` lacks or holds as something else, so that a reader never meets a KeyError."""
    missing = [k for k in kinds if k not in doc]
    wrong = [f'{k} is not {_KIND_TEXT[kind]}' for k, kind in kinds.items()
             if k in doc and not KINDS[kind](doc[k])]
    if missing or wrong:
        parts = ([f"lacks {', '.join(missing)}"] if missing else []) + wrong
        raise ValueError(f"{where}: {'; '.join(parts)}")
