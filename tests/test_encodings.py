"""Tests of ur5jax.encodings: layouts, bounds, round trips, batching over scenes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ur5jax import encodings

# SPEC 9: the thesis scene.
Q_START = np.array([0.4928, -1.8067, -1.6863, 1.9222, 1.5708, 1.0780])
Q_GOAL = np.array([1.6243, 2.2188, 0.7098, 1.7838, 1.5708, -0.0535])
N = 5


def fixed_path(seed=0, n=N):
    return np.random.default_rng(seed).uniform(-2.0, 2.0, (n, 6))


def build(name, n=N, **kwargs):
    if name == "two_layer":
        kwargs.setdefault("fixed_waypoints", fixed_path(n=n))
    return encodings.make_encoding(name, n, Q_START, Q_GOAL, **kwargs)


def random_path(seed, n=N):
    """A path through the encoding's start and goal, with moderate increments."""
    rng = np.random.default_rng(seed)
    inner = Q_START + np.cumsum(rng.uniform(-0.4, 0.4, (n, 6)), axis=0)
    return np.vstack([Q_START, inner, Q_GOAL]), rng.uniform(0.05, 1.5, n + 1)


@pytest.mark.parametrize(
    "name, n_variables", [("direct", 6 * N + N + 1), ("incremental", 6 * N + N + 1), ("two_layer", N + 1)]
)
def test_bounds_layout(name, n_variables):
    encoding = build(name, h_min=0.02, h_max=1.5)
    assert encoding.n_variables == n_variables
    assert encoding.lower.shape == encoding.upper.shape == (n_variables,)
    np.testing.assert_allclose(encoding.lower[-(N + 1) :], 0.02)
    np.testing.assert_allclose(encoding.upper[-(N + 1) :], 1.5)
    head_lower, head_upper = encoding.lower[: -(N + 1)], encoding.upper[: -(N + 1)]
    if name == "direct":
        np.testing.assert_allclose(head_lower, -2 * np.pi, rtol=1e-6)
        np.testing.assert_allclose(head_upper, 2 * np.pi, rtol=1e-6)
    elif name == "incremental":
        np.testing.assert_allclose(head_lower, -0.5)
        np.testing.assert_allclose(head_upper, 0.5)
    else:
        assert head_lower.shape == (0,)


def test_per_joint_bounds_are_waypoint_major():
    q_upper = np.arange(1.0, 7.0)
    encoding = build("direct", q_lower=-q_upper, q_upper=q_upper)
    np.testing.assert_allclose(encoding.upper[: 6 * N].reshape(N, 6), np.tile(q_upper, (N, 1)))
    dq_max = np.linspace(0.1, 0.6, 6)
    incremental = build("incremental", dq_max=dq_max)
    np.testing.assert_allclose(incremental.lower[: 6 * N].reshape(N, 6), np.tile(-dq_max, (N, 1)), rtol=1e-6)


@pytest.mark.parametrize("name", encodings.ENCODINGS)
def test_decode_encode_round_trip(name):
    encoding = build(name)
    waypoints, intervals = random_path(1)
    if name == "two_layer":
        waypoints[1:-1] = encoding.fixed_waypoints
    x = encodings.encode(encoding, waypoints, intervals)
    assert x.shape == (encoding.n_variables,)
    decoded_waypoints, decoded_intervals = encodings.decode(encoding, x)
    np.testing.assert_allclose(decoded_waypoints, waypoints, atol=1e-5)
    np.testing.assert_allclose(decoded_intervals, intervals, rtol=1e-6)
    # And the other way: any x comes back unchanged.
    x = np.random.default_rng(2).uniform(encoding.lower, encoding.upper)
    np.testing.assert_allclose(encodings.encode(encoding, *encodings.decode(encoding, x)), x, atol=1e-5)


def test_direct_layout():
    encoding = build("direct")
    x = np.arange(encoding.n_variables, dtype=np.float32)
    waypoints, intervals = encodings.decode(encoding, x)
    np.testing.assert_array_equal(waypoints[1:-1], x[: 6 * N].reshape(N, 6))
    np.testing.assert_array_equal(intervals, x[6 * N :])
    assert isinstance(intervals, jax.Array) and isinstance(waypoints, jax.Array)
    np.testing.assert_allclose(waypoints[0], Q_START, rtol=1e-6)
    np.testing.assert_allclose(waypoints[-1], Q_GOAL, rtol=1e-6)


def test_incremental_is_cumulative_and_ends_at_the_goal():
    encoding = build("incremental")
    rng = np.random.default_rng(3)
    increments = rng.uniform(-0.5, 0.5, (N, 6))
    x = np.concatenate([increments.ravel(), np.full(N + 1, 0.3)])
    waypoints, _ = encodings.decode(encoding, x)
    expected = [Q_START]
    for dq in increments:  # q^k = q^{k-1} + dq^k, one step at a time
        expected.append(expected[-1] + dq)
    np.testing.assert_allclose(waypoints[:-1], np.array(expected), atol=1e-5)
    np.testing.assert_allclose(waypoints[-1], Q_GOAL, rtol=1e-6)  # last segment runs to the goal

    # Changing dq^2 moves q^2..q^N by the same amount and leaves q^0, q^1 and the goal.
    bumped = x.copy()
    bumped[6 * 1 + 4] += 0.25  # dq^2, joint 5
    moved, _ = encodings.decode(encoding, bumped)
    shift = np.asarray(moved - waypoints)
    np.testing.assert_allclose(shift[:2], 0.0, atol=1e-7)
    np.testing.assert_allclose(shift[2:-1, 4], 0.25, rtol=1e-5)
    np.testing.assert_allclose(np.delete(shift[2:-1], 4, axis=1), 0.0, atol=1e-7)
    np.testing.assert_allclose(shift[-1], 0.0, atol=1e-7)


def test_two_layer_uses_the_fixed_waypoints():
    encoding = build("two_layer")
    waypoints, intervals = encodings.decode(encoding, np.full(N + 1, 0.4))
    np.testing.assert_allclose(waypoints[1:-1], fixed_path(), rtol=1e-6)
    np.testing.assert_allclose(intervals, 0.4, rtol=1e-6)
    np.testing.assert_allclose(encodings.encode(encoding, None, intervals), intervals)


def test_straight_line_and_initial_guess():
    n = 9  # steps of at most 4.03 / 10 rad: inside the default dq_max = 0.5
    waypoints, intervals = encodings.straight_line(Q_START, Q_GOAL, n, 3.0)
    assert waypoints.shape == (n + 2, 6) and intervals.shape == (n + 1,)
    np.testing.assert_allclose(np.diff(waypoints, axis=0), np.tile((Q_GOAL - Q_START) / (n + 1), (n + 1, 1)), atol=1e-6)
    np.testing.assert_allclose(intervals, 0.3, rtol=1e-6)
    for name in ("direct", "incremental"):
        encoding = build(name, n=n)
        x = encodings.initial_guess(encoding, 3.0)
        assert np.all(x >= encoding.lower) and np.all(x <= encoding.upper)
        decoded, h = encodings.decode(encoding, x)
        np.testing.assert_allclose(decoded, waypoints, atol=1e-5)
        np.testing.assert_allclose(h, intervals, rtol=1e-6)


def test_initial_guess_two_layer_runs_at_constant_joint_speed_and_is_clipped():
    encoding = build("two_layer", h_min=0.01, h_max=2.0)
    x = encodings.initial_guess(encoding, 6.0)
    waypoints = np.vstack([Q_START, fixed_path(), Q_GOAL])
    lengths = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    want = np.clip(6.0 * lengths / lengths.sum(), 0.01, 2.0)
    np.testing.assert_allclose(x, want, rtol=1e-5)
    short = encodings.initial_guess(encoding, 0.001)  # everything below h_min
    np.testing.assert_allclose(short, 0.01, rtol=1e-6)


def test_incremental_initial_guess_is_clipped_to_dq_max():
    encoding = build("incremental", n=1)  # two big steps: the straight line needs |dq| up to 2.0
    x = encodings.initial_guess(encoding, 2.0)
    np.testing.assert_allclose(x[:6], np.clip((Q_GOAL - Q_START) / 2, -0.5, 0.5), rtol=1e-6)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("name", encodings.ENCODINGS)
def test_dtype_follows_the_scene(name, dtype):
    fixed = fixed_path().astype(dtype) if name == "two_layer" else None
    encoding = encodings.make_encoding(name, N, Q_START.astype(dtype), Q_GOAL.astype(dtype), fixed_waypoints=fixed)
    for leaf in jax.tree.leaves(encoding):
        assert leaf.dtype == dtype
    x = encodings.initial_guess(encoding, 2.0)
    waypoints, intervals = encodings.decode(encoding, x)
    assert x.dtype == waypoints.dtype == intervals.dtype == dtype


@pytest.mark.parametrize("name", encodings.ENCODINGS)
def test_jit_and_vmap_over_population(name):
    encoding = build(name)
    population = np.random.default_rng(4).uniform(encoding.lower, encoding.upper, (7, encoding.n_variables))
    population = population.astype(np.float32)
    waypoints, intervals = jax.jit(jax.vmap(encodings.decode, in_axes=(None, 0)))(encoding, population)
    assert waypoints.shape == (7, N + 2, 6) and intervals.shape == (7, N + 1)
    for i in range(7):
        w, h = encodings.decode(encoding, population[i])
        np.testing.assert_allclose(waypoints[i], w, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(intervals[i], h, rtol=1e-6)


def test_vmap_over_a_batch_of_scenes_without_recompiling():
    scenes = []
    for seed in range(3):
        rng = np.random.default_rng(10 + seed)
        scenes.append(
            encodings.make_encoding(
                "two_layer", N, rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6), fixed_waypoints=rng.uniform(-1, 1, (N, 6))
            )
        )
    stacked = jax.tree.map(lambda *leaves: jnp.stack(leaves), *scenes)
    assert stacked.q_start.shape == (3, 6) and stacked.fixed_waypoints.shape == (3, N, 6)
    x = np.random.default_rng(5).uniform(0.01, 2.0, (3, N + 1)).astype(np.float32)

    traces = []

    def decode_counted(encoding, x):
        traces.append(1)
        return encodings.decode(encoding, x)

    batched = jax.jit(jax.vmap(decode_counted))
    waypoints, _ = batched(stacked, x)
    for i, scene in enumerate(scenes):
        np.testing.assert_allclose(waypoints[i], encodings.decode(scene, x[i])[0], rtol=1e-6)
    # Another batch of scenes of the same shape reuses the compiled function.
    shifted = jax.tree.map(lambda leaf: leaf + 1.0, stacked)
    waypoints_shifted, _ = batched(shifted, x)
    np.testing.assert_allclose(waypoints_shifted, waypoints + 1.0, rtol=1e-6)
    assert len(traces) == 1


@pytest.mark.parametrize(
    "name, kwargs, message",
    [
        ("spiral", {}, "unknown encoding"),
        ("direct", {"fixed_waypoints": np.zeros((N, 6))}, "only for two_layer"),
        ("two_layer", {"fixed_waypoints": np.zeros((N + 1, 6))}, "fixed_waypoints must have shape"),
        ("direct", {"h_min": 0.0}, "h_min"),
        ("direct", {"h_min": 3.0}, "h_min"),
        ("direct", {"q_lower": 1.0, "q_upper": 1.0}, "empty"),
        ("incremental", {"dq_max": -0.1}, "empty"),
    ],
)
def test_rejects_bad_configuration(name, kwargs, message):
    with pytest.raises(ValueError, match=message):
        encodings.make_encoding(name, N, Q_START, Q_GOAL, **kwargs)


def test_two_layer_requires_fixed_waypoints():
    with pytest.raises(ValueError, match="needs fixed_waypoints"):
        encodings.make_encoding("two_layer", N, Q_START, Q_GOAL)


def test_rejects_wrong_vector_length():
    encoding = build("direct")
    with pytest.raises(ValueError, match="shape"):
        encodings.decode(encoding, jnp.zeros(encoding.n_variables - 1))
    with pytest.raises(ValueError, match="intervals"):
        encodings.encode(encoding, random_path(0)[0], jnp.zeros(N))
