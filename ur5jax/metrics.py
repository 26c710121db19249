"""Quality indicators of an objective-space front: hypervolume and IGD.

Both accept numpy or JAX arrays. With numpy inputs the computation runs in
numpy float64 and returns a Python float; when any input is a JAX array (or a
tracer inside jit/vmap/scan) it runs in jax.numpy and returns a scalar Array.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _is_jax(*arrays) -> bool:
    return any(isinstance(a, jax.Array) for a in arrays)


def hypervolume(front, reference_point, mask=None):
    """Exact hypervolume dominated by a front and bounded by a reference point.

    The Lebesgue measure of the union of boxes [p, r] over the points p of the
    front (Zitzler & Thiele 1998), minimisation. In 2-D it is the staircase
    sum over points sorted by f1:
      HV = sum_i (f1[i+1] - f1[i]) * (r2 - min_{j <= i} f2[j]),  f1[k] = r1,
    after clipping every point to the reference point (a point that does not
    dominate r then adds nothing). In 1-D it is max(r - min f, 0).

    Args:
      front: (k, m) objective vectors, m in {1, 2}; any order, dominated and
        duplicate points allowed.
      reference_point: (m,) reference point; any value.
      mask: optional (k,) bool; False rows are ignored.

    Returns:
      The hypervolume (>= 0): a Python float for numpy inputs, a scalar Array
      for JAX inputs.
    """
    use_jax = _is_jax(front, reference_point, mask)
    xp = jnp if use_jax else np
    front = xp.asarray(front) if use_jax else np.asarray(front, np.float64)
    reference = xp.asarray(reference_point, dtype=front.dtype)                # (m,)
    if front.ndim != 2 or reference.shape != front.shape[-1:]:
        raise ValueError(
            f"front must be (k, m) and reference_point (m,); got {front.shape} and {reference.shape}")
    m = front.shape[1]
    if m not in (1, 2):
        raise ValueError(f"exact hypervolume is implemented for 1 or 2 objectives, got m = {m}")
    valid = xp.all(xp.isfinite(front), axis=1)                                 # (k,) bool
    if mask is not None:
        valid = valid & xp.asarray(mask, dtype=bool)
    points = xp.where(valid[:, None], xp.minimum(front, reference), reference)  # (k, m)
    if front.shape[0] == 0:
        volume = xp.zeros((), front.dtype)
    elif m == 1:
        volume = reference[0] - xp.min(points[:, 0])
    else:
        points = points[xp.argsort(points[:, 0])]                              # (k, 2) by f1
        cummin = jax.lax.cummin if use_jax else np.minimum.accumulate
        best_f2 = cummin(points[:, 1])                                          # (k,)
        next_f1 = xp.concatenate([points[1:, 0], reference[:1]])              # (k,)
        volume = xp.sum((next_f1 - points[:, 0]) * (reference[1] - best_f2))
    return volume if use_jax else float(volume)


def igd(front, reference_front, mask=None):
    """Inverted generational distance of a front to a reference front.

    IGD = (1/|R|) sum_{r in R} min_{p in front} ||r - p||_2 (Coello & Reyes
    Sierra 2004; as used by Zhang et al. 2008, CEC'09 MOEA competition). Small
    values need both convergence and spread along the whole reference front.

    Args:
      front: (k, m) the approximation.
      reference_front: (R, m) points sampled densely on the true front.
      mask: optional (k,) bool; False rows are ignored.

    Returns:
      IGD (inf when the front has no valid point): a Python float for numpy
      inputs, a scalar Array for JAX inputs.
    """
    use_jax = _is_jax(front, reference_front, mask)
    xp = jnp if use_jax else np
    front = xp.asarray(front) if use_jax else np.asarray(front, np.float64)
    reference_front = xp.asarray(reference_front, dtype=front.dtype)          # (R, m)
    if front.ndim != 2 or reference_front.ndim != 2 or front.shape[1] != reference_front.shape[1]:
        raise ValueError(
            f"front (k, m) and reference_front (R, m) must agree in m; got {front.shape}, "
            f"{reference_front.shape}")
    if front.shape[0] == 0:
        return xp.asarray(xp.inf, front.dtype) if use_jax else float("inf")
    distance = xp.sqrt(xp.sum((reference_front[:, None, :] - front[None, :, :]) ** 2, -1))  # (R, k)
    if mask is not None:
        distance = xp.where(xp.asarray(mask, dtype=bool)[None, :], distance, xp.inf)
    value = xp.mean(xp.min(distance, axis=1))
    return value if use_jax else float(value)
