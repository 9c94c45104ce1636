"""Any robot, any target: the MJCF convention (reader errors), the target as a scenario field, and
closed loops on the packaged three-arm and single-arm robots and on a user's MJCF.

The model-vs-MuJoCo agreement on these robots is in test_model_vs_mujoco.py and
test_gradient.py (parametrized over helpers_model.CASES).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "model"))  # helpers_model, user_robot
from helpers_model import make_case  # noqa: E402
from mjspace.cli import main  # noqa: E402
from mjspace.errors import ConfigError, ModelError  # noqa: E402
from mjspace.scenario.toml_io import load_scenario, with_overrides  # noqa: E402
from mjspace.sim.factory import build_simulation  # noqa: E402
from mjspace.sim.mjcf_reader import read_robot  # noqa: E402
from mjspace.sim.replay import validate_run  # noqa: E402
from mjspace.sim.runner import execute  # noqa: E402
from user_robot import TARGET_POS, user_robot_xml  # noqa: E402


@pytest.fixture(scope="module")
def user_xml(tmp_path_factory):
    return make_case("user", tmp_path_factory.mktemp("user_robot")).xml


@pytest.mark.parametrize("old, new, needle", [
    ("target/grasp_b", "target/grip_b", "no site 'target/grasp_b'"),  # the site and its weld
    ('<weld site1="b/ee" site2="target/grasp_b"/>', "", "arm 'b' needs one weld"),
    ('<velocity name="a/j3" joint="a/j3"', '<velocity name="a/j3" joint="a/j2"', "joint 'a/j2' needs exactly one joint-rate actuator, found 2"),
    ('gravity="0 0 0"', 'gravity="0 0 -9.81"', "gravity"),
    ('<body name="base">', '<body name="bus">', "no body named 'base'"),
    ('"b/ee"', '"b/tool"', "body 'b/l1' is neither the base"),
    ('<joint name="a/j4" type="hinge" axis="1 0 0" pos="0 0 0"/>',
     '<joint name="a/j4" type="hinge" axis="1 0 0" pos="0 0 0"/><joint name="a/j4b" axis="0 1 0"/>',
     "exactly one hinge joint"),
    ('<velocity name="a/j1" joint="a/j1" kv="1"/>', '<position name="a/j1" joint="a/j1" kp="1"/>', "joint-rate servo"),
    ("</worldbody>", '<body name="junk" pos="3 3 3"><freejoint/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody>',
     "body 'junk'"),
])
def test_a_file_that_breaks_the_convention_names_what_is_missing(tmp_path, old, new, needle):
    text = user_robot_xml()
    assert old in text, old
    path = tmp_path / "bad.xml"
    path.write_text(text.replace(old, new))
    with pytest.raises(ModelError, match=needle):
        read_robot(path)


def test_bad_robot_file_exits_2_naming_it(tmp_path, capsys):
    path = tmp_path / "bad.xml"
    path.write_text(user_robot_xml().replace("target/grasp_a", "target/other"))
    toml = tmp_path / "s.toml"
    toml.write_text(f'name = "bad"\n[robot]\nmjcf = "{path}"\n[trajectory]\nkind = "hold"\nduration = 0.1\n')
    assert main(["run", str(toml), "--out", str(tmp_path / "run"), "--no-mcap", "--no-rerun", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "target/grasp_a" in err and "Traceback" not in err


def test_reader_gives_the_file_order_and_the_arm_lengths(user_xml):
    r = read_robot(user_xml)
    assert [a.name for a in r.arms] == ["a", "b"] and [a.n_joints for a in r.arms] == [6, 7]
    assert r.joint_names()[:2] == ["a/j1", "a/j2"]
    assert r.arms[1].joints[2].offset == pytest.approx(-0.2)  # ref = 0.2 on b/j3: angle = qpos - ref
    assert r.joint_armature[[1, 9]].tolist() == [0.3, 0.05] and np.count_nonzero(r.joint_armature) == 2
    assert r.total_mass == pytest.approx(300 + 60 + sum([3, 6, 4, 2, 1.5, 1, 2.5, 5, 3.5, 1.5, 2, 1.2, 0.8]))


def test_unknown_grasp_arm_is_a_config_error():
    s = with_overrides(load_scenario("circle"), **{"target.grasp": {"middle": {"pos": [0, 0, 0], "quat": [1, 0, 0, 0]}}})
    with pytest.raises(ConfigError, match="no arm named 'middle'"):
        build_simulation(s)


def _validated(out):
    """PASS in the run's summary, and PASS again when `mjspace validate` replays its logged states
    on the logged MJCF with the scenario's robot and [target]."""
    s = out.summary
    assert s["ended"] == "completed" and s["verdict"] == "PASS", s["failed"]
    v = validate_run(out.out_dir)
    assert v.verdict == "PASS", v.failed


@pytest.mark.parametrize("mass", [10.0, 50.0, 300.0, 1000.0])
def test_target_mass_reaches_plant_and_model(tmp_path, mass):
    """The circle's first 0.3 s with the target's mass (and inertia, scaled with it) from the scenario:
    MuJoCo's total mass is the description's, and the model-vs-plant momentum and the predicted
    base twist pass at the same budgets as with Table 1's 100 kg."""
    s = with_overrides(load_scenario("circle"), **{"trajectory.duration": 0.3, "target.mass": mass,
                                                   "target.inertia": [0.1 * mass, 0.2 * mass, 0.2 * mass]})
    out = execute(s, tmp_path / "run", mcap=False, rerun=False)
    assert out.sim.plant.total_mass == pytest.approx(454.0 + mass, rel=1e-14)
    assert out.sim.robot.target.mass == mass
    _validated(out)


def test_a_full_target_inertia_and_grasp_frames_reach_the_plant(tmp_path):
    """A non-diagonal inertia and a moved grasp frame: MuJoCo's target and sites are the description's."""
    g = {"pos": [-0.5, 0.45, 0.02], "quat": [0.7071067811865476, 0.0, 0.0, 0.7071067811865476]}
    s = with_overrides(load_scenario("circle"), **{
        "trajectory.duration": 0.2, "target.mass": 80.0, "target.inertia": [[9, 1, 0.5], [1, 18, 0], [0.5, 0, 21]],
        "target.grasp": {"left": g}})
    out = execute(s, tmp_path / "run", mcap=False, rerun=False)
    m, p = out.sim.plant.model, out.sim.plant
    Ri = np.empty(9)
    import mujoco

    mujoco.mju_quat2Mat(Ri, m.body_iquat[p.target_body])
    Ri = Ri.reshape(3, 3)
    np.testing.assert_allclose(Ri @ np.diag(m.body_inertia[p.target_body]) @ Ri.T,
                               [[9, 1, 0.5], [1, 18, 0], [0.5, 0, 21]], atol=1e-12)
    np.testing.assert_allclose(m.site_pos[p.grasp_sites[0]], g["pos"], atol=0)
    _validated(out)


def test_user_mjcf_closed_loop_passes_validation(tmp_path, user_xml):
    """A user's robot (two different arms, 6 and 7 DOF) carries its target 5 cm and 5 deg in 2 s."""
    s = with_overrides(load_scenario("transport"), **{
        "robot.mjcf": str(user_xml), "trajectory.start": list(TARGET_POS), "trajectory.duration": 2.0,
        "trajectory.displacement": [0.0, 0.05, 0.0], "trajectory.rotation": [0.0, 0.0, 0.0873]})
    out = execute(s, tmp_path / "run", mcap=False, rerun=False)
    _validated(out)
    assert out.sim.chain.n == 13
    assert out.summary["tracking"]["position_m"]["max"] < 5e-3


@pytest.mark.parametrize("name", ["three_arm_circle", "single_arm_transport"])
def test_packaged_robots_run_and_pass_validation(run_cached, name):
    _validated(run_cached(name, **{"trajectory.duration": 1.0}))


def test_the_readme_example_follows_the_convention(tmp_path):
    """The minimal MJCF of README 'Bring your own robot' is read, and its arm reaches its grasp."""
    from mjspace.model.ik import grasp_configuration
    from mjspace.model.kinematics import ChainModel

    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    xml = text.split("### Bring your own robot", 1)[1].split("```xml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "my_robot.xml"
    path.write_text(xml)
    r = read_robot(path)
    assert [a.name for a in r.arms] == ["arm"] and r.n_joints == 6
    _, residual = grasp_configuration(ChainModel(r), (2.0, 0.0, 0.1))
    assert residual <= 1e-10


# ------------------------------------------------------------------ the new scenarios at full length
# Tracking budgets: twice the figure measured on this plant (0.5 ms RK4, the MJCF's step) at full
# length (README "Scenarios that show it"): transport 0.084 mm / 0.13 mrad, single_arm_transport
# 0.029 mm / 0.044 mrad.
@pytest.mark.slow
@pytest.mark.parametrize("name, pos_budget, rot_budget", [
    ("transport", 0.17e-3, 0.26e-3),
    ("single_arm_transport", 0.06e-3, 0.09e-3),
])
def test_transports_follow_position_and_attitude(tmp_path, name, pos_budget, rot_budget):
    out = execute(load_scenario(name), tmp_path / name, mcap=False, rerun=False)
    _validated(out)
    tr = out.summary["tracking"]
    assert out.summary["solver"]["relaxed_steps"] == 0
    assert tr["position_m"]["max"] <= pos_budget and tr["orientation_rad"]["max"] <= rot_budget, tr


@pytest.mark.slow
@pytest.mark.parametrize("name, solved_until", [("three_arm_circle", 1.2), ("heavy_target_circle", 0.0)])
def test_circles_relax_only_where_the_reference_needs_more_than_the_rate_limit(tmp_path, name, solved_until):
    """Full length with the feasibility LP on (a diagnostic; the commands are the same): validation
    passes; until the first relaxed step every step is solved and tracks within 0.05 mm (measured:
    three_arm_circle 0.02 mm over its first 1.23 s), and at that step the reference needs more than
    the 0.5 rad/s limit (the LP's smallest feasible rate limit: 0.50006 rad/s for three_arm_circle
    at 1.23 s, 1.16 rad/s for heavy_target_circle from its first step)."""
    s = with_overrides(load_scenario(name), **{"controller.feasibility_lp": True})
    out = execute(s, tmp_path / name, mcap=False, rerun=False)
    _validated(out)
    d = np.load(out.out_dir / "timeseries.npz")
    relaxed = np.flatnonzero(d["relaxed"])
    assert len(relaxed), "the circle is expected to meet the rate limit"
    first = int(relaxed[0])
    assert d["time"][first] >= solved_until
    assert np.all(d["track_err_pos"][:first] <= 0.05e-3)
    assert d["min_max_rate"][first] > s.controller.rate_limit


def _about_z(deg: float) -> list[float]:
    h = np.radians(deg) / 2
    return [float(np.cos(h)), 0.0, 0.0, float(np.sin(h))]


WAYPOINTS = [
    {"t": 0.0, "pos": [2.0, 0.0, 0.0], "quat": _about_z(0.0)},
    {"t": 2.0, "pos": [2.0, 0.05, 0.0], "quat": _about_z(5.0)},
    {"t": 4.0, "pos": [2.05, 0.05, 0.02], "quat": _about_z(10.0)},
]


# Budgets: twice the measured maxima (paper 0.110 mm / 0.160 mrad, three_arm 0.033 mm / 0.064 mrad).
@pytest.mark.parametrize("robot, pos_budget, rot_budget", [("paper", 0.22e-3, 0.32e-3), ("three_arm", 0.07e-3, 0.13e-3)])
def test_waypoints_closed_loop_follows_position_and_attitude(tmp_path, robot, pos_budget, rot_budget):
    """Three waypoints over 4 s (5 cm, then 5 cm and 2 cm more, turning 10 deg about z), QP at 0.5 rad/s."""
    s = with_overrides(load_scenario("transport"), **{
        "trajectory.kind": "waypoints", "trajectory.waypoints": WAYPOINTS, "trajectory.duration": 4.0,
        "robot.name": robot})
    out = execute(s, tmp_path / robot, mcap=False, rerun=False)
    _validated(out)
    tr = out.summary["tracking"]
    assert out.summary["solver"]["relaxed_steps"] == 0
    assert tr["position_m"]["max"] <= pos_budget and tr["orientation_rad"]["max"] <= rot_budget, tr
