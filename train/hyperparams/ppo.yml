# rl-baselines3-zoo hyperparameters for the agv_env ids (the defaults of `agv train`, see
# README "Training"): python -m rl_zoo3.train --algo ppo --env agv_env/RandomRoad-v0 \
#     --gym-packages agv_env -conf train/hyperparams/ppo.yml
agv_env/RandomRoad-v0: &agv-defaults
  n_envs: 64
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  normalize: true
  n_steps: 128
  batch_size: 2048
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    randomize: true

agv_env/Tracking-v0:
  <<: *agv-defaults
  env_kwargs:
    scenario: ['random_road', 'circle', 'figure_eight']
    randomize: true

agv_env/SineHeading-v0:
  <<: *agv-defaults

agv_env/Circle-v0:
  <<: *agv-defaults

agv_env/DoubleLaneChange-v0:
  <<: *agv-defaults

agv_env/FigureEight-v0:
  <<: *agv-defaults

agv_env/ConstantHeading-v0:
  <<: *agv-defaults
