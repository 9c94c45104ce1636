"""Target references: analytic twists against central differences of the poses, rest at the ends,
continuity of the waypoint splines, and the paper's kinds unchanged (identity attitude).

FD budget: central differences at h = 1e-5 s on paths of O(1) m and O(1) rad over seconds have
truncation error ~h^2 |x'''| ~ 1e-10 and round-off ~1e-16 / h ~ 1e-11; measured below 2e-9
(transport, waypoints). Tolerance 1e-7.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjspace.errors import ConfigError
from mjspace.model.lie import quat_to_mat, so3_log
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.scenario.trajectories import make_reference

H = 1e-5  # [s]
FD_TOL = 1e-7


def _fd_twist(ref, t):
    v = (ref.position(t + H) - ref.position(t - H)) / (2 * H)
    w = so3_log(ref.rotation(t + H) @ ref.rotation(t - H).T) / (2 * H)
    return np.concatenate([v, w])


def _transport():
    return make_reference(with_overrides(load_scenario("transport"), **{}).trajectory)


def _waypoints():
    s = with_overrides(load_scenario("circle"), **{
        "trajectory.kind": "waypoints", "trajectory.duration": 9.0,
        "trajectory.waypoints": [
            {"t": 0.0, "pos": [2.0, 0.0, 0.0], "quat": [1, 0, 0, 0]},
            {"t": 3.0, "pos": [2.1, 0.2, 0.05], "quat": [math.cos(0.2), 0, 0, math.sin(0.2)]},
            {"t": 5.0, "pos": [2.2, 0.1, -0.05], "quat": [math.cos(0.3), math.sin(0.3) * 0.6, 0, math.sin(0.3) * 0.8]},
            {"t": 8.0, "pos": [2.0, -0.1, 0.0], "quat": [math.cos(-0.1), 0, math.sin(-0.1), 0]},
        ]})
    return make_reference(s.trajectory), s.trajectory


@pytest.mark.parametrize("which", ["transport", "waypoints"])
def test_twist_is_the_derivative_of_the_pose(which):
    ref = _transport() if which == "transport" else _waypoints()[0]
    worst = 0.0
    for t in np.linspace(0.05, 7.9, 41):
        worst = max(worst, np.abs(ref.twist(t) - _fd_twist(ref, t)).max())
    assert worst <= FD_TOL, worst


def test_transport_moves_and_turns_as_asked_and_rests_at_both_ends():
    sc = load_scenario("transport")
    tr = sc.trajectory
    ref = make_reference(tr)
    np.testing.assert_array_equal(ref.position(0.0), tr.start)
    np.testing.assert_allclose(ref.position(tr.duration) - np.asarray(tr.start), tr.displacement, atol=1e-15)
    np.testing.assert_allclose(so3_log(ref.rotation(tr.duration)), tr.rotation, atol=1e-15)
    # the packaged scenario: 0.3 m along y with 20 deg about z
    np.testing.assert_allclose(tr.displacement, [0, 0.3, 0])
    np.testing.assert_allclose(tr.rotation, [0, 0, math.radians(20)])
    assert np.array_equal(ref.rotation(0.0), np.eye(3))
    for t in (0.0, tr.duration, tr.duration + 1.0):
        assert not np.any(ref.twist(t))
    # zero acceleration at the ends too (quintic): the twist is O(t^2) near them
    assert np.abs(ref.twist(1e-3)).max() < 1e-4 and np.abs(ref.twist(tr.duration - 1e-3)).max() < 1e-4


def test_waypoints_pass_through_their_poses_and_rest_at_the_ends():
    ref, tr = _waypoints()
    for w in tr.waypoints:
        np.testing.assert_allclose(ref.position(w["t"]), w["pos"], atol=1e-14)
        np.testing.assert_allclose(ref.rotation(w["t"]), quat_to_mat(np.asarray(w["quat"])), atol=1e-14)
    assert np.abs(ref.twist(0.0)).max() <= 1e-14 and np.abs(ref.twist(8.0)).max() <= 1e-14
    np.testing.assert_allclose(ref.position(8.7), tr.waypoints[-1]["pos"], atol=1e-14)  # holds after the last
    assert not np.any(ref.twist(8.7))


def test_waypoints_are_c2():
    """The twist's derivative (by differences) has no jump at the interior waypoints."""
    ref, tr = _waypoints()
    for tk in (3.0, 5.0):
        acc = lambda t: (ref.twist(t + H) - ref.twist(t - H)) / (2 * H)  # noqa: E731
        assert np.abs(acc(tk - 1e-4) - acc(tk + 1e-4)).max() < 1e-3, tk


def test_paper_kinds_keep_the_identity_attitude():
    for name in ("circle", "sine", "self_motion"):
        ref = make_reference(load_scenario(name).trajectory)
        t = np.linspace(0, 10, 7)
        assert np.array_equal(ref.rotation(t), np.broadcast_to(np.eye(3), (7, 3, 3)))
        assert not np.any(ref.angular_velocity(t))
        assert np.array_equal(ref.quat_at(0.0), [1.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("waypoints, needle", [
    ([{"t": 0.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}], "at least 2"),
    ([{"t": 1.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}, {"t": 2.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}],
     "the first at t = 0"),
    ([{"t": 0.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}, {"t": 20.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}],
     "after the end"),
    ([{"t": 0.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}, {"t": 2.0, "pos": [2, 0, 0], "quat": [0, 1, 0, 0]}],
     "180 deg"),
    ([{"t": 0.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}, {"t": 2.0, "pos": [2, 0], "quat": [1, 0, 0, 0]}],
     "3 numbers"),
    ([{"t": 0.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}, {"t": 2.0, "pos": [2, 0, 0], "quat": [1, 1, 0, 0]}],
     "unit quaternion"),
    ([{"t": 0.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}, {"t": 2.0, "pos": [2, 0, 11], "quat": [1, 0, 0, 0]}],
     "11.0 is out of range"),
    ([{"t": 0.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}, {"t": 4000.0, "pos": [2, 0, 0], "quat": [1, 0, 0, 0]}],
     "4000.0 is out of range"),
])
def test_bad_waypoints_are_config_errors(waypoints, needle):
    with pytest.raises(ConfigError, match=needle):
        with_overrides(load_scenario("circle"), **{"trajectory.kind": "waypoints", "trajectory.waypoints": waypoints})


def test_transport_turns_from_a_tilted_attitude():
    """trajectory.attitude is where transport starts from: R(t) = exp(s [rotation]x) exp([attitude]x),
    the twist unchanged (the turn is applied in the scenario's frame) and still the pose's derivative."""
    from mjspace.model.lie import so3_exp

    a = [0.1, -0.15, 0.2]  # [rad]
    tr = with_overrides(load_scenario("transport"), **{"trajectory.attitude": a}).trajectory
    ref, level = make_reference(tr), _transport()
    np.testing.assert_allclose(ref.rotation(0.0), so3_exp(np.array(a)), atol=1e-15)
    np.testing.assert_allclose(ref.rotation(tr.duration), so3_exp(np.array(tr.rotation)) @ so3_exp(np.array(a)),
                               atol=1e-15)
    t = np.linspace(0.05, 7.9, 41)
    np.testing.assert_array_equal(ref.twist(t), level.twist(t))
    assert max(np.abs(ref.twist(x) - _fd_twist(ref, x)).max() for x in t) <= FD_TOL
    np.testing.assert_allclose(quat_to_mat(ref.quat_at(t)), ref.rotation(t), atol=1e-15)


def test_waypoints_with_an_attitude_is_a_config_error():
    _, tr = _waypoints()
    with pytest.raises(ConfigError, match="trajectory.attitude"):
        with_overrides(load_scenario("circle"), **{"trajectory.kind": "waypoints", "trajectory.duration": 9.0,
                                                   "trajectory.waypoints": list(tr.waypoints),
                                                   "trajectory.attitude": [0.0, 0.0, 0.1]})


@pytest.mark.parametrize("field, value, needle", [
    ("target.inertia", [2e8, 2e8, 2e8], "out of range"),
    ("target.grasp", {"left": {"pos": [0, 0, -12], "quat": [1, 0, 0, 0]}}, "-12.0 is out of range"),
    ("trajectory.rotation", [0, 0, 7], "out of range"),
])
def test_numbers_inside_the_new_fields_are_bounded(field, value, needle):
    with pytest.raises(ConfigError, match=needle):
        with_overrides(load_scenario("circle"), **{field: value})


@pytest.mark.parametrize("kind", ["circle", "sine", "hold", "transport", "waypoints"])
def test_the_loops_reads_of_one_instant(kind):
    """The loop asks one instant at a time (a scalar t): the twist is [velocity; angular_velocity] of
    that instant bit for bit (scalar and batched), the quaternion from the attitude already computed
    (quat_of) is quat_at's to the bit (-0.0 included), and each attitude is the caller's own array."""
    if kind == "waypoints":
        ref = _waypoints()[0]
    elif kind == "transport":
        ref = _transport()
    else:
        sc = load_scenario("sine" if kind == "sine" else "circle")
        ref = make_reference(with_overrides(sc, **({"trajectory.kind": "hold"} if kind == "hold" else {})).trajectory)
    ts = np.linspace(0.0, 7.9, 17)
    if kind != "waypoints":  # (the waypoints' angular velocity takes one instant at a time)
        W = np.concatenate([ref.velocity(ts), ref.angular_velocity(ts)], axis=-1)
        np.testing.assert_array_equal(ref.twist(ts), W)
    assert ref.quat_of(ref.rotation(ts), ts.shape).tobytes() == ref.quat_at(ts).tobytes()
    for t in ts.tolist():
        R, w = ref.rotation(t), ref.twist(t)
        assert R.shape == (3, 3) and w.shape == (6,)
        assert w.tobytes() == np.concatenate([ref.velocity(t), ref.angular_velocity(t)]).tobytes()
        assert ref.quat_of(R).tobytes() == ref.quat_at(t).tobytes()
        np.testing.assert_allclose(quat_to_mat(ref.quat_of(R)), R, atol=1e-15)
    R[0, 0] = 7.0  # not the reference's own attitude
    assert ref.rotation(0.0)[0, 0] != 7.0 and ref.rotation(ts[-1])[0, 0] != 7.0
