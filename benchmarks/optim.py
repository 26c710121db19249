"""Generations per second of MOEA/D on ZDT1 (P = 100, n = 30): ur5jax (JAX,
compiled) beside a plain NumPy implementation of the same algorithm, run in the
same process. Prints a table; compile time is reported apart.

Same semantics on both sides (ur5jax.optim.moead, sequential update):
Tchebycheff on objectives normalised by the running ideal and the archive's
nadir, SBX (eta 20) + polynomial mutation (eta 20, p = 1/n), neighbourhood
T = 10, delta = 0.9, nr = 2, CDP comparison, an external archive of 100
feasible non-dominated points pruned one at a time by crowding distance, and
the archive's hypervolume recorded every generation. The NumPy version
vectorises within a child and loops over children in Python, as a direct port
of the papers' loop would.

    python benchmarks/optim.py [--generations 200] [--population 100] [--n 30]
"""
from __future__ import annotations

import argparse
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from ur5jax.metrics import hypervolume
from ur5jax.optim import moead


def zdt1_jax(x):
    """ZDT1 (Zitzler, Deb & Thiele 2000), x (P, n) in [0, 1]."""
    g = 1.0 + 9.0 * jnp.mean(x[:, 1:], axis=1)
    return jnp.stack([x[:, 0], g * (1.0 - jnp.sqrt(x[:, 0] / g))], axis=1), jnp.zeros(x.shape[0])


def zdt1_numpy(x):
    g = 1.0 + 9.0 * np.mean(x[:, 1:], axis=1)
    return np.stack([x[:, 0], g * (1.0 - np.sqrt(x[:, 0] / g))], axis=1), np.zeros(x.shape[0])


# Both sides report the archive's hypervolume against this point, so the last
# column says whether they reached fronts of the same quality.
REFERENCE_POINT = np.array([1.1, 10.0])

# ------------------------------------------------------------ NumPy MOEA/D


def sbx_numpy(rng, a, b, lower, upper, eta):
    """SBX (Deb & Agrawal 1995), each variable with probability 1/2; (P, n) pairs."""
    u = rng.uniform(size=a.shape)
    beta = np.where(u <= 0.5, (2 * u) ** (1 / (eta + 1)), (1 / (2 * (1 - u))) ** (1 / (eta + 1)))
    beta = np.where(rng.uniform(size=a.shape) < 0.5, beta, 1.0)
    c1 = 0.5 * ((1 + beta) * a + (1 - beta) * b)
    c2 = 0.5 * ((1 - beta) * a + (1 + beta) * b)
    return np.clip(c1, lower, upper), np.clip(c2, lower, upper)


def polynomial_mutation_numpy(rng, x, lower, upper, eta, probability):
    """Bounded polynomial mutation (Deb & Deb 2014, eqs. 5-6)."""
    span = upper - lower
    d1, d2 = (x - lower) / span, (upper - x) / span
    r = rng.uniform(size=x.shape)
    power = eta + 1
    left = (2 * r + (1 - 2 * r) * (1 - d1) ** power) ** (1 / power) - 1
    right = 1 - (2 * (1 - r) + 2 * (r - 0.5) * (1 - d2) ** power) ** (1 / power)
    step = np.where(r < 0.5, left, right) * span
    return np.clip(np.where(rng.uniform(size=x.shape) < probability, x + step, x), lower, upper)


def crowding_prune_numpy(f, capacity):
    """Indices kept after removing the most crowded point one at a time."""
    keep = list(range(len(f)))
    while len(keep) > capacity:
        sub = f[keep]
        distance = np.zeros(len(keep))
        for k in range(f.shape[1]):
            order = np.argsort(sub[:, k], kind="stable")
            span = sub[order[-1], k] - sub[order[0], k]
            gaps = np.full(len(keep), np.inf)
            if span > 0:
                gaps[1:-1] = (sub[order[2:], k] - sub[order[:-2], k]) / span
            else:
                gaps[1:-1] = 0.0
            distance[order] += gaps
        del keep[int(np.argmin(distance))]
    return keep


class NumpyMOEAD:
    """MOEA/D (Zhang & Li 2007; Li & Zhang 2009) with sequential updates, NumPy."""

    def __init__(self, evaluate, n, population, seed, neighbourhood=10, capacity=100,
                 delta=0.9, nr=2, eta=20.0):
        self.rng = np.random.default_rng(seed)
        self.evaluate, self.delta, self.nr, self.eta = evaluate, delta, nr, eta
        self.lower, self.upper = np.zeros(n), np.ones(n)
        self.weights = moead.uniform_weights(population, 2)
        self.neighbours = moead.neighbourhoods(self.weights, neighbourhood)
        self.x = self.rng.uniform(size=(population, n))
        self.f, self.cv = evaluate(self.x)
        self.ideal = self.f.min(0)
        self.capacity = capacity
        self.archive_x, self.archive_f = np.zeros((0, n)), np.zeros((0, 2))
        self.archive(self.x, self.f, self.cv)
        self.reference = REFERENCE_POINT
        self.history = []

    def archive(self, x, f, cv):
        x = np.concatenate([self.archive_x, x[cv == 0]])
        f = np.concatenate([self.archive_f, f[cv == 0]])
        dominated = ((f[:, None] <= f[None]).all(-1) & (f[:, None] < f[None]).any(-1)).any(0)
        _, first = np.unique(f, axis=0, return_index=True)
        unique = np.zeros(len(f), bool)
        unique[first] = True
        keep = np.flatnonzero(~dominated & unique)
        keep = keep[crowding_prune_numpy(f[keep], self.capacity)]
        self.archive_x, self.archive_f = x[keep], f[keep]

    def tchebycheff(self, f, w, scale):
        """Zhang & Li 2007 eq. 2 on normalised objectives."""
        return np.max(np.maximum(w, 1e-6) * np.abs((f - self.ideal) / scale), axis=-1)

    def generation(self):
        rng, population, n = self.rng, *self.x.shape
        size = self.neighbours.shape[1]
        from_neighbours = rng.uniform(size=population) < self.delta
        pool_size = np.where(from_neighbours, size, population)
        first = np.floor(rng.uniform(size=population) * pool_size).astype(int)
        second = (first + 1 + np.floor(rng.uniform(size=population) * (pool_size - 1)).astype(int)) % pool_size
        rows = np.arange(population)
        pick = lambda p: np.where(from_neighbours, self.neighbours[rows, np.minimum(p, size - 1)], p)
        c1, c2 = sbx_numpy(rng, self.x[pick(first)], self.x[pick(second)], self.lower, self.upper, self.eta)
        children = np.where((rng.uniform(size=population) < 0.5)[:, None], c1, c2)
        children = polynomial_mutation_numpy(rng, children, self.lower, self.upper, self.eta, 1 / n)
        f_children, cv_children = self.evaluate(children)
        self.ideal = np.minimum(self.ideal, f_children.min(0))
        nadir = self.archive_f.max(0) if len(self.archive_f) else self.f.max(0)
        scale = np.where(nadir - self.ideal > 0, nadir - self.ideal, 1.0)
        for c in range(population):                     # children one after another
            pool = self.neighbours[c] if from_neighbours[c] else rows
            pool = rng.permutation(pool)
            g_child = self.tchebycheff(f_children[c], self.weights[pool], scale)
            g_now = self.tchebycheff(self.f[pool], self.weights[pool], scale)
            cv_now = self.cv[pool]
            child_cv = cv_children[c]
            # CDP (Deb 2000): the child replaces x_j unless x_j is strictly better.
            now_better = np.where((cv_now == 0) & (child_cv == 0), g_now < g_child,
                                  np.where((cv_now > 0) & (child_cv > 0), cv_now < child_cv,
                                           cv_now == 0))
            targets = pool[~now_better][: self.nr]
            self.x[targets], self.f[targets], self.cv[targets] = children[c], f_children[c], child_cv
        self.archive(children, f_children, cv_children)
        self.history.append(hypervolume(self.archive_f, self.reference))


# ----------------------------------------------------------------- timing


def time_jax(update, population, n, generations):
    lower, upper = jnp.zeros(n), jnp.ones(n)
    options = moead.MOEADOptions(update=update, reference_point=tuple(REFERENCE_POINT))
    start = time.perf_counter()
    state = moead.init(jax.random.PRNGKey(0), zdt1_jax, lower, upper, population, options)
    jax.block_until_ready(state)
    compiled = moead.run.lower(state, zdt1_jax, lower, upper, generations, options).compile()
    compile_s = time.perf_counter() - start
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        final, history = compiled(state, lower, upper, options)
        jax.block_until_ready((final, history))
        best = min(best, time.perf_counter() - start)
    return compile_s, generations / best, float(history["hypervolume"][-1])


def time_numpy(population, n, generations):
    solver = NumpyMOEAD(zdt1_numpy, n, population, seed=0)
    start = time.perf_counter()
    for _ in range(generations):
        solver.generation()
    return generations / (time.perf_counter() - start), solver.history[-1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=200)
    parser.add_argument("--population", type=int, default=100)
    parser.add_argument("--n", type=int, default=30)
    args = parser.parse_args()
    numpy_rate, numpy_hv = time_numpy(args.population, args.n, args.generations)
    rows = [("NumPy, sequential", "-", numpy_rate, numpy_hv)]
    for update in ("sequential", "batched"):
        compile_s, rate, hv = time_jax(update, args.population, args.n, args.generations)
        rows.append((f"ur5jax JAX, {update}", f"{compile_s:.2f}", rate, hv))
    print(f"MOEA/D on ZDT1, P = {args.population}, n = {args.n}, {args.generations} generations, "
          f"jax {jax.__version__} on {jax.devices()[0].platform} "
          f"({'float64' if jax.config.jax_enable_x64 else 'float32'})")
    print(f"| implementation | compile (s) | generations/s | vs NumPy | final HV, ref (1.1, 10) |")
    print(f"|---|---|---|---|---|")
    for name, compile_s, rate, hv in rows:
        print(f"| {name} | {compile_s} | {rate:,.0f} | {rate / numpy_rate:.1f}x | {hv:.4f} |")


if __name__ == "__main__":
    main()
