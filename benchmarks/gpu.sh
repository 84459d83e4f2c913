#!/usr/bin/env bash
# The GPU throughput table in one command (BENCHMARKS.md, "GPU"):
#
#   benchmarks/gpu.sh              # on a CUDA 12 machine: venv .venv-gpu with jax[cuda12]==0.10.1
#   benchmarks/gpu.sh --cpu-small  # the same benchmark on a CPU at N <= 2e4 and 8 members
#
# Makes (or reuses) the virtual environment $VENV (default .venv-gpu), installs the project with
# jax 0.10.1 and, on a GPU, its CUDA 12 plugin (jax[cuda12]), checks jax.devices() (a GPU run
# stops if JAX sees no GPU), then runs benchmarks/gpu_throughput.py. Extra arguments go to it.
set -euo pipefail
cd "$(dirname "$0")/.."
mode=gpu
if [[ "${1:-}" == "--cpu-small" ]]; then mode=cpu; shift; fi
venv=${VENV:-.venv-gpu}
jax_req='jax[cuda12]==0.10.1'
[[ $mode == cpu ]] && jax_req='jax==0.10.1'

if ! "$venv/bin/python" -c 'import jax, sphjax; assert jax.__version__ == "0.10.1"' 2>/dev/null ||
   { [[ $mode == gpu ]] && ! "$venv/bin/python" -c 'import jax_cuda12_plugin' 2>/dev/null; }; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q --upgrade pip
  "$venv/bin/pip" install -q "$jax_req" -e .
fi

if [[ $mode == cpu ]]; then
  export JAX_PLATFORMS=cpu
  "$venv/bin/python" -c 'import jax; print("jax.devices():", jax.devices())'
  exec "$venv/bin/python" benchmarks/gpu_throughput.py --cpu-small "$@"
fi
"$venv/bin/python" -c '
import jax
devs = jax.devices()
print("jax.devices():", devs)
if jax.default_backend() != "gpu":
    raise SystemExit("JAX sees no GPU (backend %r): check the NVIDIA driver (nvidia-smi) and "
                     "that jax[cuda12]==0.10.1 installed its plugin" % jax.default_backend())
'
exec "$venv/bin/python" benchmarks/gpu_throughput.py "$@"
