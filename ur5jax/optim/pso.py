"""Particle swarm optimisation as the thesis's chapter-5 experiment uses it.

Thesis eqs. 5-27 and 5-28, without inertia or acceleration constants:
  V = |N(0,1)| (pbest - X) + |N(0,1)| (gbest - X),     (5-27)
  X = X + V,                                            (5-28)
with a fresh half-normal draw per particle and per variable, and X clipped
into the bounds.

Constraints and several objectives, the choices made here:
- m == 1: pbest is replaced when the new position is at least as good under
  Deb 2000's CDP on f[:, 0]; gbest is the CDP-best pbest of the swarm.
- m >= 2: pbest is replaced when the new position constrained-dominates it
  (Deb et al. 2002), kept when pbest constrained-dominates the new one, and
  otherwise replaced with probability 1/2 (the rule of MOPSO, Coello, Pulido
  & Lechuga 2004). Each particle's gbest is a member of the external archive
  drawn uniformly (MOPSO draws it by hypercube density; uniform is the
  simplest unbiased choice); while the archive is empty (nothing feasible
  found yet) gbest is the pbest with the smallest violation.
The state's x, f, cv are the current positions; pbest is kept beside them.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array
from jax.scipy.special import ndtri

from ur5jax import compiler
from ur5jax.optim.archive import Archive, archive_init, archive_update
from ur5jax.optim.cdp import cdp_best_index, cdp_better, constrained_dominates
from ur5jax.optim.common import (
    Evaluate, draw_uniforms, evaluate_population, initial_population, make_run, random_index,
    reference_point_from, register_options)


@register_options
@dataclasses.dataclass(frozen=True)
class PSOOptions:
    """Options of PSO (eqs. 5-27, 5-28 have no tunable numbers).

    Attributes:
      archive_capacity: archive slots; None = population size (static, `init`).
      reference_point: (m,) reference point of the history's hypervolume;
        None = derived from the initial population (read by `init`).
    """

    archive_capacity: int | None = dataclasses.field(default=None, metadata={"static": True})
    reference_point: object = None


class PSOState(NamedTuple):
    """PSO state; P = particles, n = variables, m = objectives, C.

    Fields:
      x: (P, n) current positions.
      f: (P, m) their objectives.
      cv: (P,) their violations.
      best_x: (P, n) personal best positions (pbest).
      best_f: (P, m) their objectives.
      best_cv: (P,) their violations.
      archive: the external archive (capacity C).
      reference_point: (m,) reference point of the history's hypervolume.
      key: PRNG key, split once per generation by `run`.
      generation: () int32, generations done.
    """

    x: Array
    f: Array
    cv: Array
    best_x: Array
    best_f: Array
    best_cv: Array
    archive: Archive
    reference_point: Array
    key: Array
    generation: Array


def init(key: Array, evaluate: Evaluate, lower, upper, population: int,
         options: PSOOptions, initial_x=None) -> PSOState:
    """Initial swarm: uniform random positions, evaluated once; pbest = x.

    Args:
      key: PRNG key (raw uint32 or typed).
      evaluate: x (P, n) -> (f (P, m), cv (P,)).
      lower, upper: (n,) bounds.
      population: P (static).
      options: PSOOptions.
      initial_x: optional (P, n) first population (clipped to the bounds), e.g.
        perturbations of a planner's path; None = uniform in the bounds.

    Returns:
      PSOState at generation 0.
    """
    x, f, cv, key_state = initial_population(key, evaluate, lower, upper, population, initial_x)
    return _initial_state(x, f, cv, key_state, options)


@compiler.jit
def _initial_state(x: Array, f: Array, cv: Array, key_state: Array,
                   options: PSOOptions) -> PSOState:
    """The rest of `init`: everything that does not need `evaluate`."""
    capacity = options.archive_capacity or x.shape[0]
    archive = archive_update(archive_init(capacity, x.shape[1], f.shape[1], x.dtype), x, f, cv)
    return PSOState(x=x, f=f, cv=cv, best_x=x, best_f=f, best_cv=cv, archive=archive,
                    reference_point=reference_point_from(f, options.reference_point),
                    key=key_state, generation=jnp.zeros((), jnp.int32))


def _global_best(state: PSOState, u_leader: Array) -> Array:
    """(P, n) gbest of every particle (see the module docstring)."""
    population = state.x.shape[0]
    everyone = jnp.ones((population,), bool)
    if state.f.shape[1] == 1:
        best, _ = cdp_best_index(state.best_f[:, 0], state.best_cv, everyone)
        return jnp.broadcast_to(state.best_x[best], state.x.shape)
    size = jnp.sum(state.archive.valid, dtype=jnp.int32)                       # valid come first
    leader = random_index(u_leader, jnp.maximum(size, 1))                      # (P,)
    least_violating = jnp.argmin(state.best_cv)
    return jnp.where(size > 0, state.archive.x[leader], state.best_x[least_violating])


def step(state: PSOState, key: Array, evaluate: Evaluate, lower: Array, upper: Array,
         options: PSOOptions) -> PSOState:
    """One PSO generation (thesis 5-27, 5-28); P evaluations.

    Args:
      state: current state (its key is not read).
      key: PRNG key for this generation.
      evaluate: the problem.
      lower, upper: (n,) bounds.
      options: PSOOptions.

    Returns:
      The next state (same generation counter; `run` advances it).
    """
    population, n = state.x.shape
    u = draw_uniforms(key, population, state.x.dtype, personal=n, social=n, leader=1, coin=1)
    half_normal = lambda v: ndtri(0.5 + 0.5 * v)        # |N(0,1)| by inverse CDF, v in [0, 1)
    gbest = _global_best(state, u["leader"])                                   # (P, n)
    velocity = (half_normal(u["personal"]) * (state.best_x - state.x)
                + half_normal(u["social"]) * (gbest - state.x))               # (5-27)
    x = jnp.clip(state.x + velocity, lower, upper)                             # (5-28)
    f, cv = evaluate_population(evaluate, x)                                   # (P, m), (P,)

    if f.shape[1] == 1:
        replace = ~cdp_better(state.best_f[:, 0], state.best_cv, f[:, 0], cv)   # (P,) bool
    else:
        new_wins = constrained_dominates(f, cv, state.best_f, state.best_cv)
        old_wins = constrained_dominates(state.best_f, state.best_cv, f, cv)
        replace = new_wins | (~old_wins & (u["coin"] < 0.5))
    archive = archive_update(state.archive, x, f, cv)
    return state._replace(
        x=x, f=f, cv=cv,
        best_x=jnp.where(replace[:, None], x, state.best_x),
        best_f=jnp.where(replace[:, None], f, state.best_f),
        best_cv=jnp.where(replace, cv, state.best_cv),
        archive=archive)


run = make_run(step)  # run(state, evaluate, lower, upper, generations, options, start=None)
