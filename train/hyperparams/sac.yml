# rl-baselines3-zoo hyperparameters of SAC for the agv_env ids: those of the shipped voltage recipe
# (train/configs/sac_25hz_fast_voltage.json, see docs/training.md), its env under agv_env/Tracking-v0
# and its hyperparameters alone on agv_env/RandomRoad-v0, both at the recipe's 25 Hz policy rate
# (control_frequency; gamma 0.96 is a 1 s horizon at that rate). tests/cli/test_zoo_hyperparams.py checks
# them against the config. Three of the recipe's fields have no zoo key, so a zoo run trains and acts
# without them: smooth_temporal: 0.2 (a term on SAC's actor, train/smooth.py), obs_lowpass (the
# lateral error low-pass filtered at 2 s and appended to the observation, train/lowpass.py) and
# symmetrize (the trained policy acting as the mean of itself and its left-right reflection,
# train/trained.py).
# python -m rl_zoo3.train --algo sac --env agv_env/Tracking-v0 \
#     --gym-packages agv_env -conf train/hyperparams/sac.yml
agv_env/RandomRoad-v0: &agv-defaults
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  # observations normalized, rewards not (a replay buffer would mix differently scaled rewards)
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  # linear from 6e-4 to 0 (a mean of 3e-4)
  learning_rate: lin_6e-4
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  train_freq: 1
  gradient_steps: 1
  tau: 0.005
  gamma: 0.96
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[128, 128])"
  env_kwargs:
    randomize: true
    control_frequency: 25.0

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
    reward_shapes: {lateral: absolute, speed: absolute}
    reward_scales: {lateral: 1.0, speed: 2.0}
    control_frequency: 25.0
    reward_weights: {rate: 0.025}
