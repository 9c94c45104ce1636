"""Collision geometry per link in the robot description (issue 15): the packaged robots state
theirs (mjspace.robot.collision), bit for bit the boxes and capsules their MJCF draws; a user
MJCF states its own as geoms in group 3 (mjcf_reader), and the controller's geometry model then
checks exactly those; the dynamics do not see them."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from mjspace.control.clearance import Clearance
from mjspace.model.kinematics import ChainModel
from mjspace.robot.description import ROBOT_NAMES, packaged_robot
from mjspace.sim.mjcf import ROBOT_FILE, robot_dir
from mjspace.sim.mjcf_reader import read_robot

BOX_CAPSULE = (int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CAPSULE))


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_packaged_shapes_are_the_drawn_geoms(name):
    """Each body's declared shapes, compiled in the controller's model, have exactly the pose and
    size of the MJCF's own boxes and capsules on that body, in the same order."""
    robot = packaged_robot(name)
    assert robot.collision_shapes()
    path = robot_dir(name) / ROBOT_FILE
    c = Clearance(ChainModel(robot), path)
    drawn = mujoco.MjModel.from_xml_path(str(path))
    for body, shapes in robot.collision_shapes():
        mine = [g for g in c.geoms if c.m.body(int(c.m.geom_bodyid[g])).name == body]
        b = drawn.body(body).id
        theirs = [g for g in range(drawn.ngeom) if drawn.geom_bodyid[g] == b and int(drawn.geom_type[g]) in BOX_CAPSULE]
        assert len(mine) == len(shapes) == len(theirs), body
        for g, h in zip(mine, theirs):
            assert c.m.geom_type[g] == drawn.geom_type[h], body
            for field in ("geom_pos", "geom_quat", "geom_size"):
                np.testing.assert_array_equal(getattr(c.m, field)[g], getattr(drawn, field)[h], err_msg=f"{body} {field}")


def test_shapes_leave_the_dynamics_alone():
    """The description's fingerprint (every dynamic and kinematic number) is that without shapes."""
    robot = packaged_robot("paper")
    bare = dataclasses.replace(
        robot,
        base=dataclasses.replace(robot.base, collision=()),
        target=dataclasses.replace(robot.target, collision=()),
        arms=tuple(
            dataclasses.replace(a, joints=tuple(dataclasses.replace(j, collision=()) for j in a.joints))
            for a in robot.arms
        ),
    )
    assert bare.collision_shapes() == [] and bare.fingerprint() == robot.fingerprint()


def test_user_mjcf_names_its_collision_geoms(tmp_path):
    """A copy of the paper MJCF with a group-3 box on the base and a group-3 sphere on left/link4:
    the reader states them, and the controller's model checks those two geoms only."""
    text = (robot_dir("paper") / ROBOT_FILE).read_text()
    text = text.replace('<freejoint name="base"/>', '<freejoint name="base"/>\n<geom type="box" size="0.8 0.7 0.5" group="3"/>', 1)
    link4 = '<body name="left/link4"'
    i = text.index(link4)
    j = text.index(">", i) + 1
    text = text[:j] + '\n<geom type="sphere" size="0.2" pos="0 -0.6 0" group="3"/>' + text[j:]
    (tmp_path / "mine.xml").write_text(text)
    robot = read_robot(tmp_path / "mine.xml")
    declared = {b: s for b, s in robot.collision_shapes() if s}
    assert set(declared) == {"base", "left/link4"}
    assert declared["left/link4"][0].kind == "sphere" and declared["left/link4"][0].size == (0.2,)
    np.testing.assert_array_equal(declared["left/link4"][0].pos, (0.0, -0.6, 0.0))
    c = Clearance(ChainModel(robot), tmp_path / "mine.xml")
    kinds = sorted(int(c.m.geom_type[g]) for g in c.geoms)
    assert kinds == sorted([int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_SPHERE)])
