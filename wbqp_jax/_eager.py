"""Concrete calls of the public solvers run one cached compiled program.

Run op by op (outside `jit`), a `lax.while_loop` or `lax.scan` whose body is a new closure on every call
compiles again on every call: a small `solve_qp` took 0.8 s and ~200 memory maps per call, a
`solve_hierarchy` 7.6 s and ~950, so a Python loop of solves slowed to a crawl and then aborted at the
process's map cap (`compile_cache.relieve_maps`). A concrete call therefore goes through a `jax.jit` of
the same function, compiled once per static configuration and input shape.
"""

from __future__ import annotations

import jax
import numpy as np
from jax._src import core

from wbqp_jax import compile_cache

_ARRAYS = (jax.Array, np.ndarray, np.generic, bool, int, float)


def concrete(tree) -> bool:
    """True when no trace is in progress and every leaf of `tree` is a concrete array or number (so it can
    be passed to a compiled program). Traced calls, and inputs of other types, run inline as before."""
    if not core.trace_state_clean():
        return False
    leaves = jax.tree_util.tree_leaves(tree)
    return all(isinstance(v, _ARRAYS) and not isinstance(v, jax.core.Tracer) for v in leaves)


def hashable(*static) -> bool:
    """True when the static arguments can key a compiled program (a task spec holding an array cannot:
    such calls run inline)."""
    try:
        hash(static)
    except TypeError:
        return False
    return True


def _device(leaves):
    """The device of the first committed array among `leaves`, else JAX's default device."""
    for v in leaves:
        if isinstance(v, jax.Array) and getattr(v, "committed", False) and len(v.devices()) == 1:
            return next(iter(v.devices()))
    default = jax.config.jax_default_device
    if default is None:
        return jax.devices()[0]
    return jax.devices(default)[0] if isinstance(default, str) else default


def commit(tree):
    """Every array leaf of `tree` committed to one device. `jit` compiles separately for committed
    arrays (outputs of compiled programs, a previous `Solution`) and uncommitted ones (NumPy, `jnp.asarray`):
    a loop that fed a solve's outputs back compiled each program twice (+1.7 s and ~400 maps)."""
    leaves = jax.tree_util.tree_leaves(tree)
    device = _device(leaves)
    return jax.tree_util.tree_map(
        lambda v: jax.device_put(v, device) if isinstance(v, (jax.Array, np.ndarray, np.generic)) else v, tree)


def run(program, *args, **kwargs):
    """Call the jitted `program` on committed inputs; when that compiled a new program, let
    `compile_cache.relieve_maps` free compiled programs if the process nears its memory-map cap."""
    size = getattr(program, "_cache_size", lambda: None)  # jaxlib's PjitFunction; absent: never relieve
    compiled = size()
    # static arguments are hashable (and may be pytrees whose rebuilt copies would key new programs);
    # array arguments are not
    args = tuple(a if hashable(a) else commit(a) for a in args)
    kwargs = {k: v if hashable(v) else commit(v) for k, v in kwargs.items()}
    out = program(*args, **kwargs)
    if size() != compiled:
        compile_cache.relieve_maps()
    return out
