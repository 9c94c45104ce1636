"""Any number of obstacles (the scenario's [[obstacle]] list): parsing, names and bad input (exit 2);
several free bodies in the plant, the robot's momentum still its own; the second obstacle's drift in
the distance rows against finite differences; the rows built at once for all pairs equal to the
per-pair construction bit for bit; the obstacles in the Rerun and MCAP scenes read back; and the
packaged circle_obstacles closed loop (slow)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from controller_states import (
    TUMBLING_BOX,
    assert_default_solver_solved_every_step,
    assert_obstacles_leave_the_robot_alone,
)

from mjspace.cli import main
from mjspace.control import TaskModel
from mjspace.control.clearance import CLEARANCE_RANGE, Clearance, Obstacle, obstacles_of
from mjspace.errors import ConfigError
from mjspace.model.lie import mat_to_quat, so3_exp
from mjspace.robot.description import paper_robot
from mjspace.scenario.settings import ControllerSettings, obstacle_list
from mjspace.scenario.toml_io import load_scenario, scenario_to_toml, with_overrides
from mjspace.sim.plant import DEFAULT_MODEL, Plant

LIST = """
name = "three"
[[obstacle]]
name = "panel"
kind = "box"
size = [0.1, 0.2, 0.3]
position = [1.0, 0.0, 1.0]
[[obstacle]]
kind = "sphere"
size = [0.1]
position = [1.5, 1.0, 0.0]
floating = true
velocity = [0.0, 0.0, -0.1]
[[obstacle]]
name = "rod"
kind = "capsule"
size = [0.05, 0.4]
position = [1.5, -1.0, 0.0]
"""
# Two floating obstacles near the left arm (a tumbling box, a drifting sphere) and a static capsule
A = dataclasses.replace(TUMBLING_BOX, name="a")
B = Obstacle(
    "sphere",
    (0.15,),
    (1.3, 1.3, -0.2),
    floating=True,
    velocity=(-0.03, 0.04, 0.08),
    angular_velocity=(0.0, 0.5, -0.2),
    mass=2.0,
    name="b",
)
ROD = Obstacle("capsule", (0.05, 0.3), (1.6, -0.9, 0.2), name="rod")
# Central differences along the obstacles' own motion (robot held): max |fd - drift| [m/s] over the 7
# pairs of a / 4 of b within range, measured at h = 1e-4: 1.5e-10 / 3.4e-11, 1e-5: 2.0e-11 / 5.0e-12,
# 1e-6: 1.5e-10 / 9.5e-11 (the drifts themselves up to 0.17 / 0.056 m/s)
FD_STEP, FD_ATOL = 1e-5, 1e-9
PIECES = ("closed_chain", "manipulability", "rate_limit", "regularisation")


def test_the_list_loads_with_names_and_round_trips(tmp_path):
    f = tmp_path / "three.toml"
    f.write_text(LIST)
    sc = load_scenario(f)
    obs = obstacles_of(sc.obstacle)
    assert [ob.name for ob in obs] == ["panel", "obstacle1", "rod"]  # unnamed: its place in the list
    assert [ob.size for ob in obs] == [(0.1, 0.2, 0.3), (0.1,), (0.05, 0.4)]
    assert [ob.floating for ob in obs] == [False, True, False] and obs[1].velocity == (0.0, 0.0, -0.1)
    assert sc.obstacle[1].size == (0.1, 0.0, 0.0)  # stored padded to 3, as the single table writes it
    g = tmp_path / "again.toml"
    g.write_text(scenario_to_toml(sc))
    assert "[[obstacle]]" in g.read_text() and load_scenario(g) == sc
    over = with_overrides(sc, **{"obstacle[2].size": [0.06, 0.5]})
    assert obstacles_of(over.obstacle)[2].size == (0.06, 0.5)
    # the single [obstacle] table: one obstacle named "obstacle0"; kind "none": none
    one = load_scenario("circle_drifting_obstacle")
    assert [ob.name for ob in obstacles_of(one.obstacle)] == ["obstacle0"]
    assert obstacle_list(load_scenario("circle").obstacle) == ()


@pytest.mark.parametrize(
    "text, needle",
    [
        ('[[obstacle]]\nkind = "cube"', "obstacle[0].kind: unknown value 'cube'"),
        ("[[obstacle]]\nsize = [0.1]", "obstacle[0].kind: missing"),
        ('[[obstacle]]\nkind = "none"', "obstacle[0].kind"),
        (
            '[[obstacle]]\nkind = "sphere"\n[[obstacle]]\nkind = "box"\nsize = [0.1, 0.2]',
            "obstacle[1].size: a box takes 3",
        ),
        ('[[obstacle]]\nkind = "capsule"\nsize = [0.0, 0.2]', "must be > 0"),
        (
            '[[obstacle]]\nkind = "sphere"\nvelocity = [0.1, 0.0, 0.0]',
            "obstacle[0].velocity: a static obstacle cannot move",
        ),
        (
            '[[obstacle]]\nkind = "sphere"\nname = "x"\n[[obstacle]]\nkind = "box"\nname = "x"',
            "obstacle[1].name: 'x' is also",
        ),
        ('[[obstacle]]\nkind = "sphere"\n[[obstacle]]\nkind = "box"\nname = "obstacle0"', "obstacle[1].name"),
        ('[[obstacle]]\nkind = "sphere"\nname = "Big Rock"', "obstacle[0].name: 'Big Rock' is not a name"),
        ('[[obstacle]]\nkind = "sphere"\nfloating = true\n[plant]\nkind = "kinematic"', "obstacle[0].floating"),
        ('[[obstacle]]\nkind = "sphere"\nname = "target"', "obstacle[0].name: 'target' already names"),
        ('[obstacle]\nkind = "sphere"\nsize = [0.1, 0.2]', "obstacle.size: a sphere takes 1"),
    ],
)
def test_bad_obstacles_exit_2_naming_the_field(tmp_path, capsys, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text('name = "bad"\n[trajectory]\nkind = "hold"\nduration = 0.1\n' + text + "\n")
    assert main(["run", str(f), "--out", str(tmp_path / "run"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and "valid" in err and "Traceback" not in err, err


def test_bad_override_of_a_list_exits_2(tmp_path, capsys):
    f = tmp_path / "three.toml"
    f.write_text(LIST)
    assert main(["run", str(f), "--set", "obstacle.mass=3", "--out", str(tmp_path / "run")]) == 2
    assert "obstacle[i].mass" in capsys.readouterr().err


def test_plant_with_several_obstacles_judges_the_robot_alone(theta0):
    """Two free bodies and a static geom after the robot: the robot's state and momentum are those
    without them to round-off, each body drifts at its own initial velocity (no contact, no gravity)."""
    robot = paper_robot()
    plain, many = Plant(robot), Plant(robot, obstacles=(A, ROD, B))
    assert many.model.nq == plain.model.nq + 14 and many.model.ngeom == plain.model.ngeom + 3
    assert_obstacles_leave_the_robot_alone(plain, many, theta0)
    qpos, twist = many.obstacle_state()
    t = many.data.time
    for k, ob in enumerate((A, B)):
        np.testing.assert_allclose(qpos[k, :3], np.array(ob.pos) + t * np.array(ob.velocity), atol=1e-12)
        np.testing.assert_allclose(twist[k, :3], ob.velocity, atol=1e-12)
    mujoco.mj_subtreeVel(many.model, many.data)  # the world's total: the robot's plus each body's m v
    world_P = many.model.body_subtreemass[0] * many.data.subtree_linvel[0]
    want = A.mass * np.array(A.velocity) + B.mass * np.array(B.velocity)
    np.testing.assert_allclose(world_P - many.momentum()[0][:3], want, atol=1e-12)


def test_an_obstacle_named_after_a_robot_body_is_refused():
    with pytest.raises(ConfigError, match=r"obstacle\[1\]\.name"):
        Plant(
            paper_robot(), obstacles=(A, Obstacle("sphere", (0.1,), (1.0, 1.0, 1.0), name="base", field="obstacle[1]"))
        )


def _geometry(chain, theta0, obstacles):
    task = TaskModel(chain, ControllerSettings())
    c = Clearance(chain, DEFAULT_MODEL, obstacles)
    st = task.eval.state(np.zeros(3), np.eye(3), theta0)
    c.set_state(st, theta0)
    c.choose_pairs()
    return task, c, st


def test_second_obstacle_drift_rows_against_finite_differences(chain, theta0):
    """With the robot held, dd/dt of every pair with either floating obstacle is its row's drift term."""
    _task, c, st = _geometry(chain, theta0, (A, ROD, B))
    R0 = [so3_exp(np.array([0.3, -0.2, 0.5])), so3_exp(np.array([-0.1, 0.4, 0.2]))]
    q0 = [np.array(ob.pos) for ob in (A, B)]
    tw = np.array([[*ob.velocity, *ob.angular_velocity] for ob in (A, B)])

    def dist(h):  # both moved for h seconds at their (constant) twists
        qpos = [np.r_[q + h * w[:3], mat_to_quat(so3_exp(h * w[3:]) @ R)] for q, w, R in zip(q0, tw, R0)]
        c.set_obstacles(np.array(qpos), tw)
        c.set_state(st, theta0)
        return c.distances(CLEARANCE_RANGE)

    fd = (dist(FD_STEP) - dist(-FD_STEP)) / (2 * FD_STEP)
    dist(0.0)
    d, _, drift, _ = c.rows(st, CLEARANCE_RANGE)
    near = d < CLEARANCE_RANGE
    for name in ("a", "b"):
        mine = np.array([name in p.name.split(" - ") for p in c.pairs]) & near
        assert mine.sum() >= 3 and np.abs(drift[mine]).max() > 1e-2, (name, mine.sum())
        assert np.abs(fd - drift)[mine].max() <= FD_ATOL, (name, np.abs(fd - drift)[mine].max())
    still = np.array([not {"a", "b"} & set(p.name.split(" - ")) for p in c.pairs])
    assert np.all(drift[still] == 0.0)  # the robot's pairs and the static rod's: no drift


def _rows_per_pair(c, st, distmax):
    """The rows as clearance.py built them before they were batched: one pair at a time."""
    P, n = len(c.pairs), c.chain.n
    d, A_, w, u = np.full(P, distmax), np.zeros((P, n)), np.zeros((P, 6)), np.zeros(P)
    m = c.m
    for i in np.flatnonzero(c.within(distmax)):
        pr = c.pairs[i]
        di, ft = c.distance(pr.g1, pr.g2, distmax)
        d[i], w[i] = di, ft
        if di >= distmax:
            continue
        nrm = ft[3:] - ft[:3]
        ln = np.linalg.norm(nrm)
        nrm = nrm / ln if di >= 0 else -nrm / ln
        b1, b2 = int(m.geom_bodyid[pr.g1]), int(m.geom_bodyid[pr.g2])
        A_[i] = nrm @ (c.point_jacobian(st, b2, ft[3:]) - c.point_jacobian(st, b1, ft[:3]))
        u[i] = nrm @ (_drift(c, b2, ft[3:]) - _drift(c, b1, ft[:3]))
    return d, A_, u, w


def _drift(c, body, p):
    if body not in c._obs_body:
        return np.zeros(3)
    k = c._obs_body.index(body)
    return c._obs_twist[k, :3] + np.cross(c._obs_twist[k, 3:], p - c.d.xpos[body])


def _per_body_jacobian(c, st, body):
    """The point Jacobian's body part as it was built per call (before the table of rows)."""
    n, k = c.chain.n, c._body_of.get(body)
    if k is None:
        return np.zeros((6, n))
    Js = -st.K
    if k >= 0:
        Js = Js + np.where(c._moved_by(k)[None, :], st.Xi.T, 0.0)
    return Js


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def test_batched_rows_equal_the_per_pair_rows_bit_for_bit(chain, theta0):
    """Perturbed states (some pairs penetrating), two drifting obstacles: d, rows, drifts and witness
    points identical to the per-pair construction; the twist table identical to the per-body one."""
    task, c, _ = _geometry(chain, theta0, (A, ROD, B))
    rng = np.random.default_rng(7)
    near = 0
    for _ in range(8):
        R = so3_exp(rng.normal(size=3) * 0.3)
        th = theta0 + rng.normal(size=theta0.size) * 0.2
        st = task.eval.state(rng.normal(size=3) * 0.1, R, th)
        c.set_state(st, th)
        got, want = c.rows(st, 0.3), _rows_per_pair(c, st, 0.3)
        for x, y in zip(got, want):
            assert np.array_equal(x, y)
        near += int((got[0] < 0.3).sum())
        T = c._twist_jacobians(st)
        p = rng.normal(size=3)
        for body in range(c.m.nbody):
            Js = _per_body_jacobian(c, st, body)
            assert np.array_equal(T[c._row[body]], Js)
            assert np.array_equal(c.point_jacobian(st, body, p), Js[:3] - _skew(p) @ Js[3:])
    assert near > 100, near  # measured 174 pair-states with a row


def test_one_quaternion_call_equals_two():
    R = [so3_exp(np.array(v)) for v in ([0.3, -2.0, 1.0], [3.1, 0.0, 0.05])]
    assert np.array_equal(mat_to_quat(np.stack(R)), np.array([mat_to_quat(r) for r in R]))


def test_obstacles_in_the_rerun_and_mcap_scenes(tmp_path):
    """A short circle_obstacles run: the static box is a world geom of the scene, the sphere a body of
    its own with a frame in /tf; Rerun's reader and the mcap reader find them; validate rebuilds
    the same plant (PASS)."""
    import mcap_protobuf.decoder
    from mcap.reader import make_reader
    from rerun.chunk import RrdReader

    out = tmp_path / "run"
    assert main(["run", "circle_obstacles", "--duration", "0.2", "--out", str(out), "--quiet"]) == 0
    store = RrdReader(out / "run.rrd").stream().collect()
    boxes, spheres = {}, set()
    for ch in store.stream():
        names = ch.to_record_batch().schema.names
        if "Boxes3D:half_sizes" in names and "/world/robot/world/" in ch.entity_path:
            boxes[ch.entity_path] = ch.to_record_batch().column("Boxes3D:half_sizes").to_pylist()
        if "/world/robot/debris/" in ch.entity_path:
            spheres.add(ch.entity_path)
    assert [np.round(b[0][0], 6).tolist() for b in boxes.values()] == [[0.12, 0.12, 0.12]], boxes
    assert spheres, "no Rerun entity under the sphere's body"
    with open(out / "run.mcap", "rb") as f:
        r = make_reader(f, decoder_factories=[mcap_protobuf.decoder.DecoderFactory()])
        scene = next(dec for _s, _c, _m, dec in r.iter_decoded_messages(topics=["/scene"]))
        tf = next(dec for _s, _c, _m, dec in r.iter_decoded_messages(topics=["/tf"]))
    ents = {e.id: e for e in scene.entities}
    assert [(c.size.x, c.size.y, c.size.z) for c in ents["world"].cubes] == [(0.24, 0.24, 0.24)]
    assert len(ents["debris"].spheres) == 1 and ents["debris"].frame_id == "debris"
    assert ("world", "debris") in {(t.parent_frame_id, t.child_frame_id) for t in tf.transforms}
    assert main(["validate", str(out)]) == 0


@pytest.mark.slow
def test_closed_loop_makes_room_for_both_obstacles(run_cached):
    """circle_obstacles PASSes with OSQP solving every step; every pair with an obstacle stays >= the
    0.02 m margin, and so does every other pair (measured: panel 20.31 mm, debris 20.55 mm, all pairs
    20.016 mm, base[0] - right/link4; 19.985 mm before the rows took in their measured shortfall);
    without the piece a link passes into each (measured: panel 98 mm by right/link2, debris 95 mm by
    left/link2)."""
    out = run_cached("circle_obstacles")
    s = out.summary
    assert s["verdict"] == "PASS", s["failed"]
    assert_default_solver_solved_every_step(s)
    pairs = s["clearance"]["pairs_min_m"]
    for name in ("panel", "debris"):
        mine = {k: v for k, v in pairs.items() if name in k.split(" - ")}
        assert mine and min(mine.values()) >= 0.02, mine
    assert s["clearance"]["min_m"] >= 0.02, s["clearance"]
    without = run_cached("circle_obstacles", **{"controller.pieces": PIECES})
    c, floating = without.sim.task.clearance, without.sim.plant.obstacles
    q = without.result.trace.array("qpos")
    closest = dict.fromkeys(("panel", "debris"), np.inf)
    index = {n: [i for i, p in enumerate(c.pairs) if n in p.name.split(" - ")] for n in closest}
    for k in range(len(q)):
        c.set_qpos(q[k])  # its own logged state: the sphere where it drifted (untouched by the robot)
        d = c.distances(CLEARANCE_RANGE)
        closest = {n: min(v, d[index[n]].min()) for n, v in closest.items()}
    assert floating and all(v < -0.05 for v in closest.values()), closest


def test_bench_collision_keys():
    """`mjspace bench`'s collision keys on a short run: the pair counts as the geometry model has
    them (timings only present and positive: speed goals live in the bench, not in tests)."""
    from mjspace.bench.collision import collision_costs, collision_keys

    r = collision_keys(collision_costs(0.1, 1))
    assert r["collision_pairs"] == 125  # the paper robot's checked pairs (test_collision_avoidance)
    assert 0 < r["collision_pairs_within_rows_median"] <= r["collision_pairs_within_figures_median"] <= 125
    times = [v for k, v in r.items() if k.endswith("_us")]
    assert len(times) == 4 and min(times) > 0
