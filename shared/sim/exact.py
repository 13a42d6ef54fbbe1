"""Arithmetic that gives the same bits on every CPU, for the CPU-side planner.

numpy picks some kernels by the CPU it runs on: a matrix product calls BLAS (OpenBLAS
chooses its kernel for the processor), and exp, pow and friends take SIMD code on some
ISAs (AVX-512) and libm on others; each may round or order a sum differently. MPPI feeds
every plan back into the next, so a last-bit difference grows into another episode some
hundred steps on: the same MPC run gave other fitnesses on an AVX-512 host and an AVX2
one (docs/results.md, "Reproducing an MPC run"). Elementwise IEEE products and sums in a
fixed order, Python's float operations and `math` are the same everywhere.
"""

from __future__ import annotations

import numpy as np


def ordered_dot(weights: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Σ_i weights[i] · rows[i], one row after another (rows: (n, ...) -> (...))."""
    total = np.zeros(rows.shape[1:])
    for w, row in zip(weights, rows, strict=True):
        total += float(w) * row
    return total


def dot3(a: np.ndarray, b: np.ndarray) -> float:
    """a · b for 3-vectors, in Python floats."""
    return float(a[0]) * float(b[0]) + float(a[1]) * float(b[1]) + float(a[2]) * float(b[2])
