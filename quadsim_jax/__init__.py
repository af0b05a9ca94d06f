"""quadsim-jax: QuadSim's quadcopter rotational dynamics as a pure-functional, vmappable JAX environment.

The core (env, rollouts, controllers) needs only JAX, flax and NumPy; the Gymnasium adapters load on first use
and the Gymnasium ids are registered where Gymnasium is installed.
"""

from quadsim_jax.config import EnvConfig, EnvParams, make_params
from quadsim_jax.env import EnvState, QuadSimEnv, make
from quadsim_jax.rollout import Policy, Trajectory, batched_returns, batched_rollout, rollout, stateless
from quadsim_jax.variants import VARIANTS, Variant, make_paper_eval, register_gymnasium

try:
    register_gymnasium()
except ModuleNotFoundError as missing:  # the core works without Gymnasium
    if missing.name != "gymnasium":
        raise

register_envs = register_gymnasium
_GYMNASIUM_ADAPTERS = ("QuadSimGymEnv", "QuadSimVectorEnv")


def __getattr__(name: str):
    if name in _GYMNASIUM_ADAPTERS:
        from quadsim_jax.adapters import gymnasium

        return getattr(gymnasium, name)
    raise AttributeError(f"module 'quadsim_jax' has no attribute {name!r}")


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
    "batched_returns",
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
