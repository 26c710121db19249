"""Decision-vector encodings of a path: x <-> (waypoints, intervals).

SPEC section 5 (thesis 4.2, 6.2, 6.4). A path is N intermediate joint-space waypoints
q^1..q^N (D = 6 joints each, rad) between the fixed start q^0 and goal q^{N+1}, and N+1
segment durations h_1..h_{N+1} > 0 (s). Three encodings map a decision vector x to it:

    direct       (thesis "original method")  x = (q^1, ..., q^N, h_1, ..., h_{N+1})
                 n = D N + N + 1;  q in [q_lower, q_upper] (SPEC: +-2 pi).
    incremental  (thesis method 2)           x = (dq^1, ..., dq^N, h_1, ..., h_{N+1})
                 q^k = q^{k-1} + dq^k = q^0 + dq^1 + ... + dq^k (k = 1..N); the last
                 segment runs from q^N to the goal. A change of dq^k moves every later
                 waypoint with it. n = D N + N + 1;  dq in [-dq_max, dq_max].
    two_layer    (thesis method 1)           x = (h_1, ..., h_{N+1})
                 the waypoints are fixed (from the heuristic RRT, SPEC 8), n = N + 1.

h is bounded in [h_min, h_max] in every encoding. The bounds are a box for the optimiser;
an incremental x inside its box can still put a waypoint outside the joint range, which
the path evaluator reports as a joint-bound violation.

An `Encoding` is a pytree: the per-scene arrays (q_start, q_goal, fixed_waypoints and the
bounds) are leaves, the sizes and the name are static, so scenes of equal shape stack
into one batched Encoding and `decode` vmaps over both scenes and decision vectors.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "ENCODINGS",
    "Encoding",
    "make_encoding",
    "decode",
    "encode",
    "straight_line",
    "initial_guess",
]

ENCODINGS = ("direct", "incremental", "two_layer")


@dataclasses.dataclass(frozen=True, eq=False)
class Encoding:
    """One encoding of one scene's path (SPEC 5).

    Attributes:
        name: "direct", "incremental" or "two_layer" (static).
        n_waypoints: N, the number of intermediate waypoints (static).
        dof: D, joints per waypoint (static; 6 for the UR5).
        q_start: (D,) start joint state q^0 in rad.
        q_goal: (D,) goal joint state q^{N+1} in rad.
        fixed_waypoints: (N, D) the fixed q^1..q^N of "two_layer" in rad; None otherwise.
        lower, upper: (n,) box bounds of x (rad for q or dq, s for h).
    """

    name: str
    n_waypoints: int
    dof: int
    q_start: jax.Array
    q_goal: jax.Array
    fixed_waypoints: jax.Array | None
    lower: jax.Array
    upper: jax.Array

    @property
    def n_variables(self) -> int:
        """n, the length of a decision vector x."""
        return self.n_waypoints + 1 + (0 if self.name == "two_layer" else self.dof * self.n_waypoints)


jax.tree_util.register_dataclass(
    Encoding,
    data_fields=["q_start", "q_goal", "fixed_waypoints", "lower", "upper"],
    meta_fields=["name", "n_waypoints", "dof"],
)


def _per_joint(value, dof, what):
    array = np.broadcast_to(np.asarray(value, dtype=float), (dof,))
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} must be finite, got {value}")
    return array


def make_encoding(
    name: str,
    n_waypoints: int,
    q_start,
    q_goal,
    *,
    fixed_waypoints=None,
    q_lower=-2 * np.pi,
    q_upper=2 * np.pi,
    dq_max=0.5,
    h_min: float = 0.01,
    h_max: float = 2.0,
) -> Encoding:
    """Build the encoding of one scene and its box bounds (SPEC 5).

    Args:
        name: one of ENCODINGS.
        n_waypoints: N >= 0 intermediate waypoints.
        q_start, q_goal: (D,) start and goal joint states in rad (may be traced).
        fixed_waypoints: (N, D) in rad, required by "two_layer", refused by the others.
        q_lower, q_upper: joint bounds in rad, scalars or (D,) (SPEC: +-2 pi); "direct".
        dq_max: bound on each increment in rad, scalar or (D,) (SPEC: 0.5); "incremental".
        h_min, h_max: bounds on each interval in s (SPEC: 0.01, 2.0).

    Returns:
        The Encoding, all arrays in the floating dtype of the inputs (default float for
        integers), with lower/upper of shape (n,) laid out like x:
        D N waypoint (or increment) entries, waypoint-major, then the N+1 intervals.
    """
    if name not in ENCODINGS:
        raise ValueError(f"unknown encoding {name!r}; choose one of {ENCODINGS}")
    n_waypoints = int(n_waypoints)
    if n_waypoints < 0:
        raise ValueError(f"n_waypoints must be >= 0, got {n_waypoints}")
    dtype = jnp.result_type(q_start, q_goal, *([] if fixed_waypoints is None else [fixed_waypoints]), float)
    q_start, q_goal = jnp.asarray(q_start, dtype), jnp.asarray(q_goal, dtype)
    if q_start.ndim != 1 or q_goal.shape != q_start.shape:
        raise ValueError(f"q_start and q_goal must be (D,) vectors, got {q_start.shape} and {q_goal.shape}")
    dof = q_start.shape[0]
    if not 0 < h_min < h_max:
        raise ValueError(f"need 0 < h_min < h_max, got h_min={h_min}, h_max={h_max}")

    if name == "two_layer":
        if fixed_waypoints is None:
            raise ValueError("the two_layer encoding needs fixed_waypoints of shape (N, D)")
        fixed_waypoints = jnp.asarray(fixed_waypoints, dtype)
        if fixed_waypoints.shape != (n_waypoints, dof):
            raise ValueError(f"fixed_waypoints must have shape ({n_waypoints}, {dof}), got {fixed_waypoints.shape}")
        lower_q = upper_q = np.zeros(0)
    else:
        if fixed_waypoints is not None:
            raise ValueError(f"fixed_waypoints is only for two_layer, not {name}")
        if name == "direct":
            lower_q, upper_q = _per_joint(q_lower, dof, "q_lower"), _per_joint(q_upper, dof, "q_upper")
        else:
            upper_q = _per_joint(dq_max, dof, "dq_max")
            lower_q = -upper_q
        if not np.all(lower_q < upper_q):
            raise ValueError(f"empty waypoint bounds: lower {lower_q}, upper {upper_q}")
        lower_q, upper_q = np.tile(lower_q, n_waypoints), np.tile(upper_q, n_waypoints)  # (D N,)

    n_intervals = n_waypoints + 1
    lower = np.concatenate([lower_q, np.full(n_intervals, float(h_min))])  # (n,)
    upper = np.concatenate([upper_q, np.full(n_intervals, float(h_max))])  # (n,)
    return Encoding(
        name=name,
        n_waypoints=n_waypoints,
        dof=dof,
        q_start=q_start,
        q_goal=q_goal,
        fixed_waypoints=fixed_waypoints,
        lower=jnp.asarray(lower, dtype),
        upper=jnp.asarray(upper, dtype),
    )


def decode(encoding: Encoding, x):
    """Decision vector -> path, for ONE vector (vmap over a population at the call site).

    Args:
        encoding: the Encoding (section docstring for each name's layout).
        x: (n,) decision vector.

    Returns:
        (waypoints (N+2, D) in rad with q^0 = q_start and q^{N+1} = q_goal,
         intervals (N+1,) in s).
    """
    n, dof = encoding.n_waypoints, encoding.dof
    x = jnp.asarray(x)
    if x.shape != (encoding.n_variables,):
        raise ValueError(f"{encoding.name} x must have shape ({encoding.n_variables},), got {x.shape}")
    n_q = x.shape[0] - (n + 1)
    intervals = x[n_q:]  # (N+1,)
    if encoding.name == "direct":
        inner = x[:n_q].reshape(n, dof)  # (N, D)
    elif encoding.name == "incremental":
        inner = encoding.q_start + jnp.cumsum(x[:n_q].reshape(n, dof), axis=0)  # (N, D) q^k = q^0 + sum dq
    else:
        inner = encoding.fixed_waypoints  # (N, D)
    return _with_ends(encoding, inner, jnp.result_type(x, encoding.q_start)), intervals


def _with_ends(encoding: Encoding, inner, dtype):
    """(N, D) intermediate waypoints -> (N+2, D) with the start and goal rows added."""
    start, goal = encoding.q_start[None].astype(dtype), encoding.q_goal[None].astype(dtype)  # (1, D)
    return jnp.concatenate([start, jnp.asarray(inner, dtype), goal])  # (N+2, D)


def encode(encoding: Encoding, waypoints, intervals):
    """Path -> decision vector, the inverse of `decode` (to seed a population).

    decode(encoding, encode(encoding, w, h)) == (w, h) whenever w starts at q_start,
    ends at q_goal and, for "two_layer", has the fixed intermediate waypoints (only h
    is encoded there; the waypoints argument is then ignored and may be None). Under
    "incremental" the goal is reached by the last segment, so q^{N+1} is not encoded.
    The result is not clipped to the bounds (see `initial_guess`).

    Args:
        encoding: the Encoding.
        waypoints: (N+2, D) in rad, start and goal included.
        intervals: (N+1,) in s.

    Returns:
        (n,) decision vector.
    """
    intervals = jnp.asarray(intervals)
    if intervals.shape != (encoding.n_waypoints + 1,):
        raise ValueError(f"intervals must have shape ({encoding.n_waypoints + 1},), got {intervals.shape}")
    if encoding.name == "two_layer":
        return intervals
    waypoints = jnp.asarray(waypoints)
    if waypoints.shape != (encoding.n_waypoints + 2, encoding.dof):
        raise ValueError(
            f"waypoints must have shape ({encoding.n_waypoints + 2}, {encoding.dof}), got {waypoints.shape}"
        )
    if encoding.name == "direct":
        inner = waypoints[1:-1]  # (N, D)
    else:
        inner = waypoints[1:-1] - waypoints[:-2]  # (N, D) dq^k = q^k - q^{k-1}
    dtype = jnp.result_type(waypoints, intervals)
    return jnp.concatenate([inner.reshape(-1).astype(dtype), intervals.astype(dtype)])  # (n,)


def straight_line(q_start, q_goal, n_waypoints: int, duration):
    """The straight joint-space line from start to goal, evenly split in space and time.

    q^k = q_start + k / (N+1) (q_goal - q_start), h_k = duration / (N+1).

    Args:
        q_start, q_goal: (D,) in rad.
        n_waypoints: N (static).
        duration: total time T in s.

    Returns:
        (waypoints (N+2, D) in rad, intervals (N+1,) in s).
    """
    q_start, q_goal = jnp.asarray(q_start), jnp.asarray(q_goal)
    fractions = jnp.linspace(0.0, 1.0, n_waypoints + 2, dtype=jnp.result_type(q_start, float))[:, None]  # (N+2, 1)
    waypoints = q_start + fractions * (q_goal - q_start)  # (N+2, D)
    intervals = jnp.full((n_waypoints + 1,), duration / (n_waypoints + 1), dtype=waypoints.dtype)  # (N+1,)
    return waypoints, intervals


def initial_guess(encoding: Encoding, duration):
    """A feasible-box seed x: the straight line (or the fixed waypoints), at constant speed.

    The waypoints are the straight joint-space line ("direct", "incremental") or the fixed
    waypoints ("two_layer"); the total time ``duration`` is split over the segments in
    proportion to their joint-space length (equal intervals for the straight line; equal
    intervals too when start, waypoints and goal all coincide). The vector is clipped
    into [lower, upper], so intervals may sum to slightly more or less than ``duration``.

    Args:
        encoding: the Encoding.
        duration: total time T in s.

    Returns:
        (n,) decision vector inside the bounds.
    """
    n = encoding.n_waypoints
    if encoding.name == "two_layer":
        waypoints = _with_ends(encoding, encoding.fixed_waypoints, encoding.q_start.dtype)  # (N+2, D)
    else:
        waypoints, _ = straight_line(encoding.q_start, encoding.q_goal, n, duration)
    lengths = jnp.linalg.norm(waypoints[1:] - waypoints[:-1], axis=1)  # (N+1,)
    total = jnp.sum(lengths)
    share = jnp.where(total > 0, lengths / jnp.where(total > 0, total, 1.0), 1.0 / (n + 1))  # (N+1,)
    x = encode(encoding, waypoints, duration * share)
    return jnp.clip(x, encoding.lower, encoding.upper)
