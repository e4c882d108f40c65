"""Learning curves of `train.jax_ppo` and `train.imitate` runs: reward, falls, QP failures, policy std and
(imitation) agreement with the expert against env steps.

    python -m train.curves runs/jax/metrics.jsonl runs/jax2/metrics.jsonl --out runs/curves.png

Several files are one run continued with `--resume` (their `total_env_steps` go on) or separate runs;
each is drawn as its own line against its own `total_env_steps`. Falls are shown per finished episode,
the fraction of episodes that end on the ground rather than at the time limit.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

PANELS = (
    ("mean_reward", "mean reward per step"),
    ("fall_fraction", "falls / finished episodes"),
    ("qp_failure_rate", "QP failure rate"),
    ("log_std", "policy log std"),
    ("agreement", "actions within 0.5 of the expert's"),  # `train.imitate` runs only
)


def load_metrics(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a `metrics.jsonl` as arrays, plus `fall_fraction` (falls / episodes done)."""
    rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
    if not rows:
        raise ValueError(f"{path} holds no metrics rows: did the run finish its second iteration?")
    keys = set(rows[0]).intersection(*rows[1:])
    cols = {k: np.asarray([r[k] for r in rows], float) for k in keys}
    if "total_env_steps" not in cols:  # files from before --resume counted only their own steps
        cols["total_env_steps"] = cols["env_steps"]
    if "falls" in cols and "episodes_done" in cols:
        cols["fall_fraction"] = cols["falls"] / np.maximum(cols["episodes_done"], 1.0)
    return cols


def plot_curves(paths: list[str | Path], out: str | Path, labels: list[str] | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = labels or [Path(p).parent.name or str(p) for p in paths]
    if len(labels) != len(paths):
        raise ValueError(f"{len(labels)} labels for {len(paths)} metrics files")
    runs = [load_metrics(p) for p in paths]
    panels = [(k, t) for k, t in PANELS if any(k in cols for cols in runs)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2), squeeze=False)
    axes = axes[0]
    for ax, (key, title) in zip(axes, panels):
        for j, (label, cols) in enumerate(zip(labels, runs)):
            if key in cols:  # one colour per run in every panel, also where an earlier run has no such column
                ax.plot(cols["total_env_steps"] / 1e6, cols[key], label=label, color=f"C{j}")
        ax.set_title(title)
        ax.set_xlabel("env steps (M)")
    axes[0].legend()
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("metrics", nargs="+", help="metrics.jsonl files of train.jax_ppo or train.imitate")
    ap.add_argument("--labels", nargs="+", default=None, help="one per file (default: the folder names)")
    ap.add_argument("--out", required=True, help="PNG to write")
    a = ap.parse_args(argv)
    print(f"wrote {plot_curves(a.metrics, a.out, a.labels)}")


if __name__ == "__main__":
    main()
