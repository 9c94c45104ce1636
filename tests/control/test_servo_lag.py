"""The controller's servo model (mjspace.control.pieces.servo_lag) against the real MuJoCo plant.

The paper plant (its own MJCF: free base, target welded to both end effectors, a command filter
and a rate servo per joint) is driven by piecewise-constant commands the welds allow; after each
period the model's prediction from the state before (the joint rates one period on, the heading
theta + L and its drift) is compared with what MuJoCo did, and so is the coast (the angle the joints
still turn once the command drops to zero). The per-joint model it replaced (each joint alone,
L = t_s thetadot + t_f a) is computed beside it, to show what the coupling changes.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import scipy.linalg

from mjspace.control import TaskModel
from mjspace.control.pieces.servo_lag import ClosedChainInertia, ServoLag
from mjspace.model.momentum import MomentumModel
from mjspace.scenario import load_scenario, with_overrides
from mjspace.scenario.settings import ControllerSettings
from mjspace.sim.factory import build_simulation
from mjspace.sim.mjcf import PlantSettings
from mjspace.sim.plant import Plant

T = 0.01  # [s] control period
TS = PlantSettings().servo_time_constant  # [s] every joint's servo alone (the per-joint model)
# The paper plant (RK4 at 0.5 ms, 10 steps per filter time constant): its act against the model
# over 40 periods of commands within 0.02 rad/s, measured 4.7e-9 rad/s (2.3e-7 of the commands).
PLANT_RTOL = 1e-6
PERIODS = 40
# Measured on the drive below (40 periods, commands up to 0.4 rad/s the welds allow, seeded): the joint
# rates one period on err by at most 1.3e-3 rad/s (the per-joint model: 0.16 rad/s); the heading
# theta + L moves by c T + drift T to 8.4e-6 rad (without the drift 1.6e-5; the per-joint model's by
# 2.5e-3); after the command drops to zero the joints stop 3.5e-6 rad from theta + L (a coast of
# 4.2e-3 rad). The rest is the velocity products within a period (held out of the linear model) and
# the welds' compliance.
RATES_ATOL, HEADING_ATOL, STOP_ATOL = 3e-3, 1.7e-5, 1e-5  # [rad/s], [rad], [rad]
# At rest (no velocity products) the model's joint accelerations against MuJoCo's, at the grasp with
# filter outputs up to 0.5 rad/s: measured 2.7e-3 of the largest (the welds' softness, solref 1 ms);
# the per-joint a / t_s misses by 0.94 of it.
ACCEL_RTOL = 1e-2


@pytest.fixture(scope="module")
def plant_model(chain, theta0):
    """The paper plant at the grasp, the controller's analytical model and its servo model."""
    plant = Plant(chain.robot)
    task = TaskModel(chain, ControllerSettings())
    m = plant.model
    inertia = ClosedChainInertia(chain, m.dof_armature[plant.joint_dof], task.eval)
    servo = ServoLag(T, m.actuator_dynprm[plant.actuators, 0], m.actuator_gainprm[plant.actuators, 0], inertia)
    return plant, task, servo


def _reset(plant, theta0):
    plant.reset(theta0, np.array([2.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))


def _state(plant, task):
    s = plant.state()
    return s, task.eval.state(s.base_pos, s.base_R, s.theta)


def test_inertia_is_the_reference_models(chain, plant_model):
    """H from the state's composite inertias is momentum.MomentumModel.joint_inertia_free_base (the
    batched reference, target on arm 0) plus the armature, at random joint angles."""
    plant, task, servo = plant_model
    ref = MomentumModel(chain, include_target=True)
    rng = np.random.default_rng(1)
    for _ in range(3):
        theta = rng.uniform(-2, 2, chain.n)
        st = task.eval.state(np.zeros(3), np.eye(3), theta)
        H, C = servo.chain.of(st, theta)
        want = ref.joint_inertia_free_base(chain.fk1(np.zeros(3), np.eye(3), theta))[0]
        want[np.diag_indices(chain.n)] += plant.model.dof_armature[plant.joint_dof] - ref.armature
        assert np.allclose(H, want, rtol=1e-11, atol=1e-9 * np.abs(want).max())
        assert C.shape == (6 * (chain.n_arms - 1), chain.n)


def test_batched_inertia_is_each_states_own_bit_for_bit(chain, theta0, plant_model):
    """ClosedChainInertia.at (the compiled evaluator's one pass over many joint vectors, the servo
    model's differences) gives each vector's (H, C) to the last bit as of() of its own state; and the
    drift it feeds equals, to the last bit, the drift of the per-state path it replaced."""
    plant, task, servo = plant_model
    assert servo.chain._maps is not None  # the compiled evaluator's pass, not the fallback
    rng = np.random.default_rng(4)
    base_p, base_R = rng.normal(size=3), np.linalg.qr(rng.normal(size=(3, 3)))[0]
    base_R *= np.linalg.det(base_R)  # a rotation
    st = task.eval.state(base_p, base_R, theta0)
    thetas = theta0 + rng.normal(size=(5, chain.n)) * 0.3
    for (H, C), th in zip(servo.chain.at(st, thetas), thetas):
        H_own, C_own = servo.chain.of(task.eval.state(base_p, base_R, th), th)
        assert np.array_equal(H, H_own) and np.array_equal(C, C_own)
    servo.reset()
    servo.measure(rng.uniform(-0.3, 0.3, chain.n))
    servo.commanded(rng.uniform(-0.3, 0.3, chain.n))
    servo.measure(rng.uniform(-0.3, 0.3, chain.n))
    batched = servo.drift(st, theta0).copy()
    maps, servo.chain._maps = servo.chain._maps, None  # the per-state path
    try:
        servo.measure(servo.rates)
        assert np.array_equal(servo.drift(st, theta0), batched)
    finally:
        servo.chain._maps = maps
    assert np.abs(batched).max() > 0


def test_a_reevaluating_inertia_evaluates_each_state_once(chain, theta0, plant_model):
    """Where the controller's model leaves the target out, the servo model re-evaluates states on its
    own evaluator (numpy, with the target): at() gives each vector's (H, C) as of() of that state,
    evaluating each vector once, not once for at() and again in of()."""
    from mjspace.model.evaluator import ChainEvaluator

    plant, task, _ = plant_model
    ev = ChainEvaluator(chain, MomentumModel(chain, include_target=True), np.full(chain.n, 0.5))
    calls = []
    state = ev.state
    ev.state = lambda *a: calls.append(1) or state(*a)  # the real evaluator, its calls counted
    own = ClosedChainInertia(chain, plant.model.dof_armature[plant.joint_dof], ev, reevaluate=True)
    st = task.eval.state(np.array([0.1, -0.2, 0.3]), np.eye(3), theta0)
    thetas = theta0 + np.random.default_rng(6).normal(size=(4, chain.n)) * 0.3
    got = own.at(st, thetas)
    assert len(calls) == len(thetas)
    for (H, C), th in zip(got, thetas):
        s = state(st.base_p, st.base_R, th)  # (not counted)
        H_ref, C_ref = own._of(s.Xi[None], s.H[None], s.K[None])
        assert np.array_equal(H, H_ref[0]) and np.array_equal(C, C_ref[0])


def test_accelerations_are_mujocos(chain, theta0, plant_model):
    """At rest with the filters at a: MuJoCo's joint accelerations equal the welded chain's
    W K a, W = N (N^T H N)^-1 N^T (N: the welds' null space), not the per-joint a / t_s."""
    plant, task, servo = plant_model
    _reset(plant, theta0)
    m, d = plant.model, plant.data
    a = np.random.default_rng(2).uniform(-0.5, 0.5, chain.n)
    d.act[m.actuator_actadr[plant.actuators]] = a
    mujoco.mj_forward(m, d)
    _, st = _state(plant, task)
    H, C = servo.chain.of(st, theta0)
    N = scipy.linalg.null_space(C)
    model = N @ np.linalg.solve(N.T @ H @ N, N.T @ (servo.gains * a))
    plant_acc = d.qacc[plant.joint_dof]
    assert np.abs(model - plant_acc).max() < ACCEL_RTOL * np.abs(plant_acc).max()
    assert np.abs(a / TS - plant_acc).max() > 0.5 * np.abs(plant_acc).max()  # the joints alone: far off


def test_predictions_against_the_plant(chain, theta0, plant_model):
    """Driven by commands the welds allow: the one-period joint rates, the heading's move and the stop
    once the command drops to zero, each within its measured budget; the per-joint model misses by
    far more."""
    plant, task, servo = plant_model
    _reset(plant, theta0)
    servo.reset()
    rng = np.random.default_rng(3)
    worst = dict(rates=0.0, heading=0.0, no_drift=0.0, per_joint_rates=0.0, per_joint_heading=0.0)
    decay = np.exp(-T / servo.command_filter)
    for k in range(PERIODS):
        s, st = _state(plant, task)
        servo.measure(s.thetadot)
        _, C = servo.chain.of(st, s.theta)
        N = scipy.linalg.null_space(C)
        c = N @ (N.T @ rng.uniform(-0.4, 0.4, chain.n))  # a command the welds allow
        pred = servo.rates_after(st, s.theta, c)
        y0, drift = s.theta + servo.coast(st, s.theta), servo.drift(st, s.theta)
        a0 = servo.filtered.copy()
        y0_pj = s.theta + TS * s.thetadot + servo.command_filter * a0  # the per-joint model's heading
        pj = _per_joint_rates(s.thetadot, a0, c, servo.command_filter)
        plant.command(c)
        servo.commanded(c)
        plant.step(int(round(T / plant.timestep)))
        s1, st1 = _state(plant, task)
        servo.measure(s1.thetadot)
        y1 = s1.theta + servo.coast(st1, s1.theta)
        y1_pj = s1.theta + TS * s1.thetadot + servo.command_filter * (c + (a0 - c) * decay)
        if k >= 2:  # after the start's settled filters
            worst["rates"] = max(worst["rates"], np.abs(pred - s1.thetadot).max())
            worst["per_joint_rates"] = max(worst["per_joint_rates"], np.abs(pj - s1.thetadot).max())
            worst["heading"] = max(worst["heading"], np.abs(y1 - y0 - (c + drift) * T).max())
            worst["no_drift"] = max(worst["no_drift"], np.abs(y1 - y0 - c * T).max())
            worst["per_joint_heading"] = max(worst["per_joint_heading"], np.abs(y1_pj - y0_pj - c * T).max())
    assert worst["rates"] < RATES_ATOL and worst["heading"] < HEADING_ATOL, worst
    assert worst["per_joint_rates"] > 5 * worst["rates"] and worst["per_joint_heading"] > 5 * worst["heading"], worst
    assert worst["no_drift"] > 1.3 * worst["heading"], worst  # the drift is worth having
    s, st = _state(plant, task)
    servo.measure(s.thetadot)
    heading = s.theta + servo.coast(st, s.theta)
    assert np.abs(heading - s.theta).max() > 100 * STOP_ATOL  # the coast is far from negligible
    for _ in range(50):  # command zero for 0.5 s (the slowest of the chain's modes: 35 ms)
        plant.command(np.zeros(chain.n))
        plant.step(int(round(T / plant.timestep)))
    assert np.abs(plant.state().theta - heading).max() < STOP_ATOL


def _per_joint_rates(q, a, c, tf):
    """Each joint alone (thetadot' = (a - thetadot) / t_s, a' = (c - a) / t_f) one period on."""
    out = np.empty_like(q)
    for j in range(q.size):
        F = np.array([[-1 / tf[j], 0.0, 1 / tf[j]], [1 / TS, -1 / TS, 0.0], [0.0, 0.0, 0.0]])
        out[j] = (scipy.linalg.expm(F * T) @ np.array([a[j], q[j], c[j]]))[1]
    return out


def test_path_tends_to_the_heading(chain, theta0, plant_model):
    """The predicted path (command held one period, then zero) ends at the coast and the heading's move:
    free_j -> L, response_j -> P_K T (P_K = I on the commands the welds allow); and its first period
    is under way (its response to the command smaller than at the end)."""
    plant, task, servo = plant_model
    _reset(plant, theta0)
    servo.reset()
    s, st = _state(plant, task)
    _, C = servo.chain.of(st, s.theta)
    N = scipy.linalg.null_space(C)
    servo.measure(np.zeros(chain.n))
    servo.commanded(np.random.default_rng(4).uniform(-0.3, 0.3, chain.n))  # filters off the joints' rates
    servo.measure(N @ (N.T @ np.random.default_rng(5).uniform(-0.3, 0.3, chain.n)))  # rates the welds allow
    free, resp = servo.path(st, s.theta, (1, 2, 100))
    L = servo.coast(st, s.theta)
    # two routes to one limit: the modes' period map taken 100 times, and the coast's KKT solve
    # (measured 2.3e-8 of the coast: the modal basis' round-off through 100 products)
    assert np.abs(free[-1] - L).max() < 1e-7 * np.abs(L).max()
    K = np.diag(servo.gains)
    PK = N @ np.linalg.solve(N.T @ K @ N, N.T @ K)
    assert np.allclose(resp[-1], PK * T, atol=1e-7 * T)
    c = N @ (N.T @ np.ones(chain.n))
    assert np.allclose(resp[-1] @ c, c * T, atol=1e-9)
    assert np.abs(resp[0] @ c).max() < 0.7 * np.abs(c * T).max()  # the servos lag: not there after a period


def test_filter_state_is_the_plants(chain, theta0, plant_model):
    """The model's filter outputs equal MuJoCo's act after every period, whatever the joints do (the
    filter does not see them)."""
    plant, _, servo = plant_model
    _reset(plant, theta0)
    servo.reset()
    n = theta0.size
    rng = np.random.default_rng(4)
    adr = plant.model.actuator_actadr[plant.actuators]
    servo.measure(plant.state().thetadot)
    for _ in range(PERIODS):
        c = rng.uniform(-0.02, 0.02, n)
        plant.command(c)
        servo.commanded(c)
        plant.step(int(round(T / plant.timestep)))
        assert np.abs(servo.filtered - plant.data.act[adr]).max() < PLANT_RTOL * np.abs(c).max()


def test_no_servos_no_coast(chain, theta0, plant_model):
    _, task, servo = plant_model
    st = task.eval.state(np.zeros(3), np.eye(3), theta0)
    none = ServoLag(T, np.zeros(chain.n))
    none.measure(np.full(chain.n, 0.3))
    assert np.all(none.coast(st, theta0) == 0.0) and np.all(none.drift(st, theta0) == 0.0)
    servo.reset()
    assert np.all(servo.coast(st, theta0) == 0.0)  # nothing measured yet
    with pytest.raises(ValueError, match="both the servo gains and the chain"):
        ServoLag(T, np.zeros(chain.n), np.ones(chain.n))


def test_servo_model_only_for_the_pieces_that_read_it():
    """The factory gives the controller a servo model when a limit piece reads it (the plant's gains,
    filters and armature, the chain's inertia), and none otherwise: the paper's runs never track the
    servos."""
    assert build_simulation(load_scenario("circle")).task.servo is None
    for name in ("self_motion_limits", "circle_clearance"):
        sim = build_simulation(load_scenario(name))
        servo, plant = sim.task.servo, sim.plant
        assert servo is not None and servo.chain is not None
        assert np.array_equal(servo.gains, plant.model.actuator_gainprm[plant.actuators, 0])
        assert np.all(servo.command_filter > 0)
    kinematic = build_simulation(with_overrides(load_scenario("self_motion_limits"), **{"plant.kind": "kinematic"}))
    servo = kinematic.task.servo
    assert servo is not None and servo.gains is None
    servo.measure(np.full(servo.command_filter.shape, 0.3))
    st = kinematic.task.eval.state(np.zeros(3), np.eye(3), kinematic.theta0)
    assert np.all(servo.coast(st, kinematic.theta0) == 0.0)  # commands integrated exactly: nothing coasts


def test_rate_path_against_the_plant(chain, theta0, plant_model):
    """The joint rates 1, 2, 3 and 5 periods on when a command the welds allow is held one period and then
    dropped to zero (ServoLag.rate_path, what base_attitude bounds the plant's base rate by), against the
    plant driven so, from states along a random drive."""
    plant, task, servo = plant_model
    _reset(plant, theta0)
    servo.reset()
    rng = np.random.default_rng(11)
    steps, worst, scale = (1, 2, 3, 5), 0.0, 0.0
    for k in range(12):
        s, st = _state(plant, task)
        servo.measure(s.thetadot)
        _, C = servo.chain.of(st, s.theta)
        N = scipy.linalg.null_space(C)
        c = N @ (N.T @ rng.uniform(-0.4, 0.4, chain.n))
        free, resp = servo.rate_path(st, s.theta, steps)
        got, j = [], 0
        for cmd in [c] + [np.zeros(chain.n)] * (steps[-1] - 1):
            plant.command(cmd)
            servo.commanded(cmd)
            plant.step(int(round(T / plant.timestep)))
            j += 1
            if j in steps:
                got.append(plant.state().thetadot)
        if k >= 2:  # after the start's settled filters
            pred = free + resp @ c
            worst = max(worst, float(np.abs(pred - np.array(got)).max()))
            scale = max(scale, float(np.abs(np.array(got)).max()))
        plant.command(c)  # on with the drive: the next state moving
        servo.commanded(c)
        plant.step(int(round(T / plant.timestep)))
    assert scale > 0.05, scale  # the rates were not negligible
    assert worst < RATES_ATOL, (worst, scale)  # measured 5.5e-4 rad/s (rates up to 0.32 rad/s)
