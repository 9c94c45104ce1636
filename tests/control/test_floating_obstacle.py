"""A free-floating obstacle (the scenario's [obstacle] with floating = true): its own free body in
the plant, drifting and tumbling; its measured pose and twist copied into the controller's own
geometry model; its motion in the distance rows' bounds (against finite differences along the
obstacle's own motion); the robot's momentum judged without it; and the closed loop on the
packaged circle_drifting_obstacle scenario."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from controller_states import (
    TUMBLING_BOX,
    assert_default_solver_solved_every_step,
    assert_obstacles_leave_the_robot_alone,
)

from mjspace.control import TaskModel
from mjspace.control.clearance import CLEARANCE_RANGE, Clearance, floating_inertia, obstacles_of
from mjspace.errors import ConfigError
from mjspace.model.lie import quat_to_mat, so3_exp
from mjspace.robot.description import paper_robot
from mjspace.scenario.settings import ControllerSettings, ObstacleSettings
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.factory import build_plant
from mjspace.sim.plant import DEFAULT_MODEL, Plant

BOX = TUMBLING_BOX  # a box near the left arm, moving and tumbling (controller_states)
# Central differences of the distances along the obstacle's own motion only (joints and base held):
# max |fd - drift| [m/s] over the 6 pairs within range at h = 1e-4: 1.5e-10, 1e-5: 2.0e-11, 1e-6: 1.5e-10
FD_STEP, FD_ATOL = 1e-5, 1e-9


def test_box_inertia_is_the_uniform_box():
    """MuJoCo's inertia of the shape: I_x = m (b^2 + c^2) / 3 for half extents (a, b, c)."""
    a, b, c = BOX.size
    want = BOX.mass / 3 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(floating_inertia(BOX), want, rtol=1e-12)


def test_drift_rows_against_finite_differences(chain, theta0):
    """With the robot held, dd/dt of every pair with the obstacle is the drift term of its row."""
    task = TaskModel(chain, ControllerSettings())
    c = Clearance(chain, DEFAULT_MODEL, (BOX,))
    st = task.eval.state(np.zeros(3), np.eye(3), theta0)
    c.set_state(st, theta0)
    c.choose_pairs()
    v, w = np.array(BOX.velocity), np.array(BOX.angular_velocity)
    R0 = so3_exp(np.array([0.3, -0.2, 0.5]))
    q0 = np.array([*BOX.pos, *_quat(R0)])

    def dist(h):  # the obstacle moved for h seconds at its (constant) twist: centre along v, turned by w
        c.set_obstacles(np.r_[q0[:3] + h * v, _quat(so3_exp(h * w) @ R0)], np.r_[v, w])
        c.set_state(st, theta0)
        return c.distances(CLEARANCE_RANGE)

    fd = (dist(FD_STEP) - dist(-FD_STEP)) / (2 * FD_STEP)
    dist(0.0)
    d, A, drift, _ = c.rows(st, CLEARANCE_RANGE)
    mine = np.array(["obstacle0" in p.name for p in c.pairs]) & (d < CLEARANCE_RANGE)
    # measured 6 pairs, |drift| >= 0.040 m/s
    assert mine.sum() >= 3 and np.abs(drift[mine]).min() > 1e-3, (mine.sum(), drift[mine])
    assert np.abs(fd - drift)[mine].max() <= FD_ATOL
    assert np.all(drift[~mine] == 0.0)


def _quat(R):
    from mjspace.model.lie import mat_to_quat

    return mat_to_quat(R)


def test_plant_drifts_the_obstacle_and_judges_the_robot_alone(theta0):
    """The obstacle moves at its initial twist (no contact, no gravity: its centre at constant
    velocity); the robot's state and momentum are those without it to round-off (the extra dofs
    change MuJoCo's factorisation order: measured 2.2e-15 rad on the joints after 0.2 s, 6.8e-14
    on the momentum); the world's total has the obstacle's m v besides."""
    robot = paper_robot()
    plain, with_obs = Plant(robot), Plant(robot, obstacles=(BOX,))
    assert_obstacles_leave_the_robot_alone(plain, with_obs, theta0)
    qpos, twist = with_obs.obstacle_state()
    t = with_obs.data.time
    np.testing.assert_allclose(qpos[0, :3], np.array(BOX.pos) + t * np.array(BOX.velocity), atol=1e-12)
    np.testing.assert_allclose(twist[0, :3], BOX.velocity, atol=1e-12)
    # the body's angular momentum is conserved (torque free): R I R^T w at t equals that at 0
    Rt, I = quat_to_mat(qpos[0, 3:]), np.diag(floating_inertia(BOX))
    np.testing.assert_allclose(Rt @ I @ Rt.T @ twist[0, 3:], I @ np.array(BOX.angular_velocity), atol=1e-9)
    import mujoco

    mujoco.mj_subtreeVel(with_obs.model, with_obs.data)
    world_P = with_obs.model.body_subtreemass[0] * with_obs.data.subtree_linvel[0]
    np.testing.assert_allclose(world_P - with_obs.momentum()[0][:3], BOX.mass * np.array(BOX.velocity), atol=1e-12)


def test_bad_obstacle_settings():
    with pytest.raises(ConfigError, match="obstacle.velocity"):
        obstacles_of(ObstacleSettings(kind="sphere", velocity=(0.1, 0.0, 0.0)))
    with pytest.raises(ConfigError, match="obstacle.floating"):  # the loader refuses it
        with_overrides(load_scenario("circle_drifting_obstacle"), **{"plant.kind": "kinematic"})
    sc = load_scenario("circle_drifting_obstacle")  # and so does the plant's builder, for a scenario built in code
    sc = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, kind="kinematic"))
    with pytest.raises(ConfigError, match="obstacle.floating"):
        build_plant(sc, paper_robot(), DEFAULT_MODEL)


@pytest.mark.slow
def test_closed_loop_makes_room_for_the_drifting_obstacle(run_cached):
    """circle_drifting_obstacle: every pair with the sphere stays >= the 0.02 m margin, and so does every
    other pair (measured: left/link4 - obstacle0 20.044 mm, all pairs 20.033 mm, base[0] - left/link6;
    before the rows took in their measured shortfall and the heading the servos' settling time 19.20 mm,
    0.80 mm inside), the run PASSes (momentum, welds, penetration) with OSQP solving every
    step; circle_clearance's own motion, with the sphere where it drifts, takes a link 0.10 m into it."""
    out = run_cached("circle_drifting_obstacle")
    s = out.summary
    assert s["verdict"] == "PASS", s["failed"]
    assert_default_solver_solved_every_step(s)
    with_obs = {k: v for k, v in s["clearance"]["pairs_min_m"].items() if "obstacle0" in k}
    assert min(with_obs.values()) >= 0.02, with_obs
    assert s["clearance"]["min_m"] >= 0.02, s["clearance"]
    # the same circle without the obstacle in the controller's view, the sphere placed where it drifts
    base = run_cached("circle_clearance")
    c, ob = out.sim.task.clearance, out.sim.plant.obstacles[0]
    q, t = base.result.trace.array("qpos"), base.result.trace.array("time")
    mine = [i for i, p in enumerate(c.pairs) if "obstacle0" in p.name]
    closest = np.inf
    for k in range(len(q)):
        c.set_qpos(np.r_[q[k], np.array(ob.pos) + t[k] * np.array(ob.velocity), 1.0, 0.0, 0.0, 0.0])
        closest = min(closest, c.distances(CLEARANCE_RANGE)[mine].min())  # a sphere: its attitude does not matter
    assert closest < -0.05, closest  # measured -0.103 m (left/link2, t = 6.76 s)
