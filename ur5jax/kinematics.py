"""Kinematics of the serial arm: forward kinematics, analytic IK, Jacobian.

Forward kinematics walks the chain read from the MJCF (robot.py); for the thesis model
this is exactly the standard-DH product T_6^0 = T_1 ... T_6 of thesis (2-1)..(2-3).
The inverse kinematics is the geometric (closed-form) method of thesis (2-4)..(2-20),
in the form of Hawkins, "Analytic inverse kinematics for the Universal Robots UR-5/UR-10
arms" (2013), which needs the chain in standard-DH form (robot.dh).

Every public function takes any leading batch shape: q (..., dof).  The kernels are
written for one state and vmapped (STYLE.md point 3).
"""

from __future__ import annotations

import math
from typing import Callable

import jax
import jax.numpy as jnp

from ur5jax import compiler
from ur5jax.robot import Robot

TWO_PI = 2.0 * math.pi
# Default joint weights of the goal choice (6-1): "move the big joints little".
GOAL_WEIGHTS = (3.0, 3.0, 2.0, 1.0, 1.0, 1.0)


def batched(kernel: Callable, core_ndim: int = 1) -> Callable:
    """Lift `kernel(robot, x)`, written for one x of `core_ndim` dims, to any leading shape."""

    flat_map = compiler.jit(lambda robot, flat: jax.vmap(lambda xi: kernel(robot, xi))(flat))

    def wrapper(robot: Robot, x):
        x = jnp.asarray(x)
        lead = x.shape[: x.ndim - core_ndim]
        out = flat_map(robot, x.reshape((-1,) + x.shape[x.ndim - core_ndim :]))
        return jax.tree_util.tree_map(lambda o: o.reshape(lead + o.shape[1:]), out)

    wrapper.__name__ = getattr(kernel, "__name__", "batched")
    return wrapper


def joint_rotation(offset_rot: jax.Array, axis: jax.Array, angle: jax.Array) -> jax.Array:
    """offset_rot @ Rot(axis, angle): a body's rotation in its parent when its joint turns.

    Rodrigues: Rot = I + sin(q) K + (1 - cos(q)) K^2 with K = [axis]_x, so the product is
    B + sin(q) (B K) + (1 - cos(q)) (B K^2): B K and B K^2 do not depend on the state, and
    under vmap over states they are computed once.
    """
    x, y, z = axis
    zero = jnp.zeros_like(x)
    k = jnp.stack([jnp.stack([zero, -z, y]), jnp.stack([z, zero, -x]), jnp.stack([-y, x, zero])])
    bk = matmul3(offset_rot, k)
    return offset_rot + jnp.sin(angle) * bk + (1.0 - jnp.cos(angle)) * matmul3(bk, k)


def matmul3(a: jax.Array, b: jax.Array) -> jax.Array:
    """a @ b for 3x3 matrices as elementwise multiply-adds: XLA:CPU runs a vmapped batch of
    3x3 dot products about 1.5x slower than the same arithmetic as vector operations."""
    return a[:, 0, None] * b[0][None, :] + a[:, 1, None] * b[1][None, :] + a[:, 2, None] * b[2][None, :]


def matvec3(a: jax.Array, v: jax.Array) -> jax.Array:
    """a @ v for a 3x3 matrix and a 3-vector, elementwise (see matmul3)."""
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def homogeneous(rot: jax.Array, pos: jax.Array) -> jax.Array:
    """4x4 homogeneous transform from a rotation (..., 3, 3) and a translation (..., 3)."""
    top = jnp.concatenate([rot, pos[..., :, None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], dtype=top.dtype), top.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


def _body_poses(robot: Robot, q: jax.Array):
    """World rotation (dof, 3, 3) and origin (dof, 3) of every body, one state q (dof,).

    T_i = T_{i-1} [R_offset_i, p_i] Rot(axis_i, q_i), thesis (2-3), as a lax.scan over
    the joints (compiles and runs faster on XLA:CPU than the unrolled product)."""

    def step(carry, joint):
        rot, pos = carry
        offset_rot, offset_pos, axis, angle = joint
        pos = pos + matvec3(rot, offset_pos)
        rot = matmul3(rot, joint_rotation(offset_rot, axis, angle))
        return (rot, pos), (rot, pos)

    start = (jnp.eye(3, dtype=q.dtype), jnp.zeros(3, dtype=q.dtype))
    _, (rots, poss) = jax.lax.scan(step, start, (robot.body_rot, robot.body_pos, robot.joint_axis, q))
    return rots, poss


def _link_frames(robot: Robot, q: jax.Array) -> jax.Array:
    """DH frames 0..dof (dof + 1, 4, 4) for one state: frame i is body i+1 before its joint
    turns (thesis (2-1)), frame dof is the flange."""
    rots, poss = _body_poses(robot, q)
    offset_rot = jnp.concatenate([robot.body_rot[1:], robot.flange_rot[None]], axis=0)
    offset_pos = jnp.concatenate([robot.body_pos[1:], robot.flange_pos[None]], axis=0)
    frame_rot = jnp.einsum("kij,kjl->kil", rots, offset_rot)
    frame_pos = poss + jnp.einsum("kij,kj->ki", rots, offset_pos)
    base = homogeneous(robot.body_rot[0], robot.body_pos[0])[None]
    return jnp.concatenate([base.astype(q.dtype), homogeneous(frame_rot, frame_pos)], axis=0)


def _flange(robot: Robot, q: jax.Array) -> jax.Array:
    return _link_frames(robot, q)[-1]


def body_poses(robot: Robot, q) -> tuple[jax.Array, jax.Array]:
    """World rotation (..., dof, 3, 3) and origin (..., dof, 3) of every moving body
    (MuJoCo's xmat / xpos), thesis (2-3)."""
    return _BATCHED['_body_poses'](robot, q)


def link_frames(robot: Robot, q) -> jax.Array:
    """Every DH link frame T_i^0, i = 0..dof, (..., dof + 1, 4, 4), thesis (2-1)..(2-3)."""
    return _BATCHED['_link_frames'](robot, q)


def forward_kinematics(robot: Robot, q) -> jax.Array:
    """Flange pose T_6^0 (..., 4, 4) in the base frame of joint states q (..., dof), thesis (2-2)."""
    return _BATCHED['_flange'](robot, q)


def _jacobian(robot: Robot, q: jax.Array) -> jax.Array:
    rots, poss = _body_poses(robot, q)
    tip = _flange(robot, q)[:3, 3]
    axes = jnp.einsum("kij,kj->ki", rots, robot.joint_axis)  # (dof, 3) joint axes z_{i-1}
    linear = jnp.cross(axes, tip - poss)  # (2-26): z_{i-1} x (p_e - p_{i-1})
    return jnp.concatenate([linear.T, axes.T], axis=0)  # (6, dof)


# built once: each holds its own jit cache (a new wrapper per call would recompile)
_BATCHED = {kernel.__name__: batched(kernel) for kernel in (_body_poses, _link_frames, _flange, _jacobian)}


def jacobian(robot: Robot, q) -> jax.Array:
    """Geometric Jacobian (..., 6, dof) of the flange in the base frame, rows (v; w),
    thesis (2-25)..(2-27)."""
    return _BATCHED['_jacobian'](robot, q)


def manipulability(robot: Robot, q) -> jax.Array:
    """Yoshikawa manipulability w = sqrt(det(J J^T)) (...,) (Yoshikawa 1985); zero at
    singular states.

    For a square J (the UR5: 6 x 6) w = |det J|, computed so: sqrt(det(J J^T)) takes
    the root of a number that at a singular state is rounding noise, so its w is the
    square root of that noise (float64: about 1e-9 at the UR5's wrist singularity, where
    |det J| gives about 1e-17), and its gradient is unbounded there (d sqrt(u) / du =
    1 / (2 sqrt(u))); |det J|'s is the cofactor matrix, finite everywhere."""
    j = jacobian(robot, q)
    if j.shape[-1] == j.shape[-2]:
        return jnp.abs(jnp.linalg.det(j))
    return jnp.sqrt(jnp.maximum(jnp.linalg.det(j @ jnp.swapaxes(j, -1, -2)), 0.0))


def _dh_transform(a, d, alpha, theta) -> jax.Array:
    """T = Rz(theta) Tz(d) Tx(a) Rx(alpha), thesis (2-1)."""
    ct, st, ca, sa = jnp.cos(theta), jnp.sin(theta), jnp.cos(alpha), jnp.sin(alpha)
    zero, one = jnp.zeros_like(ct), jnp.ones_like(ct)
    return jnp.stack(
        [
            jnp.stack([ct, -st * ca, st * sa, a * ct]),
            jnp.stack([st, ct * ca, -ct * sa, a * st]),
            jnp.stack([zero, sa * one, ca * one, d * one]),
            jnp.stack([zero, zero, zero, one]),
        ]
    )


def _inverse_transform(t: jax.Array) -> jax.Array:
    rot_t = t[:3, :3].T
    return homogeneous(rot_t, -rot_t @ t[:3, 3])


def wrap_to_reference(q, reference, lower=-TWO_PI, upper=TWO_PI) -> jax.Array:
    """Per joint, the 2 pi-equivalent of q nearest to `reference`, kept inside [lower, upper]."""
    q = q + TWO_PI * jnp.round((reference - q) / TWO_PI)
    q = jnp.where(q > upper, q - TWO_PI, q)
    return jnp.where(q < lower, q + TWO_PI, q)


_IK_ARG_TOL = 1e-6  # acos/asin arguments this far past +-1 still count (rounding)


def _inverse_kinematics(robot: Robot, pose, reference, q6_default, tolerance):
    """Up to 8 closed-form solutions (8, 6) and validity (8,) of one flange pose (4, 4).

    Thesis (2-4)..(2-20): q1, q5, q6 in Hawkins's form, then q2, q3 from the planar
    two-link problem of joints 2-3 and q4 from T_3^4; solution k = 4 i1 + 2 i5 + i3 takes the
    i1-th shoulder (q1), i5-th wrist (q5) and i3-th elbow (q3) branch.
    """
    if robot.dh is None:
        raise ValueError("analytic IK needs a standard-DH chain (robot.dh is None)")
    a, d, alpha = robot.dh[:, 0], robot.dh[:, 1], robot.dh[:, 2]
    dtype = pose.dtype
    pos, rot = pose[:3, 3], pose[:3, :3]
    wrist = pos - d[5] * rot[:, 2]  # P_05 = T_06 (0, 0, -d6, 1): (2-4)

    # q1, two shoulder branches, (2-5)..(2-7)
    radial = jnp.sqrt(wrist[0] ** 2 + wrist[1] ** 2)
    arg1 = d[3] / jnp.maximum(radial, 1e-12)
    ok1 = jnp.abs(arg1) <= 1.0 + _IK_ARG_TOL
    phi = jnp.arccos(jnp.clip(arg1, -1.0, 1.0))
    q1 = jnp.arctan2(wrist[1], wrist[0]) + jnp.stack([phi, -phi]) + 0.5 * math.pi  # (2,)

    s1, c1 = jnp.sin(q1), jnp.cos(q1)
    # q5, two wrist branches, (2-8)..(2-10)
    arg5 = (pos[0] * s1 - pos[1] * c1 - d[3]) / d[5]  # (2,)
    ok5 = jnp.abs(arg5) <= 1.0 + _IK_ARG_TOL
    theta5 = jnp.arccos(jnp.clip(arg5, -1.0, 1.0))
    q5 = jnp.stack([theta5, -theta5], axis=1)  # (2, 2) [i1, i5]

    # q6, (2-11)..(2-12); free at the wrist singularity sin q5 = 0
    s5 = jnp.sin(q5)
    singular = jnp.abs(s5) < 1e-9
    safe_s5 = jnp.where(singular, 1.0, s5)
    num = (-rot[0, 1] * s1 + rot[1, 1] * c1)[:, None] / safe_s5
    den = (rot[0, 0] * s1 - rot[1, 0] * c1)[:, None] / safe_s5
    q6 = jnp.where(singular, jnp.asarray(q6_default, dtype), jnp.arctan2(num, den))  # (2, 2)

    def elbow(q1_k, q5_k, q6_k):
        # T_14 = (T_01)^-1 T_06 (T_45 T_56)^-1, then the planar 2-link problem (2-13)..(2-20)
        t01 = _dh_transform(a[0], d[0], alpha[0], q1_k)
        t45 = _dh_transform(a[4], d[4], alpha[4], q5_k)
        t56 = _dh_transform(a[5], d[5], alpha[5], q6_k)
        t14 = _inverse_transform(t01) @ pose @ _inverse_transform(t45 @ t56)
        # joints 2-4 turn about parallel axes z_1: a planar 2-link arm in the x-y plane of
        # frame 1, origin of frame 4 at (a2 c2 + a3 c23, a2 s2 + a3 s23, d4)
        px, py = t14[0, 3], t14[1, 3]
        reach = jnp.sqrt(px**2 + py**2)
        arg3 = (reach**2 - a[1] ** 2 - a[2] ** 2) / (2.0 * a[1] * a[2])  # cos q3, law of cosines
        ok3 = jnp.abs(arg3) <= 1.0 + _IK_ARG_TOL
        theta3 = jnp.arccos(jnp.clip(arg3, -1.0, 1.0))
        q3 = jnp.stack([theta3, -theta3])  # (2,)
        q2 = jnp.arctan2(py, px) - jnp.arctan2(a[2] * jnp.sin(q3), a[1] + a[2] * jnp.cos(q3))

        def wrist1(q2_k, q3_k):
            t13 = _dh_transform(a[1], d[1], alpha[1], q2_k) @ _dh_transform(a[2], d[2], alpha[2], q3_k)
            t34 = _inverse_transform(t13) @ t14
            return jnp.arctan2(t34[1, 0], t34[0, 0])

        q4 = jax.vmap(wrist1)(q2, q3)
        sols = jnp.stack([jnp.full(2, q1_k), q2, q3, q4, jnp.full(2, q5_k), jnp.full(2, q6_k)], axis=1)
        return sols, jnp.broadcast_to(ok3, (2,))

    q1_grid = jnp.broadcast_to(q1[:, None], (2, 2))
    sols, ok3 = jax.vmap(jax.vmap(elbow))(q1_grid, q5, q6)  # (2, 2, 2, 6), (2, 2, 2)
    sols = sols.reshape(8, 6)
    valid = (ok1 & ok5[:, None, None] & ok3).reshape(8)
    sols = wrap_to_reference(sols, reference, robot.joint_lower, robot.joint_upper)

    # Closed-form validity is not enough near the branch boundaries: keep solutions whose
    # forward kinematics reproduces the pose.
    reached = jax.vmap(lambda s: _flange(robot, s))(sols)
    err = jnp.max(jnp.abs(reached - pose[None]), axis=(1, 2))
    valid = valid & (err <= tolerance)
    return sols, valid


def inverse_kinematics(robot: Robot, pose, *, reference=None, q6_default=0.0, tolerance=None):
    """Analytic IK: flange poses (..., 4, 4) -> (solutions (..., 8, 6), valid (..., 8)).

    Each solution is wrapped, joint by joint, to the 2 pi-equivalent nearest to `reference`
    (default zeros) inside the joint bounds.  At the wrist singularity (sin q5 = 0) q6 is
    free and takes `q6_default`.  A solution is valid when its branch exists and
    FK(solution) matches the pose to `tolerance` (default 1e-6 in float64, 1e-3 in float32).
    Thesis (2-4)..(2-20).
    """
    pose = jnp.asarray(pose)
    if tolerance is None:
        tolerance = 1e-6 if pose.dtype == jnp.float64 else 1e-3
    if reference is None:
        reference = jnp.zeros(pose.shape[:-2] + (robot.dof,), pose.dtype)
    reference = jnp.broadcast_to(jnp.asarray(reference, pose.dtype), pose.shape[:-2] + (robot.dof,))
    lead = pose.shape[:-2]
    sols, valid = _inverse_kinematics_flat(
        robot, pose.reshape((-1, 4, 4)), reference.reshape((-1, robot.dof)), q6_default, tolerance
    )
    return sols.reshape(lead + (8, robot.dof)), valid.reshape(lead + (8,))


@compiler.jit
def _inverse_kinematics_flat(robot, pose, reference, q6_default, tolerance):
    return jax.vmap(lambda p, r: _inverse_kinematics(robot, p, r, q6_default, tolerance))(pose, reference)


def choose_goal(robot: Robot, pose, q_init, *, weights=GOAL_WEIGHTS, q6_default=0.0):
    """The IK solution of `pose` nearest to q_init in the weighted joint metric of (6-1).

    Minimises sqrt(sum_i alpha_i (q_goal,i - q_init,i)^2) over the valid solutions, each
    wrapped to q_init; alpha weighs the heavy joints more ("move the big joints little").
    Returns (q_goal (..., dof), found (...,) bool); q_goal is q_init where none is valid.
    """
    q_init = jnp.asarray(q_init)
    sols, valid = inverse_kinematics(robot, pose, reference=q_init, q6_default=q6_default)
    w = jnp.asarray(weights, sols.dtype)
    cost = jnp.sqrt(jnp.sum(w * (sols - q_init[..., None, :]) ** 2, axis=-1))  # (..., 8)
    cost = jnp.where(valid, cost, jnp.inf)
    best = jnp.argmin(cost, axis=-1)
    q_goal = jnp.take_along_axis(sols, best[..., None, None], axis=-2)[..., 0, :]
    found = jnp.any(valid, axis=-1)
    return jnp.where(found[..., None], q_goal, q_init), found
