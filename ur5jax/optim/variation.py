"""Variation operators, each written for ONE child (vmapped by the callers).

- SBX, simulated binary crossover (Deb & Agrawal 1995, "Simulated binary
  crossover for continuous search space", Complex Systems 9).
- Polynomial mutation in its bounded form (Deb & Goyal 1996; the bounded
  variant as in Deb & Deb 2014, "Analysing mutation schemes for real-parameter
  genetic algorithms", IJAISC 4, eq. 5-6).
- DE/rand/1 with binomial crossover (Storn & Price 1997), with r1 = i as in
  MOEA/D-DE (Li & Zhang 2009, IEEE TEVC 13(2), eq. 8).

All outputs are clipped into [lower, upper].

The kernels take their random numbers as arguments (uniform in [0, 1)) rather
than a key: the callers draw every random number of a generation in ONE
`jax.random.uniform` call (`common.draw_uniforms`), because on XLA:CPU each
separate threefry call site adds about a second of compile time.
"""
from __future__ import annotations

import jax.numpy as jnp
from jax import Array


def sbx(u: Array, u_cross: Array, parent_a: Array, parent_b: Array, lower: Array,
        upper: Array, eta: float | Array) -> tuple[Array, Array]:
    """Two children of SBX; every variable crosses with probability 1/2.

    Deb & Agrawal 1995: with u ~ U[0, 1), the spread factor is
      beta = (2u)^(1/(eta+1))             if u <= 1/2,
      beta = (1/(2(1-u)))^(1/(eta+1))     otherwise,
    and c1 = ((1+beta) a + (1-beta) b)/2, c2 = ((1-beta) a + (1+beta) b)/2.

    Args:
      u: (n,) uniforms for the spread factors.
      u_cross: (n,) uniforms; variable k crosses where u_cross[k] < 1/2.
      parent_a, parent_b: (n,) parents.
      lower, upper: (n,) bounds.
      eta: distribution index (larger = children closer to the parents).

    Returns:
      (c1, c2), each (n,), clipped to the bounds.
    """
    exponent = 1.0 / (eta + 1.0)
    beta = jnp.where(u <= 0.5, (2.0 * u) ** exponent,
                     (1.0 / (2.0 * (1.0 - u))) ** exponent)                  # (n,)
    crosses = u_cross < 0.5                                                    # (n,) bool
    beta = jnp.where(crosses, beta, 1.0)                                       # beta = 1: copy
    child_1 = 0.5 * ((1.0 + beta) * parent_a + (1.0 - beta) * parent_b)
    child_2 = 0.5 * ((1.0 - beta) * parent_a + (1.0 + beta) * parent_b)
    return jnp.clip(child_1, lower, upper), jnp.clip(child_2, lower, upper)


def polynomial_mutation(r: Array, u_mutate: Array, x: Array, lower: Array, upper: Array,
                        eta: float | Array, probability: float | Array) -> Array:
    """Bounded polynomial mutation, each variable with the given probability.

    Deb & Deb 2014, eq. 5-6: with d1 = (x - l)/(u - l), d2 = (u - x)/(u - l),
      r < 1/2: dq = (2r + (1-2r)(1-d1)^(eta+1))^(1/(eta+1)) - 1
      r >= 1/2: dq = 1 - (2(1-r) + 2(r-1/2)(1-d2)^(eta+1))^(1/(eta+1))
    and x' = x + dq (u - l).

    Args:
      r: (n,) uniforms for the perturbations.
      u_mutate: (n,) uniforms; variable k mutates where u_mutate[k] < probability.
      x: (n,) solution.
      lower, upper: (n,) bounds.
      eta: distribution index.
      probability: per-variable mutation probability (typically 1/n).

    Returns:
      (n,) mutated solution, clipped to the bounds.
    """
    span = upper - lower                                                       # (n,)
    safe_span = jnp.where(span > 0, span, 1.0)
    delta_1 = (x - lower) / safe_span
    delta_2 = (upper - x) / safe_span
    power = eta + 1.0
    left = (2.0 * r + (1.0 - 2.0 * r) * (1.0 - delta_1) ** power) ** (1.0 / power) - 1.0
    right = 1.0 - (2.0 * (1.0 - r) + 2.0 * (r - 0.5) * (1.0 - delta_2) ** power) ** (1.0 / power)
    delta_q = jnp.where(r < 0.5, left, right)                                  # (n,) in [-1, 1]
    mutates = u_mutate < probability                                           # (n,) bool
    mutated = jnp.where(mutates, x + delta_q * span, x)
    return jnp.clip(mutated, lower, upper)


def de_rand_1(u_cross: Array, x_i: Array, x_r2: Array, x_r3: Array, lower: Array,
              upper: Array, scale: float | Array, crossover_rate: float | Array) -> Array:
    """DE/rand/1/bin with r1 = i (Li & Zhang 2009, MOEA/D-DE, eq. 8).

    y_k = x_i,k + F (x_r2,k - x_r3,k) with probability CR, else x_i,k.

    Args:
      u_cross: (n,) uniforms; variable k takes the mutant where u_cross[k] < CR.
      x_i: (n,) the current solution of the subproblem (base vector, r1 = i).
      x_r2, x_r3: (n,) the two difference vectors' ends.
      lower, upper: (n,) bounds.
      scale: F.
      crossover_rate: CR.

    Returns:
      (n,) trial vector, clipped to the bounds.
    """
    crosses = u_cross < crossover_rate                                         # (n,) bool
    trial = jnp.where(crosses, x_i + scale * (x_r2 - x_r3), x_i)
    return jnp.clip(trial, lower, upper)
