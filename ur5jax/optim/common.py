"""Bookkeeping shared by every optimiser: sampling, evaluation, history, the loop.

Each algorithm module writes only its `init` and its one-generation `step`;
`make_run` turns the step into the compiled multi-generation loop, and
`history_record` is the per-generation summary all of them report.

The PRNG key lives in the state (`state.key`): `run(state, ..., generations=k)`
takes no key, and splitting the stored key once per generation makes k1
generations followed by k2 generations the same computation as k1 + k2
generations, bit for bit. Each `step(state, key, ...)` itself receives its key
explicitly and never reads `state.key`.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ur5jax import compiler
from ur5jax.metrics import hypervolume
from ur5jax.optim.archive import Archive

Evaluate = Callable[[Array], tuple[Array, Array]]
"""x (P, n) -> (f (P, m), cv (P,)); cv >= 0, feasible iff cv == 0."""


def as_bounds(lower, upper) -> tuple[Array, Array]:
    """Bounds as float arrays of the default float dtype, (n,) each."""
    lower = jnp.asarray(lower, dtype=jnp.result_type(float))
    upper = jnp.asarray(upper, dtype=jnp.result_type(float))
    lower, upper = jnp.broadcast_arrays(lower, upper)
    if lower.ndim != 1:
        raise ValueError(f"lower and upper must be (n,) vectors, got shape {lower.shape}")
    return lower, upper


def evaluate_population(evaluate: Evaluate, x: Array) -> tuple[Array, Array]:
    """Call `evaluate` once on the whole population and check what comes back.

    Args:
      evaluate: the problem.
      x: (P, n) decision vectors.

    Returns:
      f (P, m) and cv (P,), in x's dtype; NaN objectives count as infeasible
      (cv = inf) so that they can never enter the archive or win a comparison.
    """
    f, cv = evaluate(x)
    f = jnp.asarray(f, x.dtype)
    cv = jnp.asarray(cv, x.dtype)
    population = x.shape[0]
    if f.ndim != 2 or f.shape[0] != population or cv.shape != (population,):
        raise ValueError(
            f"evaluate must map x ({population}, n) to f ({population}, m) and cv ({population},); "
            f"got f {f.shape} and cv {cv.shape}")
    broken = jnp.any(jnp.isnan(f), axis=1) | jnp.isnan(cv)                     # (P,) bool
    return f, jnp.where(broken, jnp.inf, jnp.maximum(cv, 0))


def uniform_population(key: Array, lower: Array, upper: Array, population: int) -> Array:
    """(P, n) points drawn uniformly in the box [lower, upper]."""
    u = jax.random.uniform(key, (population, lower.shape[0]), lower.dtype)
    return lower + u * (upper - lower)


def first_population(key: Array, lower: Array, upper: Array, population: int, initial_x=None) -> Array:
    """The initial population (P, n): `initial_x` clipped to the box when given (a seeded
    start, e.g. from a planner), else uniform in the box."""
    if initial_x is None:
        return uniform_population(key, lower, upper, population)
    initial_x = jnp.asarray(initial_x, lower.dtype)
    if initial_x.shape != (population, lower.shape[0]):
        raise ValueError(f"initial_x must have shape ({population}, {lower.shape[0]}), got {initial_x.shape}")
    return jnp.clip(initial_x, lower, upper)


class _StaticPart:
    """The static part of a problem: its pytree structure and its non-array leaves
    (functions, numbers), hashable and compared by value so that jit's cache finds it."""

    def __init__(self, treedef, leaves):
        self.treedef, self.leaves = treedef, leaves

    def __hash__(self):
        return hash((self.treedef, tuple(map(_identity, self.leaves))))

    def __eq__(self, other):
        return (isinstance(other, _StaticPart) and self.treedef == other.treedef
                and tuple(map(_identity, self.leaves)) == tuple(map(_identity, other.leaves)))


def _identity(leaf):
    return id(leaf) if callable(leaf) else leaf


def split_problem(evaluate: Evaluate) -> tuple[list, _StaticPart]:
    """(arrays, static) of `evaluate`: the array leaves of its pytree, traced when passed
    to a compiled program, and the rest. A plain function is one static leaf (it is
    compiled in as before); a pytree problem (`problem.Evaluator`) brings its scene as
    arrays, so every problem of the same shape shares one compiled loop."""
    leaves, treedef = jax.tree_util.tree_flatten(evaluate)
    is_array = [isinstance(leaf, (jax.Array, np.ndarray)) for leaf in leaves]
    arrays = [leaf if array else None for leaf, array in zip(leaves, is_array)]
    static = tuple(None if array else leaf for leaf, array in zip(leaves, is_array))
    return arrays, _StaticPart(treedef, static)


def join_problem(arrays: list, static: _StaticPart) -> Evaluate:
    """The inverse of `split_problem`."""
    leaves = [array if array is not None else leaf for array, leaf in zip(arrays, static.leaves)]
    return jax.tree_util.tree_unflatten(static.treedef, leaves)


def initial_population(key: Array, evaluate: Evaluate, lower, upper, population: int,
                       initial_x=None) -> tuple[Array, Array, Array, Array]:
    """`_initial_population` with the problem split into traced arrays and a static rest."""
    arrays, static = split_problem(evaluate)
    return _initial_population(key, arrays, static, lower, upper, population, initial_x)


@compiler.jit(static_argnames=("static", "population"))
def _initial_population(key: Array, arrays, static, lower, upper, population: int,
                        initial_x=None) -> tuple[Array, Array, Array, Array]:
    """The first population, evaluated once, and the key the state keeps.

    Only this small program depends on `evaluate`; each algorithm builds the
    rest of its initial state in a second program that depends on shapes
    alone, so that one compiles once for all problems of the same sizes.

    Args:
      key: PRNG key.
      evaluate: the problem.
      lower, upper: (n,) bounds.
      population: P.
      initial_x: optional (P, n) first population (see `first_population`).

    Returns:
      x (P, n), f (P, m), cv (P,), and the state's PRNG key.
    """
    evaluate = join_problem(arrays, static)
    lower, upper = as_bounds(lower, upper)
    key_x, key_state = jax.random.split(key)
    x = first_population(key_x, lower, upper, population, initial_x)           # (P, n)
    f, cv = evaluate_population(evaluate, x)                                   # (P, m), (P,)
    return x, f, cv, key_state


def reference_point_from(f: Array, reference_point) -> Array:
    """The reference point the history's hypervolume uses, (m,).

    The given one if not None; otherwise the initial population's worst value
    per objective plus 10 % of its range (each run then has its own; pass one
    explicitly to compare runs).
    """
    if reference_point is not None:
        return jnp.broadcast_to(jnp.asarray(reference_point, f.dtype), f.shape[1:])
    finite = jnp.where(jnp.isfinite(f), f, jnp.nan)
    worst = jnp.nanmax(finite, axis=0)
    best = jnp.nanmin(finite, axis=0)
    return worst + 0.1 * (worst - best)


def history_record(archive: Archive, cv: Array, reference_point: Array) -> dict[str, Array]:
    """One generation's summary.

    Keys:
      hypervolume: exact hypervolume of the archive w.r.t. the state's
        reference point (NaN when m > 2).
      feasible_fraction: share of the population with cv == 0.
      archive_size: number of valid archive entries (int32).
      min_cv: smallest violation in the population.
    """
    m = archive.f.shape[1]
    if m <= 2:
        volume = hypervolume(archive.f, reference_point, archive.valid)
    else:
        volume = jnp.asarray(jnp.nan, archive.f.dtype)
    return {
        "hypervolume": volume,
        "feasible_fraction": jnp.mean(cv <= 0).astype(archive.f.dtype),
        "archive_size": jnp.sum(archive.valid, dtype=jnp.int32),
        "min_cv": jnp.min(cv),
    }


def check_start(start, generation) -> None:
    """Raise ValueError where `start` (given apart, `make_run`) and the state's
    generation count are both concrete (outside jit and vmap) and differ."""
    concrete = not any(isinstance(v, jax.core.Tracer) for v in (start, generation))
    if start is not None and concrete and np.any(np.asarray(start) != np.asarray(generation)):
        raise ValueError(f"start must equal the state's generation count {np.asarray(generation).tolist()}, "
                         f"got {np.asarray(start).tolist()}")


def make_run(step: Callable[..., Any]) -> Callable[..., tuple[Any, dict[str, Array]]]:
    """Compile `generations` calls of `step` into one `lax.scan`.

    The returned function is
      run(state, evaluate, lower, upper, generations, options, start=None) -> (state, history)
    compiled with `generations` and the static part of `evaluate` (`split_problem`)
    as constants: pass the same function object each time, or pytree problems of
    one shape, to reuse the compiled loop; history maps each key of
    `history_record` to a (generations,) array.

    `start` (an int32 scalar, or None) is the generation count of `state`, given apart
    from state.generation: each step then sees the generation as start + i, which under
    a vmap over runs (the sweep's seeds, all at the same generation) stays one number,
    so that a `lax.cond` on it (MOEA/D's `steady_state_from`) is a branch and not a
    select that computes both sides every generation.  It must equal state.generation
    (`check_start`); the result is then that of None up to rounding (the branch
    compiles apart from the select).
    """

    def run(state, evaluate: Evaluate, lower, upper, generations: int, options, start=None):
        arrays, static = split_problem(evaluate)
        start = None if start is None else jnp.asarray(start, jnp.int32)
        return compiled_run(state, arrays, static, lower, upper, generations, options, start)

    @compiler.jit(static_argnames=("static", "generations"))
    def compiled_run(state, arrays, static, lower, upper, generations: int, options, start):
        evaluate = join_problem(arrays, static)
        lower, upper = as_bounds(lower, upper)

        def one_generation(state, generation):
            if generation is not None:  # unbatched under a vmap over states (make_run's docstring)
                state = state._replace(generation=generation.astype(state.generation.dtype))
            key, step_key = jax.random.split(state.key)
            state = step(state._replace(key=key), step_key, evaluate, lower, upper, options)
            state = state._replace(generation=state.generation + 1)
            return state, history_record(state.archive, state.cv, state.reference_point)

        generations_done = None if start is None else start + jnp.arange(generations, dtype=jnp.int32)
        return jax.lax.scan(one_generation, state, generations_done, length=generations)

    return run


def number(default, low=None, high=None, *, above=False):
    """A numeric options field with its allowed range [low, high] ((low, high]
    with above=True); None as a bound = unbounded. `check_numbers` enforces it."""
    return dataclasses.field(default=default, metadata={"range": (low, high, above)})


def check_numbers(options) -> None:
    """Raise ValueError naming the first numeric field that is not finite or lies
    outside its `number` range, or the first switch (a field whose default is a
    bool) that is not a bool: the string "false" would otherwise switch it on.
    Arrays and tracers (a vmapped hyperparameter) are not checked; None passes
    (it means "derive the value")."""
    for field in dataclasses.fields(options):
        if isinstance(field.default, bool):
            value = getattr(options, field.name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{type(options).__name__}.{field.name} must be True or False, got {value!r}")
            continue
        if "range" not in field.metadata:
            continue
        value = getattr(options, field.name)
        if value is None or not isinstance(value, (int, float, np.number)) or isinstance(value, bool):
            continue
        low, high, above = field.metadata["range"]
        inside = math.isfinite(value) and (low is None or (value > low if above else value >= low)) \
            and (high is None or value <= high)
        if not inside:
            bounds = f"{'(' if above else '['}{'-inf' if low is None else low}, {'inf' if high is None else high}]"
            raise ValueError(f"{type(options).__name__}.{field.name} must be finite and in {bounds}, "
                             f"got {value!r}")


def register_options(cls):
    """Freeze a dataclass of options and register it as a pytree.

    Fields whose metadata has static=True (sizes, choices of operator) go into
    the tree structure, so changing them recompiles; all others are leaves
    (numbers, traced under jit, so changing them does not recompile).
    """
    fields = dataclasses.fields(cls)
    static = [f.name for f in fields if f.metadata.get("static", False)]
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=static)


def draw_uniforms(key: Array, rows: int, dtype, **widths: int) -> dict[str, Array]:
    """Every random number of one generation from ONE `jax.random.uniform` call.

    On XLA:CPU each threefry call site costs about a second of compilation, so
    a step draws a single (rows, sum(widths)) block and slices it by name.

    Args:
      key: PRNG key.
      rows: leading size (usually the population).
      dtype: float dtype of the draws.
      **widths: name -> number of uniforms per row.

    Returns:
      name -> (rows, width) uniforms in [0, 1); a width of 1 gives (rows,).
    """
    block = jax.random.uniform(key, (rows, sum(widths.values())), dtype)
    draws, start = {}, 0
    for name, width in widths.items():
        piece = block[:, start:start + width]
        draws[name] = piece[:, 0] if width == 1 else piece
        start += width
    return draws


def random_index(u: Array, size) -> Array:
    """Integer in [0, size) from a uniform u in [0, 1), elementwise; int32."""
    return jnp.minimum(jnp.floor(u * size).astype(jnp.int32), jnp.asarray(size, jnp.int32) - 1)
