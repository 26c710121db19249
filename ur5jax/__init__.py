"""ur5jax: batched, JAX-compiled multi-objective path planning for the UR5 arm."""
