"""Training entry points over the envs of `envs`.

    python -m train.ppo --env wbqp/HumanoidBalance-v0 --timesteps 20000 --out runs/qp   (SB3 PPO)
    python -m train.evaluate --model runs/qp/model.zip --out runs/qp/eval               (push sweep, video)
    python -m train.jax_ppo --env wbqp/HumanoidBalance-v0 --num-envs 4096 --out runs/jax (pure-JAX PPO)
"""
