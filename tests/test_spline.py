"""Tests of ur5jax.spline against an independent dense second-derivative formulation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ur5jax import spline

# Compiled once per shape and dtype; eager calls are tested in test_eager_jit_vmap_agree.
sample = jax.jit(spline.sample, static_argnums=2)
evaluate = jax.jit(spline.evaluate)
segment_coefficients = jax.jit(spline.segment_coefficients)


# float64 comes from tests/conftest.py (jax_enable_x64 for the whole session); the
# float32 cases pass float32 arrays explicitly.


def random_path(seed, n_waypoints=7, dof=6, h_low=0.01, h_high=2.0):
    rng = np.random.default_rng(seed)
    waypoints = rng.uniform(-2 * np.pi, 2 * np.pi, (n_waypoints + 2, dof))  # (N+2, D)
    intervals = np.exp(rng.uniform(np.log(h_low), np.log(h_high), n_waypoints + 1))  # (N+1,)
    return waypoints, intervals


def reference_spline(waypoints, intervals, times):
    """Clamped cubic spline by the classic second-derivative (moment) formulation.

    Unknowns M_0..M_{N+1} = qdd at the knots, one dense (N+2) x (N+2) system shared by
    all joints; clamped ends 2 h_0 M_0 + h_0 M_1 = 6 (Dq_0 / h_0 - 0) and
    h_N M_N + 2 h_N M_{N+1} = 6 (0 - Dq_N / h_N). Plain float64 NumPy.
    """
    q = np.asarray(waypoints, np.float64)
    h = np.asarray(intervals, np.float64)
    n = q.shape[0]
    slope = np.diff(q, axis=0) / h[:, None]  # (N+1, D)
    matrix = np.zeros((n, n))
    rhs = np.zeros_like(q)
    matrix[0, :2] = 2 * h[0], h[0]
    rhs[0] = 6 * slope[0]
    matrix[-1, -2:] = h[-1], 2 * h[-1]
    rhs[-1] = -6 * slope[-1]
    for k in range(1, n - 1):
        matrix[k, k - 1 : k + 2] = h[k - 1], 2 * (h[k - 1] + h[k]), h[k]
        rhs[k] = 6 * (slope[k] - slope[k - 1])
    moments = np.linalg.solve(matrix, rhs)  # (N+2, D)

    knots = np.concatenate([[0.0], np.cumsum(h)])
    out_q, out_qd, out_qdd = [], [], []
    for t in times:
        j = min(np.searchsorted(knots, t, side="right") - 1, n - 2)
        hj, left, right = h[j], t - knots[j], knots[j + 1] - t
        m0, m1 = moments[j], moments[j + 1]
        a = q[j] / hj - m0 * hj / 6
        b = q[j + 1] / hj - m1 * hj / 6
        out_q.append(m0 * right**3 / (6 * hj) + m1 * left**3 / (6 * hj) + a * right + b * left)
        out_qd.append(-m0 * right**2 / (2 * hj) + m1 * left**2 / (2 * hj) - a + b)
        out_qdd.append(m0 * right / hj + m1 * left / hj)
    return np.array(out_q), np.array(out_qd), np.array(out_qdd)


def test_shapes_times_and_segments():
    waypoints, intervals = random_path(0, n_waypoints=4)
    k = 3
    s = sample(waypoints, intervals, k)
    n_samples = 5 * k + 1
    assert s.t.shape == s.weights.shape == s.segment.shape == (n_samples,)
    assert s.q.shape == s.qd.shape == s.qdd.shape == (n_samples, 6)
    knots = np.concatenate([[0.0], np.cumsum(intervals)])
    expected_t = np.concatenate([knots[j] + np.arange(k) * intervals[j] / k for j in range(5)] + [knots[-1:]])
    np.testing.assert_allclose(s.t, expected_t, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(s.segment, np.r_[np.repeat(np.arange(5), k), 4])
    assert s.segment.dtype == jnp.int32


@pytest.mark.parametrize("k", [1, 4])
def test_interpolates_waypoints_and_clamped_ends(k):
    waypoints, intervals = random_path(1)
    s = sample(waypoints, intervals, k)
    np.testing.assert_allclose(s.q[::k], waypoints, atol=1e-5)  # samples 0, K, ..., (N+1) K are the knots
    np.testing.assert_array_equal(s.qd[0], np.zeros(6))
    np.testing.assert_array_equal(s.qd[-1], np.zeros(6))
    np.testing.assert_allclose(s.t[-1], intervals.sum(), rtol=1e-6)


def test_c2_continuity_at_interior_knots():
    waypoints, intervals = random_path(2, n_waypoints=9)
    coefficients = np.asarray(segment_coefficients(waypoints, intervals))  # (N+1, 4, D)
    a, b, c, d = (coefficients[:, i] for i in range(4))  # (N+1, D)
    h = intervals[:, None]
    left = (a + b * h + c * h**2 + d * h**3, b + 2 * c * h + 3 * d * h**2, 2 * c + 6 * d * h)  # segment ends
    right = (a, b, 2 * c)  # segment starts
    for order, (l, r) in enumerate(zip(left, right)):
        scale = np.abs(r).max()
        np.testing.assert_allclose(l[:-1], r[1:], atol=1e-10 * scale, err_msg=f"derivative {order}")
    np.testing.assert_allclose(left[0][-1], waypoints[-1], atol=1e-10)  # last segment reaches the goal


@pytest.mark.parametrize("seed", [3, 4])
def test_matches_dense_moment_reference(seed):
    waypoints, intervals = random_path(seed, n_waypoints=11)
    s = sample(waypoints, intervals, 5)
    assert s.q.dtype == jnp.float64  # the tolerance below needs float64
    q, qd, qdd = reference_spline(waypoints, intervals, np.asarray(s.t))
    for name, got, want in [("q", s.q, q), ("qd", s.qd, qd), ("qdd", s.qdd, qdd)]:
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max(), err_msg=name)


def test_no_intermediate_waypoints_is_one_clamped_cubic():
    waypoints = np.array([[0.0, 1.0], [1.0, -1.0]])  # (2, 2): start and goal only
    intervals = np.array([2.0])
    s = sample(waypoints, intervals, 4)
    u = np.asarray(s.t) / 2.0
    smooth_step = 3 * u**2 - 2 * u**3  # the rest-to-rest cubic
    np.testing.assert_allclose(s.q, waypoints[0] + np.outer(smooth_step, waypoints[1] - waypoints[0]), atol=1e-12)


def test_derivatives_match_finite_differences():
    waypoints, intervals = random_path(5, h_low=0.2)
    k = 400
    s = sample(waypoints, intervals, k)
    t, q, qd, qdd = (np.asarray(a) for a in (s.t, s.q, s.qd, s.qdd))
    # Central differences inside each segment (the cubic is smooth there): error O(dt^2).
    inner = np.array([i for i in range(1, len(t) - 1) if i % k != 0])
    dt_plus, dt_minus = t[inner + 1] - t[inner], t[inner] - t[inner - 1]
    np.testing.assert_allclose(dt_plus, dt_minus, rtol=1e-9)
    fd_qd = (q[inner + 1] - q[inner - 1]) / (2 * dt_plus[:, None])
    fd_qdd = (qd[inner + 1] - qd[inner - 1]) / (2 * dt_plus[:, None])
    assert np.abs(fd_qd - qd[inner]).max() < 1e-4 * np.abs(qd).max()
    assert np.abs(fd_qdd - qdd[inner]).max() < 1e-4 * np.abs(qdd).max()


def test_trapezoid_weights_integrate_polynomials():
    waypoints, intervals = random_path(6)
    s = sample(waypoints, intervals, 6)
    t, w = np.asarray(s.t), np.asarray(s.weights)
    total = intervals.sum()
    np.testing.assert_allclose(w.sum(), total, rtol=1e-13)
    np.testing.assert_allclose(np.sum(w * t), total**2 / 2, rtol=1e-13)  # trapezoid is exact for lines
    # For t^2 the composite trapezoid overshoots by exactly sum(dt^3) / 6.
    dt = np.diff(t)
    np.testing.assert_allclose(np.sum(w * t**2), total**3 / 3 + np.sum(dt**3) / 6, rtol=1e-12)


def test_trapezoid_of_velocity_has_the_exact_euler_maclaurin_error():
    """Trapezoid of qd over segment j = q_{j+1} - q_j + dt^2 / 12 (qdd(t_{j+1}) - qdd(t_j)).

    qd is quadratic on a segment, so the Euler-Maclaurin series stops after its first
    term. (The exact part also says (4-3)'s chord slope is the mean spline velocity.)
    """
    waypoints, intervals = random_path(7)
    k = 5
    s = sample(waypoints, intervals, k)
    qd, qdd = np.asarray(s.qd), np.asarray(s.qdd)
    coefficients = np.asarray(segment_coefficients(waypoints, intervals))  # (N+1, 4, D)
    qdd_segment_end = 2 * coefficients[:, 2] + 6 * coefficients[:, 3] * intervals[:, None]  # (N+1, D)
    correction = np.zeros(6)
    for j, h in enumerate(intervals):
        rows = slice(j * k, (j + 1) * k + 1)
        sub = np.diff(np.asarray(s.t[rows]))  # (K,)
        integral = np.sum(sub[:, None] * (qd[rows][1:] + qd[rows][:-1]) / 2, axis=0)
        segment_correction = (h / k) ** 2 / 12 * (qdd_segment_end[j] - qdd[j * k])
        scale = np.abs(qd[rows]).max() * h
        np.testing.assert_allclose(integral, waypoints[j + 1] - waypoints[j] + segment_correction, atol=1e-11 * scale)
        correction += segment_correction
    displacement = np.sum(np.asarray(s.weights)[:, None] * qd, axis=0)
    np.testing.assert_allclose(displacement, waypoints[-1] - waypoints[0] + correction, atol=1e-10 * np.abs(qd).max())


def test_evaluate_matches_sample_and_clamps():
    waypoints, intervals = random_path(8)
    s = sample(waypoints, intervals, 3)
    q, qd, qdd = evaluate(waypoints, intervals, s.t)
    for got, want in [(q, s.q), (qd, s.qd), (qdd, s.qdd)]:
        np.testing.assert_allclose(got, want, atol=1e-5 * np.abs(want).max())
    q_out, qd_out, _ = evaluate(waypoints, intervals, jnp.array([-1.0, intervals.sum() + 1.0]))
    np.testing.assert_allclose(q_out, waypoints[[0, -1]], atol=1e-5 * np.abs(waypoints).max())
    np.testing.assert_allclose(qd_out, 0.0, atol=1e-5 * np.abs(s.qd).max())


@pytest.mark.parametrize(
    "dtype, tolerance",
    # float64: the three must agree to round-off. float32: XLA fuses the jitted program
    # differently (FMA, reassociation) and qdd cancels terms ~ |Dq| / h^2, so agreement is
    # to ~100 eps of each field's scale; accuracy itself is the float64 comparison below.
    [(np.float64, 1e-12), (np.float32, 1e-5)],
)
def test_eager_jit_vmap_agree(dtype, tolerance):
    batch = [random_path(10 + i, h_low=0.1) for i in range(3)]
    waypoints = np.stack([b[0] for b in batch]).astype(dtype)  # (B, N+2, D)
    intervals = np.stack([b[1] for b in batch]).astype(dtype)  # (B, N+1)
    fn = lambda w, h: spline.sample(w, h, 8)
    jitted = jax.jit(fn)
    batched = jax.jit(jax.vmap(fn))(waypoints, intervals)
    for i in range(len(batch)):
        eager = fn(waypoints[i], intervals[i])
        single = jitted(waypoints[i], intervals[i])
        for field in spline.SplineSamples._fields:
            want = np.asarray(getattr(eager, field))
            assert getattr(single, field).dtype == want.dtype
            atol = tolerance * np.abs(want).max()
            np.testing.assert_allclose(getattr(single, field), want, rtol=0, atol=atol, err_msg=field)
            np.testing.assert_allclose(getattr(batched, field)[i], want, rtol=0, atol=atol, err_msg=field)


def test_float32_stays_float32_and_agrees_with_float64():
    waypoints, intervals = random_path(11, h_low=0.05)
    s64 = sample(waypoints, intervals, 8)
    s32 = sample(waypoints.astype(np.float32), intervals.astype(np.float32), 8)
    assert s64.q.dtype == jnp.float64 and s32.q.dtype == jnp.float32 and s32.weights.dtype == jnp.float32
    for field in ("t", "q", "qd", "qdd", "weights"):
        want = np.asarray(getattr(s64, field))
        np.testing.assert_allclose(getattr(s32, field), want, atol=1e-5 * np.abs(want).max(), err_msg=field)


@jax.jit
def smooth_cost(waypoints, intervals):
    """An energy-like scalar: the integral of sum(qdd^2 + qd^2 + q^2) (uses every output)."""
    s = sample(waypoints, intervals, 4)
    return jnp.sum(s.weights * jnp.sum(s.qdd**2 + s.qd**2 + s.q**2, axis=1))


def test_grad_matches_central_differences():
    waypoints, intervals = random_path(12, n_waypoints=4, h_low=0.3)
    grad_w, grad_h = jax.jit(jax.grad(smooth_cost, argnums=(0, 1)))(waypoints, intervals)
    assert grad_w.dtype == grad_h.dtype == jnp.float64  # central differences need float64
    assert np.all(np.isfinite(grad_w)) and np.all(np.isfinite(grad_h))
    eps = 1e-6
    for index in [(0, 0), (2, 3), (5, 5)]:  # start (constant for the optimiser, still differentiable)
        bump = np.zeros_like(waypoints)
        bump[index] = eps
        fd = (smooth_cost(waypoints + bump, intervals) - smooth_cost(waypoints - bump, intervals)) / (2 * eps)
        np.testing.assert_allclose(grad_w[index], fd, rtol=1e-6)
    for j in range(len(intervals)):
        bump = np.zeros_like(intervals)
        bump[j] = eps
        fd = (smooth_cost(waypoints, intervals + bump) - smooth_cost(waypoints, intervals - bump)) / (2 * eps)
        np.testing.assert_allclose(grad_h[j], fd, rtol=1e-6)


def test_grad_finite_in_float32_at_short_intervals():
    waypoints, intervals = random_path(13, h_low=0.01, h_high=0.02)
    grads = jax.jit(jax.grad(smooth_cost, argnums=(0, 1)))(waypoints.astype(np.float32), intervals.astype(np.float32))
    assert all(np.all(np.isfinite(g)) for g in grads)


def test_rejects_bad_shapes():
    waypoints, intervals = random_path(14)
    with pytest.raises(ValueError, match="intervals"):
        spline.sample(waypoints, intervals[:-1], 4)
    with pytest.raises(ValueError, match="samples_per_segment"):
        spline.sample(waypoints, intervals, 0)
