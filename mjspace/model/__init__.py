"""The analytical model in numpy (never MuJoCo): rotations, kinematics, momentum, the grasp,
manipulability, the grasp IK and the rate-limit feasibility LP."""

from .evaluator import ChainEvaluator
from .ik import grasp_configuration
from .kinematics import ChainModel, Kinematics
from .manipulability import ManipulabilityModel, index_s, index_w, manipulability_matrix
from .momentum import MomentumModel, base_twist_from_joint_rates, generalized_jacobian

__all__ = [
    "ChainModel",
    "Kinematics",
    "MomentumModel",
    "base_twist_from_joint_rates",
    "generalized_jacobian",
    "ManipulabilityModel",
    "ChainEvaluator",
    "manipulability_matrix",
    "index_w",
    "index_s",
    "grasp_configuration",
]
