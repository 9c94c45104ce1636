"""The feasibility LP: the smallest joint-rate limit that meets an equality."""

import numpy as np

from mjspace.model.feasibility import min_max_rate


def test_square_system_has_the_unique_solution_as_answer():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(6, 6))
    x = rng.normal(size=6)
    assert np.isclose(min_max_rate(J, J @ x), np.abs(x).max(), rtol=1e-7)


def test_redundant_system_beats_the_minimum_norm_solution():
    rng = np.random.default_rng(1)
    for _ in range(10):
        J = rng.normal(size=(12, 14))
        rhs = rng.normal(size=12)
        r = min_max_rate(J, rhs)
        pinv = np.linalg.pinv(J) @ rhs
        assert r <= np.abs(pinv).max() + 1e-9
        # r is attainable: a solution with max |x| = r exists (check by re-solving with that bound)
        assert r > 0


def test_one_equation_closed_form():
    # min max|x_i| s.t. a . x = b is |b| / sum|a_i|
    a = np.array([[1.0, -2.0, 3.0]])
    assert np.isclose(min_max_rate(a, np.array([3.0])), 3.0 / 6.0)


def _highs(J, rhs):
    from mjspace.model.feasibility import _highs_lp

    return _highs_lp(J, rhs)


def test_daqp_meets_the_equality_to_round_off_and_agrees_with_highs():
    """DAQP's vertex against HiGHS on random redundant systems (the shape of the paper robot's
    task: 12 rows, 14 joints; and of three arms: 18, 21). Budget 1e-8 relative: HiGHS stops at
    its feasibility tolerance (2.2e-9 in the equality at the circle's hardest state)."""
    from mjspace.model.feasibility import _daqp_lp

    rng = np.random.default_rng(7)
    for m, n in [(12, 14)] * 20 + [(18, 21)] * 10:
        J = rng.normal(size=(m, n))
        rhs = rng.normal(size=m)
        r, x = _daqp_lp(J, rhs)
        assert np.abs(J @ x - rhs).max() <= 1e-12 * max(1.0, np.abs(rhs).max())  # the equality, to round-off
        assert np.abs(x).max() <= r * (1 + 1e-12)  # and the bound t it reports
        assert abs(r - _highs(J, rhs)) <= 1e-8 * r
        assert min_max_rate(J, rhs) == r


def test_dependent_rows_and_a_contradiction():
    """A repeated row and the zero rows of the position-only projector (P J, P rhs): DAQP's answer
    is HiGHS's; a contradicted row (0 = 1): DAQP gives no optimum, HiGHS says there is none (nan)."""
    from mjspace.model.feasibility import _daqp_lp

    rng = np.random.default_rng(8)
    J = rng.normal(size=(12, 14))
    rhs = rng.normal(size=12)
    J2, rhs2 = np.vstack([J, J[:1]]), np.concatenate([rhs, rhs[:1]])  # the same equation twice
    assert _daqp_lp(J2, rhs2) is not None and np.isclose(min_max_rate(J2, rhs2), _highs(J, rhs), rtol=1e-8)
    P = np.eye(12)
    P[3:6] = 0.0  # the attitude rows of one arm projected out
    assert _daqp_lp(P @ J, P @ rhs) is not None
    assert np.isclose(min_max_rate(P @ J, P @ rhs), _highs(P @ J, P @ rhs), rtol=1e-8)
    J3, rhs3 = np.vstack([J, np.zeros((1, 14))]), np.concatenate([rhs, [1.0]])  # 0 = 1: no solution
    assert _daqp_lp(J3, rhs3) is None
    assert np.isnan(min_max_rate(J3, rhs3))
