"""PPO training, evaluation and the benchmark CLI. Depends on agv_env and controllers."""
