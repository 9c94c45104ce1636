"""The Farkas check's support sums (farkas.support_sums), compiled: the same floating-point operations, in one call.

farkas.support_sums takes ten numpy calls on arrays of about 20 entries, and the np.errstate around it
another one: measured 10.1 us of the relaxed step's 13.5 us Farkas check, against about 1.5 us here.
Each term is max(v hi, v lo) for the rows v and -v, 0 where a product is nan (0 * inf), as there;
each row's sum is numpy's own for a 1-D float array: 0.0 + its pairwise sum (numpy's pairwise_sum:
a plain loop below 8 entries, eight partial sums up to 128; longer rows are left to numpy), which
tests/control/test_step_fast_paths.py checks bit for bit against np.sum. (The sign of a zero term
cannot change such a sum: x + -0.0 is x, and 0.0 + the pairwise sum is +0.0 where the sum is a zero.)
Imported only with the compiled evaluator (it imports numba), and loaded at once (:func:`warm_up`),
so that no kernel is loaded inside a closed loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..model.compiled_pages import release_llvm_pages
from . import farkas

__all__ = ["support_sums", "warm_up"]

_BLOCK = 128  # numpy's PW_BLOCKSIZE: below it, eight partial sums


@njit(cache=True, error_model="numpy")
def _pairwise(a: np.ndarray, n: int) -> float:  # pragma: no cover - compiled
    """numpy's pairwise_sum of a[:n] for n <= _BLOCK (numpy/_core/src/umath/loops_utils.h.src): a plain loop
    below 8 entries, else eight partial sums. (Beyond _BLOCK numpy halves the array recursively; numba's cache
    does not load a recursive kernel back (it crashed), so the caller leaves those to numpy.)"""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i, m = 8, n - n % 8
    while i < m:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return res


def support_sums(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
    """farkas.support_sums(v, lo, hi): (max of v^T x, max of -v^T x) over lo <= x <= hi, bit for bit (more than
    _BLOCK entries: farkas.support_sums itself)."""
    if v.shape[0] > _BLOCK:
        with np.errstate(invalid="ignore"):
            return farkas.support_sums(v, lo, hi)
    return _supports_kernel(v, lo, hi)


@njit(cache=True, error_model="numpy")
def _supports_kernel(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:  # pragma: no cover
    n = v.shape[0]
    t = np.empty((2, n))
    for i in range(n):
        for row in range(2):
            x = v[i] if row == 0 else -v[i]
            p, q = x * hi[i], x * lo[i]
            # np.maximum propagates nan, and the nan terms are set to 0
            t[row, i] = 0.0 if (p != p or q != q) else (p if p >= q else q)
    return 0.0 + _pairwise(t[0], n), 0.0 + _pairwise(t[1], n)


_loaded = False


def warm_up() -> None:
    """Load the kernels (numba's cache) with the argument types of a run, then release LLVM's pages again
    (compiled_pages: loading touched them); once per process."""
    global _loaded
    if not _loaded:
        support_sums(np.zeros(2), np.full(2, -1.0), np.ones(2))
        release_llvm_pages()
        _loaded = True
