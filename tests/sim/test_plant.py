"""The plant's conventions, each checked against MuJoCo's own routines (fast; the closed-loop
runs would also notice, but only minutes later).

MuJoCo stores a free joint's angular velocity in the body frame; mjspace.plant is the one
place that converts it to the inertial frame (README "Conventions").
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjspace.sim.plant import Plant
from mjspace.robot.description import paper_robot

TOL = 1e-12  # [m/s, rad/s]; a rotation of a 3-vector, round-off only


@pytest.fixture(scope="module")
def plant():
    return Plant(paper_robot())


def _world_twist(plant, body):
    """[v; w] of the body's frame origin in the inertial frame, from mj_objectVelocity."""
    res = np.zeros(6)
    mujoco.mj_objectVelocity(plant.model, plant.data, mujoco.mjtObj.mjOBJ_BODY, body, res, 0)
    return np.concatenate([res[3:], res[:3]])  # MuJoCo orders it [w; v]


def test_state_twists_are_inertial_at_a_rotated_state(plant):
    rng = np.random.default_rng(3)
    for _ in range(3):
        qb, qt = rng.normal(size=4), rng.normal(size=4)
        plant.reset(rng.uniform(-1, 1, 14), rng.normal(size=3), qt / np.linalg.norm(qt), base_pos=rng.normal(size=3),
                    base_quat=qb / np.linalg.norm(qb))
        d = plant.data
        d.qvel[:] = rng.normal(size=plant.model.nv)
        mujoco.mj_forward(plant.model, d)
        st = plant.state()
        np.testing.assert_allclose(st.base_twist, _world_twist(plant, plant.base_body), atol=TOL)
        np.testing.assert_allclose(st.target_twist, _world_twist(plant, plant.target_body), atol=TOL)
        # the body-frame reading differs: the conversion is not a no-op at these attitudes
        assert np.linalg.norm(d.qvel[plant.base_dof + 3 : plant.base_dof + 6] - st.base_twist[3:]) > 0.1


def test_reset_takes_inertial_twists(plant):
    """reset(base_twist=..., target_twist=...) in the inertial frame reads back the same through
    state() and through MuJoCo."""
    rng = np.random.default_rng(4)
    qb = rng.normal(size=4)
    qb /= np.linalg.norm(qb)
    xb, xt, th = rng.normal(size=6), rng.normal(size=6), rng.normal(size=14)
    plant.reset(np.zeros(14), np.array([2.5, 0, 0]), base_quat=qb, thetadot=th, base_twist=xb, target_twist=xt)
    np.testing.assert_allclose(plant.state().base_twist, xb, atol=TOL)
    np.testing.assert_allclose(_world_twist(plant, plant.base_body), xb, atol=TOL)
    np.testing.assert_allclose(_world_twist(plant, plant.target_body), xt, atol=TOL)


def _plant_at(rng, plant):
    """The plant at a random state: joints over +-2 rad, base and target turned and moving."""
    from mjspace.model.lie import mat_to_quat, so3_exp

    theta = rng.uniform(-2.0, 2.0, len(plant.joint_qpos))
    plant.reset(
        theta,
        rng.normal(size=3),
        mat_to_quat(so3_exp(rng.normal(size=3))),
        base_pos=rng.normal(size=3),
        base_quat=mat_to_quat(so3_exp(rng.normal(size=3))),
        thetadot=rng.normal(size=len(theta)),
        base_twist=rng.normal(size=6),
        target_twist=rng.normal(size=6),
    )


def test_state_and_weld_figures_are_the_straightforward_ones_bit_for_bit(plant):
    """state() and weld_violation() (read with few numpy calls) against the plain reading of MuJoCo's
    arrays (each field sliced and copied, the twists turned by quat_to_mat, np.linalg.norm per row)
    at 200 random states, the welds torn apart."""
    from mjspace.model.evaluator import rotation_vectors
    from mjspace.model.lie import quat_to_mat

    rng = np.random.default_rng(5)
    for _ in range(200):
        _plant_at(rng, plant)
        d, st = plant.data, plant.state()
        qp, qv, b, t = d.qpos, d.qvel, plant.base_qpos, plant.target_qpos
        Rb, Rt = quat_to_mat(qp[b + 3 : b + 7].copy()), quat_to_mat(qp[t + 3 : t + 7].copy())
        bv, tv = qv[plant.base_dof : plant.base_dof + 6].copy(), qv[plant.target_dof : plant.target_dof + 6].copy()
        bv[3:], tv[3:] = Rb @ bv[3:], Rt @ tv[3:]
        plain = dict(
            base_pos=qp[b : b + 3], base_quat=qp[b + 3 : b + 7], base_twist=bv, theta=qp[plant.joint_qpos],
            thetadot=qv[plant.joint_dof], target_pos=qp[t : t + 3], target_quat=qp[t + 3 : t + 7], target_twist=tv,
            base_R=Rb, target_R=Rt,
        )  # fmt: skip
        for key, v in plain.items():
            mine = getattr(st, key)
            assert mine.tobytes() == v.tobytes() and mine.shape == v.shape, key
            assert not np.shares_memory(mine, d.qpos) and not np.shares_memory(mine, d.qvel), key
        ee, gr = plant.ee_sites, plant.grasp_sites
        dp = d.site_xpos[ee] - d.site_xpos[gr]
        R1, R2 = d.site_xmat[ee].reshape(-1, 3, 3), d.site_xmat[gr].reshape(-1, 3, 3)
        w = rotation_vectors(R2 @ np.swapaxes(R1, 1, 2))
        expected = float(np.linalg.norm(dp, axis=1).max()), float(np.linalg.norm(w, axis=1).max())
        assert plant.weld_violation() == expected and expected[0] > 1e-3


def test_step_refreshes_what_is_read_as_mj_forward_would_and_leaves_the_physics_alone():
    """After step() (positions, centre-of-mass frames and velocities refreshed, not the whole
    mj_forward) every array the loop, the records and the figures read equals a full mj_forward's bit
    for bit, and 50 control periods give the same states bit for bit as a plant that also runs
    mj_forward after each (which the next mj_step would overwrite)."""
    robot = paper_robot()
    a, b = Plant(robot), Plant(robot)
    rng = np.random.default_rng(2)
    theta = rng.uniform(-1.0, 1.0, len(a.joint_qpos))
    for p in (a, b):
        p.reset(theta, [0.9, 0.0, 0.1], thetadot=np.zeros(len(theta)), base_twist=np.zeros(6), target_twist=np.zeros(6))
    read = ("xpos", "xquat", "xmat", "site_xpos", "site_xmat", "subtree_com", "cvel", "cdof", "qpos", "qvel")
    for k in range(50):
        cmd = 0.3 * np.sin(0.2 * k + np.arange(len(theta)))
        for p in (a, b):
            p.command(cmd)
            assert p.step(20) is None
        mujoco.mj_forward(b.model, b.data)
        for name in read:
            assert getattr(a.data, name).tobytes() == getattr(b.data, name).tobytes(), (k, name)
        assert a.momentum()[0].tobytes() == b.momentum()[0].tobytes()
        assert a.weld_violation() == b.weld_violation()
