"""Process-wide JAX settings of the CLIs: dtype and the persistent compilation cache (MJX + QP compiles
take minutes on a CPU; the cache makes the second run start in seconds)."""

from __future__ import annotations

import os


def configure_jax(*, float32: bool) -> None:
    import jax

    jax.config.update("jax_enable_x64", not float32)
    if float32:
        # H100's default float32 matmul is TF32, which breaks the interior point (ENVIRONMENT.md)
        jax.config.update("jax_default_matmul_precision", "highest")
    cache = os.environ.get("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/wbqp_jax/jax"))
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
