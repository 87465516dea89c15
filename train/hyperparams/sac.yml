# rl-baselines3-zoo hyperparameters of SAC for the agv_env ids (those of
# train/configs/sac_voltage.json, see docs/training.md): python -m rl_zoo3.train --algo sac \
#     --env agv_env/RandomRoad-v0 --gym-packages agv_env -conf train/hyperparams/sac.yml
agv_env/RandomRoad-v0: &agv-defaults
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 3e-4
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  train_freq: 1
  gradient_steps: 1
  tau: 0.005
  gamma: 0.99
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[256, 256])"
  env_kwargs:
    randomize: true

agv_env/Tracking-v0:
  <<: *agv-defaults
  env_kwargs:
    scenario: ['random_road', 'constant_heading', 'figure_eight', 'double_lane_change']
    randomize: true
