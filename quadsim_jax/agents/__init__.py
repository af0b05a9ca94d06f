"""Learned agents: brax network factories, checkpoints, and the PPO trainer for one or many seeds."""
