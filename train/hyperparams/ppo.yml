# rl-baselines3-zoo hyperparameters of PPO for the agv_env ids: those of the shipped voltage recipe
# (train/configs/voltage.json, see docs/training.md), its env under agv_env/Tracking-v0 and its
# hyperparameters alone on each single-scenario id. tests/cli/test_zoo_hyperparams.py checks them
# against the config. python -m rl_zoo3.train --algo ppo --env agv_env/Tracking-v0 \
#     --gym-packages agv_env -conf train/hyperparams/ppo.yml
agv_env/RandomRoad-v0: &agv-defaults
  n_envs: 64
  n_timesteps: !!float 12e6
  policy: 'MlpPolicy'
  # observations normalized and rewards scaled (VecNormalize, with the run's gamma), as agv train's PPO
  normalize: true
  n_steps: 128
  batch_size: 2048
  n_epochs: 10
  learning_rate: lin_3e-4
  gamma: 0.998
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1.0)"
  env_kwargs:
    randomize: true

agv_env/Tracking-v0:
  <<: *agv-defaults
  env_kwargs:
    scenario: [random_road, constant_heading, figure_eight, double_lane_change]
    action_mode: voltage
    # randomize_scale's ranges, as the absolute ranges of the thesis vehicle that agv train passes
    randomize:
      mass: [1415.7, 1730.3]
      yaw_inertia: [2585.7, 3160.3]
      cornering_stiffness_front: [32000.0, 80000.0]
      cornering_stiffness_rear: [32000.0, 80000.0]
    horizon: 20.0
    scenario_weights: [0.5, 0.3, 0.1, 0.1]
    max_slip_angle: 0.4
    min_speed_ratio: 0.5
    scenario_options:
      random_road:
        speed: [8.0, 32.0]
        max_lateral_accel: 10.0
        max_curvature: 0.12
        max_curvature_rate: 0.03
        segment_length: [5.0, 60.0]
    initial_noise: {lateral: 1.0, heading: 0.4, speed: 2.0}
    reward_shapes: {lateral: absolute}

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
