"""PNG plots of closed-loop runs (matplotlib, Agg backend): tracking, residuals, torques, push curve."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_tracking(t: np.ndarray, com: np.ndarray, com_ref: np.ndarray, path: str | os.PathLike, *,
                  feet: np.ndarray | None = None, feet_ref: np.ndarray | None = None, title: str = "") -> Path:
    """COM x, y, z against the reference; optionally the feet heights against theirs."""
    rows = 4 if feet is not None else 3
    fig, axes = plt.subplots(rows, 1, figsize=(7, 2.0 * rows), sharex=True)
    for i, name in enumerate("xyz"):
        axes[i].plot(t, com_ref[:, i], "k--", lw=1, label="reference")
        axes[i].plot(t, com[:, i], lw=1.5, label="simulated")
        axes[i].set_ylabel(f"COM {name} [m]")
    axes[0].legend(loc="best", fontsize=8)
    if feet is not None:
        for s in range(feet.shape[1]):
            line, = axes[3].plot(t, feet[:, s, 2], lw=1.5, label=f"foot {s}")
            if feet_ref is not None:
                axes[3].plot(t, feet_ref[:, s, 2], "--", color=line.get_color(), lw=1)
        axes[3].set_ylabel("foot z [m]")
        axes[3].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    if title:
        axes[0].set_title(title)
    return _save(fig, path)


def plot_residuals(t: np.ndarray, residuals: np.ndarray, names: list[str], path: str | os.PathLike, *,
                   title: str = "") -> Path:
    """Per-level task residual ‖J_k qdd* − b_k‖ (one line per priority level), log scale."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for k in range(residuals.shape[1]):
        ax.semilogy(t, np.maximum(residuals[:, k], 1e-12), lw=1.2, label=names[k] if k < len(names) else f"level {k}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("‖J qdd* − b‖")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or "per-level task residuals")
    return _save(fig, path)


def plot_torques(t: np.ndarray, tau: np.ndarray, tau_min: np.ndarray, tau_max: np.ndarray, names: list[str],
                 path: str | os.PathLike, *, title: str = "", top: int = 8) -> Path:
    """Commanded torques normalized by their limits (±1 = the limit), the `top` most loaded joints."""
    scale = np.where(tau >= 0, tau_max, -tau_min)
    frac = np.where(tau >= 0, 1.0, -1.0) * np.abs(tau) / np.maximum(np.abs(scale), 1e-12)
    order = np.argsort(-np.nanmax(np.abs(frac), axis=0))[:top]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for j in order:
        ax.plot(t, frac[:, j], lw=1, label=names[j])
    ax.axhline(1.0, color="r", ls="--", lw=1)
    ax.axhline(-1.0, color="r", ls="--", lw=1)
    ax.set_ylim(-1.15, 1.15)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tau / limit")
    ax.legend(loc="best", fontsize=7, ncol=2)
    ax.set_title(title or "commanded torques against limits")
    return _save(fig, path)


def plot_push_curve(impulses: np.ndarray, curves: dict[str, np.ndarray], path: str | os.PathLike, *,
                    title: str = "") -> Path:
    """Success rate (over push directions) against impulse magnitude, one line per controller."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, rate in curves.items():
        ax.plot(impulses, rate, "o-", lw=1.5, label=name)
    ax.set_xlabel("impulse at the pelvis [N·s]")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(title or "push recovery")
    return _save(fig, path)
