"""Learned agents: the run configuration, brax network factories, checkpoints, and the PPO, SAC and APG trainers."""
