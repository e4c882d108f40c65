"""Outcome metrics of a closed-loop run, computed from a `TickLog` (host side, numpy).

- **fall**: the floating base drops below `fall_height` × its initial height, or its z axis tilts
  more than `fall_tilt` rad from vertical, at any tick. `survived` is its negation.
- **torque-limit violation**: the largest `max(tau − tau_max, tau_min − tau, 0)` of the *commanded*
  torque (N·m; MuJoCo clamps what it applies, so the applied torque cannot exceed the limits).
- **friction-cone violation**: the largest `‖f_t‖ / f_n − μ` over loaded contacts in the simulation
  (MuJoCo's own contact forces), against the simulator's μ and against the QP's (smaller) μ.
- **QP failure rate**: the fraction of control ticks at which any level's QP did not return SOLVED.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from wbqp_jax.control.sim import TickLog


def base_tilt(qpos: np.ndarray) -> np.ndarray:
    """Angle (rad) between the floating base's z axis and the world z axis, from its quaternion."""
    w, x, y, z = (qpos[..., 3 + i] for i in range(4))
    n2 = w * w + x * x + y * y + z * z
    r22 = 1.0 - 2.0 * (x * x + y * y) / n2
    return np.arccos(np.clip(r22, -1.0, 1.0))


@dataclasses.dataclass(frozen=True)
class Outcome:
    """Per-lane outcome arrays (leading axis: batch lane)."""

    survived: np.ndarray  # bool
    fall_time: np.ndarray  # s (inf where survived)
    min_height: np.ndarray  # m, lowest floating-base height
    max_height: np.ndarray  # m, highest floating-base height
    torque_violation: np.ndarray  # N·m
    friction_violation: np.ndarray  # ‖f_t‖/f_n − μ_sim, max (≤ 0 inside the simulator's cone)
    friction_violation_qp: np.ndarray  # ‖f_t‖/f_n − μ_qp, max
    qp_failure_rate: np.ndarray  # fraction of ticks
    nan: np.ndarray  # bool: any non-finite state

    def summary(self) -> dict[str, float]:
        return {
            "survival_rate": float(np.mean(self.survived)),
            "torque_violation": float(np.max(self.torque_violation)),
            "friction_violation": float(np.max(self.friction_violation)),
            "friction_violation_qp": float(np.max(self.friction_violation_qp)),
            "qp_failure_rate": float(np.mean(self.qp_failure_rate)),
            "nan": bool(np.any(self.nan)),
        }


def outcome(log: TickLog, *, tau_min: np.ndarray, tau_max: np.ndarray, mu_sim: float, mu_qp: float,
            qp_failed: np.ndarray | None = None, fall_height: float = 0.6, fall_tilt: float = 0.8) -> Outcome:
    """Evaluate a (batched or single) `TickLog`; `qp_failed` (…, n_ticks) bool from the controller."""
    qpos = np.asarray(log.qpos)
    if qpos.ndim == 2:  # single run: add a lane axis
        log = type(log)(**{f.name: np.asarray(getattr(log, f.name))[None] for f in dataclasses.fields(log)})
        qpos = np.asarray(log.qpos)
        qp_failed = None if qp_failed is None else np.asarray(qp_failed)[None]
    t = np.asarray(log.t)
    z = qpos[..., 2]
    finite = np.all(np.isfinite(qpos), axis=-1) & np.all(np.isfinite(np.asarray(log.qvel)), axis=-1)
    down = (z < fall_height * z[:, :1]) | (base_tilt(qpos) > fall_tilt) | ~finite
    fallen = down.any(axis=1)
    first = np.argmax(down, axis=1)
    fall_time = np.where(fallen, t[np.arange(len(t)), first], np.inf)
    tau = np.asarray(log.tau_cmd)
    viol = np.maximum(np.maximum(tau - tau_max, tau_min - tau), 0.0)
    viol = np.where(np.isfinite(viol), viol, np.inf).max(axis=(1, 2))
    ratio = np.asarray(log.friction_ratio)
    # only ticks before a fall count: a fallen robot's feet slide for reasons no controller owns
    alive = ~np.maximum.accumulate(down, axis=1)
    r = np.where(alive, ratio, 0.0).max(axis=1)
    fail = np.zeros(z.shape, bool) if qp_failed is None else np.asarray(qp_failed).astype(bool)
    fail_rate = np.where(alive, fail, False).sum(1) / np.maximum(alive.sum(1), 1)
    return Outcome(
        survived=~fallen,
        fall_time=fall_time,
        min_height=np.where(finite, z, np.inf).min(1),
        max_height=np.where(finite, z, -np.inf).max(1),
        torque_violation=viol,
        friction_violation=r - mu_sim,
        friction_violation_qp=r - mu_qp,
        qp_failure_rate=fail_rate,
        nan=~finite.all(axis=1),
    )
