"""The compiled kernels' arrays handed to Python in one buffer, and where each one sits in it.

numba boxes every array a kernel returns into a new numpy object, about a microsecond each
(measured: 9.9 us for eight small arrays, 7.1 us for one buffer and eight views of it), and
chain_terms returned 21 of them. The packed kernels here copy those arrays into one float
buffer (one object to box), each at an offset that is a multiple of 4 entries, so that every
array keeps the 32-byte alignment numba's own allocations gave it; :class:`Packing` says where
each one is, and the compiled state makes a view of an array only when it is first read (a
control step reads 8 of the 21). Measured side by side in one process, the compiled call with
its Python: 61.7 -> 53.3 us. The values are the kernels' own, copied: bit for bit what the
unpacked kernels return (tests/model/test_compiled_packing.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .compiled_kernels import chain_state
from .compiled_terms import chain_terms

__all__ = ["Packing", "STATE_ARRAYS", "TERMS_ARRAYS", "chain_state_packed", "chain_terms_packed", "ALIGN"]

ALIGN = 4  # entries: every array starts at a multiple of 4 doubles (32 bytes) from the buffer's start

# ChainState's arrays in the order chain_state returns them, then what chain_terms adds
# (Hm = H^T, C-ordered: the H_mc TaskTerms carries).
STATE_ARRAYS = ("frames", "S", "Xi", "H", "LI", "K", "Js", "T6", "J", "r", "GT", "JJt", "L", "Z", "Y", "M")
TERMS_ARRAYS = ("e", "rhs", "Hb", "grad", "Hm")


def _padded(size: int) -> int:
    return -(-size // ALIGN) * ALIGN


class Packing:
    """Where each array of a packed kernel's buffer is, for a chain of N end effectors, n joints and
    ns frame slots per arm (ChainEvaluator.ns)."""

    def __init__(self, N: int, n: int, ns: int):
        m = 6 * N
        shapes = {
            "frames": (N, ns, 4, 4),
            "S": (n + 1, 6, 6),
            "Xi": (n, 6),
            "H": (n, 6),
            "LI": (6, 6),
            "K": (6, n),
            "Js": (N, 6, n),
            "T6": (2 * N, 6, 6),
            "J": (m, n),
            "r": (N, 3),
            "GT": (m, 6),
            "JJt": (m, m),
            "L": (m, m),
            "Z": (m, 6),
            "Y": (n, 6),
            "M": (6, 6),
            "e": (m,),
            "rhs": (m,),
            "Hb": (6, 6),
            "grad": (n,),
            "Hm": (6, n),
        }
        self.fields: dict[str, tuple[slice, tuple[int, ...]]] = {}  # name -> (its entries, its shape)
        o = 0
        for name in STATE_ARRAYS + TERMS_ARRAYS:
            size = math.prod(shapes[name])
            self.fields[name] = (slice(o, o + size), shapes[name])
            o += _padded(size)
            if name == STATE_ARRAYS[-1]:
                self.state_size = o  # chain_state_packed's buffer
        self.terms_size = o  # chain_terms_packed's buffer
        self.N, self.ns = N, ns

    def view(self, buf: np.ndarray, name: str) -> np.ndarray:
        """The array `name` in a packed buffer: a view, C-contiguous, of its shape."""
        entries, shape = self.fields[name]
        return buf[entries].reshape(shape)


@njit(cache=True, error_model="numpy")
def _flat(a: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """a's entries in C order, 1-D (a view where a is C-contiguous, else a copy)."""
    return np.ascontiguousarray(a).ravel()


@njit(cache=True, error_model="numpy")
def _pack(flats: tuple) -> np.ndarray:  # pragma: no cover - compiled
    """The 1-D arrays' entries, each from a multiple of ALIGN entries, in one new buffer. The arrays
    come flat (_flat), all of one type, so that this is a plain loop over a homogeneous tuple: with
    numba's literal_unroll over the arrays as they are (1 to 4 dimensions) it took 7.3 s of the
    first run's compile, measured, against well under a second."""
    size = 0
    for a in flats:
        size += -(-a.size // ALIGN) * ALIGN
    buf = np.empty(size)
    o = 0
    for a in flats:
        buf[o : o + a.size] = a
        o += -(-a.size // ALIGN) * ALIGN
    return buf


@njit(cache=True, error_model="numpy")
def chain_state_packed(
    base_p: np.ndarray, base_R: np.ndarray, theta: np.ndarray, consts: tuple, w_diag: np.ndarray, ns: int
) -> tuple:  # pragma: no cover - compiled
    """compiled_kernels.chain_state with its arrays in one buffer (STATE_ARRAYS): (buf, mw, lam_min, ok)."""
    X, S, Xi, H, LI, K, Js, T6, J, r, GT, JJt, L, Z, Y, M, mw, lam, ok = chain_state(
        base_p, base_R, theta, consts, w_diag, ns
    )
    flats = (
        _flat(X), _flat(S), _flat(Xi), _flat(H), _flat(LI), _flat(K), _flat(Js), _flat(T6), _flat(J), _flat(r),
        _flat(GT), _flat(JJt), _flat(L), _flat(Z), _flat(Y), _flat(M),
    )  # fmt: skip
    return _pack(flats), mw, lam, ok


@njit(cache=True, error_model="numpy")
def chain_terms_packed(
    base_p: np.ndarray,
    base_R: np.ndarray,
    theta: np.ndarray,
    consts: tuple,
    grasp_R: np.ndarray,
    w_diag: np.ndarray,
    w2: np.ndarray,
    arm_of: np.ndarray,
    ns: int,
    ref_p: np.ndarray,
    R_ref: np.ndarray,
    free_rotation: bool,
    twist: np.ndarray,
    gain: float,
    u: np.ndarray,
    index_s: bool,
    need_gradient: bool,
) -> tuple:  # pragma: no cover - compiled
    """compiled_terms.chain_terms with its arrays in one buffer (STATE_ARRAYS, then TERMS_ARRAYS):
    (buf, mw, lam_min, ok, ms, ok_grad). The goal attitude is not in it: it is R_ref, or the state's
    own target attitude when free_rotation (chain_terms returns one of the two)."""
    X, S, Xi, H, LI, K, Js, T6, J, r, GT, JJt, L, Z, Y, M, mw, lam, ok, _, e, rhs, ms, Hb, grad, ok_grad = chain_terms(
        base_p, base_R, theta, consts, grasp_R, w_diag, w2, arm_of, ns,
        ref_p, R_ref, free_rotation, twist, gain, u, index_s, need_gradient,
    )  # fmt: skip
    flats = (
        _flat(X), _flat(S), _flat(Xi), _flat(H), _flat(LI), _flat(K), _flat(Js), _flat(T6), _flat(J), _flat(r),
        _flat(GT), _flat(JJt), _flat(L), _flat(Z), _flat(Y), _flat(M), _flat(e), _flat(rhs), _flat(Hb), _flat(grad),
        _flat(H.T),
    )  # fmt: skip
    buf = _pack(flats)
    return buf, mw, lam, ok, ms, ok_grad
