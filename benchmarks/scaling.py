"""Scaling: a forward dam break with ~1M fluid particles for 200 steps on this CPU, float32 and
float64, each in its own process: throughput, peak RSS (resource.getrusage), XLA's temporary
memory of the compiled chunk (memory_analysis), and the float32-vs-float64 difference of the
particle positions after the 200 steps.

    python benchmarks/scaling.py [--n 1e6] [--steps 200] [--chunks 4]

The case's 1 m x 2 m column at dp = sqrt(2 m^2 / n) in its 6 m x 3 m tank; `rollout.simulate`
(the user's path: overflow check per chunk) with --chunks chunks of steps/chunks steps; the
first chunk compiles and is left out of the throughput. Prints JSON lines and the Markdown
table; asserts nothing. The load average is printed: the machine may be shared.
"""
import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

COLUMN_AREA = 2.0  # m^2


def one(n: float, steps: int, chunks: int, precision: str, out: str) -> dict:
    """One precision, in this process; final positions saved to `out` (.npy)."""
    import jax

    jax.config.update("jax_enable_x64", precision == "float64")
    from sphjax import case, rollout
    from sphjax.step import make_step, neighbor_search

    over = [f"dp={math.sqrt(COLUMN_AREA / n)!r}", f'precision="{precision}"']
    dt = case.build(case.load("dam_break", over))[0].dt  # the stable step at this dp
    over += [f"output_interval={steps / chunks * dt!r}", f"t_end={steps * dt!r}"]
    t0 = time.perf_counter()
    scene, particles, params = case.build(case.load("dam_break", over))
    build_s = time.perf_counter() - t0
    assert scene.n_frames * scene.steps_per_frame == steps, (scene.n_frames, scene.steps_per_frame)
    step = make_step(scene, particles)
    state = rollout.initial_state(scene, particles)
    t0 = time.perf_counter()
    nbrs = neighbor_search(scene).allocate(state.position)
    alloc_s = time.perf_counter() - t0
    summary = rollout.simulate(scene, particles, params, step=step, nbrs=nbrs, progress=False)
    chunk = rollout.make_chunk(step, scene.steps_per_frame)  # the program simulate ran
    mem = chunk.lower(state, params, nbrs).compile().memory_analysis()
    final = np.asarray(summary["final_state"].position[: scene.n_fluid], np.float64)
    np.save(out, final)
    return dict(precision=precision, n_fluid=scene.n_fluid, n_total=scene.n_total, dp=scene.dp,
                dt=scene.dt, steps=steps, build_s=build_s, alloc_s=alloc_s, wall_s=summary["wall_s"],
                first_chunk_s=summary["first_chunk_s"],
                particle_steps_per_s=summary["particle_steps_per_s"],
                reallocations=summary["reallocations"],
                neighbor_capacity=summary["neighbor_capacity"],
                temp_MB=mem.temp_size_in_bytes / 2**20 if mem else None,
                argument_MB=mem.argument_size_in_bytes / 2**20 if mem else None,
                peak_rss_MB=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                max_displacement_m=float(np.max(np.linalg.norm(
                    final - particles.position[: scene.n_fluid], axis=1))))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--chunks", type=int, default=4)
    ap.add_argument("--one", choices=["float32", "float64"], help=argparse.SUPPRESS)
    ap.add_argument("--save", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        print(json.dumps(one(a.n, a.steps, a.chunks, a.one, a.save)), flush=True)
        return
    rows, final = [], {}
    print(f"load average at start: {os.getloadavg()}, {os.cpu_count()} CPUs", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for precision in ("float32", "float64"):
            path = os.path.join(tmp, f"{precision}.npy")
            res = subprocess.run([sys.executable, __file__, "--n", str(a.n), "--steps",
                                  str(a.steps), "--chunks", str(a.chunks), "--one", precision,
                                  "--save", path], capture_output=True, text=True)
            if res.returncode:
                raise SystemExit(f"{precision} run failed:\n{res.stderr[-3000:]}")
            rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
            rows[-1]["load_avg_1min_after"] = os.getloadavg()[0]
            print(json.dumps(rows[-1]), flush=True)
            final[precision] = np.load(path)
    diff = np.linalg.norm(final["float32"] - final["float64"], axis=1)
    accuracy = dict(max_position_diff_m=float(diff.max()), median_position_diff_m=float(np.median(diff)),
                    float32_spacing_at_x_max_m=float(np.spacing(np.float32(final["float64"][:, 0].max()))))
    print(json.dumps(accuracy))
    print(f"load average at end: {os.getloadavg()}")
    print("\n| precision | fluid particles | steps | particle-steps/s | first chunk, with compile (s) "
          "| peak RSS (MB) | XLA temp (MB) | neighbour slots | load (1 min) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['precision']} | {r['n_fluid']:,} | {r['steps']} | {r['particle_steps_per_s']:.3g} "
              f"| {r['first_chunk_s']:.0f} | {r['peak_rss_MB']:.0f} | {r['temp_MB']:.0f} "
              f"| {r['neighbor_capacity']} | {r['load_avg_1min_after']:.1f} |")
    print(f"\nfloat32 vs float64 after {a.steps} steps: max |x32 - x64| = "
          f"{accuracy['max_position_diff_m']:.2e} m, median {accuracy['median_position_diff_m']:.2e} m "
          f"(max displacement {rows[1]['max_displacement_m']:.2e} m; float32 spacing at the largest "
          f"x: {accuracy['float32_spacing_at_x_max_m']:.1e} m)")


if __name__ == "__main__":
    main()
