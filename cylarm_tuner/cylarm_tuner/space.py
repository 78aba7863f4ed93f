"""The tuner's search space, built from the controller's parameter schema.

`SearchSpace.for_variant(variant)` takes the schema parameters that are ``tunable`` and
``used_by(variant)`` (ot2fsmc: the t2fsmc law, so the sliding-surface gains, the fuzzy output
scale, the input sets and the output centroids; smc: the gains and the constant K_r), in schema
order, and flattens them into one vector: a double is one coordinate, a double array one
coordinate per element (labels 'gains.kp[0]', ...). The box is each parameter's
``search_range``.

Ablations: ``'<fuzzy variant>-surface'`` (e.g. ``t2fsmc-surface``) tunes only the sliding-surface
gains (SURFACE: Kp, Ki, Kd) of that law, its fuzzy sets and scales staying at the base values,
so a comparison can tell what the fuzzy part adds over tuning the surface alone.

Decoding a batch X (P, dim) gives a value dict: the base values (e.g. ``schema.defaults``) with
every tuned entry replaced by an array with leading axis P ((P,) for doubles, (P, n) for
arrays), ready for ``schema.controller_params`` once a scenario axis is inserted.

Repair (what `decode` does so that every candidate is a valid parameter set). The optimiser
moves every coordinate freely inside the box, but the schema has constraints between
parameters (``schema.CONSTRAINTS``). They are restored by a fixed, documented map applied
to each candidate, never by rejection:

1. Clip every coordinate into its search box (the optimiser already does; this only guards
   direct callers).
2. Membership widths, for each input (e and e_dot): (a, b) -> lower = min(a, b),
   upper = max(a, b); if upper - lower < MIN_SIGMA_GAP, upper is raised to
   lower + MIN_SIGMA_GAP, and if that leaves the search box, upper is set to the box's upper
   bound and lower to upper - MIN_SIGMA_GAP. So sigma_lower < sigma_upper strictly (the lower
   membership function lies strictly under the upper one) and both stay in the box.
3. Output centroids: sort the five left endpoints and the five right endpoints each
   (VS <= S <= M <= B <= VB), then lower' = min(lower, upper), upper' = max(lower, upper)
   element-wise. The element-wise min and max of two ascending sequences are ascending, so
   both stay ordered, and lower'[i] <= upper'[i]; values never leave [0, 1].

`decode` is the identity on points that already satisfy the repaired form (sigma pairs ordered
with a gap >= MIN_SIGMA_GAP, centroid endpoints ordered with lower <= upper), so
``decode(encode(values))`` returns ``values`` for any such set, in particular for the shipped
defaults of every variant. `encode` is only a flattening: it does not repair.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cylarm_common.paramspec import plain
from cylarm_controller_node import schema
from cylarm_controller_node.laws import VARIANTS

#: Minimum width of the footprint of uncertainty: sigma_upper >= sigma_lower + MIN_SIGMA_GAP.
MIN_SIGMA_GAP = 0.01

#: (sigma_lower, sigma_upper) pairs repaired by step 2 of the module docstring.
SIGMA_PAIRS = (('fuzzy.e_sets.sigma_lower', 'fuzzy.e_sets.sigma_upper'),
               ('fuzzy.de_sets.sigma_lower', 'fuzzy.de_sets.sigma_upper'))
#: (left endpoints, right endpoints) of the output centroids, repaired by step 3.
CENTROID_PAIR = ('fuzzy.kr_sets.lower', 'fuzzy.kr_sets.upper')
#: The sliding-surface gains of Eq. 5, the only parameters an ablation ('...-surface') tunes.
SURFACE = ('gains.kp', 'gains.ki', 'gains.kd')
#: Tunable names: the variants, and the surface-only ablation of each fuzzy variant.
TUNABLE = VARIANTS + tuple(f'{v}-surface' for v in schema.FUZZY_VARIANTS)


def parse_tunable(name: str) -> tuple[str, tuple | None]:
    """'t2fsmc-surface' -> ('t2fsmc', SURFACE); 'smc' -> ('smc', None: every tunable parameter)."""
    if name not in TUNABLE:
        raise ValueError(f"unknown variant {name!r}; expected one of {', '.join(TUNABLE)}")
    law, _, ablation = name.partition('-')
    return law, (SURFACE if ablation else None)


@dataclass(frozen=True, eq=False)
class SearchSpace:
    """The flattened box of the tunable parameters of one variant."""

    variant: str  # the control law
    params: tuple  # schema.Param, in schema order
    slices: dict  # parameter name -> slice of the flat vector
    names: tuple  # one label per coordinate, e.g. 'gains.kp[0]', 'fuzzy.e_sets.c'
    lower: np.ndarray  # (dim,)
    upper: np.ndarray  # (dim,)
    name: str = ''  # what was asked for: the variant, or an ablation such as 't2fsmc-surface'

    @classmethod
    def for_variant(cls, name: str) -> 'SearchSpace':
        """The space of a variant, or of an ablation (module docstring)."""
        variant, only = parse_tunable(name)
        params = tuple(p for p in schema.PARAMS if p.tunable and p.used_by(variant)
                       and (only is None or p.name in only))
        slices, names, lo, hi = {}, [], [], []
        i = 0
        for p in params:
            if p.type not in ('double', 'double_array'):
                raise TypeError(f'{p.name}: only doubles can be tuned, not {p.type}')
            n = p.size
            slices[p.name] = slice(i, i + n)
            names += [p.name] if p.type == 'double' else [f'{p.name}[{k}]' for k in range(n)]
            s_lo, s_hi = p.search_range
            lo += [float(s_lo)] * n
            hi += [float(s_hi)] * n
            i += n
        lower, upper = np.array(lo), np.array(hi)
        lower.flags.writeable = False
        upper.flags.writeable = False
        return cls(variant=variant, params=params, slices=slices, names=tuple(names),
                   lower=lower, upper=upper, name=name)

    @property
    def dim(self) -> int:
        return int(self.lower.size)

    @property
    def param_names(self) -> tuple:
        return tuple(p.name for p in self.params)

    # -----------------------------------------------------------------------------------------

    def repair(self, X) -> np.ndarray:
        """X (..., dim) mapped onto valid parameter sets (module docstring, steps 1-3)."""
        X = np.clip(np.array(X, dtype=float), self.lower, self.upper)
        for lo_name, hi_name in SIGMA_PAIRS:
            if lo_name not in self.slices:
                continue
            i, j = self.slices[lo_name].start, self.slices[hi_name].start
            a, b = X[..., i], X[..., j]
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            bound = min(self.upper[i], self.upper[j])
            narrow = hi - lo < MIN_SIGMA_GAP
            hi = np.where(narrow, np.minimum(lo + MIN_SIGMA_GAP, bound), hi)
            lo = np.where(narrow & (hi - lo < MIN_SIGMA_GAP), hi - MIN_SIGMA_GAP, lo)
            X[..., i], X[..., j] = lo, hi
        lo_name, hi_name = CENTROID_PAIR
        if lo_name in self.slices:
            sl, su = self.slices[lo_name], self.slices[hi_name]
            a, b = np.sort(X[..., sl], axis=-1), np.sort(X[..., su], axis=-1)
            X[..., sl], X[..., su] = np.minimum(a, b), np.maximum(a, b)
        return X

    def decode(self, X, base_values: dict | None = None) -> dict:
        """Value dict for candidates X (P, dim) (or (dim,) for one set, giving plain values).

        ``base_values`` (default ``schema.defaults(variant, preset=False)``) supplies every
        parameter that is not tuned; tuned entries become arrays with leading axis P ((P,) or
        (P, n)). The result is repaired (module docstring), so every candidate passes
        ``schema.validate``.
        """
        X = np.asarray(X, dtype=float)
        if X.shape[-1] != self.dim:
            raise ValueError(f'expected candidates with {self.dim} coordinates, '
                             f'got shape {X.shape}')
        single = X.ndim == 1
        X = self.repair(X[None] if single else X)
        values = dict(schema.defaults(self.variant, preset=False) if base_values is None
                      else base_values)
        values['variant'] = self.variant
        for p in self.params:
            col = X[..., self.slices[p.name]]
            if p.type == 'double':
                col = col[..., 0]
            values[p.name] = col
        return self.row(values, 0) if single else values

    def encode(self, values: dict) -> np.ndarray:
        """The flat vector (..., dim) of the tuned entries of ``values`` (no repair, no clip)."""
        parts = []
        for p in self.params:
            v = np.asarray(values[p.name], dtype=float)
            parts.append(v[..., None] if p.type == 'double' else v)
        lead = np.broadcast_shapes(*(a.shape[:-1] for a in parts))
        return np.concatenate([np.broadcast_to(a, lead + a.shape[-1:]) for a in parts], axis=-1)

    def row(self, values: dict, i: int) -> dict:
        """Candidate i of a decoded batch as a plain value dict (Python floats and lists)."""
        out = dict(values)
        for p in self.params:
            out[p.name] = np.asarray(values[p.name])[i]
        return plain(out)

