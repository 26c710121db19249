"""Tests of ur5jax.hrrt: the goal-attracted RRT of thesis (6-2) / Table 6-2.

Oracle: MuJoCo C (mj_kinematics) places the MJCF capsule geoms and NumPy measures their
distance to the spheres and the floor, on edges interpolated 20 times finer than the
planner's resolution.  Nothing of ur5jax's kinematics or collision code is used by it.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ur5jax import hrrt
from ur5jax.scene import load_scene, make_scene, state_clearance

FINER = 20  # oracle interpolation, times finer than config.resolution
N_WAYPOINTS = 9
CONFIG = hrrt.HRRTConfig(max_nodes=512, max_iterations=1500, shortcut_iterations=32)


# ---------------------------------------------------------------------------- oracle


def oracle_clearance(robot, scene, states):
    """Clearance (m) of joint states (S, 6): min of capsule-sphere distance and floor height.

    MuJoCo C kinematics of the MJCF capsule geoms, NumPy point-segment distances.
    """
    model = robot.mj_model
    data = mujoco.MjData(model)
    capsules = np.nonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE)[0]
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in capsules]
    exempt = np.array([n.endswith("_floor_exempt") for n in names])
    radius = model.geom_size[capsules, 0]  # (C,)
    half = model.geom_size[capsules, 1]  # (C,)
    keep = np.asarray(scene.mask)
    centres = np.asarray(scene.centres, float)[keep]  # (M, 3)
    radii = np.asarray(scene.radii, float)[keep]  # (M,)
    ends_a, ends_b = [], []
    for q in np.asarray(states, float):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        axis = data.geom_xmat[capsules].reshape(-1, 3, 3)[:, :, 2] * half[:, None]  # (C, 3)
        ends_a.append(data.geom_xpos[capsules] - axis)
        ends_b.append(data.geom_xpos[capsules] + axis)
    a, b = np.array(ends_a), np.array(ends_b)  # (S, C, 3)
    ab = b - a
    rel = centres[None, None] - a[:, :, None]  # (S, C, M, 3)
    t = np.clip(np.einsum("scmk,sck->scm", rel, ab) / np.einsum("sck,sck->sc", ab, ab)[:, :, None], 0, 1)
    closest = a[:, :, None] + t[..., None] * ab[:, :, None]
    gap = np.linalg.norm(centres[None, None] - closest, axis=-1) - radii[None, None] - radius[None, :, None]
    height = np.minimum(a[..., 2], b[..., 2]) - radius[None] - float(scene.floor_height)  # (S, C)
    height = np.where(exempt[None], np.inf, height)
    return np.minimum(gap.reshape(len(a), -1).min(axis=1, initial=np.inf), height.min(axis=1))


def dense_states(path, resolution):
    """States along the polyline path (n, 6), at most resolution / FINER rad apart."""
    pieces = [path[:1]]
    for q_a, q_b in zip(path[:-1], path[1:]):
        n = max(1, math.ceil(FINER * np.linalg.norm(q_b - q_a) / resolution))
        s = np.linspace(0.0, 1.0, n + 1)[1:, None]
        pieces.append(q_a + s * (q_b - q_a))
    return np.concatenate(pieces)


def trimmed(buffer, t):
    """Path t of a batched PathBuffer as (n, 6) NumPy."""
    return np.asarray(buffer.points[t, : int(buffer.n_points[t])], float)


def arc_positions(path, points):
    """Arc length along path (n, 6) of each of points (N, 6), and its distance to the path."""
    seg = np.diff(path, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    start = np.concatenate([[0.0], np.cumsum(seg_len)])
    arcs, gaps = [], []
    for p in points:
        t = np.clip(np.einsum("kj,kj->k", p - path[:-1], seg) / np.maximum(seg_len**2, 1e-300), 0, 1)
        foot = path[:-1] + t[:, None] * seg
        dist = np.linalg.norm(p - foot, axis=1)
        k = int(np.argmin(dist))
        arcs.append(start[k] + t[k] * seg_len[k])
        gaps.append(dist[k])
    return np.array(arcs), np.array(gaps), start[-1]


# ---------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def thesis64(robot64):
    return load_scene(robot64, "thesis")


@pytest.fixture(scope="module")
def thesis_plans(robot64, thesis64):
    keys = jax.random.split(jax.random.key(7), 8)  # as plan(seed=7, n_trees=8) splits them
    return jax.device_get(hrrt.plan_batch(robot64, thesis64, keys, CONFIG, N_WAYPOINTS))


def walled_scene(robot):
    """Start and goal on either side (joint 1 = -1.5 / +1.5 rad) of a sphere that sits where
    the shoulder offset is at joint 1 = 0: that link moves with joint 1 only, so every path
    between them collides (the goal is walled off), while start and goal are free."""
    shoulder_tip = [0.0, -0.135, 0.0892]  # shoulder_offset end at q1 = 0, m (assets/ur5.xml)
    pose = [-math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0]
    data = {
        "name": "walled",
        "start": {"q": [-1.5, *pose]},
        "goal": {"q": [1.5, *pose]},
        "obstacles": [{"name": "wall", "spheres": [[*shoulder_tip, 0.05]]}],
    }
    return make_scene(robot, data, source="walled")  # validates: start and goal are free


# ---------------------------------------------------------------------------- pieces


def test_steer_is_equation_6_2(robot64):
    rng = np.random.default_rng(0)
    q_near, q_rand, q_goal = rng.uniform(-2, 2, (3, 6))
    lower, upper = np.asarray(robot64.joint_lower), np.asarray(robot64.joint_upper)
    for normalize in (False, True):
        config = hrrt.HRRTConfig(step=0.3, attraction=0.7, normalize_step=normalize)
        u = (q_rand - q_near) / np.linalg.norm(q_rand - q_near)
        g = (q_goal - q_near) / np.linalg.norm(q_goal - q_near)
        direction = u + 0.7 * g
        if normalize:
            direction /= np.linalg.norm(direction)
        got = np.asarray(hrrt.steer(*map(jnp.asarray, (q_near, q_rand, q_goal)), config, lower, upper))
        np.testing.assert_allclose(got, q_near + 0.3 * direction, rtol=1e-12, atol=1e-12)
        assert np.linalg.norm(got - q_near) <= config.max_step_length + 1e-12


def test_joint_reach_bounds_link_motion(robot64):
    """|dp| <= sum_i R_i |dq_i| for every capsule end point (MuJoCo C positions)."""
    model, data = robot64.mj_model, mujoco.MjData(robot64.mj_model)
    capsules = np.nonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE)[0]
    half = model.geom_size[capsules, 1][:, None]
    reach = np.asarray(hrrt.joint_reach(robot64))

    def ends(q):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        axis = data.geom_xmat[capsules].reshape(-1, 3, 3)[:, :, 2] * half
        return np.concatenate([data.geom_xpos[capsules] - axis, data.geom_xpos[capsules] + axis])

    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(300):
        q = rng.uniform(-math.pi, math.pi, 6)
        dq = rng.normal(size=6) * rng.uniform(0.001, 0.5)
        moved = np.linalg.norm(ends(q + dq) - ends(q), axis=1).max()
        bound = reach @ np.abs(dq)
        assert moved <= bound + 1e-12
        worst = max(worst, moved / bound)
    assert worst > 0.5  # the bound is not vacuous


def test_certified_edge_catches_what_sampling_misses(robot64, thesis64):
    """A small sphere hit only halfway along an edge checked at its two end states."""
    q_a = np.asarray(thesis64.q_start, float)
    q_b = q_a + np.array([0.0, 0.8, 0.0, 0.0, 0.0, 0.0])  # the shoulder sweeps the flange ~0.5 m
    q_mid = 0.5 * (q_a + q_b)
    data = mujoco.MjData(robot64.mj_model)
    data.qpos[:] = q_mid
    mujoco.mj_kinematics(robot64.mj_model, data)
    tip = data.site_xpos[mujoco.mj_name2id(robot64.mj_model, mujoco.mjtObj.mjOBJ_SITE, "flange")]
    scene = dataclasses.replace(
        thesis64,
        centres=jnp.asarray(tip[None], jnp.float64),
        radii=jnp.asarray([0.02]),
        mask=jnp.asarray([True]),
    )
    ends = oracle_clearance(robot64, scene, np.stack([q_a, q_b]))
    assert np.all(ends > 0) and oracle_clearance(robot64, scene, q_mid[None])[0] < 0
    edge = lambda certified: bool(hrrt.edge_is_free(robot64, scene, jnp.asarray(q_a), jnp.asarray(q_b), 1, certified=certified))
    assert edge(False)  # sampling only the end states misses the sphere
    assert not edge(True)


def test_certified_edges_are_free_on_dense_check(robot64, thesis64):
    rng = np.random.default_rng(2)
    q_a = np.asarray(thesis64.q_start) + rng.uniform(-1.5, 1.5, (200, 6))
    q_b = q_a + rng.normal(size=(200, 6)) * 0.25
    free = np.asarray(
        jax.jit(jax.vmap(lambda a, b: hrrt.edge_is_free(robot64, thesis64, a, b, 4)))(q_a, q_b)
    )
    assert 20 <= free.sum() < 200  # some edges pass, some do not
    for a, b in zip(q_a[free], q_b[free]):
        states = dense_states(np.stack([a, b]), np.linalg.norm(b - a) / 4)  # the check's spacing
        assert oracle_clearance(robot64, thesis64, states).min() >= 0


def test_resample_on_a_padded_polyline():
    path = np.array([[0.0] * 6, [1.0, 0, 0, 0, 0, 0], [1.0, 2.0, 0, 0, 0, 0], [1.0, 2.0, 0, 0, 0, 0]])
    got = np.asarray(hrrt.resample(jnp.asarray(path), 5))  # length 3, spacing 0.5
    expected = np.array([[0.5, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0], [1, 0.5, 0, 0, 0, 0], [1, 1, 0, 0, 0, 0], [1, 1.5, 0, 0, 0, 0]])
    np.testing.assert_allclose(got, expected, atol=1e-12)


# ---------------------------------------------------------------------------- trees


def test_paths_start_and_end_at_the_task(thesis_plans, thesis64):
    trees = thesis_plans.trees
    assert trees.success.any()
    for t in np.nonzero(trees.success)[0]:
        for buffer in (thesis_plans.raw, thesis_plans.shortened):
            path = trimmed(buffer, t)
            np.testing.assert_array_equal(path[0], np.asarray(thesis64.q_start))
            np.testing.assert_array_equal(path[-1], np.asarray(thesis64.q_goal))
        raw = trimmed(thesis_plans.raw, t)
        steps = np.linalg.norm(np.diff(raw, axis=0), axis=1)
        assert np.all(steps[:-1] <= CONFIG.max_step_length + 1e-12)  # tree edges, (6-2)
        assert steps[-1] <= CONFIG.step + 1e-12  # the goal join, Table 6-2 step 8
        assert thesis_plans.shortened.length[t] <= thesis_plans.raw.length[t] + 1e-12
        np.testing.assert_allclose(thesis_plans.raw.length[t], steps.sum(), rtol=1e-12)
        # the parents form a chain to the root
        n = int(trees.n_nodes[t])
        assert trees.parents[t, 0] == -1 and np.all(trees.parents[t, 1:n] < np.arange(1, n))


def test_every_edge_is_collision_free_on_a_dense_check(robot64, thesis64, thesis_plans):
    for t in np.nonzero(thesis_plans.trees.success)[0]:
        for buffer in (thesis_plans.raw, thesis_plans.shortened):
            states = dense_states(trimmed(buffer, t), CONFIG.resolution)
            assert oracle_clearance(robot64, thesis64, states).min() >= 0


def test_waypoints_are_evenly_spaced_in_arc_length(thesis_plans):
    for t in np.nonzero(thesis_plans.trees.success)[0]:
        path = trimmed(thesis_plans.shortened, t)
        arcs, gaps, total = arc_positions(path, np.asarray(thesis_plans.waypoints[t]))
        assert gaps.max() < 1e-9  # on the path
        np.testing.assert_allclose(arcs, total * np.arange(1, N_WAYPOINTS + 1) / (N_WAYPOINTS + 1), atol=1e-9)


def test_deterministic_for_a_seed(robot64, thesis64, thesis_plans):
    run = lambda seed: hrrt.plan(robot64, thesis64, n_trees=8, seed=seed, config=CONFIG, n_waypoints=N_WAYPOINTS)
    first, again, other = run(7), run(7), run(8)
    np.testing.assert_array_equal(first.raw_length, thesis_plans.raw.length)  # plan == plan_batch
    np.testing.assert_array_equal(first.waypoints, again.waypoints)
    np.testing.assert_array_equal(first.length, again.length)
    assert not np.array_equal(first.raw_length, other.raw_length)


@pytest.mark.parametrize("name, n_trees", [("thesis", 12), ("shelf", 16), ("narrow_gap", 12)])
def test_shipped_scenes_are_solved_float32(robot32, name, n_trees):
    scene = load_scene(robot32, name)
    result = hrrt.plan(robot32, scene, n_trees=n_trees, seed=0)
    assert result.success_rate > 0 and result.success[result.best_tree]
    assert result.waypoints.shape == (27, 6) and result.waypoints.dtype == np.float32
    assert np.isfinite(result.length[result.success]).all() and np.isinf(result.length[~result.success]).all()
    clearance = oracle_clearance(robot32, scene, dense_states(result.path.astype(float), result.config.resolution))
    assert clearance.min() >= 0
    assert result.message.startswith(f"HRRT: {int(result.success.sum())}/{n_trees} trees")


# ---------------------------------------------------------------------------- failure


def test_full_buffer_is_reported(robot64, thesis64):
    """4.95 rad to go with edges of at most 0.3 rad needs 17 edges; 7 nodes cannot hold them."""
    config = dataclasses.replace(CONFIG, max_nodes=8)
    trees = hrrt.plan_batch(robot64, thesis64, jax.random.split(jax.random.key(0), 4), config, 27).trees
    assert not np.asarray(trees.success).any()
    assert np.all(np.asarray(trees.reason) == hrrt.Reason.BUFFER_FULL)
    assert np.all(np.asarray(trees.n_nodes) == 7)
    with pytest.raises(hrrt.HRRTError, match="filled the node buffer \\(max_nodes=8\\)") as error:
        hrrt.plan(robot64, thesis64, n_trees=4, config=config)
    assert "\n" not in str(error.value)


def test_walled_off_goal_is_reported(robot64):
    scene = walled_scene(robot64)
    # the premise: joint 1 = 0 collides whatever the other joints do
    others = np.random.default_rng(3).uniform(-math.pi, math.pi, (50, 6))
    others[:, 0] = 0.0
    assert np.all(np.asarray(state_clearance(robot64, scene, others)[0]) < 0)
    config = dataclasses.replace(CONFIG, max_iterations=300)
    with pytest.raises(hrrt.HRRTError, match="no tree reached the goal.*8 hit the iteration cap") as error:
        hrrt.plan(robot64, scene, n_trees=8, config=config, n_waypoints=N_WAYPOINTS)
    assert "\n" not in str(error.value)
    trees = hrrt.plan_batch(robot64, scene, jax.random.split(jax.random.key(0), 8), config, N_WAYPOINTS).trees
    assert np.all(np.asarray(trees.reason) == hrrt.Reason.ITERATION_CAP)
    assert np.all(np.asarray(trees.iterations) == 300)


def test_one_tree_kernel_matches_the_batched_loop(robot64, thesis64):
    config = dataclasses.replace(CONFIG, max_nodes=64, max_iterations=200)
    keys = jax.random.split(jax.random.key(5), 3)
    batched = jax.jit(lambda k: hrrt.grow_trees(robot64, thesis64, k, config))(keys)
    one = jax.jit(lambda k: hrrt.grow_tree(robot64, thesis64, k, config))
    for t in range(3):
        tree = one(keys[t])
        # same decisions; coordinates agree to rounding (the two loops vectorise differently)
        np.testing.assert_allclose(tree.nodes, batched.nodes[t], rtol=0, atol=1e-12)
        for field in ("parents", "n_nodes", "iterations", "success", "reason"):
            np.testing.assert_array_equal(getattr(tree, field), getattr(batched, field)[t])
    assert len(set(np.asarray(batched.iterations).tolist())) > 1  # the trees stop at different times
