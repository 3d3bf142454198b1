# RL Zoo 3 hyperparameters of the project's default agent's first phase (agents/configs/ppo.json:
# PPO, a residual on the heuristic controller with scale 0.5, fair termination, reward
# normalisation, for the 4 M timesteps before its hunting constraint starts). RL Zoo's wrappers
# and callbacks carry neither the stability monitor in the observation nor the hunting
# constraint: train.py trains the whole default. Shipped with the package; its path:
# `python -m agents.rl_zoo`.
#
#   python -m rl_zoo3.train --algo ppo --env FCIRW-Service-v0 --gym-packages fcirw_gym \
#       --conf-file "$(python -m agents.rl_zoo)"
#
# Held-out evaluation: agents.rl_zoo.HeldoutEvalCallback evaluates on the validation lines of the
# held-out split (as train.py does) and keeps <log folder>/best_heldout/best_model.zip, with the
# model configuration beside it for `python -m agents.evaluate`. RL Zoo's own evaluation
# (--eval-freq, on --eval-env-kwargs) runs on the training split's random lines unless told
# otherwise: `--eval-freq -1` turns it off, `--eval-env-kwargs split:"'test'"` moves it to
# random lines of the held-out split.
FCIRW-Service-v0:
  n_timesteps: 4000000
  n_envs: 32
  policy: MlpPolicy
  # the rewards only: the environment scales its observations itself
  normalize: "{'norm_obs': False, 'norm_reward': True}"
  env_kwargs: &env_kwargs
    action_mode: per_wheelset
    observation: sensors
    split: train
    # FCIRW-Service-v0's own settings, repeated so the held-out callback's environment is the
    # training one (fcirw_gym.env.registration.BENCHMARK_SETTINGS)
    fleet: service
    actuator_params:
      max_normal_force: 80000.0
      rate_limit: 800000.0
  env_wrapper:
    - agents.wrappers.ResidualAction: &residual
        base: heuristic
        scale: 0.5
    - agents.wrappers.FairTermination
  callback:
    - agents.rl_zoo.HeldoutEvalCallback:
        env_kwargs: *env_kwargs
        residual: *residual
        fair_termination: true
        n_eval_episodes: 6
        eval_freq: 100000
        gamma: 0.99
  n_steps: 128
  batch_size: 256
  n_epochs: 5
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1.0, activation_fn=nn.Tanh)"
