"""The readings of what the paper leaves open, and the settings a reproduction repeats its runs in.

Data only (experiments.plan turns them into runs): the ablation's readings, the kinematic
setting (the paper's own kind of simulation), the sensitivity settings and the 76.76 % search's
gradients and durations.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "Reading",
    "READINGS",
    "KINEMATIC",
    "KINEMATIC_PERIOD",
    "Sensitivity",
    "SENSITIVITY",
    "SEARCH_GRADIENTS",
    "SEARCH_DURATION",
]


@dataclass(frozen=True)
class Reading:
    """One way of filling a gap the paper leaves open (see README "ablation")."""

    name: str
    label: str
    overrides: tuple = ()  # ((dotted key, value), ...)
    grasp: str = "min-norm"  # "min-norm" | "second": the starting joint vector


READINGS = (
    Reading("baseline", "as packaged: target in the model, full pose, inertial frame, min-norm grasp"),
    Reading(
        "no-target", "controller's momentum model leaves the 100 kg target out", (("model.include_target", False),)
    ),
    Reading("position-only", "only the target position is tracked (attitude free)", (("trajectory.pose", "position"),)),
    Reading("base-frame", "the reference is given relative to the base", (("trajectory.frame", "base"),)),
    Reading("second-grasp", "start from each arm's second-smallest local minimum of |theta|", (), "second"),
)


# The paper's own kind of simulation: the baseline reading on the kinematic plant.
# The controller runs every 2 ms there: the zero-order hold of the command is the one
# approximation left, and at 10 ms it is not converged where the rates are high (pseudoinverse
# circle, time-mean m^s/m^s(0): 0.7454 at 10 ms, 0.7477 at 5 ms, 0.7486 at 2 ms, 0.7488 at 1 ms;
# on the sine at 10 ms the pseudoinverse's end effectors part by more than 1 cm at t = 0.71 s,
# sigma_min(J) = 0.007, where the closed loop's welds hold them).
KINEMATIC_PERIOD = 0.002  # [s]
KINEMATIC = Reading(
    "kinematic",
    "the paper's kind of simulation: commanded rates integrated through Eq. 4 (plant.kind = kinematic), "
    f"controller every {KINEMATIC_PERIOD * 1e3:g} ms",
    (("plant.kind", "kinematic"), ("controller.control_period", KINEMATIC_PERIOD)),
)


@dataclass(frozen=True)
class Sensitivity:
    """One setting of the plant or the limits at which the circle and sine comparison is repeated."""

    name: str
    label: str
    overrides: tuple = ()
    affects_pi: bool = True  # False: the pseudoinverse does not see it (its default run stands in)


SENSITIVITY = (
    # 5 ms servos double every gain, so half the default 0.5 ms RK4 step keeps h x (fastest mode)
    # where the default plant has it. Measured on the six full-length runs against 0.025 ms: the
    # same verdicts, time-mean m^s equal to 3e-9, the largest P drift 1.0e-8 kg m/s (budget
    # 5.5e-8); at 0.5 ms the circle with pi fails on P, 6.7e-8 (README, "Throughput").
    Sensitivity(
        "servo-5ms",
        "5 ms servos (RK4 step 0.25 ms)",
        (("plant.servo_time_constant", 0.005), ("plant.timestep", 2.5e-4)),
    ),
    Sensitivity("servo-20ms", "20 ms servos", (("plant.servo_time_constant", 0.02),)),
    # pi uses J^+ only; the rate limit enters m^s through W = I/limit, a uniform scale that the
    # normalised index divides out: its run is the default one.
    Sensitivity("rate-0.25", "rate limit 0.25 rad/s", (("controller.rate_limit", 0.25),), affects_pi=False),
    Sensitivity("rate-1", "rate limit 1.0 rad/s", (("controller.rate_limit", 1.0),), affects_pi=False),
)

# The 76.76 % search (self-motion, kinematic plant): every combination of the ablation's
# readings, with the gradient of log m^w (alpha 10, 30, 100 on the single readings, 30 on
# the combinations) or of m^w itself at the paper's trajectory alpha; m^w/m^w(0) is read at
# SEARCH_TIMES along each run (the duration is one of the open readings).
SEARCH_GRADIENTS = (("log", 30.0), ("log", 10.0), ("log", 100.0), ("raw", 35.0))
SEARCH_DURATION = {False: 20.0, True: 2.0}  # [s] full, quick
