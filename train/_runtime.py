"""Process-wide JAX settings of the CLIs: dtype and the persistent compilation cache (MJX + QP compiles
take minutes on a CPU; the cache makes the second run start in seconds)."""

from __future__ import annotations


def configure_jax(*, float32: bool) -> None:
    import jax

    jax.config.update("jax_enable_x64", not float32)
    if float32:
        # H100's default float32 matmul is TF32, which breaks the interior point (ENVIRONMENT.md)
        jax.config.update("jax_default_matmul_precision", "highest")
    from wbqp_jax.compile_cache import enable_compilation_cache

    enable_compilation_cache(1.0)
