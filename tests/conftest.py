"""Test-suite configuration: float64 by default, a persistent compilation cache, CPU only."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update(
    "jax_compilation_cache_dir",
    os.environ.get("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/wbqp_jax/jax")),
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
