"""SB3 callbacks: a tqdm progress bar (SB3's own needs `rich`) and TensorBoard logging of the named
reward terms and of the QP failure rate of the `envs.sb3.JaxVecEnv` under training."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from tqdm.auto import tqdm

from envs.sb3 import JaxVecEnv


class TqdmProgress(BaseCallback):
    """A progress bar over env steps (all envs together)."""

    def __init__(self, total: int):
        super().__init__()
        self.total = int(total)
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, initial=min(self.model.num_timesteps, self.total), unit="step",
                        dynamic_ncols=True, mininterval=2.0)

    def _on_step(self) -> bool:
        assert self.bar is not None
        self.bar.n = min(self.model.num_timesteps, self.total)
        self.bar.refresh() if self.n_calls % 16 == 0 else None
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.n = min(self.model.num_timesteps, self.total)
            self.bar.close()


class RewardTermsLogger(BaseCallback):
    """Averages every named reward term and the QP failure rate over each rollout; logs them as
    `reward_terms/<name>` and `env/qp_failure_rate` (TensorBoard and stdout)."""

    def __init__(self, venv: JaxVecEnv):
        super().__init__()
        self.venv = venv
        self._sums: dict[str, float] = {}
        self._fail = 0.0
        self._n = 0

    def _on_step(self) -> bool:
        h = self.venv.last_step
        if h is not None:
            for name, v in h.reward_terms.items():
                self._sums[name] = self._sums.get(name, 0.0) + float(np.mean(v))
            self._fail += float(np.mean(h.qp_failed))
            self._n += 1
        return True

    def _on_rollout_end(self) -> None:
        if self._n == 0:
            return
        for name, total in self._sums.items():
            self.logger.record(f"reward_terms/{name}", total / self._n)
        self.logger.record("env/qp_failure_rate", self._fail / self._n)
        self._sums, self._fail, self._n = {}, 0.0, 0
