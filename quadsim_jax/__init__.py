"""quadsim-jax: QuadSim's quadcopter rotational dynamics as a pure-functional, vmappable JAX environment."""

from quadsim_jax import _xla_flags

_xla_flags.set_cpu_flags()

# isort: split
from quadsim_jax.adapters.gymnasium import QuadSimGymEnv, QuadSimVectorEnv
from quadsim_jax.config import EnvConfig, EnvParams, make_params
from quadsim_jax.env import EnvState, QuadSimEnv, make, make_paper_eval
from quadsim_jax.rollout import Policy, Trajectory, batched_rollout, rollout, stateless
from quadsim_jax.variants import VARIANTS, Variant, register_gymnasium

register_gymnasium()

register_envs = register_gymnasium

__all__ = [
    "VARIANTS",
    "EnvConfig",
    "EnvParams",
    "EnvState",
    "Policy",
    "QuadSimEnv",
    "QuadSimGymEnv",
    "QuadSimVectorEnv",
    "Trajectory",
    "Variant",
    "batched_rollout",
    "make",
    "make_paper_eval",
    "make_params",
    "register_envs",
    "register_gymnasium",
    "rollout",
    "stateless",
]
__version__ = "0.1.0"
