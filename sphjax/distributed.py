"""The devices of a JAX program, chosen before anything computes: several processes (hosts),
`initialize` (it validates the three command-line values and calls `jax.distributed.initialize`),
and one CPU device per core in one process, `cpu_devices` (`sphjax ensemble`, `sphjax
calibrate`: each device runs its share of a batch, and XLA keeps only ~1.5 of 2 cores busy with
one small rollout). Imports nothing that computes (which would start the backend), so that it
can run first."""
from __future__ import annotations

import os

import jax

from .case import CaseError

MAX_CPU_DEVICES = 8


def initialize(coordinator: str | None, num_processes: int | None,
               process_id: int | None) -> None:
    """Join a multi-process run: one call in every process, before anything computes with JAX
    (jax-md's whole package computes at import; sphjax imports only its partitioning).

    coordinator "HOST:PORT" (process 0 listens there), num_processes P >= 1, process_id
    0 <= i < P. All three or none (none: one process). CPU processes talk through gloo (jax's
    default `jax_cpu_collectives_implementation`)."""
    given = [v is not None for v in (coordinator, num_processes, process_id)]
    if not any(given):
        return
    if not all(given):
        raise CaseError("--coordinator, --num-processes and --process-id go together: give "
                        "all three (e.g. --coordinator 10.0.0.1:1234 --num-processes 2 "
                        "--process-id 0) or none")
    host, _, port = coordinator.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise CaseError(f"--coordinator {coordinator!r}: expected HOST:PORT, e.g. 127.0.0.1:1234")
    if num_processes < 1:
        raise CaseError(f"--num-processes {num_processes}: must be >= 1")
    if not 0 <= process_id < num_processes:
        raise CaseError(f"--process-id {process_id}: must be in 0..{num_processes - 1} "
                        f"(--num-processes {num_processes})")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id)


def cpu_devices(count: int | None = None) -> int | None:
    """Make JAX's CPU backend `count` devices (default: one per core this process may use, at
    most MAX_CPU_DEVICES, unless the user chose a count). Call before JAX runs anything; returns
    the count set, or None (left as it was: chosen by the user, or JAX already started)."""
    if count is None:
        if ("xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")
                or "JAX_NUM_CPU_DEVICES" in os.environ):
            return None
        cores = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                 else os.cpu_count())
        count = max(1, min(cores or 1, MAX_CPU_DEVICES))
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError:  # the backend has started (an in-process caller): keep its devices
        return None
    return count
