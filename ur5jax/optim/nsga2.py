"""NSGA-II with constrained domination (Deb et al. 2002; Deb 2000).

One generation (`step`):
1. Binary tournaments on the crowded-comparison operator (Deb et al. 2002,
   section III-C): lower rank wins, then larger crowding distance; the
   contestants come from random permutations of the population laid end to
   end, two per P children, so each member enters two tournaments per P
   children (Deb's reference code, `_mating_pool`). The ranks
   come from constrained non-dominated sorting, so the tournament is Deb
   2000's constrained tournament: feasible beats infeasible, smaller cv beats
   larger, and among feasible solutions the Pareto rank decides.
2. SBX on consecutive winner pairs, then polynomial mutation: P children,
   evaluated in ONE `evaluate` call. By default (`eliminate_duplicates`, as
   pymoo's NSGA-II) twice as many are made and the first P that copy no parent
   and no earlier child are kept: while nothing is feasible the population
   converges on the violation alone, equal parents cross into copies of
   themselves, and copies fill the survivors' places. 60 seeds, float32, P =
   100 x 250: MW1 seeds with IGD < 0.01 18 -> 26 (pymoo 26), MW2 median IGD
   0.0253 -> 0.0212 (pymoo about 0.022), the unconstrained problems equal or
   better.
3. Elitist survival (section III-C, main loop): parents + children sorted
   into fronts by constrained domination (section VI-B), fronts filled in
   order, the last one cut by crowding distance.
4. The children enter the external archive.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from ur5jax import compiler, sorting
from ur5jax.optim.archive import Archive, archive_init, archive_update
from ur5jax.optim.cdp import (
    constrained_domination_matrix, epsilon_level, initial_epsilon, state_epsilon)
from ur5jax.optim.common import (
    Evaluate, check_numbers, draw_uniforms, evaluate_population, initial_population, make_run, number,
    reference_point_from, register_options)
from ur5jax.optim.ranking import crowding_distance, pareto_ranks
from ur5jax.optim.variation import polynomial_mutation, sbx


@register_options
@dataclasses.dataclass(frozen=True)
class NSGA2Options:
    """Options of NSGA-II. Static fields (marked) recompile when changed.

    Attributes:
      archive_capacity: archive slots; None = population size (static, `init`).
      p_c: SBX crossover probability per pair (Deb et al. 2002, section V: 0.9).
      eta_c: SBX distribution index (Deb et al. 2002, section V: 20).
      eta_m: polynomial mutation distribution index (20).
      p_m: per-variable mutation probability; None = 1/n.
      reference_point: (m,) reference point of the history's hypervolume;
        None = derived from the initial population (read by `init`).
      epsilon_generations, epsilon_exponent, epsilon_quantile: the epsilon
        level of the constrained domination, as MOEADOptions.
      eliminate_duplicates: make twice the children and keep the first P that
        copy neither a parent nor an earlier child (`_unique_first`), as pymoo's
        NSGA-II does by default (its mating repeats until P children are new);
        the evaluations stay P per generation (static).
    """

    archive_capacity: int | None = dataclasses.field(default=None, metadata={"static": True})
    p_c: float = number(0.9, 0.0, 1.0)
    eta_c: float = number(20.0, 0.0)
    eta_m: float = number(20.0, 0.0)
    p_m: float | None = number(None, 0.0, 1.0)
    reference_point: object = None
    epsilon_generations: float = number(0.0, 0.0)
    epsilon_exponent: float = number(2.0, 0.0, above=True)
    epsilon_quantile: float = number(0.2, 0.0, 1.0)
    eliminate_duplicates: bool = dataclasses.field(default=True, metadata={"static": True})

    def __post_init__(self):
        check_numbers(self)


class NSGA2State(NamedTuple):
    """NSGA-II state; P = population, n = variables, m = objectives, C.

    Fields:
      x: (P, n) population.
      f: (P, m) objectives.
      cv: (P,) violations.
      rank: (P,) int32 constrained non-domination rank (0 = best front).
      crowding: (P,) crowding distance within its front.
      archive: the external archive (capacity C).
      reference_point: (m,) reference point of the history's hypervolume.
      key: PRNG key, split once per generation by `run`.
      generation: () int32, generations done.
    """

    x: Array
    f: Array
    cv: Array
    rank: Array
    crowding: Array
    archive: Archive
    reference_point: Array
    key: Array
    generation: Array
    epsilon_0: Array


def init(key: Array, evaluate: Evaluate, lower, upper, population: int,
         options: NSGA2Options, initial_x=None) -> NSGA2State:
    """Initial NSGA-II state: uniform random population, evaluated and ranked.

    Args:
      key: PRNG key (raw uint32 or typed).
      evaluate: x (P, n) -> (f (P, m), cv (P,)).
      lower, upper: (n,) bounds.
      population: P (static).
      options: NSGA2Options.
      initial_x: optional (P, n) first population (clipped to the bounds), e.g.
        perturbations of a planner's path; None = uniform in the bounds.

    Returns:
      NSGA2State at generation 0.
    """
    x, f, cv, key_state = initial_population(key, evaluate, lower, upper, population, initial_x)
    return _initial_state(x, f, cv, key_state, options)


@compiler.jit
def _initial_state(x: Array, f: Array, cv: Array, key_state: Array,
                   options: NSGA2Options) -> NSGA2State:
    """The rest of `init`: everything that does not need `evaluate`."""
    rank = pareto_ranks(constrained_domination_matrix(f, cv))                  # (P,)
    capacity = options.archive_capacity or x.shape[0]
    archive = archive_update(archive_init(capacity, x.shape[1], f.shape[1], x.dtype), x, f, cv)
    return NSGA2State(
        x=x, f=f, cv=cv, rank=rank, crowding=crowding_distance(f, rank), archive=archive,
        reference_point=reference_point_from(f, options.reference_point), key=key_state,
        generation=jnp.zeros((), jnp.int32), epsilon_0=initial_epsilon(cv, options.epsilon_quantile))


def _tournament(a: Array, b: Array, rank: Array, crowding: Array) -> Array:
    """Winners of the binary tournaments a[k] against b[k] on (rank, -crowding), int32.

    Deb et al. 2002 crowded comparison: i beats j if rank_i < rank_j, or the
    ranks are equal and crowding_i > crowding_j; a full tie goes to a.
    """
    b_wins = (rank[b] < rank[a]) | ((rank[b] == rank[a]) & (crowding[b] > crowding[a]))
    return jnp.where(b_wins, b, a)


def _mating_pool(u_order: Array, rank: Array, crowding: Array, pairs: int) -> tuple[Array, Array]:
    """The parents of `pairs` crossovers, each (pairs,) int32, as Deb's reference
    NSGA-II code picks them (nsga2-v1.1, `selection`).

    The contestants are consecutive entries of random permutations of the
    population laid end to end, so every member enters two tournaments per
    permutation pair used (tournament selection without replacement, Goldberg &
    Deb 1991): the best member gets two copies per P children and the worst
    none, where drawing the contestants with replacement gives a member 0 to
    several copies by chance. The winners of tournaments 2k and 2k+1 are
    crossed. Deb's code needs P % 4 == 0; here the entries run on into the next
    permutation, so for odd P one tournament, and for P % 4 == 2 one pair, may
    span two permutations and meet a member with itself (the worst member then
    wins a place, or a member mates with itself).

    Args:
      u_order: (>= R * P,) uniforms, R = ceil(4 pairs / P) permutations' worth.
      rank, crowding: (P,) the population's ranks and crowding distances.
      pairs: number of crossovers.
    """
    population = rank.shape[0]
    permutations = _permutations(pairs, population)
    orders = jnp.argsort(u_order[:permutations * population].reshape(permutations, population),
                         axis=1)                                               # (R, P)
    contestants = orders.reshape(-1)[:4 * pairs].astype(jnp.int32)             # (4 pairs,)
    winners = _tournament(contestants[0::2], contestants[1::2], rank, crowding)  # (2 pairs,)
    return winners[0::2], winners[1::2]


def _permutations(pairs: int, population: int) -> int:
    """R = ceil(4 pairs / P): the permutations whose entries give the 4 pairs contestants."""
    return -(-4 * pairs // population)


def _unique_first(candidates: Array, x: Array, count: int) -> Array:
    """The first `count` rows of candidates (K, n) that equal no row of x (P, n) and
    no earlier candidate, in their order; (count, n). Where fewer are new, the
    copies fill the rest, earliest first.

    One sort of [x; candidates] on an integer key of each row, the row index
    breaking ties, puts equal rows next to each other, the earliest first: a
    row equal to its predecessor is a copy. The key mixes the bits of every
    value (`_row_key`) in integer arithmetic, which wraps and so gives equal
    rows equal keys whatever order XLA sums in (a floating-point projection
    did not: two equal rows projected 1 ulp apart). A sort, not all (P + K)^2
    row pairs, so large populations stay cheap; two different rows with one
    key can only hide a copy (left in), never make one, as the test for a copy
    compares the rows themselves.
    """
    rows = jnp.concatenate([x, candidates])                                    # (P + K, n)
    order = sorting.lexsort((jnp.arange(rows.shape[0]), _row_key(rows)))       # (P + K,)
    ordered = rows[order]
    copy_of_previous = jnp.concatenate(
        [jnp.zeros((1,), bool), jnp.all(ordered[1:] == ordered[:-1], axis=1)])
    copy = jnp.zeros(rows.shape[0], bool).at[order].set(copy_of_previous)[x.shape[0]:]  # (K,)
    keep = jnp.argsort(copy, stable=True)[:count]                              # new ones first
    return candidates[keep]


def _row_key(rows: Array) -> Array:
    """(N,) unsigned integer key of the rows (N, n): equal rows (-0.0 counted as
    0.0) get equal keys. Each value's bits are mixed (multiply by an odd
    constant per column, xor-shift) and the columns summed, all modulo 2^w."""
    width = rows.dtype.itemsize * 8
    unsigned = jnp.uint64 if width == 64 else jnp.uint32
    bits = jax.lax.bitcast_convert_type(rows + 0.0, unsigned)                   # (N, n)
    odd = (jnp.arange(rows.shape[1], dtype=unsigned) * unsigned(2) + unsigned(1)) * unsigned(0x9E3779B1)
    mixed = bits * odd
    mixed = mixed ^ (mixed >> unsigned(width // 2))
    return jnp.sum(mixed, axis=1, dtype=unsigned)


def step(state: NSGA2State, key: Array, evaluate: Evaluate, lower: Array, upper: Array,
         options: NSGA2Options) -> NSGA2State:
    """One NSGA-II generation (see the module docstring); P evaluations.

    Args:
      state: current state (its key is not read).
      key: PRNG key for this generation.
      evaluate: the problem.
      lower, upper: (n,) bounds.
      options: NSGA2Options.

    Returns:
      The next state (same generation counter; `run` advances it).
    """
    population, n = state.x.shape
    pairs = (population + 1) // 2 * (2 if options.eliminate_duplicates else 1)
    p_m = 1.0 / n if options.p_m is None else options.p_m
    order = -(-_permutations(pairs, population) * population // pairs)       # uniforms per pair, R P in all
    u = draw_uniforms(key, pairs, state.x.dtype, order=order, pair=1, spread=n,
                      cross=n, swap=n, mutate_r=2 * n, mutate=2 * n)
    parent_1, parent_2 = _mating_pool(u.pop("order").reshape(-1), state.rank, state.crowding,
                                      pairs)                                   # (pairs,) each

    def pair_children(u, x_1, x_2):
        child_1, child_2 = sbx(u["pair"], u["spread"], u["cross"], u["swap"], x_1, x_2, lower,
                               upper, options.eta_c, options.p_c)
        mutate = lambda r, m, c: polynomial_mutation(r, m, c, lower, upper, options.eta_m, p_m)
        return jnp.stack([mutate(u["mutate_r"][:n], u["mutate"][:n], child_1),
                          mutate(u["mutate_r"][n:], u["mutate"][n:], child_2)])

    children = jax.vmap(pair_children)(u, state.x[parent_1], state.x[parent_2])  # (pairs, 2, n)
    children = children.reshape(2 * pairs, n)                                  # (2 pairs, n)
    if options.eliminate_duplicates:
        children = _unique_first(children, state.x, population)                # (P, n)
    children = children[:population]
    f_children, cv_children = evaluate_population(evaluate, children)

    x = jnp.concatenate([state.x, children])                                   # (2P, n)
    f = jnp.concatenate([state.f, f_children])                                 # (2P, m)
    cv = jnp.concatenate([state.cv, cv_children])                              # (2P,)
    epsilon = state_epsilon(state, options)
    rank = pareto_ranks(constrained_domination_matrix(f, epsilon_level(cv, epsilon)), needed=population)
    crowding = crowding_distance(f, rank)
    survivors = jnp.lexsort((-crowding, rank))[:population]                    # (P,)
    archive = archive_update(state.archive, children, f_children, cv_children)
    return state._replace(x=x[survivors], f=f[survivors], cv=cv[survivors],
                          rank=rank[survivors], crowding=crowding[survivors], archive=archive)


run = make_run(step)  # run(state, evaluate, lower, upper, generations, options, start=None)
