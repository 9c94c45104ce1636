"""The control step's shortcuts compute what the step did before them, bit for bit (not to a tolerance:
the same floating-point operations on the same numbers, so any difference is a bug):

- the measured grasp (MeasuredGrasp) makes G_meas only when it is read, as grasp_transpose made it,
  and tells an equal G_meas from its grasp points alone (same_grasp is np.array_equal of the two G);
- the relaxed rows turned to the measured attitude (TurnedRows) make G_left at once and T, U_n when
  first read, in any order, or T at once from the same batched product as G_left (the relaxed problem's):
  equal to the rows turned all at once;
- the relaxed rows are kept while G_meas is equal and remade when the attitude changes;
- the closure error takes the measured grasp's points: equal to desired_ee's own;
- the damped regularisation's weights and the rate limit's lower bound are made once per weight
  vector and limit: equal to the product and the negation;
- the Farkas margin without np.stack: equal to the formula with it, with numpy's support sums and with the
  compiled ones;
- a built problem shares only its empty inequality arrays with the builder's template;
- the task rows' products written into the problem in place: equal to the products made as new arrays.
"""

from __future__ import annotations

import numpy as np
import pytest
from controller_states import make_task, path, start_terms

from mjspace.control import QPProblem, farkas_margin, make_controller
from mjspace.control.compiled_supports import support_sums as supports
from mjspace.control.farkas import ROUND_OFF
from mjspace.control.pieces.base import Layout
from mjspace.control.pieces.closed_chain import ClosedChainRows
from mjspace.control.task import MeasuredGrasp
from mjspace.model.lie import so3_exp

ROWS = ("G_left", "T", "U_n")


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


def _turned_at_once(up: ClosedChainRows, R: np.ndarray) -> dict[str, np.ndarray]:
    """The turned rows as they were made before T and U_n became lazy: every array at once, in this order."""
    n6 = up.G.shape[1]
    k, m = n6 // 3, up.U_n.shape[1]
    T = np.empty((up.nt + m, n6))
    T[up.nt :] = (up.U_n.T.reshape(m, k, 3) @ R.T).reshape(m, n6)
    U_n = T[up.nt :].T
    G_left = (R @ (up.G_left.reshape(6, k, 3) @ R.T).reshape(2, 3, n6)).reshape(6, n6)
    T[: up.nt] = G_left[: up.nt]
    return {"G_left": G_left, "T": T, "U_n": U_n}


def _attitudes(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [so3_exp(rng.normal(size=3) * 1.5) for _ in range(n)]


def test_the_lazy_turned_rows_are_the_rows_made_at_once(chain):
    ev = make_task(chain).eval
    up = ClosedChainRows(ev.grasp_transpose(np.eye(3)).T, free_rotation=False)
    for R in _attitudes(10, 3):
        want = _turned_at_once(up, R)
        for order, with_T in ((ROWS, False), (ROWS[::-1], False), (("U_n", "G_left", "T"), False), (ROWS, True)):
            got = up.turned(MeasuredGrasp(ev, R), with_T)  # with_T: T made at once, in one product with G_left
            for name in order:
                a = getattr(got, name)
                assert a.shape == want[name].shape and a.strides == want[name].strides, name
                assert _bits(a) == _bits(want[name]), name
        # U_n is T's internal rows, transposed (a view: the relaxed rows and delta read the same numbers)
        assert np.shares_memory(got.U_n, got.T)


def test_the_measured_grasp_makes_g_meas_as_grasp_transpose_did_and_only_when_read(chain):
    ev = make_task(chain).eval
    for R in _attitudes(5, 4):
        grasp = MeasuredGrasp(ev, R)
        assert grasp._G is None  # not made until read
        want = np.ascontiguousarray(ev.grasp_transpose(R).T)
        G = grasp.G
        assert G is grasp.G and not G.flags.writeable and G.flags.c_contiguous
        assert _bits(G) == _bits(want)


def test_same_grasp_is_the_elementwise_test_of_the_two_grasp_matrices(chain):
    """same_grasp answers np.array_equal(G_a, G_b) without making them: on other attitudes, equal copies,
    every entry of R moved by one ulp either way (some entries may leave the grasp points as they are),
    and signed zeros."""
    ev = make_task(chain).eval
    R0 = _attitudes(1, 5)[0]
    cases = [(R0, R0.copy()), (R0, _attitudes(1, 6)[0])]
    for i in range(3):
        for j in range(3):
            for direction in (np.inf, -np.inf):
                R1 = R0.copy()
                R1[i, j] = np.nextafter(R1[i, j], direction)
                cases.append((R0, R1))
    Z = np.diag([1.0, 1.0, 1.0])  # zeros off the diagonal, and the same with -0.0
    cases.append((Z, np.where(Z == 0.0, -0.0, Z)))
    answers = set()
    for Ra, Rb in cases:
        a, b = MeasuredGrasp(ev, Ra), MeasuredGrasp(ev, Rb)
        want = np.array_equal(ev.grasp_transpose(Ra), ev.grasp_transpose(Rb))
        assert a.same_grasp(b) == b.same_grasp(a) == want
        answers.add(want)
    assert answers == {True, False}  # both answers were asked for


def test_the_relaxed_rows_are_kept_while_g_meas_is_equal_and_remade_when_it_changes(chain, theta0):
    task = make_task(chain, solver="daqp")
    ctrl = make_controller(task)
    piece = ctrl.task_piece
    t0, t1 = path(task, theta0, 2)
    r0 = piece.measured_rows(t0)
    assert piece.measured_rows(t0) is r0  # the same step: the same rows
    again = start_terms(task, t0.theta)  # a new step at the same state
    assert again.measured is not t0.measured and piece.measured_rows(again) is r0
    r1 = piece.measured_rows(t1)  # the target turned
    assert r1 is not r0 and not np.array_equal(t1.G_meas, t0.G_meas)
    for name in ROWS:
        assert _bits(getattr(r1, name)) == _bits(_turned_at_once(piece._upright, t1.measured.R)[name])


def test_the_closure_error_from_the_measured_grasp_is_desired_ees_own(chain, theta0):
    task = make_task(chain)
    ev = task.eval
    for t in path(task, theta0, 3):
        st = t.state
        p, R = ev.desired_ee(st.target_p, st.target_R)
        assert _bits(task.closure_error(t)) == _bits(ev.pose_error(st, p, R))


def test_the_damped_regularisation_is_the_product_and_follows_its_weights(chain, theta0):
    task = make_task(chain, solver="daqp", rate_limit=0.05)
    ctrl = make_controller(task)
    mu = task.settings.relax_damping
    terms = path(task, theta0, 2)
    n = chain.n
    for t in terms:
        assert _bits(ctrl.relaxed_problem(t).P_diag[:n]) == _bits(mu * task.w_diag)
    task.w_diag = 2.0 * task.w_diag  # new weights: a new product
    assert _bits(ctrl.relaxed_problem(terms[0]).P_diag[:n]) == _bits(mu * task.w_diag)


def test_the_rate_limits_lower_bound_is_made_once_per_limit(chain, theta0):
    task = make_task(chain, solver="daqp")
    ctrl = make_controller(task)
    terms = path(task, theta0, 2)
    n = chain.n
    for t in terms:
        qp = ctrl.problem(t)
        assert _bits(qp.lb[:n]) == _bits(-task.rate_limit) and _bits(qp.ub[:n]) == _bits(task.rate_limit)
    task.rate_limit = 0.5 * task.rate_limit  # a new limit: a new lower bound
    assert _bits(ctrl.problem(terms[0]).lb[:n]) == _bits(-task.rate_limit)


def _margin_with_stack(qp: QPProblem, y_eq, y_in, drop=None) -> float:
    """farkas_margin as it was written with np.stack."""

    def supports(V, lo, hi):
        t = np.maximum(V * hi, V * lo)
        t[np.isnan(t)] = 0.0
        return t.sum(axis=1)

    w = y_eq @ qp.A_eq
    if y_in.size:
        w = w + y_in @ qp.A_in
    if drop is not None:
        w[drop] = 0.0
    beta = float(y_eq @ qp.b_eq)
    with np.errstate(invalid="ignore"):
        box_w, box_minus_w = supports(np.stack((w, -w)), qp.lb, qp.ub)
        in_minus_y, in_y = supports(np.stack((-y_in, y_in)), qp.l_in, qp.u_in) if y_in.size else (0.0, 0.0)
    upper = float(box_w) + float(in_minus_y)
    lower = float(box_minus_w) + float(in_y)
    return max([b - h - ROUND_OFF * (abs(b) + abs(h)) for b, h in ((beta, upper), (-beta, lower))])


@pytest.mark.parametrize("mi", [0, 3])
def test_the_farkas_margin_is_the_formula_with_stack(mi):
    """Random problems with unbounded variables and rows, zero multipliers on some of them, dropped columns."""
    rng = np.random.default_rng(11)
    me, nv = 5, 12
    layout = Layout(n=nv, var={"thetadot": slice(0, nv)}, eq={}, ineq={}, nv=nv, n_eq=me, n_in=mi)
    for k in range(300):
        qp = QPProblem(layout)
        qp.A_eq[:] = rng.normal(size=(me, nv))
        qp.b_eq[:] = rng.normal(size=me) * 3
        qp.lb[:], qp.ub[:] = -rng.uniform(0.1, 1, nv), rng.uniform(0.1, 1, nv)
        qp.lb[rng.random(nv) < 0.2] = -np.inf
        qp.ub[rng.random(nv) < 0.2] = np.inf
        if mi:
            qp.A_in[:] = rng.normal(size=(mi, nv))
            qp.l_in[:], qp.u_in[:] = -rng.uniform(0, 1, mi), rng.uniform(0, 1, mi)
            qp.u_in[rng.random(mi) < 0.3] = np.inf
        y_eq, y_in = rng.normal(size=me), rng.normal(size=mi)
        y_in[rng.random(mi) < 0.3] = 0.0
        drop = slice(nv - 3, nv) if k % 2 else None
        want = _margin_with_stack(qp, y_eq, y_in, drop=drop)
        for sums in (None, supports):  # numpy's support sums, and their compiled twin (test_compiled_supports.py)
            got = farkas_margin(qp, y_eq, y_in, drop=drop, supports=sums)
            assert np.float64(got).tobytes() == np.float64(want).tobytes(), (k, got, want, sums)


def test_built_problems_share_only_their_empty_inequality_arrays(chain, theta0):
    task = make_task(chain, solver="daqp")
    ctrl = make_controller(task)
    t = path(task, theta0, 1)[0]
    for builder in (ctrl.builder, ctrl.relaxed_builder):
        a, b = builder(t), builder(t)
        for name in ("P_diag", "q", "A_eq", "b_eq", "A_in", "l_in", "u_in", "lb", "ub"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.size == 0 or not np.shares_memory(x, y), name
        assert a.A_in.size == 0  # the paper's composition has no inequality rows: its empty arrays are shared


def test_the_task_rows_are_written_in_place_as_the_products_were(chain, theta0):
    """The closed-chain rows' products are written into the problem (np.matmul's out): the same numbers as the
    products made as new arrays, bit for bit, in Eq. 22 and in the relaxed problem, feasible and not."""
    for limit in (0.5, 0.05):
        task = make_task(chain, solver="daqp", rate_limit=limit)
        ctrl = make_controller(task)
        piece, n = ctrl.task_piece, chain.n
        for t in path(task, theta0, 4):
            eq22, relaxed = ctrl.problem(t), ctrl.relaxed_problem(t)
            T, T_meas = piece.closed_chain_rows(t).T, piece.measured_rows(t).T
            assert _bits(eq22.A_eq) == _bits(T @ t.J) and _bits(eq22.b_eq) == _bits(T @ t.rhs)
            assert _bits(relaxed.A_eq[:, :n]) == _bits(T_meas @ t.J) and _bits(relaxed.b_eq) == _bits(T_meas @ t.rhs)


@pytest.mark.parametrize("robot", ["paper", "three_arm"])
def test_the_relaxed_problems_rows_in_one_product_are_the_lazy_rows(robot):
    """T made at once with G_left (one batched product over all the blocks: numpy makes one BLAS call per
    block either way) against T made when first read, for two and three end effectors."""
    from mjspace.model.kinematics import ChainModel
    from mjspace.robot.description import packaged_robot

    ev = make_task(ChainModel(packaged_robot(robot))).eval
    up = ClosedChainRows(ev.grasp_transpose(np.eye(3)).T, free_rotation=False)
    for R in _attitudes(20, 5):
        at_once, lazy = up.turned(MeasuredGrasp(ev, R), with_T=True), up.turned(MeasuredGrasp(ev, R))
        for name in ROWS:
            a, b = getattr(at_once, name), getattr(lazy, name)
            assert a.shape == b.shape and a.strides == b.strides and _bits(a) == _bits(b), name


def test_the_relaxed_problems_constant_part_is_written_once_and_counts_as_costed(chain, theta0):
    """The miss block's -I, unit costs and held bounds are in the builder's empty problem (Piece.constant), so
    every built problem has them without the piece writing them; a later cost on the block adds to them."""
    from mjspace.control.pieces.closed_chain import MISS

    task = make_task(chain, solver="daqp")
    builder = make_controller(task).relaxed_builder
    empty, s = builder._empty, builder.layout.var[MISS]
    rows, nt = builder.layout.eq["closed_chain"], 6
    assert _bits(empty.A_eq[rows.start : rows.start + nt, s.start : s.start + nt]) == _bits(-np.eye(nt))
    assert _bits(empty.P_diag[s]) == _bits(np.ones(nt + 1))
    assert (empty.lb[s.stop - 1], empty.ub[s.stop - 1]) == (1.0, 1.0) and np.isinf(empty.lb[s.start : s.stop - 1]).all()
    qp = builder(start_terms(task, theta0))
    extra = np.arange(1.0, nt + 2)
    qp.add_cost(MISS, P_diag=extra)
    assert _bits(qp.P_diag[s]) == _bits(np.ones(nt + 1) + extra)
    assert _bits(builder._empty.P_diag[s]) == _bits(np.ones(nt + 1))  # the template is not written by a step
