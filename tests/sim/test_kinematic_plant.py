"""The kinematic plant (plant.kind = "kinematic"): Eq. 4 base motion, integration order,
the independent pseudoinverse-circle figure, and what `validate` says about it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mjspace.cli import main as cli_main
from mjspace.errors import ConfigError
from mjspace.model.kinematics import ChainModel
from mjspace.model.lie import quat_rate_matrix, quat_to_mat, so3_log
from mjspace.model.momentum import MomentumModel, base_twist_from_joint_rates
from mjspace.robot.description import paper_robot
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.kinematic_plant import KinematicPlant
from mjspace.sim.plant import Plant
from mjspace.sim.runner import execute
from mjspace.sim.validation import NOT_APPLICABLE, checks_passed, validate_trace

ROBOT = paper_robot()
CHAIN = ChainModel(ROBOT)
JUDGE = MomentumModel(CHAIN, include_target=True)
PERIOD = 0.1  # [s] command hold of the integration studies
COMMANDS = np.random.default_rng(1).uniform(-0.5, 0.5, (10, CHAIN.n))  # 10 held commands [rad/s], 1 s


@pytest.fixture(scope="module")
def theta0():
    """The MJCF's grasp keyframe (the minimum-norm grasp at [2.5, 0, 0] m): no IK solve needed."""
    p = Plant(ROBOT)
    return p.model.key_qpos[0][p.joint_qpos].copy()


def _integrate(theta0, h, commands=COMMANDS):
    p = KinematicPlant(ROBOT, timestep=h)
    p.reset(theta0, np.zeros(3))
    for u in commands:
        p.command(u)
        p.step(int(round(PERIOD / h)))
    return p


def test_state_carries_eq4_base_twist_and_zero_momentum(theta0):
    """At every state the base twist is Eq. 4's, evaluated independently in the inertial frame
    (the plant works in the base frame), and both models' momenta vanish to round-off."""
    p = KinematicPlant(ROBOT, timestep=0.01)
    p.reset(theta0, np.zeros(3))
    worst_twist, worst_h, worst_mj = 0.0, 0.0, 0.0
    for u in COMMANDS[:4]:
        p.command(u)
        p.step(10)
        st = p.state()
        kin = CHAIN.fk1(st.base_pos, st.base_R, st.theta)
        mm = JUDGE.matrices(kin)
        pred = base_twist_from_joint_rates(mm, st.thetadot[None])[0]
        scale = np.linalg.norm(mm.H_b[0] @ st.base_twist)
        worst_twist = max(worst_twist, np.linalg.norm(st.base_twist - pred) / np.linalg.norm(pred))
        worst_h = max(worst_h, np.linalg.norm(mm.H_b[0] @ st.base_twist + mm.H_m[0] @ st.thetadot) / scale)
        worst_mj = max(worst_mj, np.linalg.norm(p.momentum()[0]) / scale)
        # the target rides on end effector 0 and its twist is that end effector's, moved to its centre
        assert np.allclose(st.target_pos, kin.target_p[0], atol=1e-14)
    # round-off: measured 6.8e-16 / 5.2e-16 / 5.8e-16 (the last: MuJoCo's own mass model at the same state)
    assert worst_twist < 1e-12
    assert worst_h < 1e-12
    assert worst_mj < 1e-11


# The compiled model pass against the numpy one: the same states to round-off. Measured over the
# 200 random held commands below: 2.2e-16 m (target position), 1.4e-16 m/s, rad/s (twists), theta
# equal bit for bit (integrated from the same commands); 1e-12 leaves 4000x for other machines.
TWIN_TOL = 1e-12


def test_the_compiled_and_numpy_model_passes_give_the_same_states(theta0):
    plants = {m: KinematicPlant(ROBOT, timestep=0.01, model=m) for m in ("numpy", "compiled")}
    rng = np.random.default_rng(3)
    start = theta0 + rng.normal(scale=0.3, size=CHAIN.n)
    u0 = rng.normal(scale=0.3, size=CHAIN.n)
    for p in plants.values():
        p.reset(start, np.zeros(3), thetadot=u0)
    a, b = plants["numpy"], plants["compiled"]
    for u in rng.normal(scale=0.3, size=(200, CHAIN.n)):
        for p in (a, b):
            p.command(u)
            p.step(1)
        sa, sb = a.state(), b.state()
        for f in ("base_pos", "base_quat", "base_twist", "target_pos", "target_quat", "target_twist"):
            np.testing.assert_allclose(getattr(sb, f), getattr(sa, f), rtol=0, atol=TWIN_TOL, err_msg=f)
        np.testing.assert_allclose(b.weld_violation(), a.weld_violation(), rtol=0, atol=TWIN_TOL)
        assert abs(b.error_estimate - a.error_estimate) <= TWIN_TOL
    assert np.linalg.norm(sa.base_pos) > 1e-3  # the base moved: the comparison means something
    with pytest.raises(ValueError, match="valid: 'compiled', 'numpy'"):
        KinematicPlant(ROBOT, model="fast")


def test_a_failed_batched_model_pass_falls_back_to_the_state_bit_for_bit(theta0, monkeypatch):
    """Where base_maps reports a failed factorisation the plant takes each state's K and S_tot from
    the evaluator's state() (the numpy path's at a degenerate state): the same steps here."""
    plants = [KinematicPlant(ROBOT, timestep=0.01, model="compiled") for _ in range(2)]
    monkeypatch.setattr(plants[1].evaluator, "base_maps", lambda theta: None)
    rng = np.random.default_rng(5)
    for p in plants:
        p.reset(theta0, np.zeros(3))
    for u in rng.normal(scale=0.3, size=(20, CHAIN.n)):
        for p in plants:
            p.command(u)
            p.step(1)
    a, b = (p.state() for p in plants)
    assert np.linalg.norm(a.base_pos) > 1e-4
    for f in ("base_pos", "base_quat", "base_twist", "theta", "target_pos", "target_twist"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def test_base_pose_matches_an_independent_eq4_integration(theta0):
    """The plant's base pose after 1 s of held commands against a tight DOP853 integration of
    the quaternion ODE qdot = 1/2 Q(q) w_b and r_b' = v_b, with (v_b, w_b) from Eq. 4 in the
    inertial frame: a different integrator, frame and position update (the plant takes r_b from
    the fixed centre of mass). Budget 1e-9 (above DOP853's own tolerance-limited error)."""
    p = _integrate(theta0, 0.01)
    y = np.concatenate([np.zeros(3), [1.0, 0.0, 0.0, 0.0]])
    th = theta0.copy()
    for u in COMMANDS:

        def f(t, y, th=th, u=u):
            q = y[3:] / np.linalg.norm(y[3:])
            kin = CHAIN.fk1(y[:3], quat_to_mat(q), th + t * u)
            xb = base_twist_from_joint_rates(JUDGE.matrices(kin), u[None])[0]
            return np.concatenate([xb[:3], 0.5 * quat_rate_matrix(q) @ xb[3:]])

        y = solve_ivp(f, (0.0, PERIOD), y, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        th = th + PERIOD * u
    R_ref = quat_to_mat(y[3:] / np.linalg.norm(y[3:]))
    assert np.linalg.norm(so3_log(p.R @ R_ref.T)) < 1e-9
    assert np.linalg.norm(p.r - y[:3]) < 1e-9
    assert np.linalg.norm(so3_log(R_ref)) > 0.01  # the base really turned (0.041 rad)


def test_convergence_order_is_four(theta0):
    """Attitude error against a 0.1/32 s reference (its own error ~5e-15 rad), halving the step
    from 0.1 s: the observed order is 4.00 (Magnus-4; measured 4.00 down to 8 ms / 1e-14 rad
    against a 0.1/512 s reference, where round-off takes over)."""
    ref = _integrate(theta0, PERIOD / 32)
    errs = []
    for k in (1, 2, 4, 8):
        p = _integrate(theta0, PERIOD / k)
        errs.append(np.linalg.norm(so3_log(p.R @ ref.R.T)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.1), (errs, orders)  # measured 4.003, 4.001, 4.005
    assert errs[0] < 1e-8  # measured 4.6e-9 rad after 1 s at one step per 0.1 s


def test_step_doubling_estimate_tracks_the_error(theta0):
    """The per-step estimate (coarse minus half-step result) is the coarse step's error within
    the Richardson factor 15/16 = 0.9375 for order 4: ratio measured 0.9376."""
    h = PERIOD
    ref = _integrate(theta0, h / 32, COMMANDS[:1])
    p = KinematicPlant(ROBOT, timestep=h)
    p.reset(theta0, np.zeros(3))
    p.command(COMMANDS[0])
    p.step(1)
    actual = np.linalg.norm(so3_log(p.R @ ref.R.T))
    assert 0.85 < p.error_estimate / actual < 1.05


def _kin(name, **over):
    return with_overrides(load_scenario(name), **{"plant.kind": "kinematic", **over})


def test_validate_says_not_applicable_and_the_integration_check_can_fail(tmp_path, capsys):
    out = execute(_kin("self_motion", **{"trajectory.duration": 0.2}), tmp_path / "run", mcap=True, rerun=False)
    s = out.summary
    assert s["verdict"] == "PASS" and s["validation"]["passed"]
    assert s["plant"]["kind"] == "kinematic" and s["momentum"]["zero_by_construction"]
    checks = validate_trace(out.result.trace.rows)
    na = [c for c in checks if c.passed is None]
    assert {c.name for c in na} >= {"linear momentum |P| (plant)", "angular momentum |L| about the COM (plant)"}
    assert all(c.verdict == "n/a" for c in na)
    judged = [c for c in checks if c.passed is not None]
    assert [c.name for c in judged] == ["base attitude integration error (step doubling, summed)"]
    rows = dict(out.result.trace.rows)
    rows["integration_error"] = [1e-6] * len(rows["time"])  # an integration far off its budget fails
    assert not checks_passed(validate_trace(rows))
    assert cli_main(["validate", str(tmp_path / "run")]) == 0
    text = capsys.readouterr().out
    assert NOT_APPLICABLE in text and "verdict: PASS" in text
    assert cli_main(["validate", str(tmp_path / "run"), "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["verdict"] == "PASS" and any(c["passed"] is None and c["note"] == NOT_APPLICABLE for c in js["checks"])
    assert cli_main(["inspect", str(tmp_path / "run" / "run.mcap")]) == 0  # the log reads back
    assert "/mjspace/state" in capsys.readouterr().out


def test_mujoco_only_fields_are_refused_for_the_kinematic_plant():
    for key, value in (("plant.integrator", "RK4"), ("plant.servo_time_constant", 0.005)):
        with pytest.raises(ConfigError) as exc:
            _kin("circle", **{key: value})
        assert exc.value.field == key


def test_servo_time_constant_scales_the_gains():
    base = Plant(ROBOT)
    fast = Plant(ROBOT, servo_time_constant=0.005)
    a = base.actuators
    assert np.allclose(fast.model.actuator_gainprm[a, 0], 2.0 * base.model.actuator_gainprm[a, 0], rtol=1e-15)
    assert np.allclose(fast.model.actuator_biasprm[a, 2], 2.0 * base.model.actuator_biasprm[a, 2], rtol=1e-15)


@pytest.mark.slow
def test_pseudoinverse_circle_reproduces_the_independent_figure():
    """Issue 19's independent kinematic integration: time-mean normalised m^s = 0.749 +- 0.01
    (same start, Lambda 5 to 40). Measured here: 0.7454 at the default 10 ms control period,
    0.7488 at 1 ms (the zero-order hold converges to the continuous controller's value)."""
    from mjspace.sim.factory import build_simulation

    res = build_simulation(_kin("circle", **{"controller.method": "pi"})).run()
    assert res.ended == "completed"
    ms = res.trace.array("ms")
    assert abs(np.mean(ms / ms[0]) - 0.749) <= 0.01
