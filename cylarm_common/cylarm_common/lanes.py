"""How batched arrays reach the kernels: n arms side by side as lanes (NumPy side, no Numba).

A kernel evaluates n arms at once, each arm a lane of every array it reads, so that its loops
run over arms and LLVM vectorises them (4 arms per AVX2 instruction; an arm's own arithmetic
is the same whatever n is). The layouts:

* a per-joint quantity (q, e, u, ...) of n arms: a flat (3n,) array, joint j of arm i at column
  ``j * n + i``; batch 1 is the arm's own (3,) array;
* per-joint parameter rows (the law block, the plant configuration): (rows, 3n), same columns;
  batch 1 is the arm's (rows, 3) block;
* per-arm parameters (the fuzzy row): (size, n), arm i in column i.

Every array is float64 (hit counters int64), C-contiguous and writeable: one layout, so one
compiled version of each kernel (a Fortran-ordered, strided or read-only array would be another
type to Numba, compiled again). The helpers below always return new arrays of that layout.
"""
from __future__ import annotations

import numpy as np


def batch_index(shape: tuple, batch: tuple):
    """Row of a packed (prod(shape), ...) array that each element of `batch` uses (int64, flat).

    Parameters are packed with their own batch `shape` (broadcastable to `batch`); this index
    gathers the row of each arm, so broadcasting never needs a copy of the packed parameters.
    """
    if shape == batch:
        return np.arange(int(np.prod(batch, dtype=np.int64)), dtype=np.int64)
    rows = np.arange(int(np.prod(shape, dtype=np.int64)), dtype=np.int64).reshape(shape)
    return np.broadcast_to(rows, batch).ravel()


def joints(rows: np.ndarray) -> np.ndarray:
    """(..., 3) per-arm rows -> the (3n,) lanes of a per-joint quantity (a new array)."""
    return np.array(rows.reshape(-1, 3).T, order='C').reshape(-1)


def arms(lanes: np.ndarray, n: int) -> np.ndarray:
    """(3n,) lanes -> (n, 3) rows, one per arm (a view)."""
    return lanes.reshape(3, n).T


def blocks(packed: np.ndarray, index) -> np.ndarray:
    """(m, rows, 3) packed per-joint blocks, arm i using block index[i] -> (rows, 3n)."""
    picked = packed[index]                       # (n, rows, 3)
    return np.array(picked.transpose(1, 2, 0), order='C').reshape(packed.shape[1], -1)


def columns(packed: np.ndarray, index) -> np.ndarray:
    """(m, size) packed per-arm rows, arm i using row index[i] -> (size, n)."""
    return np.array(packed[index].T, order='C')
