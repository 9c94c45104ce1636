"""Fig. 3: the manipulability indices as the arms stretch the target along +x to the reach limit."""

from __future__ import annotations

import time

import numpy as np

from ..robot.schema import RobotDescription

__all__ = ["stretch_sweep"]


def _reach_limit(chain, x_lo: float, x_hi: float, tol: float, log: list) -> tuple[float, float]:
    """Bisect on grasp_configuration's UnreachableError: (last reachable x, first unreachable x)."""
    from ..errors import UnreachableError
    from ..model.ik import grasp_configuration

    while x_hi - x_lo > tol:
        x = 0.5 * (x_lo + x_hi)
        try:
            grasp_configuration(chain, [x, 0.0, 0.0])
            x_lo = x
        except UnreachableError as exc:
            log.append({"x": x, "error": str(exc)})
            x_hi = x
    return x_lo, x_hi


def _continuation(
    chain,
    manip,
    theta0: np.ndarray,
    x0: float,
    x_max: float,
    dx: float,
    u: np.ndarray,
    min_dx: float = 1e-5,
):
    """Follow one branch of grasps from theta0 at x0 along +x with min-norm Newton steps,
    halving the step where Newton fails, until the step falls below min_dx (the reach limit
    of this branch). Returns x [m], theta, mw, ms and sigma_min at every accepted step (so
    densely where the steps were halved, near the limit), and the first x not reached [m]."""
    from ..model.grasp import desired_ee_poses, ee_pose_error

    I3 = np.eye(3)[None]
    z3 = np.zeros((1, 3))

    def newton(theta, x):
        p_des, R_des = desired_ee_poses(np.array([x, 0.0, 0.0]), np.eye(3), chain.grasp)
        for _ in range(30):
            kin = chain.fk(z3, I3, theta[None])
            _, Jm = chain.jacobians(kin)
            e = ee_pose_error(p_des, R_des, kin.ee_p[0], kin.ee_R[0]).reshape(-1)
            if np.abs(e).max() < 1e-11:
                return theta, True
            step = np.linalg.lstsq(Jm[0], e, rcond=None)[0]
            if np.abs(step).max() > 0.2:
                return theta, False
            theta = theta + step
        return theta, False

    xs, ths = [x0], [theta0.copy()]
    theta, x, h = theta0.copy(), x0, dx
    while x < x_max and h >= min_dx:
        new, ok = newton(theta, x + h)
        if ok:
            x, theta = x + h, new
            xs.append(x)
            ths.append(theta.copy())
            h = min(dx, 1.5 * h)
        else:
            h *= 0.5
    X, TH = np.array(xs), np.array(ths)
    B = len(X)
    M = manip.matrix(np.zeros((B, 3)), np.broadcast_to(np.eye(3), (B, 3, 3)), TH)
    from ..model.manipulability import index_s, index_w

    kin = chain.fk(np.zeros((B, 3)), np.broadcast_to(np.eye(3), (B, 3, 3)), TH)
    _, Jm = chain.jacobians(kin)
    smin = np.linalg.svd(Jm, compute_uv=False)[:, -1]
    return X, TH, index_w(M), index_s(M, u), smin, x + h


def _min_norm_sweep(chain, x_start: float, coarse: float, tol: float, log: list) -> tuple[list, list, float, float]:
    """Min-norm grasps every `coarse` [m] along +x from x_start until one is unreachable, then the
    reach limit bisected to `tol` [m]: (xs, thetas, last reachable x, first unreachable x)."""
    from ..errors import UnreachableError
    from ..model.ik import grasp_configuration

    xs: list = []
    ths: list = []
    x = x_start
    x_fail = None
    while x < 8.0:
        try:
            th, _ = grasp_configuration(chain, [x, 0.0, 0.0])
        except UnreachableError as exc:
            log.append({"x": x, "error": str(exc)})
            x_fail = x
            break
        xs.append(x)
        ths.append(th)
        x = round(x + coarse, 10)
    if x_fail is None or not xs:
        raise RuntimeError(f"no reach limit found along +x up to {x} m (sweep log: {log[-1:] or 'empty'})")
    x_lo, x_hi = _reach_limit(chain, xs[-1], x_fail, tol, log)
    if x_lo > xs[-1]:
        xs.append(x_lo)
        ths.append(grasp_configuration(chain, [x_lo, 0.0, 0.0])[0])
    return xs, ths, x_lo, x_hi


def _shapes(chain, manip, cx: np.ndarray, cth: np.ndarray) -> list[dict]:
    """Ellipses for Fig. 3(a): the target-linear-velocity ellipsoid's x-y section at a few stretches."""
    pick = np.unique(np.clip(np.searchsorted(cx, np.linspace(cx[0], cx[-1], 4)), 0, len(cx) - 1))
    kin = chain.fk(np.zeros((len(pick), 3)), np.broadcast_to(np.eye(3), (len(pick), 3, 3)), cth[pick])
    Mp = manip.matrix(np.zeros((len(pick), 3)), np.broadcast_to(np.eye(3), (len(pick), 3, 3)), cth[pick])
    shapes = []
    for j, i in enumerate(pick):
        pts = np.vstack([np.zeros(3), kin.joint_p[j, :7]])
        pts2 = np.vstack([np.zeros(3), kin.joint_p[j, 7:]])
        shapes.append(
            {
                "x": float(cx[i]),
                "arm0": pts.tolist(),
                "arm1": pts2.tolist(),
                "target": kin.target_p[j].tolist(),
                "Mxy": Mp[j, :2, :2].tolist(),
            }
        )
    return shapes


def stretch_sweep(quick: bool = False, x_start: float = 1.5, robot: RobotDescription | None = None) -> dict:
    """Fig. 3: m^w and m^s (u = +x, the stretching direction) with the target moved along +x.

    Two ways of choosing the joint vector for each x:
    - "min-norm": ik.grasp_configuration at each x (the paper's initial-configuration rule
      applied per point; it may jump between branches);
    - "continuation": start from the min-norm grasp at x_start and follow that branch with
      min-norm Newton steps (a continuous stretch, which is what "the arms stretching" means).
    The reach limit is bisected on grasp_configuration's UnreachableError. Base at the
    origin, target attitude identity, rate limit 0.5 rad/s (W), target in the momentum model.
    """
    from ..model.kinematics import ChainModel
    from ..model.manipulability import ManipulabilityModel
    from ..model.momentum import MomentumModel
    from ..robot.description import paper_robot

    t0 = time.perf_counter()
    chain = ChainModel(paper_robot() if robot is None else robot)
    manip = ManipulabilityModel(chain, MomentumModel(chain, include_target=True), np.full(chain.n, 0.5))
    u = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    log: list = []
    xs, ths, x_lo, x_hi = _min_norm_sweep(chain, x_start, 0.5 if quick else 0.1, 0.05 if quick else 0.002, log)
    X, TH = np.array(xs), np.array(ths)
    B = len(X)
    eye = np.broadcast_to(np.eye(3), (B, 3, 3))
    M = manip.matrix(np.zeros((B, 3)), eye, TH)
    from ..model.manipulability import index_s, index_w

    mw_min, ms_min = index_w(M), index_s(M, u)
    cx, cth, cmw, cms, csmin, c_fail = _continuation(
        chain, manip, TH[0], float(X[0]), x_hi + 0.5, 0.02 if quick else 0.005, u
    )
    shapes = _shapes(chain, manip, cx, cth)
    return {
        "u": u.tolist(),
        "rate_limit": 0.5,
        "x_start": x_start,
        "reach_limit": {"last_reachable": x_lo, "first_unreachable": x_hi, "method": "bisection on UnreachableError"},
        "min_norm": {
            "x": X.tolist(),
            "mw": mw_min.tolist(),
            "ms": ms_min.tolist(),
            "theta_norm": np.linalg.norm(TH, axis=1).tolist(),
        },
        "continuation": {
            "x": cx.tolist(),
            "mw": cmw.tolist(),
            "ms": cms.tolist(),
            "sigma_min_Jm": csmin.tolist(),
            "last_x": float(cx[-1]),
            "failed_at": float(c_fail),
        },
        "shapes": shapes,
        "unreachable_log": log[-3:],
        "wall_s": time.perf_counter() - t0,
    }
