"""Old import path of the Stable-Baselines3 adapter: `quadsim_jax.adapters.sb3`."""

from quadsim_jax.adapters.sb3 import QuadSimVecEnv

__all__ = ["QuadSimVecEnv"]
