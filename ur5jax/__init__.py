"""ur5jax: batched, JAX-compiled multi-objective path planning for the UR5 arm.

The public API (SPEC.md section 10) is re-exported here; everything else lives in the
modules named for what they compute (robot, kinematics, dynamics, collision, scene,
spline, encodings, problem, optim, metrics, hrrt, refine, methods, config, sweep).
"""

from ur5jax.dynamics import inverse_dynamics
from ur5jax.hrrt import HRRTConfig, HRRTError, HRRTResult
from ur5jax.hrrt import plan as plan_hrrt
from ur5jax.kinematics import (
    body_poses,
    choose_goal,
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    link_frames,
    manipulability,
)
from ur5jax.metrics import hypervolume, igd
from ur5jax.optim import OptimizeResult, optimize
from ur5jax.problem import CONSTRAINTS, ProblemConfig, make_evaluator
# `ur5jax.refine` is the function below; the module's other names are imported as
# `from ur5jax.refine import HybridConfig, run`, which finds the module itself.
from ur5jax.refine import HybridConfig, refine
from ur5jax.robot import Robot, RobotError, load_robot
from ur5jax.scene import Scene, SceneError, get_scene, load_scene

__all__ = [
    "CONSTRAINTS",
    "HRRTConfig",
    "HRRTError",
    "HRRTResult",
    "HybridConfig",
    "OptimizeResult",
    "ProblemConfig",
    "Robot",
    "RobotError",
    "Scene",
    "SceneError",
    "body_poses",
    "choose_goal",
    "forward_kinematics",
    "get_scene",
    "hypervolume",
    "igd",
    "inverse_dynamics",
    "inverse_kinematics",
    "jacobian",
    "link_frames",
    "load_robot",
    "load_scene",
    "make_evaluator",
    "manipulability",
    "optimize",
    "plan_hrrt",
    "refine",
]
