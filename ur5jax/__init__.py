"""ur5jax: batched, JAX-compiled multi-objective path planning for the UR5 arm.

The public API (SPEC.md section 10) is re-exported here; everything else lives in the
modules named for what they compute.
"""

from ur5jax.dynamics import inverse_dynamics
from ur5jax.kinematics import (
    body_poses,
    choose_goal,
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    link_frames,
    manipulability,
)
from ur5jax.robot import Robot, RobotError, load_robot

__all__ = [
    "Robot",
    "RobotError",
    "body_poses",
    "choose_goal",
    "forward_kinematics",
    "inverse_dynamics",
    "inverse_kinematics",
    "jacobian",
    "link_frames",
    "load_robot",
    "manipulability",
]
