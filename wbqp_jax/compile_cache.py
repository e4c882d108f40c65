"""The persistent XLA compilation cache, keyed to this machine.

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
"""

from __future__ import annotations

import hashlib
import os
import platform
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
