"""Training, benchmarking and the ``agv`` command line: PPO (``train.ppo``), the benchmark
(``train.bench``), the thesis reproduction (``train.reproduce``) and videos (``train.play``)."""

from train.ppo import load_default_policy, load_policy

__all__ = ["load_default_policy", "load_policy"]
