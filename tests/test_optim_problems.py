"""Benchmark problems with known Pareto fronts, shared by the optimiser tests.

Each problem is (evaluate, lower, upper, reference_front); evaluate maps
x (P, n) -> (f (P, m), cv (P,)). This file holds no tests itself.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

REFERENCE_POINTS = 2000


def zdt1(x):
    """ZDT1 (Zitzler, Deb & Thiele 2000): convex front f2 = 1 - sqrt(f1), x in [0, 1]^n."""
    g = 1.0 + 9.0 * jnp.mean(x[:, 1:], axis=1)                                # (P,)
    f1 = x[:, 0]
    return jnp.stack([f1, g * (1.0 - jnp.sqrt(f1 / g))], axis=1), jnp.zeros_like(f1)


def zdt2(x):
    """ZDT2: concave front f2 = 1 - f1^2."""
    g = 1.0 + 9.0 * jnp.mean(x[:, 1:], axis=1)
    f1 = x[:, 0]
    return jnp.stack([f1, g * (1.0 - (f1 / g) ** 2)], axis=1), jnp.zeros_like(f1)


def zdt3(x):
    """ZDT3: disconnected front, f2 = 1 - sqrt(f1) - f1 sin(10 pi f1) on 5 pieces."""
    g = 1.0 + 9.0 * jnp.mean(x[:, 1:], axis=1)
    f1 = x[:, 0]
    h = 1.0 - jnp.sqrt(f1 / g) - (f1 / g) * jnp.sin(10.0 * jnp.pi * f1)
    return jnp.stack([f1, g * h], axis=1), jnp.zeros_like(f1)


def dtlz2(x):
    """DTLZ2 with 2 objectives (Deb, Thiele, Laumanns & Zitzler 2002): front is the
    quarter circle f1^2 + f2^2 = 1; g = sum over x[1:] of (x - 1/2)^2."""
    g = jnp.sum((x[:, 1:] - 0.5) ** 2, axis=1)
    angle = 0.5 * jnp.pi * x[:, 0]
    # float32 cos(pi/2) is -4.4e-8, not 0: at x0 = 1 (where clipping puts many
    # children) f1 would be -4.4e-8 (1 + g), more negative for larger g, and a
    # whole chain of far-off points would be mutually non-dominated. The true
    # objectives are >= 0, so clamp the rounding away.
    f = jnp.stack([(1 + g) * jnp.cos(angle), (1 + g) * jnp.sin(angle)], axis=1)
    return jnp.maximum(f, 0.0), jnp.zeros_like(g)


def constrained_circle(x):
    """A constrained 2-objective problem with an analytic front (of our own making).

    f = (x1, x2 + g), g = sum over x[2:] of x^2, x in [0, 1]^n; one constraint
    |f| >= 1, cv = max(0, 1 - |f|). Unconstrained the front would be the single
    point (0, 0), which is infeasible; with the disc |f| < 1 cut out the front is
    the quarter circle (cos t, sin t), t in [0, pi/2], reached at g = 0, and the
    constraint is active along all of it.
    """
    g = jnp.sum(x[:, 2:] ** 2, axis=1)
    f = jnp.stack([x[:, 0], x[:, 1] + g], axis=1)
    return f, jnp.maximum(0.0, 1.0 - jnp.sqrt(jnp.sum(f ** 2, axis=1)))


def _zdt3_front() -> np.ndarray:
    f1 = np.linspace(0.0, 1.0, 200_001)
    f2 = 1.0 - np.sqrt(f1) - f1 * np.sin(10.0 * np.pi * f1)
    keep = f2 <= np.minimum.accumulate(f2)          # non-dominated: below all earlier f2
    keep &= np.concatenate([[True], f2[1:] < np.minimum.accumulate(f2)[:-1]])
    front = np.stack([f1[keep], f2[keep]], axis=1)
    return front[np.linspace(0, len(front) - 1, REFERENCE_POINTS).astype(int)]


def reference_front(name: str) -> np.ndarray:
    """(R, 2) points on the true Pareto front of a problem, float64."""
    t = np.linspace(0.0, 1.0, REFERENCE_POINTS)
    if name == "zdt1":
        return np.stack([t, 1.0 - np.sqrt(t)], axis=1)
    if name == "zdt2":
        return np.stack([t, 1.0 - t ** 2], axis=1)
    if name == "zdt3":
        return _zdt3_front()
    angle = 0.5 * np.pi * t
    if name in ("dtlz2", "constrained_circle"):
        return np.stack([np.cos(angle), np.sin(angle)], axis=1)
    raise KeyError(name)


PROBLEMS = {
    # name: (evaluate, n)
    "zdt1": (zdt1, 10),
    "zdt2": (zdt2, 10),
    "zdt3": (zdt3, 10),
    "dtlz2": (dtlz2, 11),
    "constrained_circle": (constrained_circle, 6),
}
