"""Test-suite configuration: float64 by default, a persistent compilation cache, CPU only, compiled
programs released after each module."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")
# LLVM's optimization level 0 for the suite's programs (unless XLA_FLAGS already sets one): it compiles
# about 40 % faster and runs about 3.5× slower (the humanoid cascade, vmap 4: 13 → 8 s, 46 → 162 ms per
# call), and the suite is compile-bound: tests check values, never speed (benchmarks/ measure that).
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from wbqp_jax.compile_cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache(0.5)


import gc  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _release_executables():
    """Free every compiled executable after each test module.

    XLA:CPU maps each executable's code into its own memory regions, and a process may hold at most
    `vm.max_map_count` (65530 by default) of them: one pytest process running the whole suite crossed
    that and died with SIGABRT inside an XLA compile. Clearing JAX's caches between modules unmaps the
    code; a later module that needs a program again loads it from the persistent cache.
    """
    yield
    jax.clear_caches()
    gc.collect()


# Modules that compile the MJX environment or PPO (minutes each on a 2-core CPU) run first: under
# pytest-xdist (scripts/test.sh, `--dist loadgroup`) the heaviest files then overlap the light ones instead
# of running last, side by side, after every other file is done.
HEAVY_FIRST = ("test_train_sharded.py", "test_train.py", "test_notebooks.py", "test_env.py", "test_env_qp.py",
               "test_control.py", "test_recovery_probe.py", "test_other_robots.py")
# Files whose tests share no compiled fixture: each test is its own unit of work (a worker can take it).
# Every other file stays on one worker, so its module fixtures compile once.
SPLIT = ("test_train.py", "test_notebooks.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(HEAVY_FIRST)))  # stable: file order kept otherwise
    for item in items:
        if item.path.name not in SPLIT:
            item.add_marker(pytest.mark.xdist_group(item.path.name))
