"""The path evaluator: decision vectors -> objectives, constraint violation, breakdown.

One path (SPEC.md sections 5 and 6, thesis chapter 4):
  x --decode--> waypoints q^0..q^{N+1}, intervals h                      (encodings.py)
    --clamped cubic spline, K samples per segment--> q, qd, qdd (S, 6)   (spline.py)
    --inverse dynamics--> tau (S, 6)                                     (dynamics.py)
    --forward kinematics--> link capsules (S, C, 2, 3)                   (kinematics.py)
  f1 = T = sum h                                                          (4-1)
  f2 = int_0^T sum_i |tau_i qd_i| dt  (or sum_i max(tau_i qd_i, 0))       (4-2)
  constraints (each normalised, `max(0, value / limit - 1)` summed over joints):
    motor_rms_torque   sqrt(1/T int tau_m^2 dt) <= T_m                    (4-5)
    motor_peak_torque  max |tau_m| <= T_m_max                             (4-6)
    motor_speed        max |qd| rho <= w_m_max                            (4-7)
    gear_mean_torque   (1/T int |tau|^3 dt)^(1/3) <= T_g                  (4-8)
    gear_peak_torque   max |tau| <= T_g_max                               (4-9)
    gear_speed         max |qd| rho <= w_g_max                            (4-10)
    with the motor torque tau_m = (J_m + J_g) qdd rho + tau / (rho eta_g) (4-4);
  and, in metres or normalised excess:
    collision      sum over (capsule, sphere) pairs of the deepest penetration over
                   the samples (m); graded, where the thesis counts colliding
                   waypoints (4-11)
    floor          sum over capsules of the deepest reach below the floor (m)
    joint_bounds   sum over joints of the largest excess over [lower, upper] along the
                   spline, divided by the range width
    manipulability max(0, 1 - min_t w(q(t)) / w_min) (off by default; thesis 4.4.2)
The violation for CDP is the sum of the enabled entries; feasible iff 0.

Everything is one pure function of one vector, vmapped over the population: no Python
loop over individuals or samples, differentiable with jax.grad.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from ur5jax import collision, compiler, kinematics, spline
from ur5jax.dynamics import BACKENDS, _mjx_inverse, _rnea_with_poses
from ur5jax.encodings import Encoding, decode
from ur5jax.robot import Robot
from ur5jax.scene import Scene, capsules_from_poses

CONSTRAINTS = (
    "motor_rms_torque",
    "motor_peak_torque",
    "motor_speed",
    "gear_mean_torque",
    "gear_peak_torque",
    "gear_speed",
    "collision",
    "floor",
    "joint_bounds",
    "manipulability",
)
OBJECTIVES = ("time_s", "energy_J")
ENERGY_MODES = ("absolute", "positive")


@dataclasses.dataclass(frozen=True)
class ProblemConfig:
    """How a path is scored: sampling, energy variant, dynamics backend, constraints.

    Every constraint of CONSTRAINTS has a switch of the same name (True: counted in the
    violation).  `min_manipulability` is w_min of the manipulability constraint.
    """

    samples_per_segment: int = 8
    energy: str = "absolute"
    backend: str = "rnea"
    motor_rms_torque: bool = True
    motor_peak_torque: bool = True
    motor_speed: bool = True
    gear_mean_torque: bool = True
    gear_peak_torque: bool = True
    gear_speed: bool = True
    collision: bool = True
    floor: bool = True
    joint_bounds: bool = True
    manipulability: bool = False
    min_manipulability: float = 0.01

    def __post_init__(self):
        if self.samples_per_segment < 1:
            raise ValueError(f"samples_per_segment must be >= 1, got {self.samples_per_segment}")
        if self.energy not in ENERGY_MODES:
            raise ValueError(f"energy must be one of {ENERGY_MODES}, got {self.energy!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if not self.min_manipulability > 0:
            raise ValueError(f"min_manipulability must be positive, got {self.min_manipulability}")

    @property
    def enabled(self) -> tuple[bool, ...]:
        return tuple(bool(getattr(self, name)) for name in CONSTRAINTS)


class Trajectory(NamedTuple):
    """A sampled path: t (S,) s, q (S, 6) rad, qd (S, 6) rad/s, qdd (S, 6) rad/s^2,
    tau (S, 6) N m, weights (S,) s (trapezoid), waypoints (N+2, 6), intervals (N+1,),
    and the bodies' world poses body_rot (S, 6, 3, 3), body_pos (S, 6, 3)."""

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    tau: jax.Array
    weights: jax.Array
    waypoints: jax.Array
    intervals: jax.Array
    body_rot: jax.Array
    body_pos: jax.Array


class PathScore(NamedTuple):
    """objectives (2,) = (time s, energy J), violation () >= 0, breakdown (len(CONSTRAINTS),)
    (disabled entries are computed only when cheap and never counted; manipulability is
    0 when off)."""

    objectives: jax.Array
    violation: jax.Array
    breakdown: jax.Array


def trajectory(robot: Robot, encoding: Encoding, config: ProblemConfig, x) -> Trajectory:
    """Decode one vector x (n,) and sample its spline with torques."""
    waypoints, intervals = decode(encoding, x)
    s = spline.sample(waypoints, intervals, config.samples_per_segment)
    if config.backend == "rnea":  # one chain pass gives torques and body poses
        tau, rots, poss = jax.vmap(lambda a, b, c: _rnea_with_poses(robot, a, b, c))(s.q, s.qd, s.qdd)  # (S, 6), ...
    else:
        tau = jax.vmap(lambda a, b, c: _mjx_inverse(robot, a, b, c))(s.q, s.qd, s.qdd)  # (S, 6)
        rots, poss = jax.vmap(lambda q: kinematics._body_poses(robot, q))(s.q)  # (S, 6, 3, 3), (S, 6, 3)
    return Trajectory(s.t, s.q, s.qd, s.qdd, tau, s.weights, waypoints, intervals, rots, poss)


@functools.partial(jax.custom_jvp, nondiff_argnums=(1,))
def peak(a, initial=None):
    """max over axis 0 (`jnp.max(a, axis=0, initial=initial)`), differentiated through the
    first maximum (argmax), a subgradient of the max.

    jnp.max's own derivative finds the maxima again by comparing the operand with the
    result for equality and divides by their count; where the compiled backward pass
    computes the operand a second time with another rounding no entry is equal and it
    gives 0 / 0 = NaN: XLA's CPU backend at --xla_backend_optimization_level=0 did so for
    the peak motor torque (the gradient of every constraint NaN).  Here the derivative
    only indexes, so it stays finite whatever the compiler does; the value is jnp.max's.
    Where entries tie, jnp.max shares the derivative equally, this gives it all to the
    first.  `initial` bounds the value from below: use it only where a >= initial (the
    derivative ignores it).
    """
    return jnp.max(a, axis=0, initial=initial)


@peak.defjvp
def _peak_jvp(initial, primals, tangents):
    (a,), (da,) = primals, tangents
    first = jnp.argmax(a, axis=0, keepdims=True)
    return peak(a, initial), jnp.take_along_axis(da, first, axis=0)[0]


def _excess(value, limit):
    """Normalised violation max(0, value / limit - 1), summed over joints (SPEC.md 6)."""
    return jnp.sum(jnp.maximum(0.0, value / limit - 1.0))


def _safe_root(x, power):
    """x ** (1 / power) with a finite gradient at x = 0."""
    positive = x > 0
    return jnp.where(positive, jnp.where(positive, x, 1.0) ** (1.0 / power), 0.0)


def score_trajectory(robot: Robot, scene: Scene, config: ProblemConfig, traj: Trajectory) -> PathScore:
    """Objectives (4-1), (4-2), the constraint breakdown (4-4)..(4-10) and the violation."""
    drive = robot.drive
    w = traj.weights  # (S,)
    duration = jnp.sum(traj.intervals)  # (4-1)
    power = traj.tau * traj.qd  # (S, 6) W per joint
    power = jnp.abs(power) if config.energy == "absolute" else jnp.maximum(power, 0.0)
    energy = jnp.sum(w * jnp.sum(power, axis=1))  # (4-2)

    rho = drive["gear_ratio"]
    motor_torque = (drive["motor_inertia"] + drive["gear_inertia"]) * traj.qdd * rho + traj.tau / (
        rho * drive["gear_efficiency"]
    )  # (4-4), (S, 6)
    motor_rms = _safe_root(jnp.sum(w[:, None] * motor_torque**2, axis=0) / duration, 2)  # (6,) (4-5)
    motor_peak = peak(jnp.abs(motor_torque))  # (4-6)
    speed = peak(jnp.abs(traj.qd)) * rho  # (6,) rad/s at the motor = gear input
    gear_mean = _safe_root(jnp.sum(w[:, None] * jnp.abs(traj.tau) ** 3, axis=0) / duration, 3)  # (4-8)
    gear_peak = peak(jnp.abs(traj.tau))  # (4-9)

    seg_a, seg_b = capsules_from_poses(robot, traj.body_rot, traj.body_pos)  # (S, C, 3) each
    distance = jax.vmap(
        lambda a, b: collision.pairwise_signed_distance(a, b, robot.capsule_radius, scene.centres, scene.radii, scene.mask)
    )(seg_a, seg_b)  # (S, C, M)
    penetration = jnp.sum(peak(jnp.maximum(0.0, -distance), 0.0))
    below = jax.vmap(
        lambda a, b: collision.floor_depth(a, b, robot.capsule_radius, robot.capsule_floor_exempt, floor_height=scene.floor_height)
    )(seg_a, seg_b)  # (S, C)
    floor = jnp.sum(peak(below))

    width = robot.joint_upper - robot.joint_lower
    over = jnp.maximum(traj.q - robot.joint_upper, robot.joint_lower - traj.q)  # (S, 6)
    bounds = jnp.sum(jnp.maximum(0.0, peak(over)) / width)

    if config.manipulability:
        m = jax.vmap(lambda q: kinematics.manipulability(robot, q))(traj.q)  # (S,)
        manip = jnp.maximum(0.0, 1.0 + peak(-m) / config.min_manipulability)
    else:
        manip = jnp.zeros((), duration.dtype)

    breakdown = jnp.stack(
        [
            _excess(motor_rms, drive["motor_rated_torque"]),
            _excess(motor_peak, drive["motor_peak_torque"]),
            _excess(speed, drive["motor_max_speed"]),
            _excess(gear_mean, drive["gear_rated_torque"]),
            _excess(gear_peak, drive["gear_peak_torque"]),
            _excess(speed, drive["gear_max_speed"]),
            penetration,
            floor,
            bounds,
            manip,
        ]
    )
    enabled = jnp.asarray(config.enabled, breakdown.dtype)
    return PathScore(jnp.stack([duration, energy]), jnp.sum(breakdown * enabled), breakdown)


@compiler.jit(static_argnames="config")
def score(robot: Robot, scene: Scene, encoding: Encoding, config: ProblemConfig, x) -> PathScore:
    """Score one decision vector x (n,): objectives (2,), violation (), breakdown (10,)."""
    return score_trajectory(robot, scene, config, trajectory(robot, encoding, config, x))


@compiler.jit(static_argnames="config")
def score_with_trajectory(robot: Robot, scene: Scene, encoding: Encoding, config: ProblemConfig, x):
    """(Trajectory, PathScore) of one vector x (n,): what the sweep saves of a chosen path."""
    traj = trajectory(robot, encoding, config, x)
    return traj, score_trajectory(robot, scene, config, traj)


def default_block_size() -> int | None:
    """Paths scored per block: 1024 on CPU, the whole population elsewhere.

    On the 2-core CPU at P = 8192 (same process, ur5jax's compile options): blocks of 1024
    scored 5.1e3-5.4e3 paths/s, one vmap 3.4e3-3.8e3 (its intermediates leave the cache
    and every call page-faults fresh buffers); blocks of 256 to 1024 were within noise.
    """
    return 1024 if jax.default_backend() == "cpu" else None


@dataclasses.dataclass(frozen=True, eq=False)
class Evaluator:
    """The population evaluator of the optimisers: x (P, n) -> (f (P, 2), cv (P,)).

    A pytree whose arrays (robot, scene, encoding) are leaves: passed to a compiled
    program as an argument, they are traced, not constants, so one compiled optimiser
    loop serves every scene of the same shape (sphere count, waypoint count) and a
    persistent compilation cache finds it again. Calling it runs `score_population`
    compiled (ur5jax's options). Static: the problem configuration, whether the
    breakdown is returned, the block size.
    """

    robot: Robot
    scene: Scene
    encoding: Encoding
    config: ProblemConfig = ProblemConfig()
    breakdown: bool = False
    block_size: int | None = None

    def __call__(self, x):
        return _score_population(self, x)

    def lower(self, x):
        """Lower the compiled evaluation for x (benchmarks: `.lower(x).compile()(self, x)`)."""
        return _score_population.lower(self, x)


jax.tree_util.register_dataclass(Evaluator, data_fields=["robot", "scene", "encoding"],
                                 meta_fields=["config", "breakdown", "block_size"])


def score_population(evaluator: Evaluator, x):
    """Score a population x (P, n) with `evaluator`'s problem, `block_size` paths at a
    time (lax.map over vmapped blocks; None: all at once); the results do not depend on
    the block size. Returns (f, cv), or (f, cv, breakdown (P, 10)) with breakdown=True."""
    robot, scene, encoding, config = evaluator.robot, evaluator.scene, evaluator.encoding, evaluator.config
    one = lambda xi: score(robot, scene, encoding, config, xi)
    if evaluator.block_size is None or x.shape[0] <= evaluator.block_size:
        out = jax.vmap(one)(x)
    else:
        out = jax.lax.map(one, x, batch_size=evaluator.block_size)
    if evaluator.breakdown:
        return out.objectives, out.violation, out.breakdown
    return out.objectives, out.violation


_score_population = compiler.jit(score_population)


def make_evaluator(
    robot: Robot, scene: Scene, encoding: Encoding, config: ProblemConfig = ProblemConfig(), *,
    breakdown: bool = False, block_size: int | None = -1,
) -> Evaluator:
    """The population evaluator x (P, n) -> (f (P, 2), cv (P,)) of `scene` (an `Evaluator`).

    With breakdown=True it returns (f, cv, breakdown (P, 10)) instead.  block_size: paths
    scored per block (-1: the backend's default_block_size(), None: all at once).  The
    scene's name and labels are dropped (they do not enter the score), so evaluators of
    equal-shape scenes share compiled programs.
    """
    if block_size == -1:
        block_size = default_block_size()
    return Evaluator(robot, scene.unlabelled(), encoding, config, breakdown, block_size)
