"""Several processes (hosts) in one JAX program: `initialize` validates the three command-line
values and calls `jax.distributed.initialize`. Imports nothing that computes (which would start
the backend), so that it can run first."""
from __future__ import annotations

import jax

from .case import CaseError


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
