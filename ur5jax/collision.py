"""Capsule-sphere signed distances, obstacle penetration and floor clearance.

SPEC section 6, "Environment" (thesis 4.4.2): obstacles are spheres (centre c, radius
r_s), robot links are capsules (segment a-b, radius r_l). Their signed distance is

    d = |c - p*| - r_s - r_l,    p* = a + s* (b - a),
    s* = clip(((c - a) . (b - a)) / |b - a|^2, 0, 1),

the gap between the two surfaces in metres; d < 0 is a penetration of depth -d. This
replaces the thesis's check (figures 4-7..4-9), which compares z coordinates only and
counts colliding waypoints (4-11): here the distance is exact for any orientation and
the violation is graded, which CDP needs to rank infeasible paths.

The kernel is written for ONE capsule-sphere pair (`capsule_sphere_distance`); the
batched helpers vmap it. Everything is jit/vmap/grad safe: a degenerate segment
(a == b, a sphere-sphere test) and a sphere centre on the segment axis give finite
gradients (zero where the direction is undefined), never NaN.

Padding: scenes with different sphere counts are padded to a fixed M with a boolean
``sphere_mask`` (M,) that is False for padding (`pad_spheres`); a masked sphere is at
distance +inf from every link and never collides. Lengths in m throughout.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "closest_point_parameter",
    "capsule_sphere_distance",
    "pairwise_signed_distance",
    "penetration",
    "floor_clearance",
    "floor_depth",
    "pad_spheres",
]

# A segment shorter than 1 micrometre is treated as the point a (a sphere): avoids
# dividing by |b - a|^2 ~ 0 and the huge gradients near it; the distance error is < 1 um.
_DEGENERATE_LENGTH_SQUARED = 1e-12  # m^2

REDUCTIONS = ("sum", "max")


def _safe_norm(v):
    """Euclidean norm over the last axis with a zero (not NaN) gradient at v = 0."""
    squared = jnp.sum(v * v, axis=-1)
    positive = squared > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)


def closest_point_parameter(seg_a, seg_b, point):
    """Parameter s* in [0, 1] of the point of segment a-b closest to ``point``.

    s* = clip(((point - a) . (b - a)) / |b - a|^2, 0, 1); 0 for a degenerate segment.

    Args:
        seg_a, seg_b: (3,) segment end points in m (or any shapes broadcasting with
            point, coordinates on the last axis).
        point: (3,) in m.

    Returns:
        () the parameter; the closest point is a + s* (b - a).
    """
    axis = seg_b - seg_a  # (3,)
    # elementwise sums, not dot products: the kernel also runs broadcast (pairwise below)
    length_squared = jnp.sum(axis * axis, axis=-1)
    degenerate = length_squared <= _DEGENERATE_LENGTH_SQUARED
    projection = jnp.sum((point - seg_a) * axis, axis=-1) / jnp.where(degenerate, 1.0, length_squared)
    return jnp.where(degenerate, 0.0, jnp.clip(projection, 0.0, 1.0))


def capsule_sphere_distance(seg_a, seg_b, r_link, centre, r_sphere):
    """Signed distance between one capsule and one sphere (SPEC 6, thesis 4.4.2).

    d = |c - closest point of segment a-b| - r_sphere - r_link.

    Written for one pair; it also broadcasts (end points and centre (..., 3), radii (...)),
    which is how `pairwise_signed_distance` calls it.

    Args:
        seg_a, seg_b: (3,) capsule axis end points in m (equal points: a sphere).
        r_link: () capsule radius in m.
        centre: (3,) sphere centre in m.
        r_sphere: () sphere radius in m.

    Returns:
        () signed distance in m: > 0 apart, 0 touching, < 0 penetrating.
    """
    s = closest_point_parameter(seg_a, seg_b, centre)[..., None]
    closest = seg_a + s * (seg_b - seg_a)  # (3,)
    return _safe_norm(centre - closest) - r_sphere - r_link


def pairwise_signed_distance(seg_a, seg_b, r_link, centres, radii, sphere_mask=None):
    """Signed distance of every link capsule to every obstacle sphere.

    Args:
        seg_a, seg_b: (L, 3) capsule axis end points in m (one row per link).
        r_link: (L,) capsule radii in m.
        centres: (M, 3) sphere centres in m.
        radii: (M,) sphere radii in m.
        sphere_mask: optional (M,) bool, False for padding spheres.

    Returns:
        (L, M) signed distances in m; +inf where the sphere is masked out.
    """
    # the one-pair kernel broadcast over (L, 1) x (1, M): on XLA:CPU about 1.5x faster than
    # a vmap of a vmap, which lowers the three-element sums to batched dot products
    distance = capsule_sphere_distance(
        seg_a[:, None, :], seg_b[:, None, :], r_link[:, None], centres[None, :, :], radii[None, :]
    )  # (L, M)
    if sphere_mask is not None:
        distance = jnp.where(sphere_mask[None, :], distance, jnp.inf)
    return distance


def penetration(seg_a, seg_b, r_link, centres, radii, sphere_mask=None, *, reduction="sum"):
    """Aggregate penetration depth of the links into the obstacles at one arm pose.

    With d_lm the signed distances of `pairwise_signed_distance`:
        reduction="sum":  sum over links l and spheres m of max(0, -d_lm)
        reduction="max":  max over l, m of max(0, -d_lm)   (the deepest single overlap)
    Both are 0 iff no link touches a sphere more than tangentially. "sum" grows with every
    overlapping pair, so it ranks infeasible paths more finely (the CDP violation of SPEC 6).

    Args:
        seg_a, seg_b: (L, 3) capsule end points in m.
        r_link: (L,) capsule radii in m.
        centres: (M, 3), radii (M,): spheres in m.
        sphere_mask: optional (M,) bool, False for padding spheres.
        reduction: "sum" or "max" (static).

    Returns:
        () penetration depth in m, >= 0.
    """
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    depth = jnp.maximum(0.0, -pairwise_signed_distance(seg_a, seg_b, r_link, centres, radii, sphere_mask))  # (L, M)
    return jnp.sum(depth) if reduction == "sum" else jnp.max(depth, initial=0.0)


def floor_clearance(seg_a, seg_b, r_link, exempt=None, *, floor_height=0.0):
    """Signed height above the floor of the lowest point of each capsule (SPEC 6).

    The lowest point of a capsule is min(a_z, b_z) - r_link, so the clearance is
    min(a_z, b_z) - r_link - floor_height: negative below the floor.  Links that rest on
    the floor by design (the base, usually the shoulder) are exempted and report +inf.

    Args:
        seg_a, seg_b: (L, 3) capsule end points in m, base frame (z up).
        r_link: (L,) capsule radii in m.
        exempt: optional (L,) bool, True for links the floor check skips.
        floor_height: () floor z in m (SPEC: 0).

    Returns:
        (L,) clearance above the floor in m.
    """
    clearance = jnp.minimum(seg_a[:, 2], seg_b[:, 2]) - r_link - floor_height  # (L,)
    if exempt is not None:
        clearance = jnp.where(exempt, jnp.inf, clearance)
    return clearance


def floor_depth(seg_a, seg_b, r_link, exempt=None, *, floor_height=0.0):
    """Depth below the floor of the lowest point of each capsule: max(0, -floor_clearance),
    0 for exempt links.  (L,) m, >= 0; arguments as `floor_clearance`."""
    return jnp.maximum(0.0, -floor_clearance(seg_a, seg_b, r_link, exempt, floor_height=floor_height))


def pad_spheres(centres, radii, size: int):
    """Pad a scene's spheres to a fixed count so scenes of different sizes batch together.

    Padding spheres sit at the origin with radius 0 and are masked out (mask False), so
    `pairwise_signed_distance` puts them at +inf and they never collide. NumPy, for
    building scenes before any tracing.

    Args:
        centres: (m, 3) sphere centres in m, m <= size.
        radii: (m,) sphere radii in m.
        size: M, the padded count.

    Returns:
        (centres (M, 3), radii (M,), mask (M,) bool) as NumPy arrays.
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 3)
    radii = np.asarray(radii, dtype=float).reshape(-1)
    count = centres.shape[0]
    if radii.shape != (count,):
        raise ValueError(f"{count} sphere centres but radii of shape {radii.shape}")
    if count > size:
        raise ValueError(f"{count} spheres do not fit a padded size of {size}")
    padded_centres = np.zeros((size, 3))
    padded_radii = np.zeros(size)
    padded_centres[:count] = centres
    padded_radii[:count] = radii
    return padded_centres, padded_radii, np.arange(size) < count
