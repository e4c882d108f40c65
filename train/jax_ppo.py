"""A compact PPO in pure JAX: rollout and update both on the device, over the same env core and rewards
as the SB3 path (`envs.core.HumanoidEnv` with same-step autoreset), data-parallel over a device mesh.

    python -m train.jax_ppo --env wbqp/HumanoidBalance-v0 --num-envs 4096 --rollout-length 16 \
        --iterations 200 --time-budget 540 --float32 --out runs/jax
    python -m train.jax_ppo ... --resume runs/jax/params.pkl --out runs/jax2     (continue that run)
    python -m train.jax_ppo ... --snapshot-every 8 --out runs/jax      (then: python -m train.select)

One iteration (`train_iteration`, one jitted program):

  rollout   T steps of `autoreset_step` for all N envs under the Gaussian policy (lax.scan), storing
            (obs, a, log π(a|obs), V(obs), r, terminated, done, final_obs)
  GAE       δ_t = r_t + γ (1 − term_t) V(final_obs_t) − V(obs_t);  A_t = δ_t + γλ (1 − done_t) A_{t+1}
            (final_obs is the observation before any reset, so a time-limit truncation bootstraps)
  update    E epochs × M minibatches of the clipped surrogate
            L = −E[min(ρA, clip(ρ, 1 ± ε)A)] + c_v E[(V − R)²] − c_e H[π],   ρ = π(a|s) / π_old(a|s)
            with Adam and global-norm gradient clipping.

Actions are sampled unclipped (log-probabilities of the sample, as SB3 does) and clipped to [−1, 1]
by the env core. Policy: tanh MLP mean, state-independent log std; value: a separate tanh MLP.

Observations are normalized by running statistics (`ObsStats`, as Brax does): the raw observation of
a pushed robot moves by a few hundredths in most entries (joint angles, gravity in the base frame), so
without it the MLP barely sees the push. The statistics are updated from each rollout before its
update, saved inside the checkpoint's params (`params["obs_norm"]`) and restored by `--resume`;
`policy_mean` / `value` apply them wherever the params go (evaluation included).

Sharding (issue 9): `make_train(env, cfg, mesh)` with a `jax.sharding.Mesh` of axis "data" places the
env states and the rollout along the env axis on the mesh's devices and replicates the parameters and
optimizer state; XLA's SPMD partitioner inserts the cross-device reductions of the gradient means.
With `jax_threefry_partitionable` (JAX's default) the random streams do not depend on the sharding, so
the sharded run computes the same numbers as the unsharded one (tested on 4 fake CPU devices).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pickle
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from envs.config import REWARD_TERMS
from envs.core import HumanoidEnv, State, autoreset_step
from train.config import add_push_arguments, push_ranges
from wbqp_jax._pytree import pytree_dataclass


@dataclasses.dataclass(frozen=True)
class JaxPPOConfig:
    """Hyper-parameters of the pure-JAX PPO (static: changing one recompiles)."""

    num_envs: int = 256
    rollout_length: int = 16
    epochs: int = 4
    minibatches: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    reward_scale: float = 1.0
    """Rewards are multiplied by this in GAE only (logged rewards stay unscaled): a return of ~200 gives a
    value loss that dominates the shared global-norm gradient clip."""
    normalize_observations: bool = True
    clip: float = 0.2
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    hidden: tuple[int, ...] = (128, 128)
    log_std_init: float = -1.0
    adam_b1: float = 0.9
    adam_b2: float = 0.999
    adam_eps: float = 1e-8
    randomize_start: bool = True
    """Start each env at a uniform random step of its first episode (its first time limit comes
    earlier), as Brax does: otherwise all N envs move through the episode in lockstep, every rollout of
    the first episode sees one phase of it (no pushes before 0.5 s, then all of them), and the first
    learning curve tracks that phase rather than learning."""

    def __post_init__(self) -> None:
        if (self.num_envs * self.rollout_length) % self.minibatches:
            raise ValueError("num_envs * rollout_length must be divisible by minibatches")
        if not (0.0 < self.gamma <= 1.0 and 0.0 <= self.gae_lambda <= 1.0):
            raise ValueError(f"need 0 < gamma <= 1 and 0 <= gae_lambda <= 1, got {self.gamma}, {self.gae_lambda}")
        if not self.reward_scale > 0.0:
            raise ValueError(f"reward_scale must be > 0, got {self.reward_scale}")
        if not np.isfinite(self.log_std_init):
            raise ValueError(f"log_std_init must be finite, got {self.log_std_init}")


# ---------------------------------------------------------------------------------------- networks
def _init_mlp(key: jax.Array, sizes: tuple[int, ...], last_scale: float) -> list[dict[str, jax.Array]]:
    layers = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (k, n_in, n_out) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        scale = last_scale if i == len(sizes) - 2 else float(np.sqrt(2.0))
        W = jax.nn.initializers.orthogonal(scale)(k, (n_in, n_out))
        layers.append({"W": W, "b": jnp.zeros(n_out)})
    return layers


def _mlp(layers: list[dict[str, jax.Array]], x: jax.Array) -> jax.Array:
    for layer in layers[:-1]:
        x = jnp.tanh(x @ layer["W"] + layer["b"])
    return x @ layers[-1]["W"] + layers[-1]["b"]


def init_params(key: jax.Array, obs_size: int, action_size: int, cfg: JaxPPOConfig) -> dict[str, Any]:
    k_pi, k_v = jax.random.split(key)
    return {
        "pi": _init_mlp(k_pi, (obs_size, *cfg.hidden, action_size), 0.01),
        # an explicit dtype: a Python-float fill is weak-typed, the updated log_std is not, and the second
        # call of the jitted iteration then retraced and recompiled it all (105 s on an H200)
        "log_std": jnp.full(action_size, cfg.log_std_init, dtype=jnp.result_type(float)),
        "v": _init_mlp(k_v, (obs_size, *cfg.hidden, 1), 1.0),
    }


# ---------------------------------------------------------------------------------------- observation statistics
OBS_STD_FLOOR = 1e-2
"""Entries that barely vary (the zero command of the balance task) are divided by this, not by ~0."""
OBS_CLIP = 10.0


@pytree_dataclass
class ObsStats:
    """Running mean and sum of squared deviations of the observations (Chan et al.'s batch merge)."""

    count: jax.Array
    mean: jax.Array
    m2: jax.Array

    @staticmethod
    def create(obs_size: int, dtype=None) -> "ObsStats":
        dtype = dtype or jnp.zeros(()).dtype
        return ObsStats(count=jnp.zeros((), dtype), mean=jnp.zeros(obs_size, dtype), m2=jnp.zeros(obs_size, dtype))

    def update(self, obs: jax.Array) -> "ObsStats":
        """Merge a batch `obs (..., obs_size)` into the statistics."""
        x = obs.reshape(-1, obs.shape[-1]).astype(self.mean.dtype)
        n_b = jnp.asarray(x.shape[0], self.count.dtype)
        mean_b = jnp.mean(x, axis=0)
        m2_b = jnp.sum((x - mean_b) ** 2, axis=0)
        n = self.count + n_b
        delta = mean_b - self.mean
        return ObsStats(count=n, mean=self.mean + delta * (n_b / n),
                        m2=self.m2 + m2_b + delta**2 * (self.count * n_b / n))

    def as_dict(self) -> dict[str, jax.Array]:
        return {"count": self.count, "mean": self.mean, "m2": self.m2}


def _normalize(params: dict[str, Any], obs: jax.Array) -> jax.Array:
    """`obs` standardized by `params["obs_norm"]` (absent in runs without normalization: identity)."""
    norm = params.get("obs_norm")
    if norm is None:
        return obs
    norm = jax.lax.stop_gradient(norm)
    std = jnp.sqrt(norm["m2"] / jnp.maximum(norm["count"], 1.0))
    return jnp.clip((obs - norm["mean"]) / jnp.maximum(std, OBS_STD_FLOOR), -OBS_CLIP, OBS_CLIP)


def policy_mean(params: dict[str, Any], obs: jax.Array) -> jax.Array:
    return _mlp(params["pi"], _normalize(params, obs))


def value(params: dict[str, Any], obs: jax.Array) -> jax.Array:
    return _mlp(params["v"], _normalize(params, obs))[..., 0]


def _log_prob(mean: jax.Array, log_std: jax.Array, a: jax.Array) -> jax.Array:
    z = (a - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * jnp.log(2.0 * jnp.pi), axis=-1)


# ---------------------------------------------------------------------------------------- Adam
@pytree_dataclass
class AdamState:
    m: Any
    v: Any
    count: jax.Array


def adam_init(params: Any) -> AdamState:
    zeros = jax.tree.map(jnp.zeros_like, params)
    return AdamState(m=zeros, v=jax.tree.map(jnp.zeros_like, params), count=jnp.zeros((), jnp.int32))


def adam_update(cfg: JaxPPOConfig, grads: Any, state: AdamState, params: Any) -> tuple[Any, AdamState]:
    """Global-norm clipping, then Adam with bias correction."""
    gnorm = jnp.sqrt(sum(jnp.sum(g * g) for g in jax.tree.leaves(grads)))
    scale = jnp.minimum(1.0, cfg.max_grad_norm / (gnorm + 1e-12))
    grads = jax.tree.map(lambda g: g * scale, grads)
    count = state.count + 1
    m = jax.tree.map(lambda m, g: cfg.adam_b1 * m + (1 - cfg.adam_b1) * g, state.m, grads)
    v = jax.tree.map(lambda v, g: cfg.adam_b2 * v + (1 - cfg.adam_b2) * g * g, state.v, grads)
    c1 = 1 - cfg.adam_b1 ** count.astype(gnorm.dtype)
    c2 = 1 - cfg.adam_b2 ** count.astype(gnorm.dtype)
    params = jax.tree.map(
        lambda p, m, v: p - cfg.learning_rate * (m / c1) / (jnp.sqrt(v / c2) + cfg.adam_eps), params, m, v
    )
    return params, AdamState(m=m, v=v, count=count)


# ---------------------------------------------------------------------------------------- training
@pytree_dataclass
class TrainState:
    params: Any
    """Policy and value networks (what Adam updates)."""
    opt: AdamState
    obs_stats: ObsStats
    env_states: State
    key: jax.Array

    def policy_params(self, cfg: JaxPPOConfig) -> dict[str, Any]:
        """The params the policy runs with: the networks plus, when normalizing, `obs_norm`."""
        return with_obs_norm(self.params, self.obs_stats if cfg.normalize_observations else None)


def with_obs_norm(params: dict[str, Any], stats: ObsStats | None) -> dict[str, Any]:
    return dict(params) if stats is None else {**params, "obs_norm": stats.as_dict()}


@pytree_dataclass
class Transition:
    obs: jax.Array
    action: jax.Array
    logp: jax.Array
    value: jax.Array
    reward: jax.Array
    terminated: jax.Array
    done: jax.Array
    final_obs: jax.Array


def _loss(cfg: JaxPPOConfig, params, stats: ObsStats | None, batch: Transition, adv: jax.Array, ret: jax.Array,
          learn_policy=1.0):
    """The PPO loss; `learn_policy` = 0 leaves only the value term (the policy gets zero gradients)."""
    params = with_obs_norm(params, stats)
    mean = policy_mean(params, batch.obs)
    logp = _log_prob(mean, params["log_std"], batch.action)
    ratio = jnp.exp(logp - batch.logp)
    pg = -jnp.mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv))
    v_loss = jnp.mean((value(params, batch.obs) - ret) ** 2)
    entropy = jnp.sum(params["log_std"] + 0.5 * jnp.log(2 * jnp.pi * jnp.e))
    total = learn_policy * (pg - cfg.ent_coef * entropy) + cfg.vf_coef * v_loss
    return total, {"policy_loss": pg, "value_loss": v_loss, "entropy": entropy}


def advantages(cfg: JaxPPOConfig, reward, terminated, done, v, v_next) -> tuple[jax.Array, jax.Array]:
    """GAE over a time-major rollout `(T, N)`: `(A, A + V)`, the advantages and the λ-return targets
    (`v_next` is the value of the observation before any reset, so a truncation bootstraps)."""
    delta = cfg.reward_scale * reward + cfg.gamma * (1.0 - terminated) * v_next - v

    def back(acc, x):
        d, dn = x
        acc = d + cfg.gamma * cfg.gae_lambda * (1.0 - dn) * acc
        return acc, acc

    _, adv = jax.lax.scan(back, jnp.zeros_like(delta[0]), (delta, done), reverse=True)
    return adv, adv + v


def random_start(env: HumanoidEnv, states: State, key: jax.Array) -> State:
    """Fresh `states (N, ...)` moved to a uniform random step of their first episode
    (`JaxPPOConfig.randomize_start`)."""
    start = jax.random.randint(key, states.info["step"].shape, 0, env.config.episode_length, jnp.int32)
    # the push schedule counts in absolute steps: shift it with the start
    return states.replace(info={**states.info, "step": start, "next_push": states.info["next_push"] + start})


def make_train(env: HumanoidEnv, cfg: JaxPPOConfig, mesh: Mesh | None = None):
    """`(init, iteration)`: `init(key) -> TrainState`, `iteration(ts, learn_policy=1.0) -> (ts, metrics)`,
    both jitted. `learn_policy` = 0 updates the value net only (`--critic-warmup`: a warm-started policy
    whose critic is not yet its own: from a fresh Adam state, as after a `train.imitate` checkpoint, the
    policy's moments stay zero and its weights do not move).

    With `mesh` (one axis named "data" whose size divides `num_envs`), env states and rollouts are
    sharded along the env axis and everything else is replicated. Build `env` on
    `envs.factory.replicated_robot(mesh)` so that its closed-over MJX model lives on every device.
    """
    N, T = cfg.num_envs, cfg.rollout_length
    if mesh is not None:
        if mesh.axis_names != ("data",):
            raise ValueError(f"the mesh must have one axis named 'data', got {mesh.axis_names}")
        if N % mesh.devices.size:
            raise ValueError(f"num_envs={N} must be divisible by the mesh size {mesh.devices.size}")

    def shard_envs(tree, axis: int = 0):
        if mesh is None:
            return tree
        spec = P(*([None] * axis), "data")
        return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, NamedSharding(mesh, spec)), tree)

    def init(key: jax.Array) -> TrainState:
        k_p, k_env, key = jax.random.split(key, 3)
        params = init_params(k_p, env.obs_size, env.action_size, cfg)
        k_env, k_start = jax.random.split(k_env)
        states = jax.vmap(env.reset)(jax.random.split(k_env, N))
        if cfg.randomize_start:
            states = random_start(env, states, k_start)
        stats = ObsStats.create(env.obs_size, states.obs.dtype).update(states.obs)
        return TrainState(params=params, opt=adam_init(params), obs_stats=stats, env_states=shard_envs(states),
                          key=key)

    def rollout(params, states: State, key: jax.Array):
        def one(carry, k):
            states = carry
            obs = states.obs
            mean = policy_mean(params, obs)
            eps = jax.random.normal(k, mean.shape, mean.dtype)
            a = mean + jnp.exp(params["log_std"]) * eps
            logp = _log_prob(mean, params["log_std"], a)
            v = value(params, obs)
            new_states, out = autoreset_step(env, states, a)
            new_states = shard_envs(new_states)
            tr = Transition(obs=obs, action=a, logp=logp, value=v, reward=out.reward,
                            terminated=out.terminated, done=jnp.maximum(out.terminated, out.truncated),
                            final_obs=out.final_obs)
            stats = {name: jnp.mean(out.metrics[name]) for name in REWARD_TERMS}
            stats["qp_failure_rate"] = jnp.mean(out.qp_failed)
            stats["episodes_done"] = jnp.sum(tr.done)
            stats["falls"] = jnp.sum(out.terminated)
            return new_states, (tr, stats)

        return jax.lax.scan(one, states, jax.random.split(key, T))

    def gae(params, tr: Transition):
        return advantages(cfg, tr.reward, tr.terminated, tr.done, tr.value, value(params, tr.final_obs))

    def iteration(ts: TrainState, learn_policy=1.0):
        key, k_roll, k_perm = jax.random.split(ts.key, 3)
        env_states, (tr, stats) = rollout(ts.policy_params(cfg), ts.env_states, k_roll)
        # the statistics take in this rollout first (as Brax does); GAE and the update use the new ones
        obs_stats = ts.obs_stats.update(tr.obs)
        norm = obs_stats if cfg.normalize_observations else None
        adv, ret = gae(with_obs_norm(ts.params, norm), tr)
        # (T, N, ...) → (N·T, ...), env-major, so each device's block of envs stays contiguous
        flat = lambda x: jnp.swapaxes(x, 0, 1).reshape((N * T,) + x.shape[2:])  # noqa: E731
        batch, adv, ret = jax.tree.map(flat, tr), flat(adv), flat(ret)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        loss_fn = lambda p, *rest: _loss(cfg, p, norm, *rest, learn_policy=learn_policy)  # noqa: E731
        loss_before, _ = loss_fn(ts.params, batch, adv, ret)
        mb = N * T // cfg.minibatches

        def epoch(carry, k):
            def minibatch(carry, idx):
                params, opt = carry
                sub = jax.tree.map(lambda x: x[idx], (batch, adv, ret))
                (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, *sub)
                params, opt = adam_update(cfg, grads, opt, params)
                return (params, opt), dict(aux, loss=loss)

            perm = jax.random.permutation(k, N * T).reshape(cfg.minibatches, mb)
            return jax.lax.scan(minibatch, carry, perm)

        (params, opt), aux = jax.lax.scan(epoch, (ts.params, ts.opt), jax.random.split(k_perm, cfg.epochs))
        loss_after, _ = loss_fn(params, batch, adv, ret)
        metrics = {k: jnp.mean(v) for k, v in aux.items()}
        metrics.update({k: jnp.mean(v) if k not in ("episodes_done", "falls") else jnp.sum(v)
                        for k, v in stats.items()})
        metrics.update(loss_before=loss_before, loss_after=loss_after, mean_reward=jnp.mean(tr.reward),
                       log_std=jnp.mean(params["log_std"]))
        return TrainState(params=params, opt=opt, obs_stats=obs_stats, env_states=env_states, key=key), metrics

    if mesh is None:
        return jax.jit(init), jax.jit(iteration, donate_argnums=0)
    rep = NamedSharding(mesh, P())
    return jax.jit(init, out_shardings=None), jax.jit(
        iteration, donate_argnums=0, out_shardings=(None, rep)
    )


def deterministic_policy(params: dict[str, Any]):
    """Host-callable `obs (n, obs_size) -> a (n, A)`: the mean action, clipped to [−1, 1]."""
    f = jax.jit(lambda obs: jnp.clip(policy_mean(params, obs), -1.0, 1.0))
    return lambda obs: np.asarray(f(jnp.asarray(obs)), dtype=np.float32)


def save_params(params: Any, path: Path, meta: dict, opt: AdamState | None = None) -> None:
    """Pickle the parameters (host arrays), `meta` and, for `--resume`, the Adam state."""
    blob = {"params": jax.device_get(params), "meta": meta}
    if opt is not None:  # plain containers only: a class pickles by module, and `python -m` makes it __main__
        blob["opt"] = {"m": jax.device_get(opt.m), "v": jax.device_get(opt.v), "count": np.asarray(opt.count)}
    with open(path, "wb") as f:
        pickle.dump(blob, f)


class _Unpickler(pickle.Unpickler):
    """Reads checkpoints written before the Adam state was a plain dict (its class pickled as
    `__main__.AdamState` when training ran as `python -m train.jax_ppo`)."""

    def find_class(self, module, name):
        if name == "AdamState":
            return AdamState
        return super().find_class(module, name)


def load_params(path: str | Path) -> tuple[Any, dict]:
    params, _, meta = load_checkpoint(path)
    return params, meta


def load_checkpoint(path: str | Path) -> tuple[Any, AdamState | None, dict]:
    """`(params, Adam state or None, meta)` of a `params.pkl` (the Adam state is absent in old files)."""
    with open(path, "rb") as f:
        blob = _Unpickler(f).load()
    opt = blob.get("opt")
    if isinstance(opt, dict):
        opt = AdamState(**opt)
    return (jax.tree.map(jnp.asarray, blob["params"]), None if opt is None else jax.tree.map(jnp.asarray, opt),
            blob["meta"])


def _check_env(meta: dict, env_id: str, path) -> None:
    if meta.get("env_id") != env_id:
        raise ValueError(f"{path} was trained on {meta.get('env_id')!r}, this run is {env_id!r}: pass --env "
                         f"{meta.get('env_id')} or start without --resume")


def resume_state(ts: TrainState, path: str | Path, env_id: str) -> tuple[TrainState, dict]:
    """`ts` with the policy, value function, observation statistics and Adam state of checkpoint `path`
    (fresh env states and key).

    The checkpoint must come from the same env and network sizes; else a ValueError says what differs."""
    params, opt, meta = load_checkpoint(path)
    _check_env(meta, env_id, path)
    params = dict(params)
    norm = params.pop("obs_norm", None)
    shapes = lambda t: jax.tree.map(jnp.shape, t)  # noqa: E731
    if jax.tree.structure(params) != jax.tree.structure(ts.params) or shapes(params) != shapes(ts.params):
        raise ValueError(f"{path}: network shapes {shapes(params)} differ from this run's {shapes(ts.params)} "
                         "(same env, --hidden sizes and observation/action layout needed)")
    # placed as the fresh state's leaves: jit compiles separately for uncommitted arrays, so the first
    # iteration after a resume would compile again on the second
    cast = lambda new, old: jax.tree.map(  # noqa: E731
        lambda a, b: jax.device_put(jnp.asarray(a, b.dtype), b.sharding), new, old)
    opt = adam_init(params) if opt is None else opt
    # a checkpoint without statistics (older runs) keeps this run's fresh ones
    stats = ts.obs_stats if norm is None else cast(ObsStats(**norm), ts.obs_stats)
    return ts.replace(params=cast(params, ts.params), opt=cast(opt, ts.opt), obs_stats=stats), meta


def parser() -> argparse.ArgumentParser:
    """The CLI's flags (`main`); `config_from_args` turns the parsed ones into a `JaxPPOConfig`."""
    d = JaxPPOConfig()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="wbqp/HumanoidBalance-v0")
    ap.add_argument("--num-envs", type=int, default=d.num_envs)
    ap.add_argument("--rollout-length", type=int, default=d.rollout_length)
    ap.add_argument("--epochs", type=int, default=d.epochs)
    ap.add_argument("--minibatches", type=int, default=d.minibatches)
    ap.add_argument("--learning-rate", type=float, default=d.learning_rate)
    ap.add_argument("--gamma", type=float, default=d.gamma, help="discount per policy step")
    ap.add_argument("--gae-lambda", type=float, default=d.gae_lambda)
    ap.add_argument("--ent-coef", type=float, default=d.ent_coef)
    ap.add_argument("--log-std-init", type=float, default=d.log_std_init,
                    help="initial log standard deviation of the Gaussian policy (actions in [-1, 1]); a fresh "
                         "policy's mean is ~0, the scripted targets, so this sets how far exploration strays")
    ap.add_argument("--reward-scale", type=float, default=d.reward_scale,
                    help="multiply rewards by this in the value targets (e.g. 0.1 for returns of ~200)")
    ap.add_argument("--no-normalize-obs", dest="normalize_observations", action="store_false",
                    help="feed raw observations to the networks (default: running mean/std normalization)")
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--time-budget", type=float, default=None, help="stop after this many seconds of training")
    ap.add_argument("--episode-length", type=int, default=None)
    add_push_arguments(ap)
    ap.add_argument("--devices", type=int, default=1, help="shard over this many devices (0: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--checkpoint-every", type=float, default=60.0,
                    help="also save params.pkl and summary.json every this many seconds of training, so a "
                         "run killed at an outer time limit keeps its latest policy")
    ap.add_argument("--snapshot-every", type=int, default=0, metavar="K",
                    help="also keep the policy of every K-th iteration as snapshots/it{NNNN}.pkl (0: none), "
                         "for checkpoint selection on push recovery (`python -m train.select`)")
    ap.add_argument("--no-randomize-start", dest="randomize_start", action="store_false",
                    help="start every env at step 0 (default: a random step of the first episode)")
    ap.add_argument("--resume", default=None, metavar="PARAMS_PKL",
                    help="continue from this checkpoint's policy, value function and Adam state (env states "
                         "start afresh); env steps and wall-clock count on from its summary")
    ap.add_argument("--critic-warmup", type=int, default=0, metavar="K",
                    help="the first K iterations update the value net only (a warm-started policy, e.g. from "
                         "train.imitate, whose critic does not yet fit its returns would be pushed around by "
                         "its advantages)")
    ap.add_argument("--float32", action="store_true")
    ap.add_argument("--out", required=True, help="output folder")
    return ap


def config_from_args(a: argparse.Namespace) -> JaxPPOConfig:
    return JaxPPOConfig(num_envs=a.num_envs, rollout_length=a.rollout_length, epochs=a.epochs,
                        minibatches=a.minibatches, learning_rate=a.learning_rate, gamma=a.gamma,
                        gae_lambda=a.gae_lambda, ent_coef=a.ent_coef, reward_scale=a.reward_scale,
                        log_std_init=a.log_std_init,
                        normalize_observations=a.normalize_observations, randomize_start=a.randomize_start)


def main(argv: list[str] | None = None) -> None:
    a = parser().parse_args(argv)

    from train._runtime import configure_jax

    if a.resume is not None:  # before any compile: a wrong checkpoint fails in a second
        with open(a.resume, "rb") as f:  # numpy leaves: JAX is not configured yet
            _check_env(_Unpickler(f).load()["meta"], a.env, a.resume)
    configure_jax(float32=a.float32)
    from envs.factory import make_env, replicated_robot
    from train.ppo import env_config, hardware

    cfg = config_from_args(a)
    n_dev = len(jax.devices()) if a.devices == 0 else a.devices
    mesh = Mesh(np.asarray(jax.devices()[:n_dev]), ("data",)) if n_dev > 1 else None
    ecfg = env_config(a.env, a.episode_length, **push_ranges(a))
    env = make_env(ecfg, replicated_robot(mesh) if mesh is not None else None)
    init, iteration = make_train(env, cfg, mesh)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ts = init(jax.random.PRNGKey(a.seed))
    prior = {"env_steps": 0, "train_wall_s": 0.0, "iterations": 0}
    if a.resume is not None:
        ts, prev = resume_state(ts, a.resume, a.env)
        prior = prev.get("totals", prior)
    jax.block_until_ready(ts)
    t_init = time.perf_counter() - t0
    t0 = time.perf_counter()
    learn = lambda it: jnp.asarray(0.0 if it < a.critic_warmup else 1.0, ts.obs_stats.mean.dtype)  # noqa: E731
    ts, m = iteration(ts, learn(0))
    jax.block_until_ready(m)
    t_compile = time.perf_counter() - t0  # first iteration: compile + run
    steps_per_iter = cfg.num_envs * cfg.rollout_length
    log = open(out / "metrics.jsonl", "w")
    t_train = time.perf_counter()
    done_iters = 1
    meta = {"env_id": a.env, "config": dataclasses.asdict(cfg), "push": dataclasses.asdict(ecfg.push)}

    def checkpoint() -> dict:
        wall = time.perf_counter() - t_train
        totals = {"env_steps": prior["env_steps"] + done_iters * steps_per_iter,
                  "train_wall_s": prior["train_wall_s"] + t_compile + wall,
                  "iterations": prior["iterations"] + done_iters}
        save_params(ts.policy_params(cfg), out / "params.pkl", {**meta, "totals": totals}, ts.opt)
        summary = {
            "env_id": a.env, "config": dataclasses.asdict(cfg), "push": dataclasses.asdict(ecfg.push),
            "devices": n_dev, "float32": a.float32,
            "init_s": t_init, "first_iteration_s (compile+run)": t_compile, "iterations": done_iters,
            "env_steps": done_iters * steps_per_iter, "train_wall_s_after_first": wall,
            "steps_per_s_after_first": (done_iters - 1) * steps_per_iter / wall if wall > 0 else None,
            "resumed_from": a.resume, "totals_including_resumed": totals,
            "hardware": hardware(),
        }
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        return summary

    t_saved = t_train
    for it in range(1, a.iterations):
        if a.time_budget is not None and time.perf_counter() - t_train > a.time_budget:
            break
        t_it = time.perf_counter()
        ts, m = iteration(ts, learn(it))
        m = jax.device_get(m)
        dt = time.perf_counter() - t_it
        done_iters += 1
        row = {k: float(v) for k, v in m.items()}
        row.update(iteration=it, learn_policy=float(learn(it)), env_steps=(it + 1) * steps_per_iter,
                   total_env_steps=prior["env_steps"] + (it + 1) * steps_per_iter, iter_s=dt,
                   steps_per_s=steps_per_iter / dt, wall_s=time.perf_counter() - t_train)
        log.write(json.dumps(row) + "\n")
        log.flush()
        if a.snapshot_every > 0 and it % a.snapshot_every == 0:
            (out / "snapshots").mkdir(exist_ok=True)
            save_params(ts.policy_params(cfg), out / "snapshots" / f"it{prior['iterations'] + it:04d}.pkl",
                        {**meta, "iteration": prior["iterations"] + it, "total_env_steps": row["total_env_steps"]})
        if time.perf_counter() - t_saved > a.checkpoint_every:
            checkpoint()
            t_saved = time.perf_counter()
        if it % 10 == 0:
            print(f"it {it:4d}  steps {row['env_steps']:>9d}  {row['steps_per_s']:>9.0f} steps/s  "
                  f"reward {row['mean_reward']:+.3f}  falls {row['falls']:.0f}  loss {row['loss_after']:.4f}",
                  flush=True)
    log.close()
    summary = checkpoint()
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
