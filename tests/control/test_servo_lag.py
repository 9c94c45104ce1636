"""The controller's servo model (mjspace.control.pieces.servo_lag) against MuJoCo.

A free rotor driven by the plant's actuator form (a first-order command filter, then a rate
servo torque = kv (act - qdot), kv = I / t_s): after piecewise-constant commands, the coast
L = t_s thetadot + t_f a is the angle the rotor still turns once its command drops to zero,
and the angle it heads for, theta + L, moves by exactly c T per period (y' = c). The filter
state the model keeps from the commands equals the paper plant's MuJoCo ``act``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjspace.control.pieces.servo_lag import ServoLag
from mjspace.scenario import load_scenario, with_overrides
from mjspace.sim.factory import build_simulation
from mjspace.sim.mjcf import PlantSettings
from mjspace.sim.plant import Plant

T = 0.01  # [s] control period
TS, TF, INERTIA = PlantSettings().servo_time_constant, PlantSettings().command_filter, 2.0  # [s], [s], [kg m^2]
DT = 5e-5  # [s] MuJoCo step (RK4), 200 per period
# RK4 at 50 us on this linear system, measured: heading per period 1.1e-13 rad, filter state
# 1.3e-11 rad/s, the stop against the coast 1.9e-14 rad.
ATOL = 1e-9
# The paper plant (RK4 at 0.5 ms, 10 steps per filter time constant): its act against the model
# over 40 periods of commands within 0.02 rad/s, measured 4.7e-9 rad/s (2.3e-7 of the commands).
PLANT_RTOL = 1e-6

ROTOR = f"""
<mujoco>
  <option timestep="{DT}" integrator="RK4" gravity="0 0 0"/>
  <worldbody>
    <body><joint name="j" type="hinge"/><inertial pos="0 0 0" mass="1" diaginertia="{INERTIA} {INERTIA} {INERTIA}"/></body>
  </worldbody>
  <actuator>
    <general joint="j" dyntype="filter" dynprm="{TF}" gainprm="{INERTIA / TS}" biastype="affine"
             biasprm="0 0 -{INERTIA / TS}"/>
  </actuator>
</mujoco>
"""


def _rotor():
    m = mujoco.MjModel.from_xml_string(ROTOR)
    return m, mujoco.MjData(m)


def _period(m, d, c):
    d.ctrl[0] = c
    mujoco.mj_step(m, d, nstep=int(round(T / DT)))


def test_coast_is_where_the_rotor_stops():
    m, d = _rotor()
    servo = ServoLag(T, TS, np.array([TF]))
    rng = np.random.default_rng(3)
    worst_heading = 0.0
    for c in rng.uniform(-0.5, 0.5, 12):  # [rad/s]
        servo.measure(d.qvel.copy())
        y0 = d.qpos[0] + servo.coast()[0]
        _period(m, d, c)
        servo.commanded(np.array([c]))
        servo.measure(d.qvel.copy())
        worst_heading = max(worst_heading, abs(d.qpos[0] + servo.coast()[0] - y0 - c * T))
        assert abs(servo.filtered[0] - d.act[0]) < ATOL
    assert worst_heading < ATOL, worst_heading
    assert abs(d.qvel[0]) > 0.05  # still moving: the coast is not trivially zero
    heading = d.qpos[0] + servo.coast()[0]
    for _ in range(40):  # command zero for 0.4 s (27 servo time constants)
        _period(m, d, 0.0)
    assert abs(d.qpos[0] - heading) < ATOL, d.qpos[0] - heading
    assert abs(servo.coast()[0]) > 100 * ATOL  # and the coast was far from negligible (measured 0.87 mrad)


def test_filter_state_is_the_plants(chain, theta0):
    """The paper plant (its own MJCF, closed chain): the model's filter outputs equal MuJoCo's act
    after every period, whatever the joints do (the filter does not see them)."""
    plant = Plant(chain.robot)
    plant.reset(theta0, np.array([2.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    n = theta0.size
    tf = plant.model.actuator_dynprm[plant.actuators, 0]
    servo = ServoLag(T, TS, tf)
    rng = np.random.default_rng(4)
    adr = plant.model.actuator_actadr[plant.actuators]
    servo.measure(plant.state().thetadot)
    for _ in range(40):
        c = rng.uniform(-0.02, 0.02, n)
        plant.command(c)
        servo.commanded(c)
        plant.step(int(round(T / plant.timestep)))
        assert np.abs(servo.filtered - plant.data.act[adr]).max() < PLANT_RTOL * np.abs(c).max()


def test_no_servos_no_coast():
    servo = ServoLag(T, 0.0, np.zeros(3))
    servo.measure(np.array([0.1, -0.2, 0.3]))
    assert np.all(servo.coast() == 0.0)
    assert np.all(ServoLag(T, TS, np.full(3, TF)).coast() == 0.0)  # nothing measured yet


def test_servo_model_only_for_the_pieces_that_read_it():
    """The factory gives the controller a servo model when a limit piece reads it (the MJCF's
    filter time constants and the plant's servo), and none otherwise: the paper's runs never
    track the servos."""
    assert build_simulation(load_scenario("circle")).task.servo is None
    for name in ("self_motion_limits", "circle_clearance"):
        servo = build_simulation(load_scenario(name)).task.servo
        assert servo is not None and servo.servo == PlantSettings().servo_time_constant
        assert np.all(servo.command_filter > 0)
    kinematic = build_simulation(with_overrides(load_scenario("self_motion_limits"), **{"plant.kind": "kinematic"}))
    servo = kinematic.task.servo
    assert servo is not None
    servo.measure(np.full(servo.command_filter.shape, 0.3))
    assert np.all(servo.coast() == 0.0)  # commands integrated exactly: nothing coasts
