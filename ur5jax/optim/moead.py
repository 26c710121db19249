"""MOEA/D with CDP inside the subproblem comparison (C-MOEA/D, thesis 3.3).

Zhang & Li 2007, "MOEA/D: a multiobjective evolutionary algorithm based on
decomposition", IEEE TEVC 11(6): one subproblem per individual with weights
uniform on the simplex, T nearest weights as its neighbourhood, mating and
replacement among neighbours. Li & Zhang 2009 (MOEA/D-DE, IEEE TEVC 13(2))
add the mating probability delta (else the whole population is the pool), the
cap nr on replacements per child and DE/rand/1 variation. Deb 2000's CDP
decides every replacement; optionally with the epsilon level of Takahama &
Sakai 2006 while the run is young (`epsilon_generations`; see `cdp.py` for
when plain CDP collapses the population and when the level does harm).

One generation (`step`):
1. For every subproblem i pick its pool: the neighbourhood B(i) with
   probability delta, else the whole population (Li & Zhang 2009, step 2.1).
2. Make one child per subproblem from parents of its pool: SBX + polynomial
   mutation (Zhang & Li 2007) or DE/rand/1 + polynomial mutation (Li & Zhang
   2009, step 2.2). In the "sequential" and "batched" updates all P children
   come from the population at the start of the generation, so they are
   evaluated in ONE `evaluate` call ("steady_state": step 4).
3. Update the ideal point with the children (Zhang & Li 2007, step 2.3);
   the nadir estimate is the worst value per objective of the population and
   the archive together, dominance-resistant points left out (see `nadir`);
   objectives are normalised by both.
4. Replacement (Li & Zhang 2009, step 2.4), child y of subproblem i visits the
   members j of its pool in random order (a whole-population pool: T random
   members, `visiting_order`) and takes the place of x_j when y is
   at least as good under CDP (at the generation's epsilon level) on
   g(. | w_j), at most nr times. Three variants:
   - "sequential": children applied one after another (i = 0..P-1) by
     `lax.scan`, each seeing the replacements of the ones before it, as in the
     papers' loop.
   - "batched": every child compares against the start-of-generation
     population and picks its (at most nr) subproblems at once; every
     subproblem then keeps the CDP-best of the children that chose it (each of
     which is at least as good as its current solution). nr still holds.
   - "steady_state": Zhang & Li 2007's own loop, steps 2 to 4 child by child:
     child i is mated from the population as children 0..i-1 left it,
     evaluated alone (P `evaluate` calls of one row), the ideal point and the
     normalisation updated by it, then it replaces as above
     (`steady_state_update`). What a later child is made from is then what
     the earlier ones found, as in pymoo's MOEA/D; the other two make every
     child from the start of the generation so that one call evaluates them.
   With `drop_copies` a child that equals one of its parents or its own
   subproblem's solution, bit for bit, takes no subproblem (see MOEADOptions).
5. The children enter the external archive.
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ur5jax import compiler, sorting
from ur5jax.optim.archive import Archive, archive_init, archive_update, dominance_sweep_2d, dominated_pairwise
from ur5jax.optim.cdp import (
    cdp_better, epsilon_level, initial_epsilon, state_epsilon)
from ur5jax.optim.common import (
    Evaluate, check_numbers, draw_uniforms, evaluate_population, initial_population, make_run, number,
    random_index, reference_point_from, register_options)
from ur5jax.optim.variation import de_rand_1, polynomial_mutation, sbx

DECOMPOSITIONS = ("weighted_sum", "tchebycheff", "pbi")
# Children per iteration of the sequential replacement's loop off the CPU
# (compiler.unroll): the thesis's P = 50 runs as one unrolled block, no loop at all.
REPLACEMENT_UNROLL = 64
VARIATIONS = ("sbx", "de")
UPDATES = ("sequential", "batched", "steady_state")
MAX_VISITS = 1024
"""Default cap on the subproblems a child mated from the whole population visits."""
_STATIC = {"static": True}


@register_options
@dataclasses.dataclass(frozen=True)
class MOEADOptions:
    """Options of MOEA/D. Static fields (marked) fix shapes or code paths and
    recompile when changed; the numbers are traced.

    Attributes:
      decomposition: "tchebycheff" (default), "weighted_sum" or "pbi" (static).
      variation: "sbx" (SBX + polynomial mutation) or "de" (DE/rand/1 +
        polynomial mutation, MOEA/D-DE) (static).
      update: "sequential" or "batched" replacement, or "steady_state" (each
        child mated after the one before it has replaced; P evaluations of one
        row per generation; with `normalise` the nadir is re-estimated after
        every child that replaced something or lowered the ideal, which makes
        a generation about twice as slow) (static).
        In Zhang & Li 2007's setting (T = nr = 20, not normalised) with
        pymoo's delta 0.9, steady_state is within 1.1x of pymoo's MOEA/D on
        ZDT1-6 and DTLZ1-2 (ZDT6 0.0038, generational 0.0058; README's fronts
        table) but collapses on MW1-3 under CDP and under the epsilon level,
        so the default stays "sequential".
      neighbourhood: T; None = 10 % of the population, at least 2 (static,
        read by `init`).
      archive_capacity: archive slots; None = population size (static, `init`).
      normalise: normalise objectives by the ideal and nadir estimates (static).
      max_visits: the most subproblems a child mated from the whole population
        visits for replacement (`visiting_order`); None = MAX_VISITS (static).
      drop_copies: a child equal to one of its parents or to its subproblem's
        current solution (every variable, `==`) replaces nothing; it is still
        evaluated and offered to the archive (static; off by default, the
        papers' rule). While CDP compares on the violation alone, neighbours
        hold equal solutions, SBX of two equal parents gives them back and
        polynomial mutation leaves a child unchanged with probability
        (1 - p_m)^n (about 36 %), so copies win ties and spread over the
        subproblems. The MOEA/D side of the duplicate elimination of NSGA-II
        (`NSGA2Options.eliminate_duplicates`, pymoo's default there; pymoo's
        MOEA/D keeps copies): measured over seeds 0-59 in README.md (sequential
        update: MW2 0.0259 -> 0.0213, level with pymoo's NSGA-II, the unconstrained
        problems, MW3 and C1-DTLZ1 unchanged; batched: no gain). Not the default:
        on the robot at the thesis size (direct, 2000 generations, seeds 0-4) it
        left 3 of 5 `shelf` seeds without a feasible path (none without it).
      steady_state_from: None (default) or a generation g > 0 from which on
        `update` is "steady_state" (with nr = steady_state_nr), the earlier
        generations run `update` as set (static). In README's fronts table
        (P = 100 x 250, 5 seeds) the epsilon level with the sequential update for 50
        generations, then the steady-state update with nr = 10, is within
        1.07x of the reference on all eleven benchmark problems (ZDT6 0.0040,
        epsilon level alone 0.0089) without the collapse the steady-state
        update alone causes on MW1 and MW2, whose outcome is set in the first
        generations. Not a default: on the robot at the thesis size (direct,
        seeds 0-1) it gave hypervolume 2513 / 2206 against CDP's 2866-3112.
        Under a vmap over states (the sweep's seeds) pass `optim.run(start=...)`,
        or the switch becomes a select that runs both updates every generation.
      steady_state_nr: nr after steady_state_from; None = nr.
      delta: probability of mating within the neighbourhood.
      nr: at most this many replacements per child.
      p_c: SBX crossover probability per pair.
      eta_c: SBX distribution index.
      eta_m: polynomial mutation distribution index.
      p_m: per-variable mutation probability; None = 1/n.
      theta: PBI penalty.
      de_f: DE scale factor F.
      de_cr: DE crossover rate CR.
      reference_point: (m,) reference point of the history's hypervolume;
        None = derived from the initial population (read by `init`).
      epsilon_generations: Tc, the generation at which the epsilon level of
        the constrained comparison reaches 0 (`cdp.epsilon_schedule`); 0 (the
        default) = CDP throughout, the thesis's rule. 0.8 x the run's
        generations solved MW1 but left the robot's paths in collision (both
        measured in cdp.py's docstring), so it is not the default.
      epsilon_exponent: cp of the epsilon schedule.
      epsilon_quantile: theta / P, epsilon(0) is the violation of the member at
        this quantile of the first population (read by `init`).
    """

    decomposition: str = dataclasses.field(default="tchebycheff", metadata=_STATIC)
    variation: str = dataclasses.field(default="sbx", metadata=_STATIC)
    update: str = dataclasses.field(default="sequential", metadata=_STATIC)
    neighbourhood: int | None = dataclasses.field(default=None, metadata=_STATIC)
    archive_capacity: int | None = dataclasses.field(default=None, metadata=_STATIC)
    normalise: bool = dataclasses.field(default=True, metadata=_STATIC)
    max_visits: int | None = dataclasses.field(default=None, metadata=_STATIC)
    drop_copies: bool = dataclasses.field(default=False, metadata=_STATIC)
    steady_state_from: int | None = dataclasses.field(default=None, metadata=_STATIC)
    steady_state_nr: int | None = number(None, 1)
    delta: float = number(0.9, 0.0, 1.0)         # Li & Zhang 2009, section IV-C
    nr: int = number(2, 1)                       # Li & Zhang 2009, section IV-C
    p_c: float = number(1.0, 0.0, 1.0)           # Zhang & Li 2007, section V-A
    eta_c: float = number(20.0, 0.0)             # Zhang & Li 2007, section V-A
    eta_m: float = number(20.0, 0.0)             # Zhang & Li 2007, section V-A
    p_m: float | None = number(None, 0.0, 1.0)   # None = 1/n, Zhang & Li 2007
    theta: float = number(5.0, 0.0)              # Zhang & Li 2007, section V-D
    de_f: float = number(0.5, 0.0, above=True)   # Li & Zhang 2009, section IV-C
    de_cr: float = number(1.0, 0.0, 1.0)         # Li & Zhang 2009, section IV-C
    reference_point: object = None
    epsilon_generations: float = number(0.0, 0.0)
    epsilon_exponent: float = number(2.0, 0.0, above=True)
    epsilon_quantile: float = number(0.2, 0.0, 1.0)   # Takahama & Sakai 2006: theta = 0.2 N

    def __post_init__(self):
        for name, allowed in (("decomposition", DECOMPOSITIONS), ("variation", VARIATIONS),
                              ("update", UPDATES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"MOEA/D {name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in ("max_visits", "steady_state_from"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
                raise ValueError(f"MOEADOptions.{name} must be a positive integer, got {value!r}")
        check_numbers(self)


class MOEADState(NamedTuple):
    """MOEA/D state; P = population, n = variables, m = objectives, T, C.

    Fields:
      x: (P, n) solution of each subproblem.
      f: (P, m) its objectives.
      cv: (P,) its violation.
      weights: (P, m) weight vector of each subproblem.
      neighbours: (P, T) int32 indices of the T nearest weights (self first).
      ideal: (m,) running ideal point (best value seen per objective).
      archive: the external archive (capacity C).
      reference_point: (m,) reference point of the history's hypervolume.
      key: PRNG key, split once per generation by `run`.
      generation: () int32, generations done.
    """

    x: Array
    f: Array
    cv: Array
    weights: Array
    neighbours: Array
    ideal: Array
    archive: Archive
    reference_point: Array
    key: Array
    generation: Array
    epsilon_0: Array


def uniform_weights(population: int, m: int) -> np.ndarray:
    """Weight vectors uniform on the (m-1)-simplex, one per subproblem.

    Simplex-lattice design (Das & Dennis 1998), as Zhang & Li 2007 section V-A:
    all w with components in {0, 1/H, ..., 1} summing to 1. For m = 2 this is
    w_i = (i/(P-1), 1 - i/(P-1)) for any P; for m >= 3 P must be a lattice size
    C(H+m-1, m-1).

    Returns:
      (P, m) float64.
    """
    if m == 1:
        return np.ones((population, 1))
    if m == 2:
        t = np.linspace(0.0, 1.0, population)
        return np.stack([t, 1.0 - t], axis=1)
    sizes = {math.comb(h + m - 1, m - 1): h for h in range(1, 200)}
    if population not in sizes:
        valid = sorted(s for s in sizes if s <= 10 * population)[:12]
        raise ValueError(f"MOEA/D with {m} objectives needs a simplex-lattice population size, "
                         f"one of {valid}...; got {population}")
    h = sizes[population]
    # Stars and bars: m - 1 bars among h + m - 1 slots split h units into m parts.
    points = [np.diff([-1, *bars, h + m - 1]) - 1
              for bars in itertools.combinations(range(h + m - 1), m - 1)]
    return np.asarray(points, np.float64) / h


def neighbourhoods(weights: np.ndarray, size: int) -> np.ndarray:
    """(P, T) int32 indices of the T weight vectors nearest to each (Euclidean),
    the vector itself first (Zhang & Li 2007, initialisation step 1.1)."""
    distance = np.linalg.norm(weights[:, None, :] - weights[None, :, :], axis=-1)   # (P, P)
    return np.argsort(distance, axis=1, kind="stable")[:, :size].astype(np.int32)


def scalarise(f: Array, weight: Array, ideal: Array, scale: Array, decomposition: str,
              theta) -> Array:
    """Subproblem value g(f | w) of the normalised objectives f' = (f - z*)/scale.

    Zhang & Li 2007 eqs. 1-4 (thesis 3-3..3-5):
      weighted sum  g = sum_k w_k f'_k
      Tchebycheff   g = max_k w_k |f'_k|  (a zero weight counts as 1e-6, so that
                    the boundary subproblems still see every objective)
      PBI           d1 = f'.w/|w|, d2 = |f' - d1 w/|w||, g = d1 + theta d2

    Args:
      f: (..., m) objectives.
      weight: (..., m) weights (broadcast against f).
      ideal: (m,) ideal point z*.
      scale: (m,) positive normalisation (nadir - ideal, or ones).
      decomposition: one of DECOMPOSITIONS.
      theta: PBI penalty.

    Returns:
      (...) g values.
    """
    normalised = (f - ideal) / scale                                           # (..., m)
    if decomposition == "weighted_sum":
        return jnp.sum(weight * normalised, axis=-1)
    if decomposition == "tchebycheff":
        return jnp.max(jnp.maximum(weight, 1e-6) * jnp.abs(normalised), axis=-1)
    direction = weight / jnp.linalg.norm(weight, axis=-1, keepdims=True)        # (..., m)
    d1 = jnp.sum(normalised * direction, axis=-1)
    d2 = jnp.linalg.norm(normalised - d1[..., None] * direction, axis=-1)
    return d1 + theta * d2


def finite_min(f: Array) -> Array:
    """(m,) smallest finite value per objective over all leading axes of f (..., m)."""
    f = f.reshape(-1, f.shape[-1])
    return jnp.min(jnp.where(jnp.isfinite(f), f, jnp.inf), axis=0)


def positive_scale(scale: Array) -> Array:
    """A normalisation (m,) with its non-positive or non-finite entries replaced by 1."""
    return jnp.where(jnp.isfinite(scale) & (scale > 0), scale, 1.0)


def normalisation(state: MOEADState, ideal: Array, options: MOEADOptions) -> Array:
    """(m,) the scale of the replacement's g: nadir - ideal (`nadir`), or ones when
    `options.normalise` is off.  ur5jax.refine normalises with it too."""
    if options.normalise:
        return positive_scale(nadir(state, ideal) - ideal)
    return jnp.ones_like(ideal)


TRADE_OFF = 0.01
"""alpha of `nadir`'s weak trade-off between objectives (a measured choice, see there)."""


def nadir(state: MOEADState, ideal: Array | None = None) -> Array:
    """(m,) nadir estimate: the worst finite value per objective over the
    population and the archive together, leaving out dominance-resistant points.

    Zhang & Li 2007 (section V-E) take the population's worst. That estimate
    feeds back on itself: once the population loses a stretch of the front
    (e.g. the far pieces of ZDT3's disconnected front), the nadir shrinks, the
    normalisation maps the rest onto all the weights and the lost stretch
    scores badly for every subproblem, so it never returns. The archive keeps
    its extreme points (infinite crowding), so its worst values only move when
    the front found moves; but the archive's worst alone collapses early on a
    concave front: on ZDT2 (n = 30) the first non-dominated points all lie near
    f1 = 0, the archive's f1 range shrank to 0.08 within 5 generations, every
    weight then scored f1 on that tiny scale and the population converged to
    f1 = 0 (IGD 0.46 and 0.02 in 2 of 10 seeds, P = 100, 250 generations). The
    worst of both cannot shrink below either: ZDT2 10/10 seeds at IGD 0.004,
    ZDT3 9/10 at 0.0045 (one missed a piece, 0.034).

    Dominance-resistant points (Ikeda, Kita & Kobayashi 2001, "Failure of
    Pareto-based MOEAs: does non-dominated really mean near to optimal?", CEC:
    non-dominated, yet far from the front, because they are a hair better in
    one objective and much worse in another) are left out. On ZDT4 (n = 10)
    the points at f1 ~ 0 keep a multimodal g in the tens to hundreds long
    after the rest of the front has g ~ 1; as the worst, they stretched f2's
    scale 20-100x beyond f1's, every weight then scored f1, the population
    collapsed onto f1 ~ 0 and g stalled. A point is dominance-resistant when
    no point dominates it but one dominates it under a weak trade-off (the
    relaxation Ikeda et al. call alpha-domination): with every objective
    first normalised by the worst of all, z = (f - ideal) / (worst - ideal),
    compare t_k = z_k + alpha sum_{j != k} z_j, alpha = TRADE_OFF = 0.01.
    Only points that nothing dominates can be left out, so the dominated
    members of the population still hold the scale open as above. Ikeda et
    al. relax dominance to rank a population; applying the relaxation to
    the nadir, and alpha = 0.01, are this project's choice, measured (median
    IGD of 5 seeds, P = 100, 250 generations, float32, sequential / batched
    update, without -> with the filter): ZDT4 0.198 / 0.244 -> 0.0098 /
    0.0104 (pymoo's MOEA/D 0.0085); ZDT6 WORSE, 0.0070 / 0.0084 -> 0.0092 /
    0.0105; C1-DTLZ1 WORSE, 0.0028 / 0.0020 -> 0.0032 / 0.0025 (one or two
    seeds moved); MW3 0.0079 / 0.0066 -> 0.0064 / 0.0075; DTLZ1 0.0025 /
    0.0023 -> 0.0022 / 0.0022; MW1 0.0112 / 0.131 -> 0.0105 / 0.128;
    ZDT1-3, DTLZ2 and MW2 within 0.0002. On the robot (sweep preset quick,
    seeds 0-2, median hypervolume) direct 3258 -> 3420, incremental 3916 ->
    3950, two_layer 3996 -> 3999.

    Args:
      state: the population (state.f) and the archive.
      ideal: (m,) the ideal point to normalise by; None = state.ideal.

    Returns:
      (m,) nadir estimate; -inf where no finite value is held. A row with a
      non-finite objective is not judged: its finite values count, as before.
    """
    ideal = state.ideal if ideal is None else ideal
    f = jnp.concatenate([state.f, state.archive.f.astype(state.f.dtype)])       # (P + C, m)
    present = jnp.concatenate([jnp.ones(state.f.shape[0], bool), state.archive.valid])
    judged = present & jnp.all(jnp.isfinite(f), axis=-1)                       # (P + C,)
    z = (f - ideal) / positive_scale(_worst(f, judged) - ideal)                 # (P + C, m)
    traded = z + TRADE_OFF * (jnp.sum(z, axis=-1, keepdims=True) - z)          # t_k
    resistant = ~_dominated(f, judged) & _dominated(traded, judged)            # (P + C,)
    return _worst(jnp.where(jnp.isfinite(f), f, -jnp.inf), present & ~resistant)


def _worst(f: Array, held: Array) -> Array:
    """(m,) the largest value per objective over the rows `held` of f (N, m)."""
    return jnp.max(jnp.where(held[:, None], f, -jnp.inf), axis=0)


def _dominated(f: Array, held: Array) -> Array:
    """(N,) bool: the held rows of f (N, m) that a held row dominates; a copy does
    not dominate, so copies of one point share its verdict. One sort for m = 2
    (`_dominated_2d`), (N, N) comparisons otherwise (`archive.dominated_pairwise`)."""
    return (_dominated_2d if f.shape[1] == 2 else dominated_pairwise)(f, held)


def _dominated_2d(f: Array, held: Array) -> Array:
    """`_dominated` for m = 2 by one sort, O(N log N) time and O(N) memory
    (`archive.dominance_sweep_2d`, which the archive's filter uses too)."""
    order, _, dominated = dominance_sweep_2d(f, held)
    return jnp.zeros(f.shape[0], bool).at[order].set(dominated) & held


def init(key: Array, evaluate: Evaluate, lower, upper, population: int,
         options: MOEADOptions, initial_x=None) -> MOEADState:
    """Initial MOEA/D state: uniform random population, evaluated once.

    Args:
      key: PRNG key (raw uint32 or typed).
      evaluate: x (P, n) -> (f (P, m), cv (P,)).
      lower, upper: (n,) bounds.
      population: P (static).
      options: MOEADOptions.
      initial_x: optional (P, n) first population (clipped to the bounds), e.g.
        perturbations of a planner's path; None = uniform in the bounds.

    Returns:
      MOEADState at generation 0; its archive holds the initial population's
      feasible non-dominated points.
    """
    x, f, cv, key_state = initial_population(key, evaluate, lower, upper, population, initial_x)
    return _initial_state(x, f, cv, key_state, options)


@compiler.jit
def _initial_state(x: Array, f: Array, cv: Array, key_state: Array,
                   options: MOEADOptions) -> MOEADState:
    """The rest of `init`: everything that does not need `evaluate`."""
    n, m = x.shape[1], f.shape[1]
    size = options.neighbourhood or max(2, math.ceil(0.1 * x.shape[0]))
    if not 2 <= size <= x.shape[0]:
        raise ValueError(f"MOEA/D neighbourhood must be in [2, {x.shape[0]}], got {size}")
    weights = uniform_weights(x.shape[0], m)
    capacity = options.archive_capacity or x.shape[0]
    archive = archive_update(archive_init(capacity, n, m, x.dtype), x, f, cv)
    return MOEADState(
        x=x, f=f, cv=cv,
        weights=jnp.asarray(weights, x.dtype),
        neighbours=jnp.asarray(neighbourhoods(weights, size)),
        ideal=finite_min(f),
        archive=archive,
        reference_point=reference_point_from(f, options.reference_point),
        key=key_state,
        generation=jnp.zeros((), jnp.int32),
        epsilon_0=initial_epsilon(cv, options.epsilon_quantile),
    )


def _choose_parents(u_first: Array, u_second: Array, from_neighbours: Array,
                    neighbours: Array) -> tuple[Array, Array]:
    """Two distinct members of every subproblem's pool, (P,) int32 each.

    Args:
      u_first, u_second: (P,) uniforms.
      from_neighbours: (P,) bool, pool = neighbourhood, else whole population.
      neighbours: (P, T) int32.
    """
    population, size = neighbours.shape
    pool_size = jnp.where(from_neighbours, size, population)                  # (P,)
    first = random_index(u_first, pool_size)
    second = (first + 1 + random_index(u_second, pool_size - 1)) % pool_size   # != first
    rows = jnp.arange(population)

    def member(position):
        return jnp.where(from_neighbours, neighbours[rows, jnp.minimum(position, size - 1)], position)

    return member(first), member(second)


def _child(u: dict[str, Array], x_i: Array, x_a: Array, x_b: Array, lower: Array, upper: Array,
           options: MOEADOptions) -> Array:
    """(n,) the child of subproblem i, polynomially mutated (Zhang & Li 2007, step
    2.2): one of the two SBX children of x_a, x_b (drawn by "pick"), or the
    DE/rand/1 trial vector of x_i, x_a, x_b (Li & Zhang 2009). `u` holds one
    subproblem's uniforms of `_draw_widths`."""
    p_m = 1.0 / x_i.shape[0] if options.p_m is None else options.p_m
    if options.variation == "sbx":
        child_1, child_2 = sbx(u["pair"], u["spread"], u["cross"], u["swap"], x_a, x_b,
                               lower, upper, options.eta_c, options.p_c)
        trial = jnp.where(u["pick"] < 0.5, child_1, child_2)
    else:
        trial = de_rand_1(u["cross"], u["repair"], x_i, x_a, x_b, lower, upper,
                          options.de_f, options.de_cr)
    return polynomial_mutation(u["mutate_r"], u["mutate"], trial, lower, upper, options.eta_m, p_m)


def _make_children(draws: dict[str, Array], x: Array, parent_a: Array, parent_b: Array,
                   lower: Array, upper: Array, options: MOEADOptions) -> Array:
    """(P, n) one child per subproblem (`_child`), all from the population x."""
    return jax.vmap(lambda u, x_i, x_a, x_b: _child(u, x_i, x_a, x_b, lower, upper, options))(
        draws, x, x[parent_a], x[parent_b])


def _is_copy(child: Array, *members: Array) -> Array:
    """(...) bool: the child (..., n) equals one of the members (..., n), every variable (`drop_copies`)."""
    return functools.reduce(jnp.logical_or, (jnp.all(child == member, axis=-1) for member in members))


def visit_width(population: int, neighbourhood: int, max_visits: int | None) -> int:
    """K of `visiting_order`: P (the papers' loop) up to max_visits (None = MAX_VISITS),
    then max_visits; never below T."""
    limit = MAX_VISITS if max_visits is None else max_visits
    return max(neighbourhood, min(population, limit))


def _draw_widths(n: int, visits: int, variation: str) -> dict[str, int]:
    """Uniforms per subproblem of one generation, by name (`common.draw_uniforms`)."""
    widths = dict(pool=1, first=1, second=1, visit=visits, mutate_r=n, mutate=n, cross=n)
    if variation == "sbx":
        widths.update(pair=1, pick=1, spread=n, swap=n)
    else:
        widths.update(repair=n)
    return widths


def visiting_order(u_visit: Array, from_neighbours: Array, neighbours: Array) -> tuple[Array, Array]:
    """The subproblems each child visits for replacement, in its visiting order.

    Li & Zhang 2009, step 2.4: the child visits the members of its pool in a
    random order until nr of them have taken it. A neighbourhood pool is its T
    members in the order of T uniforms. A whole-population pool is visited
    through K = u_visit.shape[1] entries: when K = P, all P subproblems in a
    uniformly random order (the papers' loop); when K < P (`max_visits`, for
    large populations), K subproblems drawn uniformly, a repeated draw skipped,
    so that the comparison costs O(P K) in time and memory rather than O(P^2),
    differing from the papers' loop only where fewer than nr of the K accept.

    Args:
      u_visit: (P, K) uniforms, K >= T.
      from_neighbours: (P,) bool, pool = neighbourhood, else whole population.
      neighbours: (P, T) int32.

    Returns:
      visits (P, K) int32 subproblem indices in visiting order, and valid
      (P, K) bool, False for a repeated draw and for the padding after a
      neighbourhood's T members.
    """
    population, size = neighbours.shape
    width = u_visit.shape[1]
    nearby = jnp.take_along_axis(neighbours, jnp.argsort(u_visit[:, :size], axis=1), axis=1)
    nearby = jnp.pad(nearby, ((0, 0), (0, width - size)))                     # (P, K)
    if width == population:                       # a uniformly random permutation of everyone
        anywhere = sorting.argsort(u_visit, axis=1).astype(jnp.int32)
        fresh = jnp.ones(anywhere.shape, bool)
    else:                                         # K draws; later copies of a draw are skipped
        anywhere = random_index(u_visit, population)
        order = sorting.argsort(anywhere, axis=1)                              # copies adjacent
        ordered = jnp.take_along_axis(anywhere, order, axis=1)
        copy = jnp.concatenate([jnp.zeros((population, 1), bool),
                                ordered[:, 1:] == ordered[:, :-1]], axis=1)
        fresh = ~jnp.put_along_axis(jnp.zeros(copy.shape, bool), order, copy, axis=1, inplace=False)
    in_neighbourhood = jnp.arange(width)[None, :] < size
    visits = jnp.where(from_neighbours[:, None], nearby, anywhere)
    valid = jnp.where(from_neighbours[:, None], in_neighbourhood, fresh)
    return visits, valid


def _first_accepting(accepts: Array, nr) -> Array:
    """Of the visits that accept the child (..., T) bool, in visiting order, the first nr."""
    return accepts & (jnp.cumsum(accepts, axis=-1) <= nr)


def sequential_replacement(g_current: Array, cv_current: Array, g_children: Array,
                           cv_children: Array, visits: Array, first: Array, nr) -> Array:
    """Children applied one after another (Li & Zhang 2009, step 2.4), by lax.scan.

    Child c (c = 0, 1, ...) visits the subproblems visits[c] in order and replaces
    x_j where it is at least as good under CDP (Deb 2000) on g(. | w_j) as
    whatever x_j is by then (possibly an earlier child), at most nr times.

    Args:
      g_current: (P,) g of each subproblem's current solution under its weight.
      cv_current: (P,) their violations.
      g_children: (P child, K) g of child c under the weight of visits[c, k].
      cv_children: (P child,) the children's violations.
      visits: (P child, K) int32, each child's visits in order (`visiting_order`).
      first: (P child, K) bool, False where a visit is skipped.
      nr: replacement cap per child.

    Returns:
      (P sub,) int32: the child that holds subproblem j at the end, -1 = none.
    """
    population = g_current.shape[0]

    def apply_child(carry, child):
        source, g_now, cv_now = carry
        index, g_c, cv_c, visits_c, first_c = child
        accepts = first_c & ~cdp_better(g_now[visits_c], cv_now[visits_c], g_c, cv_c)  # (T,)
        target = jnp.where(_first_accepting(accepts, nr), visits_c, population)  # P: dropped
        source = source.at[target].set(index, mode="drop")
        g_now = g_now.at[target].set(g_c, mode="drop")
        cv_now = cv_now.at[target].set(jnp.broadcast_to(cv_c, target.shape), mode="drop")
        return (source, g_now, cv_now), None

    start = (jnp.full((population,), -1, jnp.int32), g_current, cv_current)
    children = (jnp.arange(g_children.shape[0], dtype=jnp.int32), g_children, cv_children,
                visits, first)
    (source, _, _), _ = jax.lax.scan(apply_child, start, children,
                                     unroll=compiler.unroll(g_children.shape[0], limit=REPLACEMENT_UNROLL))
    return source


def batched_replacement(g_current: Array, cv_current: Array, g_children: Array,
                        cv_children: Array, visits: Array, first: Array, nr) -> Array:
    """All children at once: each subproblem keeps the CDP-best child that took it.

    Child c takes, in its visiting order, the first nr subproblems where it is at
    least as good under CDP as the start-of-generation solution; subproblem j
    then takes the CDP-best (Deb 2000 on g(. | w_j): feasible before infeasible,
    then smaller g, or smaller cv; ties to the lower child index) of the children
    that took it, so no child replaces more than nr subproblems. Three scatter-min
    passes over the (P, K) visits.

    Args and returns as `sequential_replacement`.
    """
    population = g_current.shape[0]
    cv_matrix = jnp.broadcast_to(cv_children[:, None], g_children.shape)        # (P child, T)
    accepts = first & ~cdp_better(g_current[visits], cv_current[visits], g_children, cv_matrix)
    target = jnp.where(_first_accepting(accepts, nr), visits, population)      # P: not taken

    def scatter_min(values, fill):
        return jnp.full((population,), fill, values.dtype).at[target].min(values, mode="drop")

    infeasible = (cv_matrix > 0).astype(jnp.int32)
    best_class = scatter_min(infeasible, 2)                                    # rule 1
    in_class = infeasible == best_class[jnp.minimum(target, population - 1)]
    value = jnp.where(in_class, jnp.where(cv_matrix > 0, cv_matrix, g_children), jnp.inf)
    best_value = scatter_min(value, jnp.inf)                                   # rules 2, 3
    is_best = in_class & (value == best_value[jnp.minimum(target, population - 1)])
    child = jnp.broadcast_to(jnp.arange(g_children.shape[0], dtype=jnp.int32)[:, None], target.shape)
    best_child = scatter_min(jnp.where(is_best, child, population), population)
    return jnp.where(best_child < population, best_child, -1)


def generation_draws(state: MOEADState, key: Array, options: MOEADOptions):
    """One generation's random choices (steps 1-2 and the visiting orders): the uniforms
    the children are made from (`_draw_widths`, "pool", "first", "second" and "visit"
    taken out), parents' indices a, b (P,) int32, visiting orders and their valid
    entries (P, K)."""
    population, n = state.x.shape
    width = visit_width(population, state.neighbours.shape[1], options.max_visits)
    u = draw_uniforms(key, population, state.x.dtype, **_draw_widths(n, width, options.variation))
    from_neighbours = u.pop("pool") < options.delta                            # (P,) bool
    parent_a, parent_b = _choose_parents(u.pop("first"), u.pop("second"), from_neighbours,
                                         state.neighbours)
    visits, first = visiting_order(u.pop("visit"), from_neighbours, state.neighbours)  # (P, K)
    return u, parent_a, parent_b, visits, first


def late_options(options: MOEADOptions) -> MOEADOptions:
    """The options of the generations from steady_state_from on: nr = steady_state_nr."""
    return options if options.steady_state_nr is None else dataclasses.replace(options, nr=options.steady_state_nr)


def step(state: MOEADState, key: Array, evaluate: Evaluate, lower: Array, upper: Array,
         options: MOEADOptions) -> MOEADState:
    """One MOEA/D generation (see the module docstring); P evaluations.

    Args:
      state: current state (its key is not read).
      key: PRNG key for this generation.
      evaluate: the problem.
      lower, upper: (n,) bounds.
      options: MOEADOptions.

    Returns:
      The next state (same generation counter; `run` advances it).
    """
    u, parent_a, parent_b, visits, first = generation_draws(state, key, options)
    if options.update == "steady_state":
        return steady_state_update(state, u, parent_a, parent_b, visits, first, evaluate, lower, upper, options)
    if options.steady_state_from is not None:                                   # two phases
        return jax.lax.cond(
            state.generation >= options.steady_state_from,
            lambda: steady_state_update(state, u, parent_a, parent_b, visits, first, evaluate, lower, upper,
                                        late_options(options)),
            lambda: _generational_update(state, u, parent_a, parent_b, visits, first, evaluate, lower, upper,
                                         options))
    return _generational_update(state, u, parent_a, parent_b, visits, first, evaluate, lower, upper, options)


def _generational_update(state: MOEADState, u: dict[str, Array], parent_a: Array, parent_b: Array,
                         visits: Array, first: Array, evaluate: Evaluate, lower: Array, upper: Array,
                         options: MOEADOptions) -> MOEADState:
    """Steps 2-5 for the "sequential" and "batched" updates: all P children from the
    start of the generation, evaluated in one call (arguments as `steady_state_update`)."""
    children = _make_children(u, state.x, parent_a, parent_b, lower, upper, options)  # (P, n)
    if options.drop_copies:                                                    # visits nothing
        first = first & ~_is_copy(children, state.x, state.x[parent_a], state.x[parent_b])[:, None]
    f_children, cv_children = evaluate_population(evaluate, children)           # (P, m), (P,)

    ideal = jnp.minimum(state.ideal, finite_min(f_children))                   # (m,) step 2.3
    scale = normalisation(state, ideal, options)                               # (m,)

    def g(f, weight):
        return scalarise(f, weight, ideal, scale, options.decomposition, options.theta)

    g_children = g(f_children[:, None, :], state.weights[visits])             # (P child, K)
    g_current = g(state.f, state.weights)                                       # (P,)
    replacement = sequential_replacement if options.update == "sequential" else batched_replacement
    epsilon = state_epsilon(state, options)
    source = replacement(g_current, epsilon_level(state.cv, epsilon), g_children,
                         epsilon_level(cv_children, epsilon), visits, first, options.nr)
    replaced = source >= 0                                                     # (P,) bool
    take = jnp.maximum(source, 0)
    x = jnp.where(replaced[:, None], children[take], state.x)
    f = jnp.where(replaced[:, None], f_children[take], state.f)
    cv = jnp.where(replaced, cv_children[take], state.cv)

    archive = archive_update(state.archive, children, f_children, cv_children)
    return state._replace(x=x, f=f, cv=cv, ideal=ideal, archive=archive)


def steady_state_update(state: MOEADState, draws: dict[str, Array], parent_a: Array, parent_b: Array,
                        visits: Array, first: Array, evaluate: Evaluate, lower: Array, upper: Array,
                        options: MOEADOptions) -> MOEADState:
    """Steps 2-4 of Zhang & Li 2007 one subproblem at a time (i = 0..P-1, lax.scan).

    Child i is mated from x[a_i], x[b_i] (and x_i for DE) as children 0..i-1 left
    them, evaluated alone, lowers the ideal point, and replaces, in its visiting
    order, at most nr subproblems j where it is at least as good under CDP on
    g(. | w_j), both it and x_j scored with that ideal and the nadir of the
    population as it is then together with the start-of-generation archive
    (`nadir`).
    The pools, parents' indices, visiting orders and uniforms are those of the
    other updates (drawn at the start of the generation); the children enter the
    archive after the last one. pymoo's MOEA/D runs this loop (in a random order
    of the subproblems, without normalisation, nr or CDP, and replacing in the
    neighbourhood also where the parents came from the whole population).

    Args:
      state: the start of the generation.
      draws: the uniforms of `_make_children`, (P, ...) each.
      parent_a, parent_b: (P,) int32 parents' indices.
      visits, first: (P, K) visiting orders and their valid entries (`visiting_order`).
      evaluate, lower, upper, options: as `step`.

    Returns:
      The next state.
    """
    (x, f, cv, ideal), (children, f_children, cv_children), _ = _steady_state_scan(
        state, draws, parent_a, parent_b, visits, first, evaluate, lower, upper, options)
    archive = archive_update(state.archive, children, f_children, cv_children)
    return state._replace(x=x, f=f, cv=cv, ideal=ideal, archive=archive)


def _steady_state_scan(state: MOEADState, draws, parent_a, parent_b, visits, first, evaluate: Evaluate,
                       lower: Array, upper: Array, options: MOEADOptions):
    """`steady_state_update`'s loop: ((x, f, cv, ideal) after the last child, (children,
    their f, their cv), and per child the population's f it met (P, P, m), the ideal
    (P, m) and the scale (P, m) it was scored with, which the tests read and
    steady_state_update drops)."""
    population = state.x.shape[0]
    epsilon = state_epsilon(state, options)

    def one_child(carry, inputs):
        x, f, cv, ideal, scale, stale = carry
        index, u, a, b, visits_i, first_i = inputs
        child = _child(u, x[index], x[a], x[b], lower, upper, options)           # (n,)
        if options.drop_copies:
            first_i = first_i & ~_is_copy(child, x[index], x[a], x[b])
        f_child, cv_child = evaluate_population(evaluate, child[None])           # (1, m), (1,)
        lowered = jnp.minimum(ideal, finite_min(f_child))
        # The scale is a function of the population's f and the ideal alone (the archive is
        # the generation's start): recomputed only where either changed since the last
        # child, so the same bits without the nadir's two sorts of P + C rows for each
        # child after one that replaced nothing (under a vmap the cond computes both).
        stale = stale | jnp.any(lowered != ideal)
        ideal = lowered
        if options.normalise:
            scale = jax.lax.cond(stale, lambda: normalisation(state._replace(f=f), ideal, options),
                                 lambda: scale)
        weights = state.weights[visits_i]                                     # (K, m)
        # Child and current solutions scored in one array: XLA:CPU rounds a division of one
        # row and of several differently (by an ulp), which would decide exact ties.
        size = visits_i.shape[0]
        g_both = scalarise(jnp.concatenate([jnp.broadcast_to(f_child, (size, f.shape[1])), f[visits_i]]),
                           jnp.concatenate([weights, weights]), ideal, scale, options.decomposition,
                           options.theta)                                       # (2K,)
        g_child, g_now = g_both[:size], g_both[size:]
        accepts = first_i & ~cdp_better(g_now, epsilon_level(cv[visits_i], epsilon), g_child,
                                        epsilon_level(cv_child, epsilon))       # (K,)
        replaces = _first_accepting(accepts, options.nr)                      # (K,)
        target = jnp.where(replaces, visits_i, population)                       # P: dropped
        met = (f, ideal, scale)
        x = x.at[target].set(child, mode="drop")
        f = f.at[target].set(f_child[0], mode="drop")
        cv = cv.at[target].set(cv_child[0], mode="drop")
        return (x, f, cv, ideal, scale, jnp.any(replaces)), ((child, f_child[0], cv_child[0]), met)

    inputs = (jnp.arange(population, dtype=jnp.int32), draws, parent_a, parent_b, visits, first)
    start = (state.x, state.f, state.cv, state.ideal, jnp.ones_like(state.ideal), jnp.array(True))  # stale: compute
    (x, f, cv, ideal, _, _), (made, met) = jax.lax.scan(one_child, start, inputs)
    return (x, f, cv, ideal), made, met


run = make_run(step)  # run(state, evaluate, lower, upper, generations, options, start=None)

