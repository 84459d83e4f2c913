"""Shared by the benchmark scripts: timing a compiled call and printing the Markdown table."""
import json
import time

import jax
import numpy as np


def time_call(f, *args, repeats: int = 3):
    """(first call s, median of `repeats` later calls s); the first includes compilation."""
    t0 = time.perf_counter()
    jax.block_until_ready(f(*args))
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        runs.append(time.perf_counter() - t0)
    return first, float(np.median(runs))


def print_rows(rows, columns):
    """JSON lines were printed as measured; here the table: columns = [(header, format fn)]."""
    print("\n| " + " | ".join(h for h, _ in columns) + " |")
    print("|" + "---|" * len(columns))
    for r in rows:
        print("| " + " | ".join(fmt(r) for _, fmt in columns) + " |")


def emit(row):
    print(json.dumps(row), flush=True)
