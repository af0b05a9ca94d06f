"""quadsim-jax: QuadSim's quadcopter rotational dynamics as a pure-functional, vmappable JAX environment."""

from quadsim_jax.config import EnvConfig, EnvParams, make_params
from quadsim_jax.env import EnvState, QuadSimEnv, make, make_paper_eval
from quadsim_jax.rollout import Policy, Trajectory, batched_rollout, rollout, stateless
from quadsim_jax.gym_env import QuadSimGymEnv, QuadSimVectorEnv, register_envs

register_envs()

__all__ = [
    "EnvConfig",
    "EnvParams",
    "EnvState",
    "Policy",
    "QuadSimGymEnv",
    "QuadSimVectorEnv",
    "QuadSimEnv",
    "Trajectory",
    "batched_rollout",
    "make",
    "make_paper_eval",
    "make_params",
    "register_envs",
    "rollout",
    "stateless",
]
__version__ = "0.1.0"
