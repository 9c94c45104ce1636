"""One list of each set of names a scenario may use; the TOML checker, the CLI and the report
read them here, and the registries that implement them are checked against them (tests).

    METHODS   controller.method  -> mjspace.control.compositions.COMPOSITIONS
    SOLVERS   controller.solver  -> mjspace.control.solvers.SOLVERS
    (trajectory.kind: the keys of mjspace.scenario.trajectories.KINDS)
"""

from __future__ import annotations

__all__ = [
    "METHODS",
    "SOLVERS",
    "INDICES",
    "FRAMES",
    "POSES",
    "GRADIENTS",
    "EVALUATORS",
    "INTEGRATORS",
    "PLANT_KINDS",
    "OBSTACLES",
]

METHODS = ("qp", "pi", "gp")  # the paper's QP, pseudoinverse, gradient projection
SOLVERS = ("osqp", "daqp")  # QP backends
INDICES = ("mw", "ms")  # manipulability m^w, task compatibility m^s
FRAMES = ("inertial", "base")  # the frame the reference is given in
POSES = ("full", "position")  # track the target's attitude too, or leave it free
GRADIENTS = ("fast", "reference")  # exact adjoint gradient, or the paper's central differences
EVALUATORS = ("compiled", "numpy")  # the online model compiled (numba), or the numpy reference
INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")  # MuJoCo's names, case-sensitive
OBSTACLES = ("none", "sphere", "capsule", "box")  # obstacle.kind (mjspace.control.clearance.SHAPES, and none)
PLANT_KINDS = ("mujoco", "kinematic")  # MuJoCo closed loop, or the kinematic plant (mjspace.sim.factory)
