"""Environment classes."""

from agv_env.envs.tracking import TrackingEnv, TrackingVectorEnv

__all__ = ["TrackingEnv", "TrackingVectorEnv"]
