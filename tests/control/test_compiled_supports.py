"""The Farkas check's compiled support sums (control/compiled_supports.py) are farkas.support_sums, bit for bit
(not to a tolerance: the same products, the same maxima, numpy's own pairwise order of the row sums), and
the QP controller takes them with the compiled evaluator only. (The margin on random problems, with either
sums: test_step_fast_paths.py.)
"""

from __future__ import annotations

import numpy as np
import pytest
from controller_states import make_task, path

from mjspace.control import farkas_margin, make_controller
from mjspace.control.compiled_supports import support_sums as supports
from mjspace.control.farkas import support_sums


def _bits(*x: float) -> bytes:
    return np.array(x, dtype=float).tobytes()


def _numpy_supports(v, lo, hi):
    with np.errstate(invalid="ignore"):
        return support_sums(v, lo, hi)


def test_the_compiled_support_sums_are_numpys_bit_for_bit():
    """Every length from 0 to 140 (numpy's sum changes its order at 8 and 128 entries; beyond 128 the
    kernel leaves the sum to numpy), magnitudes over 12 decades, zero and signed-zero entries, unbounded
    sides (0 * inf: a nan term, dropped) and fixed variables (lo = hi)."""
    rng = np.random.default_rng(21)
    for n in range(141):
        for k in range(60):
            v = rng.normal(size=n) * 10.0 ** rng.integers(-6, 6, size=n)
            lo, hi = -rng.uniform(0, 2, n), rng.uniform(0, 2, n)
            if n:
                pick = lambda n=n: rng.integers(0, n, size=max(1, n // 3))  # noqa: E731
                if k % 3 == 0:
                    v[pick()] = 0.0
                if k % 4 == 0:
                    lo[pick()] = -np.inf
                if k % 5 == 0:
                    hi[pick()] = np.inf
                if k % 7 == 0:
                    v[pick()] = -0.0
                if k % 11 == 0:
                    lo[:] = hi[:] = rng.normal(size=n)
                if k % 13 == 0:
                    v[:] = 0.0
            assert _bits(*supports(v, lo, hi)) == _bits(*_numpy_supports(v, lo, hi)), (n, k)


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_the_controller_proves_with_the_compiled_sums_what_numpy_proves(chain, theta0, solver):
    """The relaxed problems and multipliers of a path that leaves Eq. 22 infeasible (a twist far beyond the
    rate limits): the same margin, bit for bit, whichever sums; the compiled ones only with the compiled
    evaluator."""
    task = make_task(chain, solver=solver)
    ctrl = make_controller(task)
    assert ctrl._supports is supports
    assert make_controller(make_task(chain, solver=solver, evaluator="numpy"))._supports is None
    proven = 0
    for t in path(task, theta0, k=8):
        t.rhs[:] = t.rhs * 40.0  # far beyond what the rate limits allow: Eq. 22 infeasible
        qp, sol = ctrl._solve("relaxed", t)
        assert sol.status == "solved"
        got = farkas_margin(qp, sol.y_eq, sol.y_in, drop=ctrl._miss, supports=supports)
        assert _bits(got) == _bits(farkas_margin(qp, sol.y_eq, sol.y_in, drop=ctrl._miss))
        proven += ctrl.proves_infeasible(qp, sol)
    assert proven > 0  # the certificate was there to be checked
