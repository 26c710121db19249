"""Variation operators, each written for ONE child or pair (vmapped by the callers).

- SBX, simulated binary crossover (Deb & Agrawal 1995, "Simulated binary
  crossover for continuous search space", Complex Systems 9), in the bounded
  form of Deb's reference NSGA-II code (nsga2-v1.1, `realcross`; the same
  operator as Deb, Sindhya & Okabe 2007, "Self-adaptive simulated binary
  crossover for real-parameter optimization", GECCO, eqs. 1-4): the spread
  factor's distribution is truncated at each bound, so a child never leaves
  the box and no probability mass piles up on a bound, and the two children's
  values are exchanged per variable with probability 1/2.
- Polynomial mutation in its bounded form (Deb & Goyal 1996; the bounded
  variant as in Deb & Deb 2014, "Analysing mutation schemes for real-parameter
  genetic algorithms", IJAISC 4, eqs. 5-6).
- DE/rand/1 with binomial crossover (Storn & Price 1997), with r1 = i and the
  out-of-box repair of MOEA/D-DE (Li & Zhang 2009, IEEE TEVC 13(2), step 2.2).

The kernels take their random numbers as arguments (uniform in [0, 1)) rather
than a key: the callers draw every random number of a generation in ONE
`jax.random.uniform` call (`common.draw_uniforms`), because on XLA:CPU each
separate threefry call site adds about a second of compile time.
"""
from __future__ import annotations

import jax.numpy as jnp
from jax import Array

SBX_EQUAL = 1e-14
"""Parents closer than this in a variable are not crossed there (Deb's EPS)."""


def sbx_spread(u: Array, beta: Array, eta: float | Array) -> Array:
    """Bounded SBX spread factor beta_q for uniforms u (Deb's `realcross`).

    The spread factor's density (Deb & Agrawal 1995) is
      p(b) = (eta+1)/2 b^eta for b <= 1,  (eta+1)/2 b^-(eta+2) for b > 1,
    truncated at b = beta, where beta puts the child on the bound; its mass up
    to beta is alpha/2 with alpha = 2 - beta^-(eta+1). Inverting the truncated
    CDF at u:
      beta_q = (u alpha)^(1/(eta+1))              if u <= 1/alpha,
      beta_q = (1/(2 - u alpha))^(1/(eta+1))      otherwise.

    Args:
      u: (...) uniforms in [0, 1).
      beta: (...) >= 1, the spread that reaches the bound on this side:
        1 + 2 (y1 - lower)/(y2 - y1) below, 1 + 2 (upper - y2)/(y2 - y1) above.
      eta: distribution index.

    Returns:
      (...) beta_q in [0, beta].
    """
    power = 1.0 / (eta + 1.0)
    alpha = 2.0 - beta ** -(eta + 1.0)
    inside = u * alpha
    # one power of the branch's base rather than both powers and a select of the results:
    # the same value, one power fewer per spread factor
    return jnp.where(u <= 1.0 / alpha, inside, 1.0 / (2.0 - inside)) ** power


def sbx(u_pair: Array, u_spread: Array, u_cross: Array, u_swap: Array, parent_a: Array,
        parent_b: Array, lower: Array, upper: Array, eta: float | Array,
        probability: float | Array = 1.0) -> tuple[Array, Array]:
    """Two children of bounded SBX, as Deb's reference NSGA-II code makes them.

    The pair crosses with the given probability (u_pair < probability), else
    both children copy their parents. Then per variable k, with probability
    1/2 (u_cross[k] < 1/2), and only where the
    parents differ by more than SBX_EQUAL and the bounds are apart: with
    y1 = min(a_k, b_k), y2 = max(a_k, b_k),
      c_low  = ((y1 + y2) - beta_q(beta_low)  (y2 - y1)) / 2,
      c_high = ((y1 + y2) + beta_q(beta_high) (y2 - y1)) / 2,
    one u per variable for both (`sbx_spread`); the first child takes c_high
    and the second c_low where u_swap[k] < 1/2, the other way round otherwise.
    Elsewhere the children copy their parents.

    Args:
      u_pair: () uniform; the pair crosses where u_pair < probability.
      u_spread: (n,) uniforms for the spread factors.
      u_cross: (n,) uniforms; variable k crosses where u_cross[k] < 1/2.
      u_swap: (n,) uniforms; the children's values are exchanged where < 1/2.
      parent_a, parent_b: (n,) parents inside [lower, upper].
      lower, upper: (n,) bounds.
      eta: distribution index (larger = children closer to the parents).
      probability: crossover probability of the pair (Deb et al. 2002: 0.9;
        Zhang & Li 2007: 1).

    Returns:
      (c1, c2), each (n,), inside the bounds.
    """
    y1 = jnp.minimum(parent_a, parent_b)
    y2 = jnp.maximum(parent_a, parent_b)
    crosses = (u_pair < probability) & (u_cross < 0.5) & (y2 - y1 > SBX_EQUAL) & (upper > lower)
    gap = jnp.where(crosses, y2 - y1, 1.0)                                     # no 0/0 where copied
    middle = y1 + y2
    c_low = 0.5 * (middle - sbx_spread(u_spread, 1.0 + 2.0 * (y1 - lower) / gap, eta) * gap)
    c_high = 0.5 * (middle + sbx_spread(u_spread, 1.0 + 2.0 * (upper - y2) / gap, eta) * gap)
    c_low = jnp.clip(c_low, lower, upper)              # rounding only: beta_q <= beta holds
    c_high = jnp.clip(c_high, lower, upper)
    swap = u_swap < 0.5
    child_1 = jnp.where(crosses, jnp.where(swap, c_high, c_low), parent_a)
    child_2 = jnp.where(crosses, jnp.where(swap, c_low, c_high), parent_b)
    return child_1, child_2


def polynomial_mutation(r: Array, u_mutate: Array, x: Array, lower: Array, upper: Array,
                        eta: float | Array, probability: float | Array) -> Array:
    """Bounded polynomial mutation, each variable with the given probability.

    Deb & Deb 2014, eqs. 5-6: with d1 = (x - l)/(u - l), d2 = (u - x)/(u - l),
      r <= 1/2: dq = (2r + (1-2r)(1-d1)^(eta+1))^(1/(eta+1)) - 1
      r >  1/2: dq = 1 - (2(1-r) + 2(r-1/2)(1-d2)^(eta+1))^(1/(eta+1))
    and x' = x + dq (u - l), which lies in [l, u] by construction.

    Args:
      r: (n,) uniforms for the perturbations.
      u_mutate: (n,) uniforms; variable k mutates where u_mutate[k] < probability.
      x: (n,) solution.
      lower, upper: (n,) bounds.
      eta: distribution index.
      probability: per-variable mutation probability (typically 1/n).

    Returns:
      (n,) mutated solution, inside the bounds.
    """
    span = upper - lower                                                       # (n,)
    safe_span = jnp.where(span > 0, span, 1.0)
    delta_1 = (x - lower) / safe_span
    delta_2 = (upper - x) / safe_span
    power = eta + 1.0
    # The same formulas through log1p / expm1: 1 - (1 - d)^p = -expm1(p log1p(-d)), and
    # b^(1/p) - 1 = expm1(log1p(b - 1) / p). In float32, 1 - d rounds to 1 for d below
    # 6e-8, so the direct form cannot move x finer than ~1e-7 of the span near a bound
    # (ZDT6 needs x down to ~1e-8: IGD 0.03-0.05 instead of 0.009 in float64).
    # Each variable needs one branch only: it is chosen before the transcendentals (four
    # per variable, not eight; the same values), r <= 1/2 moving towards the lower bound.
    lower_side = r <= 0.5
    delta = jnp.where(lower_side, delta_1, delta_2)
    reach = -jnp.expm1(power * jnp.log1p(-delta))                              # 1 - (1-d)^p
    weight = jnp.where(lower_side, 1.0 - 2.0 * r, 2.0 * r - 1.0)
    step = jnp.expm1(jnp.log1p(-weight * reach) / power)                       # dq below, -dq above
    delta_q = jnp.where(lower_side, step, -step)                               # (n,) in [-1, 1]
    mutates = (u_mutate < probability) & (span > 0)                            # (n,) bool
    mutated = jnp.where(mutates, x + delta_q * span, x)
    return jnp.clip(mutated, lower, upper)             # rounding only


def de_rand_1(u_cross: Array, u_repair: Array, x_i: Array, x_r2: Array, x_r3: Array,
              lower: Array, upper: Array, scale: float | Array,
              crossover_rate: float | Array) -> Array:
    """DE/rand/1/bin with r1 = i, as MOEA/D-DE makes its trial vector.

    Li & Zhang 2009, step 2.2, eq. 8:
      y_k = x_i,k + F (x_r2,k - x_r3,k) with probability CR, else x_i,k;
    an element outside the box is reset to a uniformly random value inside it
    (step 2.2, "repair").

    Args:
      u_cross: (n,) uniforms; variable k takes the mutant where u_cross[k] < CR.
      u_repair: (n,) uniforms for the repair of out-of-box elements.
      x_i: (n,) the current solution of the subproblem (base vector, r1 = i).
      x_r2, x_r3: (n,) the two difference vectors' ends.
      lower, upper: (n,) bounds.
      scale: F.
      crossover_rate: CR.

    Returns:
      (n,) trial vector, inside the bounds.
    """
    crosses = u_cross < crossover_rate                                         # (n,) bool
    trial = jnp.where(crosses, x_i + scale * (x_r2 - x_r3), x_i)
    outside = (trial < lower) | (trial > upper)
    return jnp.where(outside, lower + u_repair * (upper - lower), trial)
