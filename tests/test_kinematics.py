"""Kinematics against independent oracles: MuJoCo C (mj_kinematics), the thesis DH table
(Table 2-1) multiplied out in NumPy, finite differences for the Jacobian."""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import ur5jax
from ur5jax import kinematics

# Thesis Table 2-1 (m, rad): rows (a, alpha, d).  Independent of assets/ur5.xml.
THESIS_DH = [
    (0.0, math.pi / 2, 0.0892),
    (-0.425, 0.0, 0.0),
    (-0.395, 0.0, 0.0),
    (0.0, math.pi / 2, 0.1093),
    (0.0, -math.pi / 2, 0.0948),
    (0.0, 0.0, 0.0825),
]


def dh_numpy(q):
    """T_6^0 as the product of T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), thesis (2-1), (2-2)."""
    t = np.eye(4)
    frames = [t]
    for (a, alpha, d), qi in zip(THESIS_DH, q):
        ct, st, ca, sa = np.cos(qi), np.sin(qi), np.cos(alpha), np.sin(alpha)
        t = t @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])
        frames.append(t)
    return np.stack(frames)


def random_states(n, seed=0, span=math.pi):
    return np.random.default_rng(seed).uniform(-span, span, (n, 6))


def test_fk_matches_mujoco_c_and_dh_table(robot64):
    model = robot64.mj_model
    data = mujoco.MjData(model)
    q = random_states(20, span=2 * math.pi)
    frames = np.asarray(ur5jax.link_frames(robot64, q))  # (20, 7, 4, 4)
    rots, poss = (np.asarray(a) for a in ur5jax.body_poses(robot64, q))
    flange = np.asarray(ur5jax.forward_kinematics(robot64, q))
    for k in range(len(q)):
        data.qpos[:] = q[k]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(poss[k], data.xpos[1:], atol=1e-12)
        np.testing.assert_allclose(rots[k], data.xmat[1:].reshape(-1, 3, 3), atol=1e-12)
        np.testing.assert_allclose(flange[k, :3, 3], data.site_xpos[0], atol=1e-12)
        np.testing.assert_allclose(flange[k, :3, :3], data.site_xmat[0].reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(frames[k], dh_numpy(q[k]), atol=1e-12)


def test_dh_table_recovered_from_mjcf(robot64):
    expected = np.array([(a, d, alpha) for a, alpha, d in THESIS_DH])
    np.testing.assert_allclose(np.asarray(robot64.dh), expected, atol=1e-12)


def test_robots_of_one_model_share_their_traced_functions(tmp_path):
    """load_robot of the same model twice gives robots of one pytree structure (their
    MjModel is one object), so a jitted function traces once for both; an MJCF with
    another mass is another model, with its own MjModel and mass."""
    traces = []

    @jax.jit
    def reach(robot):
        traces.append(1)
        return kinematics.forward_kinematics(robot, jnp.zeros(6))

    a, b = ur5jax.load_robot(dtype=jnp.float64), ur5jax.load_robot(dtype=jnp.float64)
    assert a.mj_model is b.mj_model and a is not b
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    np.testing.assert_array_equal(np.asarray(reach(a)), np.asarray(reach(b)))
    assert len(traces) == 1
    heavier = tmp_path / "heavier.xml"
    text = (ur5jax.robot.DEFAULT_MJCF).read_text()
    assert text.count('mass="8.393"') == 1
    heavier.write_text(text.replace('mass="8.393"', 'mass="9.393"'))
    c = ur5jax.load_robot(heavier, dtype=jnp.float64)
    assert c.mj_model is not a.mj_model and c.mj_model.body_mass[2] == 9.393 and a.mj_model.body_mass[2] == 8.393
    np.testing.assert_allclose(float(c.mass[1]), 9.393)
    reach(c)
    assert len(traces) == 2
    shared = a.mj_model   # a caller that writes into the shared model does not change later robots
    try:
        shared.body_mass[2] = 99.0
        d = ur5jax.load_robot(dtype=jnp.float64)
        assert d.mj_model is not shared and float(d.mass[1]) == 8.393
    finally:
        shared.body_mass[2] = 8.393


def test_batch_shapes_and_eager_jit_vmap(robot64):
    q = random_states(12).reshape(3, 4, 6)
    eager = ur5jax.forward_kinematics(robot64, q)
    assert eager.shape == (3, 4, 4, 4)
    jitted = jax.jit(ur5jax.forward_kinematics)(robot64, q)
    mapped = jax.vmap(lambda x: ur5jax.forward_kinematics(robot64, x))(q)
    single = ur5jax.forward_kinematics(robot64, q[1, 2])
    np.testing.assert_allclose(jitted, eager, atol=1e-13)
    np.testing.assert_allclose(mapped, eager, atol=1e-13)
    np.testing.assert_allclose(single, eager[1, 2], atol=1e-13)


def test_float32_matches_float64(robot32):
    q = random_states(50, seed=3)
    t32 = np.asarray(ur5jax.forward_kinematics(robot32, jnp.asarray(q, jnp.float32)))
    assert t32.dtype == np.float32
    t64 = np.stack([dh_numpy(x)[-1] for x in q])
    np.testing.assert_allclose(t32, t64, atol=2e-6)


def test_ik_reproduces_pose_and_recovers_state(robot64):
    q = random_states(200, seed=1)
    pose = ur5jax.forward_kinematics(robot64, q)
    sols, valid = ur5jax.inverse_kinematics(robot64, pose, reference=q)
    sols, valid = np.asarray(sols), np.asarray(valid)
    assert sols.shape == (200, 8, 6) and valid.shape == (200, 8)
    assert valid.any(axis=1).all()
    back = np.asarray(ur5jax.forward_kinematics(robot64, sols))
    err = np.abs(back - np.asarray(pose)[:, None]).max(axis=(2, 3))
    assert err[valid].max() < 1e-9  # FK(IK(T)) = T for every valid solution
    # the generating state is among the solutions (wrapped to itself as reference)
    assert np.abs(sols - q[:, None]).max(axis=2).min(axis=1).max() < 1e-8
    assert (sols >= -2 * math.pi).all() and (sols <= 2 * math.pi).all()


def test_ik_eight_distinct_solutions_at_generic_pose(robot64):
    q = np.array([0.3, -1.2, 1.1, -0.7, 0.9, 0.4])
    sols, valid = ur5jax.inverse_kinematics(robot64, ur5jax.forward_kinematics(robot64, q), reference=q)
    sols, valid = np.asarray(sols), np.asarray(valid)
    assert valid.all()
    wrapped = np.mod(sols + math.pi, 2 * math.pi)  # compare modulo 2 pi
    dist = np.abs(wrapped[:, None] - wrapped[None]).max(axis=2)
    assert dist[~np.eye(8, dtype=bool)].min() > 1e-3


def test_ik_unreachable_pose_is_invalid(robot64):
    pose = np.eye(4)
    pose[:3, 3] = (2.0, 0.0, 0.5)  # 2 m away: beyond the 0.82 m + 0.19 m reach
    _, valid = ur5jax.inverse_kinematics(robot64, pose)
    assert not np.asarray(valid).any()


def test_ik_wrist_singularity_uses_default_q6(robot64):
    q = np.array([0.5, -1.0, 1.2, 0.3, 0.0, 0.7])  # q5 = 0: q4 and q6 share one axis
    pose = ur5jax.forward_kinematics(robot64, q)
    sols, valid = ur5jax.inverse_kinematics(robot64, pose, q6_default=0.25)
    sols, valid = np.asarray(sols), np.asarray(valid)
    assert valid.any()
    singular = valid & (np.abs(np.sin(sols[:, 4])) < 1e-6)
    assert singular.any()
    np.testing.assert_allclose(np.mod(sols[singular, 5] - 0.25 + math.pi, 2 * math.pi) - math.pi, 0.0, atol=1e-9)
    back = np.asarray(ur5jax.forward_kinematics(robot64, sols[valid]))
    assert np.abs(back - np.asarray(pose)).max() < 1e-9


def test_wrap_to_reference_picks_nearest_equivalent():
    q = np.array([0.1, 3.0, -3.0, 6.0, -6.0, 0.0])
    ref = np.array([6.2, -3.0, 3.2, 0.0, 0.0, -6.2])
    out = np.asarray(kinematics.wrap_to_reference(q, ref))
    turns = (out - q) / (2 * math.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-6)  # same angle modulo 2 pi
    for k in range(6):
        candidates = q[k] + 2 * math.pi * np.arange(-2, 3)
        candidates = candidates[np.abs(candidates) <= 2 * math.pi]
        assert out[k] == pytest.approx(candidates[np.argmin(np.abs(candidates - ref[k]))])


def test_choose_goal_minimises_weighted_distance(robot64):
    q_init = np.array([0.4928, -1.8067, -1.6863, 1.9222, 1.5708, 1.0780])
    q_target = np.array([1.6243, 2.2188, 0.7098, 1.7838, 1.5708, -0.0535])
    pose = ur5jax.forward_kinematics(robot64, q_target)
    goal, found = ur5jax.choose_goal(robot64, pose, q_init)
    assert bool(found)
    sols, valid = ur5jax.inverse_kinematics(robot64, pose, reference=q_init)
    w = np.array(kinematics.GOAL_WEIGHTS)
    costs = [np.sqrt(np.sum(w * (s - q_init) ** 2)) for s, v in zip(np.asarray(sols), np.asarray(valid)) if v]
    assert np.sqrt(np.sum(w * (np.asarray(goal) - q_init) ** 2)) == pytest.approx(min(costs))
    np.testing.assert_allclose(ur5jax.forward_kinematics(robot64, goal), pose, atol=1e-9)


def test_jacobian_matches_finite_differences(robot64):
    q = random_states(5, seed=7)
    jac = np.asarray(ur5jax.jacobian(robot64, q))
    eps = 1e-6
    for k in range(len(q)):
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = eps
            tp = dh_numpy(q[k] + dq)[-1]
            tm = dh_numpy(q[k] - dq)[-1]
            np.testing.assert_allclose(jac[k, :3, i], (tp[:3, 3] - tm[:3, 3]) / (2 * eps), atol=1e-8)
            # angular velocity from dR R^T (skew-symmetric)
            omega = (tp[:3, :3] - tm[:3, :3]) / (2 * eps) @ dh_numpy(q[k])[-1][:3, :3].T
            np.testing.assert_allclose(jac[k, 3:, i], [omega[2, 1], omega[0, 2], omega[1, 0]], atol=1e-8)


def test_manipulability_vanishes_at_singularity(robot64):
    generic = np.array([0.3, -1.2, 1.1, -0.7, 0.9, 0.4])
    wrist_singular = generic.copy()
    wrist_singular[4] = 0.0  # q5 = 0 aligns joints 4 and 6
    elbow_singular = generic.copy()
    elbow_singular[2] = 0.0  # arm stretched
    q = np.stack([generic, wrist_singular, elbow_singular])
    m = np.asarray(ur5jax.manipulability(robot64, q))
    assert m[0] > 1e-3
    # |det J| vanishes to float64 rounding of the 6 x 6 determinant (about 1e-17 here);
    # sqrt(det(J J^T)) left the square root of that rounding, up to 1e-9
    assert m[1] < 1e-14 and m[2] < 1e-14
    gradient = jax.grad(lambda q: jnp.sum(ur5jax.manipulability(robot64, q)))(jnp.asarray(q))
    assert bool(jnp.all(jnp.isfinite(gradient)))   # the root's derivative is unbounded at w = 0


def test_manipulability_is_yoshikawas_measure(robot64):
    """w = sqrt(det(J J^T)) (Yoshikawa 1985), which for the UR5's square J is |det J|."""
    q = np.random.default_rng(3).uniform(-np.pi, np.pi, (20, 6))
    j = np.asarray(ur5jax.jacobian(robot64, q))
    expected = np.sqrt(np.linalg.det(j @ np.swapaxes(j, -1, -2)))
    np.testing.assert_allclose(np.asarray(ur5jax.manipulability(robot64, q)), expected, rtol=1e-9)
