"""A fit's independent evaluations spread over the devices: the tangents of a forward-mode
program (Adam's gradient, LM's exact Jacobian) and the members of a batched rollout (a
finite-difference stencil, a global start's grid, a landscape row), a share of the rows on each
device in one compiled program (`jax.shard_map`).

On a CPU, one rollout of a calibration's few hundred particles runs only 1.4-1.8x faster on
this machine's 2 cores than on one; two programs side by side fill both. `sphjax calibrate`
therefore starts JAX with one CPU device per core (`sphjax.distributed.cpu_devices`, before
JAX's backend starts; not when the user set the count: XLA_FLAGS'
--xla_force_host_platform_device_count or JAX_NUM_CPU_DEVICES), as `sphjax ensemble` does. With one device (a notebook,
the tests, one GPU) `over_devices` is the plain vmapped function, the same program as before.
Measured (BENCHMARKS "Gradient cost", eighteenth session; `benchmarks/spread.py`): the lab
case's forward-mode gradient (two tangents) 0.73 of the vmapped one, its finite-difference
stencil (3 runs, padded to 4) 0.70; the Birnbaum case's stencil (4 runs) 0.64.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

ROWS = "rows"  # the mesh axis the rows are split over


def devices_for(rows: int) -> int:
    """How many devices `over_devices` splits `rows` rows over: the default backend's local
    devices, at most one per row; 1 in a multi-process run (the rows stay on this process)."""
    if jax.process_count() > 1:
        return 1
    return max(1, min(len(jax.local_devices()), rows))


def over_devices(fn):
    """fn(rows, *shared) -> a pytree whose every leaf leads with the rows' axis (fn vmaps over
    the rows itself) -> the same function with the rows split over `devices_for(len(rows))`
    devices, padded to a multiple of them with copies of the first row (dropped again)."""
    def run(rows, *shared):
        k = rows.shape[0]
        n = devices_for(k)
        if n == 1:
            return fn(rows, *shared)
        pad = -k % n
        if pad:
            rows = jnp.concatenate([rows, jnp.repeat(rows[:1], pad, axis=0)])
        mesh = Mesh(np.array(jax.local_devices()[:n]), (ROWS,))
        specs = (PartitionSpec(ROWS),) + (PartitionSpec(),) * len(shared)
        out = jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=PartitionSpec(ROWS),
                            check_vma=False)(rows, *shared)
        return jax.tree.map(lambda a: a[:k], out)

    return run
