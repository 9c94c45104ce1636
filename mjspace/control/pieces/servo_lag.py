"""The controller's model of the plant's joint-rate servos, for the dampers of the limit pieces.

The MuJoCo plant drives each joint j through a first-order command filter (time constant t_f,
the MJCF's ``dynprm``) and a rate servo, torque tau_j = kv_j (a_j - thetadot_j) (the MJCF's
``gainprm``; kv_j = I_j / t_s, mjspace.sim.mjcf.servo_gains): a' = (c - a) / t_f, c the
commanded rate held over the control period T, a the filter's output. The servo lags the
command (a step's response reaches 40 % of it after one 10 ms period), so a damper that bounds
c T lets the joint coast past the bound (issue 15).

**The closed chain's servos.** The joints do not answer their torques one by one: the base is
free (zero momentum) and the target is welded to every end effector. With H (n, n) the free-base
joint-space inertia (the target rigid with arm 0, the drives' armature on its diagonal) and
C (6 (N - 1), n) the welds' Jacobian, the spatial twist of each other arm's last link less arm
0's (C thetadot = 0 in the welded plant), and leaving out the velocity-product terms,

    H thetadot' = K (a - thetadot) + C^T lambda,    C thetadot = 0,    K = diag(kv).

The **coast** L [rad], the angle the joints still turn if the command dropped to zero now, is the
integral of thetadot with c = 0: integrating the dynamics from now to rest (thetadot, a -> 0,
integral of a = t_f a) gives -H thetadot = K (t_f a - L) + C^T Lambda with C L = 0, so

    [K  C^T] [L     ]   [H thetadot + t_f K a]
    [C   0 ] [Lambda] = [         0          ]

(the K-weighted projection onto the welds' null space of what the joints carry). Differentiating
(H, C, K held), K L' + C^T Lambda' = K (c - thetadot) with C L' = 0: L' = P_K c - thetadot,
P_K = N (N^T K N)^-1 N^T K the K-oblique projector onto that null space (N its basis). The angle
the joints head for, y = theta + L, therefore moves at y' = P_K c, which is c itself for a
command the welds allow (C c = 0; measured on circle_clearance: equal to 1e-8 rad per period),
and theta is y through a stable, unit-gain low-pass (the joints' response to a step in y settles
on it). A damper that keeps y within a bound (y_{k+1} = y_k + c T) so keeps theta within it, and
for any quantity x(theta) with rate A thetadot through its linearisation, y_x = x + A L.

Without the chain (one joint alone: H = I_j, no welds) L = t_s thetadot + t_f a, the per-joint
model this replaces (t_s = I_j / kv_j). Measured on circle_clearance (the plant's recorded states,
each period predicted from the measured rates, the filter state and the command): the per-joint
model's one-period joint rates err by 8.5e-3 rad/s rms, 0.21 rad/s at worst, its heading y by
1.4e-4 rad rms (3.4e-3 at worst) per joint and period; the coupled model's by 1.2e-3 rad/s rms
(5.6e-3 at worst) and 1.9e-5 rad rms (7.4e-5 at worst), 6.6e-6 rad rms (2.5e-5) with its drift
(:meth:`ServoLag.drift`); c T is 2.7e-3 rad rms (README, issue 15).

The joint rates are measured (the plant's joint velocity sensors, fed in by the loop with
:meth:`ServoLag.measure`); the filter's state a is the controller's own: it knows every command
it issued (:meth:`ServoLag.commanded`), and the filter is linear (measured: the model's a
equals the plant's MuJoCo ``act`` to 2.6e-8 rad/s over circle_clearance). H and C come from the
analytical model's ChainState of the step (its composite inertias and joint twists, which the
controller computed anyway).

A plant without servos (the kinematic plant: commands integrated exactly) has no gains and
zero filters: L = 0 and the dampers are the plain ones.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

if TYPE_CHECKING:
    from ...model.evaluator import ChainEvaluator, ChainState
    from ...model.kinematics import ChainModel

__all__ = ["ServoLag", "ClosedChainInertia", "DIFF_STEP"]

DIFF_STEP = 1e-6  # [rad] the joint-angle step of the velocity products' forward differences


class ClosedChainInertia:
    """The closed chain's free-base joint-space inertia H (n, n) [kg m^2] and its welds' Jacobian
    C (6 (N - 1), n) at a ChainState of the analytical model.

    H_jk = xi_j . S_k xi_k for joint j proximal of (or equal to) k on one arm, 0 across arms, less
    the base's share H S_tot^-1 H^T (the Schur complement of the free base), plus the drives'
    armature (n,) [kg m^2]: momentum.MomentumModel.joint_inertia_free_base, from the state's
    composite inertias. The target must be in them (rigid with arm 0): `evaluator`, a
    ChainEvaluator whose momentum model has the target, evaluates the states at other joint angles
    (the velocity products' differences) and, with `reevaluate`, re-evaluates the given ones (the
    controller's model leaves the target out).
    """

    def __init__(self, chain: ChainModel, armature: np.ndarray, evaluator: ChainEvaluator, reevaluate: bool = False):
        n = chain.n
        self.n, self.arms = n, chain.n_arms
        self.armature = np.asarray(armature, dtype=float)
        self.evaluator, self.reevaluate = evaluator, reevaluate
        arm_of = np.repeat(np.arange(chain.n_arms), chain.arm_joints)
        idx = np.arange(n)
        self._proximal = (arm_of[:, None] == arm_of[None, :]) & (idx[:, None] <= idx[None, :])  # [j, k]: j <= k
        chi = (arm_of[None, :] == np.arange(chain.n_arms)[:, None]).astype(float)  # (N, n) joints of each arm
        self._weld = chi[1:] - chi[:1]  # (N - 1, n): arm e's joints less arm 0's
        # the compiled evaluator's batched pass (CompiledChainEvaluator.maps), loaded now, not in a step
        self._maps = None if reevaluate else getattr(evaluator, "maps", None)
        if self._maps is not None:
            self._maps(np.zeros(3), np.eye(3), np.zeros((1, n)))

    def of(self, st: ChainState, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(H, C) at the state `st` (joint angles `theta` [rad], used only to re-evaluate it)."""
        if self.reevaluate:
            st = self.evaluator.state(st.base_p, st.base_R, np.asarray(theta, dtype=float))
        H, C = self._of(st.Xi[None], st.H[None], st.K[None])
        return H[0], C[0]

    def at(self, st: ChainState, thetas: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(H, C) at each of the joint vectors thetas (B, n) [rad], the base at the state `st`'s pose:
        bit for bit of(evaluator.state(st's base, thetas[i])), in one compiled pass where the
        evaluator has one (the drift's 15 states a step on circle_obstacles: 1.9 -> 0.9 ms a step)."""
        maps = self._maps(st.base_p, st.base_R, thetas) if self._maps is not None else None
        if maps is None:  # the numpy evaluator, or a failed factorisation: each state's own, evaluated once
            if self.reevaluate:  # (of() evaluates it from st's base and th)
                return [self.of(st, th) for th in thetas]
            return [self.of(self.evaluator.state(st.base_p, st.base_R, th), th) for th in thetas]
        _, Xi, Hc, K, _ = maps
        return list(zip(*self._of(Xi, Hc, K)))

    def _of(self, Xi: np.ndarray, Hc: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(H (B, n, n), C (B, 6 (N - 1), n)) from B states' joint twists Xi (B, n, 6), composite terms
        Hc (B, n, 6) and K (B, 6, n); each item bit for bit its own (numpy's stacked products run each
        item through the same BLAS call as one matrix alone)."""
        B, n = Xi.shape[0], self.n
        d = np.arange(n)
        upper = np.where(self._proximal, Xi @ np.swapaxes(Hc, 1, 2), 0.0)  # xi_j . S_k xi_k, j <= k
        diag = np.zeros_like(upper)
        diag[:, d, d] = upper[:, d, d]
        H = upper + np.swapaxes(upper, 1, 2) - diag - Hc @ K
        H[:, d, d] += self.armature
        C = (self._weld[None, :, None, :] * np.swapaxes(Xi, 1, 2)[:, None]).reshape(B, 6 * (self.arms - 1), n)
        return H, C


class ServoLag:
    """Command filters and rate servos of the plant's joints: the state the dampers predict it from.

    period T [s] (the control period); command_filter t_f (n,) [s] (each joint's filter, 0: none);
    gains kv (n,) [N m s/rad] (each servo's); chain: the closed chain's inertia and welds
    (:class:`ClosedChainInertia`). Without gains the plant has no servos (the coast is zero).
    """

    def __init__(
        self,
        period: float,
        command_filter: np.ndarray,
        gains: np.ndarray | None = None,
        chain: ClosedChainInertia | None = None,
    ):
        self.period = float(period)
        self.command_filter = np.asarray(command_filter, dtype=float)
        self.gains = None if gains is None else np.asarray(gains, dtype=float)
        if np.any(self.command_filter < 0) or self.period <= 0 or (self.gains is not None and np.any(self.gains <= 0)):
            raise ValueError("filter time constants must be >= 0 s, servo gains > 0 and the period > 0 s")
        if (self.gains is None) != (chain is None):
            raise ValueError("a servo model needs both the servo gains and the chain's inertia")
        self.chain = chain
        # each joint's filter output decays by this factor over one period (0: no filter)
        with np.errstate(divide="ignore"):
            self._filter_decay = np.where(self.command_filter > 0, np.exp(-self.period / self.command_filter), 0.0)
        self.rates: np.ndarray | None = None  # (n,) the measured joint rates [rad/s] at this step
        self.filtered: np.ndarray | None = None  # (n,) the filter outputs a [rad/s] at this step
        self.command: np.ndarray | None = None  # (n,) the command [rad/s] issued at the step before (commanded)
        self._coast: tuple[ChainState, np.ndarray] | None = None  # this step's coast, and its state
        self._map: tuple[ChainState, np.ndarray, np.ndarray, np.ndarray] | None = None  # this step's period map
        self._drift: tuple[ChainState, np.ndarray] | None = None  # this step's heading drift, and its state
        self._modal: np.ndarray | None = None  # (r, n): the modal rates per joint rate (_period_map)
        self._slowest: float | None = None  # [s] the slowest mode's time constant (_period_map)

    def reset(self) -> None:
        """Forget the state: the next measurement is a run's first."""
        self.rates = self.filtered = self.command = self._coast = self._map = self._drift = None

    def measure(self, thetadot: np.ndarray) -> None:
        """The joint rates [rad/s] measured at this control step. At the first, the filters are taken
        as settled on them (the plant starts so: mjspace.sim.plant.Plant.reset)."""
        self.rates = np.array(thetadot, dtype=float)
        self._coast = self._map = self._drift = None
        if self.filtered is None:
            self.filtered = self.rates.copy()

    def commanded(self, thetadot_cmd: np.ndarray) -> None:
        """The command [rad/s] issued at this step, held over the period: the filters' state at the next."""
        if self.filtered is None:
            return
        c = np.asarray(thetadot_cmd, dtype=float)
        self.filtered = c + (self.filtered - c) * self._filter_decay
        self.command = c.copy()
        self._coast = self._map = self._drift = None

    def coast(self, st: ChainState, theta: np.ndarray) -> np.ndarray:
        """L (n,) [rad]: the angle each joint still turns if its command dropped to zero now, at the
        measured state `st` (the analytical model's, joint angles `theta` [rad]); zero before the
        first measurement and without servos. Solved once per measurement."""
        n = self.command_filter.shape[0]
        if self.rates is None or self.filtered is None or self.chain is None or self.gains is None:
            return np.zeros(n)
        if self._coast is not None and self._coast[0] is st:
            return self._coast[1]
        H, C = self.chain.of(st, theta)
        L = self._project(C, H @ self.rates + self.command_filter * self.gains * self.filtered)
        self._coast = (st, L)
        return L

    def _project(self, C: np.ndarray, r: np.ndarray) -> np.ndarray:
        """N (N^T K N)^-1 N^T r (n,) for r (n,), N the null space of the welds' C: the KKT system of
        the module docstring."""
        assert self.gains is not None
        n, m = self.gains.shape[0], C.shape[0]
        kkt = np.zeros((n + m, n + m))
        kkt[:n, :n][np.diag_indices(n)] = self.gains
        kkt[:n, n:], kkt[n:, :n] = C.T, C
        return np.linalg.solve(kkt, np.concatenate([r, np.zeros(m)]))[:n]

    def drift(self, st: ChainState, theta: np.ndarray) -> np.ndarray:
        """(n,) [rad/s]: the rate at which the heading theta + L moves beyond the command's P_K c, from
        what the linear model leaves out: the velocity products (Coriolis and centrifugal) and the
        inertia and welds changing as the joints move. With H thetadot' + b = tau + C^T lambda,
        b = H' thetadot - 1/2 d(thetadot^T H thetadot)/dtheta, the heading y = theta + Pi r (Pi =
        N (N^T K N)^-1 N^T, r = H thetadot + t_f K a) moves at y' = P_K c - Pi b + D, D the change of
        Pi r along thetadot with thetadot and a held: all from H and C at the measured angles and
        moved along thetadot and along each joint (forward differences, n + 1 more states; their
        step error is measured in the tests). Zero without servos or before a measurement."""
        n = self.command_filter.shape[0]
        if self.rates is None or self.filtered is None or self.chain is None or self.gains is None:
            return np.zeros(n)
        if self._drift is not None and self._drift[0] is st:
            return self._drift[1]
        q, a, theta = self.rates, self.filtered, np.asarray(theta, dtype=float)
        H, C = self.chain.of(st, theta)
        h = DIFF_STEP / max(float(np.abs(q).max()), 1.0)  # [s] a step of at most DIFF_STEP rad along thetadot
        moved = np.repeat(theta[None], n + 1, axis=0)  # along thetadot, then along each joint
        moved[0] = theta + h * q
        moved[np.arange(1, n + 1), np.arange(n)] += DIFF_STEP
        (H_q, C_q), *along = self.chain.at(st, moved)
        r, r_q = H @ q + self.command_filter * self.gains * a, H_q @ q + self.command_filter * self.gains * a
        D = (self._project(C_q, r_q) - self._project(C, r)) / h
        grad = np.empty(n)  # d(thetadot^T H thetadot) / dtheta_j
        qHq = q @ H @ q
        for j, (H_j, _) in enumerate(along):
            grad[j] = (q @ H_j @ q - qHq) / DIFF_STEP
        b = (H_q - H) @ q / h - 0.5 * grad
        out = D - self._project(C, b)
        self._drift = (st, out)
        return out

    def settling_time(self, st: ChainState, theta: np.ndarray) -> float:
        """[s] the welded chain's slowest mode's time constant plus the slowest command filter's: how
        long the plant trails its heading along a motion of that mode at a steady rate (module
        docstring; 0 without servos)."""
        if self.chain is None or self.gains is None:
            return 0.0
        self._period_map(st, theta)
        assert self._slowest is not None
        return self._slowest + float(self.command_filter.max(initial=0.0))

    def rates_after(self, st: ChainState, theta: np.ndarray, thetadot_cmd: np.ndarray) -> np.ndarray:
        """(n,) [rad/s] the joint rates one period on if the command `thetadot_cmd` [rad/s] is held
        over it, from the measured state: the model's one-period prediction, to measure it by."""
        n = self.command_filter.shape[0]
        E, G, NV = self._period_map(st, theta)
        r = NV.shape[1]
        return NV @ (E @ self._x0(st, theta) + G @ np.asarray(thetadot_cmd, dtype=float))[n : n + r]

    def path(self, st: ChainState, theta: np.ndarray, steps: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Where the joints are j periods on (j in `steps`, increasing, >= 1) if this step's command c is
        held over one period and zero after it: theta(j T) - theta = free_j + response_j c, free (m, n)
        [rad] (c = 0: the coast so far), response (m, n, n) [s]. As j grows they tend to the coast L
        and P_K T (the heading's move, module docstring)."""
        return self._ahead(st, theta, steps, displacement=True)

    def rate_path(self, st: ChainState, theta: np.ndarray, steps: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """The joint rates j periods on (j in `steps`, increasing, >= 1) if this step's command c is held
        over one period and zero after it: thetadot(j T) = free_j + response_j c, free (m, n) [rad/s],
        response (m, n, n) [-]."""
        return self._ahead(st, theta, steps, displacement=False)

    def _ahead(
        self, st: ChainState, theta: np.ndarray, steps: tuple[int, ...], displacement: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """path (displacement) or rate_path: the period map taken to each of `steps`, the command zero
        after the first period (the filters and the modes decay through E alone)."""
        n = self.command_filter.shape[0]
        E, G, NV = self._period_map(st, theta)
        r = NV.shape[1]
        part = slice(n + r, None) if displacement else slice(n, n + r)  # zeta or w of x = [a; w; zeta]
        x, g = E @ self._x0(st, theta), G.copy()  # the state after one period: free part, and per unit command
        free, resp, j = np.empty((len(steps), n)), np.empty((len(steps), n, n)), 1
        for i, target in enumerate(steps):
            while j < target:
                x, g, j = E @ x, E @ g, j + 1
            free[i], resp[i] = NV @ x[part], NV @ g[part]
        return free, resp

    def _x0(self, st: ChainState, theta: np.ndarray) -> np.ndarray:
        """[a; w; zeta] now: the filter outputs, the modal rates of the measured joint rates (their
        part the welds allow), no displacement yet."""
        assert self.rates is not None and self.filtered is not None
        _, _, NV = self._period_map(st, theta)
        assert self._modal is not None
        return np.concatenate([self.filtered, self._modal @ self.rates, np.zeros(NV.shape[1])])

    def _period_map(self, st: ChainState, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(E, G, NV): the state x = [a (n); w (r); zeta (r)] one period on is E x + G c, c held, and
        the joint rates and displacement are NV w and NV zeta. The linear model of the module docstring
        in the welded chain's modes: with N the welds' null space (r = n - rank C) and V the
        generalised eigenvectors of (N^T K N, N^T H N) (V^T N^T H N V = I, V^T N^T K N V = diag(lam)),
        thetadot = N V w and each mode w_m' = b_m - lam_m w_m, b = V^T N^T K a, while each filter
        a_j = c_j + (a_j(0) - c_j) exp(-mu_j t), mu_j = 1 / t_f,j: integrated exactly over one period.
        Computed once per state."""
        if self._map is not None and self._map[0] is st:
            return self._map[1], self._map[2], self._map[3]
        assert self.chain is not None and self.gains is not None
        n, T = self.command_filter.shape[0], self.period
        H, C = self.chain.of(st, theta)
        N = scipy.linalg.null_space(C) if C.size else np.eye(n)
        lam, V = scipy.linalg.eigh((N.T * self.gains) @ N, N.T @ H @ N)
        NV = N @ V
        r = lam.size
        self._slowest = float(1.0 / lam.min())
        self._modal = NV.T @ H  # w = V^T N^T H thetadot
        B = NV.T * self.gains  # (r, n): b = B a
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            mu = np.where(self.command_filter > 0, 1.0 / self.command_filter, np.inf)
        el, em = np.exp(-lam * T), np.exp(-mu * T)  # (r,), (n,)
        phi0 = (1.0 - el) / lam  # w(T) per unit constant input
        chi0 = (T - phi0) / lam  # zeta(T) per unit constant input
        L, M = lam[:, None], mu[None, :]
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            same = np.abs(L - M) < 1e-9 * L
            # w(T), zeta(T) per unit decaying input exp(-mu t): 0 without a filter, the limits where mu = lam
            phi1 = np.where(same, T * el[:, None], (em[None, :] - el[:, None]) / (L - M))
            chi1 = np.where(
                same, (1.0 - el[:, None] * (1.0 + L * T)) / L**2, ((1.0 - em[None, :]) / M - phi0[:, None]) / (L - M)
            )
        phi1 = np.where(np.isinf(M), 0.0, phi1)
        chi1 = np.where(np.isinf(M), 0.0, chi1)
        E = np.zeros((n + 2 * r, n + 2 * r))
        G = np.zeros((n + 2 * r, n))
        E[:n, :n] = np.diag(em)
        G[:n] = np.diag(1.0 - em)
        E[n : n + r, :n] = B * phi1
        E[n : n + r, n : n + r] = np.diag(el)
        G[n : n + r] = B * (phi0[:, None] - phi1)
        E[n + r :, :n] = B * chi1
        E[n + r :, n : n + r] = np.diag(phi0)
        E[n + r :, n + r :] = np.eye(r)
        G[n + r :] = B * (chi0[:, None] - chi1)
        self._map = (st, E, G, NV)
        return E, G, NV
