"""quadsim-jax: QuadSim's quadcopter rotational dynamics as a pure-functional, vmappable JAX environment."""

import os

# XLA:CPU's fusion emitters (jax 0.9) compile the env's scan loops into code up to ~10^4 times slower (a
# 10-step nonlinear rollout: 8.6 s instead of 0.3 ms). The flag only reaches XLA if set before JAX starts its
# CPU backend, so import quadsim_jax before running anything else in JAX.
_XLA_CPU_FLAG = "--xla_cpu_use_fusion_emitters=false"
if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_XLA_CPU_FLAG}".strip()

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
