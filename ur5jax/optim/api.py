"""One front door for every optimiser: init / run / optimize by algorithm name.

    state = init(key, evaluate, lower, upper, algorithm="moead", population=P, **options)
    state, history = run(state, evaluate, lower, upper, generations=k, **options)
    result = make_result(state, history, **options)
or all three at once with `optimize`. `run` picks the algorithm from the type
of `state`, so k1 + k2 generations in two calls equal k1 + k2 in one, bit for
bit (the PRNG key travels in the state). Pass the same `evaluate` object on
every call: it is a static argument of the compiled loop, and another object
(even an equal lambda) compiles again.

`evaluate` maps x (P, n) -> (f (P, m), cv (P,)), cv >= 0, feasible iff cv == 0;
it is called once per generation on the whole population and must be
traceable by JAX.
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ur5jax.optim import moead, nsga2, pso
from ur5jax.optim.common import Evaluate, check_start


class _Algorithm(NamedTuple):
    module: Any
    options: type
    state: type


ALGORITHMS: dict[str, _Algorithm] = {
    "moead": _Algorithm(moead, moead.MOEADOptions, moead.MOEADState),
    "nsga2": _Algorithm(nsga2, nsga2.NSGA2Options, nsga2.NSGA2State),
    "pso": _Algorithm(pso, pso.PSOOptions, pso.PSOState),
}


def _algorithm(name: str) -> _Algorithm:
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {sorted(ALGORITHMS)}")
    return ALGORITHMS[name]


def algorithm_of(state) -> str:
    """The algorithm name of a state ("moead", "nsga2" or "pso")."""
    for name, algorithm in ALGORITHMS.items():
        if isinstance(state, algorithm.state):
            return name
    raise TypeError(f"not an optimiser state: {type(state).__name__}")


def make_options(algorithm: str, options=None, **overrides):
    """The frozen options dataclass of `algorithm`.

    Args:
      algorithm: "moead", "nsga2" or "pso".
      options: an options instance to start from (None = defaults).
      **overrides: fields to replace, e.g. decomposition="pbi", delta=0.8.

    Returns:
      MOEADOptions, NSGA2Options or PSOOptions.
    """
    cls = _algorithm(algorithm).options
    if options is None:
        options = cls()
    elif not isinstance(options, cls):
        raise TypeError(f"options for {algorithm!r} must be {cls.__name__}, got {type(options).__name__}")
    names = {field.name for field in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise TypeError(f"unknown {algorithm} option(s) {unknown}; known: {sorted(names)}")
    return dataclasses.replace(options, **overrides)


def init(key, evaluate: Evaluate, lower, upper, *, algorithm: str = "moead", population: int,
         options=None, initial_x=None, **overrides):
    """Initial state of `algorithm`: a random population, evaluated once.

    Args:
      key: PRNG key, e.g. jax.random.PRNGKey(seed) (a raw uint32 (2,) key
        checkpoints as a plain array).
      evaluate: x (P, n) -> (f (P, m), cv (P,)).
      lower, upper: (n,) bounds.
      algorithm: "moead", "nsga2" or "pso".
      population: P (static).
      options, **overrides: see `make_options`.
      initial_x: optional (P, n) first population (clipped to the bounds), e.g.
        perturbations of a planner's path; None = uniform in the bounds.

    Returns:
      MOEADState, NSGA2State or PSOState (NamedTuples of arrays; `jax.vmap`
      over `key` gives a batch of independent runs).
    """
    algorithm_ = _algorithm(algorithm)
    options = make_options(algorithm, options, **overrides)
    return algorithm_.module.init(key, evaluate, lower, upper, population, options, initial_x)


def run(state, evaluate: Evaluate, lower, upper, *, generations: int, options=None, start=None, **overrides):
    """Advance `state` by `generations` generations in one compiled `lax.scan`.

    Args:
      state: from `init` or an earlier `run`.
      evaluate: the same function as given to `init`.
      lower, upper: (n,) bounds.
      generations: k (static).
      options, **overrides: see `make_options`; the fields read by `init`
        only (neighbourhood, archive_capacity, reference_point) are ignored.
      start: None, or state.generation given apart (an int32 scalar), so that under a
        vmap over states it stays one number and a step's branch on the generation
        (MOEA/D's `steady_state_from`) is a branch, not a select of both sides
        (`common.make_run`); the result is that of None up to rounding.

    Returns:
      (state, history): history maps "hypervolume", "feasible_fraction",
      "archive_size", "min_cv" to (k,) arrays, one entry per generation.

    Raises:
      ValueError: `start` differs from state.generation (checked where both are
        concrete, i.e. outside jit and vmap).
    """
    check_start(start, state.generation)
    name = algorithm_of(state)
    options = _step_options(make_options(name, options, **overrides))
    return ALGORITHMS[name].module.run(state, evaluate, lower, upper, generations, options, start)


_INIT_ONLY = ("neighbourhood", "archive_capacity", "reference_point", "epsilon_quantile")


def _step_options(options):
    """Options with the fields only `init` reads reset to their defaults, so that
    they neither reach the compiled loop nor change its cache key."""
    fields = {field.name: field.default for field in dataclasses.fields(options)
              if field.name in _INIT_ONLY}
    return dataclasses.replace(options, **fields)


@dataclasses.dataclass(frozen=True)
class OptimizeResult:
    """What a run produced, as numpy arrays.

    Attributes:
      x: (P, n) final population (PSO: current positions).
      f: (P, m) its objectives.
      cv: (P,) its violations.
      front: (k, m) the archive's valid entries (feasible, non-dominated),
        sorted by f[:, 0]; k may be 0.
      archive_x: (k, n) their decision vectors, same order.
      history: name -> (generations,) per-generation arrays (see `run`).
      algorithm: "moead", "nsga2" or "pso".
      update: MOEA/D's update, "sequential", "batched" or "steady_state";
        "batched" for NSGA-II and PSO, whose whole population moves at once.
      evaluations: evaluate() rows spent, P * (1 + generations).
      options: the options dataclass used.
      state: the final state (to continue with `run`).
    """

    x: np.ndarray
    f: np.ndarray
    cv: np.ndarray
    front: np.ndarray
    archive_x: np.ndarray
    history: dict
    algorithm: str
    update: str
    evaluations: int
    options: Any
    state: Any


def make_result(state, history: dict, options=None, **overrides) -> OptimizeResult:
    """Package a (single, unbatched) state and its history into an OptimizeResult.

    Args:
      state: final state.
      history: dict of per-generation arrays (concatenate chunks first).
      options, **overrides: the options the run used.
    """
    name = algorithm_of(state)
    options = make_options(name, options, **overrides)
    valid = np.asarray(state.archive.valid)
    front = np.asarray(state.archive.f)[valid]
    archive_x = np.asarray(state.archive.x)[valid]
    order = np.lexsort(front.T[::-1]) if front.size else np.arange(0)          # by f1, then f2..
    return OptimizeResult(
        x=np.asarray(state.x), f=np.asarray(state.f), cv=np.asarray(state.cv),
        front=front[order], archive_x=archive_x[order],
        history={key: np.asarray(value) for key, value in history.items()},
        algorithm=name,
        update=getattr(options, "update", "batched"),
        evaluations=int(state.x.shape[0]) * (1 + int(state.generation)),
        options=options, state=state)


def optimize(evaluate: Evaluate, lower, upper, *, algorithm: str = "moead", population: int,
             generations: int, seed: int = 0, options=None, initial_x=None,
             **overrides) -> OptimizeResult:
    """Minimise `evaluate` over the box [lower, upper]: init + run + make_result.

    Args:
      evaluate: x (P, n) -> (f (P, m), cv (P,)), cv >= 0, feasible iff cv == 0.
      lower, upper: (n,) bounds.
      algorithm: "moead" (default), "nsga2" or "pso".
      population: P.
      generations: number of generations after the initial population.
      seed: PRNG seed (jax.random.PRNGKey(seed)).
      options, **overrides: algorithm options, see MOEADOptions,
        NSGA2Options, PSOOptions.
      initial_x: optional (P, n) first population, see `init`.

    Returns:
      OptimizeResult.
    """
    options = make_options(algorithm, options, **overrides)
    state = init(jax.random.PRNGKey(seed), evaluate, lower, upper, algorithm=algorithm,
                 population=population, options=options, initial_x=initial_x)
    state, history = run(state, evaluate, lower, upper, generations=generations, options=options)
    return make_result(state, history, options)


def concatenate_histories(histories: list[dict]) -> dict:
    """Join the histories of consecutive `run` chunks along the generation axis."""
    return {key: jnp.concatenate([h[key] for h in histories]) for key in histories[0]}
