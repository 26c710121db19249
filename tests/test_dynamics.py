"""Inverse dynamics against MuJoCo C (mj_inverse) and against the thesis's own tables.

The second oracle rebuilds M(q) and G(q) from Table 2-1 (DH), Table 2-2 (masses, COMs)
and the inertias of (2-24) with nothing from the MJCF: tau(q, 0, qdd) = M qdd + G, with
M = sum_i m_i Jv_i^T Jv_i + Jw_i^T R_i I_i R_i^T Jw_i (thesis (2-28)) and
G = dV/dq, V = sum_i m_i g z_ci (thesis (2-29)), both by finite differences of the DH
forward kinematics.
"""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import ur5jax
from tests.test_kinematics import dh_numpy

MASS = np.array([3.7, 8.393, 2.275, 1.219, 1.219, 0.1879])
COM = np.array([(0, 0, 0), (0.2125, 0, 0.135), (0.20625, 0, 0.0175), (0, 0, -0.0025), (0, 0, -0.0025), (0, 0, -0.0175)])
INERTIA = np.array(
    [(0.0084, 0.0064, 0.0084), (0.0078, 0.21, 0.21), (0.0016, 0.0462, 0.0462), (0.0016, 0.0016, 0.0009), (0.0016, 0.0016, 0.0009), (0.0001, 0.0001, 0.0001)]
)


def com_positions(q):
    frames = dh_numpy(q)[1:]
    return np.stack([f[:3, :3] @ c + f[:3, 3] for f, c in zip(frames, COM)])


def thesis_mass_and_gravity(q, eps=1e-6):
    jv = np.zeros((6, 3, 6))
    jw = np.zeros((6, 3, 6))
    rot = dh_numpy(q)[1:, :3, :3]
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = eps
        jv[:, :, j] = (com_positions(q + dq) - com_positions(q - dq)) / (2 * eps)
        dr = (dh_numpy(q + dq)[1:, :3, :3] - dh_numpy(q - dq)[1:, :3, :3]) / (2 * eps)
        for i in range(6):
            w = dr[i] @ rot[i].T
            jw[i, :, j] = (w[2, 1], w[0, 2], w[1, 0])
    mass = sum(
        MASS[i] * jv[i].T @ jv[i] + jw[i].T @ rot[i] @ np.diag(INERTIA[i]) @ rot[i].T @ jw[i] for i in range(6)
    )
    gravity = np.array([MASS @ jv[:, 2, j] * 9.81 for j in range(6)])
    return mass, gravity


def random_motion(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-math.pi, math.pi, (n, 6)), rng.uniform(-2, 2, (n, 6)), rng.uniform(-5, 5, (n, 6))


@pytest.mark.parametrize("backend", ["rnea", "mjx"])
def test_matches_mujoco_c(robot64, backend):
    model, data = robot64.mj_model, mujoco.MjData(robot64.mj_model)
    q, qd, qdd = random_motion(64)   # the batch size of test_backends_agree_float64_and_float32: one program
    tau = np.asarray(ur5jax.inverse_dynamics(robot64, q, qd, qdd, backend=backend))
    for k in range(len(q)):
        data.qpos[:], data.qvel[:], data.qacc[:] = q[k], qd[k], qdd[k]
        mujoco.mj_inverse(model, data)
        np.testing.assert_allclose(tau[k], data.qfrc_inverse, atol=1e-9)


def test_mjcf_reproduces_thesis_tables(robot64):
    q, _, qdd = random_motion(4, seed=5)
    tau = np.asarray(ur5jax.inverse_dynamics(robot64, q, np.zeros_like(q), qdd))
    for k in range(len(q)):
        mass, gravity = thesis_mass_and_gravity(q[k])
        np.testing.assert_allclose(tau[k], mass @ qdd[k] + gravity, atol=1e-6)


def test_backends_agree_float64_and_float32(robot64, robot32):
    q, qd, qdd = random_motion(64, seed=2)
    rnea64 = np.asarray(ur5jax.inverse_dynamics(robot64, q, qd, qdd))
    mjx64 = np.asarray(ur5jax.inverse_dynamics(robot64, q, qd, qdd, backend="mjx"))
    np.testing.assert_allclose(rnea64, mjx64, atol=1e-9)
    args32 = [jnp.asarray(a, jnp.float32) for a in (q, qd, qdd)]
    rnea32 = np.asarray(ur5jax.inverse_dynamics(robot32, *args32))
    assert rnea32.dtype == np.float32
    scale = np.abs(rnea64).max()
    assert np.abs(rnea32 - rnea64).max() <= 1e-3 * scale  # SPEC.md section 4: 1e-3 relative
    mjx32 = np.asarray(ur5jax.inverse_dynamics(robot32, *args32, backend="mjx"))
    assert np.abs(mjx32 - rnea64).max() <= 1e-3 * scale


def test_static_torque_is_gravity_only(robot64):
    # arm stretched horizontally along x: joint 2 holds the whole arm, joint 1 holds nothing
    q = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    tau = np.asarray(ur5jax.inverse_dynamics(robot64, q, np.zeros(6), np.zeros(6)))
    assert abs(tau[0]) < 1e-12
    _, gravity = thesis_mass_and_gravity(q)
    np.testing.assert_allclose(tau, gravity, atol=1e-6)
    assert abs(tau[1]) > 30.0  # about 9.81 * (8.393 * 0.2125 + ...) N m


def test_eager_jit_vmap_and_shapes(robot64):
    q, qd, qdd = (a.reshape(2, 4, 6) for a in random_motion(8, seed=9))
    eager = ur5jax.inverse_dynamics(robot64, q, qd, qdd)
    assert eager.shape == (2, 4, 6)
    jitted = jax.jit(ur5jax.inverse_dynamics, static_argnames="backend")(robot64, q, qd, qdd)
    mapped = jax.vmap(lambda a, b, c: ur5jax.inverse_dynamics(robot64, a, b, c))(q, qd, qdd)
    np.testing.assert_allclose(jitted, eager, atol=1e-12)
    np.testing.assert_allclose(mapped, eager, atol=1e-12)


def test_differentiable(robot64):
    q, qd, qdd = (a[0] for a in random_motion(1, seed=4))
    grad = jax.grad(lambda x: jnp.sum(ur5jax.inverse_dynamics(robot64, x, qd, qdd) ** 2))(jnp.asarray(q))
    eps = 1e-6
    f = lambda x: float(np.sum(np.asarray(ur5jax.inverse_dynamics(robot64, x, qd, qdd)) ** 2))
    fd = np.array([(f(q + eps * e) - f(q - eps * e)) / (2 * eps) for e in np.eye(6)])
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6)


def test_unknown_backend_is_rejected(robot64):
    with pytest.raises(ValueError, match="unknown dynamics backend"):
        ur5jax.inverse_dynamics(robot64, np.zeros(6), np.zeros(6), np.zeros(6), backend="lagrange")
