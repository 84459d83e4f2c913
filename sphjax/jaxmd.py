"""jax-md's `dataclasses`, `partition` and `space` modules, imported without its package's
`__init__` (what the neighbour search uses of jax-md: its cell list and neighbour lists)."""
import importlib.util
import sys


def _import_partitioning():
    """jax-md's `dataclasses`, `partition` and `space` without running its package `__init__`,
    which imports the whole of jax-md (its rigid bodies, energies, neural networks: flax, e3nn)
    and computes at import: 8-11 s and ~120 small compilations at every start of a process (a
    run, a notebook kernel, each process of an ensemble), against 0.1 s for these three.
    The package module stands in only while they load; a later `import jax_md` runs the whole
    package as usual and finds these same submodules."""
    stand_in = "jax_md" not in sys.modules  # else: already imported (by the user), use it
    if stand_in:
        sys.modules["jax_md"] = importlib.util.module_from_spec(importlib.util.find_spec("jax_md"))
    try:
        from jax_md import dataclasses, partition, space
    finally:
        if stand_in:
            del sys.modules["jax_md"]
    return dataclasses, partition, space


jax_md_dataclasses, partition, space = _import_partitioning()
