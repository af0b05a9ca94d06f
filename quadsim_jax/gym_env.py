"""Old import path of the Gymnasium adapters: `quadsim_jax.adapters.gymnasium`."""

from quadsim_jax.adapters.gymnasium import QuadSimGymEnv, QuadSimVectorEnv
from quadsim_jax.variants import register_gymnasium as register_envs

__all__ = ["QuadSimGymEnv", "QuadSimVectorEnv", "register_envs"]
