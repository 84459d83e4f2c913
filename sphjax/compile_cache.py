"""JAX's persistent compilation cache for the `sphjax` commands: a program compiled once (a
case's rollout chunk, a fit's gradient, an ensemble's batch) is read back from disk by every
later process that compiles the same program (same case and sizes, same devices, same
jax/jaxlib), instead of compiled again. A fit at the lab case's dp 0.02 is about half
compiling (BENCHMARKS.md "Compiling once").

Where: $SPHJAX_CACHE if set (a directory; "off" turns the cache off), else
$XDG_CACHE_HOME/sphjax/xla (~/.cache/sphjax/xla), in a folder per CPU (`machine_key`: the
instruction set the programs were compiled for). When a command starts and finds it over
MAX_BYTES, the programs written longest ago are deleted down to 3/4 of it (`prune`). (JAX's own
size cap, jax_compilation_cache_max_size, scans the whole directory at every write: measured
37 ms per program at 1,000 entries, 146 ms at 3,000, i.e. 16 s more for a fit's 111 programs
once a few dozen runs have filled it.) A user's own JAX cache setting (JAX_COMPILATION_CACHE_DIR, or
jax.config's jax_compilation_cache_dir) is left as it is. In Python (a notebook, a script) call
`enable()` before the first computation to get the same.

Why a folder per CPU, and why XLA's own log is hushed: jaxlib 0.10.1's CPU loader compares the
features a program was compiled for with the host's and, finding LLVM's tuning flags
+prefer-no-gather/+prefer-no-scatter among the first but never the second (jax-ml/jax#38445,
openxla/xla#44565), logs two ERROR lines per program read back ("... could lead to execution
errors such as SIGILL", 222 lines for a warm fit) and loads it anyway. So the check is no
protection on a home directory shared between machines of different instruction sets (hence the
folder per CPU), and its lines are noise: `enable` raises XLA's C++ log threshold to FATAL
unless the user chose one (TF_CPP_MIN_LOG_LEVEL other than JAX's default 1) or a GPU plugin is
installed (whose own C++ messages matter). TF_CPP_MIN_LOG_LEVEL=0 shows everything again.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import platform
import stat
from pathlib import Path

import jax

ENV = "SPHJAX_CACHE"
OFF = ("off", "0", "no", "none", "false")
MAX_BYTES = 2 << 30        # 2 GiB; a lab-case fit writes ~2 MB, a run ~1 MB
MIN_COMPILE_S = 0.0        # every program: a fit's many small ones add up (measured: BENCHMARKS)
GPU_PLUGINS = ("jax_cuda12_plugin", "jax_cuda13_plugin", "jax_rocm60_plugin", "jax_rocm7_plugin")


def default_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "sphjax" / "xla"


def machine_key() -> str:
    """<architecture>-<hash of the CPU's feature flags> (Linux: /proc/cpuinfo's flags or
    Features line; elsewhere the processor's name): the folder of this CPU's programs."""
    flags = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split(":", 1)[1] for line in f
                          if line.split(":")[0].strip() in ("flags", "Features")), flags)
    except OSError:
        pass
    digest = hashlib.sha256(" ".join(sorted(flags.split())).encode()).hexdigest()[:12]
    return f"{platform.machine() or 'cpu'}-{digest}"


def enable(path: str | os.PathLike | None = None) -> Path | None:
    """Turn the persistent compilation cache on (before JAX compiles anything); returns its
    directory, or None when it stays off ($SPHJAX_CACHE=off, or the directory cannot be made)
    or the user's own JAX setting is kept (then nothing is changed)."""
    if jax.config.jax_compilation_cache_dir:  # (JAX reads JAX_COMPILATION_CACHE_DIR into it)
        return None
    choice = os.environ.get(ENV, "").strip()
    if path is None and choice.lower() in OFF:
        return None
    try:
        where = Path(path or choice or default_dir()).expanduser() / machine_key()
        where.mkdir(parents=True, exist_ok=True)
    except (OSError, RuntimeError):  # a read-only or unknown home: run without the cache
        return None
    prune(where, MAX_BYTES)
    jax.config.update("jax_compilation_cache_dir", str(where))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    if (os.environ.get("TF_CPP_MIN_LOG_LEVEL", "1") == "1"
            and not any(importlib.util.find_spec(m) for m in GPU_PLUGINS)):
        try:  # what jax.config's jax_logging_level sets, C++ only (a private module of JAX's)
            from jax._src.lib import utils
            utils.absl_set_min_log_level(3)
        except (ImportError, AttributeError):  # another JAX without it: its log stays as it is
            pass
    return where


def prune(where: Path, max_bytes: int) -> int:
    """Delete the files of `where` written longest ago until they total at most 3/4 of
    max_bytes, when they total more than max_bytes; returns how many were deleted."""
    files = []
    for p in Path(where).iterdir():
        try:
            st = p.stat()
        except OSError:  # deleted meanwhile by another process
            continue
        if stat.S_ISREG(st.st_mode):
            files.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in files)
    if total <= max_bytes:
        return 0
    deleted = 0
    for _, size, p in sorted(files, key=lambda f: f[0]):
        if total <= 0.75 * max_bytes:
            break
        try:
            p.unlink()
        except OSError:
            continue
        total -= size
        deleted += 1
    return deleted
