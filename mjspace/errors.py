"""One root exception, typed children. Every message says what was wrong and what is valid."""

from __future__ import annotations

__all__ = [
    "MjspaceError",
    "ConfigError",
    "ModelError",
    "UnreachableError",
    "QuaternionError",
    "SimulationFault",
    "LogError",
]


class MjspaceError(Exception):
    """Root of every error mjspace raises on purpose."""


class ConfigError(MjspaceError, ValueError):
    """A user-supplied value (CLI flag, scenario field) is malformed or out of range."""

    def __init__(self, field: str, problem: str, valid: str | None = None):
        self.field = field
        self.problem = problem
        self.valid = valid
        msg = f"{field}: {problem}"
        if valid:
            msg += f" (valid: {valid})"
        super().__init__(msg)


class ModelError(MjspaceError):
    """The MJCF model lacks a body, site, joint or actuator the code expects, or will not load."""


class UnreachableError(MjspaceError):
    """No joint vector puts the end effectors on the requested grasp frames."""


class LogError(MjspaceError):
    """A run folder or log file is missing, corrupt or truncated (the message names the file)."""


class QuaternionError(MjspaceError, ValueError):
    """A quaternion is not unit length (or not finite)."""


class SimulationFault(MjspaceError):
    """The closed loop hit a fault (NaN, divergence, torn weld) and stopped."""

    def __init__(self, step: int, time: float, cause: str):
        self.step = step
        self.time = time
        self.cause = cause
        super().__init__(f"stopped at step {step} (t = {time:.4f} s): {cause}")
