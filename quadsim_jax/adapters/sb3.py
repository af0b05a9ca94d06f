"""A Stable-Baselines3 `VecEnv` over the batched jitted core (needs the `sb3` extra).

SB3 rejects Gymnasium vector envs, so this implements SB3's own interface with same-step autoreset:
an env whose episode ends returns its next episode's first observation at once, with the last one in
`infos[i]["terminal_observation"]` and `infos[i]["TimeLimit.truncated"]` true when time ran out.
The other infos are empty (building per-env quantities for every env would cost more than the step);
`get_attr("x")`, `get_attr("reference")` and the other `EnvState` fields give them on demand.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import Any

import gymnasium
import jax
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from quadsim_jax.adapters._batched import (
    STEP_FIELDS,
    BatchedCore,
    check_num_envs,
    check_options,
    check_render_mode,
    draw_seeds,
    make_core,
    make_spaces,
    seed_words,
)
from quadsim_jax.env import ACTION_SIZE, EnvState, QuadSimEnv

_STATE_FIELDS = tuple(EnvState.__dataclass_fields__)


class QuadSimVecEnv(VecEnv):
    """`num_envs` QuadSim envs as an SB3 `VecEnv`: float32 observations (num_envs, 6), actions in [-1, 1]^3.

    `seed(s)` gives env i the seed s + i at the next `reset()`, which starts it from the core's
    `env.reset(PRNGKey(seed))`; unseeded resets draw seeds from `np.random`. Build it from settings
    (any `EnvConfig` or `EnvParams` field) or from a core `env`.
    """

    def __init__(self, num_envs: int, env: QuadSimEnv | None = None, render_mode: str | None = None, **kwargs: Any):
        check_num_envs(num_envs)
        check_render_mode(render_mode)
        self.env = make_core(env, kwargs)
        observation_space, action_space = make_spaces(self.env)
        self._shared: dict[str, Any] = {
            "render_mode": render_mode,
            "observation_space": observation_space,
            "action_space": action_space,
            "config": self.env.config,
            "params": self.env.params,
        }
        self._core = BatchedCore.of(self.env, STEP_FIELDS)
        self._words: jax.Array | None = None
        self._actions: np.ndarray | None = None
        super().__init__(int(num_envs), observation_space, action_space)

    def reset(self) -> VecEnvObs:
        """Fresh episodes for every env, seeded by the last `seed()` call (then forgotten)."""
        for options in self._options:
            check_options(options, ())
        drawn = iter(draw_seeds(np.random.default_rng(np.random.randint(2**31)), self.num_envs))
        seeds = [next(drawn) if s is None else s for s in self._seeds]
        words = self._core.empty(self.num_envs) if self._words is None else self._words
        self._words, outputs = self._core.reset(words, seed_words(seeds), np.ones(self.num_envs, bool))
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._core.host(outputs)["obs"].astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        """Stores the actions for `step_wait`."""
        actions = np.asarray(actions, dtype=self._core.dtype)
        if actions.shape != (self.num_envs, ACTION_SIZE):
            raise ValueError(f"actions must have shape ({self.num_envs}, {ACTION_SIZE}); got {actions.shape}")
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Steps every env in one call; ended episodes restart in the same step."""
        if self._words is None or self._actions is None:
            raise RuntimeError("call reset() and step_async() before step_wait()")
        self._words, outputs = self._core.step_autoreset(self._words, self._actions)
        self._actions = None
        out = self._core.host(outputs)
        terminated, truncated = out["terminated"][:, 0] > 0, out["truncated"][:, 0] > 0
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = out["final_obs"][i].astype(np.float32)
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return out["obs"].astype(np.float32), out["reward"][:, 0].astype(np.float32), dones, infos

    def close(self) -> None:
        """Drops the device state."""
        self._words = None

    @property
    def state(self) -> EnvState:
        """The batched core `EnvState` (on the device)."""
        if self._words is None:
            raise RuntimeError("call reset() first")
        return self._core.state(self._words)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per-env values of an `EnvState` field (NumPy) or of a setting all envs share."""
        indices = list(self._get_indices(indices))
        if attr_name in _STATE_FIELDS:
            values = jax.tree.map(np.asarray, getattr(self.state, attr_name))
            return [jax.tree.map(operator.itemgetter(i), values) for i in indices]
        if attr_name in self._shared:
            return [self._shared[attr_name] for _ in indices]
        raise AttributeError(f"{attr_name!r} is neither an EnvState field nor one of {sorted(self._shared)}")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Sets a shared setting; all envs share it, so `indices` must cover every env."""
        if attr_name not in self._shared or attr_name in ("config", "params"):
            allowed = "render_mode, observation_space, action_space"
            raise AttributeError(f"only {allowed} can be set; got {attr_name!r}")
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"{attr_name} is shared by every env, so indices must cover all {self.num_envs}")
        self._shared[attr_name] = value

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Calls `get_wrapper_attr` or `has_wrapper_attr` per env (there are no sub-env objects)."""
        indices = list(self._get_indices(indices))
        if method_name == "get_wrapper_attr":
            return self.get_attr(*method_args, indices=indices, **method_kwargs)
        if method_name == "has_wrapper_attr":
            return [self.has_attr(*method_args, **method_kwargs) for _ in indices]
        raise AttributeError(f"env_method supports get_wrapper_attr, has_wrapper_attr; got {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """False for every env: the envs are batched in one jitted function, not wrapped objects."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No images: QuadSim does not render."""
        return [None for _ in range(self.num_envs)]
