"""The closed loop: plant state -> controller -> joint-rate command -> plant steps -> records.

One :class:`StepRecord` per control step feeds the recorders (every ``log_every``-th step,
and always the first, the last and a faulting one); the loop also keeps compact per-step
arrays of every step (:class:`~mjspace.sim.trace.Trace`, in bounded memory) from which the
summary and the validation are computed. Whatever ends the run (the end of the reference, a fault, Ctrl-C or SIGTERM),
``run`` returns a RunResult saying how and where it stopped. The loop only feeds the
recorders: the runner (runner.execute) opens them before and closes them after, with the
summary, in a ``finally``.

The bookkeeping no command needs (clearance figures, judge, trace rows, recorders) runs in step
order on a :class:`~mjspace.sim.log_worker.LogWorker`: for a run with recorders, a thread of its own
while MuJoCo steps, in the stretches where that is measured to be faster; else the loop's thread.
``run`` returns once it is all done.
"""

from __future__ import annotations

import functools
import math
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..control import Command, Controller, TaskModel, TaskTerms
from ..control.clearance import CLEARANCE_RANGE
from ..control.pieces.joint_limits import range_margin
from ..errors import ConfigError, SimulationFault
from ..model.evaluator import rotation_vectors
from ..model.feasibility import min_max_rate
from ..model.momentum import base_twist_from_joint_rates
from ..recorders.record import Recorder, StepRecord
from ..robot.schema import RobotDescription
from ..scenario.settings import Scenario
from ..scenario.trajectories import Reference
from .interrupts import Terminated, interrupts_between_steps, sigterm_interrupts
from .judge import Judge
from .kinematic_plant import KinematicPlant
from .log_worker import LogWorker
from .plant import PlantInterface, PlantState
from .progress import progress_bar
from .trace import Trace

__all__ = ["Simulation", "Trace", "RunResult", "sigterm_interrupts", "interrupts_between_steps", "Terminated"]

DIVERGENCE_RATE = 50.0  # |thetadot| [rad/s] beyond which the plant is declared diverging
# Steps judged by the analytical model in one batched call (the recorders see each step this late
# or later): per state a batch of 5 costs 0.28 of a single call, one of 20 0.26 (measured), and a
# batch of 40 costs 0.8 of one of 20 (40 against 50 us a state, circle, sim.judge's own numpy trimmed);
# 5 (0.4 ms) on the log worker's thread fits its window beside one plant step (1 ms).
JUDGE_BATCH = 40
JUDGE_BATCH_THREADED = 5
# what _fault checks for finiteness, in its order
_CHECKED_VECTORS = ("joint angles", "joint rates", "base twist", "command", "target pose")


@dataclass
class _Unjudged:
    """A step whose record waits for the analytical model's figures (Simulation._judge_steps)."""

    record: StepRecord
    state: PlantState
    cmd: Command | None  # None on the last step
    log: bool  # goes to the recorders


@dataclass
class RunResult:
    scenario: Scenario
    trace: Trace
    ended: str  # "completed" | "fault" | "interrupted"
    fault: SimulationFault | None
    wall_time: float
    sim_time: float
    steps: int
    plant: PlantInterface
    params: dict


class Simulation:
    """A run's parts, given (build them from a scenario with :func:`mjspace.sim.factory.build_simulation`).

    scenario: the settings the loop reads (control period, weld-tear and abort limits, frame,
    pose); robot: its description; plant: MuJoCo; task: the controller's analytical model;
    controller: pieces + solver; reference: the target's desired motion; theta0 (n,) [rad]:
    the starting joint vector, grasp_residual [m + rad]: its pose residual.
    """

    def __init__(
        self,
        scenario: Scenario,
        robot: RobotDescription,
        plant: PlantInterface,
        task: TaskModel,
        controller: Controller,
        reference: Reference,
        theta0: np.ndarray,
        grasp_residual: float = 0.0,
    ):
        self.scenario = sc = scenario
        self.robot = robot
        self.chain = task.chain
        self.plant = plant
        self.task = task
        self.controller = controller
        self.reference = reference
        self.theta0, self.grasp_residual = np.asarray(theta0, dtype=float), float(grasp_residual)
        dt = plant.timestep
        ratio = sc.controller.control_period / dt
        self.substeps = int(round(ratio))
        if self.substeps < 1 or abs(ratio - self.substeps) > 1e-9:
            raise ConfigError(
                "controller.control_period",
                f"{sc.controller.control_period} s is not a multiple of the plant timestep {dt} s",
                f"k * {dt} s for an integer k >= 1",
            )
        # The plant's momentum is judged by an analytical model that always has the target.
        self.judge = Judge(self.chain, controller_has_target=task.momentum.include_target)
        self.n_steps = int(round(sc.trajectory.duration / sc.controller.control_period))
        self.pairs_left_out: list[str] = []  # geometry pairs touching at the start: not checked (factory)

    def reset(self) -> None:
        self._m0 = None
        if self.task.servo is not None:  # a new run: its servos start settled (ServoLag.measure)
            self.task.servo.reset()
        self.clearance_low: np.ndarray | None = None  # each checked pair's smallest distance so far [m]
        c = self.task.clearance  # the logs' figures on a replica (own MjData): the controller's data untouched
        self._figures_geometry = c.replica() if c is not None and c.pairs else None
        self._reset_state()

    def _reset_state(self) -> None:
        """Start on the reference: at the minimum-norm grasp, already moving with the reference's
        initial twist (minimum-norm joint rates, zero total momentum), so no start-up transient
        is mistaken for a tracking error."""
        p0, q0 = self.reference.position(0.0), self.reference.quat_at(0.0)
        R0 = self.reference.rotation(0.0)
        base_p, base_R = np.zeros(3), np.eye(3)
        terms = self.task.terms(base_p, base_R, self.theta0, p0, R0, self.reference.twist(0.0), need_gradient=False)
        thetadot0 = self.task.pinv(terms) @ (terms.G.T @ terms.twist_des)
        # Within the rate limit: where the reference's initial twist needs more, start slower.
        peak = np.max(np.abs(thetadot0) / self.task.rate_limit)
        if peak > 1.0:
            thetadot0 = thetadot0 / peak
        kin = self.chain.fk1(base_p, base_R, self.theta0)
        xb = base_twist_from_joint_rates(self.judge.with_target.matrices(kin), thetadot0[None])[0]
        Jb, Jm = self.chain.jacobians(kin)
        ee0 = Jb[0, :6] @ xb + Jm[0, :6] @ thetadot0
        v_t = ee0[:3] + np.cross(ee0[3:], p0 - kin.ee_p[0, 0])
        self._R0 = base_R  # base_rotation is measured from this attitude
        self.plant.reset(
            self.theta0, p0, q0, thetadot=thetadot0, base_twist=xb, target_twist=np.concatenate([v_t, ee0[3:]])
        )

    # ------------------------------------------------------------------ one step
    def feasibility(self, terms: TaskTerms) -> float:
        """Smallest rate limit [rad/s] meeting the equality at `terms` (free target rotation
        projected out; model.feasibility.min_max_rate); NaN if the LP fails."""
        if terms.free_rotation:
            P = self.task.free_rotation_projector(terms)
            return min_max_rate(P @ terms.J, P @ terms.rhs)
        return min_max_rate(terms.J, terms.rhs)

    def reference_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired target position [m], attitude (3, 3) and twist [m/s, rad/s] for the step at t [s]."""
        T = self.scenario.controller.control_period
        pos = self.reference.position(t)
        R = self.reference.rotation(t)
        # Zero-order hold: the command holds over [t, t + T]; feed forward the mid-interval twist.
        twist = self.reference.twist(t + 0.5 * T)
        return pos, R, twist

    def run(
        self,
        recorders: Sequence[Recorder] = (),
        progress: bool = False,
        on_step: Callable[[tuple], None] | None = None,
        log_every: int = 1,
        log_thread: bool | None = None,
    ) -> RunResult:
        """Run from the start to the end of the reference (or a fault, Ctrl-C, SIGTERM).

        recorders: open sinks, fed the StepRecord of every `log_every`-th step, and of the first,
        the last and a faulting one (whoever opened them closes them; the trace keeps every step),
        through the log worker (module docstring);
        on_step: called each step with the controller's inputs (base_pos, base_R, theta,
        ref_pos, ref_R, ref_twist), e.g. to record the states for a benchmark; log_thread: the
        bookkeeping on the log worker's thread always (True), never (False), or, None, for a run with
        recorders while it is faster (log_worker.ThreadGate); bit for bit the same results each way.
        """
        sc = self.scenario
        if log_every < 1:
            raise ConfigError("log_every", f"{log_every} is not a positive step count", "an integer >= 1")
        plant, trace = self.plant, Trace()
        self.reset()
        self._unjudged: list[_Unjudged] = []
        # the recorders are most of the bookkeeping: without them (the paper's runs, a sweep's) no thread
        self._worker = LogWorker(log_thread if recorders or log_thread is not None else False)
        ended, fault = "completed", None
        wall0 = _time.perf_counter()
        k = 0
        bar = progress_bar(self.n_steps, f"{sc.name} ({sc.controller.method})", "step", enabled=progress)
        try:
            with interrupts_between_steps() as interrupted:
                try:
                    for k in range(self.n_steps + 1):
                        interrupted()
                        self._step(k, trace, recorders, k % log_every == 0, bar, on_step)
                finally:  # whatever ended the run, the steps taken are judged, traced and logged
                    self._judge_steps(trace, recorders)
                    self._worker.drain()
                interrupted()
        except SimulationFault as exc:
            ended, fault = "fault", exc
        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (interrupts_between_steps)
            ended = "interrupted"
        finally:
            wall = _time.perf_counter() - wall0
            bar.close()
        return RunResult(
            scenario=sc,
            trace=trace,
            ended=ended,
            fault=fault,
            wall_time=wall,
            sim_time=float(plant.data.time),
            steps=len(trace),
            plant=plant,
            params={
                "kind": plant.kind,
                "substeps": self.substeps,
                "timestep": plant.timestep,
                "physics_steps": getattr(plant, "steps_taken", None),
                "refined_periods": getattr(plant, "refined_periods", None),
                "max_refinement": getattr(plant, "max_refinement", None),
                "log_every": log_every,
                "integrator": plant.integrator_name,
                "grasp_residual": self.grasp_residual,
                "theta0": self.theta0.tolist(),
            },
        )

    def _step(
        self,
        k: int,
        trace: Trace,
        recorders: Sequence[Recorder],
        log: bool,
        bar: Any,
        on_step: Callable[[tuple], None] | None,
    ) -> None:
        """Control step k: measure, command, record (to the recorders if `log`, or if it is the
        last or a faulting step), check, then advance the plant one period."""
        sc, plant = self.scenario, self.plant
        st = plant.state()
        pos, R, twist = self.reference_at(k * sc.controller.control_period)
        last = k == self.n_steps
        if on_step is not None:
            on_step((st.base_pos, st.base_R, st.theta, pos, R, twist))
        t0 = _time.perf_counter()
        if self.task.clearance is not None and self.task.clearance.floating:  # measured, copied in
            self.task.clearance.set_obstacles(*plant.obstacle_state())
        if self.task.servo is not None:  # the joint rates measured: the limit dampers' servo model
            self.task.servo.measure(st.thetadot)
        need_gradient = self.controller.needs_gradient and not last
        terms = self.task.terms(st.base_pos, st.base_R, st.theta, pos, R, twist, need_gradient=need_gradient)
        cmd = self.controller(terms) if not last else None
        ctrl_time = _time.perf_counter() - t0
        r_star = self.feasibility(terms) if sc.controller.feasibility_lp else float("nan")
        thetadot_cmd = cmd.thetadot if cmd is not None else np.zeros(self.chain.n)
        rec = self._record(k, st, pos, R, twist, terms, cmd, thetadot_cmd, ctrl_time)
        self._worker.submit(functools.partial(self._figures, rec, st, R))  # before the step's trace row and records
        rec.extra["min_max_rate"] = r_star
        if isinstance(plant, KinematicPlant):  # the error estimate of the step that led here
            rec.extra["integration_error"] = plant.error_estimate
        cause = self._fault(st, thetadot_cmd, rec, sc.plant.weld_tear_pos, sc.plant.weld_tear_rot)
        self._unjudged.append(_Unjudged(rec, st, cmd, bool(log or last or cause)))
        if len(self._unjudged) >= (JUDGE_BATCH_THREADED if self._worker.threaded else JUDGE_BATCH):
            self._judge_steps(trace, recorders)
        if cause:  # run() judges, traces and logs this step on the way out
            raise SimulationFault(k, st.time, cause)
        if last:
            return
        bar.update(1)  # a tqdm bar, a no-op when stderr is not a terminal (progress_bar)
        if k % 25 == 0:
            bar.set_postfix_str(
                f"t={st.time:.2f} s  err={rec.track_err_pos * 1e3:.3g} mm  {rec.solver_status}", refresh=False
            )
        plant.command(thetadot_cmd)
        if self.task.servo is not None:
            self.task.servo.commanded(thetadot_cmd)
        with self._worker.window():  # the bookkeeping queued so far runs while MuJoCo steps
            diverged = plant.step(self.substeps)
        if diverged:
            raise SimulationFault(k + 1, st.time + sc.controller.control_period, diverged)

    def _judge_steps(self, trace: Trace, recorders: Sequence[Recorder]) -> None:
        """Queue the analytical model's figures of the steps not yet judged (one batched call, bit for
        bit one state at a time, sim.judge), then each step's trace row and, if logged, its record."""
        steps, self._unjudged = self._unjudged, []
        if not steps:
            return
        self._worker.submit(functools.partial(self._judge, steps))
        for s in steps:
            self._worker.submit(functools.partial(self._log, s, trace, recorders))

    def _judge(self, steps: list[_Unjudged]) -> None:
        h, pred, scale, pred_ctl = self.judge.model_momenta([s.state for s in steps])
        for i, s in enumerate(steps):
            rec = s.record
            rec.momentum_model, rec.base_twist_pred = h[i], pred[i]
            rec.extra["momentum_scale"], rec.extra["base_twist_pred_controller"] = float(scale[i]), pred_ctl[i]

    def _log(self, s: _Unjudged, trace: Trace, recorders: Sequence[Recorder]) -> None:
        self._trace(trace, s.record, s.cmd)
        for r in recorders if s.log else ():
            r.record(s.record)

    def _record(self, k, st, pos, R, twist, terms, cmd, thetadot_cmd, ctrl_time) -> StepRecord:
        """The step's record; the analytical model's figures (momentum_model, base_twist_pred and
        the extras momentum_scale, base_twist_pred_controller) are NaN until _judge, the clearance
        figures, the base's rotation, the joint-range margin and the reference's quaternion until
        _figures (both queued on the log worker: the fault checks and the next command need none)."""
        d = self.plant.data
        fig = self.judge.plant_figures(self.plant)
        unjudged = np.full(6, np.nan)
        if self.scenario.trajectory.frame == "base":
            # tracking is judged relative to the base: the reference is the target pose in the base frame
            Rb = st.base_R
            rel_p = Rb.T @ (st.target_pos - st.base_pos)
            rel_R = Rb.T @ st.target_R
            track_p = _norm(rel_p - pos)
            track_r = _angle(R @ rel_R.T)
        else:
            track_p = _norm(st.target_pos - pos)
            track_r = _angle(R @ st.target_R.T)
        if self.scenario.trajectory.pose == "position":
            track_r = float("nan")  # attitude is free by choice
        return StepRecord(
            step=k,
            time=st.time,
            qpos=d.qpos.copy(),
            qvel=d.qvel.copy(),
            body_pos=d.xpos.copy(),
            body_quat=d.xquat.copy(),
            base_pos=st.base_pos,
            base_quat=st.base_quat,
            base_twist=st.base_twist,
            theta=st.theta,
            thetadot=st.thetadot,
            target_pos=st.target_pos,
            target_quat=st.target_quat,
            target_twist=st.target_twist,
            target_pos_des=np.asarray(pos, float),
            target_quat_des=unjudged[:4],
            target_twist_des=np.asarray(twist, float),
            command=thetadot_cmd,
            controller=self.scenario.controller.method,
            solver_status=cmd.status if cmd else "end",
            solver_iterations=cmd.iterations if cmd else 0,
            equality_miss=cmd.equality_miss if cmd else 0.0,
            relaxed=bool(cmd.relaxed) if cmd else False,
            damping=terms.damping,
            control_time=ctrl_time,
            mw=terms.mw,
            ms=terms.ms,
            manip_matrix=terms.M,
            track_err_pos=track_p,
            track_err_rot=track_r,
            weld_err_pos=fig.weld_err_pos,
            weld_err_rot=fig.weld_err_rot,
            momentum_plant=fig.momentum_plant,
            momentum_model=unjudged,
            base_twist_pred=unjudged,
            extra={
                "sigma_min": terms.sigma_min,
                "momentum_scale": float("nan"),
                "base_twist_pred_controller": unjudged,
                # the step's QP solves (0 for pi and gp): how many, how many hit the iteration cap or
                # failed, and each one's problem, verdict and iterations
                "solver_solves": cmd.solves if cmd else 0,
                "solver_capped": cmd.capped if cmd else 0,
                "solver_failed": cmd.failed if cmd else 0,
                "solver_calls": cmd.calls if cmd else "",
            },
        )

    def _figures(self, rec: StepRecord, st: PlantState, R: np.ndarray) -> None:
        """The record's figures no fault check or command needs (on the log worker): the reference's
        quaternion (R its attitude), the base's rotation, the joint-range margin [rad], and the closest
        checked pair's distance [m] (up to CLEARANCE_RANGE) and name at rec.qpos, on a replica of the
        controller's geometry model (its own MjData); each pair's smallest distance so far is kept in
        `clearance_low` (P,) for the summary (a trace column of every pair would hold 360 MB per hour)."""
        rec.target_quat_des = self.reference.quat_of(R)
        rec.base_rotation = _angle(st.base_R @ self._R0.T)
        rec.joint_range_margin = float(np.min(range_margin(st.theta, *self.task.joint_range)))
        c = self._figures_geometry
        if c is None:
            rec.clearance_min, rec.clearance_pair = CLEARANCE_RANGE, ""
            return
        c.set_qpos(rec.qpos)
        self.clearance_low, i, rec.clearance_min = c.closest(CLEARANCE_RANGE, self.clearance_low)
        rec.clearance_pair = c.pairs[i].name

    @staticmethod
    def _trace(trace: Trace, rec: StepRecord, cmd) -> None:
        # kinematic plant: the row validation recognises it by (one row, one add: the trace's columns are fixed)
        extra = {"integration_error": rec.extra["integration_error"]} if "integration_error" in rec.extra else {}
        trace.add(
            **extra,
            time=rec.time,
            qpos=rec.qpos,
            qvel=rec.qvel,
            mw=rec.mw,
            ms=rec.ms,
            track_err_pos=rec.track_err_pos,
            track_err_rot=rec.track_err_rot,
            command=rec.command,
            thetadot=rec.thetadot,
            theta=rec.theta,
            base_pos=rec.base_pos,
            base_quat=rec.base_quat,
            base_twist=rec.base_twist,
            base_twist_pred=rec.base_twist_pred,
            target_pos=rec.target_pos,
            target_pos_des=rec.target_pos_des,
            weld_err_pos=rec.weld_err_pos,
            weld_err_rot=rec.weld_err_rot,
            momentum_plant=rec.momentum_plant,
            momentum_model=rec.momentum_model,
            equality_miss=rec.equality_miss,
            relaxed=rec.relaxed,
            status=rec.solver_status,
            control_time=rec.control_time,
            damping=rec.damping,
            sigma_min=rec.extra["sigma_min"],
            momentum_scale=rec.extra["momentum_scale"],
            min_max_rate=rec.extra.get("min_max_rate", float("nan")),
            base_twist_pred_controller=rec.extra["base_twist_pred_controller"],
            base_rotation=rec.base_rotation,
            clearance_min=rec.clearance_min,
            joint_range_margin=rec.joint_range_margin,
            iterations=rec.solver_iterations,
            solves=rec.extra["solver_solves"],
            capped=rec.extra["solver_capped"],
            failed=rec.extra["solver_failed"],
            active=cmd is not None,
        )

    def _fault(self, st, thetadot_cmd, rec, tear_p, tear_r) -> str | None:
        vecs = (st.theta, st.thetadot, st.base_twist, thetadot_cmd, st.target_pos)
        if not np.isfinite(np.concatenate(vecs)).all():  # one check; then which
            for name, v in zip(_CHECKED_VECTORS, vecs):
                if not np.all(np.isfinite(v)):
                    return f"non-finite {name}"
        if not (math.isfinite(rec.mw) and math.isfinite(rec.ms)):
            return "non-finite manipulability"
        peak = max(map(abs, st.thetadot.tolist()))  # finite here: exactly numpy's max |thetadot|
        if peak > DIVERGENCE_RATE:
            return f"simulation diverging: |thetadot| = {peak:.3g} rad/s > {DIVERGENCE_RATE}"
        if rec.weld_err_pos > tear_p or rec.weld_err_rot > tear_r:
            what = (
                "closure lost: end effectors disagree on the target by"
                if self.plant.kind == "kinematic"
                else "weld torn: violation"
            )
            return f"{what} {rec.weld_err_pos:.3g} m / {rec.weld_err_rot:.3g} rad beyond {tear_p} m / {tear_r} rad"
        pl = self.scenario.plant
        if rec.track_err_pos > pl.abort_tracking_error:
            return (
                f"reference left the workspace: target {rec.track_err_pos:.3g} m from the reference "
                f"(abort_tracking_error = {pl.abort_tracking_error} m)"
            )
        m = rec.mw if self.scenario.controller.index == "mw" else rec.ms
        if self._m0 is None:
            self._m0 = m
        elif m < pl.abort_index_ratio * self._m0:
            return (
                f"reference left the workspace: manipulability collapsed to {m / self._m0:.3g} of its initial "
                f"value (abort_index_ratio = {pl.abort_index_ratio})"
            )
        return None


def _norm(v: np.ndarray) -> float:
    """float(np.linalg.norm(v)) of a 1-D float array, bit for bit: numpy computes sqrt(v.dot(v))
    (and a square root rounds correctly either way), without its dispatch (a third of a call)."""
    return math.sqrt(v.dot(v))


def _angle(R: np.ndarray) -> float:
    """Rotation angle of R [rad] (|lie.so3_log(R)|, by the short-stack route)."""
    return _norm(rotation_vectors(R[None])[0])
