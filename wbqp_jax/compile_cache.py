"""The persistent XLA compilation cache, keyed to this machine; and the process's memory-map cap.

MJX + QP programs take tens of seconds to compile on a CPU, so every entry point (demo, CLIs, notebooks,
tests) turns on JAX's persistent compilation cache. XLA:CPU stores native code compiled for the host's
instruction set (AVX-512, AMX, ...) and the loader does not always reject an entry compiled for another
CPU or another jaxlib build: it can abort the process inside `deserialize_executable`. A home directory
shared between machines (CI runners, clusters, containers) therefore gets one cache folder per
(jaxlib build, CPU) fingerprint, never one folder for all.

    WBQP_JAX_CACHE_DIR   root of the cache (default ~/.cache/wbqp_jax/jax); the fingerprint folder
                         goes below it
    WBQP_JAX_CACHE=0     turn the persistent cache off
    JAX_COMPILATION_CACHE_DIR   if set, used as is (no fingerprint folder): the user's explicit choice

Compiled programs also hold memory maps, which Linux caps per process (`relieve_maps`, below).
"""

from __future__ import annotations

import hashlib
import os
import platform
import time
import warnings
from pathlib import Path


def _cpu_identity() -> str:
    """CPU model and feature flags (Linux /proc/cpuinfo; elsewhere the platform's processor string)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor()
    keep = ("model name", "flags", "Features", "CPU implementer", "CPU part")
    seen = {}
    for ln in lines:
        key, _, value = ln.partition(":")
        key = key.strip()
        if key in keep and key not in seen:
            seen[key] = value.strip()
    return "|".join(f"{k}={seen[k]}" for k in sorted(seen))


def _jaxlib_identity() -> str:
    """jaxlib version plus size and mtime of its native extension (an in-place reinstall changes them)."""
    import jaxlib
    import jaxlib.version

    parts = [jaxlib.version.__version__]
    root = Path(jaxlib.__file__).parent
    for so in sorted(root.glob("_jax*.so")) + sorted(root.glob("xla_extension*.so")):
        st = so.stat()
        parts.append(f"{so.name}:{st.st_size}:{int(st.st_mtime)}")
    return "|".join(parts)


def cache_dir(root: str | os.PathLike | None = None) -> Path:
    """The fingerprinted cache folder under `root` (default `$WBQP_JAX_CACHE_DIR` or ~/.cache/wbqp_jax/jax)."""
    root = Path(root or os.environ.get("WBQP_JAX_CACHE_DIR") or Path.home() / ".cache" / "wbqp_jax" / "jax")
    ident = "\n".join([platform.machine(), _cpu_identity(), _jaxlib_identity()])
    digest = hashlib.sha256(ident.encode()).hexdigest()[:16]
    return root.expanduser() / f"{platform.machine()}-{digest}"


def enable_compilation_cache(min_compile_secs: float = 0.5, root: str | os.PathLike | None = None) -> Path | None:
    """Point JAX's persistent compilation cache at `cache_dir(root)`; returns the folder (None if turned off).

    Programs that compile faster than `min_compile_secs` are not stored. Call before the first compile.
    """
    import jax

    if os.environ.get("WBQP_JAX_CACHE", "1") == "0":
        return None
    explicit = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    path = Path(explicit) if explicit and root is None else cache_dir(root)
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_secs))
    return path


# --- the process's memory maps ------------------------------------------------------------------
#
# XLA:CPU maps the code of every compiled program into its own memory regions, three per kernel (code,
# read-only data, data): one `solve_qp` program of a new shape takes about 650 (benchmarks/RESULTS.md,
# "Many shapes in one process"). Linux caps a process at `vm.max_map_count` (65 530 by default), and
# XLA aborts the whole process (SIGABRT, "Cannot allocate memory" in an LLVM compile) when a compile
# crosses it: about 100 new shapes in one process. Only freeing compiled programs unmaps their code.

MAPS_FRACTION = 0.75
"""Share of `vm.max_map_count` above which `relieve_maps` frees every compiled program: the remaining
quarter (≈ 16 000 maps) holds ~25 more solver programs."""

_warned = set()
_last_check = [0.0]


def map_usage() -> tuple[int, int] | None:
    """(memory maps this process holds, the kernel's cap `vm.max_map_count`); None off Linux."""
    try:
        with open("/proc/self/maps", "rb") as f:
            used = sum(1 for _ in f)
        with open("/proc/sys/vm/max_map_count") as f:
            cap = int(f.read())
    except (OSError, ValueError):
        return None
    return used, cap


def _near_cap() -> tuple[int, int] | None:
    usage = map_usage()
    if usage is None or usage[0] < MAPS_FRACTION * usage[1]:
        return None
    return usage


def _library_dirs() -> tuple[str, ...]:
    """The folders of wbqp_jax and jax, whose frames a warning skips (a traced call is deep in jax)."""
    import jax

    return tuple(str(Path(m.__file__).parent) + os.sep for m in (jax, __import__("wbqp_jax")))


def relieve_maps(every: float = 0.0) -> bool:
    """Free every compiled program (`jax.clear_caches()`) when the process is near its map cap.

    `solve_qp` calls it after a concrete call that compiled a new program, and (with `every` = 1 s)
    whenever a caller's `jit` traces it, before that caller's program compiles: a loop that jits a solve
    per problem shape would otherwise abort after ~100 shapes. Clearing mid-trace is safe: the trace in
    progress keeps what it has built and its program compiles and runs; JAX only leaves that one program
    uncached, so the caller's next call traces and compiles it once more. Freed programs recompile on
    their next call (or load from the persistent cache), which beats the process aborting. `every`
    throttles the read of /proc/self/maps (milliseconds at tens of thousands of maps) to once per that
    many seconds. Returns whether it freed anything.
    """
    import jax

    now = time.monotonic()
    if every and now - _last_check[0] < every:
        return False
    _last_check[0] = now
    usage = _near_cap()
    if usage is None:
        return False
    jax.clear_caches()
    if "cleared" not in _warned:
        _warned.add("cleared")
        warnings.warn(
            f"wbqp_jax freed JAX's compiled programs (jax.clear_caches()): this process held {usage[0]} of "
            f"the {usage[1]} memory maps Linux allows (vm.max_map_count), and XLA:CPU aborts the process when "
            "a compile crosses it. Programs recompile when next called. To keep them, raise the cap: "
            "sudo sysctl vm.max_map_count=1048576.",
            RuntimeWarning, skip_file_prefixes=_library_dirs(),  # point at the user's call
        )
    return True
