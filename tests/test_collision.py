"""Tests of ur5jax.collision against brute-force distances and named edge cases."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ur5jax import collision


# float64 comes from tests/conftest.py (jax_enable_x64 for the whole session); the
# float32 cases pass float32 arrays explicitly.


distance = jax.jit(collision.capsule_sphere_distance)
grad_all = jax.jit(jax.grad(collision.capsule_sphere_distance, argnums=(0, 1, 2, 3, 4)))

BRUTE_FORCE_SAMPLES = 20_001


def brute_force_distance(a, b, r_link, centre, r_sphere):
    """min over a dense sampling of the segment of |c - p| - radii (NumPy, float64)."""
    s = np.linspace(0.0, 1.0, BRUTE_FORCE_SAMPLES)[:, None]
    points = a + s * (b - a)  # (n, 3)
    return np.min(np.linalg.norm(centre - points, axis=1)) - r_sphere - r_link


def random_pairs(seed, count):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1, 1, (count, 3))
    b = a + rng.normal(scale=0.5, size=(count, 3))
    centre = rng.uniform(-1.5, 1.5, (count, 3))
    return a, b, rng.uniform(0.02, 0.1, count), centre, rng.uniform(0.05, 0.4, count)


def test_matches_brute_force_minimum():
    a, b, r_link, centre, r_sphere = random_pairs(0, 200)
    got = jax.vmap(distance)(a, b, r_link, centre, r_sphere)
    assert got.dtype == jnp.float64  # the 1e-12 slack below needs float64
    for i in range(len(a)):
        want = brute_force_distance(a[i], b[i], r_link[i], centre[i], r_sphere[i])
        spacing = np.linalg.norm(b[i] - a[i]) / (BRUTE_FORCE_SAMPLES - 1)
        # The sampled minimum is an upper bound, at most half a sample spacing too high.
        assert want - spacing / 2 - 1e-12 <= got[i] <= want + 1e-12


A, B = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])


@pytest.mark.parametrize(
    "centre, want",
    [
        ((0.5, 0.0, 0.0), -0.75),  # centre on the axis, mid-segment: full overlap
        ((0.0, 0.0, 0.0), -0.75),  # centre on an end point
        ((0.25, 0.0, 1.0), 0.25),  # beside the cylinder
        ((1.75, 0.0, 0.0), 0.0),  # beyond the end cap, exactly touching
        ((0.5, 0.75, 0.0), 0.0),  # beside the cylinder, exactly touching
        ((-0.6, 0.8, 0.0), 0.25),  # beyond the start cap, diagonal: |(-0.6, 0.8)| = 1
        ((1.3, 0.0, -0.4), -0.25),  # overlapping the end cap: |(0.3, 0.4)| = 0.5
    ],
)
def test_named_cases(centre, want):
    got = distance(A, B, 0.25, np.array(centre), 0.5)
    np.testing.assert_allclose(got, want, atol=1e-7)


def test_exact_touch_is_zero():
    assert float(distance(A, B, 0.25, np.array([0.5, 0.75, 0.0]), 0.5)) == 0.0
    assert float(distance(A, B, 0.25, np.array([1.75, 0.0, 0.0]), 0.5)) == 0.0


def test_degenerate_segment_is_a_sphere_sphere_test():
    point = np.array([0.3, -0.2, 0.5])
    centre = np.array([0.3, 0.4, -0.3])  # 1.0 away
    np.testing.assert_allclose(distance(point, point, 0.1, centre, 0.2), 0.7, atol=1e-6)
    almost = point + np.array([1e-8, 0.0, 0.0])  # shorter than the 1 um threshold
    np.testing.assert_allclose(distance(point, almost, 0.1, centre, 0.2), 0.7, atol=1e-6)


GRADIENT_CASES = {
    "generic": (A, B, np.array([0.4, 0.3, -0.2])),
    "on the axis": (A, B, np.array([0.5, 0.0, 0.0])),
    "on an end point": (A, B, np.array([1.0, 0.0, 0.0])),
    "beyond the cap on the axis": (A, B, np.array([1.5, 0.0, 0.0])),
    "degenerate segment": (A, A, np.array([0.0, 0.5, 0.0])),
    "degenerate segment, centre on it": (A, A, np.array([0.0, 0.0, 0.0])),
}


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("case", GRADIENT_CASES)
def test_gradients_are_finite_everywhere(case, dtype):
    a, b, centre = (np.asarray(v, dtype) for v in GRADIENT_CASES[case])
    grads = grad_all(a, b, dtype(0.05), centre, dtype(0.2))
    for g in grads:
        assert np.all(np.isfinite(g)), case
    assert grads[2] == -1.0 and grads[4] == -1.0  # d/dr_link = d/dr_sphere = -1


def test_gradient_matches_finite_differences_and_is_a_unit_direction():
    a, b, r_link, centre, r_sphere = random_pairs(1, 20)
    eps = 1e-6
    for i in range(len(a)):
        args = [a[i], b[i], r_link[i], centre[i], r_sphere[i]]
        grads = grad_all(*args)
        for arg in (0, 1, 3):
            for axis in range(3):
                plus = [np.array(v, copy=True) for v in args]
                minus = [np.array(v, copy=True) for v in args]
                plus[arg][axis] += eps
                minus[arg][axis] -= eps
                fd = (distance(*plus) - distance(*minus)) / (2 * eps)
                np.testing.assert_allclose(grads[arg][axis], fd, atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(grads[3]), 1.0, rtol=1e-12)  # d d / d c is a unit vector


def capsules_and_spheres(seed, links=6, spheres=5):
    rng = np.random.default_rng(seed)
    seg_a = rng.uniform(-0.5, 0.5, (links, 3))
    seg_b = seg_a + rng.normal(scale=0.3, size=(links, 3))
    r_link = rng.uniform(0.04, 0.07, links)
    centres = rng.uniform(-0.6, 0.6, (spheres, 3))
    radii = rng.uniform(0.05, 0.3, spheres)
    return seg_a, seg_b, r_link, centres, radii


def test_pairwise_matches_the_single_pair_kernel():
    seg_a, seg_b, r_link, centres, radii = capsules_and_spheres(2)
    table = collision.pairwise_signed_distance(seg_a, seg_b, r_link, centres, radii)
    assert table.shape == (6, 5)
    for l in range(6):
        for m in range(5):
            np.testing.assert_allclose(
                table[l, m], distance(seg_a[l], seg_b[l], r_link[l], centres[m], radii[m]), rtol=1e-6
            )


def test_penetration_sum_and_max_and_padding():
    seg_a, seg_b, r_link, centres, radii = capsules_and_spheres(3)
    table = np.asarray(collision.pairwise_signed_distance(seg_a, seg_b, r_link, centres, radii))
    depth = np.maximum(0.0, -table)
    assert np.count_nonzero(depth) >= 2  # the scene really overlaps in several pairs
    total = collision.penetration(seg_a, seg_b, r_link, centres, radii, reduction="sum")
    deepest = collision.penetration(seg_a, seg_b, r_link, centres, radii, reduction="max")
    np.testing.assert_allclose(total, depth.sum(), rtol=1e-6)
    np.testing.assert_allclose(deepest, depth.max(), rtol=1e-6)

    # Padding with spheres right on top of the links changes nothing once masked.
    padded_centres, padded_radii, mask = collision.pad_spheres(centres, radii, 8)
    assert mask.tolist() == [True] * 5 + [False] * 3
    padded_centres[5:] = seg_a[:3]
    padded_radii[5:] = 1.0
    padded = collision.pairwise_signed_distance(seg_a, seg_b, r_link, padded_centres, padded_radii, mask)
    np.testing.assert_allclose(padded[:, :5], table, rtol=1e-6)
    assert np.all(np.isinf(padded[:, 5:])) and np.all(padded[:, 5:] > 0)
    for reduction, want in [("sum", total), ("max", deepest)]:
        got = collision.penetration(seg_a, seg_b, r_link, padded_centres, padded_radii, mask, reduction=reduction)
        np.testing.assert_allclose(got, want, rtol=1e-6)
    # Gradients stay finite through the masked (+inf) entries.
    grad = jax.grad(collision.penetration)(seg_a, seg_b, r_link, padded_centres, padded_radii, mask)
    assert np.all(np.isfinite(grad)) and np.any(grad != 0)


def test_penetration_is_zero_when_apart_and_rejects_unknown_reduction():
    seg_a, seg_b, r_link, centres, radii = capsules_and_spheres(4)
    far = centres + 10.0
    assert float(collision.penetration(seg_a, seg_b, r_link, far, radii)) == 0.0
    assert float(collision.penetration(seg_a, seg_b, r_link, far, radii, reduction="max")) == 0.0
    with pytest.raises(ValueError, match="reduction"):
        collision.penetration(seg_a, seg_b, r_link, centres, radii, reduction="mean")


def test_pad_spheres_rejects_overflow_and_mismatch():
    with pytest.raises(ValueError, match="fit"):
        collision.pad_spheres(np.zeros((3, 3)), np.ones(3), 2)
    with pytest.raises(ValueError, match="radii"):
        collision.pad_spheres(np.zeros((3, 3)), np.ones(2), 4)


def test_floor_depth():
    seg_a = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.3, 0.0, 0.2], [0.0, 0.1, 0.3]])
    seg_b = np.array([[0.0, 0.0, 0.1], [0.2, 0.0, -0.1], [0.5, 0.0, 0.05], [0.0, 0.1, 0.3]])
    r_link = np.array([0.06, 0.05, 0.05, 0.045])
    exempt = np.array([True, False, False, False])
    # link 0: base, on the floor but exempt; link 1: end 0.1 below plus radius;
    # link 2: lowest point 0.05 - 0.05 = 0, touching; link 3: well above.
    want = np.array([0.0, 0.15, 0.0, 0.0])
    np.testing.assert_allclose(collision.floor_depth(seg_a, seg_b, r_link, exempt), want, atol=1e-7)
    np.testing.assert_allclose(collision.floor_depth(seg_a, seg_b, r_link)[0], 0.06, atol=1e-7)
    np.testing.assert_allclose(
        collision.floor_depth(seg_a, seg_b, r_link, exempt, floor_height=0.3), [0.0, 0.45, 0.3, 0.045], atol=1e-6
    )


@pytest.mark.parametrize("dtype, tolerance", [(np.float64, 1e-12), (np.float32, 1e-6)])
def test_eager_jit_vmap_agree(dtype, tolerance):
    seg_a, seg_b, r_link, centres, radii = (v.astype(dtype) for v in capsules_and_spheres(5))
    mask = np.array([True, True, False, True, True])
    poses = np.stack([seg_a, seg_a + 0.1, seg_a - 0.1]), np.stack([seg_b, seg_b + 0.1, seg_b - 0.1])  # (T, L, 3)
    fn = lambda a, b: (
        collision.pairwise_signed_distance(a, b, r_link, centres, radii, mask),
        collision.penetration(a, b, r_link, centres, radii, mask),
        collision.floor_depth(a, b, r_link),
    )
    batched = jax.jit(jax.vmap(fn))(*poses)
    for t in range(3):
        eager = fn(poses[0][t], poses[1][t])
        jitted = jax.jit(fn)(poses[0][t], poses[1][t])
        for e, j, v in zip(eager, jitted, batched):
            assert e.dtype == j.dtype == v.dtype == dtype
            np.testing.assert_allclose(j, e, rtol=tolerance, atol=tolerance)
            np.testing.assert_allclose(v[t], e, rtol=tolerance, atol=tolerance)
