"""The relaxed problem's rows at the measured attitude, turned from the identity's (ClosedChainRows.turned),
against the rows made directly from the grasp matrix at that attitude (a QR and a solve)."""

from __future__ import annotations

import numpy as np
from controller_states import make_task

from mjspace.control.pieces.closed_chain import ClosedChainRows
from mjspace.control.task import MeasuredGrasp
from mjspace.model.lie import so3_exp

# Round-off of a few 3 x 3 products on entries of order 1 (|r_i| <= 0.5 m): measured 3.3e-16 on G_left, 5.6e-16 on
# the projectors; 1e-14 is ~50 ulps.
TURN_TOL = 1e-14


def test_turned_rows_are_the_rows_of_the_turned_grasp(chain):
    ev = make_task(chain).eval
    upright = ClosedChainRows(ev.grasp_transpose(np.eye(3)).T, free_rotation=False)
    rng = np.random.default_rng(7)
    for _ in range(20):
        R = so3_exp(rng.normal(size=3) * 1.5)  # attitudes up to a few rad from the identity
        grasp = MeasuredGrasp(ev, R)
        G = grasp.G
        direct, turned = ClosedChainRows(G, free_rotation=False), upright.turned(grasp)
        assert turned.G is G and turned.T.shape == direct.T.shape == (12, 12)
        # the target rows are unique (G's left inverse of least norm): equal
        np.testing.assert_allclose(turned.G_left, direct.G_left, rtol=0, atol=TURN_TOL)
        # the internal rows: another orthonormal basis of the same motions (equal projectors), none a target twist
        U = turned.U_n
        np.testing.assert_allclose(U.T @ U, np.eye(6), rtol=0, atol=TURN_TOL)
        np.testing.assert_allclose(U @ U.T, direct.U_n @ direct.U_n.T, rtol=0, atol=TURN_TOL)
        assert np.abs(U.T @ G.T).max() <= TURN_TOL
        np.testing.assert_array_equal(turned.T, np.vstack([turned.G_left, U.T]))
    # a wrong attitude is caught: the rows turned by another R are not these
    R2 = so3_exp(np.array([0.0, 0.0, 0.3]))
    G = MeasuredGrasp(ev, R).G
    assert np.abs(upright.turned(MeasuredGrasp(ev, R2)).U_n.T @ G.T).max() > 1e-3
