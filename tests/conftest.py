"""Test-suite configuration: float64 by default, a persistent compilation cache, CPU only."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from wbqp_jax.compile_cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache(0.5)
