"""The XLA options sphjax compiles its programs with: `jit` is jax.jit with them.

  xla_cpu_experimental_ynn_fusion_type = ""   no YNNPACK fusions (XLA:CPU)

jaxlib 0.10.1's XLA:CPU hands a large reduction to YNNPACK as a fusion of its own (a "ynn
fusion": above ~1,000 fluid particles, each rate's sum over the neighbour slots and the max
|M_ij| of the time-step bound), so the (Nf, K) slot expression is first written out by one
fusion and then read back by YNNPACK's; with none, XLA's own reduce fusion computes the
expression and sums it in one pass. The dam break's step at dp 0.02-0.005 (5,000-80,000 fluid
particles) and the lab case's at dp 0.007 run in 0.88-0.95 of the time, the same results to
float32 round-off (the summation order); the calibration sizes (240-550 particles) get no ynn
fusion either way (BENCHMARKS.md, "YNNPACK's reductions off"). The option is XLA:CPU's; other
platforms ignore it.

A program of your own around sphjax's step (a `jax.jit` of `rollout.scan_steps`, a gradient)
gets the same code with `sphjax.compile_options.jit` in place of `jax.jit`.
"""
import functools

import jax

OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}


def jit(fun, **kwargs):
    """jax.jit(fun, **kwargs) compiled with OPTIONS (as a decorator too: `@jit`). Called inside
    another trace (a jit, grad or make_jaxpr of your own, which JAX lets carry compiler options
    only at the top), that is, with a traced argument, it is the plain jax.jit: the outer
    program's options then apply."""
    return _Jitted(fun, kwargs)


class _Jitted:
    def __init__(self, fun, kwargs):
        self._top = jax.jit(fun, compiler_options=OPTIONS, **kwargs)
        self._inner = jax.jit(fun, **kwargs)
        functools.update_wrapper(self, fun)

    def __call__(self, *args, **kwargs):
        traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs)))
        return (self._inner if traced else self._top)(*args, **kwargs)

    def lower(self, *args, **kwargs):
        """The top-level program's `lower` (its `.compile()` applies OPTIONS)."""
        return self._top.lower(*args, **kwargs)
