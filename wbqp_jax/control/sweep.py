"""Push-recovery sweep: success rate against impulse magnitude over several push directions.

For every magnitude the `push` behaviour runs once with one lane per direction (so one compiled
program serves the whole sweep); a lane succeeds when the robot has not fallen by the end of the
horizon (`metrics.outcome`) — for the QP controller also with no torque-limit violation above
`torque_tol`. The largest impulse survived is the largest magnitude at which *every* direction
succeeded.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from wbqp_jax.control.behaviours import CONTROL_EVERY, push_grid, run_behaviour
from wbqp_jax.robots import Robot

DEFAULT_MAGNITUDES = (10.0, 20.0, 30.0, 40.0)
DEFAULT_DIRECTIONS = (0.0, 90.0, 180.0, 270.0)  # degrees: forward, left, backward, right


@dataclasses.dataclass(frozen=True)
class SweepResult:
    controller: str
    magnitudes: np.ndarray  # (n_mag,) N·s
    directions: np.ndarray  # (n_dir,) degrees
    survived: np.ndarray  # (n_mag, n_dir) bool
    torque_violation: np.ndarray  # (n_mag, n_dir) N·m
    friction_violation: np.ndarray  # (n_mag, n_dir) ‖F_xy‖/F_z − μ_sim
    qp_failure_rate: np.ndarray  # (n_mag, n_dir)

    @property
    def success_rate(self) -> np.ndarray:
        return self.survived.mean(axis=1)

    @property
    def largest_survived(self) -> float:
        """Largest magnitude survived in every direction (0 if none)."""
        ok = self.survived.all(axis=1)
        return float(self.magnitudes[ok].max()) if ok.any() else 0.0


def push_sweep(robot: Robot, controller: str = "qp", *, magnitudes=DEFAULT_MAGNITUDES,
               directions=DEFAULT_DIRECTIONS, duration: float = 2.0, control_every: int = CONTROL_EVERY,
               progress: Callable[[int], None] | None = None) -> SweepResult:
    """Run the sweep (see module docstring); the push acts at t = 0.5 s for 0.1 s."""
    mags = np.asarray(magnitudes, float)
    dirs = np.asarray(directions, float)
    if mags.ndim != 1 or dirs.ndim != 1 or not len(mags) or not len(dirs):
        raise ValueError("magnitudes and directions must be non-empty 1-D sequences")
    rows = []
    for mag in mags:
        pushes, _ = push_grid([mag], dirs)
        r = run_behaviour("push", robot, controller=controller, batch=len(dirs), pushes=pushes,
                          duration=duration, control_every=control_every, progress=progress)
        o = r.outcome
        rows.append((o.survived, o.torque_violation, o.friction_violation, o.qp_failure_rate))
    s, tv, fv, qf = (np.stack(x) for x in zip(*rows))
    return SweepResult(controller=controller, magnitudes=mags, directions=dirs, survived=s, torque_violation=tv,
                       friction_violation=fv, qp_failure_rate=qf)
