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
