"""Behaviour cloning with DAgger: distil a scripted expert into the PPO policy network, as a warm start
for `train.jax_ppo --resume` (the checkpoint format is the same).

    python -m train.imitate --env wbqp/HumanoidBalanceStep-v0 --expert step_reflex --rounds 8 \
        --num-envs 128 --rollout-length 32 --float32 --out runs/bc
    python -m train.jax_ppo --env wbqp/HumanoidBalanceStep-v0 --resume runs/bc/params.pkl ... --out runs/ft

Why: PPO from scratch over the capture-step env does not find the step (a trigger must be pushed past
0.5 in the 0.1 s after a push, in the right direction, before a fall it cannot see yet), while a one-line
rule does (`train.evaluate.step_reflex`). Imitation puts the policy where the rule is and leaves PPO the
part it is good at, improving on it.

One round (`make_dagger`, one jitted program), DAgger (Ross et al., 2011):

  rollout   T steps of `autoreset_step` for all N envs; each env and step runs the expert's action with
            probability β_k = β^k (round k), else the learner's mean; every visited observation is
            labelled with the expert's action, so the data covers the states the learner itself reaches
  targets   λ-returns of the rewards (`train.jax_ppo`'s GAE with the current value net), for the value net
  fit       E epochs of minibatch Adam over all rounds' data so far: ‖μ_θ(o) − a*‖² + c_v (V(o) − R)²,
            with the observation statistics of all the data (`ObsStats`, saved in the params)

The value net is fitted too, so that PPO's first advantages are not those of a random critic (which would
push the warm-started policy off the expert in its first updates).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from envs.core import HumanoidEnv, State, autoreset_step
from train.config import add_push_arguments, push_ranges
from train.jax_ppo import (JaxPPOConfig, ObsStats, adam_init, adam_update, advantages, init_params, policy_mean,
                           random_start, save_params, value, with_obs_norm)
from wbqp_jax._pytree import pytree_dataclass

Expert = Callable[[jax.Array], jax.Array]
"""`obs (n, obs_size) -> a (n, A)` in [−1, 1], traceable by JAX."""


@dataclasses.dataclass(frozen=True)
class ImitationConfig:
    """DAgger hyper-parameters (static: changing one recompiles); `ppo` gives the network and GAE settings
    (they must equal the later PPO run's for `--resume` to accept the checkpoint)."""

    rounds: int = 8
    beta: float = 0.5
    """Expert share of the executed actions in round k is beta**k (round 0: the expert alone)."""
    epochs: int = 50
    batch_size: int = 512
    ppo: JaxPPOConfig = JaxPPOConfig()

    def __post_init__(self) -> None:
        if self.rounds < 1 or self.epochs < 1 or self.batch_size < 1:
            raise ValueError(f"rounds, epochs and batch_size must be >= 1, got {self.rounds}, {self.epochs}, "
                             f"{self.batch_size}")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"beta must be in [0, 1], got {self.beta}")


@pytree_dataclass
class Batch:
    obs: jax.Array
    expert: jax.Array
    ret: jax.Array


def make_dagger(env: HumanoidEnv, expert: Expert, cfg: ImitationConfig):
    """`(rollout, fit)`, both jitted:

    rollout(params, states, beta, key) -> (states, Batch (T·N rows), stats)
    fit(params, opt, stats, data, count, key) -> (params, opt, (policy, value) losses per epoch)

    An epoch is N·T/batch_size minibatches drawn with replacement from the `count` rows collected so far.
    """
    ppo = cfg.ppo
    N, T = ppo.num_envs, ppo.rollout_length

    def rollout(params, states: State, beta, key):
        def one(states, k):
            obs = states.obs
            a_star = expert(obs)
            a_own = jnp.clip(policy_mean(params, obs), -1.0, 1.0)
            use_expert = jax.random.uniform(k, (N, 1)) < beta
            states, out = autoreset_step(env, states, jnp.where(use_expert, a_star, a_own).astype(obs.dtype))
            agree = jnp.mean(jnp.all(jnp.abs(a_own - a_star) < 0.5, axis=-1))
            done = jnp.maximum(out.terminated, out.truncated)
            step = (obs, a_star, value(params, obs), out.reward, out.terminated, done, value(params, out.final_obs))
            return states, (step, {"mean_reward": jnp.mean(out.reward), "falls": jnp.sum(out.terminated),
                                   "episodes_done": jnp.sum(done), "qp_failure_rate": jnp.mean(out.qp_failed),
                                   "agreement": agree})

        states, ((obs, a_star, v, r, term, done, v_next), stats) = jax.lax.scan(one, states, jax.random.split(key, T))
        _, ret = advantages(ppo, r, term, done, v, v_next)
        flat = lambda x: x.reshape((N * T,) + x.shape[2:])  # noqa: E731
        stats = {k: jnp.sum(v) if k in ("falls", "episodes_done") else jnp.mean(v) for k, v in stats.items()}
        return states, Batch(obs=flat(obs), expert=flat(a_star), ret=flat(ret)), stats

    def loss(params, obs_stats, b: Batch):
        p = with_obs_norm(params, obs_stats)
        pi = jnp.mean(jnp.sum((policy_mean(p, b.obs) - b.expert) ** 2, axis=-1))
        v = jnp.mean((value(p, b.obs) - b.ret) ** 2)
        return pi + ppo.vf_coef * v, (pi, v)

    def fit(params, opt, obs_stats, data: Batch, count, key):
        # `data` is a buffer of all rounds' rows, the first `count` filled: minibatches are drawn from those
        # (static shapes, so the aggregate growing does not recompile)
        mb = min(cfg.batch_size, N * T)

        def epoch(carry, k):
            def minibatch(carry, k):
                params, opt = carry
                idx = jax.random.randint(k, (mb,), 0, count)
                (_, (pi, v)), grads = jax.value_and_grad(loss, has_aux=True)(params, obs_stats,
                                                                             jax.tree.map(lambda x: x[idx], data))
                return adam_update(ppo, grads, opt, params), (pi, v)

            carry, (pi, v) = jax.lax.scan(minibatch, carry, jax.random.split(k, N * T // mb))
            return carry, (jnp.mean(pi), jnp.mean(v))

        (params, opt), losses = jax.lax.scan(epoch, (params, opt), jax.random.split(key, cfg.epochs))
        return params, opt, losses

    return jax.jit(rollout), jax.jit(fit)


def imitate(env: HumanoidEnv, expert: Expert, cfg: ImitationConfig, key: jax.Array, *, progress: bool = True,
            log: Callable[[dict], None] | None = None) -> tuple[dict[str, Any], list[dict]]:
    """Run `cfg.rounds` DAgger rounds; returns the policy params (with `obs_norm`, for `save_params`,
    `train.jax_ppo --resume` and `train.evaluate`) and one metrics row per round."""
    from tqdm.auto import tqdm

    rollout, fit = make_dagger(env, expert, cfg)
    ppo = cfg.ppo
    k_p, k_env, key = jax.random.split(key, 3)
    params = init_params(k_p, env.obs_size, env.action_size, ppo)
    opt = adam_init(params)
    k_env, k_start = jax.random.split(k_env)
    states = jax.vmap(env.reset)(jax.random.split(k_env, ppo.num_envs))
    if ppo.randomize_start:  # else every round sees one phase of the episode (round 0: no push at all)
        states = random_start(env, states, k_start)
    obs_stats = ObsStats.create(env.obs_size, states.obs.dtype)
    # Committed from the start: jit compiles separately for uncommitted inputs (these, fresh) and committed
    # ones (every later round's: outputs of compiled programs), so round 1 compiled rollout and fit again
    # (124 s of a 451 s run on an H100).
    params, opt, states, obs_stats = jax.device_put((params, opt, states, obs_stats), jax.devices()[0])
    rows_per_round = ppo.num_envs * ppo.rollout_length
    data, count = None, 0
    rows = []
    bar = tqdm(range(cfg.rounds), desc="DAgger", unit="round", disable=not progress)
    t0 = time.perf_counter()
    for k in bar:
        key, k_roll, k_fit = jax.random.split(key, 3)
        beta = cfg.beta**k
        states, new, stats = rollout(with_obs_norm(params, obs_stats), states, jnp.asarray(beta, states.obs.dtype),
                                     k_roll)
        obs_stats = obs_stats.update(new.obs)
        if data is None:
            data = jax.tree.map(lambda x: jnp.zeros((cfg.rounds * rows_per_round,) + x.shape[1:], x.dtype), new)
        data = jax.tree.map(lambda buf, x: jax.lax.dynamic_update_slice_in_dim(buf, x, count, 0), data, new)
        count += rows_per_round
        params, opt, losses = fit(params, opt, obs_stats, data, count, k_fit)
        row = {k_: float(v) for k_, v in jax.device_get(stats).items()}
        # the keys of `train.jax_ppo`'s rows where they mean the same, so `train.curves` draws both
        row.update(round=k, beta=beta, samples=count, env_steps=count, total_env_steps=count,
                   policy_loss=float(losses[0][-1]), value_loss=float(losses[1][-1]),
                   log_std=float(np.mean(params["log_std"])), wall_s=time.perf_counter() - t0)
        if not np.isfinite(row["policy_loss"]):
            raise FloatingPointError(f"round {k}: the imitation loss is {row['policy_loss']}; check the expert's "
                                     "actions and the observations for NaN")
        rows.append(row)
        if log is not None:
            log(row)
        bar.set_postfix(agree=f"{row['agreement']:.2f}", loss=f"{row['policy_loss']:.4f}", falls=int(row["falls"]))
    return with_obs_norm(params, obs_stats), rows


def expert_by_name(name: str, env: HumanoidEnv) -> Expert:
    """`step_reflex` (`train.evaluate.reflex_action` on this env's action layout)."""
    from train.evaluate import action_layout, reflex_action, trigger_index

    if name != "step_reflex":
        raise ValueError(f"unknown expert {name!r}; known: step_reflex")
    first, size = trigger_index(action_layout(env.layer)), env.action_size
    return lambda obs: reflex_action(obs, first, size, xp=jnp)


def parser() -> argparse.ArgumentParser:
    d, p = ImitationConfig(), JaxPPOConfig()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="wbqp/HumanoidBalanceStep-v0")
    ap.add_argument("--expert", default="step_reflex")
    ap.add_argument("--rounds", type=int, default=d.rounds)
    ap.add_argument("--beta", type=float, default=d.beta, help="expert share of the actions in round k: beta**k")
    ap.add_argument("--epochs", type=int, default=d.epochs)
    ap.add_argument("--batch-size", type=int, default=d.batch_size)
    ap.add_argument("--num-envs", type=int, default=p.num_envs)
    ap.add_argument("--rollout-length", type=int, default=p.rollout_length)
    ap.add_argument("--learning-rate", type=float, default=1e-3)
    ap.add_argument("--gamma", type=float, default=0.995, help="as the later PPO run's (value targets)")
    ap.add_argument("--gae-lambda", type=float, default=0.97)
    ap.add_argument("--reward-scale", type=float, default=0.1)
    ap.add_argument("--log-std-init", type=float, default=-2.0,
                    help="log std saved with the policy: PPO's exploration starts from it")
    ap.add_argument("--episode-length", type=int, default=None)
    add_push_arguments(ap)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--float32", action="store_true")
    ap.add_argument("--out", required=True)
    return ap


def main(argv: list[str] | None = None) -> None:
    a = parser().parse_args(argv)
    from train._runtime import configure_jax

    configure_jax(float32=a.float32)
    from envs.factory import make_env
    from train.ppo import env_config, hardware

    ppo = JaxPPOConfig(num_envs=a.num_envs, rollout_length=a.rollout_length, learning_rate=a.learning_rate,
                       gamma=a.gamma, gae_lambda=a.gae_lambda, reward_scale=a.reward_scale,
                       log_std_init=a.log_std_init)
    cfg = ImitationConfig(rounds=a.rounds, beta=a.beta, epochs=a.epochs, batch_size=a.batch_size, ppo=ppo)
    ecfg = env_config(a.env, a.episode_length, **push_ranges(a))
    env = make_env(ecfg)
    expert = expert_by_name(a.expert, env)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "metrics.jsonl", "w") as f:
        t0 = time.perf_counter()
        params, rows = imitate(env, expert, cfg, jax.random.PRNGKey(a.seed),
                               log=lambda r: (f.write(json.dumps(r) + "\n"), f.flush()))
        wall = time.perf_counter() - t0
    env_steps = cfg.rounds * ppo.num_envs * ppo.rollout_length
    meta = {"env_id": a.env, "config": dataclasses.asdict(ppo), "push": dataclasses.asdict(ecfg.push),
            "imitation": {"expert": a.expert, **{k: v for k, v in dataclasses.asdict(cfg).items() if k != "ppo"}},
            "totals": {"env_steps": env_steps, "train_wall_s": wall, "iterations": 0}}
    save_params(params, out / "params.pkl", meta)  # no Adam state: PPO starts its own
    summary = {**meta, "wall_s": wall, "env_steps": env_steps, "last_round": rows[-1], "float32": a.float32,
               "hardware": hardware()}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(rows[-1]))


if __name__ == "__main__":
    main()
