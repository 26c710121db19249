"""ur5jax.metrics against brute-force oracles."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ur5jax.metrics import hypervolume, igd


def brute_force_hypervolume(front, reference):
    """Area of the union of boxes [p, r] by exact cell counting on the grid of all
    coordinates (coordinate compression): a cell is covered iff some point is <=
    its lower-left corner."""
    front = np.asarray(front, np.float64)
    xs = np.unique(np.concatenate([np.minimum(front[:, 0], reference[0]), [reference[0]]]))
    ys = np.unique(np.concatenate([np.minimum(front[:, 1], reference[1]), [reference[1]]]))
    area = 0.0
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            if np.any((front[:, 0] <= xs[i]) & (front[:, 1] <= ys[j])):
                area += (xs[i + 1] - xs[i]) * (ys[j + 1] - ys[j])
    return area


def random_front(rng, k):
    """Points with dominated ones, duplicates, ties and points beyond the reference."""
    points = rng.uniform(-0.5, 1.5, size=(k, 2))
    points[: k // 4] = np.round(points[: k // 4], 1)                          # ties
    points[-2:] = points[:2]                                                   # duplicates
    return points


def test_hypervolume_matches_brute_force_numpy_and_jax():
    rng = np.random.default_rng(0)
    jitted = jax.jit(hypervolume)           # one shape for every trial: one compilation
    for trial in range(25):
        front = random_front(rng, 24)
        reference = rng.uniform(0.0, 1.6, size=2)
        expected = brute_force_hypervolume(front, reference)
        assert hypervolume(front, reference) == pytest.approx(expected, rel=1e-12, abs=1e-12)
        value = jitted(jnp.asarray(front, jnp.float32), jnp.asarray(reference, jnp.float32))
        assert isinstance(value, jax.Array)
        # float32 inputs: coordinates carry ~1e-7 relative error, areas ~1e-6.
        assert float(value) == pytest.approx(expected, rel=1e-5, abs=1e-6)
    for k in (1, 2, 7):                     # small fronts, numpy path
        front = random_front(rng, k)
        assert hypervolume(front, [1.0, 1.0]) == pytest.approx(
            brute_force_hypervolume(front, [1.0, 1.0]), rel=1e-12, abs=1e-12)


def test_hypervolume_known_values_and_edge_cases():
    front = np.array([[1.0, 3.0], [2.0, 2.0], [3.0, 1.0]])
    assert hypervolume(front, [4.0, 4.0]) == pytest.approx(6.0)                # 3 + 2 + 1
    assert hypervolume(front[::-1], [4.0, 4.0]) == pytest.approx(6.0)          # order-free
    assert hypervolume(front, [2.5, 2.5]) == pytest.approx(0.25)               # only (2, 2)
    assert hypervolume(front, [0.5, 10.0]) == 0.0                              # nothing dominates r
    assert hypervolume(np.zeros((0, 2)), [1.0, 1.0]) == 0.0
    assert hypervolume(np.array([[0.0, 0.0], [np.nan, -5.0]]), [1.0, 1.0]) == pytest.approx(1.0)
    assert hypervolume(np.array([[0.25], [0.5]]), [1.0]) == pytest.approx(0.75)   # 1-D
    with pytest.raises(ValueError):
        hypervolume(np.zeros((3, 3)), np.ones(3))


def test_hypervolume_mask_and_jit():
    rng = np.random.default_rng(1)
    front = random_front(rng, 20)
    mask = rng.uniform(size=20) < 0.5
    reference = np.array([1.2, 1.3])
    assert hypervolume(front, reference, mask) == pytest.approx(
        brute_force_hypervolume(front[mask], reference), rel=1e-12)
    jitted = jax.jit(hypervolume)(jnp.asarray(front), jnp.asarray(reference), jnp.asarray(mask))
    assert float(jitted) == pytest.approx(hypervolume(front[mask], reference), rel=1e-5)
    batched = jax.vmap(hypervolume, in_axes=(0, None))(jnp.stack([front, front + 0.1]), reference)
    assert batched.shape == (2,)
    assert float(batched[1]) == pytest.approx(brute_force_hypervolume(front + 0.1, reference), rel=1e-5)


def test_igd_matches_naive_loop():
    rng = np.random.default_rng(2)
    front = rng.uniform(size=(15, 2))
    reference = rng.uniform(size=(40, 2))
    expected = np.mean([min(np.linalg.norm(r - p) for p in front) for r in reference])
    assert igd(front, reference) == pytest.approx(expected, rel=1e-12)
    assert float(igd(jnp.asarray(front), jnp.asarray(reference))) == pytest.approx(expected, rel=1e-5)
    mask = np.arange(15) % 3 == 0
    assert igd(front, reference, mask) == pytest.approx(igd(front[mask], reference), rel=1e-12)
    assert igd(reference, reference) == 0.0
    assert igd(np.zeros((0, 2)), reference) == float("inf")
