"""Initial grasp configuration: the joint vector of minimum norm that grasps the target.

The paper: "the initial configuration is given by minimizing a quadratic function of joint
angles". We solve, for a target pose and the base at rest at the origin,

    min ||theta||^2  s.t.  T_ei(theta) = T_t tTe_i  for every arm i.

With the base fixed the arms decouple, so each arm is solved on its own (the arms' seeds side by
side, one FK pass a step evaluating every arm): a 7-DOF arm on a 6-D
pose has a one-dimensional self-motion manifold, and the minimum-norm point on it is found
from many seeds at once (batched), each iterated with the linearised min-norm update
theta <- J^+ (J theta + e(theta)) (the exact minimiser of ||theta||^2 on the linearised
constraint), then polished by Newton steps to a pose residual below 1e-10.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ..errors import UnreachableError
from . import grasp_cache
from .grasp import desired_ee_poses, ee_pose_error
from .kinematics import ChainModel
from .lie import check_unit_quat, quat_to_mat

__all__ = ["grasp_configuration", "halton_points", "RESIDUAL_TOL"]

_CACHE: dict = {}
RESIDUAL_TOL = 1e-10  # pose residual required of a grasp: |dp| [m] + |drot| [rad]
BRANCH_TOL = 1e-4  # [rad] two accepted minima closer than this are the same branch
KKT_TOL = 1e-9  # |(I - J^+ J) theta| [rad] at an accepted minimum-norm point


def _robot_key(robot) -> str:
    """A robot's value as a cache key (every name and number of the description). Not id(robot):
    Python reuses ids."""
    return robot.fingerprint()


def _arm_errors(chain: ChainModel, theta: np.ndarray, p_des: np.ndarray, R_des: np.ndarray):
    """Per arm k, for S seeds of every arm at once (theta (S, n): row i holds seed i of each arm):
    its pose errors e (S, 6) and its Jacobians (S, 6, n_k). The arms are independent with the base
    fixed, and each one's rows are the same numbers, bit for bit, as with the other arms at zero
    (one FK pass evaluates every arm, each arm's arithmetic on its own entries)."""
    S = theta.shape[0]
    kin = chain.fk(np.zeros((S, 3)), np.broadcast_to(np.eye(3), (S, 3, 3)), theta)
    _, Jm = chain.jacobians(kin)
    return [
        (
            ee_pose_error(p_des[k], R_des[k][None], kin.ee_p[:, k], kin.ee_R[:, k]),
            Jm[:, 6 * k : 6 * k + 6, chain.slices[k]],
        )
        for k in range(chain.n_arms)
    ]


def _residual(e: np.ndarray) -> np.ndarray:
    return np.linalg.norm(e[:, :3], axis=1) + np.linalg.norm(e[:, 3:], axis=1)


def halton_points(d: int, n: int) -> np.ndarray:
    """The first `n` points (n, d) of the unscrambled Halton sequence in [0, 1)^d: point i, axis j
    is the radical inverse of i in the j-th prime base. The same arithmetic, in the same order, as
    scipy.stats.qmc.Halton(d, scramble=False).random(n) (bit for bit, tests/model/test_ik.py), kept
    here because importing scipy.stats costs a run about 45 MB of resident memory."""
    out = np.zeros((n, d))
    for j, base in enumerate(_primes(d)):
        for i in range(n):
            q, b2r, acc = i, 1.0 / base, 0.0
            while q > 0:
                acc += (q % base) * b2r
                b2r /= base
                q //= base
            out[i, j] = acc
    return out


def _primes(k: int) -> list[int]:
    """The first k primes."""
    out: list[int] = []
    c = 2
    while len(out) < k:
        if all(c % p for p in out if p * p <= c):
            out.append(c)
        c += 1
    return out


def _solve_arms(chain, p_des, R_des, rng, n_seeds, iters):
    """Every arm's seeds (S, n_k) after the iterations, with their pose errors and Jacobians, the
    arms iterated side by side (one FK pass a step for all arms: _arm_errors)."""
    # Starts per arm: theta = 0, a fixed low-discrepancy (Halton) cover of [-pi, pi]^nj, and as
    # many seeded random starts again: the self-motion manifold has several local minima of the
    # norm and a dense, deterministic cover finds the global one reliably. The random starts are
    # drawn arm after arm.
    thetas = []  # per arm (S, nj)
    for nj in chain.arm_joints:
        halton = halton_points(nj, n_seeds + 1)[1:]
        thetas.append(
            np.vstack([np.zeros((1, nj)), (2 * halton - 1) * np.pi, rng.uniform(-np.pi, np.pi, size=(n_seeds, nj))])
        )
    S = thetas[0].shape[0]

    def errors():
        full = np.zeros((S, chain.n))
        for k, th in enumerate(thetas):
            full[:, chain.slices[k]] = th
        return _arm_errors(chain, full, p_des, R_des)

    # Phase 1: reach the pose (damped least squares, step-limited).
    for _ in range(iters):
        for k, (e, J) in enumerate(errors()):
            lam = 1e-4 + 1e-2 * np.minimum(_residual(e), 1.0)[:, None, None]
            JJt = J @ np.swapaxes(J, -1, -2) + lam * np.eye(6)
            dq = np.swapaxes(J, -1, -2) @ np.linalg.solve(JJt, e[..., None])
            dq = dq[..., 0]
            scale = np.minimum(1.0, 0.5 / np.maximum(np.abs(dq).max(axis=1), 1e-12))[:, None]
            thetas[k] = thetas[k] + scale * dq
    # Phase 2: slide along the self-motion manifold to the minimum norm. The linearised
    # update ignores curvature and can oscillate: a seed whose step grows has its gain halved.
    gain = [np.ones(S) for _ in thetas]
    prev = [np.full(S, np.inf) for _ in thetas]
    for _ in range(2 * iters):
        for k, (e, J) in enumerate(errors()):
            theta = thetas[k]
            Jp = np.linalg.pinv(J)
            step = (Jp @ (J @ theta[..., None] + e[..., None]))[..., 0] - theta
            nrm = np.abs(step).max(axis=1)
            gain[k] = np.where(nrm > 1.01 * prev[k], 0.5 * gain[k], np.minimum(1.2 * gain[k], 1.0))
            prev[k] = nrm
            thetas[k] = theta + (gain[k] * np.minimum(1.0, 0.2 / np.maximum(nrm, 1e-12)))[:, None] * step
    # Phase 3: Newton polish of the pose.
    for _ in range(5):
        for k, (e, J) in enumerate(errors()):
            thetas[k] = thetas[k] + (np.linalg.pinv(J) @ e[..., None])[..., 0]
    return [(thetas[k], e, J) for k, (e, J) in enumerate(errors())]


def _minima(chain, arm, p_des, theta, e, J):
    """Arm `arm`'s accepted seeds (theta (S, nj), their pose errors e and Jacobians J; its grasp
    frame at p_des [m]) as its distinct local minima of the norm, smallest first (UnreachableError
    if none)."""
    n_seeds = theta.shape[0]
    res = _residual(e)
    # Accept only true minimum-norm points: on the grasp AND stationary on the manifold (KKT).
    Jp = np.linalg.pinv(J)
    kkt = np.linalg.norm(theta - (Jp @ (J @ theta[..., None]))[..., 0], axis=1)
    ok = (res <= RESIDUAL_TOL) & (kkt <= KKT_TOL)
    if not ok.any():
        if (res <= RESIDUAL_TOL).any():
            raise UnreachableError(
                f"arm {chain.robot.arms[arm].name!r}: the grasp frame is reachable but no seed converged to a "
                f"minimum-norm point (best stationarity residual {kkt.min():.3g}, needs <= {KKT_TOL:g}); "
                "try more seeds (n_seeds) or iterations"
            )
        raise UnreachableError(
            f"arm {chain.robot.arms[arm].name!r} cannot reach its grasp frame: best pose residual "
            f"{res.min():.3g} (needs <= {RESIDUAL_TOL:g}) over {n_seeds} seeds; grasp frame at "
            f"{np.round(p_des, 4).tolist()} m in the base frame (valid: target poses whose grasp "
            "frames lie inside both arms' workspaces)"
        )
    # Distinct local minima of the norm, smallest first (branch 0 is the global minimum).
    idx = np.flatnonzero(ok)
    idx = idx[np.argsort(np.linalg.norm(theta[idx], axis=1))]
    minima = []
    for i in idx:
        if all(np.abs(theta[i] - t).max() > BRANCH_TOL for t, _ in minima):
            minima.append((theta[i].copy(), float(res[i])))
    return minima


def grasp_configuration(
    chain: ChainModel,
    target_pos: npt.ArrayLike,
    target_quat: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0),
    n_seeds: int = 64,
    iters: int = 150,
    seed: int = 0,
    branch: tuple[int, ...] | int = 0,
) -> tuple[np.ndarray, float]:
    """Minimum-norm joint vector (n,) [rad] that grasps the target; base at the origin.

    target_pos [m], target_quat [w, x, y, z] in the inertial (= base) frame. Returns the
    joint vector and the largest pose residual of the arms. Raises UnreachableError when
    an arm cannot reach its grasp frame, QuaternionError for a non-unit quaternion.
    branch: which local minimum of the norm each arm takes (0: the global minimum; k: the
    k-th next larger). The self-motion manifold has several, and the closed-loop behaviour
    depends on the choice (README: the starting grasp).
    Deterministic for a given seed; every arm's minima are cached per (robot, pose, settings), for
    any branch.
    """
    branches = (branch,) * chain.n_arms if isinstance(branch, int) else tuple(branch)
    if len(branches) != chain.n_arms or any(b < 0 for b in branches):
        raise ValueError(f"branch must be a non-negative int or one per arm ({chain.n_arms}), got {branch!r}")
    key = (
        _robot_key(chain.robot),
        tuple(np.asarray(target_pos, float).round(15)),
        tuple(np.asarray(target_quat, float)),
        n_seeds,
        iters,
        seed,
    )
    if key not in _CACHE:  # every arm's minima: a run on another branch of the same grasp reuses them
        _CACHE[key] = _cached_minima(chain, target_pos, target_quat, n_seeds, iters, seed)
    theta = np.zeros(chain.n)
    worst = 0.0
    for arm, (minima, b) in enumerate(zip(_CACHE[key], branches)):
        if isinstance(minima, UnreachableError):
            raise UnreachableError(str(minima))
        if b >= len(minima):
            raise UnreachableError(
                f"arm {chain.robot.arms[arm].name!r}: grasp branch {b} requested, but only {len(minima)} "
                f"minimum-norm branches were found (valid: 0 to {len(minima) - 1})"
            )
        th, res = minima[b]
        theta[chain.slices[arm]] = th
        worst = max(worst, res)
    return theta, worst


def _cached_minima(chain, target_pos, target_quat, n_seeds, iters, seed) -> list:
    """_arm_minima, from the disk cache (grasp_cache: bit for bit the solver's result here) or solved
    and stored there."""
    q = check_unit_quat(np.asarray(target_quat, dtype=float), "target_quat")
    target_pos = np.asarray(target_pos, dtype=float)
    if target_pos.shape != (3,) or not np.all(np.isfinite(target_pos)):
        raise ValueError(f"target_pos must be 3 finite numbers [m], got {target_pos}")
    key = grasp_cache.entry_key(_robot_key(chain.robot), target_pos, target_quat, n_seeds, iters, seed)
    kept = grasp_cache.load(key, chain.arm_joints)
    if kept is not None:
        return [UnreachableError(m) if isinstance(m, str) else m for m in kept]
    arms = _arm_minima(chain, target_pos, q, n_seeds, iters, seed)
    grasp_cache.store(key, [str(m) if isinstance(m, UnreachableError) else m for m in arms])
    return arms


def _arm_minima(chain, target_pos, q, n_seeds, iters, seed) -> list:
    """At target position (3,) [m] and unit quaternion q, per arm: its distinct minimum-norm grasps
    (theta (n_k,) [rad], pose residual), smallest norm first, or the UnreachableError that says why
    it has none (raised only when a run asks for that arm's grasp)."""
    p_des, R_des = desired_ee_poses(target_pos, quat_to_mat(q), chain.grasp)
    rng = np.random.default_rng(seed)
    out: list = []
    for arm, (seeds, e, J) in enumerate(_solve_arms(chain, p_des, R_des, rng, n_seeds, iters)):
        try:
            out.append(_minima(chain, arm, p_des[arm], seeds, e, J))
        except UnreachableError as exc:
            out.append(exc)
    return out
