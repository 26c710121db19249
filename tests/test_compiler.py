"""ur5jax.compiler: the probe of XLA options and the jit that applies them at the top level."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ur5jax import compiler, encodings, problem
from ur5jax.scene import load_scene


def test_accepted_drops_unknown_options_and_keeps_known_ones():
    kept = compiler.accepted({"xla_cpu_no_such_option_ur5jax": True, "xla_cpu_enable_fast_math": False})
    assert kept == {"xla_cpu_enable_fast_math": False}


def test_options_on_cpu_are_the_accepted_cpu_options():
    opts = compiler.options()
    if jax.default_backend() != "cpu":
        assert opts == {}
        return
    assert opts and set(opts) <= set(compiler.CPU_OPTIONS)
    assert all(compiler.CPU_OPTIONS[name] == value for name, value in opts.items())


def _kernel(x, power):
    return jnp.sum(jnp.sin(x) ** power, axis=-1)


def test_jit_matches_jax_jit_at_top_level_nested_and_under_vmap():
    fast = compiler.jit(_kernel, static_argnames="power")
    x = jnp.linspace(0.0, 3.0, 24).reshape(4, 6)
    expected = np.asarray(jax.jit(_kernel, static_argnames="power")(x, power=3))
    np.testing.assert_allclose(fast(x, power=3), expected, rtol=1e-12)
    # inside another jit the call is staged into the outer program (no options of its own),
    # with traced arguments and with constant ones alone (which jax refuses with options)
    np.testing.assert_allclose(jax.jit(lambda y: fast(y, power=3))(x), expected, rtol=1e-12)
    np.testing.assert_allclose(jax.jit(lambda s: s * fast(x, power=3))(2.0), 2.0 * expected, rtol=1e-12)
    np.testing.assert_allclose(jax.vmap(lambda row: fast(row, power=3))(x), expected, rtol=1e-12)
    assert fast.fun is _kernel and fast.__name__ == "_kernel"


def test_jit_does_not_recompile_on_a_second_call():
    fast = compiler.jit(lambda x, power: _kernel(x, power), static_argnames="power")
    x = jnp.ones((3, 6))
    fast(x, power=2)
    assert fast._cache_size() == 1
    fast(x + 1.0, power=2)
    assert fast._cache_size() == 1
    fast(x, power=3)  # a new static value compiles once more
    assert fast._cache_size() == 2


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="the YNNPACK fusions are XLA:CPU's")
def test_evaluator_compiles_without_ynnpack_fusions(robot64):
    if "xla_cpu_experimental_ynn_fusion_type" not in compiler.options():
        pytest.skip("this XLA has no YNNPACK fusion option")
    scene = load_scene(robot64, "thesis")
    enc = encodings.make_encoding("direct", 4, scene.q_start, scene.q_goal)
    evaluate = problem.make_evaluator(robot64, scene, enc, problem.ProblemConfig(samples_per_segment=2))
    x = jnp.tile(encodings.initial_guess(enc, 6.0), (3, 1))
    assert "__ynn_fusion" not in evaluate.lower(x).compile().as_text()


def test_evaluator_with_options_agrees_with_xla_defaults(robot64):
    """The options change fusion, not arithmetic: the same scores to rounding (float64).
    The reference is compiled with XLA's default emitter whatever XLA_FLAGS say
    (tests/conftest.py picks the classic one for the session's own jits)."""
    scene = load_scene(robot64, "thesis")
    enc = encodings.make_encoding("direct", 5, scene.q_start, scene.q_goal)
    evaluate = problem.make_evaluator(robot64, scene, enc, problem.ProblemConfig(samples_per_segment=3),
                                      breakdown=True)
    rng = np.random.default_rng(1)
    x = jnp.asarray(np.asarray(encodings.initial_guess(enc, 6.0)) + rng.normal(0, 0.3, (16, enc.lower.shape[0])))
    defaults = compiler.accepted({"xla_cpu_use_fusion_emitters": True})   # XLA's own default
    fast, default = evaluate(x), jax.jit(problem.score_population, compiler_options=defaults)(evaluate, x)
    assert float(jnp.max(fast[1])) > 0  # some paths violate constraints, so the breakdown is exercised
    for a, b in zip(fast, default):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("peel", [0, 1, 3, 6])
@pytest.mark.parametrize("start", [0, 2, 5, 9])
def test_peeled_while_loop_is_the_loop(peel, start):
    """Peeled iterations are kept only while the condition holds: the result and the
    number of body calls that count are the plain loop's, whether the loop needs fewer
    iterations than are peeled, as many, or more."""
    cond = lambda s: s[0] < 5
    body = lambda s: (s[0] + 1, s[1] * 2 + s[0])
    init = (jnp.int32(start), jnp.int32(1))
    want = jax.lax.while_loop(cond, body, init)
    got = jax.jit(lambda i: compiler.peeled_while_loop(cond, body, i, peel))(init)
    assert [int(v) for v in got] == [int(v) for v in want]


CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse sse2 ssse3 sse4_1 sse4_2 avx fma avx2
processor\t: 1
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse sse2 ssse3 sse4_1 sse4_2 avx fma avx2
"""


def test_host_cpu_names_the_model_and_the_widest_vector_extension():
    assert compiler.host_cpu(CPUINFO) == {"cpu": "AMD EPYC 7B13", "isa": "AVX2"}
    assert compiler.host_cpu(CPUINFO.replace(" avx2", " avx2 avx512f avx512bw"))["isa"] == "AVX-512"
    assert compiler.host_cpu(CPUINFO.replace(" avx fma avx2", ""))["isa"] == "SSE4.2"
    assert compiler.host_cpu("processor\t: 0\nflags\t: fpu\n") == {}      # no model name: nothing said
    here = compiler.host_cpu()
    assert here == {} or (set(here) == {"cpu", "isa"} and here["isa"] in ("AVX-512", "AVX2", "AVX", "SSE4.2", "other"))


def test_extra_options_apply_within_the_block_and_nest():
    base = compiler.options()
    with compiler.extra_options(xla_cpu_enable_fast_math=False, xla_cpu_no_such_option_ur5jax=1) as outer:
        assert outer == {**base, "xla_cpu_enable_fast_math": False} == compiler.options()
        with compiler.extra_options(xla_cpu_enable_fast_math=True, xla_backend_optimization_level=1) as inner:
            assert inner == {**base, "xla_cpu_enable_fast_math": True, "xla_backend_optimization_level": 1}
        assert compiler.options() == outer
    assert compiler.options() == base


def test_jit_compiles_once_per_set_of_extra_options():
    fast = compiler.jit(lambda x: _kernel(x, 2))
    x = jnp.linspace(0.0, 3.0, 24).reshape(4, 6)
    plain = np.asarray(fast(x))
    with compiler.extra_options(xla_backend_optimization_level=1):
        inside = np.asarray(fast(x))
        fast(x + 1.0)
        assert fast._cache_size() == 1   # the block's own program, compiled once
    fast(x + 1.0)
    assert fast._cache_size() == 1 and len(fast._tops) == 2
    np.testing.assert_allclose(inside, plain, rtol=1e-12)
