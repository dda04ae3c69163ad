"""Curiosity as reward variance for PPO: TorchRL components and a dm_control Panda suite."""

__version__ = "0.1.0"
