"""Shared, cached closed-loop runs for the control tests: every test of a behaviour reuses one
compiled chunk per controller (batch 2, 100 Hz), and each behaviour is simulated once per session."""

from __future__ import annotations

import functools

from wbqp_jax.control.behaviours import run_behaviour, push_grid
from wbqp_jax.robots import load_humanoid

BATCH = 2


@functools.lru_cache(maxsize=None)
def humanoid():
    return load_humanoid()


@functools.lru_cache(maxsize=None)
def behaviour(name: str, controller: str = "qp", duration: float | None = None):
    return run_behaviour(name, humanoid(), controller=controller, batch=BATCH, duration=duration)


@functools.lru_cache(maxsize=None)
def pushed(controller: str, magnitude: float, directions: tuple[float, float] = (90.0, 270.0), duration: float = 2.0):
    """Standing robot pushed with `magnitude` N·s in two `directions` (degrees; default left and right),
    one lane each, so the run reuses the batch-2 program of the other tests."""
    pushes, _ = push_grid([magnitude], list(directions))
    return run_behaviour("push", humanoid(), controller=controller, batch=BATCH, pushes=pushes, duration=duration)
