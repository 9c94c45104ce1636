"""The committed MJCF is generated from the robot data and carries Table 1 (with our stated choices)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from mjspace.errors import ModelError
from mjspace.robot.description import LINK1_INERTIA_TABLE1, ROBOT_NAMES, packaged_robot, paper_robot
from mjspace.sim.mjcf import MJCF_DIR, ROBOT_FILE, SCENE_FILE, PlantSettings, robot_dir, robot_xml, scene_xml, write_mjcf
from mjspace.sim.plant import Plant


# The grasp keyframe is the minimum-norm IK solution (model/ik.py: LAPACK solves and SVDs), whose
# last digits follow the machine's BLAS kernels: regenerated on an AVX2 machine (OpenBLAS's Haswell
# kernel) the committed files' keyframes moved by up to 1.0e-15 rad, every robot. Held to 100x
# that; any change of the robot's data moves them far more (a link 1 nm longer: ~1e-9 rad).
KEYFRAME_ROUND_OFF = 1e-13  # [rad, m]
_KEY_QPOS = re.compile(r'(<key name="[^"]*" qpos=")([^"]*)(")')


def _with_keyframes_apart(text: str) -> tuple[str, list[np.ndarray]]:
    """The file's text with every keyframe's qpos taken out, and those qpos vectors."""
    qpos = [np.array(m.group(2).split(), dtype=float) for m in _KEY_QPOS.finditer(text)]
    return _KEY_QPOS.sub(r"\1...\3", text), qpos


@pytest.mark.parametrize("robot_name", ROBOT_NAMES)
def test_regenerating_changes_nothing(tmp_path, robot_name):
    """Every character the same, but the keyframes' last digits (KEYFRAME_ROUND_OFF)."""
    write_mjcf(tmp_path, robot=packaged_robot(robot_name))
    for name in (ROBOT_FILE, SCENE_FILE):
        new, new_keys = _with_keyframes_apart((tmp_path / name).read_text())
        old, old_keys = _with_keyframes_apart((robot_dir(robot_name) / name).read_text())
        assert new == old, f"{robot_name} {name}: run `mjspace model --write`"
        assert [k.shape for k in new_keys] == [k.shape for k in old_keys]
        for a, b in zip(new_keys, old_keys):
            assert np.abs(a - b).max() <= KEYFRAME_ROUND_OFF, f"{robot_name} {name}: run `mjspace model --write`"


def _bodies():
    root = ET.parse(MJCF_DIR / ROBOT_FILE).getroot()
    return {b.get("name"): b for b in root.iter("body")}


def test_table1_values_in_the_file():
    bodies = _bodies()
    masses = [3, 8, 2, 6, 2, 2, 4]
    for arm in ("left", "right"):
        for i, mass in enumerate(masses):
            inertial = bodies[f"{arm}/link{i + 1}"].find("inertial")
            assert float(inertial.get("mass")) == mass
    base = bodies["base"].find("inertial")
    assert float(base.get("mass")) == 400 and [float(x) for x in base.get("diaginertia").split()] == [128, 340, 340]
    target = bodies["target"].find("inertial")
    assert float(target.get("mass")) == 100 and [float(x) for x in target.get("diaginertia").split()] == [10, 20, 20]
    link2 = [float(x) for x in bodies["left/link2"].find("inertial").get("diaginertia").split()]
    assert link2 == [1.3824, 0.0256, 1.3824]


def test_link1_inertia_is_the_stated_physical_correction():
    I = [float(x) for x in _bodies()["left/link1"].find("inertial").get("diaginertia").split()]
    a, b, c = LINK1_INERTIA_TABLE1
    assert a + b < c  # Table 1 as printed is not a rigid body
    assert I == [0.005, 0.005, 0.0096]
    assert I[0] + I[1] >= I[2] and I[0] + I[2] >= I[1]


def test_rod_links_have_midpoint_centres_of_mass():
    # link 2 spans d3 = 1.450 m along -y of its frame (left arm, alpha_2 = +90 deg)
    com = [float(x) for x in _bodies()["left/link2"].find("inertial").get("pos").split()]
    np.testing.assert_allclose(com, [0, -0.725, 0], atol=1e-12)
    com = [float(x) for x in _bodies()["right/link4"].find("inertial").get("pos").split()]
    np.testing.assert_allclose(com, [0, 0.645, 0], atol=1e-12)


def test_model_compiles_and_steps_without_warnings():
    m = mujoco.MjModel.from_xml_path(str(MJCF_DIR / SCENE_FILE))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    for _ in range(200):
        mujoco.mj_step(m, d)
    assert all(d.warning[i].number == 0 for i in range(int(mujoco.mjtWarning.mjNWARNING)))
    assert m.opt.gravity.tolist() == [0, 0, 0]


def test_missing_names_give_clear_errors(tmp_path):
    robot = paper_robot()
    text = robot_xml(robot, PlantSettings()).replace('general name="right/joint7"', 'general name="right/j7"')
    (tmp_path / "bad.xml").write_text(text)
    with pytest.raises(ModelError, match=r"no actuator named 'right/joint7'.*right/j7"):
        Plant(robot, tmp_path / "bad.xml")
    text = robot_xml(robot, PlantSettings()).replace('joint name="left/joint3"', 'joint name="left/j3"')
    text = text.replace('joint="left/joint3"', 'joint="left/j3"')
    (tmp_path / "bad2.xml").write_text(text)
    with pytest.raises(ModelError, match=r"no joint named 'left/joint3'"):
        Plant(robot, tmp_path / "bad2.xml")
    with pytest.raises(ModelError, match="does not exist"):
        Plant(robot, tmp_path / "nowhere.xml")
    (tmp_path / "broken.xml").write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ModelError, match="could not load"):
        Plant(robot, tmp_path / "broken.xml")


def test_scene_includes_robot():
    assert f'<include file="{ROBOT_FILE}"/>' in scene_xml()
